"""joint_tracking: its parts (disturbances, start state, checks), its refusals, and every robot law family
on a URDF that is not ours (example-robot-data's UR5) in the closed loop.
"""


import json
import casadi as ca
import numpy as np
import pytest

import plants
import synth
from synth.options import OptionError
from synth.references import waypoints
from verify.loops.controllers import NumpyController
from verify.loops.closed_loop import Trajectory, simulate
from verify.scenarios import joint_tracking as jt
from verify.scenarios import Compared, scenario_module
from verify.checks import tolerances
from tests.foreign_robots import erd_urdf

#: the robot-law families (x = [q, v], r = [q_d, v_d, a_d], u = tau)
ROBOT_FAMILIES = ("pd_feedforward", "hinf_block", "hinf_continuous", "blf", "pid")

#: loop rate of each family on the UR5 (ours). pd_feedforward: with the certified model constants of
#: the UR5's +-2 pi joint box (synth.solvers.model_bounds: 5-17x the sampled maxima within the interval
#: budget) the Kelly gains are Kp ~ 2.3e4 N m/rad, Kv ~ 2600 N m s/rad on every joint, and the wrists
#: weigh ~0.016 kg m^2: the sampled loop is unstable below ~100 kHz (the design's own sampled-data check)
#: hinf_block: seed 000's delta = 0.01 s; at 1 kHz its step divides by delta^2 = 1e-6 (synth/laws/hinf_block.py),
#: and the float32 C then differs from the double numpy step by ~1e-3 of the torque scale (the
#: per-step gate refuses it, measured 1.1e-3 against 1e-4 on this test)
UR5_RATE = {"pd_feedforward": 100000.0, "hinf_block": 100.0, "hinf_continuous": 1000.0, "blf": 1000.0,
            "pid": 1000.0}
#: short windows (s): 100-300 loop samples, about a second of test time per family
UR5_WINDOW = {"pd_feedforward": 0.002, "hinf_block": 0.5, "hinf_continuous": 0.1, "blf": 0.1, "pid": 0.1}
#: a loose tracking bound, rad (ours): PID and BLF have no gravity compensation; on this window their
#: largest error is ~0.005 rad, the model-based laws' ~1e-3 or less
UR5_ERROR_BOUND = 0.05
#: a UR5 pose away from the joint limits and from singularities (rad), and a 0.1 rad move of every joint
UR5_Q0 = [0.0, -1.2, 1.0, -1.0, -1.57, 0.0]


@pytest.fixture(scope="module")
def ur5():
    return plants.load_urdf(erd_urdf("ur_description/urdf/ur5_robot.urdf"))


@pytest.fixture(scope="module")
def arm3():
    return plants.load("arm3")


@pytest.fixture(scope="module")
def arm3_setup(arm3):
    """A slow waypoints reference on arm3 and a hinf_continuous law (cheap to design)."""
    ref = waypoints(arm3, rate_hz=1000.0, positions=[[0.0, 0.5, -1.0], [0.3, 0.8, -0.7]], times=[0, 1.0], hold=0.5)
    fam = synth.family("hinf_continuous")
    design = fam.design(arm3, rate_hz=1000.0)
    return ref, design, fam.law(design)


def _ur5_reference(ur5, rate_hz):
    q0 = np.array(UR5_Q0)
    return waypoints(ur5, rate_hz=rate_hz, positions=[q0.tolist(), (q0 + 0.1).tolist()], times=[0.0, 1.0],
                     hold=0.5)


def _design(family, plant, rate_hz, reference):
    fam = synth.family(family)
    needs_reference = "reference" in getattr(getattr(fam, "OPTIONS", None), "names", ())
    opts = {"reference": reference} if needs_reference or family == "pd_feedforward" else {}
    design = fam.design(plant, rate_hz=rate_hz, **opts)
    return design, fam.law(design)


# ----------------------------------------------------------------------------
# parts

def test_registered():
    assert scenario_module("joint_tracking") is jt


