"""Fixed-time barrier-Lyapunov adaptive control (seed 003).

Seed: ``003_f14b4773b26e8d85.txt`` (IEEE 2019, suspended biped), eqs.
(1)-(14) and the proof steps (15)-(26).

The plant (1) is ``x_a' = x_b``, ``x_b' = f(x, t) + g(x_a) u + zeta`` with
``g = M^-1`` (the inverse inertia matrix), ``x = [q, v]`` (2n).  With the
tracking error ``Delta = x - x*`` (``x* = [q_d, v_d]``) the error dynamics
(10) are ``Delta' = A Delta + B (f + g u + zeta - h)`` with the Brunovsky
pair ``A = [[0, I], [0, 0]]``, ``B = D = [0; I]``.  The law (11) is

    u = g^-1(x_a) K(t) Delta = M(q) K(t) Delta,

with the adaptive gain ``K(t)`` as the law's internal state, integrated at
the loop rate (forward Euler, one step per sample).

Reading of the garbled parts (ours, justified below)
----------------------------------------------------
1. **Structure of K.**  The seed states ``K(0) = |k_s|, s = 1..2n,
   k_s < 0``: 2n numbers, not an n x 2n matrix.  We read K as per-joint
   PD gains, ``K = [diag(k_q), diag(k_v)]``, i.e. K lies in the subspace
   S of n x 2n matrices whose two n x n blocks are diagonal.  K* is chosen
   in S (per-joint pole placement, below), so ``K~ = K - K*`` is in S.
2. **Adaptation law (12)**, as printed (up to the extraction)::

       dK/dt = -(2 lam)^-1 [ c1 K~ (K~'K~)^(-1/p) + c2 K~ (K~'K~)^(1/p)
                             + p pi / (2 x+) Gamma(Delta) B'P Delta Delta' ]

   ``K~'K~`` is 2n x 2n of rank <= n, so its powers are taken on its range
   (through the SVD ``K~ = U S V'``: ``K~ (K~'K~)^s = U S^(1+2s) V'``).
   With K~ in S, ``K~ K~' = diag(k~_q^2 + k~_v^2)`` is diagonal, so every
   matrix power is a *scalar* power per joint:
   ``K~ (K~'K~)^s = [diag(sig2^s k~_q), diag(sig2^s k~_v)]``,
   ``sig2_i = k~_q,i^2 + k~_v,i^2``.  The generated C computes exactly this
   (one ``pow`` per joint and exponent); no eigen-decomposition is needed.
   The data term ``B'P Delta Delta'`` is not in S; we use its orthogonal
   projection onto S (the diagonals of its two blocks).  Because K~ is in
   S, ``tr(K~' Proj_S(X)) = tr(K~' X)``, so the cancellation of the cross
   term ``tr(K~' B'P Delta Delta')`` in (21)-(23) holds unchanged, and the
   projected law keeps K in S for all time.
3. **Derivative of V (14)-(17).**  With ``z = pi ||Delta||_P^2 / (4 x+)``,
   ``d/dt tan^p z = p tan^(p-1) z sec^2 z z' = p Gamma z'`` since
   ``sec^2 = 1 + tan^2``; ``z' = pi/(2 x+) Delta'P Delta'``.  So
   ``V' = p pi/(2 x+) Gamma Delta'P Delta' + 2 lam tr(K~' K')`` (17).
4. **LMI (13)** is the S-procedure form of the bound (4) read as
   ``w' Q_zeta w <= zeta0 + zeta1 Delta' Q_x Delta`` on the lumped term
   ``w = f + zeta - h``: if Sigma(P) < 0 then
   ``Delta'P Delta' <= -gamma ||Delta||_P^2 + zeta0/2 + tr(K~' B'P Delta Delta')``
   (20).  By the bounded-real lemma, Sigma(P) < 0 is feasible iff
   ``A_K + gamma I`` is Hurwitz and
   ``||Q_x^(1/2) (sI - A_K - gamma I)^-1 D Q_zeta^(-1/2)||_inf < zeta1^(-1/2)``;
   the tests use this as the independent check of the LMI solve.
5. **Constants c1, c2.**  With ``a = (p-1)/p``, ``b = (p+1)/p`` and
   ``k = varrho p pi / (2 x+)``, step (22)->(26) needs
   ``c1 tr((K~'K~)^a) >= k V_K^a`` and ``c2 tr((K~'K~)^b) >= k V_K^b`` with
   ``V_K = lam tr(K~'K~)``.  For ``0 < a < 1`` (concavity) and ``b > 1``
   (power mean over the n non-zero singular values) this holds with
   ``c1 = k lam^a`` and ``c2 = k lam^b n^(1/p)``; the printed
   ``c1 = (lam varrho p pi / x+)^a``, ``c2 = (...)^b`` do not give (26) with
   a common constant, so we use ours and report the printed ones beside them.
6. **The exponent p.**  The seed says ``p in (0, 1]`` but then
   ``0 < (p-1)/p < 1``, which needs ``p > 1``.  Moreover the c1 term has
   magnitude ``sig^(1 - 2/p)``: unbounded as K~ -> 0 for ``p < 2`` and
   discontinuous at ``p = 2``, which no fixed-rate integration can follow.
   We therefore require ``p > 2`` (default 3, ours): the adaptation is then
   continuous, the exponents of (26) are in (0, 1) and (1, 2), and
   Polyakov's fixed-time lemma (the seed's [16]) applies.
7. **x+ and P from the joint ranges (5)-(7).**  P comes from the LMI.
   ``tan z`` has its pole at ``||Delta||_P^2 = 2 x+``; the barrier set is
   ``B = {Delta : ||Delta||_P^2 < 2 x+}``.  We pick x+ so that B is inside
   the box ``|Delta_i| <= r_i`` (r_q a fraction of each joint's half range,
   r_v a velocity-error bound): the exact ellipsoid-in-box condition is
   ``2 x+ (P^-1)_ii <= r_i^2``, so ``x+ = min_i r_i^2 / (2 (P^-1)_ii)``.
   The printed (6) uses ``lambda_min(P)`` (the garbled form
   ``x+ = lambda_min(P) (min_i r_i)^2 / 2`` in our reading), a more
   conservative bound, reported beside ours.  With the reference at least
   r_q inside the joint range, ``Delta in B`` implies ``q`` in range (5).
8. **Discrete implementation.**  At a fixed rate z may overshoot pi/2
   between samples; the law clips z at ``barrier_clip * pi/2`` (ours,
   default 0.99) so tan stays finite.  The seed 003 experiment
   (``verify/scenarios/seed003.py``) checks that the barrier set is never
   left and reports the samples at which the clip acted.

9. **Range of K (ours, for the generated wrapper; ``Law.z_min``/``z_max``).**
   From the certificate: with the adaptation (12) the K part of V' (14) is
   ``-c1 tr((K~'K~)^a) - c2 tr((K~'K~)^b)`` once the data term cancels the
   cross term of (20), so with (20)
   ``V' <= k0 Gamma(Delta) (zeta0/2 - gamma ||Delta||_P^2) - c1 T^a``,
   ``T = tr(K~'K~) = ||K~||_F^2``, ``k0 = p pi / (2 x+)`` (``tr X^a >=
   (tr X)^a`` for ``0 < a < 1``). The first term is positive only inside
   the attraction level ``s_att`` (:meth:`BLFDesign.attraction_level`),
   where it is at most ``Pi = k0 Gamma(s_att) zeta0 / 2``; so V can grow
   only while ``T <= T_bar = (Pi / c1)^(1/a)``, and
   ``V(t) <= V_bar = tan^p(z_clip) + lam max(||K(0) - K*||_F^2, T_bar)``
   (the clipped barrier bounds tan z). ``lam ||K~||_F^2 <= V`` then gives
   every gain within ``rho = sqrt(V_bar / lam)`` of K*:
   ``K* - rho <= z <= K* + rho``. This holds under the perturbation bound
   (4) the LMI (13) assumes; the seed 003 gait (designs/biped6_blf.toml)
   keeps K between K(0) and K*, well inside (rho ~ 3e3 there).

10. **Premises of the proof (``Law.premises``, issue 29).**  Theorem 1
   needs (4) on the lumped term ``w = f + zeta - h`` of (10), with the law's
   u in it: ``Delta_v' = K(t) Delta + w``, so along any run ``w = v' - a_d -
   K(t) Delta`` from the plant's true acceleration. Read as
   ``||w||^2 <= zeta0 + zeta1 ||Delta||^2`` (Q_zeta = Q_x = I), its figure
   ``||w||^2 - zeta1 ||Delta||^2`` at a state is the least zeta0 for which it
   holds there. With seed 003's law (11) w contains the whole drift
   ``-M^-1 (C v + g)`` and the reference's ``-a_d``: tens of rad/s^2 on a
   walking gait against zeta0 = 1. The option ``feedforward`` cancels the
   model's f (and h) in u, which leaves the model's error alone in w. The
   other premises: LMI (13) (design), the attraction level
   ``(varrho + zeta0/2) / gamma`` inside the barrier level ``2 x+`` (design:
   V may grow below the attraction level, so only then does the barrier hold
   by the proof), and Delta(0) inside the barrier (the first sample).

K* (``A + B K*`` Hurwitz) is placed per joint: the pair (A, B) is n
decoupled double integrators (Brunovsky form), for which the extended
Ackermann formula the seed cites reduces to Ackermann's formula per chain
(:func:`synth.solvers.pole_placement.place_chains`, which re-checks the
closed-loop eigenvalues).  LMI (13) and the bisection on gamma go through
:func:`synth.solvers.lmi.solve` (each inequality named, its eigenvalues
re-checked in numpy).

**Structure of P (ours, lossless).**  With every chain placed at the same
poles, ``Q_x = I``, ``Q_zeta = I`` and ``D = B``, every matrix of (13) is
block diagonal over the joints' ``(q_i, v_i)`` pairs.  If a full P solves
(13), so does its pinching (keep each pair's 2 x 2 block, zero the rest):
pinching maps ``Sigma(P)`` to the pinching of ``Sigma(P)``, which keeps its
sign, and the box constraint ``mu I <= R P R <= t I`` likewise.  So (13) is
feasible iff the one-chain LMI (3 x 3) is: the bisection for gamma_max runs
on one chain.  The final P is the dense solve at the chosen gamma, pinched:
its entries between joints are solver noise (1e-12 of P and below, reported
as ``P_pinched_max_rel``) that the generated C would otherwise multiply out
every step; the certificate is re-checked on the full ``Sigma(P)`` of the
pinched P.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg.lapack import dgesdd as _dgesdd

from plants.model import configuration_box

from synth.errors import DesignError
from synth.options import RATE_HZ, Option, OptionError, Schema
from synth.solvers import pole_placement
from synth.solvers.lmi import Interior, Lmi, certified_relative, relative_margin, solve

SOURCE = "seed 003_f14b4773b26e8d85.txt eqs. (10)-(14), adaptation (12) as read in synth/laws/blf.py"

#: options of :func:`design`
OPTIONS = Schema(
    "law family 'blf'",
    Option("poles", [-40.0, -60.0], "1/s",
           "poles of each joint's error chain under K* (seed 003 after (12): A + B K* Hurwitz); values ours",
           kind="vector", high=0.0, high_open=True),
    Option("gamma", None, "1/s",
           "decay rate gamma of LMI (13) (seed 003 Theorem 1); unset: gamma_fraction x the largest feasible (ours)",
           low=0.0, low_open=True),
    Option("gamma_fraction", 0.5, "-",
           "gamma = gamma_fraction x the largest gamma for which LMI (13) is feasible, when gamma is unset; ours",
           low=0.0, high=1.0, low_open=True),
    Option("zeta1", 100.0, "1/s^4",
           "zeta1 of the perturbation bound (4) (seed 003), weight of Q_x in LMI (13); value ours",
           low=0.0, low_open=True),
    Option("zeta0", 1.0, "rad^2/s^4",
           "zeta0 of the perturbation bound (4) (seed 003); only sizes the reported attraction region; value ours",
           low=0.0),
    Option("range_fraction", 0.4, "-",
           "barrier box r_q = range_fraction x half of each joint's range (5) (seed 003); ours",
           low=0.0, high=1.0, low_open=True),
    Option("velocity_error_bound", None, "rad/s",
           "barrier box r_v on the velocity error; unset: the smallest URDF velocity limit (ours)",
           low=0.0, low_open=True),
    Option("p", 3.0, "-",
           "exponent p of (12) (seed 003 prints p in (0, 1]; (26) and a continuous adaptation need p > 2, "
           "module docstring item 6); value ours",
           low=2.0, low_open=True),
    Option("lam", 1.0, "-",
           "lambda of (12) and (14) (seed 003), weight of tr(K~'K~) in V; value ours",
           low=0.0, low_open=True),
    Option("varrho", 1.0, "-",
           "varrho of c1, c2 in (12) and (22)-(26) (seed 003); value ours",
           low=0.0, low_open=True),
    Option("k0", None, "1/s^2, 1/s",
           "K(0) diagonals [k_q (n), k_v (n)], all negative (seed 003 after (12): K(0) = |k_s|, k_s < 0); "
           "unset: K*",
           kind="vector", high=0.0, high_open=True),
    Option("barrier_clip", 0.99, "-",
           "z of (12) is clipped at barrier_clip x pi/2 in the discrete law so tan stays finite; ours",
           low=0.0, high=1.0, low_open=True, high_open=True),
    Option("lmi_eps", 1e-4, "-",
           "strictness margin of LMI (13): Sigma(P) <= -lmi_eps I; ours",
           low=0.0, low_open=True),
    Option("feedforward", "none", "-",
           "what the law feeds forward besides (11): 'none' (seed 003's u = M(q) K Delta), 'model' (u = M(q) K Delta "
           "+ C(q, v) v + g(q): the model's f = -M^-1 (C v + g) of (10) cancelled, so the lumped term w of (4) "
           "is the model's error minus h = a_d) or 'model_and_reference' (u = M(q) (K Delta + a_d) + C(q, v) v + "
           "g(q): f and h cancelled, w is the model's error only); ours, not the seed's (issue 29)",
           kind="str", choices=("none", "model", "model_and_reference")),
    Option("lmi_relative_margin", 1e-3, "-",
           "the final solve of LMI (13) asks Sigma(P) < 0 and R P R >= mu I for this Jacobi-scaled margin, "
           "the roundness t minimised again under it (synth.solvers.lmi.Interior); ours", low=0.0, low_open=True,
           high=0.1),
)

#: the LMI's scale: Sigma is not homogeneous in P, so R P R >= MU_SCALE I
#: (R = diag(box)) fixes it; ours
MU_SCALE = 1e-2

#: relative width of the gamma bracket at which the bisection stops; ours
GAMMA_BISECTION_REL = 1e-3

#: the bounded-real lemma's Hamiltonian has an eigenvalue on the imaginary
#: axis at the edge; |Re| below this, relative to max |A_K|, counts as on it
#: (eigenvalue round-off ~1e-13 relative; ours)
BRL_AXIS_REL = 1e-9


# ---------------------------------------------------------------------------
# LMI (13)
# ---------------------------------------------------------------------------

def sigma_matrix(P, A_K, gamma, zeta1, Q_x, Q_zeta, D):
    """Sigma(P) of LMI (13), numpy."""
    N = A_K.shape[0]
    Ag = A_K + gamma * np.eye(N)
    top = P @ Ag + Ag.T @ P + zeta1 * Q_x
    return np.block([[top, P @ D], [D.T @ P, -Q_zeta]])


def _solve_lmi13(A_K, D, *, gamma, zeta1, Q_x, Q_zeta, eps, box=None, relative_margin=None):
    """LMI (13) at a fixed gamma, through :func:`synth.solvers.lmi.solve`.

    Minimises t in ``mu I <= R P R <= t I`` with ``R = diag(box)`` (ours):
    the barrier ellipsoid, measured in units of the box it must fit in, is
    as round as the LMI allows, so no joint's error bound is much smaller
    than its share of the box. ``mu`` (:data:`MU_SCALE`) fixes the scale.
    With ``relative_margin`` (the design's final solve) it is solved again
    with both inequalities strictly inside by that Jacobi-scaled margin
    (:class:`synth.solvers.lmi.Interior`); the feasibility tests of the
    bisection solve once.

    Returns
    -------
    synth.solvers.lmi.LmiResult
        ``values["P"]``; ``margins`` holds the eigenvalue certificate of
        each named inequality.

    Raises
    ------
    DesignError
        Infeasible, or the certificate fails.
    """
    import cvxpy as cp

    N, m = D.shape
    P = cp.Variable((N, N), symmetric=True)
    t = cp.Variable()
    Ag = A_K + gamma * np.eye(N)
    R = np.diag(np.ones(N) if box is None else np.asarray(box, float))
    lmis = {
        "Sigma(P) < 0 (seed 003 eq. (13))": Lmi(
            expr=lambda: cp.bmat([[P @ Ag + Ag.T @ P + zeta1 * Q_x, P @ D], [D.T @ P, -Q_zeta]]),
            sense="<", margin=eps,
            value=lambda v: sigma_matrix(v["P"], A_K, gamma, zeta1, Q_x, Q_zeta, D)),
        "P > 0 (scaled: R P R >= mu I)": Lmi(
            expr=lambda: R @ P @ R, sense=">", margin=MU_SCALE, value=lambda v: R @ v["P"] @ R),
    }
    return solve(cp.Minimize(t), lmis, variables={"P": P},
                 what=f"LMI (13) of seed 003 at gamma = {gamma:.4g}, zeta1 = {zeta1:.4g}",
                 fix="lower gamma (or gamma_fraction), reduce zeta1 or move the poles further left",
                 extra_constraints=[R @ P @ R << t * np.eye(N)],
                 interior=None if relative_margin is None else Interior(relative_margin=relative_margin))


def _feasible(A_K, D, *, gamma, zeta1, Q_x, Q_zeta, eps) -> bool:
    try:
        _solve_lmi13(A_K, D, gamma=gamma, zeta1=zeta1, Q_x=Q_x, Q_zeta=Q_zeta, eps=eps)
    except DesignError:
        return False
    return True


def bounded_real_edge(A_K, D, *, zeta1, Q_x, Q_zeta, iterations: int = 60) -> float:
    """The gamma at which LMI (13) stops being strictly feasible, by the bounded-real lemma.

    Sigma(P) < 0 is feasible iff ``A_K + gamma I`` is Hurwitz and
    ``||Q_x^(1/2) (sI - A_K - gamma I)^-1 D Q_zeta^(-1/2)||_inf < zeta1^(-1/2)``
    (module docstring item 4): the norm is below the level iff the
    Hamiltonian has no eigenvalue on the imaginary axis. Bisection in numpy
    (microseconds a step); it only proposes where :func:`gamma_max_lmi`
    looks, the LMI solves decide.
    """
    N = A_K.shape[0]
    Bw = D @ np.linalg.inv(np.linalg.cholesky(Q_zeta)).T
    C = np.linalg.cholesky(Q_x).T
    level = 1.0 / math.sqrt(zeta1)
    scale = max(1.0, float(np.max(np.abs(A_K))))

    def below(g):
        A = A_K + g * np.eye(N)
        H = np.block([[A, Bw @ Bw.T / level ** 2], [-C.T @ C, -A.T]])
        return bool(np.min(np.abs(np.linalg.eigvals(H).real)) > BRL_AXIS_REL * scale)

    lo, hi = 0.0, -float(np.max(np.real(np.linalg.eigvals(A_K))))
    if not below(lo):
        return 0.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if below(mid) else (lo, mid)
    return lo


def gamma_max_lmi(A_K, D, *, zeta1, Q_x, Q_zeta, eps) -> float:
    """Largest gamma for which LMI (13) is feasible: the lower end of :func:`gamma_bracket_lmi`."""
    return gamma_bracket_lmi(A_K, D, zeta1=zeta1, Q_x=Q_x, Q_zeta=Q_zeta, eps=eps)[0]


def gamma_bracket_lmi(A_K, D, *, zeta1, Q_x, Q_zeta, eps) -> tuple:
    """The bracket ``(lo, hi)`` of the largest gamma for which LMI (13) is feasible, by bisection.

    The upper end starts at ``-max Re eig(A_K)`` (``A_K + gamma I`` must
    stay Hurwitz); the bracket is halved until its width is
    :data:`GAMMA_BISECTION_REL` of the upper end. Every end is decided by
    an LMI solve; the bounded-real edge (:func:`bounded_real_edge`) only
    places the first two solves, so a dozen solves become three or four.

    Returns
    -------
    tuple of float
        ``lo`` certified feasible, ``hi`` found infeasible (or the Hurwitz
        limit), ``hi - lo <= GAMMA_BISECTION_REL hi``; ``(0.0, 0.0)`` if even
        gamma = 0 is infeasible.
    """
    def feasible(g):
        return _feasible(A_K, D, gamma=g, zeta1=zeta1, Q_x=Q_x, Q_zeta=Q_zeta, eps=eps)

    hi = -float(np.max(np.real(np.linalg.eigvals(A_K))))
    lo = 0.0
    guess = bounded_real_edge(A_K, D, zeta1=zeta1, Q_x=Q_x, Q_zeta=Q_zeta)
    # the margin eps moves the LMI's edge a little below the exact one: try just below, then further
    for below in (0.5 * GAMMA_BISECTION_REL, 4.0 * GAMMA_BISECTION_REL):
        g = guess * (1.0 - below)
        if g <= 0.0:
            break
        if feasible(g):
            lo = g
            above = guess * (1.0 + 0.5 * GAMMA_BISECTION_REL)
            if above < hi and not feasible(above):
                hi = above
            break
        hi = g
    if lo == 0.0 and not feasible(0.0):
        return 0.0, 0.0
    while hi - lo > GAMMA_BISECTION_REL * hi:  # hi > 0: the poles are in the open left half plane
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def x_plus_from_ranges(P, r):
    """x+ so that ``{||Delta||_P^2 < 2 x+}`` fits the box ``|Delta_i| <= r_i``.

    Returns ``(x_plus, x_plus_eq6)``: ours (exact ellipsoid-in-box) and the
    lambda_min(P) form of (6) (conservative).
    """
    Pinv = np.linalg.inv(P)
    x_plus = float(np.min(r ** 2 / np.diag(Pinv))) / 2.0
    x_plus_eq6 = float(np.min(np.linalg.eigvalsh(P)) * np.min(r) ** 2) / 2.0
    return x_plus, x_plus_eq6


# ---------------------------------------------------------------------------
# The design
# ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class BLFDesign:
    """Gains and certificates of the barrier-Lyapunov adaptive law.

    Attributes
    ----------
    plant : plants.RigidBodyPlant
    period : float
        Loop period (s).
    poles : numpy.ndarray (2,)
        Poles of each joint's chain under K*.
    kq_star, kv_star : numpy.ndarray (n,)
        Diagonals of K* = [diag(kq*), diag(kv*)].
    K_star : numpy.ndarray (n, 2n)
    A, B : numpy.ndarray
        Brunovsky pair of (10); D = B.
    placement_eig_error : float
        Certificate of the pole placement: largest relative distance of the
        eigenvalues of A + B K* from the requested poles.
    gamma, gamma_max : float
        Decay rate used in (13) and the largest feasible one found.
    gamma_max_bracket : tuple
        ``(lo, hi)`` of the bisection: lo feasible (= gamma_max), hi not.
    lmi_solve : dict
        The final solve of (13): optimum, back-off, margins
        (:meth:`synth.solvers.lmi.LmiResult.summary`).
    lmi_relative_margins, lmi_certified_relative : dict
        Relative (Jacobi-scaled) margins of Sigma(P) < 0 and P > 0 for the
        pinched P, and the minimum each had to reach.
    zeta0, zeta1 : float
    Q_x, Q_zeta : numpy.ndarray
    P : numpy.ndarray (2n, 2n)
        Zero between joints (module docstring, structure of P).
    P_pinched_max_rel : float
        Largest entry between joints of the dense solve, relative to the
        largest of P: what the pinching dropped.
    sigma_max_eig, P_min_eig : float
        Certificate of (13), recomputed in numpy from P: max eigenvalue of
        Sigma(P) (< 0) and min eigenvalue of P (> 0).
    r : numpy.ndarray (2n,)
        Box half-widths the barrier set fits in.
    x_plus, x_plus_eq6 : float
    p, lam, varrho, c1, c2, c1_printed, c2_printed : float
    k0 : numpy.ndarray (2n,)
        K(0) diagonals [k_q(0), k_v(0)].
    z_clip : float
    u_min, u_max : numpy.ndarray (n,)
    options : dict
        The validated options.
    """

    plant: object
    period: float
    poles: np.ndarray
    kq_star: np.ndarray
    kv_star: np.ndarray
    K_star: np.ndarray
    A: np.ndarray
    B: np.ndarray
    placement_eig_error: float
    gamma: float
    gamma_max: float
    gamma_max_bracket: tuple
    lmi_solve: dict
    lmi_relative_margins: dict
    lmi_certified_relative: dict
    zeta0: float
    zeta1: float
    Q_x: np.ndarray
    Q_zeta: np.ndarray
    P: np.ndarray
    P_pinched_max_rel: float
    sigma_max_eig: float
    P_min_eig: float
    r: np.ndarray
    x_plus: float
    x_plus_eq6: float
    p: float
    lam: float
    varrho: float
    c1: float
    c2: float
    c1_printed: float
    c2_printed: float
    k0: np.ndarray
    z_clip: float
    u_min: np.ndarray
    u_max: np.ndarray
    options: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.plant.nq

    def attraction_level(self) -> float:
        """||Delta||_P^2 below which V may grow: (varrho + zeta0/2) / gamma."""
        return (self.varrho + 0.5 * self.zeta0) / self.gamma

    def summary(self) -> dict:
        """JSON-able numbers for metrics.json."""
        return {
            "family": "blf",
            "rate_hz": 1.0 / self.period,
            "poles": self.poles.tolist(),
            "kq_star": float(self.kq_star[0]),
            "kv_star": float(self.kv_star[0]),
            "A_BK_max_real_eig": float(np.max(np.real(np.linalg.eigvals(self.A + self.B @ self.K_star)))),
            "pole_placement_eig_error": self.placement_eig_error,
            "gamma": self.gamma,
            "gamma_max": self.gamma_max,
            "gamma_max_bracket": list(self.gamma_max_bracket),
            "lmi_backoff": self.lmi_solve["backoff"],
            "lmi_t_optimum": self.lmi_solve["optimum"],
            "lmi_relative_margins": dict(self.lmi_relative_margins),
            "lmi_certified_relative_margins": dict(self.lmi_certified_relative),
            "zeta1": self.zeta1,
            "lmi_sigma_max_eig": self.sigma_max_eig,
            "lmi_P_min_eig": self.P_min_eig,
            "P_cond": float(np.linalg.cond(self.P)),
            "P_pinched_max_rel": self.P_pinched_max_rel,
            "x_plus": self.x_plus,
            "x_plus_eq6": self.x_plus_eq6,
            "p": self.p, "lambda": self.lam, "varrho": self.varrho,
            "c1": self.c1, "c2": self.c2, "c1_printed": self.c1_printed, "c2_printed": self.c2_printed,
            "attraction_level_P": self.attraction_level(),
            "barrier_level_P": 2.0 * self.x_plus,
            "zeta0": self.zeta0,
            "feedforward": self.options.get("feedforward", "none"),
        }

    def report_lines(self) -> list:
        """Markdown for report.md."""
        s = self.summary()
        return [
            "### Barrier-Lyapunov adaptive design (seed 003 eqs. (11)-(13))",
            "",
            f"- K* = [diag({s['kq_star']:.4g}), diag({s['kv_star']:.4g})] places each joint chain at "
            f"{self.poles.tolist()} rad/s (Ackermann per chain; closed-loop eigenvalues within "
            f"{self.placement_eig_error:.1e} of the poles); max Re eig(A + B K*) = {s['A_BK_max_real_eig']:.4g}.",
            f"- LMI (13) (cvxpy + Clarabel): gamma = {self.gamma:.4g} (largest feasible {self.gamma_max:.4g}, "
            f"bisection bracket [{self.gamma_max_bracket[0]:.6g}, {self.gamma_max_bracket[1]:.6g}]); P solved with "
            f"every inequality strictly inside (roundness t {self.lmi_solve['backoff']:.3g} above its optimum "
            f"{self.lmi_solve['optimum']:.4g}): relative margins Sigma {self.lmi_relative_margins['sigma']:.3g} >= "
            f"{self.lmi_certified_relative['sigma']:.3g}, P {self.lmi_relative_margins['P']:.3g} >= "
            f"{self.lmi_certified_relative['P']:.3g}; "
            f"zeta1 = {self.zeta1:.4g}, Q_x = Q_zeta = I; certificate max eig Sigma(P) = {self.sigma_max_eig:.3e} < 0, "
            f"min eig P = {self.P_min_eig:.4g}, cond P = {s['P_cond']:.4g}; entries between joints "
            f"(solver noise, at most {self.P_pinched_max_rel:.1e} of P) set to zero, certificate re-checked.",
            f"- Barrier: x+ = {self.x_plus:.4g} (exact ellipsoid-in-box; the lambda_min form of (6) gives "
            f"{self.x_plus_eq6:.4g}), box r_q = {np.round(self.r[:self.n], 4).tolist()} rad, "
            f"r_v = {np.round(self.r[self.n:], 4).tolist()} rad/s.",
            f"- Adaptation (12): p = {self.p:g}, lambda = {self.lam:g}, varrho = {self.varrho:g}; "
            f"c1 = {self.c1:.4g}, c2 = {self.c2:.4g} (printed formulas would give {self.c1_printed:.4g}, "
            f"{self.c2_printed:.4g}); z clipped at {self.z_clip:.4g} rad.",
            f"- Perturbation bound (4): zeta0 = {self.zeta0:.4g} rad^2/s^4, zeta1 = {self.zeta1:.4g}; attraction level "
            f"(varrho + zeta0/2) / gamma = {self.attraction_level():.4g} against the barrier level 2 x+ = "
            f"{2.0 * self.x_plus:.4g}; feedforward: {self.options.get('feedforward', 'none')} "
            f"({READINGS[self.options.get('feedforward', 'none')]}).",
        ]


def _vector_of(opt: dict, key: str, length: int, what: str) -> np.ndarray:
    v = np.asarray(opt[key], dtype=float).reshape(-1)
    if v.shape != (length,):
        raise OptionError(f"law family 'blf': option {key!r} = {opt[key]!r}: needs {length} numbers ({what})", key)
    return v


def design(plant, *, rate_hz: float, **options) -> BLFDesign:
    """Design the barrier-Lyapunov adaptive law for a fully actuated robot.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    rate_hz : float
        Loop rate (Hz).
    **options
        See :data:`OPTIONS`.

    Returns
    -------
    BLFDesign

    Raises
    ------
    synth.options.OptionError
        Unknown options, wrong types or out-of-range values (names the key).
    DesignError
        Pole placement, LMI (13) infeasible or its certificate failing.
    """
    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    n = plant.nq
    poles = _vector_of(opt, "poles", 2, "one pair per joint chain [q, v], e.g. [-40, -60]")

    A, B = pole_placement.brunovsky(n)
    placed = pole_placement.place_chains(n, poles)
    K = placed.K
    kq, kv = placed.gains[:, 0].copy(), placed.gains[:, 1].copy()
    A_K = A + B @ K

    Q_x, Q_zeta = np.eye(2 * n), np.eye(n)
    zeta1, eps = opt["zeta1"], opt["lmi_eps"]
    # one chain of (10) under K*: every joint's is the same (module docstring, structure of P)
    a_chain = np.array([[0.0, 1.0], [kq[0], kv[0]]])
    d_chain = np.array([[0.0], [1.0]])
    one = {"zeta1": zeta1, "Q_x": np.eye(2), "Q_zeta": np.eye(1), "eps": eps}
    g_max, g_hi = gamma_bracket_lmi(a_chain, d_chain, **one)
    if opt["gamma"] is None:
        if g_max <= 0:
            raise DesignError(f"blf: LMI (13) is infeasible even for gamma = 0 with zeta1 = {zeta1}; "
                              "the perturbation gain is too large for A + B K*: reduce zeta1 or move the "
                              "poles further left")
        gamma = opt["gamma_fraction"] * g_max
    else:
        gamma = opt["gamma"]
    v_bound = float(np.min(plant.v_max)) if opt["velocity_error_bound"] is None else opt["velocity_error_bound"]
    # a continuous joint: half a turn (pi), the widest error that is not the same angle again (ours)
    lo, hi = configuration_box(plant)
    half = 0.5 * (hi - lo)
    r = np.concatenate([opt["range_fraction"] * half, np.full(n, v_bound)])
    solved = _solve_lmi13(A_K, B, gamma=gamma, zeta1=zeta1, Q_x=Q_x, Q_zeta=Q_zeta, eps=eps, box=r,
                          relative_margin=opt["lmi_relative_margin"])
    dense = solved.values["P"]
    joint = np.arange(2 * n) % n
    between = joint[:, None] != joint[None, :]
    P = np.where(between, 0.0, dense)
    pinched_rel = float(np.max(np.abs(dense[between]), initial=0.0) / np.max(np.abs(dense)))
    S = sigma_matrix(P, A_K, gamma, zeta1, Q_x, Q_zeta, B)
    s_max = float(np.max(np.linalg.eigvalsh(0.5 * (S + S.T))))
    p_min = float(np.min(np.linalg.eigvalsh(P)))
    # the certificate of the P the law uses, re-checked by the same relative margins as the solve
    # (cannot fail by the pinching argument; checked, not assumed)
    rel = {"sigma": relative_margin(S, "<"), "P": relative_margin(P, ">")}
    need = {"sigma": certified_relative(S.shape[0]), "P": certified_relative(P.shape[0])}
    if not (s_max < 0.0 and p_min > 0.0 and all(rel[k] >= need[k] for k in rel)):
        raise DesignError(f"blf: the pinched P fails LMI (13) (max eig Sigma {s_max:.3g}, min eig P {p_min:.3g}, "
                          f"relative margins {rel} against {need}); lower gamma_fraction or raise lmi_eps")

    x_plus, x_plus_eq6 = x_plus_from_ranges(P, r)

    p, lam, varrho = opt["p"], opt["lam"], opt["varrho"]
    a, b = (p - 1.0) / p, (p + 1.0) / p
    k = varrho * p * math.pi / (2.0 * x_plus)
    c1 = k * lam ** a
    c2 = k * lam ** b * n ** (1.0 / p)
    c1_printed = (lam * varrho * p * math.pi / x_plus) ** a
    c2_printed = (lam * varrho * p * math.pi / x_plus) ** b

    if opt["k0"] is None:
        k0 = np.concatenate([kq, kv])
    else:
        k0 = _vector_of(opt, "k0", 2 * n, f"[k_q(0) ({n}), k_v(0) ({n})], all negative")
    tau = np.asarray(plant.tau_max, float)
    return BLFDesign(
        plant=plant, period=1.0 / rate_hz, poles=poles, kq_star=kq, kv_star=kv,
        K_star=K, A=A, B=B, placement_eig_error=placed.eig_error, gamma=gamma, gamma_max=g_max,
        gamma_max_bracket=(g_max, g_hi), lmi_solve=solved.summary(), lmi_relative_margins=rel,
        lmi_certified_relative=need,
        zeta0=opt["zeta0"], zeta1=zeta1, Q_x=Q_x, Q_zeta=Q_zeta, P=P, P_pinched_max_rel=pinched_rel,
        sigma_max_eig=s_max,
        P_min_eig=p_min, r=r, x_plus=x_plus, x_plus_eq6=x_plus_eq6, p=p, lam=lam, varrho=varrho,
        c1=c1, c2=c2, c1_printed=c1_printed, c2_printed=c2_printed, k0=k0,
        z_clip=opt["barrier_clip"] * math.pi / 2.0, u_min=-tau, u_max=tau, options=opt)


# ---------------------------------------------------------------------------
# The law
# ---------------------------------------------------------------------------

#: floor on sig2 inside pow(sig2, -1/p) so that K~ = 0 gives 0, not 0 * inf (ours)
SIG2_FLOOR = 1e-20


def barrier_z(design: BLFDesign, delta) -> np.ndarray:
    """z(Delta) = pi ||Delta||_P^2 / (4 x+) (12), numpy; rows of delta are samples."""
    d = np.atleast_2d(delta)
    return math.pi * np.einsum("ij,jk,ik->i", d, design.P, d) / (4.0 * design.x_plus)


def barrier_margin(design: BLFDesign, delta) -> np.ndarray:
    """1 - ||Delta||_P^2 / (2 x+): 1 at Delta = 0, 0 on the barrier (tan's pole)."""
    return 1.0 - barrier_z(design, delta) / (math.pi / 2.0)


def gain_range(design: BLFDesign) -> float:
    """rho of item 9 of the module docstring: every gain of K(t) stays within rho of K*.

    ``rho = sqrt(V_bar / lam) = hypot(sqrt(tan^p(z_clip) / lam), max(||K~(0)||_F,
    sqrt(T_bar)))``, in that form so that no square overflows; inf (an
    unbounded range) where the bound itself exceeds double precision.
    """
    d = design
    a = (d.p - 1.0) / d.p
    with np.errstate(over="ignore"):
        z_att = min(math.pi * d.attraction_level() / (4.0 * d.x_plus), d.z_clip)
        tan_att = np.float64(math.tan(z_att))
        gam_att = tan_att ** (d.p - 1.0) + tan_att ** (d.p + 1.0)
        pi_att = d.p * math.pi / (2.0 * d.x_plus) * gam_att * d.zeta0 / 2.0
        t_bar = (pi_att / d.c1) ** (1.0 / a)
        barrier = np.float64(math.tan(d.z_clip)) ** d.p / d.lam
    kt0 = d.k0 - np.concatenate([d.kq_star, d.kv_star])
    return math.hypot(math.sqrt(barrier), max(math.hypot(*kt0), math.sqrt(t_bar)))


def law(design: BLFDesign):
    """The law (11) with adaptation (12) as a :class:`synth.law.Law`.

    Layout: ``x = [q, v]``, ``r = [q_d, v_d, a_d]`` (a_d used only with
    ``feedforward = "model_and_reference"``), ``z = [k_q (n), k_v (n)]`` the
    diagonals of K(t). ``Law.premises``: :func:`premises`.

    Certificate (``Law.certificate``): the barrier margin
    ``1 - ||Delta||_P^2 / (2 x+)`` (:func:`barrier_margin`), a level of the
    barrier Lyapunov function: it is >= 0 exactly while tan's argument
    ``z(Delta)`` of (12) is below pi/2, the set the BLF proof keeps Delta in
    (the proof holds inside it and says nothing outside, where tan has its
    pole and the law runs on the clipped ``z_clip``).
    """
    from synth.law import Law, make_certificate, make_step, robot_signal_names

    d = design
    n = d.n
    T = d.period
    P = ca.DM(d.P)
    kstar = np.concatenate([d.kq_star, d.kv_star])
    x = ca.SX.sym("x", 2 * n)
    r = ca.SX.sym("r", 3 * n)
    z = ca.SX.sym("z", 2 * n)
    delta = x - r[:2 * n]
    kq, kv = z[:n], z[n:]
    # (11): g^-1 K Delta = M(q) K Delta, by RNEA with no velocity and no gravity (O(n), no M formed); with
    # the option feedforward, the model's C v + g (and M a_d) too: one RNEA pass (module docstring, item 10)
    u = _torque(d.plant, d.options.get("feedforward", "none"), x, r, kq * delta[:n] + kv * delta[n:])
    Pd = ca.mtimes(P, delta)
    zz = ca.fmin(math.pi * ca.dot(delta, Pd) / (4.0 * d.x_plus), d.z_clip)
    tz = ca.tan(zz)
    Gam = tz ** (d.p - 1.0) + tz ** (d.p + 1.0)                 # Gamma of (12)
    y = Pd[n:]                                                   # B' P Delta
    aq = kq - kstar[:n]
    av = kv - kstar[n:]
    sig2 = aq * aq + av * av                                     # diag(K~ K~')
    s_lo = ca.fmax(sig2, SIG2_FLOOR) ** (-1.0 / d.p)
    if float(d.p).is_integer():
        # sig2^(1/p) = sig2 s_lo^(p-1) for sig2 >= SIG2_FLOOR: one root per joint serves both
        # powers, the other is p - 2 multiplies (below the floor both forms are < 1e-20^(1/p)
        # and multiply |a| < 1e-10); ours, for the cost of the step on the target
        s_hi = sig2 * s_lo ** (d.p - 1.0)
    else:
        s_hi = sig2 ** (1.0 / d.p)
    drive = d.p * math.pi / (2.0 * d.x_plus) * Gam
    kq_dot = -(d.c1 * s_lo * aq + d.c2 * s_hi * aq + drive * y * delta[:n]) / (2.0 * d.lam)
    kv_dot = -(d.c1 * s_lo * av + d.c2 * s_hi * av + drive * y * delta[n:]) / (2.0 * d.lam)
    z_next = z + T * ca.vertcat(kq_dot, kv_dot)
    step = make_step("blf", x, r, z, u, z_next)
    # certificate: the barrier margin 1 - ||Delta||_P^2 / (2 x+) (barrier_margin), the same
    # quadratic form as the adaptation's; >= 0 exactly where tan's argument z(Delta) of (12)
    # is below pi/2, the region the barrier Lyapunov function (and so the proof) covers
    margin = 1.0 - ca.dot(delta, Pd) / (2.0 * d.x_plus)
    certificate = make_certificate("blf", x, r, z, margin)

    ref = _numpy_step(d)
    names = d.plant.joint_names
    rho = gain_range(d)  # module docstring, item 9
    return Law(
        name="blf", step=step, numpy_step=ref, z0=d.k0.copy(), u_min=d.u_min, u_max=d.u_max, period=T,
        z_min=kstar - rho, z_max=kstar + rho,
        **robot_signal_names(names),
        z_names=tuple(f"kq_{j}" for j in names) + tuple(f"kv_{j}" for j in names),
        source=SOURCE, certificate=certificate, numpy_certificate=_numpy_certificate(d),
        certificate_what="barrier margin 1 - ||q - q_d, v - v_d||_P^2 / (2 x+): >= 0 inside the barrier "
                         "(tan's argument of (12) below pi/2), where the BLF proof holds",
        premises=premises(d))


#: the readings of the law whose lumped term (4) the report sets side by side (option feedforward)
READINGS = {"none": "seed 003's law (11)", "model": "the model's M^-1 (C v + g) fed forward",
            "model_and_reference": "the model's M^-1 (C v + g) and h = a_d fed forward"}


def _torque(plant, feedforward: str, x, r, kdelta):
    """u of (11) with the option ``feedforward`` (CasADi): M K Delta, + C v + g, or M (K Delta + a_d) + C v + g."""
    n = plant.nq
    if feedforward == "none":
        return plant.mass_times(x[:n], kdelta)
    acc = kdelta if feedforward == "model" else kdelta + r[2 * n:]
    return plant.inverse_dynamics(x[:n], x[n:], acc)


def premises(d: BLFDesign) -> tuple:
    """What Theorem 1 of seed 003 needs (module docstring, item 10), as :class:`synth.premises.Premise` values."""
    from synth.premises import Premise, reading, run_figure

    n = d.n
    x, r, z = ca.SX.sym("x", 2 * n), ca.SX.sym("r", 3 * n), ca.SX.sym("z", 2 * n)
    tau, a = ca.SX.sym("tau", n), ca.SX.sym("a", n)
    delta = x - r[:2 * n]
    kdelta = z[:n] * delta[:n] + z[n:] * delta[n:]
    w = a - r[2 * n:] - kdelta                       # the lumped term f + zeta - h of (10), with u of (11)
    figure = ca.dot(w, w) - d.zeta1 * ca.dot(delta, delta)
    level = ca.dot(delta, ca.mtimes(ca.DM(d.P), delta)) / (2.0 * d.x_plus)
    s_att, barrier = d.attraction_level(), 2.0 * d.x_plus
    plant, rate_hz, opt = d.plant, 1.0 / d.period, dict(d.options)

    def tighten(zeta0):
        """LMI (13) solved again with the least zeta0, and the attraction region it then gives."""
        again = design(plant, rate_hz=rate_hz, **{**opt, "zeta0": float(zeta0)})
        att, bar = again.attraction_level(), 2.0 * again.x_plus
        # the attraction region {||Delta||_P^2 <= att} reaches |Delta_i| = sqrt(att (P^-1)_ii) on each axis
        reach = np.sqrt(att * np.diag(np.linalg.inv(again.P)))
        return {"zeta0": float(zeta0), "zeta1": again.zeta1, "gamma": again.gamma,
                "lmi_sigma_max_eig": again.sigma_max_eig, "lmi_holds": bool(again.sigma_max_eig < 0.0),
                "P_unchanged": bool(np.array_equal(again.P, d.P)),
                "attraction_level_P": att, "barrier_level_P": bar, "attraction_over_barrier": att / bar,
                "attraction_reach_q_rad": float(np.max(reach[:n])), "attraction_reach_v_rad_s": float(np.max(reach[n:])),
                "barrier_box_q_rad": float(np.min(again.r[:n])),
                "holds": bool(again.sigma_max_eig < 0.0 and att < bar)}

    return (
        Premise("lmi_13", "LMI (13)", f"Sigma(P) < 0 at gamma = {d.gamma:.4g}, zeta1 = {d.zeta1:.4g} "
                "(seed 003 Theorem 1)", "design", bound=0.0, value=d.sigma_max_eig, held=d.sigma_max_eig < 0.0,
                unit="(max eigenvalue)"),
        Premise("perturbation_bound_4", "perturbation bound (4)",
                f"||w||^2 <= zeta0 + zeta1 ||Delta||^2 with zeta1 = {d.zeta1:.4g} at every instant, w = f + zeta "
                "- h of (10) with the law's u, i.e. v' - a_d - K(t) Delta from the plant's true acceleration",
                "run", bound=d.zeta0, unit="rad^2/s^4", figure=run_figure("blf_4", x, r, z, tau, a, figure),
                readings={f"feedforward = '{k}' ({v})": reading(f"blf_{k}", x, r, z, _torque(plant, k, x, r, kdelta))
                          for k, v in READINGS.items()},
                why="the figure ||w||^2 - zeta1 ||Delta||^2 is the least zeta0 for which (4) holds at that state",
                then="the barrier set and the gains' range were kept by the runs (barrier_set check, certificate "
                     "margin), not by the proof",
                tighten=tighten),
        Premise("attraction_inside_barrier", "attraction region inside the barrier",
                f"(varrho + zeta0/2) / gamma < 2 x+ (||Delta||_P^2 levels; V may grow below the first, the barrier "
                f"is the second)", "design", bound=barrier, value=s_att, held=s_att < barrier, unit="||Delta||_P^2"),
        Premise("initial_inside_barrier", "Delta(0) inside the barrier",
                "||Delta(0)||_P^2 / (2 x+) - 1 < 0 at the first sample", "initial", bound=0.0, unit="-",
                figure=run_figure("blf_initial", x, r, z, tau, a, level - 1.0),
                then="the run started outside the barrier set: where it went was shown by simulation"),
        # the theorem's conclusion rather than a premise, listed with them: a run that left the barrier (between
        # the samples (4) is checked at, or past the clip of z the discrete law adds) is not the theorem's run
        Premise("inside_barrier", "the run inside the barrier set", "the law's certificate margin 1 - "
                "||Delta||_P^2 / (2 x+) >= 0 at every sample (Theorem 1 keeps Delta there)", "certificate",
                then="the samples outside the barrier ran on the clipped z: shown by simulation only"),
    )


def _numpy_certificate(d: BLFDesign):
    """The barrier margin in numpy (:func:`barrier_margin` of Delta = x - r[:2n]).

    One sample's quadratic form written out (``barrier_margin`` takes rows of
    samples through ``einsum``, five times the cost of a call here; the
    certificate comparison calls this at every sample of a run).
    """
    n = d.n
    P, den = d.P, 4.0 * d.x_plus

    def margin(x, r, z):
        delta = np.asarray(x, float) - np.asarray(r, float)[:2 * n]
        return float(1.0 - (math.pi * (delta @ P @ delta) / den) / (math.pi / 2.0))

    return margin


def _svd(A):
    """``numpy.linalg.svd(A, full_matrices=False)`` through LAPACK's dgesdd directly (the routine numpy
    calls; half the call overhead, which counts at 50,000 calls a run); LinAlgError as numpy's."""
    U, sv, Vt, info = _dgesdd(A, compute_uv=1, full_matrices=0)
    if info != 0:
        raise np.linalg.LinAlgError("SVD did not converge" if info > 0 else f"dgesdd: argument {-info} invalid")
    return U, sv, Vt


def _block_diagonals(K):
    """Views of the diagonals of the two n x n blocks of a C-ordered n x 2n matrix (K_q's and K_v's)."""
    n = K.shape[0]
    flat = K.reshape(-1)  # a view for a C-contiguous K
    return flat[0:n * (2 * n + 1):2 * n + 1], flat[n:n + n * (2 * n + 1):2 * n + 1]


def _numpy_step(d: BLFDesign):
    """The law's independent numpy step, written with the full matrix form of (12).

    Uses Pinocchio for M, the SVD for the matrix powers of K~'K~, and the
    projection onto S of the data term; independent of the CasADi step.
    Everything that does not depend on (x, r, z) is computed once here (the
    step runs 50,000 times a seed 003 run).
    """
    from plants.reference import PinocchioDynamics

    dyn = PinocchioDynamics(d.plant)
    n = d.n
    Kstar = d.K_star
    P = d.P
    BtP = d.B.T @ d.P
    z_den = 4.0 * d.x_plus
    gain = d.p * math.pi / (2.0 * d.x_plus)        # p pi / (2 x+) of the data term
    # K~ (K~'K~)^s on the range of K~'K~ is U S^(1+2s) V' (K~ = U S V'), s = -1/p and +1/p
    e_lo, e_hi = 1.0 - 2.0 / d.p, 1.0 + 2.0 / d.p
    c1, c2, den = d.c1, d.c2, 2.0 * d.lam
    K = np.zeros((n, 2 * n))                       # K(z): rewritten at each call, only its two diagonals
    K_q, K_v = _block_diagonals(K)
    feedforward = d.options.get("feedforward", "none")

    def powered(U, sv, Vt, e):
        if e > 0:  # 0^e = 0: the singular values of the null space give 0 as they should
            return (U * sv ** e) @ Vt
        w = np.zeros_like(sv)
        pos = sv > 0
        w[pos] = sv[pos] ** e
        return (U * w) @ Vt

    def numpy_step(x, r, z):
        x = np.asarray(x, float)
        r = np.asarray(r, float)
        z = np.asarray(z, float)
        delta = x - r[:2 * n]
        K_q[:] = z[:n]
        K_v[:] = z[n:]
        if feedforward == "none":
            u = dyn.M(x[:n]) @ (K @ delta)
        else:  # item 10: the model's C v + g (and M a_d), from Pinocchio's matrices as printed
            acc = K @ delta + (r[2 * n:] if feedforward == "model_and_reference" else 0.0)
            u = dyn.M(x[:n]) @ acc + dyn.C(x[:n], x[n:]) @ x[n:] + dyn.g(x[:n])
        zb = min(math.pi * delta @ P @ delta / z_den, d.z_clip)
        t = math.tan(zb)
        Gam = t ** (d.p - 1.0) + t ** (d.p + 1.0)
        U, sv, Vt = _svd(K - Kstar)
        data = gain * Gam * ((BtP @ delta)[:, None] * delta[None, :])  # B'P Delta Delta' (np.outer's product)
        Kdot_full = -(c1 * powered(U, sv, Vt, e_lo) + c2 * powered(U, sv, Vt, e_hi) + data) / den
        # the projection onto S keeps the two blocks' diagonals: z's coordinates of it
        dq, dv = _block_diagonals(Kdot_full)
        return u, z + d.period * np.concatenate([dq, dv])

    return numpy_step


__all__ = ["BLFDesign", "OPTIONS", "SOURCE", "barrier_margin", "barrier_z", "design", "gain_range", "law"]
