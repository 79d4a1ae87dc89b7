"""A model-based observer of the joint state, designed with the law and generated like it.

The board measures the joint angles only (12-bit counts); the law needs
``x = [q, v]``. This observer predicts the state with the robot's own
discretized dynamics and the torque the board actually applied, corrects
the prediction with the measured angles by a steady-state Kalman gain, and
hands the law the state predicted to the instant its torque lands::

    prior  = Φ(x̂(k-1); τ_a over [0, L), τ_b over [L, T))        the last period
    x̂(k)   = prior + K (q_meas(k) - prior_q)                     the correction
    x_law  = Φ(x̂(k); τ_b over [0, L))[q, v]                       to the landing instant

``x̂ = [q̂, v̂]`` or, with ``disturbance``, ``[q̂, v̂, d̂]``: an integrating
torque disturbance d̂ (constant over a prediction) added to the applied
torque. Φ integrates ``q̇ = v``, ``v̇ = M(q)^-1 (τ + d - C(q, v) v - g(q))``
(the articulated-body algorithm: :attr:`plants.RigidBodyPlant.forward_dynamics`,
O(n)) with one classical RK4 step per piece of constant torque (one explicit
Euler step for a piece shorter than :data:`EULER_BELOW` of the period).
L is the output latency: ``next_tick`` writes the duty a full period after
the sample (L = T: τ_a = u(k-2) held over the whole last period, τ_b = u(k-1)
over the next), ``end_of_step`` as soon as the step ends (L = the step's
time). τ_a, τ_b are the torques the pins carried (after saturation and PWM
quantization: the board computes them from the duty it wrote), so the
prediction sees a saturated loop as it is.

The gain K is the steady-state Kalman filter gain of the prediction map
linearized at an operating point of the reference (``A = ∂Φ/∂x̂``, ``B =
∂Φ/∂τ``): the a-priori covariance P solves the filter DARE ``P = A P A' -
A P C' (C P C' + R)^-1 C P A' + Q`` (:func:`synth.solvers.dare.solve` on the
dual pair ``(A', C')``), ``K = P C' (C P C' + R)^-1``. R is one count's
quantization noise ``Δ²/12`` per joint (Widrow & Kollár, *Quantization
Noise*, 2008); Q is a torque noise of RMS ``torque_noise`` per joint
entering as the torque does (``B σ² B'``) plus, with the disturbance state,
a random walk of ``disturbance_noise`` per sqrt(s) on d̂. A larger torque
noise makes the observer faster (the loop at the plant input recovers the
ideal-state loop's margins: loop transfer recovery, Doyle & Stein, IEEE TAC
26(1), 1981) and lets more count noise into v̂: the tuning of the board's
loop chooses it against the gates. Anchors: python-control's ``dlqe`` (its
gain is ``A K``, the predictor form), MATLAB's ``kalman``.

The observer is handed on as a :class:`synth.law.Law` (x = [q_meas, τ_a,
τ_b, first], no r, z = x̂, u = x_law), so that codegen prints it with the
law's printer and wrapper and verify checks it as it checks a law: its
numpy twin (:meth:`Observer.numpy_step`, Pinocchio's ABA: the independent
path), the per-sample float32 bound, firmware in the loop, the budgets.
``first = 1`` at the first sample starts it at ``[q_meas, 0, 0]``.

The observer carries the nominal model; the plants it meets in a campaign
do not (drawn masses, frictions, offsets), which is what tests it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from synth.errors import DesignError
from synth.law import Law
from synth.solvers import dare

__all__ = ["EULER_BELOW", "ObserverDesign", "design", "law", "numpy_step"]

#: a piece of constant torque shorter than this fraction of the period is integrated by one explicit Euler
#: step instead of RK4: over a step's latency (~1 % of the period here) Euler's local error (h²/2 |ȧ|)
#: is far below one count, and it saves three ABA evaluations per piece (ours)
EULER_BELOW = 0.1
#: the observer's state range, as the wrapper guards it: q̂ within the joint range widened by this
#: fraction of it on each side, v̂ within this many times the joint's velocity limit (or
#: :data:`V_BOUND_NO_LIMIT` rad/s without one), d̂ within this many times the effort limit (ours: far
#: outside anything a working observer reaches, inside float32; a z outside is a fault, refused)
Q_RANGE_WIDEN = 0.5
V_BOUND_FACTOR = 10.0
V_BOUND_NO_LIMIT = 1e3
D_BOUND_FACTOR = 10.0


@dataclass(frozen=True, eq=False)
class ObserverDesign:
    """The observer's numbers: model, timing, noise, the linearization and the Kalman gain.

    Attributes
    ----------
    plant : plants.RigidBodyPlant
        The nominal model the observer predicts with.
    period : float
        T (s).
    latency_s : float
        L, 0 < L <= T: when the duty computed at a sample reaches the pins (module docstring).
    rad_per_count : numpy.ndarray
        Δ per joint (rad): the measurement noise is Δ²/12.
    torque_noise : numpy.ndarray
        RMS of the torque the model does not know, per joint (N m).
    disturbance : bool
        Whether x̂ has the integrating disturbance-torque state d̂.
    disturbance_noise : numpy.ndarray
        Random walk of d̂ per joint (N m per sqrt(s)); zeros without d̂.
    operating_point : tuple of numpy.ndarray
        (q, v, tau) the gain was designed at.
    A, B, C, Q, R : numpy.ndarray
        The linearized prediction over one period and the noise weights.
    P : numpy.ndarray
        The a-priori error covariance (filter DARE).
    gain : numpy.ndarray
        K, (nz, n): the correction ``x̂ = prior + K (q - prior_q)``.
    error_rms : dict
        Predicted steady-state RMS estimation errors (after the correction) of q̂ and v̂ per joint.
    dare_checks : dict
        The DARE's residuals and cross-check (:meth:`synth.solvers.dare.DareSolution.checks`).
    notes : tuple of str
    """

    plant: object
    period: float
    latency_s: float
    rad_per_count: np.ndarray
    torque_noise: np.ndarray
    disturbance: bool
    disturbance_noise: np.ndarray
    operating_point: tuple
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    gain: np.ndarray
    error_rms: dict
    dare_checks: dict
    notes: tuple = field(default_factory=tuple)

    @property
    def nq(self) -> int:
        return self.plant.nq

    @property
    def nz(self) -> int:
        return (3 if self.disturbance else 2) * self.plant.nq

    @property
    def pieces(self) -> tuple:
        """The pieces of constant torque over the last period: ``((τ_a, L), (τ_b, T - L))``, empty ones left out."""
        L, T = self.latency_s, self.period
        return tuple(p for p in (("a", L), ("b", T - L)) if p[1] > 1e-12 * T)

    def summary(self) -> dict:
        """JSON-able figures (metrics.json, the report)."""
        q0, v0, tau0 = self.operating_point
        return {"kind": "observer", "period_s": self.period, "latency_s": self.latency_s,
                "disturbance_state": self.disturbance, "torque_noise_nm": self.torque_noise.tolist(),
                "disturbance_noise": self.disturbance_noise.tolist(),
                "measurement_noise_rad": (np.abs(self.rad_per_count) / np.sqrt(12.0)).tolist(),
                "operating_point": {"q": q0.tolist(), "v": v0.tolist(), "tau": tau0.tolist()},
                "gain": self.gain.tolist(), "error_rms": self.error_rms, "dare": self.dare_checks,
                "integrator": {p: ("rk4" if h >= EULER_BELOW * self.period else "euler") for p, h in self.pieces}}


# ------------------------------------------------------------------------------------------------
# The prediction, once in CasADi (the generated path) and once in numpy on Pinocchio (the twin)

def _integrate(rate, s, h, *, rk4: bool):
    """One step of length h of ``ṡ = rate(s)``: classical RK4, or explicit Euler."""
    if not rk4:
        return s + h * rate(s)
    k1 = rate(s)
    k2 = rate(s + 0.5 * h * k1)
    k3 = rate(s + 0.5 * h * k2)
    k4 = rate(s + h * k3)
    return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _rate(aba, n, nd, tau, cat, zeros):
    """``ṡ`` of s = [q, v, (d)] under the held torque tau: [v, ABA(q, v, tau + d), (0)]."""
    def rate(s):
        q, v = s[:n], s[n:2 * n]
        d = s[2 * n:2 * n + nd] if nd else 0.0
        return cat([v, aba(q, v, tau + d)] + ([zeros(nd)] if nd else []))
    return rate


def _propagate(od: ObserverDesign, s, taus: dict, aba, cat, zeros):
    """s over the last period: each piece of constant torque (``od.pieces``) integrated in turn."""
    n, nd = od.nq, od.nz - 2 * od.nq
    for which, h in od.pieces:
        s = _integrate(_rate(aba, n, nd, taus[which], cat, zeros), s, h, rk4=h >= EULER_BELOW * od.period)
    return s


def _lead(od: ObserverDesign, s, tau, aba, cat, zeros):
    """s predicted over the latency L under tau: the state the torque computed now meets."""
    n, nd = od.nq, od.nz - 2 * od.nq
    L = od.latency_s
    return _integrate(_rate(aba, n, nd, tau, cat, zeros), s, L, rk4=L >= EULER_BELOW * od.period)


def _casadi_cat(parts):
    return ca.vertcat(*parts)


def casadi_step(od: ObserverDesign) -> ca.Function:
    """The observer's step ``(x = [q_meas, τ_a, τ_b, first], r = [], z = x̂) -> (x_law, x̂_next)`` in SX."""
    n, nz = od.nq, od.nz
    fd = od.plant.forward_dynamics
    x, r, z = ca.SX.sym("x", 3 * n + 1), ca.SX.sym("r", 0), ca.SX.sym("z", nz)
    qm, ta, tb, first = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n]
    zeros = lambda k: ca.SX.zeros(k)  # noqa: E731
    prior = _propagate(od, z, {"a": ta, "b": tb}, fd, _casadi_cat, zeros)
    start = ca.vertcat(qm, ca.SX.zeros(nz - n))
    prior = ca.if_else(first > 0.5, start, prior)
    post = prior + ca.mtimes(ca.DM(od.gain), qm - prior[:n])
    x_law = _lead(od, post, tb, fd, _casadi_cat, zeros)[:2 * n]
    return ca.Function("observer", [x, r, z], [x_law, post], ["x", "r", "z"], ["u", "z_next"])


