r"""PD control with computed feedforward (seed 002, Kelly & Salgado 1994).

Law (seed 002, Section II)::

    tau = Kp e + Kv de + M(q_d) a_d + C(q_d, v_d) v_d + g(q_d),   e = q_d - q.

The feedforward is exactly the inverse dynamics along the desired
trajectory, so the generated step computes it with RNEA(q_d, v_d, a_d)
(O(n), no matrix); the numpy implementation (``Law.numpy_step``) forms M, C
and g with Pinocchio, as printed.

Design procedure
----------------
Closed loop (with q = q_d - e, v = v_d - de)::

    M(q) dde = -Kp e - Kv de - C(q, v) de - h(t, e, de),
    h = [M(q_d) - M(q)] a_d + [C(q_d, v_d) - C(q, v)] v_d + g(q_d) - g(q).

With the Property-2 constants (:mod:`synth.solvers.model_bounds`) and the sup
norms ``a_M = sup_t ||a_d||``, ``v_M = sup_t ||v_d||`` along the
trajectory::

    ||h(t, e, 0)|| <= k_h ||e||,   k_h = k_M a_M + k_C2 v_M^2 + k_g,
    ||h(t, e, de)|| <= k_h ||e|| + k_C1 v_M ||de||        (C linear in v).

1. *Equilibrium uniqueness* (seed 002, Sec. III-A): the equilibria solve
   ``Kp e + h(t, e, 0) = 0``; the origin is the only one if
   ``lambda_min(Kp) > k_h``.
2. *Local exponential stability* (Sec. III-B; the printed bound on Kv is
   garbled, so we derive it from the paper's Lyapunov function). Take::

       V = 1/2 de' M(q) de + 1/2 e' Kp e + eps e' M(q) de.

   V is positive definite when ``eps < sqrt(lambda_min(Kp) m_min) / m_max``.
   Using ``dM/dt = C + C'`` (Property 1) and the bounds above::

       dV/dt <= -eps (kp - k_h) ||e||^2
                - (kv - k_C1 v_M - eps m_max) ||de||^2
                + (k_h + eps (2 k_C1 v_M + kv_max)) ||e|| ||de||
                + eps k_C1 ||e|| ||de||^2,

   with ``kp = lambda_min(Kp)``, ``kv = lambda_min(Kv)``,
   ``kv_max = lambda_max(Kv)``. The cubic term is dominated near the
   origin, so dV/dt is negative definite locally (which gives local
   exponential stability) when the quadratic form is, i.e. when
   ``kp > k_h`` and, for s = kp - k_h, b = k_h + eps (2 k_C1 v_M + kv_max)::

       4 eps s (kv - k_C1 v_M - eps m_max) > b^2.

   :func:`stability_margin` searches eps in (0, eps_max) for that
   inequality; :func:`kv_lower_bound` gives the smallest ``kv = kv_max``
   (Kv = kv I) that satisfies it for a given Kp.

3. *Sampled-data check* (ours; the paper's analysis is in continuous
   time). Linearised about the trajectory, with the feedforward exact and
   the gains dominant, each sample of the loop under a zero-order hold is
   ``[e, de]+ = Phi [e, de]`` with ``W = M(q_d)^-1``::

       Phi = [[I - T^2/2 W Kp, T I - T^2/2 W Kv],
              [-T W Kp,        I - T W Kv       ]].

   The design reports the largest spectral radius of Phi over the
   reference (M at evenly spaced times) and, with ``check_sampled``,
   refuses gains for which it is >= 1: the bounds of 1. and 2. grow with
   the joint box and n (k_g is n max|dg_i/dq_j| over the whole box), so on
   a 6-joint arm with light wrists they can ask for gains no loop at the
   chosen rate can apply.

Gains: given explicitly (``kp``, ``kv``: one number or one per joint,
diagonal) or chosen as ``Kp = max(kp_factor k_h, w^2 m_max) I`` and
``Kv = max(kv_factor kv_lower_bound, 2 zeta w m_max) I``, with ``w`` the
option ``bandwidth`` (rad/s). Gains that violate either bound raise
:class:`synth.errors.DesignError` with the bound.

Coordinates (option ``gain_shape``, ours). The argument above holds for
any Euler-Lagrange model, and so in the coordinates ``q = S q~`` for a
constant symmetric positive definite S: ``M~ = S M S``, ``C~ = S C S``,
``g~ = S g``, ``e~ = S^-1 e``, ``K~ = S K S`` (Properties 1-2 hold for the
new model). ``gain_shape = "joint_inertia"`` (the default) takes
``S = diag(M(q_c))^-1/2``, q_c the centre of the certified box (so M~(q_c)
has a unit diagonal), runs steps 1-2 there, with the constants of the new
model (``model_bounds(scale=S)``) and the sup norms of ``S^-1 v_d``,
``S^-1 a_d``, and chooses ``K~p = kp I``, i.e. ``Kp = kp diag(M(q_c))``
and ``Kv = kv diag(M(q_c))``: each joint's gains in proportion to its own
inertia. ``"inertia_matrix"`` takes ``S = M(q_c)^-1/2`` (``Kp = kp M(q_c)``,
coupling included: every mode of the loop at q_c gets the same poles; its
constants are dearer to certify, every entry depending on every joint, and
larger on long chains). ``"scalar"`` is the seed's reading (S = I,
``Kp = kp I``): on a robot whose joints differ in inertia by 100x (a
Panda's fingers and shoulder) its single kp puts the light joints' poles
beyond any sampling rate (on the SO-101 and the Talos arm of
example-robot-data the sampled loop's spectral radius is 87 and 37 at
1 kHz, where "joint_inertia" gives 0.98).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from plants.reference import PinocchioDynamics

from synth.errors import DesignError
from synth.law import Law, make_certificate, make_step, robot_signal_names
from synth.options import RATE_HZ, REQUIRED, Option, Schema
from synth.solvers.model_bounds import ModelBounds, model_bounds, reference_box

SOURCE = "seed 002 (002_0c0594017a519086.txt), Kelly & Salgado 1994, Sec. II-III"


@dataclass(frozen=True, eq=False)
class PDFeedforwardDesign:
    """Result of the seed-002 design procedure."""

    plant: object
    Kp: np.ndarray
    Kv: np.ndarray
    bounds: ModelBounds
    v_sup: float
    a_sup: float
    k_h: float
    kv_min: float
    eps: float
    margin: float
    rate_hz: float
    gains_from: str
    rho_sampled: float       # largest spectral radius of Phi over the reference (module docstring, 3.)
    rho_sampled_time: float  # the reference time where it is reached (s)
    box_lo: np.ndarray = None  # the box of q the model constants are certified over (rad or m), option box_margin
    box_hi: np.ndarray = None
    scale: np.ndarray = None   # S (n, n) of the coordinates q = S q~ the bounds hold in (option gain_shape)
    gain_shape: str = "scalar"

    def to_bound_coordinates(self) -> np.ndarray:
        """S^-1: maps a velocity or acceleration of q to the coordinates q~ of the bounds (I without a scale)."""
        return np.eye(self.plant.nq) if self.scale is None else np.linalg.inv(np.asarray(self.scale, float))

    def summary(self) -> dict:
        return {
            "Kp_diag": np.diag(self.Kp).tolist(), "Kv_diag": np.diag(self.Kv).tolist(),
            **self.bounds.summary(), "v_sup": self.v_sup, "a_sup": self.a_sup,
            "kp_lower_bound": self.k_h, "kv_lower_bound": self.kv_min, "lyapunov_eps": self.eps,
            "lyapunov_margin": self.margin, "rate_hz": self.rate_hz, "gains_from": self.gains_from,
            "rho_sampled": self.rho_sampled, "rho_sampled_time": self.rho_sampled_time,
            "certified_box": [np.asarray(self.box_lo).tolist(), np.asarray(self.box_hi).tolist()],
            "gain_shape": self.gain_shape, "coordinates_S": np.asarray(self.scale, float).tolist(),
        }

    def report_lines(self) -> list[str]:
        b = self.bounds
        return [
            f"Design procedure of {SOURCE}.",
            "",
            "| quantity | value |", "|---|---|",
            f"| coordinates of the bounds | q = S q~, " + {"scalar": "S = I (seed 002)",
                                                        "joint_inertia": "S = diag(M(q_c))^-1/2",
                                                        "inertia_matrix": "S = M(q_c)^-1/2"}[self.gain_shape]
            + " at the box's centre q_c |",
            f"| k_M, k_C1, k_C2, k_g | {b.k_M:.4g}, {b.k_C1:.4g}, {b.k_C2:.4g}, {b.k_g:.4g} |",
            f"| box of q the constants are certified over | [{', '.join(f'{v:.3g}' for v in self.box_lo)}] .. "
            f"[{', '.join(f'{v:.3g}' for v in self.box_hi)}] |",
            f"| eig(M~) range over that box | [{b.m_min:.4g}, {b.m_max:.4g}] |",
            f"| sup ‖q̇~_d‖, sup ‖q̈~_d‖ | {self.v_sup:.4g}, {self.a_sup:.4g} |",
            f"| bound λmin(Kp) > k_h (uniqueness) | {self.k_h:.4g} N m/rad |",
            f"| bound λmin(Kv) (local exp. stability, for this Kp) | {self.kv_min:.4g} N m s/rad |",
            f"| chosen Kp ({self.gains_from}) | diag({', '.join(f'{v:.4g}' for v in np.diag(self.Kp))}) |",
            f"| chosen Kv | diag({', '.join(f'{v:.4g}' for v in np.diag(self.Kv))}) |",
            f"| Lyapunov ε, margin 4εs(kv-…)-b² | {self.eps:.3g}, {self.margin:.4g} |",
            f"| sampled loop at {self.rate_hz:g} Hz: max spectral radius over the reference (ours) | "
            f"{self.rho_sampled:.4f} at t = {self.rho_sampled_time:.3g} s |",
        ]


def stability_margin(kp_min, kv_min, kv_max, *, bounds: ModelBounds, k_h, v_sup, n_eps: int = 400):
    """Best Lyapunov margin over eps (positive means locally exponentially stable).

    Returns
    -------
    (margin, eps) : the largest ``4 eps s (kv - k_C1 v_M - eps m_max) - b^2``
    found and the eps achieving it (margin <= 0: no eps certifies).
    """
    s = kp_min - k_h
    if s <= 0:
        return -np.inf, np.nan
    eps_max = np.sqrt(kp_min * bounds.m_min) / bounds.m_max
    best = (-np.inf, np.nan)
    for eps in eps_max * np.logspace(-6, 0, n_eps, endpoint=False):
        b = k_h + eps * (2 * bounds.k_C1 * v_sup + kv_max)
        margin = 4 * eps * s * (kv_min - bounds.k_C1 * v_sup - eps * bounds.m_max) - b * b
        if margin > best[0]:
            best = (float(margin), float(eps))
    return best


def kv_lower_bound(kp_min, *, bounds: ModelBounds, k_h, v_sup) -> float:
    """Smallest kv with Kv = kv I that the Lyapunov argument certifies for this Kp."""
    if kp_min <= k_h:
        return np.inf
    lo, hi = 0.0, 1.0
    while stability_margin(kp_min, hi, hi, bounds=bounds, k_h=k_h, v_sup=v_sup)[0] <= 0:
        lo, hi = hi, 2 * hi
        if hi > 1e12:
            return np.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if stability_margin(kp_min, mid, mid, bounds=bounds, k_h=k_h, v_sup=v_sup)[0] > 0:
            hi = mid
        else:
            lo = mid
    return hi


#: reference times at which the sampled-data check evaluates M(q_d) (ours: evenly spaced, ends included)
SAMPLED_CHECK_TIMES = 101


def sampled_loop(M, Kp, Kv, period):
    """Phi of the module docstring (3.): the linearised error loop over one period with a zero-order hold."""
    n = M.shape[0]
    W = np.linalg.inv(M)
    I = np.eye(n)
    T = period
    return np.block([[I - 0.5 * T * T * W @ Kp, T * I - 0.5 * T * T * W @ Kv],
                     [-T * W @ Kp, I - T * W @ Kv]])


def sampled_radius(plant, reference, Kp, Kv, period):
    """(largest spectral radius of Phi over the reference, the time where it is reached)."""
    ts = np.linspace(0.0, reference.duration, SAMPLED_CHECK_TIMES)
    Qd = reference.samples(ts)[0]
    Ms = np.array(plant.mass_matrix.map(len(ts))(Qd.T), dtype=float)  # (n, n * len(ts))
    n = plant.nq
    rho = [float(np.abs(np.linalg.eigvals(sampled_loop(Ms[:, k * n:(k + 1) * n], Kp, Kv, period))).max())
           for k in range(len(ts))]
    k = int(np.argmax(rho))
    return rho[k], float(ts[k])


def _diag_gain(name, value, n):
    """One number (times I) or n numbers (a diagonal); the schema has checked they are finite and > 0."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ValueError(f"{name} must be one positive number or {n} positive numbers (diagonal), got {value!r}")
    return np.diag(arr)


