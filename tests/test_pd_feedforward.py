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
from verify.checks import tolerances

#: seed 002's reading (Kp = kp I, the textbook's constants): the tests of the Kelly arithmetic use it; the
#: default coordinates and norms are tested apart (test_inertia_coordinates_*)
SEED = dict(gain_shape="scalar", bound_norms="entrywise")

@pytest.fixture(scope="module")
def arm2():
    return plants.load("arm2")


@pytest.fixture(scope="module")
def circle(arm2):
    return references.circle(arm2, rate_hz=1000.0, center=(0.2, 0.2), radius=0.073, turns_per_second=2.0, duration=1.0)


def test_chosen_gains_satisfy_both_bounds(arm2, circle):
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED)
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
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED)
    with pytest.raises(DesignError, match="equilibrium-uniqueness bound"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=0.9 * d.k_h, kv=50.0)


def test_kv_below_stability_bound_is_an_error(arm2, circle):
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=100.0, kv=20.0)
    with pytest.raises(DesignError, match="not certified locally exponentially stable"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=100.0, kv=0.5 * d.kv_min)


def test_kp_without_any_certified_kv_is_an_error(arm2, circle):
    """Between k_h and 2 k_h no Kv passes the Lyapunov test (the margin's maximum over kv is negative)."""
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED)
    with pytest.raises(DesignError, match="no Kv = kv I passes"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=1.5 * d.k_h)


def test_sampled_check_against_scipy_zoh(arm2, circle):
    """The spectral radius of the design equals that of SciPy's ZOH discretization of the linearized
    error loop, M(q_d) dde = -u, u = Kp e + Kv de held; too stiff a Kv at 1 kHz is refused."""
    T = 1e-3
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=100.0, kv=30.0, check_sampled=False)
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
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=100.0, kv=30.0)
    assert pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED).rho_sampled < 1.0


def test_bad_gain_shape(arm2, circle):
    with pytest.raises(ValueError, match="kp must be one positive number or 2"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kp=[1.0, 2.0, 3.0], kv=1.0)


@pytest.mark.parametrize("options, key", [
    ({"bandwidth": -30.0}, "bandwidth"), ({"bandwidth": float("nan")}, "bandwidth"),
    ({"bandwidth": "30"}, "bandwidth"), ({"kp": [100.0, -1.0]}, "kp"), ({"kv": 0.0}, "kv"),
    ({"kp_factor": 1.0}, "kp_factor"), ({"check_sampled": "false"}, "check_sampled"),
    ({"zeta": float("inf")}, "zeta"),
])
def test_schema_refuses_bad_values(arm2, circle, options, key):
    with pytest.raises(OptionError, match=repr(key)) as info:
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, **options)
    assert info.value.key == key


def test_schema_refuses_unknown_and_missing(arm2, circle):
    with pytest.raises(OptionError, match="kd"):
        pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, kd=3.0)
    with pytest.raises(OptionError, match="'reference' is required"):
        pdf.design(arm2, rate_hz=1000.0, **SEED)
    with pytest.raises(OptionError, match="rate_hz"):
        pdf.design(arm2, rate_hz=-1.0, reference=circle)


def test_law_matches_numpy_step(arm2, circle):
    """CasADi step (RNEA feedforward) == numpy_step (Pinocchio M, C, g as printed), random states."""
    law = pdf.law(pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED))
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

    law = pdf.law(pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED))
    ref = PinocchioDynamics(arm2)
    for t in np.linspace(0, 1, 11):
        qd, vd, ad = circle.sample(t)
        u, _ = law.evaluate(np.concatenate([qd, vd]), np.concatenate([qd, vd, ad]), law.z0)
        assert np.allclose(u, ref.rnea(qd, vd, ad), atol=tolerances.MODEL_REL_F64)


