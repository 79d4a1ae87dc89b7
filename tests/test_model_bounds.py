"""model_bounds: closed form (2 links), brute force with Pinocchio (n > 3), Property 2 on random pairs;
the certified (interval) bounds against every sampled value, the interval evaluator against sampling."""

import itertools

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import plants
from plants.reference import PinocchioDynamics
from synth.solvers import model_bounds as mb
from synth.solvers.model_bounds import IntervalProgram, model_bounds
from verify.checks import tolerances
from tests.foreign_robots import erd_urdf

# Pelican parameters (plants/robots/arm2.urdf; Kelly, Santibanez & Loria 2005, Table 5.1)
M1, M2, L1, LC1, LC2, I1, I2, G = 6.5225, 2.0458, 0.26, 0.0983, 0.0229, 0.1213, 0.0116, 9.81

#: central differences of Pinocchio's M with step H_FD: truncation ~ H_FD^2 |d^3 M| and roundoff
#: ~ eps |M| / H_FD, both far below 1e-6 of the entries; the second differences (for the
#: Christoffel derivatives) lose one more H_FD: 1e-4 relative covers both
H_FD = 1e-4
FD_REL = 1e-4
#: random states of the brute-force comparison (seeded); the sampled maxima must not exceed the bounds
N_STATES = 150
#: random states (plus every corner of the box) at which the certified bounds are held to the entries
N_CERT_STATES = 2000
#: random boxes and points per box of the interval-evaluator check
N_BOXES, N_POINTS = 200, 50


def _plant(name):
    if name == "ur5":
        return plants.load_urdf(erd_urdf("ur_description/urdf/ur5_robot.urdf"))
    return plants.load(name)


_BOUNDS = {}


def _bounds(name):
    """(plant, model_bounds(plant)), computed once per robot in this module (a few seconds each)."""
    if name not in _BOUNDS:
        plant = _plant(name)
        _BOUNDS[name] = (plant, model_bounds(plant))
    return _BOUNDS[name]


@pytest.fixture(scope="module", params=["biped6", "ur5"])
def robot(request):
    return _bounds(request.param)


def _dM(dyn, q):
    """dM[i, j, k] = dM_ij / dq_k by central differences of Pinocchio's crba."""
    n = len(q)
    out = np.empty((n, n, n))
    for k in range(n):
        h = np.zeros(n)
        h[k] = H_FD
        out[:, :, k] = (dyn.M(q + h) - dyn.M(q - h)) / (2 * H_FD)
    return out


def _christoffel(dM):
    """c[i, j, k] = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k), the layout of synth.solvers.model_bounds."""
    return 0.5 * (np.einsum("kji->ijk", dM) + np.einsum("kij->ijk", dM) - dM)


def _brute_force(plant, rng):
    """max |dM/dq|, |c_ijk|, |dc_ijk/dq_l|, |dg/dq| and the eig(M) range on random states (Pinocchio)."""
    dyn = PinocchioDynamics(plant)
    model, data = plant.pin_model, plant.pin_model.createData()
    n = plant.nq
    best = dict(dM=0.0, c=0.0, dc=0.0, dg=0.0, eig_min=np.inf, eig_max=0.0)
    for _ in range(N_STATES):
        q = rng.uniform(plant.q_min + H_FD, plant.q_max - H_FD)
        dM = _dM(dyn, q)
        c = _christoffel(dM)
        dc = np.empty((n, n, n, n))
        for l in range(n):
            h = np.zeros(n)
            h[l] = H_FD
            dc[..., l] = (_christoffel(_dM(dyn, q + h)) - _christoffel(_dM(dyn, q - h))) / (2 * H_FD)
        dg = pin.computeGeneralizedGravityDerivatives(model, data, q)  # exact (analytic) derivatives
        eig = np.linalg.eigvalsh(dyn.M(q))
        best["dM"] = max(best["dM"], np.abs(dM).max())
        best["c"] = max(best["c"], np.abs(c).max())
        best["dc"] = max(best["dc"], np.abs(dc).max())
        best["dg"] = max(best["dg"], np.abs(dg).max())
        best["eig_min"] = min(best["eig_min"], eig.min())
        best["eig_max"] = max(best["eig_max"], eig.max())
    return best