#: cap of the default bandwidth (rad/s; ours: the seed 002 design's arm2_pdff value, the default before issue 22)
BANDWIDTH_CAP = 30.0
#: the default board's velocity estimator: a first-order filter with its corner at rate_hz / this
#: (verify.board.table.DEFAULT_CUTOFF_DIVISOR, restated here: synth does not import verify)
ESTIMATOR_CUTOFF_DIVISOR = 20.0


def default_bandwidth(rate_hz: float, zeta: float, m_min: float, m_max: float) -> float:
    """The default ``bandwidth`` (rad/s): ``min(BANDWIDTH_CAP, w_est m_min / (2 zeta m_max))``.

    With ``Kv = 2 zeta w m_max I`` the fastest pole of the joint loops is
    about ``Kv / m_min`` (the lightest inertia over the certified box); it
    is kept at the corner ``w_est = 2 pi rate_hz / ESTIMATOR_CUTOFF_DIVISOR``
    of the board's velocity filter, where the filter's phase lag is 45
    degrees, so the damping the law relies on is the damping the board
    delivers (issue 20: the estimator is in the loop that runs).
    """
    w_est = 2.0 * np.pi * rate_hz / ESTIMATOR_CUTOFF_DIVISOR
    return float(min(BANDWIDTH_CAP, w_est * m_min / (2.0 * zeta * m_max)))