def test_default_box_is_the_reference_range_plus_the_margin(arm2, circle):
    """Default box_margin: the constants are certified over the circle's joint range widened by 0.1 rad (cut to
    the joint box), gains no larger than over the whole joint box (box_margin < 0, seed 002's reading), and the
    certificate is negative for a q outside that box while the whole-box design's is not."""
    from synth.solvers.model_bounds import reference_box

    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED)
    whole = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, box_margin=-1.0)
    lo, hi = reference_box(arm2, circle, 1000.0, 0.1)
    Q = circle.samples(np.arange(1001) / 1000.0)[0]
    np.testing.assert_allclose(lo, np.maximum(Q.min(axis=0) - 0.1, arm2.q_min), atol=1e-12)
    np.testing.assert_allclose(hi, np.minimum(Q.max(axis=0) + 0.1, arm2.q_max), atol=1e-12)
    np.testing.assert_array_equal(d.box_lo, lo)
    np.testing.assert_array_equal(whole.box_lo, arm2.q_min)
    assert d.k_h <= whole.k_h and np.all(np.diag(d.Kp) <= np.diag(whole.Kp) * (1 + 1e-12))
    law, law_whole = pdf.law(d), pdf.law(whole)
    qd, vd, ad = circle.samples([0.0])
    r = np.concatenate([qd[0], vd[0], ad[0]])
    q_out = np.array(hi) + 0.05  # beyond the reference box, still in the joint box
    assert np.all(q_out < arm2.q_max)
    x = np.concatenate([q_out, np.zeros(2)])
    assert law.numpy_certificate(x, r, np.zeros(0)) < 0.0 <= law_whole.numpy_certificate(x, r, np.zeros(0))
    assert float(law.certificate(x, r, np.zeros(0))) == pytest.approx(law.numpy_certificate(x, r, np.zeros(0)))


def test_default_bandwidth_keeps_the_fastest_pole_at_the_board_filter(arm2, circle):
    """Unset bandwidth: w = min(30, w_est m_min / (2 zeta m_max)), w_est the corner of the default board's
    velocity filter (verify.board.table's divisor); the fastest joint pole Kv / m_min of the bandwidth rule is then at
    most w_est, and a given bandwidth is used as given."""
    from verify.board.table import DEFAULT_CUTOFF_DIVISOR

    assert pdf.ESTIMATOR_CUTOFF_DIVISOR == DEFAULT_CUTOFF_DIVISOR
    w_est = 2 * np.pi * 1000.0 / DEFAULT_CUTOFF_DIVISOR
    for m_min, m_max in ((1.0, 2.0), (1e-4, 1.0)):
        w = pdf.default_bandwidth(1000.0, 1.0, m_min, m_max)
        assert w == pytest.approx(min(30.0, w_est * m_min / (2 * m_max)), rel=1e-12)
        assert 2 * 1.0 * w * m_max / m_min <= w_est * (1 + 1e-12)
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED)
    b = d.bounds
    assert f"w = {pdf.default_bandwidth(1000.0, 1.0, b.m_min, b.m_max):.4g} rad/s" in d.gains_from
    assert "w = 30 rad/s" in pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, bandwidth=30.0).gains_from


def test_the_chosen_kp_says_which_rule_binds(arm2, circle):
    """Without kp, Kp = max(kp_factor k_h, w^2 m_max): the design says which term set it (issue 29: a bandwidth
    raised under a binding bound changes nothing), and the term it names is the gain it chose."""
    for bandwidth, term in ((1.0, "3 k_h = "), (30.0, "w² m_max = ")):
        d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED, bandwidth=bandwidth)
        named = float(d.gains_from.split(term, 1)[1].split(" ", 1)[0])
        assert d.gains_from.split("; ")[-1].startswith(f"{term}{named:.4g} binds")
        assert named == pytest.approx(float(np.diag(d.Kp).min()), rel=1e-3)  # 4 significant digits
        other = 3 * d.k_h if term.startswith("w") else bandwidth ** 2 * d.bounds.m_max
        assert other < named


