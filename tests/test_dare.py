"""The DARE solver (synth.solvers.dare) against a closed form, SciPy and its own refusals."""

import numpy as np
import pytest
import control
import scipy.linalg

import plants
from synth.errors import DesignError
from synth.solvers import dare, preview_gains

#: relative residual of a well-conditioned small DARE solved in double precision:
#: observed ~1e-16..1e-14; 1e-12 leaves a factor 100 and still flags any real error
RESIDUAL_F64 = 1e-12

#: agreement of two solvers of the same well-conditioned DARE (relative to |K|)
AGREE_F64 = 1e-10

#: a residual that is clearly not round-off: what a 1 % error in K, or doubling
#: alone at R = 1e-15 (measured 1.4e-6), leaves
NOT_SOLVED = 1e-8


def _scalar_dare(a, b, q, r):
    """Closed form of the scalar DARE: the positive root of b^2 k^2 - ((a^2 - 1) r + q b^2) k - q r = 0."""
    c1 = (a * a - 1.0) * r + q * b * b
    return (c1 + np.sqrt(c1 * c1 + 4.0 * b * b * q * r)) / (2.0 * b * b)


@pytest.mark.parametrize("a,b,q,r", [(1.0, 1.0, 1.0, 1.0), (1.2, 0.5, 2.0, 0.1), (0.5, 2.0, 0.3, 4.0)])
def test_scalar_closed_form(a, b, q, r):
    sol = dare.solve([[a]], [[b]], [[q]], [[r]])
    assert sol.K[0, 0] == pytest.approx(_scalar_dare(a, b, q, r), rel=AGREE_F64)
    assert dare.doubling([[a]], [[b]], [[q]], [[r]])[0, 0] == pytest.approx(_scalar_dare(a, b, q, r), rel=AGREE_F64)
    assert sol.spectral_radius < 1


def test_random_systems_against_scipy_doubling_and_python_control():
    rng = np.random.default_rng(7)
    for _ in range(10):
        n, m = 4, 2
        A = rng.normal(size=(n, n))
        B = rng.normal(size=(n, m))
        Q = np.diag(rng.uniform(0.1, 2.0, n))
        R = np.diag(rng.uniform(0.1, 2.0, m))
        sol = dare.solve(A, B, Q, R)
        assert sol.residuals["scipy"] < RESIDUAL_F64 and sol.residuals["doubling"] < RESIDUAL_F64
        assert sol.rel_diff["doubling"] < AGREE_F64
        Kc, _, _ = control.dare(A, B, Q, R)
        assert np.linalg.norm(sol.K - Kc) / np.linalg.norm(Kc) < AGREE_F64
        # the gain is the LQ gain of the solution, and it stabilizes
        np.testing.assert_allclose(sol.gain, np.linalg.solve(R + B.T @ sol.K @ B, B.T @ sol.K @ A))
        assert np.abs(np.linalg.eigvals(A - B @ sol.gain)).max() == pytest.approx(sol.spectral_radius)
        assert sol.spectral_radius < 1


def test_residual_is_zero_at_the_solution_and_not_elsewhere():
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]])
    Q, R = np.eye(2), np.eye(1)
    K = scipy.linalg.solve_discrete_are(A, B, Q, R)
    assert dare.residual(A, B, Q, R, K) < RESIDUAL_F64
    assert dare.residual(A, B, Q, R, 1.01 * K) > NOT_SOLVED  # a 1 % error shows as a ~1e-2 residual


def test_newton_steps_restore_the_tiny_R_case():
    # seed 001 Table I column 1 (R = 1e-15) on the augmented cart-table: doubling alone stops at a 1e-6
    # residual (G = B R^-1 B' is huge); two Newton-Hewer steps bring it to round-off
    p = plants.load("cart_table", dt=0.2, zc=0.48)
    At, Bt, _, _ = preview_gains.augmented_system(p.A, p.B, p.C)
    Q, R = 1e-2 * np.eye(4), np.array([[1e-15]])
    assert dare.residual(At, Bt, Q, R, dare.doubling(At, Bt, Q, R, newton_steps=0)) > NOT_SOLVED
    assert dare.residual(At, Bt, Q, R, dare.doubling(At, Bt, Q, R)) < RESIDUAL_F64


def test_unstabilizable_and_undetectable_are_design_errors():
    A = np.diag([1.5, 0.5])
    with pytest.raises(DesignError, match="not stabilizable"):
        dare.solve(A, np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
    with pytest.raises(DesignError, match="not detectable"):
        dare.solve(A, np.array([[1.0], [1.0]]), np.diag([0.0, 1.0]), np.eye(1))


def test_unreliable_solution_is_a_design_error_naming_the_fix():
    p = plants.load("cart_table", dt=0.2, zc=0.48)
    At, Bt, _, _ = preview_gains.augmented_system(p.A, p.B, p.C)
    with pytest.raises(DesignError, match="not solved reliably.*increase R"):
        dare.solve(At, Bt, 1e-2 * np.eye(4), np.array([[1e-15]]), rtol=1e-30)
    with pytest.raises(ValueError, match="rtol"):
        dare.solve(At, Bt, np.eye(4), np.eye(1), rtol=-1.0)


def test_checks_are_named_figures():
    sol = dare.solve([[1.0]], [[1.0]], [[1.0]], [[1.0]])
    c = sol.checks("dare")
    assert set(c) == {"dare_residual_scipy", "dare_residual_doubling", "dare_rel_diff_doubling"}
    assert sol.worst == max(c["dare_residual_scipy"], c["dare_rel_diff_doubling"])
