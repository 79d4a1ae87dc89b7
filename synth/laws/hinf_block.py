r"""Discrete-time H-infinity tracking by Block Control (seed 000, eqs. 5-18).

Seed 000 (000_25ec0fb1e5f90452.txt), Osuna-Ibarra, Caballero-Barragan,
Loukianov & Bayro-Corrochano, IFAC 2017. For the Euler-discretized robot
(5) ``x1+ = x1 + delta x2``, ``x2+ = x2 + delta M^-1 (-C x2 - G + tau + f)``
and the reference x1ref:

Step 1 (7)-(14)::

    e1   = x1 - x1ref,             e01+ = e01 + delta e1            (7)
    e2   = delta x2 - (L0 + F0) e01 - (L1 + F1 - I) e1               (12)

with ``[F0, F1]`` the gain (4) of the game on ``A1 = [[I, delta I],
[L0, L1]]``, ``B1 = [0; I]`` (9). Step 2 (15)-(18)::

    e2+  = g(e1bar, e2) + delta^2 M^-1 tau + f2bar                   (15)
    delta^2 M^-1 tau = -g + L2 e02 + L3 e2 + v2,   v2 = F2 [e02; e2]  (16), (18)
    e02+ = e02 + delta e2

with ``F2 = [F20, F21]`` the gain (4) of the game on ``A2 = [[I, delta I],
[L2, L3]]``, ``B2 = [0; I]`` (17), and (15)::

    g = -[delta M^-1 C + K1] K0 e01 - [delta M^-1 C K1 + delta K0 + K1^2] e1
        - [delta M^-1 C + K1 - I] e2 - delta^2 M^-1 G,
    K0 = L0 + F0,  K1 = L1 + F1 - I.

What tau reduces to. By (13), ``K0 e01 + K1 e1 + e2 = delta x2``, so every
``delta M^-1 C`` term in g collects into ``delta^2 M^-1 C x2`` and (16)
becomes, after multiplying by ``M / delta^2``::

    tau = M(x1) w + C(x1, x2) x2 + G(x1) = RNEA(x1, x2, w),
    w = delta^-2 [ K1 K0 e01 + (K1^2 + delta K0) e1
                   + (L3 + F21 + K1 - I) e2 + (L2 + F20) e02 ].

M^-1 cancels: the generated step is one inverse-dynamics pass with the
acceleration w (no matrix inverse, no linear solve). The numpy step
evaluates (12), (15), (16) as printed, with Pinocchio's M, C, G and an
explicit M^-1, so the two paths share only the gains.

Signals. ``x = [q, v]`` (x1, x2), ``r = [q_d, v_d, a_d]`` (INTERFACES.md);
the law uses q_d only: the reference increment enters (7) as the unknown
unmatched disturbance f1bar, which the H-infinity design attenuates (the
paper's point: the derivative of the reference need not be known). The
internal state is ``z = [e01, e02]``, both zero at start.

Weights (options ``C``, ``D``). Both games use ``z = C_i e + D_i v`` of
eq. (1). For any n the weights are given as a block pattern kron'ed with
I_n: ``C_i = kron(C, I_n)`` with C a p x 2 pattern (rows ``[c_e0, c_e]``)
and ``D_i = kron(D, I_n)`` with D a p-vector. Seed 000 Section 5 prints
``C_i = [[0, 0], [0, I6]]``, ``D_i = [0, I6]'``, i.e. ``C = [[0, 0], [0, 1]]``,
``D = [0, 1]`` (the defaults). Those give ``C'D = [0; I] != 0`` although
(1) assumes ``C'D = 0``; the ``reading`` option says which game is solved
(:mod:`synth.solvers.game_riccati`).

Sampled-data check (ours). The design assumes the Euler model (5); the
continuous plant under a zero-order hold moves ``x1`` by
``delta x2 + delta^2/2 a`` per sample, and ``a = w`` is O(delta^-2), so
the neglected term is of the same order as the designed dynamics. The
design therefore reports the spectral radius of the loop for a
unit-inertia plant (``M = I, C = G = 0``, where computed torque is exact)
both with the Euler model and with the exact ZOH, and raises DesignError
when the ZOH loop is unstable (option ``check_sampled``).

Range of z (ours, for the generated wrapper; ``Law.z_min``/``z_max``).
With the model's own M, C, G (computed torque exact) the loop is the
unit-inertia loop of :func:`sampled_loop`; in the error state
``xi = [e1, v, e01, e02]`` it reads ``xi+ = A xi - E d`` with the reference
increment ``d(k) = q_d(k+1) - q_d(k)`` and ``E = [I; 0; 0; 0]``. Hence
the peak-to-peak (l1) bound

    |e0_i(k)| <= sum_k |C A^k|_i . xi0_max + sum_k |C A^k E|_i . span,

``C`` selecting ``[e01, e02]``, with the error bound ``|e1(0)| <=
span = q_max - q_min`` (q and q_d lie in the joint range), ``|v(0)| <=
v_max``, ``e0(0) = 0`` and every increment ``|d| <= span`` (the only
bound a reference in the joint range has). It is taken over the Euler and
the ZOH loop (whichever are stable) and symmetric. Source: the design's
gains F (eq. 4) in the loop (7)-(18); the series is summed until its
terms fall below :data:`L1_TAIL_REL` of the first. On the designs' runs
(arm3, biped6) |e0| stays below 4 % of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from plants.reference import PinocchioDynamics

from synth.errors import DesignError
from synth.law import Law, make_step, robot_signal_names
from synth.options import RATE_HZ, Option, OptionError, Schema
from synth.solvers import game_riccati as gr

SOURCE = ("seed 000 (000_25ec0fb1e5f90452.txt), Osuna-Ibarra et al. 2017, Block Control "
          "eqs. (7)-(18), game Riccati eqs. (2)-(4)")

#: the design's gamma must be at least this fraction above gamma* (the upper end of the bisection
#: bracket, itself within GAMMA_RTOL = 1e-6 of the edge): at gamma* the game Riccati solution blows
#: up, so gains designed within a few bracket widths of it depend on rounding; 1e-3 is 1000 bracket
#: widths (ours). Seed 000's gamma = 3.2 is 3.2 gamma* on its designs.
GAMMA_ABOVE_STAR = 1e-3

_L_DOC = ("design matrix {name} of {eq} (seed 000); a number (times I_n), n diagonal entries or an (n, n) "
          "matrix; default I (seed 000 Sec. 5: L0 = L1 = L2 = L3 = I6)")

OPTIONS = Schema(
    "law family 'hinf_block'",
    Option("gamma", 3.2, "-", "attenuation level of both game Riccati steps (seed 000 eq. 1); default: "
           "seed 000 Sec. 5", low=0.0, low_open=True),
    Option("reading", "exact", "-", "reading of the garbled eq. (3) of seed 000 (synth.solvers.game_riccati): "
           "'exact' (game without the cross term C'D, as (1) assumes), 'exact_cross' (keeps C'D), 'paper' "
           "(the literal G; reproduces the printed lambda0)", kind="str", choices=gr.READINGS),
    Option("L0", 1.0, "-", _L_DOC.format(name="L0", eq="step 1, eq. (8)"), kind="matrix"),
    Option("L1", 1.0, "-", _L_DOC.format(name="L1", eq="step 1, eq. (8)"), kind="matrix"),
    Option("L2", 1.0, "-", _L_DOC.format(name="L2", eq="step 2, eq. (16)"), kind="matrix"),
    Option("L3", 1.0, "-", _L_DOC.format(name="L3", eq="step 2, eq. (16)"), kind="matrix"),
    Option("C", [[0.0, 0.0], [0.0, 1.0]], "-",
           "weight of the error block [e0; e] in z = C e + D v (seed 000 eq. 1), as a p x 2 block pattern: "
           "C_i = kron(C, I_n) for any n; a 2-list [c0, c1] means diag(c0, c1); default seed 000 Sec. 5 "
           "C_i = [[0, 0], [0, I6]]", kind="matrix"),
    Option("D", [0.0, 1.0], "-",
           "weight of the control in z = C e + D v (seed 000 eq. 1), one entry per row of the C pattern: "
           "D_i = kron(D, I_n) (a p x 1 column of blocks); a number is used for every row; default seed 000 "
           "Sec. 5 D_i = [0, I6]'", kind="vector"),
    Option("check_sampled", True, "-", "refuse gains whose loop is unstable on a unit-inertia plant under a "
           "zero-order hold (ours; module docstring)", kind="bool"),
)


def _design_matrix(name, a, n):
    """An L option as an (n, n) matrix (a number times I, a diagonal, or the matrix)."""
    if a.ndim == 0:
        a = float(a) * np.eye(n)
    elif a.ndim == 1 and a.size == n:
        a = np.diag(a)
    if a.shape != (n, n):
        raise OptionError(f"option {name!r} = {a.tolist()!r}: must be a number (times I), {n} diagonal entries "
                          f"or an ({n}, {n}) matrix for the {n}-DOF plant", name)
    return a


def weight_pattern(C, D):
    """The validated (p, 2) pattern of C and (p,) pattern of D (the C and D options).

    Raises
    ------
    OptionError
        C is not a p x 2 pattern (or a 2-list), or D has not p entries.
    """
    C = np.asarray(C, dtype=float)
    if C.ndim == 1 and C.size == 2:
        C = np.diag(C)
    if C.ndim != 2 or C.shape[1] != 2:
        raise OptionError(f"option 'C' = {C.tolist()!r}: must be a p x 2 block pattern (a list of rows "
                          "[c_e0, c_e], C_i = kron(C, I_n)) or a 2-list (its diagonal); got shape "
                          f"{C.shape}", "C")
    p = C.shape[0]
    D = np.asarray(D, dtype=float)
    if D.ndim == 0:
        D = np.full(p, float(D))
    if D.shape != (p,):
        raise OptionError(f"option 'D' = {D.tolist()!r}: must have one entry per row of the C pattern "
                          f"({p}); got shape {D.shape}", "D")
    return C, D


def weight_matrices(C, D, n):
    """C_i = kron(C, I_n) (p n x 2 n) and D_i = kron(D, I_n) (p n x n) of the game (1)."""
    C, D = weight_pattern(C, D)
    I = np.eye(n)
    return np.kron(C, I), np.kron(D.reshape(-1, 1), I)


def block_matrices(n, delta, L0, L1):
    """A_i, B_i of eqs. (9)/(17): ``A = [[I, delta I], [L0, L1]]``, ``B = [0; I]``.

    L0, L1 may be scalars (times I_n) or (n, n) arrays.
    """
    I, Z = np.eye(n), np.zeros((n, n))
    L0 = np.asarray(L0, float) * I if np.ndim(L0) == 0 else np.asarray(L0, float)
    L1 = np.asarray(L1, float) * I if np.ndim(L1) == 0 else np.asarray(L1, float)
    if L0.shape != (n, n) or L1.shape != (n, n):
        raise ValueError(f"L0 and L1 must be scalars or ({n}, {n}) arrays, got {L0.shape} and {L1.shape}")
    return np.block([[I, delta * I], [L0, L1]]), np.vstack([Z, I])


@dataclass(frozen=True, eq=False)
class HinfBlockDesign:
    """Gains and certificates of the seed-000 Block Control design.

    Attributes
    ----------
    plant : plants.RigidBodyPlant
    rate_hz, delta : float
        Loop rate and period delta = 1 / rate_hz (s).
    gamma : float
    reading : str
    L : tuple of numpy.ndarray
        (L0, L1, L2, L3), each (n, n).
    C, D : numpy.ndarray
        The weight patterns ((p, 2) and (p,)); the game uses kron(., I_n).
    step1, step2 : synth.solvers.game_riccati.GameRiccatiSolution
        The games of eqs. (9) and (17).
    gamma_star : tuple of float
        Smallest gamma of each step (exact reading of its level): the upper,
        admissible end of its bisection bracket.
    gamma_star_brackets : tuple of tuple
        ``(lo, hi)`` of each step's bisection (lo not admissible, hi admissible).
    readings : dict
        Reading -> (lambda0, lambda1, residual of the exact eq. 3) of step 1
        on one joint block (empty when L0, L1 are not multiples of I).
    rho_euler, rho_zoh : float
        Spectral radius of the unit-inertia loop on the Euler model and
        under a zero-order hold.
    """

    plant: object
    rate_hz: float
    delta: float
    gamma: float
    reading: str
    L: tuple
    C: np.ndarray
    D: np.ndarray
    step1: gr.GameRiccatiSolution
    step2: gr.GameRiccatiSolution
    gamma_star: tuple
    gamma_star_brackets: tuple
    readings: dict
    rho_euler: float
    rho_zoh: float

    @property
    def n(self) -> int:
        return self.plant.nq

    @property
    def F0(self):
        return self.step1.F[:, :self.n]

    @property
    def F1(self):
        return self.step1.F[:, self.n:]

    @property
    def F20(self):
        return self.step2.F[:, :self.n]

    @property
    def F21(self):
        return self.step2.F[:, self.n:]

    def acceleration_gains(self):
        """(W01, W1, W2, W02): w = W01 e01 + W1 e1 + W2 e2 + W02 e02 (module docstring)."""
        n, d = self.n, self.delta
        L0, L1, L2, L3 = self.L
        I = np.eye(n)
        K0, K1 = L0 + self.F0, L1 + self.F1 - I
        return (K1 @ K0 / d**2, (K1 @ K1 + d * K0) / d**2, (L3 + self.F21 + K1 - I) / d**2,
                (L2 + self.F20) / d**2)

    def summary(self) -> dict:
        return {
            "rate_hz": self.rate_hz, "delta": self.delta, "gamma": self.gamma, "reading": self.reading,
            "C_pattern": self.C.tolist(), "D_pattern": self.D.tolist(),
            "gamma_star_step1": self.gamma_star[0], "gamma_star_step2": self.gamma_star[1],
            "gamma_star_bracket_step1": list(self.gamma_star_brackets[0]),
            "gamma_star_bracket_step2": list(self.gamma_star_brackets[1]),
            "gamma_over_gamma_star": self.gamma / max(self.gamma_star),
            "step1": self.step1.summary(), "step2": self.step2.summary(),
            "readings_lambda": {k: list(v) for k, v in self.readings.items()},
            "rho_sampled_unit_inertia_euler": self.rho_euler, "rho_sampled_unit_inertia_zoh": self.rho_zoh,
        }

    def report_lines(self) -> list[str]:
        s1, s2 = self.step1, self.step2
        lines = [
            f"Block Control H∞ tracking, {SOURCE}.",
            "",
            f"δ = {self.delta:g} s, γ = {self.gamma:g}, reading of eq. (3): **{self.reading}**; "
            f"weights C_i = kron({self.C.tolist()}, I_{self.n}), D_i = kron({self.D.tolist()}ᵀ, I_{self.n}).",
            "",
        ]
        if self.readings:
            lines += [
                "| reading of eq. (3) | λ0 | λ1 | residual of the exact eq. (3) at its P |",
                "|---|---|---|---|",
            ]
            for k, (l0, l1, res) in self.readings.items():
                lines.append(f"| {k} | {l0:.4f} | {l1:.4f} | {res:.2e} |")
            lines.append("")
        lines += [
            "| step | γ* (bisection) | residual | R11 min eig | ∇ max eig | P min eig | ρ(A+BF) |",
            "|---|---|---|---|---|---|---|",
            f"| 1 | {self.gamma_star[0]:.6g} | {s1.residual:.2e} | {s1.r11_min:.4g} | {s1.nabla_max:.4g} | "
            f"{s1.p_min_eig:.4g} | {s1.rho_closed_loop:.4f} |",
            f"| 2 | {self.gamma_star[1]:.6g} | {s2.residual:.2e} | {s2.r11_min:.4g} | {s2.nabla_max:.4g} | "
            f"{s2.p_min_eig:.4g} | {s2.rho_closed_loop:.4f} |",
            "",
            f"Sampled-data check (unit inertia, exact computed torque): spectral radius "
            f"{self.rho_euler:.4f} on the Euler model (5) the design assumes, {self.rho_zoh:.4f} on the "
            "continuous plant with zero-order hold.",
        ]
        return lines


def sampled_loop(n, delta, L, F1, F2, *, hold):
    """Closed-loop matrix of the law on a unit-inertia plant, state [q, v, e01, e02], q_d = 0.

    hold="euler": the model (5) (q+ = q + delta v); hold="zoh": the exact
    discretization of qdd = tau under a zero-order hold
    (q+ = q + delta v + delta^2/2 tau).
    """
    L0, L1, L2, L3 = L
    I, Z = np.eye(n), np.zeros((n, n))
    F0, F1b, F20, F21 = F1[:, :n], F1[:, n:], F2[:, :n], F2[:, n:]
    K0, K1 = L0 + F0, L1 + F1b - I
    e1 = np.hstack([I, Z, Z, Z])
    e2 = np.hstack([-K1, delta * I, -K0, Z])
    w = (K1 @ K0 @ np.hstack([Z, Z, I, Z]) + (K1 @ K1 + delta * K0) @ e1 + (L3 + F21 + K1 - I) @ e2
         + (L2 + F20) @ np.hstack([Z, Z, Z, I])) / delta**2
    c = {"euler": 0.0, "zoh": 0.5}[hold]
    return np.vstack([
        np.hstack([I, delta * I, Z, Z]) + c * delta**2 * w,
        np.hstack([Z, I, Z, Z]) + delta * w,
        np.hstack([Z, Z, I, Z]) + delta * e1,
        np.hstack([Z, Z, Z, I]) + delta * e2,
    ])


#: the l1 series of the z range stops when a term is below this fraction of the
#: first (the loop decays geometrically, so the tail is of the same order); ours
L1_TAIL_REL = 1e-12
#: longest l1 series (samples); a loop this slow gives no useful bound (ours)
L1_MAX_TERMS = 10 ** 6


def z_bound(design: "HinfBlockDesign") -> np.ndarray:
    """Half-width of the range of z = [e01, e02] (module docstring, "Range of z").

    Returns
    -------
    numpy.ndarray (2n,)
        The l1 bound, the largest over the stable sampled loops; inf where
        neither the Euler nor the ZOH loop is stable (stated, not expected:
        the design refuses an unstable ZOH loop unless ``check_sampled`` is off).
    """
    n, plant = design.n, design.plant
    span = np.asarray(plant.q_max, float) - np.asarray(plant.q_min, float)
    xi0 = np.concatenate([span, np.asarray(plant.v_max, float), np.zeros(2 * n)])
    C = np.hstack([np.zeros((2 * n, 2 * n)), np.eye(2 * n)])
    E = np.vstack([-np.eye(n), np.zeros((3 * n, n))])
    bound = np.full(2 * n, -np.inf)
    for hold in ("euler", "zoh"):
        A = sampled_loop(n, design.delta, design.L, design.step1.F, design.step2.F, hold=hold)
        if np.abs(np.linalg.eigvals(A)).max() >= 1.0:
            continue
        CAk, total = C.copy(), np.zeros(2 * n)
        first = np.abs(C).max()
        for _ in range(L1_MAX_TERMS):
            total += np.abs(CAk) @ xi0 + np.abs(CAk @ E) @ span
            CAk = CAk @ A
            if np.abs(CAk).max() < L1_TAIL_REL * first:
                break
        else:
            continue
        bound = np.maximum(bound, total)
    return np.where(np.isfinite(bound), bound, np.inf)


def _one_joint_readings(delta, gamma, L0, L1, C, D):
    """Step 1 on one joint block under every reading: reading -> (lambda0, lambda1, exact residual).

    Valid for the n-joint design when L0 and L1 are multiples of I (every
    matrix is then a Kronecker product with I_n).
    """
    a1, b1 = block_matrices(1, delta, L0, L1)
    out = {}
    for rd in gr.READINGS:
        try:
            s = gr.game_riccati(a1, b1, C, D.reshape(-1, 1), gamma, reading=rd)
            out[rd] = (float(s.F[0, 0]), float(s.F[0, 1]), s.residual_exact)
        except (DesignError, np.linalg.LinAlgError):  # no solution (or a singular R) here; the table says nan
            out[rd] = (np.nan, np.nan, np.nan)
    return out


def _is_multiple_of_identity(M) -> bool:
    return bool(np.array_equal(M, M[0, 0] * np.eye(M.shape[0])))


def design(plant, *, rate_hz: float, **options) -> HinfBlockDesign:
    """Solve the two game Riccati equations of the Block Control design.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
        Any fully actuated n-DOF robot.
    rate_hz : float
        Loop rate; delta = 1 / rate_hz (seed 000 Section 5: delta = 0.01 s).
    **options
        See :data:`OPTIONS` (gamma, reading, L0..L3, C, D, check_sampled).

    Raises
    ------
    synth.options.OptionError
        Unknown option, wrong type, out of range, or a matrix of the wrong
        shape (names the key).
    DesignError
        gamma below the smallest achievable level (names it), a solution
        that violates L1, or (check_sampled) an unstable sampled loop.
    """
    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    n = plant.nq
    gamma, reading = opt["gamma"], opt["reading"]
    L = tuple(_design_matrix(k, opt[k], n) for k in ("L0", "L1", "L2", "L3"))
    Cp, Dp = weight_pattern(opt["C"], opt["D"])
    C, D = weight_matrices(Cp, Dp, n)
    delta = 1.0 / rate_hz
    A1, B1 = block_matrices(n, delta, L[0], L[1])
    A2, B2 = block_matrices(n, delta, L[2], L[3])
    s1 = gr.design_game(A1, B1, C, D, gamma, reading=reading, name="Block Control step 1 (eq. 9)")
    s2 = gr.design_game(A2, B2, C, D, gamma, reading=reading, name="Block Control step 2 (eq. 17)")
    level = "exact" if reading == "paper" else reading
    brackets = (gr.smallest_gamma_bracket(A1, B1, C, D, reading=level),
                gr.smallest_gamma_bracket(A2, B2, C, D, reading=level))
    gstar = tuple(b[1] for b in brackets)
    if gamma < (1.0 + GAMMA_ABOVE_STAR) * max(gstar):
        raise DesignError(
            f"hinf_block: gamma = {gamma:.6g} is within {GAMMA_ABOVE_STAR:g} of the smallest achievable level "
            f"gamma* = {max(gstar):.6g} (bisection brackets {[list(b) for b in brackets]}): the game Riccati "
            f"solution blows up at gamma*, so the gains there are decided by rounding; choose gamma >= "
            f"{(1.0 + GAMMA_ABOVE_STAR) * max(gstar):.6g}",
            figures={"gamma": gamma, "gamma_star": list(gstar), "gamma_star_brackets": [list(b) for b in brackets]},
            binding={"figure": "gamma", "value": gamma, "bound": (1.0 + GAMMA_ABOVE_STAR) * max(gstar),
                     "bound_name": f"(1 + {GAMMA_ABOVE_STAR:g}) gamma*", "must": "above"})
    readings = (_one_joint_readings(delta, gamma, L[0][0, 0], L[1][0, 0], Cp, Dp)
                if _is_multiple_of_identity(L[0]) and _is_multiple_of_identity(L[1]) else {})
    rho = {h: float(np.abs(np.linalg.eigvals(sampled_loop(n, delta, L, s1.F, s2.F, hold=h))).max())
           for h in ("euler", "zoh")}
    if opt["check_sampled"] and rho["zoh"] >= 1.0:
        raise DesignError(
            f"hinf_block: with reading={reading!r} the gains give a stable loop on the Euler model (5) "
            f"(spectral radius {rho['euler']:.4f}) but an unstable one on the continuous plant with a "
            f"zero-order hold (spectral radius {rho['zoh']:.4f} > 1, unit-inertia analysis): the Euler model "
            "neglects delta^2/2 * acceleration. Use reading='exact' or 'paper', other L_i, or pass "
            "check_sampled=False to run it anyway")
    return HinfBlockDesign(plant=plant, rate_hz=rate_hz, delta=delta, gamma=gamma, reading=reading,
                           L=L, C=Cp, D=Dp, step1=s1, step2=s2, gamma_star=gstar, gamma_star_brackets=brackets,
                           readings=readings,
                           rho_euler=rho["euler"], rho_zoh=rho["zoh"])


def law(design: HinfBlockDesign) -> Law:
    """The Block Control law as a fixed-rate step; z = [e01, e02].

    No certificate (``Law.certificate`` is None): the game Riccati solutions
    (4) certify an l2 gain of the linear error system of the Euler model (5)
    from the reference increment to the penalised output, for every state
    (no region: the system is linear and the certificate global). A level of
    the Riccati function is not invariant under an unknown increment, and
    its decrease over one sample depends on that increment (q_d(k+1), not in
    r), so (x, r, z) gives no per-sample margin; the nominal decrease with a
    zero increment holds at every state by the Riccati equation itself (a
    margin that cannot go negative would be invented). What the proof
    assumes and a sample can break: the computed torque applied unclipped
    (SATURATED) and z in its l1 range (Z_LIMITED / Z_REJECTED). The
    proof's premises, checked by verify: ``Law.premises`` (:func:`premises`).
    """
    plant = design.plant
    n, d = plant.nq, design.delta
    L0, L1, L2, L3 = (np.array(Li) for Li in design.L)
    F0, F1, F20, F21 = (np.array(Fi) for Fi in (design.F0, design.F1, design.F20, design.F21))
    I = np.eye(n)
    K0, K1 = L0 + F0, L1 + F1 - I
    W01, W1, W2, W02 = design.acceleration_gains()

    x = ca.SX.sym("x", 2 * n)
    r = ca.SX.sym("r", 3 * n)
    z = ca.SX.sym("z", 2 * n)
    q, v = x[:n], x[n:]
    qd = r[:n]
    e01, e02 = z[:n], z[n:]
    e1 = q - qd                                                       # (7)
    e2 = d * v - ca.mtimes(ca.DM(K0), e01) - ca.mtimes(ca.DM(K1), e1)  # (12)
    w = (ca.mtimes(ca.DM(W01), e01) + ca.mtimes(ca.DM(W1), e1) + ca.mtimes(ca.DM(W2), e2)
         + ca.mtimes(ca.DM(W02), e02))
    tau = plant.inverse_dynamics(q, v, w)                              # (16) reduced: M w + C v + G
    z_next = ca.vertcat(e01 + d * e1, e02 + d * e2)
    step = make_step("hinf_block", x, r, z, tau, z_next)

    dyn = PinocchioDynamics(plant)
    # the constant matrices of (12), (15), (16), (18), formed once (as printed: L0 + F0, L1 + F1 - I, ...)
    A0, A1, A2 = L0 + F0, L1 + F1 - I, L1 + F1 - 2 * I
    A1A1, dA0 = A1 @ A1, d * A0

    def numpy_step(x, r, z):
        """Eqs. (7), (12), (15), (16), (18) as printed, with an explicit M^-1."""
        x, r, z = np.asarray(x, dtype=float), np.asarray(r, dtype=float), np.asarray(z, dtype=float)
        x1, x2, x1ref = x[:n], x[n:], r[:n]
        e01, e02 = z[:n], z[n:]
        e1 = x1 - x1ref
        e2 = d * x2 - A0 @ e01 - A1 @ e1
        M = dyn.M(x1)
        Minv = np.linalg.inv(M)
        dMC = d * Minv @ dyn.C(x1, x2)               # delta M^-1 C, in three terms of g
        G = dyn.g(x1)
        g = (-(dMC + A1) @ A0 @ e01
             - (dMC @ A1 + dA0 + A1A1) @ e1
             - (dMC + A2) @ e2
             - d**2 * Minv @ G)
        v2 = F20 @ e02 + F21 @ e2
        tau = M @ (-g + L2 @ e02 + L3 @ e2 + v2) / d**2
        return tau, np.concatenate([e01 + d * e1, e02 + d * e2])

    names = plant.joint_names
    zb = z_bound(design)  # module docstring, "Range of z"
    return Law(
        name="hinf_block", step=step, numpy_step=numpy_step, z0=np.zeros(2 * n), z_min=-zb, z_max=zb,
        u_min=-plant.tau_max, u_max=plant.tau_max, period=d,
        **robot_signal_names(names),
        z_names=tuple(f"e01_{j}" for j in names) + tuple(f"e02_{j}" for j in names),
        source=SOURCE, premises=premises(design, x, r, z, tau))


def premises(design: HinfBlockDesign, x, r, z, tau_law) -> tuple:
    """What the Block Control H-infinity argument needs (the law's docstring), as :class:`synth.premises.Premise`.

    The game Riccati solutions certify an l2 gain of the error system of the Euler model (5) for every
    state and increment: gamma above each step's gamma* (design), the Euler model itself (the runs
    integrate the continuous plant, so no run is a run of (5)), the computed torque unclipped, and the
    plant's M, C, G in the law.
    """
    from synth.premises import Premise, unclipped

    gstar = float(max(design.gamma_star))
    return (
        Premise("game_riccati", "game Riccati equations (3)-(4)", f"gamma = {design.gamma:g} above each step's "
                "gamma*", "design", bound=design.gamma, value=gstar, held=gstar < design.gamma,
                unit="(largest gamma*)"),
        Premise("euler_model", "the Euler model (5)", "the plant is x1+ = x1 + delta x2, x2+ = x2 + delta M^-1 "
                "(tau + f - C x2 - G) over each period", "unchecked",
                why="the proof is for the Euler-discretized plant (5); the runs integrate the continuous plant "
                    "(RK4), as seed 000 runs its discrete law, and the error of (5) over a period is not bounded "
                    "by the design"),
        unclipped("hinf_block", x, r, z, tau_law, design.plant.tau_max),
        Premise("model", "the plant is the model", "M, C, G of the plant are the law's", "model",
                then="the drawn plants' runs were shown by simulation"),
    )
