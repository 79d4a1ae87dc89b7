"""Margins of the loop as it runs on the board: disk margins per joint and multi-loop, and delay margins.

The loop that runs on the board (``codegen/templates/board.c.j2``,
:class:`verify.loops.controllers.FirmwareController`) is linearized around
representative points of its reference r(t) and analysed as a discrete-time
system at the law's period T:

- the plant: the robot's continuous dynamics ``M(q) a + C(q, v) v + g(q) =
  tau`` linearized at (q_d, v_d, a_d) from the plant's CasADi functions
  (:func:`plant_linearization`; torque input);
- the output: the law's torque held by a zero-order hold and applied a
  latency ``tau >= 0`` after the sample (the duty written as soon as the
  step ends, ``tau`` = the step time; or at the next tick, ``tau = T``),
  discretized exactly as a fractional delay of the ZOH input: over period k
  the plant sees u(k - m - 1) on [t_k, t_k + f) and u(k - m) on [t_k + f,
  t_{k+1}), ``tau = m T + f`` (Åström & Wittenmark, *Computer-Controlled
  Systems*, 3rd ed., Ch. 2, sampling a system with a time delay; the
  modified z-transform in state-space form), :func:`sampled_plant`;
- the measurement: the joint angles at the sample instants (the ADC), the
  velocity from the board's estimator, exactly the recursion of
  ``board.c.j2`` (:class:`VelocityEstimator`: a first-order filtered
  difference or an alpha-beta tracker, or the exact velocity for an
  ideal-state reference);
- the angle quantization, treated as white noise of variance Δ²/12 per
  joint (Δ = rad per count; Widrow & Kollár, *Quantization Noise*, 2008,
  Ch. 4): it does not enter the linear margins; its RMS effect on the torque
  is propagated through the closed loop (a discrete Lyapunov equation);
- the law: the CasADi Jacobians of its step ``(x, r, z) -> (u, z_next)``
  with respect to x and z (z, the law's internal state, is part of the
  loop's state), at the operating point's (x, r, z).

The loop is broken at the actuators: ``w`` (the torque command that the
drivers receive, per joint) -> plant -> ADC, estimator -> law -> ``u``.
With ``G: w -> u`` the feedback closes ``w = u``; in the negative-feedback
convention of the disk-margin literature the loop transfer is ``L = -G``
and ``S = (I + L)^-1 = (I - G)^-1`` (computed from the closed loop's own
realization, so open-loop poles on the unit circle, the plant's double
integrators, cause no trouble).

Disk margins (Seiler, Packard & Gahinet, "An introduction to disk margins",
IEEE Control Systems Magazine 40(5), 78-95, 2020; MATLAB ``diskmargin``):
a multiplicative factor f in the disk ``D(α, σ) = {(1 + (1 - σ)/2 δ) / (1 -
(1 + σ)/2 δ) : |δ| <= α}`` at the loop's input keeps the loop stable for
every α < α_max; with the balanced disk σ = 0 (gain increase and decrease
treated alike),

- loop-at-a-time (joint i's loop broken, the others closed):
  ``α_i = 1 / max_ω |S_ii(e^{jωT}) - 1/2|``;
- multi-loop (independent factors in all joints at once):
  ``α = 1 / max_ω μ_Δ(S(e^{jωT}) - I/2)``, Δ diagonal complex; here μ is
  bounded from above by the D-scaled largest singular value ``min_d
  σ̄(D M D^-1)`` (Doyle 1982, IEE Proc. D 129(6); exact for up to three
  joints, Packard & Doyle 1993, Automatica 29(1)), so the multi-loop
  margin is a guaranteed lower bound; the lower bound of μ, ``max(ρ(M),
  max_i |M_ii|)``, is reported beside it;
- the disk's real-axis ends give the gain margin ``[(2 - α)/(2 + α), (2 +
  α)/(2 - α)]`` (±20 log10((2 + α)/(2 - α)) dB; [0, ∞) for α >= 2) and its
  unit-circle points the phase margin ``±2 atan(α/2)``.

Delay margin: the largest additional output delay θ the loop tolerates,
from its crossover frequencies: at each ω_c with |L(e^{jω_c T})| = 1, the
phase margin φ_c (rad) gives θ_c = (φ_c mod 2π) / ω_c, and the margin is
the smallest θ_c, in seconds (the standard definition, e.g. MATLAB
``allmargin``; exact for delays of whole periods, where the delay is
z^{-m} on the discrete loop). Per joint from L_i = 1/S_ii - 1; for a
delay in all joints at once from the eigenvalue loci of L: the loop loses
stability when an eigenvalue λ(ω) of L with |λ| = 1 is turned onto -1.
The jitter margin (Cervin, Lincoln, Eker, Årzén & Buttazzo, RTCSA 2004;
Kao & Lincoln, Automatica 40(8), 2004) is at most the delay margin, which
is why :func:`gate` asks for a delay margin of several latencies.

Frozen time: each operating point of r(t) is analysed as an LTI loop
(the trajectory's time variation and the saturation are not in the
linear margins). The reported figures are the worst over the points.

Public entry points: :func:`loop_margins` (a plant, a law, r(t)),
:func:`design_margins` (a prepared design and its board), :func:`gate`;
the building blocks :func:`plant_linearization`, :func:`law_linearization`,
:func:`sampled_plant`, :class:`VelocityEstimator`, :func:`loop_model`,
:func:`margins_of_loop`, :func:`disk_from_alpha`, :func:`mu_upper_bound`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.optimize

__all__ = ["GAIN_MARGIN_MIN_DB", "PHASE_MARGIN_MIN_DEG", "DELAY_MARGIN_OVER_LATENCY", "VelocityEstimator",
           "LoopModel", "plant_linearization", "law_linearization", "observer_linearization", "sampled_plant",
           "loop_model",
           "disk_from_alpha", "mu_upper_bound", "margins_of_loop", "loop_margins", "design_margins", "gate"]

# ------------------------------------------------------------------------------------------------
# Minimums of the gate, each with its reason (ours)

#: ±6 dB (a factor of 2 up and down) of disk-based gain margin, per joint and for all joints at
#: once: the torque per unit duty is not a calibration (``[board] actuator_constant`` defaults to
#: the URDF effort limit) and the drivers' torque constant moves with supply voltage and motor
#: temperature, so each joint's loop gain is known to about a factor of 2, independently per
#: joint; also the figure customarily asked of flight-control loops (MIL-F-9490D: 6 dB, 45°)
GAIN_MARGIN_MIN_DB = 6.0
#: 30° of disk-based phase margin: the lag nobody models here (the H-bridge's current rise,
#: the actuator's friction and compliance, the ADC's sample-and-hold) must not use all of it;
#: the issue's figure (issue 20). A ±6 dB balanced disk (α = 0.665) already implies ±36.8°;
#: the phase is gated on its own for a caller that lowers the gain minimum
PHASE_MARGIN_MIN_DEG = 30.0
#: the delay margin must exceed this many times the output latency: the latency is an
#: estimate (the step's worst time from an instruction-count cycle model, not cycle-accurate,
#: TOOLCHAIN-FACTS.md), and a latency that varies in [0, τ] is a jitter of τ, which a loop
#: tolerates only up to its jitter margin, itself at most the delay margin (Cervin et al.
#: 2004): twice covers an estimate off by 100 % or a jitter as large as the latency
DELAY_MARGIN_OVER_LATENCY = 2.0

#: frequency grid: log-spaced points per decade below the Nyquist frequency and decades covered
#: (ours: 400 per decade resolve a peak of damping 0.3 % to 1 %; the peaks are then refined)
GRID_PER_DECADE = 400
GRID_DECADES = 5.0
#: operating points along r(t) when the caller gives none: evenly over [0, duration], then
#: REFINE_ROUNDS rounds of the two midpoints beside the worst point so far (ours: 41 points, one
#: every 2.5 % of the run, and 2 rounds to 1/160 of it; 5 points missed seed 000's Block Control
#: arm's dip to +-1.27 dB at t = 0.5 s of its 10 s ramp, where its points gave +-3.83 dB)
DEFAULT_POINTS = 41
REFINE_ROUNDS = 2
#: a closed-loop eigenvalue at or beyond this modulus is "not stable" (ours: one part in 1e9 off
#: the unit circle, far above the eigenvalue solver's error on these well-scaled loops)
STABLE_RADIUS = 1.0 - 1e-9


def _finite(value):
    """A float for JSON: finite as itself, ±inf and NaN as the strings the pipeline writes."""
    v = float(value)
    return v if math.isfinite(v) else str(v)


# ------------------------------------------------------------------------------------------------
# The velocity estimator of the board (board.c.j2, step 2)

@dataclass(frozen=True)
class VelocityEstimator:
    """The board's velocity estimate, per joint, as a discrete-time system ``q(k) -> v̂(k)``.

    Attributes
    ----------
    kind : {"exact", "filtered_difference", "alpha_beta"}
        ``exact``: the plant's velocity (the ideal-state loop); the other two
        are the recursions of ``codegen/templates/board.c.j2``.
    cutoff_hz : float, optional
        filtered_difference: ``v(k) = a v(k-1) + (1 - a)/T (q(k) - q(k-1))``,
        ``a = exp(-2 π f_c T)``.
    alpha, beta : float, optional
        alpha_beta: ``q_p = q̂ + T v̂; e = q - q_p; q̂ = q_p + α e; v̂ = v̂ +
        (β/T) e``; the law gets the measured q and the updated v̂.
    observer : synth.law.Law, optional
        observer (:mod:`synth.observer`): a multi-joint system with the
        measured angles and the two torques the pins carried as inputs and
        the [q, v] the law gets as output, linearized by its CasADi
        Jacobians at each operating point (:func:`observer_linearization`).
    """

    kind: str = "exact"
    cutoff_hz: float | None = None
    alpha: float | None = None
    beta: float | None = None
    observer: object = None

    def __post_init__(self):
        if self.kind not in ("exact", "filtered_difference", "alpha_beta", "observer"):
            raise ValueError(f"velocity estimator kind {self.kind!r}: use 'exact', 'filtered_difference', "
                             "'alpha_beta' or 'observer'")
        if (self.kind == "observer") != (self.observer is not None):
            raise ValueError("the observer estimator needs its step (a synth.law.Law of synth.observer), and only it")
        if self.kind == "filtered_difference" and not (self.cutoff_hz and self.cutoff_hz > 0):
            raise ValueError("filtered_difference needs cutoff_hz > 0")
        if self.kind == "alpha_beta" and (self.alpha is None or self.beta is None):
            raise ValueError("alpha_beta needs alpha and beta")

    @classmethod
    def of_board(cls, spec) -> "VelocityEstimator":
        """The estimator a :class:`codegen.board.BoardSpec` prints into the firmware."""
        if spec.estimator == "filtered_difference":
            return cls("filtered_difference", cutoff_hz=float(spec.cutoff_hz))
        if spec.estimator == "observer":
            return cls("observer", observer=spec.observer)
        return cls("alpha_beta", alpha=float(spec.alpha), beta=float(spec.beta))

    def matrices(self, period: float):
        """``(A, B, C, D)`` of one joint's estimator: ``s+ = A s + B q``, ``v̂ = C s + D q``.

        filtered_difference: s = [v̂(k-1), q(k-1)]; alpha_beta: s = [q̂(k-1),
        v̂(k-1)]; exact: no state (None: v̂ is the plant's v).
        """
        T = float(period)
        if self.kind in ("exact", "observer"):
            return None
        if self.kind == "filtered_difference":
            a = math.exp(-2.0 * math.pi * self.cutoff_hz * T)
            b = (1.0 - a) / T
            A = np.array([[a, -b], [0.0, 0.0]])
            B = np.array([[b], [1.0]])
            C = np.array([[a, -b]])
            D = np.array([[b]])
            return A, B, C, D
        al, be = self.alpha, self.beta
        A = np.array([[1.0 - al, (1.0 - al) * T], [-be / T, 1.0 - be]])
        B = np.array([[al], [be / T]])
        C = np.array([[-be / T, 1.0 - be]])
        D = np.array([[be / T]])
        return A, B, C, D

    def summary(self) -> dict:
        out = {"kind": self.kind}
        if self.kind == "filtered_difference":
            out["cutoff_hz"] = float(self.cutoff_hz)
        elif self.kind == "alpha_beta":
            out.update(alpha=float(self.alpha), beta=float(self.beta))
        elif self.kind == "observer":
            o = self.observer.extra.get("observer", {})
            out.update({k: o[k] for k in ("latency_s", "disturbance_state", "torque_noise_nm") if k in o})
        return out


def observer_linearization(observer, plant, q, v, a):
    """``(Jx, Jz, Zx, Zz)`` of the observer's step at a point of r(t): x̂ on the state, the torque holding a.

    The step's CasADi Jacobians (:func:`law_linearization`) at x = [q, τ, τ, 0]
    (measured angle on the state, both pieces of the last period at the
    point's torque τ = M a + C v + g), z = [q, v, (0)]: the error dynamics
    around the trajectory, as the Kalman design linearizes them.
    """
    n = plant.nq
    tau = np.asarray(plant.inverse_dynamics(q, v, a), float).reshape(n)
    x = np.concatenate([q, tau, tau, [0.0]])
    z = np.concatenate([q, v, np.zeros(observer.nz - 2 * n)])
    Jx, Jz, Zx, Zz, _ = law_linearization(observer, x, np.zeros(0), z)
    return Jx, Jz, Zx, Zz


# ------------------------------------------------------------------------------------------------
# Linearizations

@lru_cache(maxsize=16)
def _plant_jacobians(plant):
    """CasADi ``(q, v, a) -> (M, dF/dq, dF/dv)`` of F = M(q) a + C(q, v) v + g(q) (cached per plant)."""
    n = plant.nq
    q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
    M = plant.mass_matrix(q)
    F = ca.mtimes(M, a) + ca.mtimes(plant.coriolis_matrix(q, v), v) + plant.gravity_torque(q)
    return ca.Function("plant_jac", [q, v, a], [M, ca.jacobian(F, q), ca.jacobian(F, v)])


def plant_linearization(plant, q, v, a):
    """Continuous-time ``(A, B)`` of the robot about (q, v, a), state [dq, dv], input d tau.

    ``M(q) a + C(q, v) v + g(q) = tau`` (``plants.RigidBodyPlant``'s CasADi
    ``mass_matrix``, ``coriolis_matrix``, ``gravity_torque``) differentiated
    implicitly at the torque ``tau_0 = F(q, v, a)`` that makes the point's
    acceleration: ``d a = M^-1 (d tau - dF/dq dq - dF/dv dv)``.
    """
    q, v, a = (np.asarray(s, float).reshape(-1) for s in (q, v, a))
    n = q.size
    M, Fq, Fv = (np.array(m, float) for m in _plant_jacobians(plant)(q, v, a))
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ Fq, -Minv @ Fv]])
    B = np.vstack([np.zeros((n, n)), Minv])
    return A, B


@lru_cache(maxsize=16)
def _law_jacobians(law):
    x, r, z = (ca.SX.sym(s, k) for s, k in (("x", law.nx), ("r", law.nr), ("z", law.nz)))
    u, zn = law.step(x, r, z)
    return ca.Function("law_jac", [x, r, z], [ca.jacobian(u, x), ca.jacobian(u, z), ca.jacobian(zn, x),
                                              ca.jacobian(zn, z), u])


def law_linearization(law, x, r, z):
    """``(Jx, Jz, Zx, Zz, u0)``: the CasADi Jacobians of the law's step at (x, r, z) and its output there.

    ``du = Jx dx + Jz dz``, ``dz_next = Zx dx + Zz dz`` (the step before
    saturation, ``synth.law.Law.step``).
    """
    out = _law_jacobians(law)(np.asarray(x, float), np.asarray(r, float), np.asarray(z, float))
    Jx, Jz, Zx, Zz, u0 = (np.array(m, float).reshape(s) for m, s in zip(
        out, ((law.nu, law.nx), (law.nu, law.nz), (law.nz, law.nx), (law.nz, law.nz), (law.nu,))))
    return Jx, Jz, Zx, Zz, u0


def sampled_plant(A, B, period: float, latency_s: float):
    """Exact ZOH discretization with the input applied ``latency_s`` after each sample.

    With ``latency = m T + f`` (0 <= f < T), over period k the held input
    is u(k - m - 1) on [t_k, t_k + f) and u(k - m) on [t_k + f, t_{k+1}):
    ``x(k+1) = Φ x(k) + Γ_now u(k - m) + Γ_prev u(k - m - 1)``, ``Φ = e^{AT}``,
    ``Γ_now = Γ(T - f)``, ``Γ_prev = e^{A(T - f)} Γ(f)``, ``Γ(t) = ∫_0^t e^{As}
    ds B`` (Åström & Wittenmark, Computer-Controlled Systems, Ch. 2), each
    from one matrix exponential of [[A, B], [0, 0]] (Van Loan 1978).

    Returns
    -------
    Phi, Gamma_now, Gamma_prev : numpy.ndarray
    m : int
        Whole periods of the latency.
    f : float
        The fraction of a period left (s); 0 when the latency is whole periods.
    """
    T = float(period)
    if latency_s < 0:
        raise ValueError(f"latency {latency_s} s: must be >= 0")
    m = int(math.floor(latency_s / T + 1e-12))
    f = latency_s - m * T
    if f < 1e-12 * T:
        f = 0.0
    nx, nu = B.shape

    def phi_gamma(t):
        E = scipy.linalg.expm(np.block([[A, B], [np.zeros((nu, nx + nu))]]) * t)
        return E[:nx, :nx], E[:nx, nx:]

    Phi, _ = phi_gamma(T)
    Phi_rest, Gamma_now = phi_gamma(T - f)
    Gamma_prev = Phi_rest @ phi_gamma(f)[1] if f > 0 else np.zeros((nx, nu))
    return Phi, Gamma_now, Gamma_prev, m, f


# ------------------------------------------------------------------------------------------------
# The loop

@dataclass(frozen=True, eq=False)
class LoopModel:
    """The sampled-data loop broken at the actuators: ``G: w -> u``, discrete at ``period``.

    ``X(k+1) = A X(k) + B w(k) + B_noise n(k)``, ``u(k) = C X(k) + D_noise n(k)``
    (no feedthrough from w: the angles are sampled before the new torque
    acts); the loop closes ``w = u``. ``n`` is the angle measurement noise
    (per joint, rad). ``blocks`` names the slices of X.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    B_noise: np.ndarray
    D_noise: np.ndarray
    period: float
    latency_s: float
    blocks: dict

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def closed_loop(self) -> np.ndarray:
        """The closed loop's state matrix A + B C (w = u)."""
        return self.A + self.B @ self.C

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop)))) if self.A.size else 0.0

    def sensitivity(self, omega) -> np.ndarray:
        """``S(e^{jωT}) = (I - G)^-1``, shape (len(omega), n, n), from the closed loop's realization."""
        omega = np.atleast_1d(np.asarray(omega, float))
        Acl, B, C = self.closed_loop, self.B, self.C
        n, ns = self.n_inputs, Acl.shape[0]
        out = np.empty((omega.size, n, n), complex)
        eye = np.eye(ns)
        for lo in range(0, omega.size, 256):
            zs = np.exp(1j * omega[lo:lo + 256] * self.period)
            R = np.linalg.solve(zs[:, None, None] * eye - Acl, np.broadcast_to(B, (zs.size, ns, n)))
            out[lo:lo + 256] = np.eye(n) + C @ R  # S = I + C (zI - A_cl)^-1 B: w = d + u
        return out

    def loop_transfer(self, omega) -> np.ndarray:
        """``L = -G = S^-1 - I`` (the negative-feedback loop transfer), shape (len(omega), n, n)."""
        S = self.sensitivity(omega)
        return np.linalg.inv(S) - np.eye(self.n_inputs)

    def noise_rms_u(self, noise_rms) -> np.ndarray:
        """RMS of u (per input) for white angle noise of the given RMS per joint, through the closed loop."""
        W = np.diag(np.asarray(noise_rms, float) ** 2)
        Acl = self.closed_loop
        Bn = self.B @ self.D_noise + self.B_noise  # w = u = C X + D_n n enters the plant too
        P = scipy.linalg.solve_discrete_lyapunov(Acl, Bn @ W @ Bn.T)
        cov = self.C @ P @ self.C.T + self.D_noise @ W @ self.D_noise.T
        return np.sqrt(np.maximum(np.diag(cov), 0.0))