#: options of :func:`design` (every default ours; seed 002 gives a procedure, not gains)
OPTIONS = Schema(
    "law family 'pd_feedforward'",
    Option("reference", REQUIRED, "-", "the desired trajectory r(t); its sup norms of v_d and a_d at the loop "
           "rate enter the bounds (seed 002 Sec. III)", kind="any"),
    Option("kp", None, "N m/rad", "diagonal of Kp, one number (times I) or one per joint; given gains are "
           "checked against the bounds, not changed", kind="vector", low=0.0, low_open=True),
    Option("kv", None, "N m s/rad", "diagonal of Kv, one number (times I) or one per joint; checked, not "
           "changed", kind="vector", low=0.0, low_open=True),
    Option("bandwidth", None, "rad/s", "without kp/kv: Kp >= w^2 m_max, Kv >= 2 zeta w m_max (ours). Unset: "
           "w = min(30 rad/s, w_est m_min / (2 zeta m_max)), the largest w whose fastest joint pole Kv / m_min "
           "stays at the default board's velocity filter corner w_est = 2 pi rate_hz / 20 (verify.board; the "
           "estimator's lag is then at most 45 degrees there), with m_min, m_max the eigenvalue range of M over "
           "the certified box; 30 rad/s caps it (the value of seed 002's arm2 design)", low=0.0, low_open=True),
    Option("zeta", 1.0, "-", "without kv: damping ratio of the bandwidth rule (ours)", low=0.0, low_open=True),
    Option("kp_factor", 3.0, "-", "without kp: Kp at least this factor over the uniqueness bound k_h (ours; "
           "no Kv passes the Lyapunov test unless lambda_min(Kp) > 2 k_h)", low=1.0, low_open=True),
    Option("kv_factor", 1.2, "-", "without kv: Kv at least this factor over the stability bound (ours)",
           low=1.0, low_open=True),
    Option("sup_headroom", 0.01, "-", "the certified region's sup ||v_d||, sup ||a_d|| this fraction above the "
           "reference's, so that r(k) rounded to float32 on the board stays inside it (without, the peak sample "
           "sits on the boundary and rounds out by an ulp); k_h and the gains are checked with them (ours)",
           low=0.0, high=1.0),
    Option("gain_shape", "joint_inertia", "-", "the coordinates of Kelly's bounds and the shape of the chosen gains: "
           "'joint_inertia' (q = S q~, S = diag(M(q_c))^-1/2 at the certified box's centre q_c: Kp = kp diag(M(q_c)), "
           "Kv = kv diag(M(q_c)), each joint's gains in proportion to its inertia; ours), 'inertia_matrix' (S = "
           "M(q_c)^-1/2: Kp = kp M(q_c), coupling included; ours) or 'scalar' (seed 002's Kp = kp I); given kp and "
           "kv are checked in the same coordinates", kind="str", choices=("joint_inertia", "inertia_matrix", "scalar")),
    Option("bound_norms", "tight", "-", "Kelly's constants: 'entrywise' (n^2 max|dM_ij/dq_k|, ..., the "
           "textbook's, seed 002) or 'tight' (each the smaller of that and the supremum of the Frobenius norm of "
           "the same tensor, which bounds the same multilinear map: 40-300x smaller on 6-9 joint arms; ours)",
           kind="str", choices=("entrywise", "tight")),
    Option("check_sampled", True, "-", "refuse gains whose loop, sampled at rate_hz with a zero-order hold and "
           "linearised about the reference, is unstable (ours)", kind="bool"),
    # the default box: Kelly's constants over the whole joint box grow with every pose the robot could take
    # (Kp = 1.3e6 N m/rad on a Panda); the proof needs them only where q and q_d are, i.e. on the reference's
    # range widened by the tracking error the loop may add (issue 22, item 3)
    Option("box_margin", 0.1, "rad or m", "the model constants k_M, k_C1, k_C2, k_g and eig(M) are certified "
           "over the box the reference visits (min and max of q_d over its samples) widened by this much on each "
           "side and cut to the joint limits; the certificate monitor flags a sample with q or q_d outside it. "
           "A negative value: the whole joint box (the seed 002 reading). Ours: 0.1 rad, ten times the tracking "
           "errors the seed designs reach", low=-1.0, high=10.0),
)


