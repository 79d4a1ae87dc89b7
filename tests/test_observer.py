"""synth.observer: the Kalman gain against python-control and a closed form, the twin against the CasADi step,
the observer on a simulated plant, and the board's margins with and without it."""

import math
from pathlib import Path

import control
import numpy as np
import pytest

import plants
from synth import observer
from synth.errors import DesignError

#: one link turning about a vertical axis: no gravity torque, inertia about the axis only, so the
#: prediction is the exact double integrator q'' = tau / I (the closed form below)
TURNTABLE = """<?xml version="1.0"?>
<robot name="turntable">
  <link name="base"/>
  <link name="plate">
    <inertial><origin xyz="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.15" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="0.25"/></inertial>
  </link>
  <joint name="turn" type="revolute">
    <parent link="base"/><child link="plate"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="5" velocity="10"/>
  </joint>
</robot>
"""
I_AXIS = 0.25
DESIGNS = Path(__file__).resolve().parent.parent / "designs"


@pytest.fixture(scope="module")
def turntable(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "turntable.urdf"
    path.write_text(TURNTABLE)
    return plants.load_urdf(path)


@pytest.fixture(scope="module")
def arm3():
    return plants.load("arm3")


def _arm3_design(arm3, *, latency, disturbance=True, sigma=0.5):
    q0 = np.array([0.3, 0.5, -0.4])
    tau0 = np.asarray(arm3.inverse_dynamics(q0, np.zeros(3), np.zeros(3)), float).ravel()
    return observer.design(arm3, period=0.01, latency_s=latency, rad_per_count=[1.9e-3] * 3, torque_noise=sigma,
                           disturbance=disturbance, operating_point=(q0, np.zeros(3), tau0))


def test_the_gain_is_python_controls_dlqe(arm3):
    """python-control's dlqe gives the predictor gain L = A K of the same filter (and the same P)."""
    od = _arm3_design(arm3, latency=0.01)
    L, P, _ = control.dlqe(od.A, np.eye(od.nz), od.C, od.Q, od.R)
    assert np.allclose(L, od.A @ od.gain, rtol=1e-7, atol=1e-9 * np.abs(L).max())
    assert np.allclose(P, od.P, rtol=1e-7, atol=1e-12 * np.abs(P).max())


def test_the_double_integrators_gain_is_kalatas_closed_form(turntable):
    """Piecewise-constant white acceleration, position measured: the steady-state gains are the alpha-beta
    filter's of Kalata's tracking index lambda = sigma_a T^2 / sigma_v (Kalata 1984, IEEE TAES 20(2)):
    alpha = -(l^2 + 8 l - (l + 4) sqrt(l^2 + 8 l)) / 8, beta = (l^2 + 4 l - l sqrt(l^2 + 8 l)) / 4."""
    T, d, sigma = 0.01, 1e-3, 0.4
    od = observer.design(turntable, period=T, latency_s=T, rad_per_count=[d], torque_noise=[sigma],
                         operating_point=([0.1], [0.0], [0.0]))
    lam = (sigma / I_AXIS) * T ** 2 / (d / math.sqrt(12.0))
    s = math.sqrt(lam ** 2 + 8 * lam)
    alpha = -(lam ** 2 + 8 * lam - (lam + 4) * s) / 8
    beta = (lam ** 2 + 4 * lam - lam * s) / 4
    assert od.gain[0, 0] == pytest.approx(alpha, rel=1e-8)
    assert od.gain[1, 0] * T == pytest.approx(beta, rel=1e-8)


@pytest.mark.parametrize("latency, disturbance", [(0.01, False), (0.01, True), (1.2e-4, True)])
def test_the_numpy_twin_is_the_casadi_step(arm3, latency, disturbance):
    """Pinocchio's ABA in the twin, the plant's CasADi ABA in the step: equal to round-off on random inputs."""
    od = _arm3_design(arm3, latency=latency, disturbance=disturbance)
    law = observer.law(od)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(-1, 1, 3)
        x = np.concatenate([q + rng.normal(0, 2e-3, 3), rng.uniform(-20, 20, 6), [0.0]])
        z = np.concatenate([q, rng.uniform(-2, 2, 3), rng.uniform(-1, 1, od.nz - 6)])
        u_c, z_c = (np.asarray(a, float).ravel() for a in law.evaluate(x, np.zeros(0), z))
        u_n, z_n = law.numpy_step(x, np.zeros(0), z)
        worst = max(worst, np.max(np.abs(u_c - u_n) / (1 + np.abs(u_n))), np.max(np.abs(z_c - z_n) / (1 + np.abs(z_n))))
    assert worst < 1e-11


def test_the_first_sample_starts_at_the_measured_angle(arm3):
    od = _arm3_design(arm3, latency=0.01, disturbance=False)
    law = observer.law(od)
    q = np.array([0.2, -0.1, 0.4])
    u, z = law.numpy_step(np.concatenate([q, np.zeros(6), [1.0]]), np.zeros(0), law.z0)
    assert np.array_equal(z, np.concatenate([q, np.zeros(3)]))


def test_the_observer_tracks_a_simulated_arm_from_quantized_angles(arm3):
    """The arm driven by a known torque (RK4, 20 substeps a period), read through 12-bit-like counts: the
    observer's v error settles within a few times the DARE's predicted RMS, against the raw difference's."""
    T, d = 0.01, 1.9e-3
    od = _arm3_design(arm3, latency=T, disturbance=False, sigma=0.5)
    law = observer.law(od)
    fd = arm3.forward_dynamics
    rng = np.random.default_rng(3)
    q0 = np.array([0.3, 0.5, -0.4])
    q, v = q0.copy(), np.zeros(3)
    z = law.z0
    taus = [np.zeros(3), np.zeros(3)]
    err, raw_err, q_prev = [], [], None
    for k in range(400):
        qm = np.round(q / d) * d
        x = np.concatenate([qm, taus[-2], taus[-1], [1.0 if k == 0 else 0.0]])
        x_law, z = law.numpy_step(x, np.zeros(0), z)
        # a PD on the true state holds the arm near q0 (the observer only needs the torque), plus the noise
        tau = np.asarray(arm3.inverse_dynamics(q, v, 25.0 * (q0 - q) - 10.0 * v), float).ravel() \
            + rng.normal(0.0, 0.5, 3)
        taus.append(tau)
        # the plant over one period under the torque written one period ago (next_tick)
        for _ in range(20):
            h = T / 20
            s = np.concatenate([q, v])
            def f(s):
                return np.concatenate([s[3:], np.asarray(fd(s[:3], s[3:], taus[-2]), float).ravel()])
            k1 = f(s); k2 = f(s + h / 2 * k1); k3 = f(s + h / 2 * k2); k4 = f(s + h * k3)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            q, v = s[:3], s[3:]
        if k > 100:   # x_law is the state at the next sample: compare with it
            err.append(x_law[3:] - v)
            raw_err.append((qm - q_prev) / T - v)
        q_prev = qm
    rms = np.sqrt(np.mean(np.square(err), axis=0))
    raw = np.sqrt(np.mean(np.square(raw_err), axis=0))
    assert np.all(rms < 3.0 * np.asarray(od.error_rms["v_rad_s"]) + 0.05)
    assert np.all(rms < raw / 3)


def test_bad_numbers_are_refused_naming_them(arm3):
    with pytest.raises(ValueError, match="latency"):
        _arm3_design(arm3, latency=0.02)
    with pytest.raises(ValueError, match="torque_noise"):
        _arm3_design(arm3, latency=0.01, sigma=0.0)


def test_a_torque_noise_that_excites_nothing_is_a_design_error(turntable):
    """No process noise leaves the double integrator's modes on the unit circle unexcited: the filter DARE's
    PBH check refuses the pair (a DesignError naming the fix), instead of returning a gain of zero."""
    with pytest.raises(DesignError, match="observer_torque_noise|Riccati|stabiliz|detect"):
        observer.design(turntable, period=0.01, latency_s=0.01, rad_per_count=[1e-3], torque_noise=[1e-300],
                        operating_point=([0.0], [0.0], [0.0]))


# ---------------------------------------------------------------------------------------------------
# on the board: seed 000's Block Control, whose filtered-difference loop is unstable at 100 Hz

def _arm3_block_with(tmp_path, board_lines):
    """designs/arm3_hinf_block.toml without its variants and comparisons, with these [board] lines."""
    text = (DESIGNS / "arm3_hinf_block.toml").read_text()
    text = text.split("\n[[variants]]")[0].replace('compare_with = ["arm3_hinf_pd_gravity", "arm3_hinf_continuous"]', "")
    # the design file's own estimator lines go: each test states the estimator it means
    text = "\n".join(line for line in text.splitlines()
                     if not line.startswith(("estimator", "observer_", "measured_loop")))
    text = text.replace("[board]  ", "[board]\n" + "\n".join(board_lines) + "\n#", 1)
    path = tmp_path / "arm3_block_observer.toml"
    path.write_text(text)
    return path


def test_the_margins_change_with_the_estimator(tmp_path):
    """The same law and latency: unstable with the default filtered difference, stable with the observer,
    whose margins at the arm's rest points (the start and t = 5 s) come back to the law's own on the exact state
    (+-3.9 dB there; the ramp's peak velocity, t = 0.5 s, is where both dip, the observer's further)."""
    from verify.checks import loop_margins
    from verify.driver import stages

    fd = stages.prepare(_arm3_block_with(tmp_path, []))
    ob = stages.prepare(_arm3_block_with(tmp_path, ['estimator = "observer"']))
    rest = [0.0, 5.0]
    m_fd = loop_margins.design_margins(fd, stages.board_of(fd)[0], latency_s=1e-4, times=rest)
    m_ob = loop_margins.design_margins(ob, stages.board_of(ob)[0], latency_s=1e-4, times=rest)
    exact = loop_margins.design_margins(fd, stages.board_of(fd)[0], latency_s=0.0, times=rest,
                                        estimator=loop_margins.VelocityEstimator("exact"))
    assert m_fd["estimator"]["kind"] == "filtered_difference" and not m_fd["stable"]
    assert m_ob["estimator"]["kind"] == "observer" and m_ob["stable"]
    gain = float(m_ob["multiloop"]["disk_gain_margin_upper_db"])
    assert 0.9 * float(exact["multiloop"]["disk_gain_margin_upper_db"]) < gain


def test_the_observer_is_generated_and_checked_like_the_law(tmp_path):
    """A build with the observer: its C against its twin within the float32 bound at every sample of the
    measured loop, firmware in the loop and the budget with it in the image, no drivers-off."""
    import json

    from verify.driver import pipeline

    # a one-second run moves the observer's operating point (the reference's middle sample) off the design
    # file's: this test is of the generated code and its checks, not of the readiness gates
    path = _arm3_block_with(tmp_path, ['estimator = "observer"', "observer_disturbance = true",
                                       'measured_loop = "report"'])
    pipeline.build(path, tmp_path / "out", duration=1.0, with_plots=False, check_golden=False)
    m = json.loads((tmp_path / "out" / "arm3_block_observer" / "metrics.json").read_text())
    checks = {c["name"]: c for c in m["checks"]}
    assert checks["observer_per_step"]["pass"] and m["measured_loop"]["observer"]["bound"]["max_ratio"] <= 1.0
    assert checks["firmware_in_the_loop"]["pass"] and checks["budget"]["pass"]
    assert m["measured_loop"]["first_drivers_off"] is None
    assert m["loop_margins"]["estimator"]["kind"] == "observer"
    c_dir = tmp_path / "out" / "arm3_block_observer" / "c"
    assert (c_dir / "arm3hb_obs_law.c").exists() and "arm3hb_obs_step(&b->obs" in (c_dir / "arm3hb_board.c").read_text()


def test_a_shorter_build_checks_the_observer_the_full_build_ships(tmp_path):
    """The board is designed over the design's own experiment: a --duration 0.5 build's observer (operating point,
    default torque noise from the reference's torque and the disturbance's RMS, gain) is the full build's, not one
    of its own half-second run."""
    from verify.driver import stages

    path = _arm3_block_with(tmp_path, ['estimator = "observer"'])  # the default torque noise
    full = stages.board_of(stages.prepare(path))[0].observer.extra["observer_design"]
    od = stages.board_of(stages.prepare(path, duration=0.5))[0].observer.extra["observer_design"]
    for a, b in zip(full.operating_point, od.operating_point):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(full.torque_noise, od.torque_noise)
    np.testing.assert_array_equal(full.gain, od.gain)
