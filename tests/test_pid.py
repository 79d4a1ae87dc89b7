"""PID baseline of seed 003: options, tuning, anti-windup, the step.

Independent checks: the closed-loop polynomial against (s + omega)^3
(numpy), the inertia against Pinocchio's crba, the back-calculation
equilibrium in closed form, and the CasADi step against the numpy step.
The closed loop in the seed 003 experiment is in test_seed003.py.
"""

import numpy as np
import pytest

import plants
from plants.reference import PinocchioDynamics
from synth.laws import pid
from synth.options import OptionError
from verify.checks import tolerances

RATE = 1000.0

#: round-off only: the CasADi and numpy steps are the same affine formula in
#: double, and the gains are closed-form products of omega and M_ii
#: (~1e-15 relative)
STEP_REL = 1e-12

#: the back-calculation integral after ~35 tracking times (3 s, Tt ~ 0.09 s)
#: is within exp(-35) ~ 1e-15 of its equilibrium, plus the round-off of 3000
#: Euler steps; 1e-6 relative
EQUILIBRIUM_REL = 1e-6


@pytest.fixture(scope="module")
def plant():
    return plants.load("biped6")


@pytest.fixture(scope="module")
def design(plant):
    """Per-joint gains (gain_shape "joint", designs/biped6_pid.toml's): the closed forms below are per joint."""
    return pid.design(plant, rate_hz=RATE, gain_shape="joint")


@pytest.fixture(scope="module")
def law(design):
    return pid.law(design)


def test_tuning_places_triple_pole(design, plant):
    q_mid = 0.5 * (plant.q_min + plant.q_max)
    m = np.diag(PinocchioDynamics(plant).M(q_mid))
    assert np.allclose(design.inertia, m, rtol=tolerances.MODEL_REL_F64)
    w = design.omega
    for i in range(plant.nq):
        got = np.array([m[i], design.Kd[i, i], design.Kp[i, i], design.Ki[i, i]]) / m[i]
        assert np.allclose(got, np.poly([-w, -w, -w]), rtol=STEP_REL)  # Kd/m, Kp/m, Ki/m in closed form
    assert np.allclose(design.Tt, np.sqrt(3.0) / w)


def test_step_matches_numpy_step(law):
    rng = np.random.default_rng(2)
    for _ in range(50):
        x = rng.standard_normal(12)
        r = rng.standard_normal(18)
        z = rng.standard_normal(6) * rng.choice([0.01, 1.0, 100.0])
        u_c, z_c = law.evaluate(x, r, z)
        u_r, z_r = law.numpy_step(x, r, z)
        assert np.allclose(u_c, u_r, rtol=STEP_REL, atol=STEP_REL * max(1.0, np.abs(u_r).max()))
        assert np.allclose(z_c, z_r, rtol=STEP_REL, atol=STEP_REL * max(1.0, np.abs(z_r).max()))


def test_back_calculation_equilibrium(design, law):
    # a constant error large enough to saturate: with back-calculation the
    # integral settles where z' = e + (u_max - u)/(Ki Tt) = 0, i.e.
    # z* = (u_max - Kp e + Ki Tt e) / Ki; without it, it grows without bound
    e = 0.5
    x = np.zeros(12)
    r = np.r_[np.full(6, e), np.zeros(12)]
    z = np.zeros(6)
    for _ in range(3000):
        _, z = law.evaluate(x, r, z)
    kp, ki = np.diag(design.Kp), np.diag(design.Ki)
    z_star = (design.u_max - kp * e + ki * design.Tt * e) / ki
    assert np.allclose(z, z_star, rtol=EQUILIBRIUM_REL)
    law_nw = pid.law(pid.design(design.plant, rate_hz=RATE, anti_windup=False, gain_shape="joint"))
    z = np.zeros(6)
    for _ in range(2000):
        _, z = law_nw.evaluate(x, r, z)
    assert np.allclose(z, 2000 * e / RATE)


@pytest.mark.parametrize("options, key", [
    ({"omega": -1.0}, "omega"),
    ({"omega": 0.0}, "omega"),
    ({"omega": 500.0}, "omega"),            # omega T = 0.5 > 0.2 at 1 kHz
    ({"anti_windup": "false"}, "anti_windup"),  # the string is not a bool
    ({"anti_windup": 0}, "anti_windup"),
])
def test_bad_option_is_refused_naming_the_key(plant, options, key):
    with pytest.raises(OptionError) as exc:
        pid.design(plant, rate_hz=RATE, **options)
    assert exc.value.key == key


def test_unknown_option_is_refused(plant):
    with pytest.raises(OptionError, match="kp"):
        pid.design(plant, rate_hz=RATE, kp=1.0)
    with pytest.raises(OptionError, match="too fast"):
        pid.design(plant, rate_hz=RATE, omega=500.0)