def design(plant, *, rate_hz: float, **options) -> PDFeedforwardDesign:
    """Gains for PD + computed feedforward that satisfy both Kelly bounds.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    rate_hz : float
        Loop rate (Hz).
    **options
        :data:`OPTIONS`: ``reference`` (required, a
        :class:`synth.references.JointTrajectory`), ``kp``, ``kv``,
        ``bandwidth``, ``zeta``, ``kp_factor``, ``kv_factor``, ``check_sampled``.

    Raises
    ------
    synth.options.OptionError
        Unknown option, wrong type or out-of-range value (e.g. a negative
        or non-finite bandwidth).
    DesignError
        If given gains are below the uniqueness bound on lambda_min(Kp) or
        the stability bound on Kv, or (``check_sampled``) the sampled loop
        is unstable.
    """
    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    reference, kp, kv = opt["reference"], opt["kp"], opt["kv"]
    bandwidth, zeta, kp_factor, kv_factor = opt["bandwidth"], opt["zeta"], opt["kp_factor"], opt["kv_factor"]
    if not callable(getattr(reference, "sup_norms", None)):
        raise ValueError(f"pd_feedforward: reference must be a synth.references.JointTrajectory (the design "
                         f"file's [reference] table), got {type(reference).__name__}")
    n = plant.nq
    if opt["box_margin"] < 0.0:  # the seed's reading: the whole joint box
        from plants.model import configuration_box

        box_lo, box_hi = configuration_box(plant)
        box = None
    else:
        box_lo, box_hi = reference_box(plant, reference, rate_hz, opt["box_margin"])
        box = (box_lo, box_hi)
    # module docstring, "Coordinates": G the gain shape (K = k G), S = G^-1/2 (K~ = S K S = k I)
    if opt["gain_shape"] == "scalar":
        G = S = np.eye(n)
    else:
        Mc = np.array(plant.mass_matrix(0.5 * (np.asarray(box_lo) + np.asarray(box_hi))), dtype=float)
        if opt["gain_shape"] == "inertia_matrix":
            G = 0.5 * (Mc + Mc.T)
            lam, U = np.linalg.eigh(G)
            S = (U / np.sqrt(lam)) @ U.T
        else:  # joint_inertia
            G = np.diag(np.diag(Mc))
            S = np.diag(1.0 / np.sqrt(np.diag(Mc)))
    bounds = model_bounds(plant, box=box, scale=None if opt["gain_shape"] == "scalar" else S,
                          norms=opt["bound_norms"])
    v_sup, a_sup = (v * (1.0 + opt["sup_headroom"]) for v in scaled_sup_norms(reference, rate_hz, S))
    k_h = bounds.k_M * a_sup + bounds.k_C2 * v_sup ** 2 + bounds.k_g
    if bandwidth is None:  # derived from the rate, the board's estimator and the robot (default_bandwidth)
        bandwidth = default_bandwidth(rate_hz, zeta, bounds.m_min, bounds.m_max)
    if kp is None:
        kp_bound, kp_bandwidth = kp_factor * k_h, bandwidth ** 2 * bounds.m_max
        Kp = max(kp_bound, kp_bandwidth) * G
        # which of the two sets Kp: a user who raises the bandwidth under a binding bound changes nothing (issue 29)
        binds = (f"{kp_factor:g} k_h = {kp_bound:.4g} binds (w² m_max = {kp_bandwidth:.4g}: the bandwidth does not "
                 "set Kp)" if kp_bound >= kp_bandwidth else
                 f"w² m_max = {kp_bandwidth:.4g} binds ({kp_factor:g} k_h = {kp_bound:.4g})")
        gains_from = (f"chosen: max({kp_factor} k_h, w² m_max), w = {bandwidth:.4g} rad/s"
                      + {"scalar": "", "joint_inertia": ", times M_ii(q_c) per joint",
                         "inertia_matrix": ", times M(q_c)"}[opt["gain_shape"]] + f"; {binds}")
    else:
        Kp = _diag_gain("kp", kp, n)
        gains_from = "given"
    kps = np.linalg.eigvalsh(S @ Kp @ S)  # of K~p, the bounds' coordinates
    kp_min = float(kps.min())
    # what a refusal shows of the design so far (refused.md): the certified constants and the gains' origin
    so_far = {"k_M": bounds.k_M, "k_C1": bounds.k_C1, "k_C2": bounds.k_C2, "k_g": bounds.k_g, "m_min": bounds.m_min,
              "m_max": bounds.m_max, "sup_v_d": v_sup, "sup_a_d": a_sup, "k_h": k_h, "bandwidth": bandwidth,
              "gain_shape": opt["gain_shape"], "gains_from": gains_from, "Kp_diag": np.diag(Kp).tolist(),
              "lambda_min_Kp": kp_min}
    if kp_min <= k_h:
        raise DesignError(
            f"lambda_min(Kp) = {kp_min:.4g} is not above the equilibrium-uniqueness bound "
            f"k_M sup|a_d| + k_C2 sup|v_d|^2 + k_g = {k_h:.4g} (seed 002, Sec. III-A); raise kp above "
            f"{k_h:.4g} or slow the desired trajectory", figures=so_far,
            binding={"figure": "lambda_min(Kp)", "value": kp_min, "bound": k_h, "bound_name": "k_h", "must": "above"})
    kv_min = kv_lower_bound(kp_min, bounds=bounds, k_h=k_h, v_sup=v_sup)
    if not np.isfinite(kv_min):
        raise DesignError(
            f"lambda_min(Kp) = {kp_min:.4g} is above the uniqueness bound k_h = {k_h:.4g} but no Kv = kv I passes "
            "the Lyapunov test of seed 002 Sec. III-B for it (it needs lambda_min(Kp) > 2 k_h at least); raise kp "
            "(or kp_factor) or slow the desired trajectory", figures=so_far,
            binding={"figure": "lambda_min(Kp)", "value": kp_min, "bound": 2 * k_h, "bound_name": "2 k_h",
                     "must": "above"})
    if kv is None:
        Kv = max(kv_factor * kv_min, 2 * zeta * bandwidth * bounds.m_max) * G
    else:
        Kv = _diag_gain("kv", kv, n)
    kvd = np.diag(Kv)
    kvs = np.linalg.eigvalsh(S @ Kv @ S)
    margin, eps = stability_margin(kp_min, kvs.min(), kvs.max(), bounds=bounds, k_h=k_h, v_sup=v_sup)
    so_far.update(kv_min=kv_min, Kv_diag=kvd.tolist())
    if margin <= 0:
        raise DesignError(
            f"Kv = diag({', '.join(f'{v:.4g}' for v in kvd)}) is not certified locally exponentially stable "
            f"by the Lyapunov bound for lambda_min(Kp) = {kp_min:.4g}: need Kv = kv I with kv above "
            f"{kv_min:.4g} (and not so large that the cross term dominates); see synth.laws.pd_feedforward",
            figures=so_far, binding={"figure": "the Lyapunov margin of seed 002 Sec. III-B", "value": margin,
                                     "bound": 0.0, "bound_name": "0", "must": "above"})
    rho, rho_t = sampled_radius(plant, reference, Kp, Kv, 1.0 / rate_hz)
    if opt["check_sampled"] and rho >= 1.0:
        raise DesignError(
            f"pd_feedforward: the gains Kp = diag({', '.join(f'{v:.4g}' for v in np.diag(Kp))}), Kv = "
            f"diag({', '.join(f'{v:.4g}' for v in kvd)}) satisfy the Kelly bounds but the loop sampled at "
            f"{rate_hz:g} Hz is unstable (spectral radius {rho:.4g} >= 1 at t = {rho_t:.3g} s of the reference, "
            "linearised with a zero-order hold). The limit: the lightest inertia over the certified box, m_min = "
            f"{bounds.m_min:.3g} (of M~, {opt['gain_shape']} coordinates), sees the velocity-loop pole Kv~/m_min = "
            f"{kvs.max() / bounds.m_min:.4g} rad/s and Kp~/m_min = {kps.max() / bounds.m_min:.4g} "
            f"1/s^2 against 2 rate_hz = {2 * rate_hz:g} 1/s "
            f"and rate_hz^2 = {rate_hz ** 2:g} 1/s^2; Kelly's bounds ask lambda_min(Kp) > k_h = {k_h:.4g} N m/rad "
            f"and kv > {kv_min:.4g} N m s/rad (k_M {bounds.k_M:.3g}, k_C1 {bounds.k_C1:.3g}, k_C2 {bounds.k_C2:.3g}, "
            f"k_g {bounds.k_g:.3g}, sup|v~_d| {v_sup:.3g}, sup|a~_d| {a_sup:.3g}). Raise rate_hz, slow "
            f"the reference, narrow box_margin (now {opt['box_margin']:g} rad), or pass check_sampled = false to run "
            "it anyway", figures=dict(so_far, rho_sampled_time=rho_t),
            binding={"figure": "spectral radius of the sampled loop", "value": rho, "bound": 1.0, "bound_name": "1",
                     "must": "below"})
    return PDFeedforwardDesign(plant=plant, Kp=Kp, Kv=Kv, bounds=bounds, v_sup=float(v_sup), a_sup=float(a_sup),
                               k_h=float(k_h), kv_min=float(kv_min), eps=eps, margin=margin,
                               rate_hz=float(rate_hz), gains_from=gains_from, rho_sampled=rho,
                               rho_sampled_time=rho_t, box_lo=np.asarray(box_lo, float),
                               box_hi=np.asarray(box_hi, float), scale=S, gain_shape=opt["gain_shape"])