def test_two_link_closed_form():
    """For a 2-link arm every bound is a multiple of beta = m2 l1 lc2 or of the gravity terms.

    M11 = a + 2 beta cos q2, M12 = b + beta cos q2, M22 = c: max |dM_ij/dq_k| = 2 beta,
    Christoffel symbols are +-beta sin q2 (max beta), their q2-derivatives +-beta cos q2
    (max beta), max |dg_i/dq_j| = (m1 lc1 + m2 l1 + m2 lc2) g (q2 = 0 is in the range).
    """
    _, b = _bounds("arm2")
    beta = M2 * L1 * LC2
    n = 2
    assert b.k_M == pytest.approx(n ** 2 * 2 * beta, rel=tolerances.MODEL_REL_F64)
    assert b.k_C1 == pytest.approx(n ** 2 * beta, rel=tolerances.MODEL_REL_F64)
    assert b.k_C2 == pytest.approx(n ** 3 * beta, rel=tolerances.MODEL_REL_F64)
    assert b.k_g == pytest.approx(n * (M1 * LC1 + M2 * L1 + M2 * LC2) * G, rel=tolerances.MODEL_REL_F64)
    # eigenvalues of M: the extreme values are at cos q2 = 1 (inside the range)
    Mq = np.array([[M1 * LC1 ** 2 + M2 * (L1 ** 2 + LC2 ** 2 + 2 * L1 * LC2) + I1 + I2, M2 * (LC2 ** 2 + L1 * LC2) + I2],
                   [M2 * (LC2 ** 2 + L1 * LC2) + I2, M2 * LC2 ** 2 + I2]])
    assert b.sampled["m_max"] == pytest.approx(np.linalg.eigvalsh(Mq).max(), rel=tolerances.MODEL_REL_F64)
    # the certified eigenvalue bounds enclose the closed form, within their refinement target
    assert np.linalg.eigvalsh(Mq).max() <= b.m_max <= np.linalg.eigvalsh(Mq).max() * (1 + 2 * mb.CERT_EIG_TIGHT_REL)
    assert b.eig_certified and b.m_min <= b.sampled["m_min"]
    # the sampled maxima (the tightness check) match the closed forms too
    assert b.sampled["k_M"] == pytest.approx(n ** 2 * 2 * beta, rel=tolerances.MODEL_REL_F64)
    assert b.sampled["k_g"] == pytest.approx(n * (M1 * LC1 + M2 * L1 + M2 * LC2) * G, rel=tolerances.MODEL_REL_F64)


def test_bounds_cover_brute_force_on_random_states(robot):
    """n = 6: each constant divided by its power of n is >= the maximum over random states of the same
    entries computed from Pinocchio (finite differences of crba, analytic gravity derivatives)."""
    plant, b = robot
    n = plant.nq
    assert n > 3
    bf = _brute_force(plant, np.random.default_rng(2024))
    assert b.k_M / n ** 2 >= bf["dM"] * (1 - FD_REL)
    assert b.k_C1 / n ** 2 >= bf["c"] * (1 - FD_REL)
    assert b.k_C2 / n ** 3 >= bf["dc"] * (1 - FD_REL)
    assert b.k_g / n >= bf["dg"] * (1 - FD_REL)
    assert b.m_min <= bf["eig_min"] and b.m_max >= bf["eig_max"]
    # the sampled maxima were found, not inflated: within a factor of the brute-force ones (random
    # states reach most of the maximum of these smooth trigonometric terms; 2 leaves room for that)
    for k, key, p in (("k_M", "dM", 2), ("k_C1", "c", 2), ("k_C2", "dc", 3), ("k_g", "dg", 1)):
        assert b.sampled[k] / n ** p <= 2 * bf[key], k
        assert getattr(b, k) >= b.sampled[k]  # certified >= sampled, however loose the budget left it


def test_property2_holds_on_random_pairs(robot):
    """The four inequalities of seed 002 Property 2 with Pinocchio's M, C, g on random pairs of states."""
    plant, b = robot
    dyn = PinocchioDynamics(plant)
    rng = np.random.default_rng(7)
    worst = np.zeros(4)
    for _ in range(N_STATES):
        x, z = plant.random_state(rng)
        y, v = plant.random_state(rng)
        w = rng.normal(size=plant.nq)
        dxy = np.linalg.norm(x - y)
        ratios = [
            np.linalg.norm((dyn.M(x) - dyn.M(y)) @ z) / (b.k_M * dxy * np.linalg.norm(z)),
            np.linalg.norm(dyn.C(x, z) @ w - dyn.C(y, v) @ w)
            / ((b.k_C1 * np.linalg.norm(z - v) + b.k_C2 * np.linalg.norm(z) * dxy) * np.linalg.norm(w)),
            np.linalg.norm(dyn.C(x, y) @ z) / (b.k_C1 * np.linalg.norm(y) * np.linalg.norm(z)),
            np.linalg.norm(dyn.g(x) - dyn.g(y)) / (b.k_g * dxy),
        ]
        worst = np.maximum(worst, ratios)
    assert np.all(worst <= 1.0), worst


