r"""Global nonlinear H-infinity regulator with gravity compensation (seed 000's cited comparison law).

Seed 000 (000_25ec0fb1e5f90452.txt, Section 6) compares its Block Control
law with the continuous-time controller of Chavez-Guzman, Aguilar-Bustos &
Merida-Rubio, "Analysis and synthesis of global nonlinear H-infinity
controller for robot manipulators", Math. Probl. Eng. 2015, 410873. Its
equations are not in seed 000 and we do not have its text; its abstract
says: a *global* nonlinear H-infinity *regulator* with gravity compensation
(or precompensation), certified by a *strict* Lyapunov function, tested on
a 3-DOF arm. This module implements a law of exactly that form, with its
certificate derived here (ours, not copied):

Law (PD plus gravity compensation, a regulator: only q_d of r is used)::

    tau = g(q) - Kp e - Kv v,     e = q - q_d,   Kp, Kv diagonal > 0.

Plant ``M(q) dv + C(q, v) v + g(q) = tau + w``; closed loop for a constant
q_d::

    M dv = -C v - Kp e - Kv v + w.

Storage function (strict: a bounded cross term, so it holds globally)::

    V = 1/2 v' M v + 1/2 e' Kp e + eps phi' M v,   phi(e) = e / (1 + |e|).

``phi`` is C^1 with ``|phi| <= min(|e|, 1)`` and Jacobian
``J = I/(1+|e|) - e e'/(|e| (1+|e|)^2)``, symmetric with eigenvalues
``1/(1+|e|)`` and ``1/(1+|e|)^2``, so ``|J| <= 1``.

*V is positive definite and radially unbounded* when
``eps^2 m_max^2 < kp m_min`` (``kp = lambda_min(Kp)``, ``m_min, m_max``
the eigenvalue range of M): ``|eps phi' M v| <= eps m_max |e| |v|``, so
V >= the quadratic form ``P_V = [[kp/2, -eps m_max/2], [-eps m_max/2,
m_min/2]]`` in ``(|e|, |v|)``.

*Derivative.* With ``dM/dt = C + C'`` (skew-symmetry of dM/dt - 2C)::

    d/dt (1/2 v'Mv + 1/2 e'Kp e) = -v'Kv v + v'w,
    d/dt (eps phi'Mv) = eps [v'J M v + phi'C'v - phi'Kp e - phi'Kv v + phi'w].

Bounds, with ``psi^2 = |e|^2 / (1 + |e|)`` (so ``|phi| <= psi``),
``kv = lambda_min(Kv)``, ``kv_max = lambda_max(Kv)`` and Kelly's constant
``|C(q, x) y| <= k_C1 |x| |y|`` (:mod:`synth.solvers.model_bounds`):
``v'JMv <= m_max |v|^2``; ``|phi'C'v| <= k_C1 |phi| |v|^2 <= k_C1 |v|^2``
(``|phi| < 1``: this is where the bounded cross term makes the result
global); ``phi'Kp e >= kp psi^2``; ``|phi'Kv v| <= kv_max psi |v|``.

*HJI inequality.* Penalise ``z = [rho v; rho phi]``. For any w,
``(v + eps phi)'w - gamma^2 |w|^2 / 2 <= |v + eps phi|^2 / (2 gamma^2)``
and ``|v + eps phi|^2 <= |v|^2 + 2 eps psi |v| + eps^2 psi^2``, hence::

    dV/dt + |z|^2/2 - gamma^2 |w|^2/2 <= -[psi, |v|] Q [psi, |v|]',

    Q11 = eps kp - eps^2 / (2 gamma^2) - rho^2 / 2,
    Q22 = kv - eps (m_max + k_C1) - 1 / (2 gamma^2) - rho^2 / 2,
    Q12 = -eps (kv_max + 1 / gamma^2) / 2.

With ``Q > 0`` (and P_V > 0): for w = 0, ``dV/dt <= -lambda_min(Q)
(|e|^2/(1+|e|) + |v|^2)`` is negative definite, so the origin is globally
asymptotically stable with the strict Lyapunov function V; for any w, the
dissipation inequality gives an L2 gain from the disturbance torque w to z
of at most gamma (V(0) = 0). For small eps, Q > 0 exactly when
``kv > kappa = 1/(2 gamma^2) + rho^2/2`` and ``eps kp > rho^2/2``: the
H-infinity level enters the gains through this damping floor, so we take
``Kv = 2 zeta w m_j + kappa`` (per joint) and ``Kp = w^2 m_j``, with
``m_j = 1 / max_q (M(q)^-1)_jj`` the inertia joint j sees in its lightest
configuration of the joint box (with the other joints free), and ``w`` the
option ``bandwidth`` (ours).

What design() checks numerically (a failure raises DesignError; m_min,
m_max, k_C1 are the certified bounds of :func:`synth.solvers.model_bounds.model_bounds`):

1. eps: searched on a grid in ``(0, sqrt(kp m_min) / m_max)`` for the
   largest ``lambda_min(Q)``; ``Q > 0`` and ``P_V > 0`` re-checked by
   eigenvalues.
2. The HJI inequality itself, without the bounding steps: at seeded random
   states (q, q_d in the joint box, v in the velocity box) the exact
   ``dV/dt + |z|^2/2 + max_w [(v + eps phi)'w - gamma^2|w|^2/2]`` from the
   model's M(q), C(q, v) is at most ``-lambda_min(Q) (psi^2 + |v|^2)``.
3. Sampled-data check (ours; the law is continuous-time, run at rate_hz
   with a zero-order hold): at configurations over the joint box, the
   spectral radius of the sampled linearisation
   ``Phi = [[I - T^2/2 W Kp, T I - T^2/2 W Kv], [-T W Kp, I - T W Kv]]``,
   ``W = M(q)^-1``, is below 1.

The constants m_min, m_max, k_C1 hold over the joint box, so the
certificate holds while q stays in it (the experiments check the joint
range at every sample).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from plants.model import configuration_box
from plants.reference import PinocchioDynamics

from synth.errors import DesignError
from synth.law import Law, make_certificate, make_step, robot_signal_names
from synth.options import RATE_HZ, Option, Schema
from synth.solvers.model_bounds import model_bounds

SOURCE = ("global nonlinear H-infinity regulator with gravity compensation, tau = g(q) - Kp e - Kv v, of the form "
          "of Chavez-Guzman et al. 2015 (Math. Probl. Eng. 410873), the comparison law of seed 000 Section 6; "
          "strict Lyapunov certificate and gains ours (synth/laws/hinf_pd_gravity.py)")

#: every default is OUR choice (seed 000 prints no gains for the comparison law)
OPTIONS = Schema(
    "law family 'hinf_pd_gravity'",
    Option("gamma", None, "-", "L2-gain bound from the disturbance torque to z = [rho v; rho phi(e)]. Unset: 3.2 "
           "(the level of seed 000 Sec. 5's discrete design) when its share 1/(2 gamma^2) of the damping floor "
           "kappa fits 3/4 of the robot's budget kappa_cap = m_light w_est / 2, else the gamma that fills it, "
           "sqrt(2 / (3 kappa_cap)) (default_weights)", low=0.0, low_open=True),
    Option("rho", None, "N m s/rad", "weight of v and phi(e) in the penalised output z. Unset: min(0.1, "
           "sqrt(kappa_cap / 2), sqrt(eps_w kp_min)) (default_weights: rho^2/2 at most a quarter of kappa_cap, and "
           "small enough that the HJI matrix has an eps window; 0.1 ours)", low=0.0, low_open=True),
    Option("bandwidth", None, "rad/s", "w: Kp = w^2 m_j, Kv = 2 zeta w m_j + kappa per joint. Unset: min(80, "
           "w_est / (2 zeta)) with w_est = 2 pi rate_hz / 20, the corner of the default board's velocity filter "
           "(verify.board): each joint's velocity pole 2 zeta w stays at it (80 ours: on arm3 at 100 Hz about the "
           "largest the sampled-data check admits at zeta = 0.5)", low=0.0, low_open=True),
    Option("damping", 0.5, "-", "zeta of Kv = 2 zeta w m_j + kappa (ours: at 100 Hz more damping of the "
           "lightest configuration fails the sampled-data check)", low=0.0, low_open=True),
    Option("samples", 2000, "-", "seeded random states of the numerical check of the HJI inequality (ours)",
           kind="int", low=1, high=10 ** 6),
)

#: eps candidates of the certificate search, log-spaced up to the P_V bound (ours: the
#: lambda_min(Q) curve is smooth and unimodal in eps, 400 points find its top to < 1 %)
EPS_GRID = 400
#: the sampled HJI check admits this much round-off, relative to the size of the
#: terms it sums (ours: every term is O(gains |x|^2), evaluated in double)
HJI_ROUNDOFF_REL = 1e-9
#: configurations per joint of the sampled-data check (n <= 3: a full grid; beyond: random); ours
SAMPLED_GRID = 9
#: random configurations of the sampled-data check beyond 3 joints (ours)
SAMPLED_RANDOM = 500


@dataclass(frozen=True, eq=False)
class HinfPdGravityDesign:
    """Gains and strict Lyapunov certificate of the gravity-compensated H-infinity regulator.

    Attributes
    ----------
    plant : plants.RigidBodyPlant
    rate_hz, gamma, rho, bandwidth, damping : float
    kp, kv : numpy.ndarray (n,)
        Diagonals of Kp (N m/rad) and Kv (N m s/rad).
    kappa : float
        1/(2 gamma^2) + rho^2/2, the damping floor of the H-infinity condition.
    bounds : dict
        m_min, m_max, k_C1 (and the other constants) of the joint box.
    eps : float
        Cross-term weight of the storage function.
    q_min_eig, pv_min_eig : float
        lambda_min(Q) and lambda_min(P_V) (both > 0).
    hji_worst : float
        Largest sampled ``H + lambda_min(Q)(psi^2 + |v|^2)`` (<= 0 up to round-off).
    hji_samples : int
    rho_sampled : float
        Largest spectral radius of the sampled linearisation over the configurations.
    """

    plant: object
    rate_hz: float
    gamma: float
    rho: float
    bandwidth: float
    damping: float
    kp: np.ndarray
    kv: np.ndarray
    kappa: float
    bounds: dict
    eps: float
    q_min_eig: float
    pv_min_eig: float
    hji_worst: float
    hji_samples: int
    rho_sampled: float

    def summary(self) -> dict:
        return {"rate_hz": self.rate_hz, "gamma": self.gamma, "rho": self.rho, "bandwidth": self.bandwidth,
                "damping": self.damping, "kp": self.kp.tolist(), "kv": self.kv.tolist(), "kappa": self.kappa,
                "bounds": dict(self.bounds), "eps": self.eps, "lambda_min_Q": self.q_min_eig,
                "lambda_min_P_V": self.pv_min_eig, "hji_sampled_worst": self.hji_worst,
                "hji_samples": self.hji_samples, "rho_sampled": self.rho_sampled}

    def report_lines(self) -> list[str]:
        b = self.bounds
        return [
            f"Comparison law: {SOURCE}.",
            "",
            "τ = g(q) − Kp (q − q_d) − Kv q̇ (a regulator: v_d, a_d of the command are not used), certified by the "
            "strict Lyapunov function V = ½ q̇ᵀMq̇ + ½ eᵀKp e + ε φᵀMq̇, φ = e/(1+‖e‖) (derivation in the module).",
            "",
            f"γ = {self.gamma:g}, ρ = {self.rho:g}, κ = 1/(2γ²) + ρ²/2 = {self.kappa:.4g}; bandwidth "
            f"{self.bandwidth:g} rad/s, ζ = {self.damping:g} (ours): Kp = diag({_vec(self.kp)}) N m/rad, "
            f"Kv = diag({_vec(self.kv)}) N m s/rad.",
            "",
            f"Certificate: m_min = {b['m_min']:.4g}, m_max = {b['m_max']:.4g} kg m², k_C1 = {b['k_C1']:.4g} over the "
            f"joint box; ε = {self.eps:.4g}, λmin(Q) = {self.q_min_eig:.4g} > 0, λmin(P_V) = {self.pv_min_eig:.4g} "
            f"> 0; sampled HJI check at {self.hji_samples} states: worst H + λmin(Q)(ψ² + ‖q̇‖²) = "
            f"{self.hji_worst:.3g} ≤ 0. Sampled at {self.rate_hz:g} Hz (zero-order hold): largest spectral radius "
            f"of the sampled linearisation {self.rho_sampled:.4f} < 1.",
        ]


def _vec(a) -> str:
    return ", ".join(f"{x:.4g}" for x in np.asarray(a).ravel())


def certificate_matrices(eps, *, kp, kv, kv_max, gamma, rho, m_min, m_max, k_c1):
    """Q (HJI, in (psi, |v|)) and P_V (positivity of V, in (|e|, |v|)) of the module docstring."""
    g2 = gamma ** 2
    q11 = eps * kp - eps ** 2 / (2 * g2) - rho ** 2 / 2
    q22 = kv - eps * (m_max + k_c1) - 1 / (2 * g2) - rho ** 2 / 2
    q12 = -eps * (kv_max + 1 / g2) / 2
    Q = np.array([[q11, q12], [q12, q22]])
    PV = np.array([[kp / 2, -eps * m_max / 2], [-eps * m_max / 2, m_min / 2]])
    return Q, PV


def search_eps(**consts) -> tuple:
    """eps maximising lambda_min(Q) with P_V > 0: ``(eps, lambda_min(Q), lambda_min(P_V))`` (eps nan if none)."""
    eps_max = np.sqrt(consts["kp"] * consts["m_min"]) / consts["m_max"]
    best = (np.nan, -np.inf, np.nan)
    for eps in np.geomspace(eps_max * 1e-8, eps_max * (1 - 1e-6), EPS_GRID):
        Q, PV = certificate_matrices(eps, **consts)
        qm, pm = np.linalg.eigvalsh(Q)[0], np.linalg.eigvalsh(PV)[0]
        if pm > 0 and qm > best[1]:
            best = (float(eps), float(qm), float(pm))
    return best


def hji_residuals(plant, kp, kv, eps, gamma, rho, q_min_eig, *, samples, seed=0):
    """``H + lambda_min(Q)(psi^2 + |v|^2)`` at seeded random states, and the size of the terms (module, check 2).

    H is evaluated exactly from the model's M(q), C(q, v) (CasADi functions of
    the plant), without the bounding steps of the derivation.
    """
    n = plant.nq
    rng = np.random.default_rng(seed)
    lo, hi = configuration_box(plant)  # one turn of a continuous joint: the model is periodic in it
    vmax = np.asarray(plant.v_max, float)
    Q = rng.uniform(lo, hi, (samples, n))
    Qd = rng.uniform(lo, hi, (samples, n))
    V = rng.uniform(-vmax, vmax, (samples, n))
    V[: samples // 10] *= 1e-3  # near the origin in v too, where the strictness is tight
    Qd[: samples // 20] = Q[: samples // 20] + 1e-3 * rng.standard_normal((samples // 20, n))
    fM = plant.mass_matrix.map(samples)
    fC = plant.coriolis_matrix.map(samples)
    Ms = np.array(fM(Q.T)).reshape(n, samples, n).transpose(1, 0, 2)
    Cs = np.array(fC(Q.T, V.T)).reshape(n, samples, n).transpose(1, 0, 2)
    out, scale = np.empty(samples), np.empty(samples)
    for k in range(samples):
        M, C, v = Ms[k], Cs[k], V[k]
        e = Q[k] - Qd[k]
        ne = np.linalg.norm(e)
        phi = e / (1 + ne)
        J = np.eye(n) / (1 + ne) - (np.outer(e, e) / (ne * (1 + ne) ** 2) if ne > 0 else 0.0)
        terms = np.array([-v @ (kv * v), eps * v @ J @ M @ v, eps * phi @ C.T @ v, -eps * phi @ (kp * e),
                          -eps * phi @ (kv * v), np.sum((v + eps * phi) ** 2) / (2 * gamma ** 2),
                          rho ** 2 / 2 * (v @ v + phi @ phi)])
        psi2 = ne ** 2 / (1 + ne)
        out[k] = terms.sum() + q_min_eig * (psi2 + v @ v)
        scale[k] = np.abs(terms).sum() + q_min_eig * (psi2 + v @ v)
    return out, scale


def _configurations(plant, seed=0) -> np.ndarray:
    n = plant.nq
    lo, hi = configuration_box(plant)  # one turn of a continuous joint: the model is periodic in it
    if n <= 3:
        axes = [np.linspace(lo[i], hi[i], SAMPLED_GRID) for i in range(n)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
    return np.random.default_rng(seed).uniform(lo, hi, (SAMPLED_RANDOM, n))


def sampled_radius(Ms, kp, kv, period) -> float:
    """Largest spectral radius of the ZOH-sampled PD loop linearised at each M (module, check 3)."""
    n = len(kp)
    T, I = period, np.eye(n)
    worst = 0.0
    for M in Ms:
        W = np.linalg.inv(M)
        Phi = np.block([[I - T ** 2 / 2 * W * kp, T * I - T ** 2 / 2 * W * kv], [-T * W * kp, I - T * W * kv]])
        worst = max(worst, float(np.abs(np.linalg.eigvals(Phi)).max()))
    return worst


#: caps of the defaults (ours; module docstring): the seed-level gamma, the output weight, the bandwidth (rad/s)
GAMMA_SEED, RHO_CAP, BANDWIDTH_CAP = 3.2, 0.1, 80.0
#: the default board's velocity filter corner is rate_hz / this (verify.board.table.DEFAULT_CUTOFF_DIVISOR, restated:
#: synth does not import verify)
ESTIMATOR_CUTOFF_DIVISOR = 20.0


def estimator_corner(rate_hz: float) -> float:
    """w_est (rad/s): the corner of the default board's first-order velocity filter at this loop rate."""
    return 2.0 * np.pi * rate_hz / ESTIMATOR_CUTOFF_DIVISOR