def loop_model(A_c, B_c, Jx, Jz, Zx, Zz, *, period: float, latency_s: float,
               estimator: VelocityEstimator, observer_jacobians=None) -> LoopModel:
    """Assemble the loop of one operating point from its linear parts.

    Parameters
    ----------
    A_c, B_c : array
        The plant's continuous ``(A, B)``, state [q, v] of n joints, n torques.
    Jx, Jz, Zx, Zz : array
        The law's Jacobians (:func:`law_linearization`); x = [q, v̂].
    period : float
        The law's period T (s).
    latency_s : float
        Output latency (s): the torque computed from sample k acts from
        t_k + latency (0: at the sample; T: at the next tick).
    estimator : VelocityEstimator
        What the law gets as v.
    observer_jacobians : tuple, optional
        For ``estimator.kind == "observer"``: its ``(Jx, Jz, Zx, Zz)`` at this point
        (:func:`observer_linearization`). The observer reads q(k) (with the noise),
        w(k-2) and w(k-1) (the torques the pins carried) and its own state; the law
        gets its output in place of [q, v].

    State order: plant [q, v], the delay line [w(k-1), ..., w(k-K)], the
    estimator (per joint, or the observer's state), the law's z.
    """
    A_c, B_c = np.asarray(A_c, float), np.asarray(B_c, float)
    n = B_c.shape[1]
    nx = A_c.shape[0]
    if nx != 2 * n:
        raise ValueError(f"plant state {nx} is not [q, v] of {n} joints")
    Jx, Jz, Zx, Zz = (np.asarray(m, float) for m in (Jx, Jz, Zx, Zz))
    nz = Zz.shape[0]
    Jz, Zx, Zz = Jz.reshape(n, nz), Zx.reshape(nz, 2 * n), Zz.reshape(nz, nz)
    Phi, G_now, G_prev, m, f = sampled_plant(A_c, B_c, period, latency_s)
    K = m + (1 if f > 0 else 0)  # delay-line length: w(k-1) ... w(k-K)
    est = estimator.matrices(period)
    ne = 0 if est is None else est[0].shape[0]
    obs = None
    if estimator.kind == "observer":
        if observer_jacobians is None:
            raise ValueError("the observer estimator needs its Jacobians at the point (observer_linearization)")
        obs = [np.asarray(m_, float) for m_ in observer_jacobians]
        K = max(K, 2)  # the observer reads w(k-1) and w(k-2)
    sizes = {"plant": nx, "delay": K * n, "estimator": (obs[3].shape[0] if obs is not None else ne * n), "law": nz}
    blocks, at = {}, 0
    for name, size in sizes.items():
        blocks[name] = slice(at, at + size)
        at += size
    ns = at
    A = np.zeros((ns, ns))
    B = np.zeros((ns, n))
    Bn = np.zeros((ns, n))
    P, Dl, E, Z = (blocks[k] for k in ("plant", "delay", "estimator", "law"))

    def delay_slot(j):  # w(k - j), j >= 1, in the delay line
        return slice(Dl.start + (j - 1) * n, Dl.start + j * n)

    # plant: w(k - m) through Γ_now, w(k - m - 1) through Γ_prev
    A[P, P] = Phi
    if m == 0:
        B[P] = G_now
    else:
        A[P, delay_slot(m)] = G_now
    if f > 0:
        A[P, delay_slot(m + 1)] = G_prev
    # delay line: shift in w(k)
    if K:
        B[delay_slot(1)] = np.eye(n)
        for j in range(2, K + 1):
            A[delay_slot(j), delay_slot(j - 1)] = np.eye(n)
    # what the law sees, x̂ = [q_meas, v̂] = H X + H_n n
    H = np.zeros((2 * n, ns))
    Hn = np.zeros((2 * n, n))
    H[:n, P.start:P.start + n] = np.eye(n)
    Hn[:n] = np.eye(n)
    if obs is not None:
        oJx, oJz, oZx, oZz = obs
        q_in, a_in, b_in = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n)  # x = [q_meas, tau_a, tau_b, first]
        Pq = slice(P.start, P.start + n)
        A[E, E] = oZz
        A[E, Pq] += oZx[:, q_in]
        A[E, delay_slot(2)] += oZx[:, a_in]
        A[E, delay_slot(1)] += oZx[:, b_in]
        Bn[E] = oZx[:, q_in]
        H[:] = 0.0
        Hn[:] = 0.0
        H[:, E] = oJz
        H[:, Pq] = oJx[:, q_in]
        H[:, delay_slot(2)] += oJx[:, a_in]
        H[:, delay_slot(1)] += oJx[:, b_in]
        Hn[:] = oJx[:, q_in]
    elif est is None:
        H[n:, P.start + n:P.start + 2 * n] = np.eye(n)
    else:
        Ae, Be, Ce, De = est
        for i in range(n):
            si = slice(E.start + i * ne, E.start + (i + 1) * ne)
            A[si, si] = Ae
            A[si, P.start + i] = Be[:, 0]
            Bn[si, i] = Be[:, 0]
            H[n + i, si] = Ce[0]
            H[n + i, P.start + i] = De[0, 0]
            Hn[n + i, i] = De[0, 0]
    # the law
    A[Z] += Zx @ H
    A[Z, Z] += Zz
    Bn[Z] += Zx @ Hn
    C = Jx @ H
    C[:, Z] += Jz
    Dn = Jx @ Hn
    return LoopModel(A=A, B=B, C=C, B_noise=Bn, D_noise=Dn, period=float(period), latency_s=float(latency_s),
                     blocks=blocks)