def _entries(plant):
    """CasADi functions of q: |dM|, |c_ijk|, |dc_ijk/dq_l|, |dg| (model_bounds' expressions) and M."""
    n = plant.nq
    q = ca.SX.sym("q", n)
    M = plant.mass_matrix(q)
    dM = ca.jacobian(ca.vec(M), q)
    chris = ca.vertcat(*[0.5 * (dM[k + j * n, i] + dM[k + i * n, j] - dM[i + j * n, k])
                         for i in range(n) for j in range(n) for k in range(n)])
    exprs = {"k_M": (dM, n ** 2), "k_C1": (chris, n ** 2), "k_C2": (ca.jacobian(chris, q), n ** 3),
             "k_g": (ca.jacobian(plant.gravity_torque(q), q), n)}
    return {k: (ca.Function(k, [q], [ca.vec(e)]), p) for k, (e, p) in exprs.items()}, ca.Function("M", [q], [M])


@pytest.mark.parametrize("name", ["arm2", "arm3", "biped6"])
def test_certified_bounds_are_above_every_sampled_value(name):
    """At seeded random states and every corner of the joint box, no entry exceeds its certified bound
    (nor an eigenvalue of M the certified range), and the sampled maximum is below the certified one."""
    plant, b = _bounds(name)
    rng = np.random.default_rng(11)
    lo, hi = np.asarray(plant.q_min), np.asarray(plant.q_max)
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    Q = np.vstack([rng.uniform(lo, hi, (N_CERT_STATES, plant.nq)), corners])
    funcs, fM = _entries(plant)
    for key, (f, power) in funcs.items():
        worst = float(np.abs(np.array(f.map(len(Q))(Q.T))).max())
        assert worst * power <= getattr(b, key), key
        assert b.sampled[key] <= getattr(b, key), key
    eig = np.array([np.linalg.eigvalsh(np.array(fM(qk))) for qk in Q[:200]])
    assert b.eig_certified and b.m_min <= eig.min() and b.m_max >= eig.max()
    assert b.m_min <= b.sampled["m_min"] and b.m_max >= b.sampled["m_max"]
    # tight for these robots (the bounds of a 2-3 joint chain and of each 3-joint leg are refined to
    # CERT_TIGHT_REL of the sampled maxima)
    for key in ("k_M", "k_C1", "k_C2", "k_g"):
        assert getattr(b, key) <= b.sampled[key] * (1 + 10 * mb.CERT_TIGHT_REL), key


def test_interval_program_encloses_sampled_values_on_random_boxes():
    """The interval evaluator's enclosure of M and g of arm3 on random boxes contains the values at random
    points of each box; degenerate boxes give the numeric value."""
    plant = plants.load("arm3")
    q = ca.SX.sym("q", 3)
    f = ca.Function("f", [q], [ca.vertcat(ca.vec(plant.mass_matrix(q)), plant.gravity_torque(q))])
    prog = IntervalProgram(f)
    rng = np.random.default_rng(5)
    a = rng.uniform(plant.q_min, plant.q_max, (N_BOXES, 3))
    w = rng.uniform(0.0, 2.0, (N_BOXES, 3))
    blo, bhi = (a - w / 2).T, (a + w / 2).T
    (elo, ehi), = prog(blo, bhi)
    for k in range(N_BOXES):
        pts = rng.uniform(blo[:, k], bhi[:, k], (N_POINTS, 3))
        vals = np.array(f.map(N_POINTS)(pts.T))
        assert np.all(vals >= elo[:, [k]]) and np.all(vals <= ehi[:, [k]])
    (plo, phi), = prog(a.T, a.T)
    exact = np.array(f.map(N_BOXES)(a.T))
    assert np.all(plo <= exact) and np.all(exact <= phi)
    assert np.allclose(plo, exact, rtol=1e-13, atol=1e-13) and np.allclose(phi, exact, rtol=1e-13, atol=1e-13)


