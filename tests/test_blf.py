"""Seed 003 barrier-Lyapunov adaptive law: options, K*, LMI (13), barrier set, the step.

Independent checks: closed-form pole-placement gains, numpy eigenvalues,
the bounded-real lemma (Hamiltonian test) for LMI (13), the SVD matrix
powers of the paper's matrix form of (12) and Pinocchio's M in the numpy
step, and the proof's identities (21)-(26) evaluated on the CasADi step.
The closed loop and the checks of the experiment are in test_seed003.py.
"""

import math

import numpy as np
import pytest

import plants
from synth.errors import DesignError
from synth.laws import blf
from synth.options import OptionError
from verify.checks import tolerances

RATE = 1000.0

#: entries between joints of a dense LMI (13) solve are Clarabel's noise: its default
#: tolerances are ~1e-8 relative, so anything structural would be far above this
PINCHED_NOISE_REL = 1e-6

#: relative accuracy of the gamma bisection against the bounded-real-lemma
#: bisection: the LMI bisection stops at a bracket of
#: blf.GAMMA_BISECTION_REL and Clarabel's margin lmi_eps = 1e-4 shifts the
#: feasible edge by O(1e-4); 5e-3 covers both with margin
GAMMA_MAX_REL = 5e-3

#: the Hamiltonian of the bounded-real lemma has an eigenvalue on the
#: imaginary axis when the H-inf norm reaches the level; |Re| below this
#: (relative to the Hamiltonian's scale ~1e3) counts as on the axis
HAMILTONIAN_AXIS = 1e-7

#: points on the barrier ellipsoid, built from a Cholesky factor of P^-1
#: (cond P ~ 1e2): round-off ~1e-13 relative; 1e-9 is the bound
ELLIPSOID_REL = 1e-9

#: the proof identity (21)-(23) evaluated with the law's K' (one Euler step
#: divided by T): the two sides are sums of terms up to ~1e8 computed in a
#: different order; 1e-7 relative is far above round-off, far below any
#: missing term
IDENTITY_REL = 1e-7

#: K~'K~ (2n x 2n) has rank n; its n zero eigenvalues come out at ~1e-16 of
#: the largest, the non-zero ones above ~1e-10 of it for the K~ drawn here
RANK_REL = 1e-12


@pytest.fixture(scope="module")
def plant():
    return plants.load("biped6")


@pytest.fixture(scope="module")
def design(plant):
    return blf.design(plant, rate_hz=RATE)


@pytest.fixture(scope="module")
def law(design):
    return blf.law(design)


# ---------------------------------------------------------------- options

@pytest.mark.parametrize("options, key", [
    ({"p": 0.0}, "p"),                        # the seed's p in (0, 1] cannot give (26): p > 2
    ({"p": 2.0}, "p"),                        # p = 2: the c1 term is discontinuous at K~ = 0
    ({"k0": [-1.0] * 11 + [1.0]}, "k0"),      # seed 003: K(0) entries negative
    ({"k0": [-1.0] * 5}, "k0"),               # 2n = 12 entries needed
    ({"poles": [-10.0, 5.0]}, "poles"),       # A + B K* must be Hurwitz
    ({"poles": [-10.0, -20.0, -30.0]}, "poles"),
    ({"lam": True}, "lam"),                   # a bool is not a number
    ({"zeta1": "100"}, "zeta1"),              # a string is not a number
    ({"gamma_fraction": 1.5}, "gamma_fraction"),
    ({"range_fraction": float("nan")}, "range_fraction"),
    ({"barrier_clip": 1.0}, "barrier_clip"),  # tan's pole itself
])
def test_bad_option_is_refused_naming_the_key(plant, options, key):
    with pytest.raises(OptionError) as exc:
        blf.design(plant, rate_hz=RATE, **options)
    assert exc.value.key == key
    assert repr(key) in str(exc.value)


def test_unknown_option_and_bad_rate_are_refused(plant):
    with pytest.raises(OptionError, match="bogus"):
        blf.design(plant, rate_hz=RATE, bogus=1)
    with pytest.raises(OptionError, match="rate_hz"):
        blf.design(plant, rate_hz=-1.0)


def test_every_option_cites_the_seed_or_says_ours():
    for o in blf.OPTIONS:
        assert "seed 003" in o.doc or "ours" in o.doc, o.name


# ---------------------------------------------------------------- K*, Hurwitz

def test_k_star_matches_closed_form_and_is_hurwitz(design):
    p1, p2 = design.poles
    # (s - p1)(s - p2) = s^2 - (p1 + p2) s + p1 p2  and  A2 + B2 k -> s^2 - k_v s - k_q
    assert np.array_equal(design.kq_star, np.full(design.n, -p1 * p2))
    assert np.array_equal(design.kv_star, np.full(design.n, p1 + p2))
    eig = np.linalg.eigvals(design.A + design.B @ design.K_star)
    assert np.max(eig.real) < 0
    assert design.placement_eig_error <= blf.pole_placement.EIG_REL
    assert np.array_equal(design.k0, np.concatenate([design.kq_star, design.kv_star]))  # unset k0: K(0) = K*