# ------------------------------------------------------------------------------------------------
# Disk margins, μ and delay margins

def disk_from_alpha(alpha: float) -> dict:
    """Gain (dB, lower and upper) and phase (deg) margins of the balanced disk D(α, 0) (Seiler et al. 2020)."""
    a = float(alpha)
    if a >= 2.0:
        upper = math.inf
    else:
        upper = 20.0 * math.log10((2.0 + a) / (2.0 - a))
    return {"disk_margin_alpha": a, "disk_gain_margin_lower_db": -upper, "disk_gain_margin_upper_db": upper,
            "disk_phase_margin_deg": math.degrees(2.0 * math.atan(a / 2.0))}


def mu_upper_bound(M: np.ndarray, d0=None):
    """``min_d σ̄(D M D^-1)`` over positive diagonal D: the upper bound of μ for independent complex scalars.

    log σ̄(e^X M e^-X) is convex in the diagonal X (Sezginer & Overton, IEEE
    TAC 35(2), 1990), so a local minimum is the minimum; its gradient is
    ``|u|² - |v|²`` of the top singular pair (u, v). Started from ``d0`` (a
    neighbouring frequency's scaling) or from Osborne's balancing of |M|.

    Returns
    -------
    mu_ub : float
    mu_lb : float
        ``max(ρ(M), max_i |M_ii|)``: Δ = δ I and a Δ in one channel only are
        both in the set, so μ is at least this.
    d : numpy.ndarray
        The scaling found (d[0] = 1).
    """
    M = np.asarray(M, complex)
    n = M.shape[0]
    lb = max(float(np.max(np.abs(np.linalg.eigvals(M)))), float(np.max(np.abs(np.diag(M)))))
    if n == 1:
        return float(abs(M[0, 0])), lb, np.ones(1)
    if d0 is None:
        # Osborne's iteration on |M| (balances its row and column sums): the start
        absM = np.abs(M) * (1.0 - np.eye(n)) + 1e-300
        d = np.ones(n)
        for _ in range(10):
            for i in range(n):
                row = absM[i] @ (d[i] / d)
                col = absM[:, i] @ (d / d[i])
                d[i] *= math.sqrt(col / row)
        d0 = d / d[0]
    x0 = np.log(np.asarray(d0, float)[1:])

    def f(x):
        e = np.exp(np.concatenate([[0.0], x]))
        U, s, Vh = np.linalg.svd((e[:, None] * M) / e[None, :])
        g = np.abs(U[:, 0]) ** 2 - np.abs(Vh[0]) ** 2
        return math.log(s[0]), g[1:]

    res = scipy.optimize.minimize(f, x0, jac=True, method="BFGS", options={"gtol": 1e-9, "maxiter": 200})
    x = res.x if res.fun <= f(x0)[0] else x0
    best = min(math.exp(f(x)[0]), float(np.linalg.norm(M, 2)))
    return max(best, lb), lb, np.exp(np.concatenate([[0.0], x]))