def default_bandwidth(rate_hz: float, zeta: float) -> float:
    """``min(BANDWIDTH_CAP, w_est / (2 zeta))`` (rad/s): Kv / m_j - kappa / m_j = 2 zeta w, each joint's velocity
    pole without the damping floor, at the board's velocity filter corner, where its lag is 45 degrees."""
    return float(min(BANDWIDTH_CAP, estimator_corner(rate_hz) / (2.0 * zeta)))


def default_weights(m_j, kv_pd, kp, *, rate_hz: float, m_max: float, k_c1: float, gamma=None, rho=None) -> tuple:
    """``(gamma, rho, kappa_cap, eps_w)``: the H-infinity level and output weight that fit the robot.

    The damping floor ``kappa = 1/(2 gamma^2) + rho^2/2`` is added to every
    joint's Kv whatever its inertia: on the lightest joint (``m_light =
    min m_j``) it is the pole ``kappa / m_light``. Its budget is ``kappa_cap =
    m_light w_est / 2``, half the board's velocity filter corner. Unset,
    ``gamma`` is GAMMA_SEED when ``1/(2 GAMMA_SEED^2) <= 3/4 kappa_cap``,
    else ``sqrt(2 / (3 kappa_cap))``; ``rho`` is the smallest of RHO_CAP,
    ``sqrt(kappa_cap / 2)`` (rho^2/2 at most a quarter of the budget) and
    ``sqrt(eps_w kp_min)``, where ``eps_w = min(kv_pd_min / 2, ...) /
    (m_max + k_C1)`` is an eps that leaves half of the PD damping in Q22
    (module docstring): there Q11 = eps kp - eps^2/(2 gamma^2) - rho^2/2 is
    positive too, so the HJI matrix has an eps window.

    Parameters
    ----------
    m_j : array_like
        Inertia each joint sees in its lightest configuration (kg m^2 or kg).
    kv_pd, kp : array_like
        ``2 zeta w m_j`` (N m s/rad) and ``w^2 m_j`` (N m/rad).
    rate_hz : float
    m_max, k_c1 : float
        Certified largest eigenvalue of M and Kelly's k_C1 over the joint box.
    gamma, rho : float or None
        Given values are kept.
    """
    kappa_cap = 0.5 * float(np.min(m_j)) * estimator_corner(rate_hz)
    if gamma is None:
        gamma = GAMMA_SEED if 1.0 / (2.0 * GAMMA_SEED ** 2) <= 0.75 * kappa_cap else float(np.sqrt(2.0 / (3.0 * kappa_cap)))
    eps_w = 0.5 * float(np.min(kv_pd)) / (m_max + k_c1)
    if rho is None:
        rho = float(min(RHO_CAP, np.sqrt(0.5 * kappa_cap), np.sqrt(eps_w * float(np.min(kp)))))
    return float(gamma), float(rho), kappa_cap, eps_w


