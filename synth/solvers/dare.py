"""The discrete algebraic Riccati equation, solved once and cross-checked.

``A' K A - K - A' K B (R + B' K B)^-1 B' K A + Q = 0``: its stabilizing
solution K gives the LQ gain ``(R + B'KB)^-1 B'KA`` of every Riccati design
in the toolchain (the preview controller of seed 001 eq. (9) first).

:func:`solve` is the one entry point. It checks that the pair is
stabilizable and the weighted pair detectable (PBH), solves the DARE with
SciPy's generalized-Schur method, cross-checks the answer against an
independent structure-preserving doubling iteration with Newton-Hewer
refinement (:func:`doubling`), and re-checks the relative residual
(:func:`residual`) of the answer it returns. Unreliable solutions (residual
or disagreement above ``rtol``) raise :class:`synth.errors.DesignError`,
naming the problem and the fix.

Note on independence: python-control's ``dare`` without slycot calls the
same SciPy routine, so a cross-check against it at design time would only
guard the call itself (and cost a second of import per process); the tests
compare with it instead. The doubling iteration shares no code with SciPy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from plants import perturbation
from synth.errors import DesignError
from synth.solvers.stabilizability import check_detectable, check_stabilizable, psd_sqrt

#: relative change of the doubling iterate below which it has converged: the
#: iteration converges quadratically, so once the change is at round-off
#: (1e-13 of |K|, a few hundred ulp of a 4x4 problem) one more step gains nothing
DOUBLING_TOL = 1e-13

#: doubling steps before giving up: each step doubles the horizon, so 200
#: steps cover 2^200 samples; a pair that has not converged by then has a
#: closed-loop mode on the unit circle (not stabilizable / detectable)
DOUBLING_MAX_ITER = 200

#: Newton-Hewer refinements after doubling: doubling loses digits when R is
#: tiny (G = B R^-1 B' huge: seed 001's R = 1e-15 leaves a 1e-6 residual);
#: Newton converges quadratically from there, two steps reach round-off
NEWTON_STEPS = 2

#: default accepted relative residual and solver disagreement (ours): far above
#: the ~1e-15 of a well-conditioned problem, far below any difference in the gains
#: that would show in a closed-loop figure
DEFAULT_RTOL = 1e-8

#: guard for the denominators of relative figures (an all-zero K or Q)
_TINY = 1e-300


def residual(A, B, Q, R, K) -> float:
    """Relative residual of the DARE at ``K``.

    ``||A'KA - K - A'KB (R + B'KB)^-1 B'KA + Q||_F`` divided by
    ``max(||K||, ||Q||, ||A'KA||)``, so the number means the same at any
    scaling of the weights.
    """
    A, B, Q, R, K = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, Q, R, K))
    S = R + B.T @ K @ B
    AKA = A.T @ K @ A
    res = AKA - K - A.T @ K @ B @ np.linalg.solve(S, B.T @ K @ A) + Q
    scale = max(np.linalg.norm(K), np.linalg.norm(Q), np.linalg.norm(AKA), _TINY)
    return float(np.linalg.norm(res) / scale)


def doubling(A, B, Q, R, *, tol=DOUBLING_TOL, max_iter=DOUBLING_MAX_ITER, newton_steps=NEWTON_STEPS):
    """Stabilizing DARE solution by the structure-preserving doubling algorithm.

    Reference: Chu, Fan, Lin, Wang, "Structure-preserving algorithms for
    periodic discrete-time algebraic Riccati equations", Int. J. Control
    77(8), 2004. The iteration is ``A_{k+1} = A_k (I + G_k H_k)^-1 A_k``,
    ``G_{k+1} = G_k + A_k (I + G_k H_k)^-1 G_k A_k'``,
    ``H_{k+1} = H_k + A_k' H_k (I + G_k H_k)^-1 A_k``, from
    ``A, G = B R^-1 B', H = Q``; ``H_k`` converges quadratically to K.
    Then ``newton_steps`` Newton-Hewer refinements (Hewer, IEEE TAC 16(4),
    1971), each a Stein equation ``Acl' K Acl - K + Q + F' R F = 0``.

    Raises
    ------
    RuntimeError
        If the iteration does not converge in ``max_iter`` steps.
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    Rm = np.atleast_2d(np.asarray(R, float))
    Ak = A.copy()
    Gk = B @ np.linalg.solve(Rm, B.T)
    Hk = np.array(Q, float)
    n = Ak.shape[0]
    for _ in range(max_iter):
        W = np.eye(n) + Gk @ Hk
        W1A = np.linalg.solve(W, Ak)
        W1G = np.linalg.solve(W, Gk)
        Hn = Hk + Ak.T @ Hk @ W1A
        Gk = Gk + Ak @ W1G @ Ak.T
        Ak = Ak @ W1A
        done = np.linalg.norm(Hn - Hk) <= tol * max(np.linalg.norm(Hn), _TINY)
        Hk = 0.5 * (Hn + Hn.T)
        if done:
            break
    else:
        raise RuntimeError("DARE doubling did not converge; the pair may not be stabilizable")
    for _ in range(newton_steps):
        F = np.linalg.solve(Rm + B.T @ Hk @ B, B.T @ Hk @ A)
        Acl = A - B @ F
        Hk = scipy.linalg.solve_discrete_lyapunov(Acl.T, Q + F.T @ Rm @ F)
        Hk = 0.5 * (Hk + Hk.T)
    return Hk


@dataclass(frozen=True)
class DareSolution:
    """Stabilizing DARE solution with its residuals and cross-checks.

    Attributes
    ----------
    K : numpy.ndarray
        The solution used (SciPy's, symmetrized).
    gain : numpy.ndarray
        ``(R + B'KB)^-1 B'KA``.
    spectral_radius : float
        Of ``A - B gain`` (< 1).
    residuals : dict
        Relative residual (:func:`residual`) of each solver's K:
        ``"scipy"``, ``"doubling"``.
    rel_diff : dict
        ``||K_solver - K|| / ||K||`` for ``"doubling"``.
    rtol : float
        The accepted residual / disagreement.
    """

    K: np.ndarray
    gain: np.ndarray
    spectral_radius: float
    residuals: dict = field(default_factory=dict)
    rel_diff: dict = field(default_factory=dict)
    rtol: float = DEFAULT_RTOL

    @property
    def worst(self) -> float:
        """The largest figure compared with ``rtol``."""
        return max(self.residuals["scipy"], *self.rel_diff.values())

    def checks(self, prefix: str = "dare") -> dict:
        """JSON-able figures: ``<prefix>_residual_<solver>``, ``<prefix>_rel_diff_<solver>``."""
        out = {f"{prefix}_residual_{k}": v for k, v in self.residuals.items()}
        out.update({f"{prefix}_rel_diff_{k}": v for k, v in self.rel_diff.items()})
        return out


def solve(A, B, Q, R, *, rtol: float = DEFAULT_RTOL, what: str = "DARE",
          fix: str = "increase R (or reduce the ratio Q/R)") -> DareSolution:
    """Solve the DARE once, re-check its residual and cross-check it.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    Q : (n, n) array_like
        Symmetric positive semidefinite state weight.
    R : (m, m) array_like
        Symmetric positive definite input weight.
    rtol : float
        Largest accepted relative residual of SciPy's K and relative
        disagreement of the other two solvers with it.
    what : str
        The problem in words, with its source (for messages).
    fix : str
        What to change when the solution is unreliable.

    Raises
    ------
    DesignError
        Not stabilizable / detectable (names the mode), a solver fails, or
        the residual or disagreement exceeds ``rtol``.
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    Q = np.atleast_2d(np.asarray(Q, float))
    R = np.atleast_2d(np.asarray(R, float))
    if not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"{what}: rtol must be a positive number, got {rtol!r}")
    # the perturbation test's rounding member: the data moved by another LAPACK kernel's backward error
    # (plants.perturbation.Perturbation.move_normwise; the identity otherwise)
    p = perturbation.current()
    A, B = p.move_normwise(A, "dare", "A"), p.move_normwise(B, "dare", "B")
    Q, R = p.move_normwise(Q, "dare", "Q", symmetric=True), p.move_normwise(R, "dare", "R", symmetric=True)
    check_stabilizable(A, B, what=f"the pair (A, B) of the {what}")
    check_detectable(A, psd_sqrt(Q), what=f"the weighted pair (Q^(1/2), A) of the {what}")
    try:
        K = scipy.linalg.solve_discrete_are(A, B, Q, R)
        Kd = doubling(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError, RuntimeError) as exc:
        raise DesignError(f"{what}: the Riccati solver failed ({exc}); {fix}") from exc
    K = 0.5 * (K + K.T)
    nK = max(np.linalg.norm(K), _TINY)
    residuals = {"scipy": residual(A, B, Q, R, K), "doubling": residual(A, B, Q, R, Kd)}
    rel_diff = {"doubling": float(np.linalg.norm(K - Kd) / nK)}
    gain = np.linalg.solve(R + B.T @ K @ B, B.T @ K @ A)
    rho = float(np.max(np.abs(np.linalg.eigvals(A - B @ gain))))
    sol = DareSolution(K=K, gain=gain, spectral_radius=rho, residuals=residuals, rel_diff=rel_diff, rtol=rtol)
    if not np.isfinite(sol.worst) or sol.worst > rtol:
        raise DesignError(
            f"{what} is not solved reliably: relative residual {residuals['scipy']:.1e}, SciPy vs doubling "
            f"{rel_diff['doubling']:.1e} > rtol = {rtol:g}; "
            f"{fix}, or raise the tolerance knowingly")
    if not rho < 1.0:
        raise DesignError(f"{what}: the Riccati gain does not stabilize (spectral radius {rho:.6f}); {fix}")
    return sol