def _scaled_norm(M, d):
    """σ̄(D M D^-1): an upper bound of μ for any positive diagonal D."""
    return float(np.linalg.norm((d[:, None] * M) / d[None, :], 2))


def _grid(period: float, extra=()) -> np.ndarray:
    w_n = math.pi / period
    n = int(GRID_PER_DECADE * GRID_DECADES) + 1
    w = np.logspace(math.log10(w_n) - GRID_DECADES, math.log10(w_n), n)
    extra = np.asarray([e for e in extra if w[0] < e < w_n], float)
    return np.unique(np.concatenate([w, extra]))


def _refine_max(fun, grid, values):
    """The maximum of ``fun`` over ω: the grid's best point refined by a bounded search between its neighbours."""
    i = int(np.argmax(values))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    best_w, best = float(grid[i]), float(values[i])
    if hi > lo:
        res = scipy.optimize.minimize_scalar(lambda w: -fun(w), bounds=(lo, hi), method="bounded",
                                             options={"xatol": 1e-9 * hi})
        if -res.fun > best:
            best_w, best = float(res.x), float(-res.fun)
    return best_w, best


def _crossings(fun, grid, values):
    """ω where ``values`` (samples of the continuous ``fun``) change sign, refined by Brent's method."""
    out = []
    s = np.sign(values)
    for i in np.flatnonzero(s[:-1] * s[1:] < 0):
        out.append(scipy.optimize.brentq(fun, grid[i], grid[i + 1], xtol=1e-12 * grid[i + 1]))
    return out


