"""Preview gains of seed 001 eqs. (7)-(9) and the nominal preview loop (synth.solvers.preview_gains)."""

import numpy as np
import pytest
import scipy.linalg

import plants
from synth.errors import DesignError
from synth.solvers import preview_gains

#: gains from two formulations of the same LQ problem (double precision, a
#: 16-state DARE against a 4-state one): observed ~1e-12 relative
GAINS_REL = 1e-8

#: relative DARE residual and solver agreement of a 4x4 Riccati equation in double precision
#: (observed ~1e-15; tests/test_dare.py holds the solver itself)
RESIDUAL_F64 = 1e-12
AGREE_F64 = 1e-10

#: the same loop computed two ways (the preview sum summed in another order): round-off only
LOOP_ABS = 1e-12

#: the ZMP after 400 samples (80 s) of integral action on a 0.1 m step (m): the
#: slowest closed-loop mode (spectral radius 0.935) leaves 0.935^400 ~ 1e-12 of the step
SETTLED_ABS = 1e-6


@pytest.fixture(scope="module")
def plant():
    return plants.load("cart_table", dt=0.2, zc=0.48)


def test_gains_equal_lq_with_reference_shift_register(plant):
    # Independent derivation: put the future reference increments w = [dp(k+1)..dp(k+NL)]
    # into the state with shift dynamics (zero beyond NL, as (8) assumes) and solve one
    # plain LQ problem with SciPy; its gains on w are the preview gains G_d(1..NL).
    NL, R, Q = 12, 1.0, 1e-2
    g = preview_gains.solve(plant.A, plant.B, plant.C, Q=Q, R=R, n_preview=NL)
    At, Bt, It, _ = preview_gains.augmented_system(plant.A, plant.B, plant.C)
    S = np.diag(np.ones(NL - 1), k=1)  # w+ = S w: shift towards w[0]
    Abig = np.block([[At, -It @ np.eye(1, NL)], [np.zeros((NL, 4)), S]])
    Bbig = np.vstack([Bt, np.zeros((NL, 1))])
    Qbig = scipy.linalg.block_diag(Q * np.eye(4), np.zeros((NL, NL)))
    P = scipy.linalg.solve_discrete_are(Abig, Bbig, Qbig, np.array([[R]]))
    G = np.linalg.solve(R + Bbig.T @ P @ Bbig, Bbig.T @ P @ Abig).ravel()
    np.testing.assert_allclose(G[0], g.G_I, rtol=GAINS_REL)
    np.testing.assert_allclose(G[1:4], g.G_X, rtol=GAINS_REL)
    np.testing.assert_allclose(G[4:], g.G_d, rtol=GAINS_REL, atol=GAINS_REL * abs(g.G_I))


@pytest.mark.parametrize("R,Q", [(1e-15, 1e-2), (1.0, 1e-2), (1.0, 1.0)])
def test_checks_of_the_riccati_equation(plant, R, Q):
    g = preview_gains.solve(plant.A, plant.B, plant.C, Q=Q, R=R, n_preview=10)
    c = g.checks
    assert c["dare_residual_scipy"] < RESIDUAL_F64 and c["dare_residual_doubling"] < RESIDUAL_F64
    assert c["dare_rel_diff_doubling"] < AGREE_F64
    assert np.linalg.eigvalsh(g.K).min() > 0
    assert 0 < c["spectral_radius"] < 1
    assert g.G_d[0] == -g.G_I  # G_d(1) = -G_I (Kajita 2003 eq. 19)


def test_track_equals_the_law_stepped_by_hand(plant):
    # independent loop: law (8) term by term (PreviewGains.u) and the plant matrices, one sample at a time
    g = preview_gains.solve(plant.A, plant.B, plant.C, Q=1e-2, R=1.0, n_preview=10)
    rng = np.random.default_rng(5)
    pref = np.cumsum(rng.normal(scale=0.02, size=60 + 10))
    tr = g.track(pref)
    X, e_sum = np.zeros(3), 0.0
    for k in range(60):
        p = float(plant.C[0] @ X)
        e_sum += p - pref[k]
        u = g.u(X, e_sum, pref[k + 1:k + 11])
        assert tr.p[k] == pytest.approx(p, abs=LOOP_ABS)
        assert tr.u[k] == pytest.approx(u, abs=LOOP_ABS)
        X = plant.A @ X + plant.B[:, 0] * u
    assert tr.X.shape == (60, 3) and tr.u.shape == tr.p.shape == (60,)


def test_track_runs_axes_independently(plant):
    g = preview_gains.solve(plant.A, plant.B, plant.C, Q=1e-2, R=1.0, n_preview=10)
    rng = np.random.default_rng(6)
    pref = rng.normal(size=(50 + 10, 2))
    both = g.track(pref)
    for d in range(2):
        one = g.track(pref[:, d])
        np.testing.assert_allclose(both.p[:, d], one.p, atol=LOOP_ABS)
        np.testing.assert_allclose(both.X[:, d], one.X, atol=LOOP_ABS)


def test_step_settles_with_integral_action(plant):
    g = preview_gains.solve(plant.A, plant.B, plant.C, Q=1e-2, R=1.0, n_preview=10)
    tr = g.track(np.full(400 + 10, 0.1))
    assert tr.p[-1] == pytest.approx(0.1, abs=SETTLED_ABS)


def test_gains_are_read_only_and_the_inputs_untouched(plant):
    A = np.array(plant.A)
    g = preview_gains.solve(A, plant.B, plant.C, Q=np.diag([1.0, 0, 0, 0]), R=1e-6, n_preview=5)
    assert A.flags.writeable
    for M in (g.A, g.K, g.G_X, g.G_d, g.Q):
        assert not M.flags.writeable


def test_refusals(plant):
    with pytest.raises(ValueError, match="single-input single-output"):
        preview_gains.augmented_system(np.eye(3), np.ones((3, 2)), plant.C)
    with pytest.raises(ValueError, match="Qe"):
        preview_gains.weights([0.0, 1.0, 1.0, 1.0], 1.0, 4)
    with pytest.raises(ValueError, match="positive semidefinite"):
        preview_gains.weights(-1.0, 1.0, 4)
    with pytest.raises(ValueError, match="4 entries"):
        preview_gains.weights([1.0, 1.0], 1.0, 4)
    with pytest.raises(ValueError, match="R must be one positive"):
        preview_gains.weights(1.0, 0.0, 4)
    with pytest.raises(ValueError, match="n_preview"):
        preview_gains.solve(plant.A, plant.B, plant.C, Q=1.0, R=1.0, n_preview=0)
    with pytest.raises(DesignError, match="increase R"):
        preview_gains.solve(plant.A, plant.B, plant.C, Q=1e-2, R=1e-15, n_preview=10, dare_rtol=1e-30)
    g = preview_gains.solve(plant.A, plant.B, plant.C, Q=1.0, R=1.0, n_preview=10)
    with pytest.raises(ValueError, match="NL = 10 more"):
        g.track(np.zeros(10))
