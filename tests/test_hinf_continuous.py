"""The continuous-time H-infinity comparison law (seed 000 Section 6 stand-in).

The certificate is checked independently: with Pinocchio's forward
dynamics for the closed loop and a finite-difference dM/dt, the storage
V = s'Ms/2 satisfies the dissipation (HJI) inequality
dV/dt + rho^2 |s|^2 / 2 - gamma^2 |w|^2 / 2 <= 0 at random states and
disturbances, including the worst case w = s / gamma^2.
"""

import numpy as np
import pytest

import plants
from plants.reference import PinocchioDynamics
from synth.errors import DesignError
from synth.laws import hinf_continuous as hc
from synth.options import OptionError

#: CasADi step vs numpy_step, double precision (same equations, other order)
STEP_REL_F64 = 1e-9
#: finite-difference step for dM/dt along v (central difference: error ~h^2
#: times the third derivative of M, rounding ~eps/h; 1e-6 balances both at ~1e-10)
FD_STEP = 1e-6
#: the dissipation inequality's left side may exceed 0 only by the
#: finite-difference error of dM/dt times |s|^2 (~1e-9 at these states)
DISSIPATION_SLACK = 1e-6


@pytest.fixture(scope="module")
def arm3():
    return plants.load("arm3")


def test_step_equals_reference(arm3):
    law = hc.law(hc.design(arm3, rate_hz=100.0))
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, v = arm3.random_state(rng)
        r = np.r_[rng.uniform(arm3.q_min, arm3.q_max), rng.normal(size=6)]
        u, _ = law.evaluate(np.r_[q, v], r, np.zeros(0))
        u_ref, _ = law.numpy_step(np.r_[q, v], r, np.zeros(0))
        assert np.abs(u - u_ref).max() <= STEP_REL_F64 * max(1.0, np.abs(u_ref).max())


def test_dissipation_inequality_holds(arm3):
    d = hc.design(arm3, rate_hz=100.0)
    law = hc.law(d)
    dyn = PinocchioDynamics(arm3)
    rng = np.random.default_rng(2)
    h = FD_STEP
    worst = -np.inf
    for k in range(40):
        q, v = arm3.random_state(rng, v_scale=0.3)
        qd, vd, ad = rng.uniform(arm3.q_min, arm3.q_max), rng.normal(size=3), rng.normal(size=3)
        tau, _ = law.numpy_step(np.r_[q, v], np.r_[qd, vd, ad], np.zeros(0))
        s = (v - vd) + d.lam * (q - qd)
        w = s / d.gamma**2 if k % 2 else rng.normal(size=3) * 3
        qdd = dyn.aba(q, v, tau + w)
        sdot = (qdd - ad) + d.lam * (v - vd)
        Mdot = (dyn.M(q + h * v) - dyn.M(q - h * v)) / (2 * h)
        Vdot = s @ dyn.M(q) @ sdot + 0.5 * s @ Mdot @ s
        lhs = Vdot + 0.5 * d.rho**2 * s @ s - 0.5 * d.gamma**2 * w @ w
        # the derivation leaves -k_s s'Ms <= 0 on the right
        worst = max(worst, lhs + d.k_s * s @ dyn.M(q) @ s)
    assert worst <= DISSIPATION_SLACK


@pytest.mark.parametrize("options,key", [({"gamma": -1.0}, "gamma"), ({"rho": 0.0}, "rho"),
                                         ({"lam": float("nan")}, "lam"), ({"k_s": True}, "k_s")])
def test_bad_options_are_refused_naming_the_key(arm3, options, key):
    with pytest.raises(OptionError, match=f"'{key}'") as err:
        hc.design(arm3, rate_hz=100.0, **options)
    assert err.value.key == key


def test_unknown_option_and_slow_rate(arm3):
    with pytest.raises(OptionError, match=r"unknown option\(s\) \['kp'\]"):
        hc.design(arm3, rate_hz=100.0, kp=3.0)
    # (lam + k_s) / rate = 30 / 20 > 0.5
    with pytest.raises(DesignError, match="rate_hz"):
        hc.design(arm3, rate_hz=20.0)


def test_default_weights_keep_the_damping_floor_within_the_lightest_joint():
    """Unset gamma and rho on a robot with a light distal link (the TriFinger finger): kappa / m_light is at most
    half the default board's velocity filter corner (verify.board.table's divisor), with m_light recomputed here from
    Pinocchio's crba at the design's configurations; on biped6 (heavy links) the seed-level 3.2 and 0.1 stay."""
    from plants.model import configuration_box
    from plants.reference import PinocchioDynamics
    from synth.laws import hinf_continuous as hc
    from tests.foreign_robots import erd_urdf
    from verify.board.table import DEFAULT_CUTOFF_DIVISOR

    assert hc.ESTIMATOR_CUTOFF_DIVISOR == DEFAULT_CUTOFF_DIVISOR
    finger = plants.load_urdf(erd_urdf("finger_edu_description/robots/finger_edu.urdf"))
    lo, hi = configuration_box(finger)
    qs = np.vstack([0.5 * (lo + hi), np.random.default_rng(0).uniform(lo, hi, (hc.LIGHT_SAMPLES, finger.nq))])
    dyn = PinocchioDynamics(finger)
    m_light = min(1.0 / np.diag(np.linalg.inv(dyn.M(q))).max() for q in qs)
    assert hc.lightest_inertia(finger) == pytest.approx(m_light, rel=1e-9)
    d = hc.design(finger, rate_hz=1000.0)
    w_est = 2 * np.pi * 1000.0 / DEFAULT_CUTOFF_DIVISOR
    assert d.kappa / m_light <= 0.5 * w_est * (1 + 1e-9)
    assert d.gamma > 3.2  # the seed level does not fit this robot
    assert hc.design(finger, rate_hz=1000.0, gamma=3.2, rho=0.1).kappa == pytest.approx(1 / (2 * 3.2 ** 2) + 0.005)
    seed = hc.design(plants.load("biped6"), rate_hz=1000.0, lam=20.0, k_s=60.0)
    assert (seed.gamma, seed.rho) == (3.2, 0.1)