def _siso_classical(L_of_w, grid, L_grid):
    """Crossovers, phase margins, delay margin and classical gain margin of a SISO loop L(e^{jωT})."""
    mag = np.abs(L_grid)
    wc = _crossings(lambda w: abs(L_of_w(w)) - 1.0, grid, mag - 1.0)
    pm, delay = [], []
    for w in wc:
        ang = float(np.angle(L_of_w(w)))        # (-π, π]
        phase = ang - 2 * math.pi if ang > 0 else ang  # ∠L in (-2π, 0]
        p = math.pi + phase                      # phase margin (rad), (-π, π]
        pm.append(p)
        delay.append((p % (2 * math.pi)) / w)
    # classical gain margin: where ∠L = -180° (Im L = 0, Re L < 0)
    im = np.imag(L_grid)
    wp = [w for w in _crossings(lambda w: float(np.imag(L_of_w(w))), grid, im) if np.real(L_of_w(w)) < 0]
    if L_grid.size and np.real(L_grid[-1]) < 0 and abs(np.imag(L_grid[-1])) < 1e-12 * (1 + mag[-1]):
        wp.append(grid[-1])  # the Nyquist frequency: a real L there
    gms = np.array([-20.0 * math.log10(abs(L_of_w(w))) for w in wp])
    up, down = gms[gms > 0], gms[gms < 0]
    out = {"crossover_hz": [w / (2 * math.pi) for w in wc],
           "phase_margin_deg": math.degrees(min(pm, key=abs)) if pm else math.inf,
           "delay_margin_s": min(delay) if delay else math.inf,
           "gain_margin_upper_db": float(up.min()) if up.size else math.inf,
           "gain_margin_lower_db": float(down.max()) if down.size else -math.inf}
    if delay:
        k = int(np.argmin(delay))
        out["delay_margin_crossover_hz"] = wc[k] / (2 * math.pi)
    return out