# ---------------------------------------------------------------- LMI (13)

def test_lmi_certificate_recomputed(design):
    A_K = design.A + design.B @ design.K_star
    S = blf.sigma_matrix(design.P, A_K, design.gamma, design.zeta1, design.Q_x, design.Q_zeta, design.B)
    assert np.array_equal(S, S.T)
    assert np.max(np.linalg.eigvalsh(S)) < 0
    assert np.min(np.linalg.eigvalsh(design.P)) > 0
    assert design.sigma_max_eig < 0 and design.P_min_eig > 0


def test_p_is_the_dense_solve_pinched_to_the_joint_structure(design):
    # Exactly zero between joints (the pinching argument of the module
    # docstring); what was dropped is solver noise, and the rest is the
    # dense LMI (13) solve over all 2n states at the same gamma and box.
    n = design.n
    joint = np.arange(2 * n) % n
    between = joint[:, None] != joint[None, :]
    assert np.all(design.P[between] == 0.0)
    assert design.P_pinched_max_rel < PINCHED_NOISE_REL
    A_K = design.A + design.B @ design.K_star
    dense = blf._solve_lmi13(A_K, design.B, gamma=design.gamma, zeta1=design.zeta1, Q_x=design.Q_x,
                             Q_zeta=design.Q_zeta, eps=design.options["lmi_eps"], box=design.r,
                             relative_margin=design.options["lmi_relative_margin"]).values["P"]
    np.testing.assert_array_equal(design.P[~between], dense[~between])


def _hinf_below(A, Bw, C, level):
    """Bounded-real lemma (Hamiltonian test): ||C (sI - A)^-1 Bw||_inf < level."""
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return False
    H = np.block([[A, Bw @ Bw.T / level ** 2], [-C.T @ C, -A.T]])
    return bool(np.min(np.abs(np.linalg.eigvals(H).real)) > HAMILTONIAN_AXIS)


def test_gamma_max_agrees_with_bounded_real_lemma(design):
    # Sigma(P) < 0 with Q_x = Q_zeta = I is feasible iff A_K + gamma I is
    # Hurwitz and the H-inf norm from w to Delta is below zeta1^-1/2.
    A_K = design.A + design.B @ design.K_star
    N = A_K.shape[0]
    lo, hi = 0.0, -np.max(np.linalg.eigvals(A_K).real)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _hinf_below(A_K + mid * np.eye(N), design.B, np.eye(N), 1.0 / math.sqrt(design.zeta1)):
            lo = mid
        else:
            hi = mid
    assert design.gamma_max == pytest.approx(lo, rel=GAMMA_MAX_REL)
    assert design.gamma == pytest.approx(0.5 * design.gamma_max)
    # and the LMI itself decides the bracket: feasible at gamma_max, not just past it
    kw = dict(zeta1=design.zeta1, Q_x=design.Q_x, Q_zeta=design.Q_zeta, eps=design.options["lmi_eps"])
    assert blf._feasible(A_K, design.B, gamma=design.gamma_max, **kw)
    assert not blf._feasible(A_K, design.B, gamma=design.gamma_max * (1 + 2 * blf.GAMMA_BISECTION_REL), **kw)


def test_lmi_infeasible_is_design_error(plant):
    with pytest.raises(DesignError, match="LMI \\(13\\)"):
        blf.design(plant, rate_hz=RATE, zeta1=1e8)
    with pytest.raises(DesignError, match="lower gamma"):
        blf.design(plant, rate_hz=RATE, gamma=60.0)


# ---------------------------------------------------------------- barrier set

def test_barrier_set_fits_the_box(design):
    # points on the barrier ellipsoid ||D||_P^2 = 2 x+ in random directions
    # stay inside |D_i| <= r_i, and the extreme point of the binding
    # coordinate touches its bound (so x+ is not needlessly small)
    rng = np.random.default_rng(3)
    L = np.linalg.cholesky(np.linalg.inv(design.P))
    dirs = rng.standard_normal((20000, design.P.shape[0]))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    pts = math.sqrt(2 * design.x_plus) * dirs @ L.T
    assert np.allclose(np.einsum("ij,jk,ik->i", pts, design.P, pts), 2 * design.x_plus, rtol=ELLIPSOID_REL)
    assert np.all(np.abs(pts) <= design.r * (1 + ELLIPSOID_REL))
    extreme = np.sqrt(2 * design.x_plus * np.diag(np.linalg.inv(design.P)))
    assert np.max(extreme / design.r) == pytest.approx(1.0, rel=ELLIPSOID_REL)
    # the lambda_min form of (6) is inside ours
    assert design.x_plus_eq6 <= design.x_plus
    assert blf.barrier_margin(design, np.zeros(12))[0] == 1.0
    assert blf.barrier_margin(design, pts[:5]) == pytest.approx(np.zeros(5), abs=ELLIPSOID_REL)