def test_interval_sin_cos_closed_forms_and_periodic_inputs():
    lo, hi = np.array([0.0, -0.1, 3.0, -10.0]), np.array([np.pi, 0.1, 3.2, 10.0])
    slo, shi = mb._isin(lo, hi)
    assert shi[0] == 1.0 and slo[0] <= 0.0 <= slo[0] + 1e-15  # sin on [0, pi] = [0, 1]
    assert slo[3] == -1.0 and shi[3] == 1.0
    clo, chi = mb._icos(lo, hi)
    assert chi[1] == 1.0 and clo[1] <= np.cos(0.1)  # cos on [-0.1, 0.1] = [cos 0.1, 1]
    assert clo[2] <= np.cos(np.pi) + 1e-15 and clo[2] == -1.0  # pi lies in [3, 3.2]
    q = ca.SX.sym("q", 3)
    prog = IntervalProgram(ca.Function("f", [q], [ca.vertcat(ca.sin(q[0]) * ca.cos(q[1]), q[2] * ca.sin(q[1]))]))
    assert prog.periodic_inputs() == (0, 1)


# ----------------------------------------------------------------------------
# the box a reference visits (issue 22, item 3): Kelly's constants where q and q_d are, not over every pose

#: grid points per joint of the brute-force sample over the reference box (3 joints: 9^3 states)
BOX_GRID = 9


def _brute_force_on_grid(plant, lo, hi):
    """The entries of ``_brute_force`` on a tensor grid of the box ``[lo, hi]`` (Pinocchio, finite differences)."""
    dyn = PinocchioDynamics(plant)
    model, data = plant.pin_model, plant.pin_model.createData()
    n = plant.nq
    axes = [np.linspace(lo[i] + H_FD, hi[i] - H_FD, BOX_GRID) for i in range(n)]
    best = dict(dM=0.0, c=0.0, dc=0.0, dg=0.0, eig_min=np.inf, eig_max=0.0)
    for q in itertools.product(*axes):
        q = np.array(q)
        dM = _dM(dyn, q)
        dc = np.empty((n, n, n, n))
        for l in range(n):
            h = np.zeros(n)
            h[l] = H_FD
            dc[..., l] = (_christoffel(_dM(dyn, q + h)) - _christoffel(_dM(dyn, q - h))) / (2 * H_FD)
        eig = np.linalg.eigvalsh(dyn.M(q))
        best["dM"] = max(best["dM"], np.abs(dM).max())
        best["c"] = max(best["c"], np.abs(_christoffel(dM)).max())
        best["dc"] = max(best["dc"], np.abs(dc).max())
        best["dg"] = max(best["dg"], np.abs(pin.computeGeneralizedGravityDerivatives(model, data, q)).max())
        best["eig_min"] = min(best["eig_min"], eig.min())
        best["eig_max"] = max(best["eig_max"], eig.max())
    return best


def test_reference_box_is_the_sinusoids_range_plus_the_margin():
    """reference_box of per-joint sinusoids o + A sin(2 pi f t): [o - A - margin, o + A + margin] per joint (the
    closed form; the duration holds a whole period, so both extremes are loop samples), cut to the joint box."""
    from synth.references import constructor

    plant = plants.load("arm3")
    lo_j, hi_j = np.asarray(plant.q_min, float), np.asarray(plant.q_max, float)
    mid, amp, margin = 0.5 * (lo_j + hi_j), np.array([0.1, 0.2, 0.05]), 0.1
    ref = constructor("sinusoids")(plant, rate_hz=1000.0, amplitude=amp.tolist(), frequency=0.5, duration=2.0)
    lo, hi = mb.reference_box(plant, ref, 1000.0, margin)
    np.testing.assert_allclose(lo, np.maximum(mid - amp - margin, lo_j), atol=1e-12)
    np.testing.assert_allclose(hi, np.minimum(mid + amp + margin, hi_j), atol=1e-12)
    # a margin wider than the joint range: the joint box itself
    lo, hi = mb.reference_box(plant, ref, 1000.0, 100.0)
    np.testing.assert_array_equal(lo, lo_j)
    np.testing.assert_array_equal(hi, hi_j)