def design(plant, *, rate_hz: float, **options) -> HinfPdGravityDesign:
    """Gains and strict Lyapunov certificate of the gravity-compensated H-infinity regulator.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    rate_hz : float
        Loop rate of the sampled emulation (Hz).
    **options
        gamma, rho, bandwidth, damping, samples: see :data:`OPTIONS`.

    Raises
    ------
    synth.options.OptionError
        Unknown option or a value out of range.
    DesignError
        No eps makes Q and P_V positive definite (raise the bandwidth or the
        damping, or raise gamma), the sampled HJI check fails, or the sampled
        loop is unstable at rate_hz (lower the bandwidth or raise rate_hz).
    """
    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    w, zeta = opt["bandwidth"], opt["damping"]
    if w is None:  # derived from the rate and the board's estimator (default_bandwidth)
        w = default_bandwidth(rate_hz, zeta)
    configs = _configurations(plant)
    fM = plant.mass_matrix.map(len(configs))
    n = plant.nq
    Ms = np.array(fM(configs.T)).reshape(n, len(configs), n).transpose(1, 0, 2)
    # the inertia each joint sees with the others free, in its lightest configuration (module docstring)
    m_j = 1.0 / np.max(np.diagonal(np.linalg.inv(Ms), axis1=1, axis2=2), axis=0)
    kp = w ** 2 * m_j
    mb = model_bounds(plant)
    # gamma and rho unset: derived from the lightest joint, the rate and the model constants (default_weights)
    gamma, rho, kappa_cap, _ = default_weights(m_j, 2 * zeta * w * m_j, kp, rate_hz=rate_hz, m_max=mb.m_max,
                                               k_c1=mb.k_C1, gamma=opt["gamma"], rho=opt["rho"])
    kappa = 1 / (2 * gamma ** 2) + rho ** 2 / 2
    kv = 2 * zeta * w * m_j + kappa
    # the sampled-data check (check 3)
    rho_s = sampled_radius(Ms, kp, kv, 1.0 / rate_hz)
    if rho_s >= 1.0:
        j = int(np.argmin(m_j))
        raise DesignError(f"hinf_pd_gravity: the loop sampled at {rate_hz:g} Hz is unstable at some configuration "
                          f"of the joint box (spectral radius {rho_s:.4f} >= 1). The limit: joint "
                          f"'{plant.joint_names[j]}' sees m_j = {m_j[j]:.3g} in its lightest configuration, so the "
                          f"damping floor kappa = 1/(2 gamma^2) + rho^2/2 = {kappa:.3g} N m s/rad is the pole "
                          f"{kappa / m_j[j]:.4g} rad/s there (the budget kappa_cap = m_j w_est / 2 = {kappa_cap:.3g}) and "
                          f"2 zeta w = {2 * zeta * w:.4g} rad/s against the rate's {2 * rate_hz:g} 1/s: lower bandwidth "
                          f"(now {w:.4g} rad/s), raise gamma (now {gamma:.4g}) or lower rho (now {rho:.3g}), or raise "
                          "rate_hz")
    consts = dict(kp=float(kp.min()), kv=float(kv.min()), kv_max=float(kv.max()), gamma=gamma, rho=rho,
                  m_min=mb.m_min, m_max=mb.m_max, k_c1=mb.k_C1)
    eps, qm, pm = search_eps(**consts)
    if not qm > 0:
        raise DesignError(
            f"hinf_pd_gravity: no eps in (0, sqrt(kp m_min)/m_max) makes the HJI matrix Q positive definite "
            f"(best lambda_min(Q) = {qm:.3g}; kp = {consts['kp']:.4g}, kv = {consts['kv']:.4g}, kappa = {kappa:.4g}, "
            f"m_max + k_C1 = {mb.m_max + mb.k_C1:.4g}): raise bandwidth or damping, or raise gamma / lower rho")
    res, scale = hji_residuals(plant, kp, kv, eps, gamma, rho, qm, samples=opt["samples"])
    k = int(np.argmax(res - HJI_ROUNDOFF_REL * scale))
    if res[k] > HJI_ROUNDOFF_REL * scale[k]:
        raise DesignError(f"hinf_pd_gravity: the sampled HJI check fails at state {k}: H + lambda_min(Q)(psi^2 + "
                          f"|v|^2) = {res[k]:.3g} > 0 (the model constants do not bound this plant; a bug to report)")
    return HinfPdGravityDesign(plant=plant, rate_hz=rate_hz, gamma=gamma, rho=rho, bandwidth=w, damping=zeta,
                               kp=kp, kv=kv, kappa=kappa, bounds=mb.summary(), eps=eps, q_min_eig=qm,
                               pv_min_eig=pm, hji_worst=float(res.max()), hji_samples=int(len(res)),
                               rho_sampled=rho_s)


