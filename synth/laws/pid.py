"""Per-joint PID baseline (the comparison controller of seed 003).

Seed 003 (``003_f14b4773b26e8d85.txt``, Section IV) compares its law with
"a classical PID controller" but gives neither its form nor its gains.
Ours, documented:

    e = q_d - q,  e_dot = v_d - v,
    u = Kp e + Ki z + Kd e_dot           (z = integral of e, the Law's state)

no model feedforward, no gravity compensation (a classical PID; the
integral removes the gravity offset).

Tuning (ours): with ``G`` the inertia at ``q_mid`` (the middle of the joint
ranges), the closed-loop polynomial ``G s^3 + Kd s^2 + Kp s + Ki`` is placed
at ``G (s + omega)^3``: ``Kd = 3 omega G``, ``Kp = 3 omega^2 G``,
``Ki = omega^3 G``. Option ``gain_shape``: ``"inertia_matrix"`` (the default)
takes ``G = M(q_mid)``, so that linearised at q_mid every mode of the loop
``M s^3 + Kd s^2 + Kp s + Ki`` has the triple pole at omega, coupling
included (a robot whose joint axes line up at q_mid, as a Panda's first and
third at q2 = 0, has a mode 231 times faster than omega under per-joint
gains); ``"joint"`` takes ``G = diag(M(q_mid))``, a PID per joint on the
inertia M_ii (the tuning of designs/biped6_pid.toml).

Anti-windup (ours): back-calculation (Astrom & Hagglund, *Advanced PID
Control*, 2006, sec. 3.5): ``z' = e + Ki^-1 (sat(u) - u) / T_t`` with the
tracking time ``T_t = sqrt(Ti Td)``, ``Ti = Kp / Ki``, ``Td = Kd / Kp``
(``= sqrt(3) / omega`` here; the gain ratios are scalars). The law knows its own limits, so it computes
``sat(u)`` itself; the integral stops growing while the output saturates.
z is integrated with forward Euler at the loop rate.

Range of z (ours, for the generated wrapper; ``Law.z_min``/``z_max``),
from the back-calculation and the error bound: with q, q_d in the joint
range and v, v_d within the velocity limits, ``|e| <= span = q_max - q_min``
and ``|e_dot| <= 2 v_max``. Write ``y = Ki z`` (torque) and let
``c = |Kp| span + 2 |Kd| v_max`` (entrywise absolute values). Where
``y_i > u_max,i + c_i`` the output i is saturated at u_max,i whatever e,
e_dot are, and ``y_i' = (Ki e)_i - (u_i - u_max,i) / Tt = omega^3 (1 -
sqrt(3)) (G e)_i - (y_i + (Kd e_dot)_i - u_max,i) / Tt < omega^3 |G|_i span
(sqrt(3) - 1) - sqrt(3) omega^3 |G|_i span < 0`` (``Kp / Tt = sqrt(3)
omega^3 G`` here): y_i returns. The same holds below ``u_min - c``, so the
loop keeps ``u_min - c <= y <= u_max + c``, and z = Ki^-1 y stays in the box
``z_c +- |Ki^-1| h`` (``z_c``, ``h`` the centre and half-widths of y's box
mapped by Ki^-1); for a diagonal Ki that is

    (u_min - c) / Ki <= z <= (u_max + c) / Ki

(the Euler step adds at most one sample's increment; the seed 003
gait of designs/biped6_pid.toml uses below 1 % of it). Note that
the settled integral at saturation, ``Ki z = u_max - (Kp - Ki Tt) e``, does
leave ``[u_min, u_max]`` for large errors: the back-calculation then
opposes the proportional term on purpose, so the narrower "integral within
the actuator range" would cut legitimate states. Without back-calculation
(``anti_windup = False``) the integral winds up without bound by design:
the range is then infinite (stated; the wrapper only keeps z finite).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from plants.model import configuration_box
from synth.options import RATE_HZ, Option, OptionError, Schema

SOURCE = ("seed 003_f14b4773b26e8d85.txt Sec. IV (PID baseline, form and gains not given); "
          "tuning and anti-windup ours (synth/laws/pid.py)")

#: options of :func:`design`
OPTIONS = Schema(
    "law family 'pid'",
    Option("omega", None, "rad/s",
           "closed-loop triple pole, (s + omega)^3 on the gain shape G at mid-range (ours; seed 003 gives no "
           "gains). Unset: min(20, w_est / sigma_max), w_est = 2 pi rate_hz / 20 the default board's velocity filter "
           "corner (verify.board) and sigma_max the largest |root| of det(M s^3 + 3 G s^2 + 3 G s + G) (M at "
           "mid-range; 1 for G = M): the coupled loop's fastest pole, omega sigma_max, stays at that corner "
           "(default_omega; 20 ours)", low=0.0, low_open=True),
    Option("gain_shape", "inertia_matrix", "-",
           "G of Kd = 3 omega G, Kp = 3 omega^2 G, Ki = omega^3 G: 'inertia_matrix' (M at mid-range: every mode of "
           "the linearised loop there has the triple pole omega, coupling included; ours) or 'joint' (its diagonal: a "
           "PID per joint on M_ii, whose coupled modes reach omega sigma_max)", kind="str",
           choices=("inertia_matrix", "joint")),
    Option("anti_windup", True, "-",
           "back-calculation anti-windup, T_t = sqrt(Ti Td) (Astrom & Hagglund 2006, sec. 3.5; ours to use it)",
           kind="bool"),
)

#: cap of the default omega (rad/s; ours: biped6_pid's value, the default before issue 22)
OMEGA_CAP = 20.0
#: the default board's velocity filter corner is rate_hz / this (verify.board.table.DEFAULT_CUTOFF_DIVISOR, restated:
#: synth does not import verify)
ESTIMATOR_CUTOFF_DIVISOR = 20.0
#: a joint's peak sag under a step of gravity torque g, before the integral takes it, is
#: 2 e^-2 g / (m omega^2) (the error of d / (m (s + omega)^3), peak at t = 2 / omega); the design refuses
#: gains whose sag at mid-range exceeds this fraction of the joint's half range (ours)
SAG_FRACTION_MAX = 0.5


def coupled_pole_ratio(M, G=None) -> float:
    """sigma_max: the closed loop's fastest pole over omega, for gains tuned on G (default D = diag(M)).

    With ``Kd = 3 omega G``, ``Kp = 3 omega^2 G``, ``Ki = omega^3 G`` the
    characteristic polynomial ``det(M s^3 + Kd s^2 + Kp s + Ki)`` becomes,
    with ``s = omega sigma``, ``omega^(3n) det(M sigma^3 + 3 G sigma^2 +
    3 G sigma + G)``: its roots are omega times those of an omega-free
    matrix polynomial. sigma_max = 1 for G = M (the triple pole, gain_shape
    "inertia_matrix") or a diagonal M; for G = diag(M), coupling (M_ii much
    above the inertia 1 / (M^-1)_ii a joint sees with the others free) makes
    it larger.
    """
    M = np.asarray(M, float)
    n = M.shape[0]
    D = np.diag(np.diag(M)) if G is None else np.asarray(G, float)
    Z, I = np.zeros((n, n)), np.eye(n)
    Minv = np.linalg.inv(M)
    companion = np.block([[Z, I, Z], [Z, Z, I], [-Minv @ D, -3 * Minv @ D, -3 * Minv @ D]])
    return float(np.abs(np.linalg.eigvals(companion)).max())


def default_omega(rate_hz: float, M, G=None) -> float:
    """``min(OMEGA_CAP, w_est / sigma_max)`` (rad/s): the coupled loop's fastest pole at the board's velocity
    filter corner ``w_est = 2 pi rate_hz / ESTIMATOR_CUTOFF_DIVISOR`` (:func:`coupled_pole_ratio`, gains on G)."""
    return float(min(OMEGA_CAP, 2.0 * np.pi * rate_hz / ESTIMATOR_CUTOFF_DIVISOR / coupled_pole_ratio(M, G)))


#: largest omega T for which the continuous-time tuning is used at the loop
#: rate (a forward-Euler integral and a ZOH add ~omega T / 2 of phase lag,
#: ~6 deg at 0.2); ours
OMEGA_T_MAX = 0.2


@dataclass(frozen=True, eq=False)
class PIDDesign:
    """Per-joint PID gains.

    Attributes
    ----------
    plant : plants.RigidBodyPlant
    period : float
    omega : float
    inertia : numpy.ndarray (n,)
        Diagonal of M at the middle of the joint ranges.
    q_mid : numpy.ndarray (n,)
        Where the gain shape G (option ``gain_shape``: M or its diagonal) is taken.
    Kp, Ki, Kd : numpy.ndarray (n, n)
        ``3 omega^2 G``, ``omega^3 G``, ``3 omega G``.
    Tt : numpy.ndarray (n,)
        Back-calculation tracking time (s); inf without anti-windup.
    anti_windup : bool
    u_min, u_max : numpy.ndarray (n,)
    options : dict
        The validated options.
    """

    plant: object
    period: float
    omega: float
    inertia: np.ndarray
    q_mid: np.ndarray
    Kp: np.ndarray
    Ki: np.ndarray
    Kd: np.ndarray
    Tt: np.ndarray
    anti_windup: bool
    u_min: np.ndarray
    u_max: np.ndarray
    options: dict = field(default_factory=dict)
    gain_shape: str = "joint"

    def _gain(self, K) -> list:
        """A gain for the summary: its diagonal for per-joint gains, the matrix's rows otherwise."""
        return np.diag(K).tolist() if self.gain_shape == "joint" else K.tolist()

    def summary(self) -> dict:
        return {"family": "pid", "rate_hz": 1.0 / self.period, "omega": self.omega, "gain_shape": self.gain_shape,
                "Kp": self._gain(self.Kp), "Ki": self._gain(self.Ki), "Kd": self._gain(self.Kd),
                "Tt": [float(t) if np.isfinite(t) else None for t in self.Tt],
                "anti_windup": self.anti_windup}

    def report_lines(self) -> list:
        names = self.plant.joint_names
        shape = ("the inertia matrix M at mid-range (Kp = 3 omega^2 M, coupling included)"
                 if self.gain_shape == "inertia_matrix" else "the inertia M_ii at mid-range, per joint")
        lines = ["### PID baseline (seed 003 Sec. IV; tuning ours)", "",
                 f"- (s + {self.omega:g})^3 on {shape}; "
                 f"back-calculation anti-windup {'on' if self.anti_windup else 'off'}.",
                 "", "| joint | M_ii (kg m^2) | Kp_ii | Ki_ii | Kd_ii |", "|---|---|---|---|---|"]
        for j, m, kp, ki, kd in zip(names, self.inertia, np.diag(self.Kp), np.diag(self.Ki), np.diag(self.Kd)):
            lines.append(f"| {j} | {m:.4g} | {kp:.4g} | {ki:.4g} | {kd:.4g} |")
        return lines


