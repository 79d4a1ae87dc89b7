"""Seed 002: gain checks against the Kelly bounds, the sampled-data check, option refusals, the law vs numpy_step.

The model bounds themselves are tested in tests/test_model_bounds.py.
"""

import numpy as np
import pytest
from scipy.signal import cont2discrete

import plants
from synth.laws import pd_feedforward as pdf
from synth import references
from synth.errors import DesignError
from synth.options import OptionError
from verify import tolerances

@pytest.fixture(scope="module")
def arm2():
    return plants.load("arm2")


@pytest.fixture(scope="module")
def circle(arm2):
    return references.circle(arm2, rate_hz=1000.0, center=(0.2, 0.2), radius=0.073, turns_per_second=2.0, duration=1.0)


def test_chosen_gains_satisfy_both_bounds(arm2, circle):
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle)
    kp = np.diag(d.Kp).min()
    assert kp > d.k_h
    v, a = (s * (1.0 + pdf.OPTIONS["sup_headroom"].default) for s in circle.sup_norms(1000.0))
    assert (d.v_sup, d.a_sup) == pytest.approx((v, a), rel=1e-12)  # the reference's, with the headroom
    assert d.k_h == pytest.approx(d.bounds.k_M * a + d.bounds.k_C2 * v ** 2 + d.bounds.k_g)
    assert np.diag(d.Kv).min() > d.kv_min
    # the certificate inequality itself, recomputed here at the design's eps
    s = kp - d.k_h
    kvd = np.diag(d.Kv)
    bb = d.k_h + d.eps * (2 * d.bounds.k_C1 * v + kvd.max())
    assert 4 * d.eps * s * (kvd.min() - d.bounds.k_C1 * v - d.eps * d.bounds.m_max) > bb ** 2
    assert d.eps < np.sqrt(kp * d.bounds.m_min) / d.bounds.m_max


def test_kp_below_uniqueness_bound_is_an_error(arm2, circle):
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle)
    with pytest.raises(DesignError, match="equilibrium-uniqueness bound"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=0.9 * d.k_h, kv=50.0)


def test_kv_below_stability_bound_is_an_error(arm2, circle):
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=100.0, kv=20.0)
    with pytest.raises(DesignError, match="not certified locally exponentially stable"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=100.0, kv=0.5 * d.kv_min)


def test_kp_without_any_certified_kv_is_an_error(arm2, circle):
    """Between k_h and 2 k_h no Kv passes the Lyapunov test (the margin's maximum over kv is negative)."""
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle)
    with pytest.raises(DesignError, match="no Kv = kv I passes"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=1.5 * d.k_h)


def test_sampled_check_against_scipy_zoh(arm2, circle):
    """The spectral radius of the design equals that of SciPy's ZOH discretization of the linearized
    error loop, M(q_d) dde = -u, u = Kp e + Kv de held; too stiff a Kv at 1 kHz is refused."""
    T = 1e-3
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=100.0, kv=30.0, check_sampled=False)
    n = arm2.nq
    rho = 0.0
    for t in np.linspace(0.0, circle.duration, pdf.SAMPLED_CHECK_TIMES):
        W = np.linalg.inv(np.array(arm2.mass_matrix(circle.sample(t)[0])))
        A = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
        B = np.vstack([np.zeros((n, n)), -W])
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(2 * n), np.zeros((2 * n, n))), T, method="zoh")
        K = np.hstack([d.Kp, d.Kv])
        rho = max(rho, np.abs(np.linalg.eigvals(Ad + Bd @ K)).max())
    assert d.rho_sampled == pytest.approx(rho, rel=tolerances.MODEL_REL_F64)
    assert rho > 1.0
    with pytest.raises(DesignError, match="sampled at 1000 Hz is unstable"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=100.0, kv=30.0)
    assert pdf.design(arm2, rate_hz=1000.0, reference=circle).rho_sampled < 1.0


def test_bad_gain_shape(arm2, circle):
    with pytest.raises(ValueError, match="kp must be one positive number or 2"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, kp=[1.0, 2.0, 3.0], kv=1.0)


@pytest.mark.parametrize("options, key", [
    ({"bandwidth": -30.0}, "bandwidth"), ({"bandwidth": float("nan")}, "bandwidth"),
    ({"bandwidth": "30"}, "bandwidth"), ({"kp": [100.0, -1.0]}, "kp"), ({"kv": 0.0}, "kv"),
    ({"kp_factor": 1.0}, "kp_factor"), ({"check_sampled": "false"}, "check_sampled"),
    ({"zeta": float("inf")}, "zeta"),
])
def test_schema_refuses_bad_values(arm2, circle, options, key):
    with pytest.raises(OptionError, match=repr(key)) as info:
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **options)
    assert info.value.key == key


def test_schema_refuses_unknown_and_missing(arm2, circle):
    with pytest.raises(OptionError, match="kd"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, kd=3.0)
    with pytest.raises(OptionError, match="'reference' is required"):
        pdf.design(arm2, rate_hz=1000.0)
    with pytest.raises(OptionError, match="rate_hz"):
        pdf.design(arm2, rate_hz=-1.0, reference=circle)


def test_law_matches_numpy_step(arm2, circle):
    """CasADi step (RNEA feedforward) == numpy_step (Pinocchio M, C, g as printed), random states."""
    law = pdf.law(pdf.design(arm2, rate_hz=1000.0, reference=circle))
    rng = np.random.default_rng(21)
    for _ in range(200):
        q, v = arm2.random_state(rng)
        r = circle.r(rng.uniform(0, 1))
        x = np.concatenate([q, v])
        u1, _ = law.evaluate(x, r, law.z0)
        u2, _ = law.numpy_step(x, r, law.z0)
        assert np.allclose(u1, u2, rtol=tolerances.MODEL_REL_F64, atol=tolerances.MODEL_REL_F64)


def test_feedforward_is_inverse_dynamics_on_the_trajectory(arm2, circle):
    """On the trajectory (e = de = 0) tau equals the plant's inverse dynamics (Pinocchio rnea)."""
    from plants.reference import PinocchioDynamics

    law = pdf.law(pdf.design(arm2, rate_hz=1000.0, reference=circle))
    ref = PinocchioDynamics(arm2)
    for t in np.linspace(0, 1, 11):
        qd, vd, ad = circle.sample(t)
        u, _ = law.evaluate(np.concatenate([qd, vd]), np.concatenate([qd, vd, ad]), law.z0)
        assert np.allclose(u, ref.rnea(qd, vd, ad), atol=tolerances.MODEL_REL_F64)