# ---------------------------------------------------------------- the law

def _random_inputs(design, rng, k=40):
    """Seeded (x, r, z): errors inside the barrier set up to close to it, K around K* at several scales."""
    n = design.n
    out = []
    for _ in range(k):
        q = rng.uniform(design.plant.q_min, design.plant.q_max)
        v = rng.uniform(-2, 2, n)
        x = np.r_[q, v]
        d = rng.standard_normal(2 * n)
        d *= rng.uniform(0.05, 0.98) * math.sqrt(2 * design.x_plus / (d @ design.P @ d))
        r = np.r_[x - d, rng.standard_normal(n)]
        z = np.r_[design.kq_star, design.kv_star] + rng.standard_normal(2 * n) * rng.choice([0.0, 1e-3, 1.0, 300.0])
        out.append((x, r, z))
    return out


def test_step_matches_numpy_step(design, law):
    # CasADi step (scalar per-joint powers, CasADi M) vs the numpy step (SVD
    # matrix powers of the paper's form of (12), Pinocchio M): the model
    # tolerance, since M enters both
    rng = np.random.default_rng(7)
    for x, r, z in _random_inputs(design, rng):
        u_c, z_c = law.evaluate(x, r, z)
        u_r, z_r = law.numpy_step(x, r, z)
        tol = tolerances.MODEL_REL_F64
        assert np.allclose(u_c, u_r, rtol=tol, atol=tol * max(1.0, np.abs(u_r).max()))
        assert np.allclose(z_c, z_r, rtol=tol, atol=tol * max(1.0, np.abs(z_r).max()))


def test_adaptation_cancels_cross_term_and_gives_eq26(design, law):
    # Proof steps (21)-(26): with the law's K', 2 lam tr(K~' K') equals
    # -c1 tr((K~'K~)^a) - c2 tr((K~'K~)^b) - p pi/(2x+) Gamma tr(K~' B'P D D'),
    # and the K part obeys c1 tr(.)^a + c2 tr(.)^b >= k (V_K^a + V_K^b).
    d = design
    n = d.n
    a, b = (d.p - 1) / d.p, (d.p + 1) / d.p
    k = d.varrho * d.p * math.pi / (2 * d.x_plus)
    zs = np.r_[d.kq_star, d.kv_star]
    rng = np.random.default_rng(11)
    checked = 0
    for x, r, z in _random_inputs(design, rng, k=20):
        if np.array_equal(z, zs):
            continue  # K~ = 0: nothing to test
        _, zn = law.evaluate(x, r, z)
        Kdot = np.hstack([np.diag((zn - z)[:n]), np.diag((zn - z)[n:])]) / d.period
        Kt = np.hstack([np.diag((z - zs)[:n]), np.diag((z - zs)[n:])])
        delta = x - r[:2 * n]
        ev = np.linalg.eigvalsh(Kt.T @ Kt)
        ev = ev[ev > RANK_REL * ev.max()]  # the n non-zero eigenvalues of the rank-n K~'K~
        tra, trb = np.sum(ev ** a), np.sum(ev ** b)
        zb = min(math.pi * delta @ d.P @ delta / (4 * d.x_plus), d.z_clip)
        Gam = math.tan(zb) ** (d.p - 1) + math.tan(zb) ** (d.p + 1)
        cross = d.p * math.pi / (2 * d.x_plus) * Gam * np.trace(Kt.T @ d.B.T @ d.P @ np.outer(delta, delta))
        lhs = 2 * d.lam * np.trace(Kt.T @ Kdot)
        rhs = -d.c1 * tra - d.c2 * trb - cross
        assert lhs == pytest.approx(rhs, rel=IDENTITY_REL, abs=IDENTITY_REL * (abs(cross) + d.c1 * tra + d.c2 * trb))
        VK = d.lam * np.trace(Kt.T @ Kt)
        assert d.c1 * tra + d.c2 * trb >= k * (VK ** a + VK ** b) * (1 - IDENTITY_REL)
        checked += 1
    assert checked >= 10


def test_law_layout(design, law):
    n = design.n
    assert (law.nx, law.nr, law.nz, law.nu) == (2 * n, 3 * n, 2 * n, n)
    assert np.array_equal(law.z0, design.k0)
    assert np.array_equal(law.u_max, design.plant.tau_max)