def design(plant, *, rate_hz: float, **options) -> PIDDesign:
    """Tune the PID per joint (see the module docstring).

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    rate_hz : float
        Loop rate (Hz).
    **options
        See :data:`OPTIONS`.

    Raises
    ------
    synth.options.OptionError
        Unknown options, wrong types, out-of-range values, or an omega too
        fast for the loop rate (names the key).
    """
    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    omega = opt["omega"]
    q_mid = 0.5 * np.add(*configuration_box(plant))  # a continuous joint: the middle of one turn, 0
    M_mid = np.array(plant.mass_matrix(q_mid), dtype=float)
    m = np.diag(M_mid).copy()
    G = M_mid.copy() if opt["gain_shape"] == "inertia_matrix" else np.diag(m)
    if omega is None:  # derived from the rate, the board's estimator and the coupling of M (default_omega)
        omega = default_omega(rate_hz, M_mid, G)
    if omega / rate_hz > OMEGA_T_MAX:
        raise OptionError(f"law family 'pid': option 'omega' = {omega:g} rad/s is too fast for {rate_hz:g} Hz "
                          f"(omega T = {omega / rate_hz:.3g} > {OMEGA_T_MAX:g} breaks the continuous-time tuning); "
                          "lower omega or raise rate_hz", "omega")
    Kd, Kp, Ki = 3 * omega * G, 3 * omega ** 2 * G, omega ** 3 * G
    # no gravity compensation: the gravity torque at mid-range sags each joint by up to 2 e^-2 (G^-1 g) / omega^2
    # before the integral takes it (SAG_FRACTION_MAX)
    lo, hi = configuration_box(plant)
    g_mid = np.array(plant.gravity_torque(q_mid), float).reshape(-1)
    sag = 2.0 * np.exp(-2.0) * np.abs(np.linalg.solve(G, g_mid)) / omega ** 2
    room = SAG_FRACTION_MAX * 0.5 * (hi - lo)
    if np.any(sag > room):
        j = int(np.argmax(sag / room))
        from synth.errors import DesignError

        raise DesignError(
            f"pid: joint '{plant.joint_names[j]}' would sag {sag[j]:.3g} rad under its gravity torque at mid-range "
            f"({abs(float(g_mid[j])):.3g} N m) before the integral "
            f"takes it, 2 e^-2 (G^-1 g)_j / omega^2, above {SAG_FRACTION_MAX:g} of its half range "
            f"({room[j]:.3g} rad). The limit: omega = {omega:.4g} rad/s"
            + (f", the most the coupling of M allows at {rate_hz:g} Hz (the fastest pole omega sigma_max, "
               f"sigma_max = {coupled_pole_ratio(M_mid, G):.3g}, at the board's velocity filter corner)"
               if opt["omega"] is None else "")
            + ": raise omega (and rate_hz), or use a law with gravity compensation (pd_feedforward, hinf_pd_gravity)",
            figures={"omega": omega, "sag_rad": sag.tolist(), "half_range_share_rad": room.tolist(),
                     "gravity_torque_mid": g_mid.tolist()},
            binding={"figure": f"gravity sag of joint '{plant.joint_names[j]}' (rad)", "value": float(sag[j]),
                     "bound": float(room[j]), "bound_name": f"{SAG_FRACTION_MAX:g} of its half range", "must": "below"})
    # Ti = Kp / Ki = 3 / omega, Td = Kd / Kp = 1 / omega whatever G: Tt = sqrt(Ti Td) per joint
    Tt = np.full(len(m), np.sqrt(3.0) / omega) if opt["anti_windup"] else np.full(len(m), np.inf)
    tau = np.asarray(plant.tau_max, float)
    return PIDDesign(plant=plant, period=1.0 / rate_hz, omega=omega, inertia=m, q_mid=np.asarray(q_mid, float),
                     Kp=Kp, Ki=Ki, Kd=Kd, Tt=Tt, anti_windup=opt["anti_windup"], u_min=-tau, u_max=tau,
                     options=opt, gain_shape=opt["gain_shape"])