def law(design: HinfPdGravityDesign) -> Law:
    """The regulator as a fixed-rate step; x = [q, v], r = [q_d, v_d, a_d] (q_d used), no internal state.

    Certificate (``Law.certificate``): the region where the strict Lyapunov
    function's decrease is proved, i.e. q inside the joint box over which
    m_min, m_max and k_C1 are certified (module docstring); inside it the HJI
    inequality holds for every v and w, so the box is the whole region (a
    level of V is not needed). The margin is the smallest normalised slack
    ``1 - |2 q_i - (q_min,i + q_max,i)| / (q_max,i - q_min,i)`` (joints with a
    finite range; none: no certificate). It does not cover the proof's other
    assumption, a constant q_d (a regulator), which no sample of r can show;
    ``Law.premises`` (:func:`premises`) lists it with the others, checked
    along the runs by verify.
    """
    plant = design.plant
    n = plant.nq
    kp, kv = np.array(design.kp), np.array(design.kv)
    x = ca.SX.sym("x", 2 * n)
    r = ca.SX.sym("r", 3 * n)
    z = ca.SX.sym("z", 0)
    q, v = x[:n], x[n:]
    e = q - r[:n]
    tau = plant.gravity_torque(q) - ca.DM(kp) * e - ca.DM(kv) * v
    step = make_step("hinf_pd_gravity", x, r, z, tau, z)

    dyn = PinocchioDynamics(plant)

    def numpy_step(x, r, z):
        x, r = np.asarray(x, float), np.asarray(r, float)
        q, v = x[:n], x[n:]
        return dyn.g(q) - kp * (q - r[:n]) - kv * v, np.zeros(0)

    lo, hi = np.asarray(plant.q_min, float), np.asarray(plant.q_max, float)
    bounded = np.flatnonzero(np.isfinite(lo) & np.isfinite(hi))
    cert = {}
    if bounded.size:
        # the certificate's region (module docstring, last paragraph): q in the joint box over which m_min,
        # m_max and k_C1 are certified; V's decrease holds for every v and w there (global in v: |phi| < 1)
        slacks = [1.0 - ca.fabs(2.0 * q[i] - (lo[i] + hi[i])) / (hi[i] - lo[i]) for i in bounded]
        margin = slacks[0]
        for s_i in slacks[1:]:
            margin = ca.fmin(margin, s_i)
        half, centre = (hi - lo)[bounded] / 2.0, (hi + lo)[bounded] / 2.0

        def numpy_certificate(x, r, z):
            qv = np.asarray(x, float)[bounded]
            return float(np.min((half - np.abs(qv - centre)) / half))

        cert = dict(certificate=make_certificate("hinf_pd_gravity", x, r, z, margin),
                    numpy_certificate=numpy_certificate,
                    certificate_what="joint box of the certified constants m_min, m_max, k_C1: min over joints of "
                                     "1 - |2 q - (q_min + q_max)| / (q_max - q_min); the strict Lyapunov "
                                     "decrease (HJI) holds for every v, w while it is >= 0")
    return Law(name="hinf_pd_gravity", step=step, numpy_step=numpy_step, z0=np.zeros(0),
               u_min=-plant.tau_max, u_max=plant.tau_max, period=1.0 / design.rate_hz,
               **robot_signal_names(plant.joint_names), source=SOURCE, **cert,
               premises=premises(design, x, r, z, tau, has_box=bool(cert)))