@pytest.mark.parametrize("shape", ["joint_inertia", "inertia_matrix"])
def test_inertia_coordinates_give_gains_in_proportion_to_the_inertia(arm2, circle, shape):
    """gain_shape "joint_inertia" (the default): S = diag(M(q_c))^-1/2, "inertia_matrix": S = M(q_c)^-1/2, q_c the
    certified box's centre (M from Pinocchio's CRBA here); Kp = kp S^-2, Kv = kv S^-2: in the coordinates
    q = S q~ the gains are kp I, kv I, and the Kelly inequalities hold there with the design's own constants
    (recomputed here)."""
    import pinocchio as pin

    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, **({} if shape == "joint_inertia" else
                                                              {"gain_shape": shape}))
    assert d.gain_shape == shape
    qc = 0.5 * (d.box_lo + d.box_hi)
    Mc = pin.crba(arm2.pin_model, arm2.pin_model.createData(), qc)
    Mc = np.triu(Mc) + np.triu(Mc, 1).T  # CRBA fills the upper triangle
    shaped = Mc if shape == "inertia_matrix" else np.diag(np.diag(Mc))
    np.testing.assert_allclose(d.scale @ shaped @ d.scale, np.eye(2), atol=1e-12)
    kp = np.linalg.eigvalsh(d.scale @ d.Kp @ d.scale)
    kv = np.linalg.eigvalsh(d.scale @ d.Kv @ d.scale)
    assert kp.max() - kp.min() <= 1e-9 * kp.max() and kv.max() - kv.min() <= 1e-9 * kv.max()
    np.testing.assert_allclose(d.Kp, kp[0] * shaped, rtol=1e-9, atol=1e-12 * kp[0])
    assert kp[0] > d.k_h and kv[0] > d.kv_min
    # sup norms in the new coordinates: of S^-1 v_d
    V = circle.samples(np.arange(1001) / 1000.0)[1]
    W = np.linalg.inv(d.scale)
    v_sup = np.linalg.norm(V @ W.T, axis=1).max() * (1.0 + pdf.OPTIONS["sup_headroom"].default)
    assert d.v_sup == pytest.approx(v_sup, rel=1e-9)
    s = kp[0] - d.k_h
    bb = d.k_h + d.eps * (2 * d.bounds.k_C1 * d.v_sup + kv[0])
    assert 4 * d.eps * s * (kv[0] - d.bounds.k_C1 * d.v_sup - d.eps * d.bounds.m_max) > bb ** 2
    law = pdf.law(d)
    qd, vd, ad = circle.samples([0.3])
    r = np.concatenate([qd[0], vd[0], ad[0]])
    x = np.concatenate([qd[0] + 0.01, vd[0]])
    assert float(law.certificate(x, r, np.zeros(0))) == pytest.approx(law.numpy_certificate(x, r, np.zeros(0)))


def test_inertia_matrix_coordinates_on_coupled_joints(arm2, circle):
    """Where the joints' inertias differ (arm2: shoulder ~10x the elbow), the seed's single kv puts the elbow's
    velocity-loop pole far above the shoulder's; with gain_shape "inertia_matrix" every mode of the loop at q_c
    has the same pole (the eigenvalues of M(q_c)^-1 Kv are all kv)."""
    seed = pdf.design(arm2, rate_hz=1000.0, reference=circle, **SEED)
    d = pdf.design(arm2, rate_hz=1000.0, reference=circle, gain_shape="inertia_matrix")
    qc = 0.5 * (d.box_lo + d.box_hi)
    Mc = np.array(arm2.mass_matrix(qc), dtype=float)
    poles = np.sort(np.linalg.eigvals(np.linalg.solve(Mc, d.Kv)).real)
    poles_seed = np.sort(np.linalg.eigvals(np.linalg.solve(Mc, seed.Kv)).real)
    assert poles[-1] / poles[0] == pytest.approx(1.0, rel=1e-9)
    assert poles_seed[-1] / poles_seed[0] > 5.0