def scaled_sup_norms(reference, rate_hz: float, S) -> tuple:
    """sup_k ||S^-1 v_d(k)|| and sup_k ||S^-1 a_d(k)|| at the loop rate: the sup norms of the reference in the
    coordinates q = S q~ of the bounds (module docstring, "Coordinates")."""
    from synth.references.joint_trajectory import loop_times

    _, V, A = reference.samples(loop_times(reference.duration, rate_hz))
    W = np.linalg.inv(np.asarray(S, float))
    return (float(np.linalg.norm(np.asarray(V) @ W.T, axis=1).max()),
            float(np.linalg.norm(np.asarray(A) @ W.T, axis=1).max()))


def law(design: PDFeedforwardDesign) -> Law:
    """The seed-002 law as a fixed-rate step; x = [q, v], r = [q_d, v_d, a_d], no internal state.

    Certificate (``Law.certificate``): the region where Kelly's bounds hold
    (q and q_d in the joint box, ||v_d|| and ||a_d|| within the design's sup
    norms), as the smallest normalised slack (:func:`_bounds_margin`). What
    else the proof needs of a run: ``Law.premises`` (:func:`premises`).
    """
    plant = design.plant
    n = plant.nq
    x = ca.SX.sym("x", 2 * n)
    r = ca.SX.sym("r", 3 * n)
    z = ca.SX.sym("z", 0)
    q, v = x[:n], x[n:]
    qd, vd, ad = r[:n], r[n:2 * n], r[2 * n:]
    # M(q_d) a_d + C(q_d, v_d) v_d + g(q_d) == RNEA(q_d, v_d, a_d): one O(n) pass
    tau = ca.mtimes(ca.DM(design.Kp), qd - q) + ca.mtimes(ca.DM(design.Kv), vd - v) \
        + plant.inverse_dynamics(qd, vd, ad)
    step = make_step("pd_feedforward", x, r, z, tau, z)

    dyn = PinocchioDynamics(plant)
    Kp, Kv = design.Kp.copy(), design.Kv.copy()

    def numpy_step(x, r, z):
        x, r = np.asarray(x, float), np.asarray(r, float)
        q, v = x[:n], x[n:]
        qd, vd, ad = r[:n], r[n:2 * n], r[2 * n:]
        tau = Kp @ (qd - q) + Kv @ (vd - v) + dyn.M(qd) @ ad + dyn.C(qd, vd) @ vd + dyn.g(qd)
        return tau, np.zeros(0)

    names = plant.joint_names
    return Law(
        name="pd_feedforward", step=step, numpy_step=numpy_step, z0=np.zeros(0),
        u_min=-plant.tau_max, u_max=plant.tau_max, period=1.0 / design.rate_hz,
        **robot_signal_names(names),
        source=SOURCE, certificate=make_certificate("pd_feedforward", x, r, z, _bounds_margin(design, q, qd, vd, ad, ca)),
        numpy_certificate=_numpy_certificate(design),
        certificate_what="Kelly's bounds region: min of the normalised slacks of q and q_d in the joint box, "
                         "||v_d|| <= sup ||v_d||, ||a_d|| <= sup ||a_d|| of the design (k_h holds there)",
        premises=premises(design, x, r, z, tau))