def premises(design: HinfPdGravityDesign, x, r, z, tau_law, *, has_box: bool) -> tuple:
    """What the strict-Lyapunov / HJI argument of the module docstring needs, as :class:`synth.premises.Premise`.

    The dissipation inequality holds for any torque w that enters the model's closed loop; the claim that
    w is the experiment's disturbance needs the rest of the loop to be the proof's: Q > 0 and P_V > 0
    (design), q in the joint box its constants hold on (the certificate), a constant q_d (a regulator), the
    torque unclipped and applied at every instant (a continuous-time law: a hold or a clip adds a
    state-dependent torque to w), and a plant whose M and C those constants bound (the model's own).
    """
    from synth.premises import Premise, continuous_law, run_figure, unclipped

    n = design.plant.nq
    tau, a = ca.SX.sym("tau", n), ca.SX.sym("a", n)
    worst = min(design.q_min_eig, design.pv_min_eig)
    out = [
        Premise("strict_lyapunov", "strict Lyapunov function and HJI inequality",
                "lambda_min(Q) > 0 and lambda_min(P_V) > 0 (module docstring, with the certified m_min, m_max, k_C1)",
                "design", bound=0.0, value=-worst, held=worst > 0.0, unit="(minus the smaller eigenvalue)"),
        # design() raises unless every residual is within HJI_ROUNDOFF_REL of its terms: a built design held it
        Premise("hji_sampled", "HJI inequality at sampled states", "the exact dV/dt + |z|^2/2 - gamma^2 |w|^2/2 at "
                f"{design.hji_samples} seeded states of the box at most -lambda_min(Q) (psi^2 + |v|^2) (design "
                "check 2.)", "design", bound=0.0, value=design.hji_worst, held=True,
                unit="(worst residual; held: within the round-off the design allows)"),
        Premise("regulator", "a constant q_d (a regulator)", "v_d = a_d = 0 at every instant", "run", bound=0.0,
                unit="(|[v_d, a_d]|, rad/s and rad/s^2)",
                figure=run_figure("hinf_pd_gravity_regulator", x, r, z, tau, a, ca.norm_2(r[n:3 * n])),
                then="the tracking of a moving q_d was shown by simulation"),
        unclipped("hinf_pd_gravity", x, r, z, tau_law, design.plant.tau_max),
        continuous_law("hinf_pd_gravity", x, r, z, tau_law,
                       then="the sampled (held) regulator's convergence was shown by simulation (the design's "
                            "sampled-data check 3. linearises it)"),
        Premise("model", "the model's constants bound the plant", "M and C of the plant within the certified "
                "m_min, m_max, k_C1 (the model's own; a drawn plant's are not computed)", "model",
                then="the drawn plants' runs were shown by simulation"),
    ]
    if has_box:
        out.insert(2, Premise("joint_box", "q in the certified joint box", "the law's certificate margin >= 0",
                              "certificate", then="the runs outside the box were shown by simulation"))
    return tuple(out)