def test_constants_over_a_reference_box_against_brute_force():
    """model_bounds(box=...) on arm3 over a box a reference visits: every certified constant is above the maximum
    of the same entries on a brute-force grid of that box (Pinocchio: finite differences of crba, analytic gravity
    derivatives), close to it (3 joints: the branch and bound reaches the supremum), and not above the constant
    over the whole joint box; a box outside the joint box is refused."""
    plant = plants.load("arm3")
    n = plant.nq
    lo_j, hi_j = np.asarray(plant.q_min, float), np.asarray(plant.q_max, float)
    mid = 0.5 * (lo_j + hi_j)
    lo, hi = mid - 0.3, mid + 0.3
    b = model_bounds(plant, box=(lo, hi))
    whole = model_bounds(plant)
    bf = _brute_force_on_grid(plant, lo, hi)
    for key, entry, p in (("k_M", "dM", 2), ("k_C1", "c", 2), ("k_C2", "dc", 3), ("k_g", "dg", 1)):
        assert getattr(b, key) / n ** p >= bf[entry] * (1 - FD_REL), key
        # the grid's spacing (0.075 rad) misses the maxima by a few per cent at most on these smooth terms
        assert getattr(b, key) / n ** p <= bf[entry] * 1.1 + 1e-12, key
        assert getattr(b, key) <= getattr(whole, key) * (1 + 1e-9), key
    assert b.m_min <= bf["eig_min"] and b.m_max >= bf["eig_max"]
    assert b.m_min >= whole.m_min * (1 - 1e-9) and b.m_max <= whole.m_max * (1 + 1e-9)
    with pytest.raises(ValueError, match="inside the joint box"):
        model_bounds(plant, box=(lo_j - 1.0, hi_j))


def _inverse_sqrt(M):
    lam, U = np.linalg.eigh(M)
    return (U / np.sqrt(lam)) @ U.T


@pytest.mark.parametrize("name", ["arm3", "ur5"])
def test_tight_bounds_in_new_coordinates_against_pinocchio(name):
    """model_bounds(scale=S, norms="tight"): the constants of the model in q = S q~ (S = M(q_c)^-1/2, the
    coordinates of pd_feedforward's default) hold Property 2 for M~ = S M S, C~ = S C S, g~ = S g built from
    Pinocchio on random pairs, cover the Frobenius norms of those tensors by finite differences, and are no
    larger than the entrywise constants of the same coordinates."""
    plant = _plant(name)
    n = plant.nq
    lo, hi = np.asarray(plant.q_min, float), np.asarray(plant.q_max, float)
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)  # one turn of the UR5's +-2 pi joints
    c = 0.5 * (lo + hi)
    box = (np.maximum(c - 0.4, lo), np.minimum(c + 0.4, hi))
    dyn = PinocchioDynamics(plant)
    S = _inverse_sqrt(dyn.M(c))
    tight = model_bounds(plant, box=box, scale=S, norms="tight")
    entry = model_bounds(plant, box=box, scale=S)
    for k in ("k_M", "k_C1", "k_C2", "k_g"):
        assert tight.sampled[k] <= getattr(tight, k) <= getattr(entry, k) * (1 + 1e-12), k
    assert (tight.m_min, tight.m_max) == (entry.m_min, entry.m_max)
    rng = np.random.default_rng(5)
    Sinv = np.linalg.inv(S)
    worst = np.zeros(5)
    for _ in range(60):
        x, y = rng.uniform(*box), rng.uniform(*box)
        z, v, w = rng.normal(size=(3, n))
        dxy = np.linalg.norm(Sinv @ (x - y))  # ||x~ - y~||
        Mt = lambda q: S @ dyn.M(q) @ S  # noqa: E731
        Ct = lambda q, vt: S @ dyn.C(q, S @ vt) @ S  # noqa: E731
        dM = _dM(dyn, x)
        dMt = np.einsum("ia,abk,bj,kl->ijl", S, dM, S, S)  # d M~_ij / d q~_l
        worst = np.maximum(worst, [
            np.linalg.norm((Mt(x) - Mt(y)) @ z) / (tight.k_M * dxy * np.linalg.norm(z)),
            np.linalg.norm(Ct(x, z) @ w - Ct(y, v) @ w)
            / ((tight.k_C1 * np.linalg.norm(z - v) + tight.k_C2 * np.linalg.norm(z) * dxy) * np.linalg.norm(w)),
            np.linalg.norm(Ct(x, y) @ z) / (tight.k_C1 * np.linalg.norm(y) * np.linalg.norm(z)),
            np.linalg.norm(S @ (dyn.g(x) - dyn.g(y))) / (tight.k_g * dxy),
            np.linalg.norm(dMt) / tight.k_M * (1 - FD_REL),
        ])
    assert np.all(worst <= 1.0), worst