def premises(design: PDFeedforwardDesign, x, r, z, tau_law) -> tuple:
    """What the seed-002 proof needs (module docstring, 1.-2.) as :class:`synth.premises.Premise` values.

    The proof's closed loop is the robot of the model driven by the law's
    torque at every instant, with no disturbance: along a run, the torque
    the model needs for the plant's true acceleration, ``M(q) a + C(q, v) v
    + g(q)``, must be the law's ``tau(x, r)``. A zero-order hold, a model
    error, a disturbance, saturation or an estimated state all break it.
    """
    from synth.premises import EXACT_TORQUE_REL, Premise, run_figure

    plant = design.plant
    n = plant.nq
    tau, a = ca.SX.sym("tau", n), ca.SX.sym("a", n)
    need = plant.inverse_dynamics(x[:n], x[n:], a)
    figure = ca.norm_2(need - tau_law) / (1.0 + ca.norm_2(tau_law))
    S = np.asarray(design.scale, float) if design.scale is not None else np.eye(n)
    kp_min = float(np.linalg.eigvalsh(S @ design.Kp @ S).min())
    return (
        Premise("uniqueness", "equilibrium uniqueness (seed 002 Sec. III-A)",
                "k_h = k_M sup|a_d| + k_C2 sup|v_d|^2 + k_g below lambda_min(Kp) (in the bounds' coordinates)",
                "design", bound=kp_min, value=design.k_h, held=kp_min > design.k_h, unit="N m/rad"),
        Premise("lyapunov_kv", "local exponential stability (seed 002 Sec. III-B, as derived)",
                "the quadratic form of dV/dt negative: 4 eps s (kv - k_C1 v_M - eps m_max) - b^2 > 0",
                "design", bound=0.0, value=-design.margin, held=design.margin > 0.0, unit="(minus the margin)"),
        Premise("bounds_region", "Kelly's bounds region", "q and q_d in the box the constants are certified over, "
                "||v_d||, ||a_d|| within the design's sup norms (the law's certificate margin >= 0)", "certificate",
                then="the run's tracking was shown by simulation"),
        Premise("closed_loop", "the proof's closed loop",
                "the torque the model needs for the plant's acceleration, M(q) a + C(q, v) v + g(q), is the law's "
                "tau(x(t), r(t)) at every instant: exact model, continuous-time law, exact state, no disturbance",
                "run", bound=EXACT_TORQUE_REL, unit="(of 1 + |tau_law|)",
                figure=run_figure("pd_feedforward_loop", x, r, z, tau, a, figure),
                why="the figure is |M a + C v + g - tau_law| / (1 + |tau_law|); a zero-order hold alone breaks it "
                    "at the end of every period",
                then="convergence of the sampled, estimated, disturbed loop was shown by simulation (the sampled-"
                     "data check of the design linearises it)"),
        Premise("local_basin", "the basin of local exponential stability", "(e, de) starts and stays where the "
                "cubic term of dV/dt is dominated", "unchecked",
                why="the proof is local with no computable radius (module docstring, 2.)"),
    )