def test_disturbance_kinds_closed_form(arm3):
    t = 0.7
    d, _ = jt.disturbance_torque({"kind": "constant", "torque": [1.0, -2.0, 0.5]}, arm3)
    assert np.array(d(ca.DM(t))).ravel().tolist() == [1.0, -2.0, 0.5]
    d, _ = jt.disturbance_torque({"kind": "sinusoids", "amplitude": 2.0, "frequency": [1.0, 2.0, 0.5],
                                  "phase": 0.3}, arm3)
    want = 2.0 * np.sin(2 * np.pi * np.array([1.0, 2.0, 0.5]) * t + 0.3)
    assert np.allclose(np.array(d(ca.DM(t))).ravel(), want, atol=tolerances.CLOSED_FORM_F64)
    d, text = jt.disturbance_torque({"kind": "steps", "start": [0.5, 1.0], "stop": [0.8, 2.0],
                                     "torque": [[1.0, 0.0, 0.0], [2.0, 2.0, 2.0]]}, arm3)
    for tt, want in ((0.4, [0, 0, 0]), (0.5, [1, 0, 0]), (0.79, [1, 0, 0]), (0.8, [0, 0, 0]), (1.5, [2, 2, 2])):
        assert np.array(d(ca.DM(tt))).ravel().tolist() == want, tt
    assert "[0.5, 0.8) s" in text
    one, _ = jt.disturbance_torque({"kind": "steps", "start": [0.5], "stop": [0.8], "torque": [3.0]}, arm3)
    assert np.array(one(ca.DM(0.6))).ravel().tolist() == [3.0, 3.0, 3.0]
    # symbolic time (as inside the integrator)
    ts = ca.SX.sym("t")
    assert ca.Function("d", [ts], [d(ts)])(1.5).full().ravel().tolist() == [2, 2, 2]
    assert jt.disturbance_torque({"kind": "none"}, arm3)[0] is None


def test_disturbance_refusals(arm3):
    with pytest.raises(OptionError, match="disturbance kind 'wind'"):
        jt.disturbance_torque({"kind": "wind"}, arm3)
    with pytest.raises(OptionError, match="'torque' is required"):
        jt.disturbance_torque({"kind": "constant"}, arm3)
    with pytest.raises(ValueError, match="window 0 stops at 0.5 s, not after its start 1"):
        jt.disturbance_torque({"kind": "steps", "start": [1.0], "stop": [0.5], "torque": [1.0]}, arm3)
    with pytest.raises(ValueError, match="2 starts, 2 stops and 1 torque rows"):
        jt.disturbance_torque({"kind": "steps", "start": [0, 1], "stop": [0.5, 2], "torque": [[1, 1, 1]]}, arm3)
    with pytest.raises(ValueError, match="disturbance torque has 2 entries"):
        jt.disturbance_torque({"kind": "constant", "torque": [1.0, 2.0]}, arm3)


def test_scenario_wires_offset_and_disturbance(arm3, arm3_setup):
    ref, design, law = arm3_setup
    sc = jt.make(arm3, law, design, reference=ref, duration=0.2, initial_offset=[0.01, 0.0, -0.02],
                 disturbance={"kind": "constant", "torque": 0.5})
    assert np.allclose(sc.x0, np.concatenate([ref.sample(0)[0] + [0.01, 0.0, -0.02], ref.sample(0)[1]]))
    assert sc.n_steps() == 200
    assert sc.disturbance(0.1).tolist() == [0.5, 0.5, 0.5]
    assert np.allclose(sc.reference(0.6), ref.r(0.6))