def numpy_step(od: ObserverDesign, dyn):
    """The observer's step in numpy on Pinocchio's ABA (``dyn``: :class:`plants.reference.PinocchioDynamics`)."""
    n, nz = od.nq, od.nz
    K = np.asarray(od.gain, float)

    def step(x, r, z):
        x = np.asarray(x, float).reshape(3 * n + 1)
        z = np.asarray(z, float).reshape(nz)
        qm, ta, tb, first = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n]
        if first > 0.5:
            prior = np.concatenate([qm, np.zeros(nz - n)])
        else:
            prior = _propagate(od, z, {"a": ta, "b": tb}, dyn.aba, np.concatenate, np.zeros)
        post = prior + K @ (qm - prior[:n])
        return _lead(od, post, tb, dyn.aba, np.concatenate, np.zeros)[:2 * n], post

    return step


# ------------------------------------------------------------------------------------------------
# Design

def _linearization(od_stub: ObserverDesign, q0, v0, tau0):
    """``(A, B)`` of the prediction over one period at (q0, v0, d = 0) with both pieces at tau0: CasADi Jacobians."""
    n, nz = od_stub.nq, od_stub.nz
    fd = od_stub.plant.forward_dynamics
    s, tau = ca.SX.sym("s", nz), ca.SX.sym("tau", n)
    zeros = lambda k: ca.SX.zeros(k)  # noqa: E731
    nxt = _propagate(od_stub, s, {"a": tau, "b": tau}, fd, _casadi_cat, zeros)
    f = ca.Function("obs_lin", [s, tau], [ca.jacobian(nxt, s), ca.jacobian(nxt, tau)])
    s0 = np.concatenate([q0, v0, np.zeros(nz - 2 * n)])
    A, B = (np.array(m, float) for m in f(s0, tau0))
    return A, B