def _certified_box(design: PDFeedforwardDesign) -> tuple:
    """The box of q the design's constants hold on (option ``box_margin``); a continuous joint's whole turn is
    left unbounded (the model is periodic in it), as are the joints of a design without a box."""
    plant = design.plant
    lo = np.asarray(plant.q_min if design.box_lo is None else design.box_lo, float).copy()
    hi = np.asarray(plant.q_max if design.box_hi is None else design.box_hi, float).copy()
    turn = np.asarray(plant.continuous, dtype=bool) if len(plant.continuous) else np.zeros(plant.nq, bool)
    whole_turn = turn & (hi - lo >= 2 * np.pi * (1 - 1e-12))
    lo[whole_turn], hi[whole_turn] = -np.inf, np.inf
    return lo, hi


def _bounds_margin(design: PDFeedforwardDesign, q, qd, vd, ad, m):
    """Margin of the region where the design's constants hold, in the array module ``m`` (casadi or numpy).

    Kelly's certificate (module docstring, 1.-2.) is stated with k_M, k_C1,
    k_C2, k_g certified over the joint box (``synth.solvers.model_bounds``)
    and k_h built from the sup norms of v_d and a_d over the reference: the
    proof covers a sample only while q and q_d are in the box and
    ||v_d||, ||a_d|| within those sup norms. The margin is the smallest of
    the normalised slacks ``1 - |2 q_i - (lo_i + hi_i)| / (hi_i - lo_i)``
    (q and q_d, joints with a finite range), ``1 - ||v_d|| / sup||v_d||``
    and ``1 - ||a_d|| / sup||a_d||`` (v_d and a_d in the coordinates of the
    bounds, ``S^-1 v_d``): 1 at the centre, 0 on the boundary.
    A zero sup norm (a constant reference) gives ``-||v_d||`` (inside only
    at 0). It does not cover the local part of the proof (the cubic term of
    dV/dt is dominated only near e = de = 0, with no computable radius):
    inside this margin the constants hold, which is what the gains were
    checked against, not that (e, de) is in the basin.
    """
    plant = design.plant
    lo, hi = _certified_box(design)
    slacks = []
    for i in range(plant.nq):
        if not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and hi[i] > lo[i]):
            continue  # an unbounded joint (or a box of zero width, which no margin can measure): the constants are certified over one turn of a periodic model
        c, w = lo[i] + hi[i], hi[i] - lo[i]
        slacks += [1.0 - m.fabs(2.0 * q[i] - c) / w, 1.0 - m.fabs(2.0 * qd[i] - c) / w]
    W = design.to_bound_coordinates()
    for vec, sup in ((vd, design.v_sup), (ad, design.a_sup)):
        vec = ca.mtimes(ca.DM(W), vec) if m is ca else W @ vec  # S^-1 v_d: the coordinates of the bounds
        norm = m.sqrt(m.dot(vec, vec))
        slacks.append(1.0 - norm / sup if sup > 0.0 else -norm)
    out = slacks[0]
    for s in slacks[1:]:
        out = m.fmin(out, s)
    return out


def _numpy_certificate(design: PDFeedforwardDesign):
    """The region margin of :func:`_bounds_margin`, written apart in numpy (box distances, norms)."""
    plant = design.plant
    n = plant.nq
    lo, hi = _certified_box(design)
    bounded = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    half = (hi - lo)[bounded] / 2.0
    W = design.to_bound_coordinates()

    def norm_slack(vec, sup):
        norm = float(np.linalg.norm(W @ vec))
        return 1.0 - norm / sup if sup > 0.0 else -norm

    def margin(x, r, z):
        x, r = np.asarray(x, float), np.asarray(r, float)
        box = [np.minimum(p[bounded] - lo[bounded], hi[bounded] - p[bounded]) / half for p in (x[:n], r[:n])]
        return float(min(np.min(np.concatenate(box), initial=np.inf),
                         norm_slack(r[n:2 * n], design.v_sup), norm_slack(r[2 * n:], design.a_sup)))

    return margin