def _z_range(d: PIDDesign):
    """(z_min, z_max) of the integral: module docstring, "Range of z"."""
    n = d.Ki.shape[0]
    if not d.anti_windup:
        return np.full(n, -np.inf), np.full(n, np.inf)
    span = np.asarray(d.plant.q_max, float) - np.asarray(d.plant.q_min, float)
    c = np.abs(d.Kp) @ span + 2.0 * np.abs(d.Kd) @ np.asarray(d.plant.v_max, float)
    y_lo, y_hi = d.u_min - c, d.u_max + c  # the box of y = Ki z
    if d.gain_shape == "joint":  # diagonal: exactly the box of z
        k = np.diag(d.Ki)
        return y_lo / k, y_hi / k
    Kinv = np.linalg.inv(d.Ki)
    centre, half = Kinv @ (0.5 * (y_lo + y_hi)), np.abs(Kinv) @ (0.5 * (y_hi - y_lo))
    return centre - half, centre + half


def law(design: PIDDesign):
    """The PID as a :class:`synth.law.Law`: x = [q, v], r = [q_d, v_d, a_d], z = integral of e.

    No certificate (``Law.certificate`` is None): the baseline is tuned, not
    proved (module docstring), so there is no region and no margin.
    """
    from synth.law import Law, make_step, robot_signal_names

    d = design
    n = d.plant.nq
    x = ca.SX.sym("x", 2 * n)
    r = ca.SX.sym("r", 3 * n)
    z = ca.SX.sym("z", n)
    e = r[:n] - x[:n]
    ed = r[n:2 * n] - x[n:]
    w = d.omega
    if d.gain_shape == "joint":  # diagonal gains: elementwise products, n multiplications each
        u = ca.DM(np.diag(d.Kp)) * e + ca.DM(np.diag(d.Ki)) * z + ca.DM(np.diag(d.Kd)) * ed
    else:
        # G = M(q_mid): u = M(q_mid) (3 w^2 e + w^3 z + 3 w e_dot) by RNEA at the constant q_mid, O(n) and no
        # matrix (the numpy step multiplies by the matrix)
        u = d.plant.mass_times(ca.DM(d.q_mid), 3 * w ** 2 * e + w ** 3 * z + 3 * w * ed)
    zdot = e
    if d.anti_windup:
        us = ca.fmin(ca.fmax(u, ca.DM(d.u_min)), ca.DM(d.u_max))
        # Ki^-1 (sat(u) - u) / Tt; Tt is one number (design)
        if d.gain_shape == "joint":
            zdot = e + (us - u) / ca.DM(np.diag(d.Ki) * d.Tt)
        else:  # M(q_mid)^-1 by the articulated-body algorithm at q_mid, O(n)
            zdot = e + d.plant.mass_inverse_times(ca.DM(d.q_mid), us - u) / (w ** 3 * d.Tt[0])
    step = make_step("pid", x, r, z, u, z + d.period * zdot)

    T = d.period
    u_min, u_max = np.asarray(d.u_min, float), np.asarray(d.u_max, float)
    if d.gain_shape == "joint":  # the diagonals, elementwise
        Kp, Ki, Kd = np.diag(d.Kp).copy(), np.diag(d.Ki).copy(), np.diag(d.Kd).copy()
        KiTt = Ki * d.Tt

        def pid_u(ev, zv, edv):
            return Kp * ev + Ki * zv + Kd * edv

        def windup(du):
            return du / KiTt
    else:  # the matrices (the generated step uses RNEA and ABA at q_mid instead)
        Kp, Ki, Kd = d.Kp, d.Ki, d.Kd
        KiTt_inv = np.linalg.inv(d.Ki) / d.Tt[0]

        def pid_u(ev, zv, edv):
            return Kp @ ev + Ki @ zv + Kd @ edv

        def windup(du):
            return KiTt_inv @ du

    def numpy_step(xv, rv, zv):
        # one line of numpy per term, constants bound once (50,000 calls a seed 003 run)
        xv, rv, zv = np.asarray(xv, float), np.asarray(rv, float), np.asarray(zv, float)
        ev = rv[:n] - xv[:n]
        edv = rv[n:2 * n] - xv[n:]
        uv = pid_u(ev, zv, edv)
        zd = ev
        if d.anti_windup:
            # np.clip(uv, u_min, u_max), as minimum(maximum(.)): the same values (NaN stays NaN)
            zd = ev + windup(np.minimum(np.maximum(uv, u_min), u_max) - uv)
        return uv, zv + T * zd

    names = d.plant.joint_names
    z_min, z_max = _z_range(d)
    return Law(name="pid", step=step, numpy_step=numpy_step, z0=np.zeros(n), u_min=d.u_min, u_max=d.u_max,
               period=d.period, z_min=z_min, z_max=z_max,
               **robot_signal_names(names),
               z_names=tuple(f"int_e_{j}" for j in names),
               source=SOURCE)


__all__ = ["OPTIONS", "PIDDesign", "SOURCE", "design", "law"]