def test_make_refusals(arm3, arm3_setup):
    ref, design, law = arm3_setup
    with pytest.raises(ValueError, match="needs the design file's \\[reference\\]"):
        jt.make(arm3, law, design, reference=None)
    with pytest.raises(ValueError, match="longer than the reference"):
        jt.make(arm3, law, design, reference=ref, duration=5.0)
    with pytest.raises(ValueError, match="start position of joint 'shoulder'"):
        jt.make(arm3, law, design, reference=ref, initial_offset=[0.0, 3.0, 0.0])
    with pytest.raises(OptionError, match="unknown option"):
        jt.make(arm3, law, design, reference=ref, duraton=1.0)
    with pytest.raises(OptionError, match="'substeps'"):
        jt.make(arm3, law, design, reference=ref, substeps=0)
    # the limits are reported instead of gated only with a stated reason, and a reason only with "report"
    with pytest.raises(OptionError, match="joint_range = 'report' needs joint_range_reason"):
        jt.make(arm3, law, design, reference=ref, joint_range="report")
    with pytest.raises(OptionError, match="joint_range_reason is given but joint_range = 'check'"):
        jt.make(arm3, law, design, reference=ref, joint_range_reason="Fig. 8")
    with pytest.raises(OptionError, match="'joint_range'"):
        jt.make(arm3, law, design, reference=ref, joint_range="ignore")
    with pytest.raises(ValueError, match="is for fixed-base URDF robots"):
        jt.make(plants.load("cart_table", dt=0.01, zc=0.8), law, design, reference=ref)
    arm2_law = synth.family("hinf_continuous").law(synth.family("hinf_continuous").design(plants.load("arm2"),
                                                                                           rate_hz=1000.0))
    with pytest.raises(ValueError, match="nx = 4, nr = 6, nu = 2; a robot law for arm3 has x = \\[q, v\\] \\(6\\)"):
        jt.make(arm3, arm2_law, design, reference=ref)


def _fake_run(arm3, q_path, v_path, period=0.01):
    """A Trajectory whose states are given (N + 1 rows), with q_d = 0."""
    x = np.column_stack([q_path, v_path])
    N = len(x) - 1
    return Trajectory(t=np.arange(N) * period, x=x, y=x[:-1], r=np.zeros((N, 9)), u=np.zeros((N, 3)),
                      status=np.zeros(N, dtype=int), desired=np.zeros((N, 3)), output=x[:-1, :3],
                      disturbance=np.zeros((N, 3)), period=period)


def test_limit_and_error_checks_on_given_runs(arm3):
    """A state outside the range (or above the velocity limit) fails its check, with its figures."""
    q = np.zeros((11, 3))
    v = np.zeros((11, 3))
    inside = _fake_run(arm3, q, v)
    q_bad = q.copy()
    q_bad[7, 2] = -3.4  # elbow below -3.3 at t = 0.07 s
    v_bad = v.copy()
    v_bad[10, 0] = 9.0  # yaw above 8 rad/s at the last state, t = 0.1 s
    outside = _fake_run(arm3, q_bad, v_bad)
    checks = {c.name: c for c in jt.limit_checks({"numpy": inside, "generated_c": outside}, arm3)}
    assert checks["joint_range (numpy)"].passed and checks["velocity_limit (numpy)"].passed
    rng = checks["joint_range (generated_c)"]
    assert not rng.passed and "joint 'elbow' position peaks at -3.4 at t = 0.07 s" in rng.figures
    vel = checks["velocity_limit (generated_c)"]
    assert not vel.passed and "joint 'yaw' velocity peaks at 9 at t = 0.1 s" in vel.figures
    assert checks["torque_limit (generated_c)"].passed
    # the design file states the excursion as a paper's behaviour: reported, with the reason, not gated
    rep = {c.name: c for c in jt.limit_checks({"generated_c": outside}, arm3, mode="report", reason="Fig. 8")}
    assert rep["joint_range (generated_c)"].passed
    assert rep["joint_range (generated_c)"].figures.startswith("reported, not gated (design file: joint_range = "
                                                               "'report': Fig. 8)")
    m = jt.run_figures(outside, arm3, 0.0)
    assert m["range_violations"] == 1 and m["velocity_violations"] == 1
    # tracking error: |q_d - q| = 3.4 on the elbow at t = 0.07 s, after settle_time 0.05 s
    (c,) = jt.error_bound_checks({"numpy": outside}, arm3, 0.05, np.full(3, 0.1))
    assert not c.passed and "'elbow': 3.4 against 0.1" in c.figures
    (c,) = jt.error_bound_checks({"numpy": outside}, arm3, 0.08, np.full(3, 0.1))
    assert c.passed
    assert jt.error_bound_checks({"numpy": outside}, arm3, 0.0, None) == []