def test_default_omega_keeps_the_coupled_loops_fastest_pole_at_the_board_filter(plant):
    """sigma_max against the poles of the closed loop itself: the state matrix of M dde = -Kp e - Kd de - Ki z,
    z' = e (linearised at mid-range, written here) has its fastest pole at omega sigma_max; the default omega
    puts it at the default board's velocity filter corner (verify.board.table's divisor), capped at 20 rad/s; a
    diagonal M gives sigma_max = 1 (the triple pole)."""
    from plants.model import configuration_box
    from verify.board.table import DEFAULT_CUTOFF_DIVISOR

    assert pid.ESTIMATOR_CUTOFF_DIVISOR == DEFAULT_CUTOFF_DIVISOR
    M = PinocchioDynamics(plant).M(0.5 * np.add(*configuration_box(plant)))
    n = plant.nq
    d = pid.design(plant, rate_hz=RATE, omega=7.0, gain_shape="joint")
    Z, I, W = np.zeros((n, n)), np.eye(n), np.linalg.inv(M)
    A = np.block([[Z, I, Z], [-W @ d.Kp, -W @ d.Kd, -W @ d.Ki], [I, Z, Z]])
    fastest = np.abs(np.linalg.eigvals(A)).max()
    assert fastest == pytest.approx(7.0 * pid.coupled_pole_ratio(M), rel=1e-6)
    w_est = 2 * np.pi * RATE / DEFAULT_CUTOFF_DIVISOR
    assert pid.default_omega(RATE, M) == pytest.approx(min(20.0, w_est / pid.coupled_pole_ratio(M)), rel=1e-12)
    # a triple root: eigenvalues of its Jordan block are found to ~ eps^(1/3) ~ 6e-6
    assert pid.coupled_pole_ratio(np.diag([1.0, 0.01, 3.0])) == pytest.approx(1.0, rel=1e-4)
    assert pid.default_omega(RATE, np.diag([1.0, 0.01, 3.0])) == 20.0  # w_est = 314 rad/s: the cap


def test_gravity_sag_beyond_the_joint_range_is_refused_naming_omega():
    """A joint whose gravity torque at mid-range sags it, before the integral acts, by more than half its half
    range (the peak of d / (m (s + omega)^3), 2 e^-2 d / (m omega^2)) is refused, naming the joint and omega."""
    from synth.errors import DesignError
    from tests.foreign_robots import erd_urdf

    so101 = plants.load_urdf(erd_urdf("so_arm_description/urdf/so101.urdf"))
    with pytest.raises(DesignError, match=r"joint '.*' would sag .* The limit: omega = .* raise omega"):
        pid.design(so101, rate_hz=RATE, gain_shape="joint")
    t = np.linspace(0.0, 5.0, 200001)  # the sag formula against the impulse response t^2 e^{-t} / 2 (omega = m = 1)
    assert np.max(t ** 2 * np.exp(-t) / 2) == pytest.approx(2 * np.exp(-2.0), rel=1e-6)


def test_inertia_matrix_gains_give_every_mode_the_triple_pole():
    """Default gain_shape "inertia_matrix": Kp = 3 omega^2 M(q_mid) (M from Pinocchio's crba), so the loop
    linearised there, M s^3 + Kd s^2 + Kp s + Ki, has all 3n poles at -omega (a triple root of each mode:
    found to ~eps^(1/3)), where per-joint gains on the SO-101 (whose wrist and gripper are coupled) put the
    fastest pole at omega sigma_max; its default omega then reaches the 20 rad/s cap and the gripper's
    gravity sag is within the range (per-joint: refused)."""
    import pinocchio as pin
    from plants.model import configuration_box
    from tests.foreign_robots import erd_urdf

    so101 = plants.load_urdf(erd_urdf("so_arm_description/urdf/so101.urdf"))
    q_mid = 0.5 * np.add(*configuration_box(so101))
    M = pin.crba(so101.pin_model, so101.pin_model.createData(), q_mid)
    M = np.triu(M) + np.triu(M, 1).T
    d = pid.design(so101, rate_hz=RATE)
    assert d.gain_shape == "inertia_matrix" and d.omega == pid.OMEGA_CAP
    np.testing.assert_allclose(d.Kp, 3 * d.omega ** 2 * M, rtol=1e-9, atol=1e-12 * np.abs(d.Kp).max())
    n = so101.nq
    Z, I, W = np.zeros((n, n)), np.eye(n), np.linalg.inv(M)
    A = np.block([[Z, I, Z], [-W @ d.Kp, -W @ d.Kd, -W @ d.Ki], [I, Z, Z]])
    np.testing.assert_allclose(np.linalg.eigvals(A), -d.omega, rtol=1e-4)
    assert pid.coupled_pole_ratio(M) > 5.0  # per-joint gains: a mode far faster than omega


def test_inertia_matrix_integral_stays_in_its_range_under_saturation():
    """The z range of coupled gains (module docstring, "Range of z": y = Ki z boxed, mapped back by Ki^-1):
    driven by errors at the joint range's ends and velocity errors at twice the limits, with the output
    saturated, z never leaves it; and the CasADi step agrees with the numpy step."""
    from tests.foreign_robots import erd_urdf

    so101 = plants.load_urdf(erd_urdf("so_arm_description/urdf/so101.urdf"))
    law = pid.law(pid.design(so101, rate_hz=RATE))
    n = so101.nq
    rng = np.random.default_rng(3)
    lo, hi, vmax = np.asarray(so101.q_min), np.asarray(so101.q_max), np.asarray(so101.v_max)
    z = np.zeros(n)
    for k in range(20000):
        if k % 500 == 0:  # a new worst-case corner every half second
            q, qd = np.where(rng.random(n) < 0.5, lo, hi), np.where(rng.random(n) < 0.5, lo, hi)
            v, vd = vmax * rng.choice([-1, 1], n), vmax * rng.choice([-1, 1], n)
        x, r = np.r_[q, v], np.r_[qd, vd, np.zeros(n)]
        u_c, z_c = law.evaluate(x, r, z)
        u_r, z_r = law.numpy_step(x, r, z)
        assert np.allclose(z_c, z_r, rtol=STEP_REL, atol=STEP_REL * max(1.0, np.abs(z_r).max()))
        z = np.asarray(z_r)
        assert law.z_in_range(z), (k, z, law.z_min, law.z_max)
