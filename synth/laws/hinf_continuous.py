r"""Continuous-time nonlinear H-infinity tracking law (seed 000's Section 6 comparison).

Seed 000 (000_25ec0fb1e5f90452.txt, Section 6) compares its discrete law
with the continuous-time controller of Chavez-Guzman, Aguilar-Bustos &
Merida-Rubio (2015), "Analysis and synthesis of global nonlinear H-infinity
controller for robot manipulators", Math. Probl. Eng. 2015, 410873. Its
equations are not in seed 000 and we could not find their text (only the
abstract: a global nonlinear H-infinity *regulator* with gravity
compensation, certified by a strict Lyapunov function satisfying the HJI
inequality). The regulator of that cited form is the family
``hinf_pd_gravity`` (design ``arm3_hinf_pd_gravity``); this module is the
second comparison beside it, a standard continuous-time nonlinear
H-infinity robot tracking law (computed torque):
the storage-function (passivity-based) design in the line of Chen, Lee &
Feng (1994, Int. J. Control 59(2)) and Park & Chung (2000, IEEE T-RA
16(6)). The law and its certificate are derived here, not copied:

Plant ``M(q) qdd + C(q, v) v + G(q) = tau + w``. With ``e = q - q_d``,
``s = de + Lam e``, ``v_r = v_d - Lam e``, ``a_r = a_d - Lam de``::

    tau = M(q) (a_r - k_s s) + C(q, v) v_r + G(q) - kappa s,
    kappa = 1 / (2 gamma^2) + rho^2 / 2.

Closed loop: ``M ds = -(C + k_s M + kappa I) s + w``. With the storage
``V = 1/2 s' M s`` and ``dM/dt = C + C'`` (skew-symmetry)::

    dV/dt = -k_s s'Ms - kappa |s|^2 + s'w
          <= -k_s s'Ms - kappa |s|^2 + |s|^2 / (2 gamma^2) + gamma^2 |w|^2 / 2,

so ``dV/dt + |z|^2 / 2 - gamma^2 |w|^2 / 2 <= -k_s s'Ms <= 0`` for the
penalised output ``z = rho s``: the HJI inequality holds globally and the
L2 gain from the disturbance torque w to z is at most gamma. On s = 0,
``de = -Lam e`` converges exponentially.

It is a continuous-time law: here it is sampled at the same rate as the
discrete law and held (zero-order hold) by the same harness, as seed 000
runs both against the same continuous plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from plants.reference import PinocchioDynamics

from synth.errors import DesignError
from synth.law import Law, make_step, robot_signal_names
from synth.options import RATE_HZ, Option, Schema

SOURCE = ("continuous-time nonlinear H-infinity tracking law (storage V = s'Ms/2; family of Chen, Lee & Feng "
          "1994 and Park & Chung 2000); seed 000 Section 6's second comparison, beside the cited regulator form "
          "(synth/laws/hinf_pd_gravity.py)")

#: every default is OUR choice (seed 000 gives no gains for the comparison law)
OPTIONS = Schema(
    "law family 'hinf_continuous'",
    Option("gamma", None, "-", "L2-gain bound from the disturbance torque to z = rho s. Unset: 3.2 (the level "
           "of seed 000 Sec. 5's discrete design) when its share 1/(2 gamma^2) of kappa fits 3/4 of the robot's "
           "budget kappa_cap = m_light w_est / 2, else sqrt(2 / (3 kappa_cap)) (default_weights)", low=0.0,
           low_open=True),
    Option("rho", None, "N m s/rad", "weight of s in the penalised output z = rho s. Unset: min(0.1, "
           "sqrt(kappa_cap / 2)), rho^2/2 at most a quarter of kappa_cap (default_weights; 0.1 ours: small, so "
           "kappa does not dominate light joints)", low=0.0, low_open=True),
    Option("lam", 10.0, "1/s", "sliding-surface gain Lambda: e converges like exp(-lam t) on s = 0 (ours)",
           low=0.0, low_open=True),
    Option("k_s", 20.0, "1/s", "s converges like exp(-k_s t), M-scaled gain (ours)", low=0.0, low_open=True),
)

#: (lam + k_s) / rate_hz above this and the sampled law no longer behaves like
#: the continuous one (ours: forward-Euler-like stability of the fastest mode
#: needs lam/rate, k_s/rate well below 1; 0.5 keeps >= 2 samples per time constant)
MAX_GAIN_PER_SAMPLE = 0.5


#: the seed-level gamma and our output weight: the defaults where the robot's budget admits them
GAMMA_SEED, RHO_CAP = 3.2, 0.1
#: the default board's velocity filter corner is rate_hz / this (verify.board.table.DEFAULT_CUTOFF_DIVISOR, restated:
#: synth does not import verify)
ESTIMATOR_CUTOFF_DIVISOR = 20.0
#: seeded configurations over the joint box at which the lightest inertia is sampled (ours)
LIGHT_SAMPLES = 400


def lightest_inertia(plant, *, samples: int = LIGHT_SAMPLES, seed: int = 0) -> float:
    """m_light: the smallest inertia a joint sees with the others free, ``min_q min_j 1 / (M(q)^-1)_jj``, over the
    middle of the joint box and seeded random configurations of it (kg m^2, or kg for a prismatic joint)."""
    from plants.model import configuration_box

    lo, hi = configuration_box(plant)
    qs = np.vstack([0.5 * (lo + hi), np.random.default_rng(seed).uniform(lo, hi, (samples, plant.nq))])
    n = plant.nq
    Ms = np.array(plant.mass_matrix.map(len(qs))(qs.T), dtype=float).reshape(n, len(qs), n).transpose(1, 0, 2)
    return float(1.0 / np.max(np.diagonal(np.linalg.inv(Ms), axis1=1, axis2=2)))


def default_weights(m_light: float, rate_hz: float, *, gamma=None, rho=None) -> tuple:
    """``(gamma, rho, kappa_cap)``: the damping floor ``kappa = 1/(2 gamma^2) + rho^2/2`` within the lightest joint's
    budget.

    kappa is added to every joint whatever its inertia, so on the lightest
    joint it is the pole ``kappa / m_light``; its budget is ``kappa_cap =
    m_light w_est / 2``, half the corner ``w_est = 2 pi rate_hz /
    ESTIMATOR_CUTOFF_DIVISOR`` of the board's velocity filter. Unset, gamma
    is GAMMA_SEED when ``1/(2 GAMMA_SEED^2) <= 3/4 kappa_cap``, else
    ``sqrt(2 / (3 kappa_cap))``; rho is ``min(RHO_CAP, sqrt(kappa_cap / 2))``.
    Given values are kept.
    """
    kappa_cap = 0.5 * m_light * 2.0 * np.pi * rate_hz / ESTIMATOR_CUTOFF_DIVISOR
    if gamma is None:
        gamma = GAMMA_SEED if 1.0 / (2.0 * GAMMA_SEED ** 2) <= 0.75 * kappa_cap else float(np.sqrt(2.0 / (3.0 * kappa_cap)))
    if rho is None:
        rho = float(min(RHO_CAP, np.sqrt(0.5 * kappa_cap)))
    return float(gamma), float(rho), float(kappa_cap)


@dataclass(frozen=True, eq=False)
class HinfContinuousDesign:
    """Gains of the continuous-time comparison law."""

    plant: object
    rate_hz: float
    gamma: float
    rho: float
    lam: float
    k_s: float

    @property
    def kappa(self) -> float:
        return 1.0 / (2.0 * self.gamma**2) + self.rho**2 / 2.0

    def summary(self) -> dict:
        return {"rate_hz": self.rate_hz, "gamma": self.gamma, "rho": self.rho, "lam": self.lam,
                "k_s": self.k_s, "kappa": self.kappa}

    def report_lines(self) -> list[str]:
        return [
            f"Comparison law: {SOURCE}.",
            "",
            "τ = M(q)(a_d − Λ ė − k_s s) + C(q, q̇)(q̇_d − Λ e) + G(q) − κ s, s = ė + Λ e, "
            "κ = 1/(2γ²) + ρ²/2 (L2 gain from the disturbance torque to ρ s at most γ).",
            "",
            f"γ = {self.gamma:g}, ρ = {self.rho:g}, Λ = {self.lam:g} I 1/s, k_s = {self.k_s:g} 1/s, "
            f"κ = {self.kappa:.4g}; all our choice (seed 000 gives no gains for it), sampled at "
            f"{self.rate_hz:g} Hz with a zero-order hold.",
        ]


def design(plant, *, rate_hz: float, **options) -> HinfContinuousDesign:
    """Gains of the continuous-time H-infinity tracking law.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    rate_hz : float
        Sampling rate of the emulation (Hz).
    **options
        gamma, rho, lam, k_s: see :data:`OPTIONS` and the module docstring.

    Raises
    ------
    synth.options.OptionError
        Unknown option or a value that is not a positive number.
    DesignError
        If the sampled emulation is certainly too slow for the gains
        (``(lam + k_s) / rate_hz > MAX_GAIN_PER_SAMPLE``): raise rate_hz or
        lower the gains.
    """
    rate_hz = RATE_HZ.check(rate_hz)
    vals = OPTIONS.validate(options)
    per_sample = (vals["lam"] + vals["k_s"]) / rate_hz
    if per_sample > MAX_GAIN_PER_SAMPLE:
        raise DesignError(f"hinf_continuous: (lam + k_s) / rate_hz = {per_sample:.3g} > {MAX_GAIN_PER_SAMPLE:g}: "
                          "the sampled law would not behave like the continuous one; raise rate_hz "
                          "or lower lam, k_s")
    if vals["gamma"] is None or vals["rho"] is None:  # derived from the lightest joint and the rate
        vals["gamma"], vals["rho"], _ = default_weights(lightest_inertia(plant), rate_hz, gamma=vals["gamma"],
                                                        rho=vals["rho"])
    return HinfContinuousDesign(plant=plant, rate_hz=rate_hz, **vals)


def law(design: HinfContinuousDesign) -> Law:
    """The law as a fixed-rate step; x = [q, v], r = [q_d, v_d, a_d], no internal state.

    No certificate (``Law.certificate`` is None): the HJI inequality of the
    storage ``V = s'Ms/2`` holds globally (skew-symmetry only, no model
    bound, no state region), so there is no region to leave; and V's
    decrease over one sample depends on the disturbance w of that sample,
    which (x, r, z) does not contain. What the proof assumes of a run (the
    torque unclipped, applied at every instant, the model's plant) is
    ``Law.premises`` (:func:`premises`), checked by verify.

    The model terms ``M(q) alpha + C(q, v) v_r + G(q)`` are one two-velocity
    RNEA pass (:attr:`plants.RigidBodyPlant.inverse_dynamics_two_velocity`):
    its C is the Christoffel matrix, the factorisation the storage argument
    needs (``dM/dt = C + C'``), not merely one with the right ``C v``. The
    numpy step keeps Pinocchio's matrices (crba, computeCoriolisMatrix).
    """
    plant = design.plant
    n = plant.nq
    lam, ks, kappa = design.lam, design.k_s, design.kappa
    x = ca.SX.sym("x", 2 * n)
    r = ca.SX.sym("r", 3 * n)
    z = ca.SX.sym("z", 0)
    q, v = x[:n], x[n:]
    qd, vd, ad = r[:n], r[n:2 * n], r[2 * n:]
    e, de = q - qd, v - vd
    s = de + lam * e
    vr = vd - lam * e
    alpha = ad - lam * de - ks * s
    # M alpha + C(q, v) v_r + G in one O(n) pass: the two-velocity RNEA, whose C is the Christoffel
    # matrix (plants.rbd.rnea), so dM/dt = C + C' and the storage argument above holds as derived
    tau = plant.inverse_dynamics_two_velocity(q, v, vr, alpha) - kappa * s
    step = make_step("hinf_continuous", x, r, z, tau, z)

    dyn = PinocchioDynamics(plant)

    def numpy_step(x, r, z):
        x, r = np.asarray(x, float), np.asarray(r, float)
        q, v = x[:n], x[n:]
        qd, vd, ad = r[:n], r[n:2 * n], r[2 * n:]
        e, de = q - qd, v - vd
        s = de + lam * e
        tau = dyn.M(q) @ (ad - lam * de - ks * s) + dyn.C(q, v) @ (vd - lam * e) + dyn.g(q) - kappa * s
        return tau, np.zeros(0)

    names = plant.joint_names
    return Law(
        name="hinf_continuous", step=step, numpy_step=numpy_step, z0=np.zeros(0),
        u_min=-plant.tau_max, u_max=plant.tau_max, period=1.0 / design.rate_hz,
        **robot_signal_names(names),
        source=SOURCE, premises=premises(design, x, r, z, tau))


def premises(design: HinfContinuousDesign, x, r, z, tau_law) -> tuple:
    """What the storage argument of the module docstring needs, as :class:`synth.premises.Premise` values.

    The dissipation inequality holds for any torque w that enters the model's closed loop; the claim
    that w is the experiment's disturbance torque needs the rest of that loop to be the proof's: kappa =
    1/(2 gamma^2) + rho^2/2 (design), the computed torque applied unclipped, applied at every instant (a
    continuous-time law: a zero-order hold, like a model error, adds a state-dependent torque to w that
    the L2 bound does not treat), and the plant's M, C, G in the law (the model).
    """
    from synth.premises import Premise, continuous_law, unclipped

    need = 1.0 / (2.0 * design.gamma ** 2) + design.rho ** 2 / 2.0
    return (
        # kappa is this sum by definition (HinfContinuousDesign.kappa): 0 by construction, stated for the report
        Premise("hji", "HJI inequality of V = s'Ms/2", "kappa >= 1/(2 gamma^2) + rho^2/2", "design", bound=0.0,
                value=need - design.kappa, unit="N m s/rad (1/(2 gamma^2) + rho^2/2 - kappa)"),
        unclipped("hinf_continuous", x, r, z, tau_law, design.plant.tau_max,
                  statement="|tau_law(x(t), r(t))| <= tau_max at every instant"),
        continuous_law("hinf_continuous", x, r, z, tau_law,
                       then="the sampled (held) law's tracking and disturbance rejection were shown by simulation"),
        Premise("model", "the plant is the model", "M, C, G of the plant are the law's (a model error enters w as a "
                "function of the state, which the L2 bound does not treat)", "model",
                then="the drawn plants' runs were shown by simulation"),
    )