def _multiloop_delay_margin(loop: LoopModel, grid):
    """The smallest extra delay, in every joint at once, that turns an eigenvalue of L(e^{jωT}) onto -1.

    An eigenvalue λ(ω) of L with |λ| = 1 becomes -1 under the delay e^{-jωθ} when
    θ = (π + ∠λ mod 2π) / ω; the ω where some |λ| = 1 are where the count of
    eigenvalues outside the unit circle changes, refined by bisection.
    """
    def count(w):
        lam = np.linalg.eigvals(loop.loop_transfer([w])[0])
        return int(np.sum(np.abs(lam) > 1.0)), lam

    counts = np.array([np.sum(np.abs(np.linalg.eigvals(L)) > 1.0) for L in loop.loop_transfer(grid)])
    thetas = []
    for i in np.flatnonzero(counts[:-1] != counts[1:]):
        lo, hi = grid[i], grid[i + 1]
        c_lo = counts[i]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if count(mid)[0] == c_lo:
                lo = mid
            else:
                hi = mid
        w = 0.5 * (lo + hi)
        lam = count(w)[1]
        j = int(np.argmin(np.abs(np.abs(lam) - 1.0)))
        ang = float(np.angle(lam[j]))
        phase = ang - 2 * math.pi if ang > 0 else ang
        thetas.append(((math.pi + phase) % (2 * math.pi)) / w)
    return min(thetas) if thetas else math.inf


def margins_of_loop(loop: LoopModel, joint_names=None) -> dict:
    """Disk, classical and delay margins of one linear loop (one operating point).

    Returns
    -------
    dict
        ``stable``, ``spectral_radius``; ``per_joint`` {name: ``disk_margin_alpha``,
        ``disk_gain_margin_lower_db``, ``disk_gain_margin_upper_db``,
        ``disk_phase_margin_deg``, ``disk_margin_frequency_hz``, the classical
        ``gain_margin_upper_db`` / ``gain_margin_lower_db`` (the gain increase /
        decrease to the nearest -180° crossing within the grid),
        ``phase_margin_deg``, ``crossover_hz``, ``delay_margin_s``}; ``multiloop``
        {the disk figures from the μ upper bound, ``disk_margin_alpha_upper``
        from μ's lower bound, ``delay_margin_s``}. Floats (inf where a margin
        is unbounded). An unstable loop has every margin 0.
    """
    n = loop.n_inputs
    names = list(joint_names) if joint_names is not None else [f"u{i}" for i in range(n)]
    rho = loop.spectral_radius()
    out = {"stable": bool(rho < STABLE_RADIUS), "spectral_radius": rho}
    if not out["stable"]:
        zero = {**disk_from_alpha(0.0), "gain_margin_upper_db": 0.0, "gain_margin_lower_db": 0.0,
                "phase_margin_deg": 0.0, "delay_margin_s": 0.0, "crossover_hz": []}
        out["per_joint"] = {nm: dict(zero) for nm in names}
        out["multiloop"] = {**disk_from_alpha(0.0), "disk_margin_alpha_upper": 0.0, "delay_margin_s": 0.0}
        return out
    eig = np.linalg.eigvals(loop.closed_loop)
    grid = _grid(loop.period, np.abs(np.angle(eig)) / loop.period)
    S = loop.sensitivity(grid)
    half = 0.5 * np.eye(n)
    per = {}
    for i, nm in enumerate(names):
        def balanced(w, i=i):
            return abs(loop.sensitivity([w])[0, i, i] - 0.5)

        w_pk, pk = _refine_max(balanced, grid, np.abs(S[:, i, i] - 0.5))
        rec = disk_from_alpha(1.0 / pk)
        rec["disk_margin_frequency_hz"] = w_pk / (2 * math.pi)

        def L_i(w, i=i):
            return 1.0 / loop.sensitivity([w])[0, i, i] - 1.0

        rec.update(_siso_classical(L_i, grid, 1.0 / S[:, i, i] - 1.0))
        per[nm] = rec
    out["per_joint"] = per
    # multi-loop: the μ upper bound at the grid points in decreasing order of σ̄ (itself a bound),
    # until σ̄ is below the best bound found; a point whose bound under the last scaling is
    # already below it cannot hold the maximum and is skipped
    Mw = S - half
    sig = np.linalg.norm(Mw, ord=2, axis=(1, 2))
    mu_ub = np.zeros(grid.size)
    best_ub, best_lb, d = 0.0, 0.0, None
    for k in np.argsort(-sig):
        if sig[k] <= best_ub:
            break
        if d is not None and _scaled_norm(Mw[k], d) <= best_ub:
            continue
        mu_ub[k], lb, d = mu_upper_bound(Mw[k], d)
        best_ub, best_lb = max(best_ub, mu_ub[k]), max(best_lb, lb)
    w_pk, best_ub = _refine_max(lambda w: mu_upper_bound(loop.sensitivity([w])[0] - half, d)[0], grid, mu_ub)
    best_lb = max(best_lb, mu_upper_bound(loop.sensitivity([w_pk])[0] - half, d)[1])
    multi = disk_from_alpha(1.0 / best_ub)
    multi["disk_margin_alpha_upper"] = 1.0 / best_lb if best_lb > 0 else math.inf
    multi["disk_margin_frequency_hz"] = w_pk / (2 * math.pi)
    multi["delay_margin_s"] = _multiloop_delay_margin(loop, grid)
    out["multiloop"] = multi
    return out