def design(plant, *, period: float, latency_s: float, rad_per_count, torque_noise, disturbance: bool = False,
           disturbance_noise=None, operating_point) -> ObserverDesign:
    """Design the observer: linearize the prediction at ``operating_point`` and solve the filter DARE.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    period : float
        The loop period T (s).
    latency_s : float
        When the duty reaches the pins after its sample, 0 < L <= T (T: ``next_tick``).
    rad_per_count : array_like
        Δ per joint (rad per ADC count).
    torque_noise : array_like
        RMS of the unmodelled torque per joint (N m), > 0.
    disturbance : bool
        Add the integrating disturbance-torque state d̂.
    disturbance_noise : array_like, optional
        Random walk of d̂ (N m per sqrt(s)) per joint; with ``disturbance``, > 0 (default: ``torque_noise``
        per sqrt(s)).
    operating_point : tuple of array_like
        (q, v, tau): a point of the reference and the torque that holds its acceleration.

    Raises
    ------
    ValueError
        A bad number (non-positive period or noise, a latency outside (0, T]).
    synth.errors.DesignError
        The filter DARE has no reliable stabilizing solution (names the fix).
    """
    n = plant.nq
    T = float(period)
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"observer: period must be > 0 s, got {period!r}")
    L = float(latency_s)
    if not (0.0 < L <= T * (1 + 1e-12)):
        raise ValueError(f"observer: latency {latency_s!r} s must be in (0, T = {T:g} s]")
    L = min(L, T)
    d = np.abs(np.asarray(rad_per_count, float).reshape(n))
    sig = np.broadcast_to(np.asarray(torque_noise, float), (n,)).copy()
    if not (np.all(np.isfinite(d)) and np.all(d > 0)):
        raise ValueError(f"observer: rad_per_count must be positive, got {d.tolist()}")
    if not (np.all(np.isfinite(sig)) and np.all(sig > 0)):
        raise ValueError(f"observer: torque_noise must be positive N m per joint, got {sig.tolist()}")
    if disturbance:
        sd = sig.copy() if disturbance_noise is None else \
            np.broadcast_to(np.asarray(disturbance_noise, float), (n,)).copy()
        if not (np.all(np.isfinite(sd)) and np.all(sd > 0)):
            raise ValueError(f"observer: disturbance_noise must be positive, got {sd.tolist()}")
    else:
        sd = np.zeros(n)
    q0, v0, tau0 = (np.asarray(a, float).reshape(n) for a in operating_point)
    empty = np.zeros((0, 0))
    stub = ObserverDesign(plant=plant, period=T, latency_s=L, rad_per_count=d, torque_noise=sig,
                          disturbance=bool(disturbance), disturbance_noise=sd, operating_point=(q0, v0, tau0),
                          A=empty, B=empty, C=empty, Q=empty, R=empty, P=empty, gain=empty, error_rms={},
                          dare_checks={})
    nz = stub.nz
    A, B = _linearization(stub, q0, v0, tau0)
    C = np.zeros((n, nz))
    C[:, :n] = np.eye(n)
    Q = B @ np.diag(sig ** 2) @ B.T
    if disturbance:
        Q[2 * n:, 2 * n:] += np.diag(sd ** 2 * T)
    Q = 0.5 * (Q + Q.T)
    R = np.diag(d ** 2 / 12.0)
    what = "observer's filter DARE (steady-state Kalman gain of the prediction over one period)"
    sol = dare.solve(A.T, C.T, Q, R, what=what,
                     fix="raise [board] observer_torque_noise (the model is then trusted less), or check the "
                         "calibration's rad per count")
    P = sol.K
    S = C @ P @ C.T + R
    K = np.linalg.solve(S, C @ P).T
    post = (np.eye(nz) - K @ C) @ P
    err = {"q_rad": np.sqrt(np.maximum(np.diag(post)[:n], 0)).tolist(),
           "v_rad_s": np.sqrt(np.maximum(np.diag(post)[n:2 * n], 0)).tolist()}
    rho = float(np.max(np.abs(np.linalg.eigvals((np.eye(nz) - K @ C) @ A))))
    if not rho < 1.0:
        raise DesignError(f"{what}: the error dynamics are not stable (spectral radius {rho:.6f}); raise [board] "
                          "observer_torque_noise")
    notes = (f"Observer: the robot's model (ABA) predicted over each period with the torque the pins carried "
             f"({', '.join(f'{p} {h * 1e3:.4g} ms' for p, h in stub.pieces)}), corrected by the steady-state Kalman "
             f"gain (measurement noise one count's Δ²/12, torque noise {np.round(sig, 4).tolist()} N m"
             + (f", disturbance state with random walk {np.round(sd, 4).tolist()} N m/√s" if disturbance else "")
             + f"), predicted {L * 1e3:.4g} ms ahead to when the torque lands; error dynamics' spectral radius "
             f"{rho:.4f}; predicted RMS errors q {np.round(err['q_rad'], 6).tolist()} rad, v "
             f"{np.round(err['v_rad_s'], 4).tolist()} rad/s.",)
    return ObserverDesign(plant=plant, period=T, latency_s=L, rad_per_count=d, torque_noise=sig,
                          disturbance=bool(disturbance), disturbance_noise=sd, operating_point=(q0, v0, tau0),
                          A=A, B=B, C=C, Q=Q, R=R, P=P, gain=K, error_rms=err, dare_checks=sol.checks("observer_dare"),
                          notes=notes)


