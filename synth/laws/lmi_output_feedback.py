"""Robust dynamic output-feedback controller with input/output constraints (LMIs).

Seed 001 (``001_e72d8f7b1b7b8be2.txt``), eqs. (10)-(29). The controller (10)

    x_c(k+1) = A_c x_c(k) + B_c (N p_ref(k) - p(k)),   u(k) = C_c x_c(k)

closes the loop around the cart-table (6), measuring only the ZMP ``p``.
The paper's LMIs (17)-(21), (25), (28) are garbled in the text; this module
reconstructs them from the two sources the paper follows:

* Kothare, Balakrishnan & Morari, "Robust constrained model predictive
  control using linear matrix inequalities", Automatica 32(10), 1996
  (KBM): minimise ``gamma`` such that ``V(x_e) = x_e' P x_e`` bounds the
  infinite-horizon cost (13) (conditions (14)-(16)) with ``P = gamma W``,
  ``x_e(0)' W x_e(0) <= 1``, and the invariant ellipsoid
  ``{x_e' W x_e <= 1}`` keeps ``|u| <= u_max`` (23)-(25) and
  ``|p| <= p_max`` (26)-(28);
* Scherer, Gahinet & Chilali, "Multiobjective output-feedback control via
  LMI optimization", IEEE TAC 42(7), 1997 (SGC): the change of variables
  ``W = [[Y, N], [N', *]]``, ``W^-1 = [[X, M], [M', *]]``,
  ``Pi_1 = [[X, I], [M', 0]]`` that makes the closed-loop conditions linear
  in ``X, Y, L = C_c M', F = N B_c, Z = N A_c M' + N B_c C X + Y B C_c M' + Y A X``.

With ``M = I`` (so ``N = I - Y X``), the controller comes back as in (29):
``A_c = (I - YX)^-1 (Z - Y A X - F C X - Y B L)``, ``B_c = (I - YX)^-1 F``
(for the measurement ``y = +p``; (10) feeds ``-p``, so ``B_c`` changes
sign), ``C_c = L``.

The LMIs, with ``S = [[X, I], [I, Y]]`` and the (paper's) weights Q, R of (13):

    (18)  [[S, *, *, *], [[A X + B L, A], [Z, Y A + F C]], S, *, *],
           [[Q^1/2 X, Q^1/2], 0, gamma I, *], [[R^1/2 L, 0], 0, 0, gamma I]] >= 0
    (init) [[1, x0'], [x0, X]] >= 0      (x_e(0) = [x0; x_c(0)] in the ellipsoid for the best x_c(0))
    (19)  [[S, *], [[L, 0], u_max^2]] >= 0
    (20)  [[S, *], [[C A X + C B L, C A], p_max^2]] >= 0

The initial-condition LMI (21) is garbled in the text. Three readings are
offered (option ``initial_condition``); ``W`` is the Lyapunov matrix of
the closed loop in ``x_e = [x; x_c]``, ``W = [[Y, N], [N', *]]`` and
``W^-1 = [[X, I], [I, Xhat]]``:

* ``"plant_block"`` (default; KBM): ``[[1, x0'], [x0, X]] >= 0``, i.e.
  ``x0' X^-1 x0 <= 1``: x0 lies in the projection of the ellipsoid
  ``{x_e' W x_e <= 1}`` on the plant state, so ``x_e(0) = [x0; x_c(0)]``
  is inside it for the best controller start ``x_c(0) = argmin x_e' W x_e``
  (the certified state);
* ``"state_zero"``: ``x0' Y x0 <= 1`` (as ``[[1, x0' Y], [Y x0, Y]] >= 0``):
  ``x_e(0) = [x0; 0]`` is inside, the controller starts at 0 (the certified
  state is 0);
* ``"controller_block"``: ``[[1, x0'], [x0, Y]] >= 0``, i.e. ``x0' Y^-1 x0
  <= 1``: the start condition on the other (controller-side) diagonal
  block of ``S = [[X, I], [I, Y]]``, a literal reading of the garbled
  (21). Since ``S > 0`` gives ``Y^-1 < X``, it is weaker than the first
  and certifies no start: x_e(0) may lie outside the ellipsoid.

Option ``controller_start`` says where the controller starts: ``"certified"``
(the state above; for ``controller_block`` the same argmin) or ``"zero"``.
The design records ``x0_level = x_e(0)' W x_e(0)`` for that start and
whether it is <= 1 (``guaranteed``: inside the ellipsoid, so the
constraints hold for the step); only the default pair (plant_block,
certified) and state_zero are certificates, and for them a level above 1
is a DesignError; the other readings are designs reported without the
guarantee (seed 001 Table II's readings, side by side).

They are solved by :func:`synth.solvers.lmi.solve` (each inequality named,
its eigenvalues re-checked at the solution); the conditions are then
re-checked once more in the original closed-loop coordinates (Lyapunov
decrease, ellipsoid bounds), independent of the change of variables.

The paper designs in deviation coordinates around the reference: a ZMP step
of height h is the initial deviation ``x0 = [-h, 0, 0]`` (our reading).
The static gain N (11) is written with ``(I - A)^-1``, which does not exist
for the cart-table (all eigenvalues of A are 1); we compute it from the
closed loop's DC gain instead, which equals (11) wherever (11) is defined.

Range of z = x_c (ours, for the generated wrapper; ``Law.z_min``/``z_max``),
from the invariant ellipsoid: the certificate keeps the deviation ``x_e =
[x - x_eq; x_c - x_c,eq]`` from the loop's equilibrium for a constant
reference in ``{x_e' W x_e <= 1}`` (KBM; (18) is its Lyapunov decrease,
the initial condition LMI puts the design's x_e(0) in it, and inside it
|u| <= u_max, so the saturation never acts and the loop stays linear).
Its projection on x_c is ``|x_c,i - x_c,eq,i| <= sqrt((W^-1)_cc,ii) =
sqrt(Xhat_ii)`` (:func:`_xhat`; times the square root of the level of
x_e(0) when round-off puts it a hair above 1). The equilibrium is ``x_c,eq = P x_c1``
with ``x_c1`` the x_c part of ``(I - A_cl)^-1 B_ref`` for a unit
reference (zero for the cart-table, where N = 1); for references within
the design's step ``|P| <= step`` the range is
``|x_c,i| <= sqrt(Xhat_ii) + step |x_c1,i|``. A reference change larger
than the design's step is outside the certificate (and may reach the
range). On the Table II step (designs/cart_table_lmi.toml) |x_c| stays
below 0.9 of it in its first entry (where x_c(0) is) and 0.35 in the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from synth.errors import DesignError
from synth.options import RATE_HZ, Option, OptionError, Schema
from synth.solvers import lmi

#: options of :func:`design`. u_max and p_max are seed 001's Table II
#: constraints; R, Q are Table II's middle column; the rest are ours.
OPTIONS = Schema(
    "law family 'lmi_output_feedback'",
    Option("R", 1.0, "-", "weight of u in cost (13) (seed 001 Table II, column 2)", low=0.0, low_open=True),
    Option("Q", 1e-2, "-", "weight of x in cost (13): a scalar times I(n), n diagonal entries or a matrix "
           "(seed 001 Table II, column 2: Q = 1e-2 I(3))", kind="matrix"),
    Option("u_max", 0.5, "m/s^3", "input constraint |u| <= u_max (23)-(25) (seed 001 Table II)",
           low=0.0, low_open=True),
    Option("p_max", 0.1, "m", "output constraint |p - p_ref| <= p_max (26)-(28) (seed 001 Table II)",
           low=0.0, low_open=True),
    Option("step", 0.09, "m", "height of the ZMP step the invariant ellipsoid must contain, x0 = [-step, 0, 0] "
           "(ours: the paper's ~0.1 m step equals p_max, which leaves LMI (20) no interior)",
           low=0.0, low_open=True),
    Option("initial_condition", "plant_block", "-", "reading of the garbled initial-condition LMI (21) of seed 001: "
           "'plant_block' [[1, x0'], [x0, X]] >= 0 (KBM; certified with the best x_c(0)), 'state_zero' x0' Y x0 <= 1 "
           "(certified with x_c(0) = 0), 'controller_block' [[1, x0'], [x0, Y]] >= 0 (literal; no guarantee)",
           kind="str", choices=("plant_block", "state_zero", "controller_block")),
    Option("controller_start", "certified", "-", "x_c(0): 'certified' (the state the initial-condition reading "
           "assumes) or 'zero'", kind="str", choices=("certified", "zero")),
    Option("margin", 1e-6, "-", "strictness of S = [[X, I], [I, Y]] > 0 (ours; keeps I - YX invertible)",
           low=0.0, low_open=True, high=1.0),
    Option("cert_tol", 1e-7, "-", "accepted Lyapunov-decrease eigenvalue in the closed-loop re-check (ours)",
           low=0.0, low_open=True, high=1e-2),
    Option("lmi_relative_margin", 1e-3, "-", "every LMI is solved strictly inside: its Jacobi-scaled smallest "
           "eigenvalue at least this, gamma minimised again under it (synth.solvers.lmi.Interior); the "
           "certificate then needs 1e-5 n for an n x n LMI. Ours: 1e-3 costs 4-9 % of gamma* on seed 001's "
           "Table II and leaves every certificate two orders above the solver's 1e-8", low=0.0, low_open=True,
           high=0.1),
)

#: relative slack of the closed-loop re-check of the ellipsoid bounds (u, p
#: bounds and the level of x_e(0)): the LMIs hold them with equality at the
#: optimum, Clarabel's answer is accurate to ~1e-8, so 1e-6 accepts round-off
#: and refuses any real violation
BOUND_RTOL = 1e-6

#: largest condition number of I - YX for the reconstruction (29): above it
#: A_c and B_c lose more than 4 of the 16 digits
COND_MAX = 1e12

#: smallest |DC gain| of the closed loop for N (11) = 1 / DC gain
DC_GAIN_MIN = 1e-12


def _weight_Q(Q, n):
    Qa = np.array(Q, float)
    if Qa.ndim == 0:
        Qa = float(Qa) * np.eye(n)
    elif Qa.ndim == 1:
        Qa = np.diag(Qa)
    if Qa.shape != (n, n) or not np.allclose(Qa, Qa.T):
        raise OptionError(f"law family 'lmi_output_feedback': Q must be a scalar (times I({n})), {n} diagonal "
                          f"entries or a symmetric {n}x{n} matrix (seed 001 eq. (13)), got shape {Qa.shape}", "Q")
    if np.linalg.eigvalsh(Qa).min() < 0:
        raise OptionError("law family 'lmi_output_feedback': Q must be positive semidefinite (seed 001 eq. (13))",
                          "Q")
    return Qa


def _sqrtm_psd(M):
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return (V * np.sqrt(np.clip(w, 0, None))) @ V.T


@dataclass(frozen=True)
class LmiOutputFeedbackDesign:
    """Result of :func:`design`.

    Attributes
    ----------
    A, B, C : numpy.ndarray
        Plant (seed 001 eq. 6).
    dt, zc : float
        Sample period (s), CoM height (m; NaN for another plant).
    Q, R : numpy.ndarray
        Cost weights of (13).
    u_max, p_max : float
        Constraints (23), (26).
    x0 : numpy.ndarray
        Initial deviation the ellipsoid must contain.
    gamma : float
        Optimal upper bound of the cost (17).
    X, Y, L, F, Z : numpy.ndarray
        LMI solution.
    Ac, Bc, Cc : numpy.ndarray
        Controller (29), Bc for the controller input ``N p_ref - p``.
    N : float
        Static gain (11).
    xc0 : numpy.ndarray
        Controller state at k = 0 for the design's initial deviation x0:
        by default the minimiser of ``x_e(0)' W x_e(0)`` over x_c(0) (KBM's
        initial condition ``[[1, x0'], [x0, X]] >= 0`` leaves x_c(0) free);
        zero for ``controller_start = "zero"`` or the ``state_zero`` reading.
    certificate : dict
        Eigenvalue margin of every named LMI at the solution
        (``min_eig_lmi18``, ``_S``, ``_init``, ``_input19``, ``_output20``), and the conditions re-checked in the original
        (closed-loop) coordinates (``x0_level``: x_e(0)' W x_e(0) for the start x_c(0)).
    initial_condition, controller_start : str
        The reading of (21) and the controller start (module docstring).
    solver : dict
        cvxpy status and solver name.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float
    zc: float
    Q: np.ndarray
    R: np.ndarray
    u_max: float
    p_max: float
    x0: np.ndarray
    gamma: float
    X: np.ndarray
    Y: np.ndarray
    L: np.ndarray
    F: np.ndarray
    Z: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    N: float
    xc0: np.ndarray
    certificate: dict = field(default_factory=dict)
    solver: dict = field(default_factory=dict)
    initial_condition: str = "plant_block"
    controller_start: str = "certified"

    @property
    def guaranteed(self) -> bool:
        """x_e(0) = [x0; x_c(0)] is inside the invariant ellipsoid: the constraints hold for the design's step."""
        return bool(self.certificate["x0_level"] <= 1 + BOUND_RTOL)

    @property
    def step(self) -> float:
        """Height of the ZMP step the design was made for (m)."""
        return float(-self.x0[0])

    def closed_loop(self):
        """Closed-loop matrices of [x; x_c] with input p_ref: (Acl, Bref, C_p, K_u)."""
        n = self.A.shape[0]
        Acl = np.block([[self.A, self.B @ self.Cc], [-self.Bc @ self.C, self.Ac]])
        Bref = np.vstack([np.zeros((n, 1)), self.Bc * self.N])
        Cp = np.hstack([self.C, np.zeros((1, n))])
        Ku = np.hstack([np.zeros((1, n)), self.Cc])
        return Acl, Bref, Cp, Ku

    def summary(self) -> dict:
        """JSON-able numbers for metrics.json."""
        return {
            "family": "lmi_output_feedback", "dt": self.dt, "zc": self.zc,
            "R": float(self.R[0, 0]), "Q_diag": np.diag(self.Q).tolist(),
            "u_max": self.u_max, "p_max": self.p_max, "x0": self.x0.tolist(),
            "gamma": self.gamma, "N": self.N, "initial_condition": self.initial_condition,
            "controller_start": self.controller_start, "xc0": self.xc0.tolist(),
            "x0_level": self.certificate["x0_level"], "guaranteed": self.guaranteed,
            "Ac": self.Ac.tolist(), "Bc": self.Bc.ravel().tolist(), "Cc": self.Cc.ravel().tolist(),
            "closed_loop_spectral_radius": self.certificate["spectral_radius"],
            "certificate_min_eig": {k: v for k, v in self.certificate.items() if k.startswith("min_eig")},
            "certificate_relative_margin": {k[11:]: v for k, v in self.certificate.items()
                                            if k.startswith("rel_margin_")},
            "lmi_certified_relative_margin": self.solver.get("certified_relative_margin"),
            "gamma_optimum": self.solver.get("gamma_optimum"), "lmi_backoff": self.solver.get("backoff"),
            "ellipsoid_u_bound": self.certificate["ellipsoid_u_bound"],
            "ellipsoid_p_bound": self.certificate["ellipsoid_p_bound"],
            "solver": self.solver,
        }

    def report_lines(self) -> list:
        """Markdown lines for report.md."""
        c = self.certificate
        f = lambda v: ", ".join(f"{x:.6g}" for x in np.ravel(v))  # noqa: E731
        return [
            "### LMI robust dynamic output feedback (seed 001 eqs. (10)-(29))",
            "",
            f"- T = {self.dt:g} s, zc = {self.zc:g} m, R = {self.R[0, 0]:g}, Q = diag({f(np.diag(self.Q))}), "
            f"u_max = {self.u_max:g}, p_max = {self.p_max:g} m, x0 = [{f(self.x0)}]",
            f"- gamma = {self.gamma:.6g} = (1 + {self.solver.get('backoff'):.3g}) x the optimum gamma* = "
            f"{self.solver.get('gamma_optimum'):.6g}: the price of solving every LMI strictly inside "
            f"({self.solver.get('solver')}, {self.solver.get('status')}); relative (Jacobi-scaled) margin of "
            "each LMI against the certified minimum: " + ", ".join(
                f"{k} {self.certificate['rel_margin_' + k]:.3g} >= {v:.3g}"
                for k, v in self.solver.get("certified_relative_margin", {}).items()),
            f"- initial condition (21) read as **{self.initial_condition}**, controller started at "
            f"**{self.controller_start}** x_c(0) = [{f(self.xc0)}]: x_e(0)' W x_e(0) = {c['x0_level']:.6g} "
            + ("<= 1, inside the invariant ellipsoid (constraints guaranteed for the step)" if self.guaranteed else
               "> 1, OUTSIDE the invariant ellipsoid: the constraints are not guaranteed"),
            f"- A_c = [{'; '.join(f(r) for r in self.Ac)}], B_c = [{f(self.Bc)}], C_c = [{f(self.Cc)}], N = {self.N:.9g}",
            "- certificate (eigenvalue margin of each LMI at the solution): "
            + ", ".join(f"{k[8:]} {v:.2e}" for k, v in c.items() if k.startswith("min_eig")),
            f"- ellipsoid bounds: max |u| = {c['ellipsoid_u_bound']:.4g} <= {self.u_max:g}, "
            f"max |p(k+1)| = {c['ellipsoid_p_bound']:.4g} <= {self.p_max:g}; "
            f"closed-loop spectral radius {c['spectral_radius']:.6f}",
            "",
        ]


def _blocks(A, B, C, Qh, Rh, X, Y, L, F, Z, gamma, bmat):
    """The LMI matrices S, (18), the rows of (19) and (20), for cvxpy (``cp.bmat``) or numpy (``np.block``)."""
    n = A.shape[0]
    I = np.eye(n)
    S = bmat([[X, I], [I, Y]])
    Ahat = bmat([[A @ X + B @ L, A], [Z, Y @ A + F @ C]])
    Qrow = bmat([[Qh @ X, Qh]])
    Rrow = bmat([[Rh @ L, np.zeros((1, n))]])
    nq = Qh.shape[0]
    z = lambda r, c: np.zeros((r, c))  # noqa: E731
    lmi18 = bmat([
        [S, Ahat.T, Qrow.T, Rrow.T],
        [Ahat, S, z(2 * n, nq), z(2 * n, 1)],
        [Qrow, z(nq, 2 * n), gamma * np.eye(nq), z(nq, 1)],
        [Rrow, z(1, 2 * n), z(1, nq), gamma * np.eye(1)],
    ])
    urow = bmat([[L, np.zeros((1, n))]])
    prow = bmat([[C @ A @ X + C @ B @ L, C @ A]])
    return S, lmi18, urow, prow


#: names of the inequalities (the diagnosis drops each constraint in turn)
#: strictness asked of the solver for every matrix inequality (ours): >= LMI_MARGIN I, so that the
#: certificate survives the solver's ~1e-8 tolerance
LMI_MARGIN = 1e-6
#: the certificate re-checked in closed-loop coordinates must hold to this eigenvalue margin (ours)
CERT_TOL = 1e-7
PERFORMANCE = "performance LMI (18)"
S_POSITIVE = "S = [[X, I], [I, Y]] > 0"
INITIAL = "initial state in the ellipsoid, [[1, x0'], [x0, X]] >= 0"
#: the initial-condition LMI of each reading of (21) (module docstring)
INITIAL_BY_READING = {
    "plant_block": INITIAL,
    "state_zero": "initial state [x0; 0] in the ellipsoid, x0' Y x0 <= 1",
    "controller_block": "initial condition on the controller-side block, [[1, x0'], [x0, Y]] >= 0",
}


def _initial_name(initial_condition):
    return INITIAL_BY_READING[initial_condition]


def _input_name(u_max):
    return f"input constraint (19)/(25), |u| <= u_max = {u_max:g}"


def _output_name(p_max):
    return f"output constraint (20)/(28), |p| <= p_max = {p_max:g}"


def _problem(A, B, C, Qh, Rh, u_max, p_max, x0, margin, initial_condition="plant_block"):
    """Variables and named inequalities of (17)-(21), (25), (28) for :func:`synth.solvers.lmi.solve`."""
    import cvxpy as cp

    n = A.shape[0]
    V = {"X": cp.Variable((n, n), symmetric=True), "Y": cp.Variable((n, n), symmetric=True),
         "L": cp.Variable((1, n)), "F": cp.Variable((n, 1)), "Z": cp.Variable((n, n)), "gamma": cp.Variable()}

    def blocks(v, bmat):
        return _blocks(A, B, C, Qh, Rh, v["X"], v["Y"], v["L"], v["F"], v["Z"], v["gamma"], bmat)

    def init(v, bmat):
        if initial_condition == "state_zero":  # x0' Y x0 <= 1 (Schur complement form)
            Yx0 = v["Y"] @ x0[:, None]
            return bmat([[np.eye(1), Yx0.T], [Yx0, v["Y"]]])
        block = v["X"] if initial_condition == "plant_block" else v["Y"]
        return bmat([[np.eye(1), x0[None, :]], [x0[:, None], block]])

    def lmi_of(build):
        # the same expression for cvxpy (the solve) and numpy (the certificate)
        return lmi.Lmi(expr=lambda: build(V, cp.bmat), sense=">", margin=0.0,
                       value=lambda vals: build(vals, np.block))

    def input_lmi(v, bmat):
        S, _, urow, _ = blocks(v, bmat)
        return bmat([[S, urow.T], [urow, np.array([[u_max ** 2]])]])

    def output_lmi(v, bmat):
        S, _, _, prow = blocks(v, bmat)
        return bmat([[S, prow.T], [prow, np.array([[p_max ** 2]])]])

    lmis = {
        PERFORMANCE: lmi_of(lambda v, bmat: blocks(v, bmat)[1]),
        S_POSITIVE: lmi.Lmi(expr=lambda: blocks(V, cp.bmat)[0], sense=">", margin=margin,
                            value=lambda vals: blocks(vals, np.block)[0]),
        _initial_name(initial_condition): lmi_of(init),
        _input_name(u_max): lmi_of(input_lmi),
        _output_name(p_max): lmi_of(output_lmi),
    }
    return cp.Minimize(V["gamma"]), lmis, V


def _infeasible(A, B, C, Qh, Rh, u_max, p_max, x0, margin, dt, zc, reason, initial_condition="plant_block"):
    """DesignError naming the constraint whose removal lets the rest be solved."""
    objective, lmis, V = _problem(A, B, C, Qh, Rh, u_max, p_max, x0, margin, initial_condition)
    init_name = _initial_name(initial_condition)
    culprits = []
    for k in (init_name, _input_name(u_max), _output_name(p_max)):
        status, _, _ = lmi.attempt(objective, {m: v for m, v in lmis.items() if m != k}, V)
        if status == "optimal":
            culprits.append(k)
    which = " or ".join(culprits) if culprits else "the constraints together"
    fix = []
    if _input_name(u_max) in culprits:
        fix.append("raise u_max")
    if _output_name(p_max) in culprits:
        fix.append("raise p_max")
    if init_name in culprits:
        fix.append("design for a smaller step (|x0|)")
    return DesignError(
        f"LMI output feedback (seed 001 eqs. 17-21, 25, 28) has no solution ({reason}): {which} cannot be met "
        f"(T = {dt:g} s, zc = {zc:g} m, u_max = {u_max:g}, p_max = {p_max:g}, x0 = {x0.tolist()}); "
        f"{' / '.join(fix) if fix else 'relax u_max, p_max or x0'}")


def _xhat(X, Y, Nm):
    """Lower-right block of W^-1 = [[X, M], [M', Xhat]] with M = I, N = I - Y X.

    With M = I, ``W^-1 = [[X, I], [I, Xhat]]`` and ``W = [[Y, N], [N', What]]``;
    the blocks of ``W W^-1 = I`` give ``Y X + N = I`` (true by construction)
    and ``Y + N Xhat = 0``, so ``Xhat = -N^-1 Y`` (symmetric by the
    push-through identity).
    """
    Xh = -np.linalg.solve(Nm, Y)
    return 0.5 * (Xh + Xh.T)


def solve_lmi(A, B, C, *, Q, R, u_max, p_max, x0, dt=float("nan"), zc=float("nan"),
              margin=LMI_MARGIN, cert_tol=CERT_TOL, initial_condition="plant_block",
              controller_start="certified", relative_margin=1e-3) -> LmiOutputFeedbackDesign:
    """Solve (17)-(21), (25), (28) with :func:`synth.solvers.lmi.solve` and build the controller (29).

    Raises
    ------
    synth.errors.DesignError
        When the problem is infeasible or its certificate fails; the message
        names the constraint that cannot be met (found by dropping the
        constraints one at a time) and what to change.
    """
    A = np.atleast_2d(np.array(A, float))
    B = np.array(B, float).reshape(-1, 1)
    C = np.array(C, float).reshape(1, -1)
    n = A.shape[0]
    Qa = _weight_Q(Q, n)
    R = float(R)
    x0 = np.array(x0, float).reshape(-1)
    if x0.shape != (n,):
        raise ValueError(f"x0 must have {n} entries (initial deviation of the plant state), got {x0.shape}")
    Qh = _sqrtm_psd(Qa)
    Rh = np.array([[np.sqrt(R)]])
    if initial_condition not in INITIAL_BY_READING or controller_start not in ("certified", "zero"):
        raise ValueError(f"initial_condition must be one of {sorted(INITIAL_BY_READING)} and controller_start "
                         f"'certified' or 'zero', got {initial_condition!r}, {controller_start!r}")
    objective, lmis, V = _problem(A, B, C, Qh, Rh, u_max, p_max, x0, margin, initial_condition)
    try:
        res = lmi.solve(objective, lmis, variables=V, what="LMI output feedback (seed 001 eqs. 17-21, 25, 28)",
                        interior=lmi.Interior(relative_margin=relative_margin))
    except DesignError as exc:
        raise _infeasible(A, B, C, Qh, Rh, u_max, p_max, x0, margin, dt, zc, str(exc),
                          initial_condition) from exc
    v = res.values
    Xv, Yv, Lv, Fv, Zv, gv = v["X"], v["Y"], v["L"], v["F"], v["Z"], float(v["gamma"])
    short = dict(zip(lmis, ("lmi18", "S", "init", "input19", "output20")))
    cert = {f"min_eig_{short[name]}": m for name, m in res.margins.items()}
    cert.update({f"rel_margin_{short[name]}": m for name, m in res.relative_margins.items()})

    # --- controller (29) with M = I, N = I - Y X
    Nm = np.eye(n) - Yv @ Xv
    cond = float(np.linalg.cond(Nm))
    if not np.isfinite(cond) or cond > COND_MAX:
        raise DesignError(f"I - YX is singular (cond {cond:.1e}): the controller cannot be reconstructed "
                          "(29); increase 'margin'")
    Ac = np.linalg.solve(Nm, Zv - Yv @ A @ Xv - Fv @ C @ Xv - Yv @ B @ Lv)
    Bc_pos = np.linalg.solve(Nm, Fv)
    Cc = Lv.copy()
    Bc = -Bc_pos  # (10) feeds N p_ref - p, the design used y = +p

    # --- certificate 2: the original closed-loop conditions with W rebuilt from X, Y, M, N
    Acl = np.block([[A, B @ Cc], [-Bc @ C, Ac]])
    Winv = np.block([[Xv, np.eye(n)], [np.eye(n), _xhat(Xv, Yv, Nm)]])
    W = np.linalg.inv(Winv)
    W = 0.5 * (W + W.T)
    Ke = np.hstack([np.zeros((1, n)), Cc])
    Ce = np.hstack([C, np.zeros((1, n))])
    Qe = scipy.linalg.block_diag(Qa, np.zeros((n, n)))
    dec = Acl.T @ W @ Acl - W + (Qe + R * Ke.T @ Ke) / gv
    cert["max_eig_decrease"] = float(np.linalg.eigvalsh(0.5 * (dec + dec.T)).max()) / max(1.0, np.abs(W).max())
    cert["min_eig_W"] = float(np.linalg.eigvalsh(W).min())
    cert["ellipsoid_u_bound"] = float(np.sqrt(Ke @ Winv @ Ke.T)[0, 0])
    cert["ellipsoid_p_bound"] = float(np.sqrt(Ce @ Acl @ Winv @ Acl.T @ Ce.T)[0, 0])
    # x_c(0): the state the reading's certificate assumes - for [[1, x0'], [x0, X]] >= 0 the one that puts
    # x_e(0) = [x0; x_c(0)] deepest in the ellipsoid (minimiser of x_e' W x_e), for x0' Y x0 <= 1 zero - or zero
    if controller_start == "zero" or initial_condition == "state_zero":
        xc0 = np.zeros(n)
    else:
        xc0 = -np.linalg.solve(W[n:, n:], W[n:, :n] @ x0)
    xe0 = np.concatenate([x0, xc0])
    cert["x0_level"] = float(xe0 @ W @ xe0)
    certifies = (initial_condition, controller_start) in (("plant_block", "certified"), ("state_zero", "certified"),
                                                          ("state_zero", "zero"))
    cert["spectral_radius"] = float(np.abs(np.linalg.eigvals(Acl)).max())
    cert["cond_I_minus_YX"] = cond
    problems = []
    if cert["max_eig_decrease"] > cert_tol:
        problems.append(f"Lyapunov decrease max eig {cert['max_eig_decrease']:.2e} > 0")
    if cert["min_eig_W"] <= 0:
        problems.append("W not positive definite")
    if cert["ellipsoid_u_bound"] > u_max * (1 + BOUND_RTOL):
        problems.append(f"u bound {cert['ellipsoid_u_bound']:.4g} > u_max")
    if cert["ellipsoid_p_bound"] > p_max * (1 + BOUND_RTOL):
        problems.append(f"p bound {cert['ellipsoid_p_bound']:.4g} > p_max")
    if cert["x0_level"] > 1 + BOUND_RTOL and certifies:  # the other readings are reported without the guarantee
        problems.append(f"x0 outside the ellipsoid (level {cert['x0_level']:.4g})")
    if cert["spectral_radius"] >= 1:
        problems.append(f"closed loop unstable (spectral radius {cert['spectral_radius']:.6f})")
    if problems and res.status != "optimal":
        raise _infeasible(A, B, C, Qh, Rh, u_max, p_max, x0, margin, dt, zc,
                          "inaccurate solution: " + "; ".join(problems), initial_condition)
    if problems:
        raise DesignError("LMI controller fails the closed-loop re-check: " + "; ".join(problems)
                          + "; the solve is inaccurate: rescale the problem or increase 'margin'")

    # --- static gain N (11) from the closed-loop DC gain p_ref -> p
    Bref1 = np.vstack([np.zeros((n, 1)), Bc])
    dc = float((Ce @ np.linalg.solve(np.eye(2 * n) - Acl, Bref1))[0, 0])
    if abs(dc) < DC_GAIN_MIN:
        raise DesignError("closed loop has zero DC gain from p_ref to p: N (11) does not exist")
    return LmiOutputFeedbackDesign(
        A=A, B=B, C=C, dt=float(dt), zc=float(zc), Q=Qa, R=np.array([[R]]), u_max=float(u_max),
        p_max=float(p_max), x0=x0, gamma=gv, X=Xv, Y=Yv, L=Lv, F=Fv, Z=Zv, Ac=Ac, Bc=Bc, Cc=Cc,
        N=1.0 / dc, xc0=xc0, certificate=cert,
        solver={"status": res.status, "solver": "CLARABEL", "gamma_optimum": res.optimum, "backoff": res.backoff,
                "certified_relative_margin": {short[k]: v for k, v in res.certified_rel.items()}},
        initial_condition=initial_condition, controller_start=controller_start,
    )


def design(plant, *, rate_hz, **options) -> LmiOutputFeedbackDesign:
    """LMI robust dynamic output feedback for a cart-table plant (seed 001 eqs. (10)-(29)).

    Parameters
    ----------
    plant : plants.LinearPlant or control.StateSpace
        Discrete time, single input and output, ``D = 0``; e.g.
        ``plants.load("cart_table", dt=..., zc=...)``.
    rate_hz : float
        Must equal ``1 / plant.dt``.
    **options
        See :data:`OPTIONS` (``R``, ``Q``, ``u_max``, ``p_max``, ``step``,
        ``initial_condition``, ``controller_start``, ``margin``, ``cert_tol``).

    Raises
    ------
    synth.options.OptionError
        Unknown option, wrong type or range.
    ValueError
        Wrong plant or rate.
    synth.errors.DesignError
        Infeasible LMIs (naming the constraint) or a failed certificate.
    """
    from plants.linear import siso_plant_at

    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    plant = siso_plant_at(plant, rate_hz, who="synth.laws.lmi_output_feedback.design")
    x0 = np.zeros(plant.nx)
    x0[0] = -opt["step"]
    return solve_lmi(plant.A, plant.B, plant.C, Q=opt["Q"], R=opt["R"], u_max=opt["u_max"], p_max=opt["p_max"],
                     x0=x0, dt=plant.dt, zc=plant.params.get("zc", float("nan")),
                     margin=opt["margin"], cert_tol=opt["cert_tol"], initial_condition=opt["initial_condition"],
                     controller_start=opt["controller_start"], relative_margin=opt["lmi_relative_margin"])


def z_bound(des: LmiOutputFeedbackDesign) -> np.ndarray:
    """Half-width of the range of z = x_c (module docstring, "Range of z"): the ellipsoid's projection."""
    n = des.A.shape[0]
    xhat = _xhat(des.X, des.Y, np.eye(n) - des.Y @ des.X)
    Acl, Bref, _, _ = des.closed_loop()
    xc_unit = np.linalg.solve(np.eye(2 * n) - Acl, Bref)[n:, 0]
    # the level of the design's x_e(0) is 1 up to the solver's round-off (accepted to BOUND_RTOL); the
    # range is the projection of the ellipsoid at that level, so that z0 = x_c(0) is inside it
    level = max(1.0, des.certificate["x0_level"])
    return np.sqrt(level * np.clip(np.diag(xhat), 0.0, None)) + des.step * np.abs(xc_unit)


def _visible_ellipsoid(des: LmiOutputFeedbackDesign):
    """The invariant ellipsoid projected on what the controller sees, [p; x_c]: (G, eq_unit, level).

    The certificate's region is ``{x_e' W x_e <= level}`` in the closed-loop
    deviation ``x_e = [x - x_eq; x_c - x_c,eq]`` (module docstring), with
    ``level = max(1, x0_level)`` as for the range of z. The plant state x is
    not measured (only p = C x), so the per-sample margin uses the
    ellipsoid's projection on ``[p; x_c]``: ``{d' G^-1 d <= level}`` with
    ``G = T W^-1 T'``, ``T = [[C, 0], [0, I]]``, the smallest set that contains
    every ``T x_e`` of the ellipsoid. ``d = [p; x_c] - eq_unit p_ref`` is the
    deviation from the equilibrium for a constant reference, ``eq_unit = T (I -
    A_cl)^-1 B_ref``. A negative margin proves x_e left the ellipsoid; a
    non-negative one is necessary, not sufficient (the unmeasured part of x).
    """
    n = des.A.shape[0]
    Acl, Bref, Cp, _ = des.closed_loop()
    Winv = np.block([[des.X, np.eye(n)], [np.eye(n), _xhat(des.X, des.Y, np.eye(n) - des.Y @ des.X)]])
    T = np.vstack([Cp, np.hstack([np.zeros((n, n)), np.eye(n)])])
    G = T @ Winv @ T.T
    G = 0.5 * (G + G.T)
    eq_unit = (T @ np.linalg.solve(np.eye(2 * n) - Acl, Bref))[:, 0]
    return G, eq_unit, max(1.0, des.certificate["x0_level"])


def law(des: LmiOutputFeedbackDesign):
    """Controller (10) as a :class:`synth.law.Law`.

    ``x = [p]`` (measured ZMP), ``r = [p_ref]``, ``z = x_c`` (n);
    ``u = C_c x_c`` and ``x_c+ = A_c x_c + B_c (N p_ref - p)``. ``z0`` is
    the design's ``x_c(0)`` (for a step of the design height from rest);
    saturation at ``+-u_max``, which the certificate says is never reached
    inside the ellipsoid.
    """
    import casadi as ca

    from synth.law import Law, make_certificate, make_step

    n = des.A.shape[0]
    x = ca.SX.sym("x", 1)
    r = ca.SX.sym("r", 1)
    z = ca.SX.sym("z", n)
    u = ca.mtimes(ca.DM(des.Cc), z)
    zn = ca.mtimes(ca.DM(des.Ac), z) + ca.DM(des.Bc) * (des.N * r - x)
    step = make_step("lmi_of", x, r, z, u, zn)
    Ac, Bc, Cc, N = des.Ac.copy(), des.Bc[:, 0].copy(), des.Cc[0].copy(), des.N

    def numpy_step(xv, rv, zv):
        # eq. (10): u(k) = C_c x_c(k); x_c(k+1) = A_c x_c(k) + B_c (N p_ref(k) - p(k))
        p = float(np.asarray(xv, float).reshape(1)[0])
        pr = float(np.asarray(rv, float).reshape(1)[0])
        xc = np.asarray(zv, float).reshape(n)
        return np.array([Cc @ xc]), Ac @ xc + Bc * (N * pr - p)

    G, eq_unit, level = _visible_ellipsoid(des)
    d = ca.vertcat(x, z) - ca.DM(eq_unit) * r
    margin = 1.0 - ca.dot(d, ca.mtimes(ca.DM(np.linalg.inv(G)), d)) / level

    def numpy_certificate(xv, rv, zv):
        dv = np.concatenate([np.asarray(xv, float).reshape(1), np.asarray(zv, float).reshape(n)]) \
            - eq_unit * float(np.asarray(rv, float).reshape(1)[0])
        return float(1.0 - dv @ np.linalg.solve(G, dv) / level)

    return Law(
        certificate=make_certificate("lmi_of", x, r, z, margin), numpy_certificate=numpy_certificate,
        certificate_what="invariant ellipsoid seen by the controller: 1 - d' (T W^-1 T')^-1 d / level, "
                         "d = [p; x_c] - their equilibrium for p_ref; < 0 only outside {x_e' W x_e <= level}",
        name="lmi_output_feedback", step=step, numpy_step=numpy_step, z0=des.xc0.copy(),
        z_min=-z_bound(des), z_max=z_bound(des),
        u_min=np.array([-des.u_max]), u_max=np.array([des.u_max]), period=des.dt,
        x_names=("p",), r_names=("p_ref",), z_names=tuple(f"xc{i}" for i in range(n)), u_names=("jerk",),
        source="seed 001 (001_e72d8f7b1b7b8be2.txt) eqs. (10)-(29); Kothare et al. 1996; Scherer et al. 1997",
        premises=premises(des),
    )


def premises(des: LmiOutputFeedbackDesign) -> tuple:
    """What the invariant-ellipsoid argument of (14)-(28) needs, as :class:`synth.premises.Premise` values.

    The LMIs make {x_e' W x_e <= 1} invariant for the nominal cart-table with no disturbance and the exact
    ZMP fed back, and inside it |u| <= u_max (25), |p| <= p_max (28): the initial state must be inside it
    (design), the closed loop must stay there (the certificate), and the plant and its reading must be the
    model's.
    """
    from synth.premises import Premise

    return (
        Premise("ellipsoid_20", "initial state in the invariant ellipsoid (20)", "x_e(0)' W x_e(0) <= 1 for the "
                "design's step (the LMIs (17)-(21) solved, each re-checked)", "design", bound=1.0 + BOUND_RTOL,
                value=float(des.certificate["x0_level"]), held=des.guaranteed, unit="(level)"),
        Premise("ellipsoid_run", "the run inside the ellipsoid", "the law's certificate margin >= 0 at every sample "
                "(the ellipsoid's shadow on [p; x_c]: necessary, not sufficient, as the rest of x is not measured)",
                "certificate", then="the constraints |u| <= u_max and |p| <= p_max were shown by the run"),
        Premise("model", "the plant is the cart-table model (6)", "A, B, C of the plant are the design's (zc, dt)",
                "model", then="the drawn CoM heights' runs were shown by simulation"),
        Premise("exact_output", "the exact ZMP fed back, no disturbance", "p(k) read without noise", "noise",
                then="the noisy runs were shown by simulation"),
    )