# ------------------------------------------------------------------------------------------------
# Along r(t), for a design

def _operating_point(plant, law, r):
    n = plant.nq
    r = np.asarray(r, float).reshape(-1)
    if r.size != 3 * n:
        raise ValueError(f"law {law.name!r}: r has {r.size} entries, not [q_d, v_d, a_d] of {n} joints")
    return r[:n], r[n:2 * n], r[2 * n:]


def _json(obj):
    if isinstance(obj, dict):
        return {str(k): _json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def loop_margins(plant, law, reference, *, latency_s: float, estimator: VelocityEstimator, times=None,
                 duration: float | None = None, z=None, rad_per_count=None, points_n: int | None = None) -> dict:
    """The margins of the loop that runs, at points of r(t): the worst of them, and each point's.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    law : synth.law.Law
        A robot law: x = [q, v], r = [q_d, v_d, a_d], u = tau.
    reference : callable
        ``t -> r`` in the law's layout (``Scenario.reference``).
    latency_s : float
        Output latency (s): 0 <= latency (T: the duty written at the next tick).
    estimator : VelocityEstimator
        The velocity the law gets (``VelocityEstimator.of_board(spec)``).
    times : sequence of float, optional
        Operating points (s); default :data:`DEFAULT_POINTS` evenly over [0, duration] and
        :data:`REFINE_ROUNDS` rounds of midpoints beside the worst point.
    duration : float, optional
        Needed when ``times`` is not given.
    points_n : int, optional
        The even grid's size instead of :data:`DEFAULT_POINTS` (a screen: ``verify.driver.search``).
    z : array or callable, optional
        The law's internal state at the points: one array for all, or
        ``t -> z``; default ``law.z0``.
    rad_per_count : sequence of float, optional
        The ADC's angle step per joint: the quantization's RMS effect on u
        (``quantization_u_rms``, N m) is reported when given.

    Returns
    -------
    dict
        JSON-able (an unbounded margin is the string "inf"). ``period_s``,
        ``latency_s``, ``estimator``, ``points_t_s``, ``stable`` (at every
        point), ``spectral_radius`` (the largest), ``per_joint`` and
        ``multiloop`` (each figure the worst over the points, with ``t_s``
        where the disk margin was smallest), ``quantization_u_rms`` (per
        joint, the largest), ``points`` (each point's own figures), ``method``.
    """
    refine = 0
    if times is None:
        if duration is None:
            raise ValueError("give times or duration")
        times, refine = np.linspace(0.0, float(duration), points_n or DEFAULT_POINTS), REFINE_ROUNDS
    times = [float(t) for t in np.atleast_1d(times)]
    names = list(getattr(plant, "joint_names", [f"u{i}" for i in range(law.nu)]))
    qrms = None

    def at(t: float) -> dict:
        nonlocal qrms
        r = np.asarray(reference(t), float).reshape(-1)
        q, v, a = _operating_point(plant, law, r)
        zt = law.z0 if z is None else (z(t) if callable(z) else z)
        A_c, B_c = plant_linearization(plant, q, v, a)
        Jx, Jz, Zx, Zz, _ = law_linearization(law, np.concatenate([q, v]), r, zt)
        oj = observer_linearization(estimator.observer, plant, q, v, a) if estimator.kind == "observer" else None
        loop = loop_model(A_c, B_c, Jx, Jz, Zx, Zz, period=law.period, latency_s=latency_s, estimator=estimator,
                          observer_jacobians=oj)
        m = margins_of_loop(loop, names)
        m["t_s"] = t
        if rad_per_count is not None and m["stable"]:
            rms = loop.noise_rms_u(np.abs(np.asarray(rad_per_count, float)) / math.sqrt(12.0))
            m["quantization_u_rms"] = dict(zip(names, rms.tolist()))
            qrms = rms if qrms is None else np.maximum(qrms, rms)
        return m

    points = [at(t) for t in times]
    for _ in range(refine):  # a dip narrower than the grid: the midpoints beside the worst point
        order = sorted(range(len(times)), key=lambda i: times[i])
        times, points = [times[i] for i in order], [points[i] for i in order]
        k = min(range(len(points)), key=lambda i: (points[i]["stable"], points[i]["multiloop"]["disk_margin_alpha"]))
        new = [0.5 * (times[j] + times[k]) for j in (k - 1, k + 1) if 0 <= j < len(times)]
        times += new
        points += [at(t) for t in new]
    order = sorted(range(len(times)), key=lambda i: times[i])
    times, points = [times[i] for i in order], [points[i] for i in order]
    out = {"method": "frozen-time linearization at points of r(t); loop broken at the actuators; balanced "
                     "disk (sigma = 0), multi-loop from the D-scaled mu upper bound; delay margin from the "
                     "crossovers (Seiler, Packard & Gahinet 2020)",
           "period_s": law.period, "latency_s": float(latency_s), "estimator": estimator.summary(),
           "points_t_s": times, "stable": all(p["stable"] for p in points),
           "spectral_radius": max(p["spectral_radius"] for p in points)}
    out["per_joint"] = {nm: _worst([p["per_joint"][nm] for p in points], times) for nm in names}
    out["multiloop"] = _worst([p["multiloop"] for p in points], times)
    if qrms is not None:
        out["quantization_u_rms"] = dict(zip(names, qrms.tolist()))
    out["points"] = points
    return _json(out)


def _worst(recs, times):
    """Each figure's worst over the points; ``t_s``: the point of the smallest disk margin."""
    k = int(np.argmin([r["disk_margin_alpha"] for r in recs]))
    out = dict(recs[k])
    for key in ("disk_margin_alpha", "disk_gain_margin_upper_db", "disk_phase_margin_deg", "gain_margin_upper_db",
                "phase_margin_deg", "delay_margin_s", "disk_margin_alpha_upper"):
        if key in out:
            out[key] = min(float(r[key]) for r in recs)
    if "gain_margin_lower_db" in out:
        out["gain_margin_lower_db"] = max(float(r["gain_margin_lower_db"]) for r in recs)
    if "disk_gain_margin_upper_db" in out:
        out["disk_gain_margin_lower_db"] = -out["disk_gain_margin_upper_db"]
    out["t_s"] = times[k]
    return out


def design_margins(st, spec, *, latency_s: float | None = None, estimator: VelocityEstimator | None = None,
                   times=None, z=None, points_n: int | None = None) -> dict:
    """:func:`loop_margins` of a prepared design (``verify.driver.pipeline.prepare``) on its board.

    Parameters
    ----------
    st : verify.driver.pipeline.Stages
    spec : codegen.board.BoardSpec
        ``verify.driver.pipeline.board_of(st)[0]``.
    latency_s : float, optional
        Default: one period (the board today writes the duty at the next tick).
    estimator : VelocityEstimator, optional
        Default: the board's (``VelocityEstimator.of_board(spec)``).
    """
    lat = st.law.period if latency_s is None else float(latency_s)
    est = VelocityEstimator.of_board(spec) if estimator is None else estimator
    return loop_margins(st.plant, st.law, st.scenario.reference, latency_s=lat, estimator=est, times=times,
                        duration=st.scenario.duration, z=z, rad_per_count=spec.rad_per_count, points_n=points_n)


# ------------------------------------------------------------------------------------------------
# The gate

#: what a failed margin says when no measured advice is at hand (a caller without the design): the loop it judges
#: is the law linearised with the board's estimator, output latency and zero-order hold; the build itself
#: names the knobs it measured to help instead (verify.driver.advice)
MARGINS_FIX = "synth-build --tune searches the law's options and the board's estimator against this gate"


def gate(margins: dict, *, min_gain_db: float = GAIN_MARGIN_MIN_DB, min_phase_deg: float = PHASE_MARGIN_MIN_DEG,
         delay_over_latency: float = DELAY_MARGIN_OVER_LATENCY, min_delay_s: float = 0.0,
         multiloop: bool = True, fix: str | None = MARGINS_FIX) -> tuple[bool, str]:
    """Pass or fail margins (:func:`loop_margins`) against stated minimums, with the worst joint and figure.

    Passes when the loop is stable at every point and, per joint (and for
    all joints at once unless ``multiloop=False``), the disk-based gain
    margin is at least ±``min_gain_db``, the disk-based phase margin at least
    ``min_phase_deg`` and the delay margin more than ``delay_over_latency``
    times the latency (and at least ``min_delay_s``).

    fix : str or None
        What a failed gate's message ends with (None: nothing; the driver then adds the advice it measured,
        :mod:`verify.driver.advice`).

    Returns
    -------
    passed : bool
    message : str
        The worst joint's figures and the first minimum missed.
    """
    tail = "" if fix is None else "; " + fix
    lat = float(margins["latency_s"])
    need_delay = max(delay_over_latency * lat, float(min_delay_s))
    per = margins["per_joint"]
    worst = min(per, key=lambda nm: float(per[nm]["disk_margin_alpha"]))
    w = per[worst]
    head = (f"worst joint {worst}: disk gain margin ±{float(w['disk_gain_margin_upper_db']):.3g} dB, disk phase "
            f"margin {float(w['disk_phase_margin_deg']):.3g}°, delay margin {float(w['delay_margin_s']) * 1e3:.4g} ms "
            f"(at t = {float(w['t_s']):.3g} s)")
    ml = margins["multiloop"]
    head += (f"; all joints at once: ±{float(ml['disk_gain_margin_upper_db']):.3g} dB, "
             f"{float(ml['disk_phase_margin_deg']):.3g}°, delay {float(ml['delay_margin_s']) * 1e3:.4g} ms; latency "
             f"{lat * 1e3:.4g} ms")
    if not margins["stable"]:
        bad = [p["t_s"] for p in margins["points"] if not p["stable"]]
        return False, (f"the linearized loop is unstable (spectral radius {float(margins['spectral_radius']):.6g}) "
                       f"at t = {', '.join(f'{t:.3g}' for t in bad)} s; " + head + tail)
    misses = []
    items = [(f"joint {nm}", per[nm]) for nm in per] + ([("all joints at once", ml)] if multiloop else [])
    for label, rec in items:
        if float(rec["disk_gain_margin_upper_db"]) < min_gain_db:
            misses.append(f"{label}: disk gain margin ±{float(rec['disk_gain_margin_upper_db']):.3g} dB < "
                          f"±{min_gain_db:g} dB")
        if float(rec["disk_phase_margin_deg"]) < min_phase_deg:
            misses.append(f"{label}: disk phase margin {float(rec['disk_phase_margin_deg']):.3g}° < "
                          f"{min_phase_deg:g}°")
        if not float(rec["delay_margin_s"]) > need_delay:
            misses.append(f"{label}: delay margin {float(rec['delay_margin_s']) * 1e3:.4g} ms <= "
                          f"{need_delay * 1e3:.4g} ms ({delay_over_latency:g} x the latency)")
    if misses:
        return False, "; ".join(misses) + ". " + head + tail
    return True, head