def law(od: ObserverDesign) -> Law:
    """The observer as a :class:`synth.law.Law`: printed, wrapped and verified as a law is.

    x = [q_meas, τ_a, τ_b, first] (3 n + 1), r empty, z = x̂, u = x_law = [q, v] at the landing instant.
    Its output limits and state range are wide guards (:data:`Q_RANGE_WIDEN`, :data:`V_BOUND_FACTOR`,
    :data:`D_BOUND_FACTOR`): an observer past them has lost the robot, and the wrapper says so.
    """
    from plants.reference import PinocchioDynamics

    plant = od.plant
    n, nz = od.nq, od.nz
    names = tuple(plant.joint_names)
    q_lo, q_hi = np.asarray(plant.q_min, float), np.asarray(plant.q_max, float)
    span = np.where(np.isfinite(q_hi - q_lo), q_hi - q_lo, 2 * np.pi)
    q_lo = np.where(np.isfinite(q_lo), q_lo, -np.pi) - Q_RANGE_WIDEN * span
    q_hi = np.where(np.isfinite(q_hi), q_hi, np.pi) + Q_RANGE_WIDEN * span
    v_max = np.asarray(plant.v_max, float)
    v_b = np.where(np.isfinite(v_max), V_BOUND_FACTOR * v_max, V_BOUND_NO_LIMIT)
    tau_max = np.asarray(plant.tau_max, float)
    d_b = np.where(np.isfinite(tau_max), D_BOUND_FACTOR * tau_max, 1e6)
    z_min = np.concatenate([q_lo, -v_b] + ([-d_b] if od.disturbance else []))
    z_max = np.concatenate([q_hi, v_b] + ([d_b] if od.disturbance else []))
    mid = 0.5 * (q_lo + q_hi)
    z0 = np.concatenate([mid, np.zeros(nz - n)])
    return Law(name=f"observer_{plant.name}", step=casadi_step(od), numpy_step=numpy_step(od, PinocchioDynamics(plant)),
               z0=z0, u_min=z_min[:2 * n], u_max=z_max[:2 * n], period=od.period, u_safe=z0[:2 * n],
               z_min=z_min, z_max=z_max,
               x_names=tuple(f"qm_{j}" for j in names) + tuple(f"tau_a_{j}" for j in names)
               + tuple(f"tau_b_{j}" for j in names) + ("first",),
               z_names=tuple(f"qhat_{j}" for j in names) + tuple(f"vhat_{j}" for j in names)
               + (tuple(f"dhat_{j}" for j in names) if od.disturbance else ()),
               u_names=tuple(f"q_{j}" for j in names) + tuple(f"v_{j}" for j in names),
               source="synth.observer (steady-state Kalman filter on the robot's discretized dynamics)",
               extra={"observer": od.summary()})