def test_hooks_on_a_closed_loop_run(arm3, arm3_setup, tmp_path):
    """Metrics, report lines, checks and the plot of a short arm3 run under a step disturbance."""
    ref, design, law = arm3_setup
    sc = jt.make(arm3, law, design, reference=ref, duration=0.3, substeps=4, error_bound=0.05,
                 disturbance={"kind": "steps", "start": [0.1], "stop": [0.2], "torque": [[0.5, 0.0, 0.0]]})
    run = simulate(sc, NumpyController(law))
    runs = {"numpy": run}
    metrics = sc.extra_metrics(runs, None)
    e = np.abs(run.desired - run.x[:-1, :3])
    assert metrics["numpy"]["max_abs_error"]["yaw"] == pytest.approx(e[:, 0].max())
    assert metrics["numpy"]["worst_max_abs_error"] == pytest.approx(e.max())
    assert all(c.passed for c in sc.checks(runs, metrics))
    assert any("yaw" in line for line in sc.extra_report(metrics))
    assert sc.extra_plots(runs, None, tmp_path) == ["joint_tracking.png"]
    assert (tmp_path / "joint_tracking.png").stat().st_size > 0
    assert run.disturbance[150].tolist() == [0.5, 0.0, 0.0]
    # a compared design's run (here: the same run) gets its own figures and report columns
    compared = Compared("other_design", "hinf_continuous", law, design, run)
    with_cmp = sc.extra_metrics(runs, compared)
    assert with_cmp["compared"]["design"] == "other_design"
    assert with_cmp["compared"]["rms_error"] == metrics["numpy"]["rms_error"]
    assert "RMS error (compared)" in sc.extra_report(with_cmp)[0]


# ----------------------------------------------------------------------------
# any robot law on a robot that is not ours, through the whole pipeline

UR5_DESIGN = """
title = "UR5 {family} (test)"
[plant]
urdf = "{urdf}"
[reference]
kind = "waypoints"
positions = [{q0}, {q1}]
times = [0.0, 1.0]
hold = 0.5
[law]
family = "{family}"
rate_hz = {rate}
[scenario]
kind = "joint_tracking"
substeps = {substeps}
initial_offset = 0.002
error_bound = {bound}
disturbance = {{ kind = "sinusoids", amplitude = 0.5, frequency = 2.0 }}
[codegen]
prefix = "ur5{short}"
target = {target}
{board}"""


@pytest.mark.parametrize("family", ROBOT_FAMILIES)
def test_every_robot_family_builds_on_ur5(family, tmp_path):
    """A design file with example-robot-data's UR5 and each robot law family: the pipeline designs it,
    generates and builds the C, runs both loops in joint_tracking, and every check passes."""

    from verify.driver.pipeline import build

    urdf = erd_urdf("ur_description/urdf/ur5_robot.urdf")
    rate = UR5_RATE[family]
    q0 = np.array(UR5_Q0)
    p = tmp_path / f"ur5_{family}.toml"
    p.write_text(UR5_DESIGN.format(family=family, urdf=urdf, q0=q0.tolist(), q1=(q0 + 0.1).tolist(), rate=rate,
                                   substeps=1 if rate > 5000 else 5, bound=UR5_ERROR_BOUND, short=family[:4],
                                   # host builds only (for time): the target build of every design file is in
                                   # tests/test_designs.py
                                   target="false",
                                   # the 100 Hz Block Control law does not survive the firmware's one sample of
                                   # delay on the UR5 (drivers off at sample 17): its measured loop is reported
                                   board='[board]\nmeasured_loop = "report"\n' if family == "hinf_block" else ""))
    out = build(p, tmp_path / "build", duration=UR5_WINDOW[family], with_plots=False)
    m = json.loads((out / "metrics.json").read_text())
    names = [c["name"] for c in m["checks"]]
    assert m["verification"] == "pass" and "per_step" in names
    assert {"joint_range (generated_c)", "velocity_limit (generated_c)", "tracking_error (generated_c)"} <= set(names)
    assert m["tracking"]["generated_c"]["samples"] == round(UR5_WINDOW[family] * rate)
