"""ZMP preview control on a linear single-input plant (Kajita 2003 after Katayama 1985).

Seed 001 (``001_e72d8f7b1b7b8be2.txt``), equations (7)-(9), on the
cart-table plant (6). The gains come from
:func:`synth.solvers.preview_gains.solve` (the augmented increment system,
the DARE (9) cross-checked by :mod:`synth.solvers.dare`, and the preview
gains ``G_I, G_X, G_d(1..NL)``); this module wraps them as a design and a
:class:`synth.law.Law`.

As a Law: ``x = X(k)`` (the measured plant state, ``[x, xd, xdd]`` for the
cart-table), ``r = [p_ref(k), p_ref(k+1), ..., p_ref(k+NL)]`` (the preview
window, NL + 1 values), ``z = [sum_{i<k} e(i)]`` (the error integral).

Range of z (ours, for the generated wrapper; ``Law.z_min``/``z_max``):
``|z| <= u_max / |G_I|``, the error sum whose own term ``G_I z`` in (8)
equals the input limit ``u_max`` (an integral term beyond the actuator
range is windup: Astrom & Hagglund, *Advanced PID Control*, 2006, sec.
3.5). Source: law (8) and the design's ``u_max``. At rest on a constant
reference P the sum settles at ``z = -(G_X X + sum_j G_d(j) P) / G_I``
(u = 0), so the range admits references with ``|G_X X + sum G_d P| <=
u_max``: for the cart-table of designs/cart_table_preview.toml
(G_X[0] + sum G_d ~ 0.48, u_max = 100 m/s^3) a ZMP of ~200 m; the Table I
step uses |z| <= ~1 of the bound ~1250. ``G_I = 0`` (no integral action)
would leave z unbounded (+-inf, stated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plants.linear import siso_plant_at
from synth.options import RATE_HZ, Option, OptionError, Schema
from synth.solvers import dare, preview_gains


#: options of :func:`design`. Defaults: R, Q are seed 001 Table I column 2
#: (its column 1, R = 1e-15, is ill-conditioned); NL and u_max are ours.
OPTIONS = Schema(
    "law family 'preview'",
    Option("R", 1.0, "-", "weight of the input (jerk) increment in cost (7) (seed 001 Table I, column 2)",
           low=0.0, low_open=True),
    Option("Q", 1e-2, "-", "weight diag(Qe, Qx) of [e, dX] in cost (7): a scalar times I(n+1) as the paper "
           "writes Q = 1e-2 I, n+1 diagonal entries, or a matrix (seed 001 Table I, column 2)", kind="matrix"),
    Option("n_preview", 20, "samples", "preview length NL of law (8) (ours)", kind="int", low=1, high=100000),
    Option("u_max", 100.0, "m/s^3", "saturation of the law's jerk (ours: a guard far above the <= 3 m/s^3 "
           "of the Table I runs at T = 0.2 s, not a design constraint)", low=0.0, low_open=True),
    Option("dare_rtol", dare.DEFAULT_RTOL, "-", "accepted relative DARE residual and solver disagreement (ours)",
           low=0.0, low_open=True, high=1e-2),
)


@dataclass(frozen=True)
class PreviewDesign:
    """Result of :func:`design`: the preview gains, the plant's period and the law's limit.

    Attributes
    ----------
    gains : synth.solvers.preview_gains.PreviewGains
        Plant, weights, Riccati solution, gains and their checks.
    dt : float
        Sample period, s.
    zc : float
        CoM height the cart-table was built with, m (NaN for another plant).
    u_max : float
        Saturation of the law's input, m/s^3.
    state_names : tuple of str
        Plant state names without units (the Law's x names).
    """

    gains: preview_gains.PreviewGains
    dt: float
    zc: float
    u_max: float
    state_names: tuple

    @property
    def n_preview(self) -> int:
        return self.gains.n_preview

    @property
    def checks(self) -> dict:
        return self.gains.checks

    def summary(self) -> dict:
        """JSON-able numbers for metrics.json."""
        g = self.gains
        return {
            "family": "preview", "dt": self.dt, "zc": self.zc, "R": float(g.R[0, 0]),
            "Q_diag": np.diag(g.Q).tolist(), "n_preview": g.n_preview, "u_max": self.u_max,
            "G_I": g.G_I, "G_X": g.G_X.tolist(), "G_d_first": g.G_d[:5].tolist(), "G_d_last": float(g.G_d[-1]),
            "G_d_sum": float(g.G_d.sum()), **g.checks,
        }

    def report_lines(self) -> list:
        """Markdown lines for report.md."""
        g, c = self.gains, self.gains.checks
        return [
            "### Preview control (seed 001 eq. (7)-(9), Kajita 2003)",
            "",
            f"- T = {self.dt:g} s, zc = {self.zc:g} m, NL = {g.n_preview}, R = {g.R[0, 0]:g}, "
            f"Q = diag({', '.join(f'{v:g}' for v in np.diag(g.Q))}), jerk limit {self.u_max:g} m/s^3",
            f"- G_I = {g.G_I:.6g}, G_X = [{', '.join(f'{v:.6g}' for v in g.G_X)}]",
            f"- G_d(1..3) = [{', '.join(f'{v:.6g}' for v in g.G_d[:3])}], G_d(NL) = {g.G_d[-1]:.3g}, "
            f"sum G_d = {g.G_d.sum():.6g}",
            f"- DARE relative residual: SciPy {c['dare_residual_scipy']:.2e}, doubling {c['dare_residual_doubling']:.2e}; "
            f"|K_scipy - K_doubling| / |K| = {c['dare_rel_diff_doubling']:.2e}",
            f"- closed-loop spectral radius of the augmented system: {c['spectral_radius']:.6f}",
            "",
        ]


def design(plant, *, rate_hz, **options) -> PreviewDesign:
    """Preview controller for a cart-table (or any SISO linear) plant (seed 001 eqs. (7)-(9)).

    Parameters
    ----------
    plant : plants.LinearPlant or control.StateSpace
        Discrete time, single input and output, ``D = 0``; e.g.
        ``plants.load("cart_table", dt=..., zc=...)``.
    rate_hz : float
        Controller rate; must equal ``1 / plant.dt``.
    **options
        See :data:`OPTIONS` (``R``, ``Q``, ``n_preview``, ``u_max``, ``dare_rtol``).

    Raises
    ------
    synth.options.OptionError
        Unknown option, wrong type or range, or a ``Q`` that does not fit.
    ValueError
        Wrong plant or rate.
    synth.errors.DesignError
        When the Riccati equation cannot be solved reliably.
    """
    rate_hz = RATE_HZ.check(rate_hz)
    opt = OPTIONS.validate(options)
    plant = siso_plant_at(plant, rate_hz, who="synth.laws.preview.design")
    try:
        Qa, Ra = preview_gains.weights(opt["Q"], opt["R"], plant.nx + 1)
    except ValueError as exc:
        raise OptionError(f"law family 'preview': {exc}", "Q") from None
    gains = preview_gains.solve(plant.A, plant.B, plant.C, Q=Qa, R=Ra, n_preview=opt["n_preview"],
                                dare_rtol=opt["dare_rtol"])
    # the Law's x names: the plant's labels without their units ("x [m]" -> "x")
    labels = plant.state_names or ("",) * plant.nx
    names = tuple((lab.split() or [f"x{i}"])[0] for i, lab in enumerate(labels))
    return PreviewDesign(gains=gains, dt=plant.dt, zc=float(plant.params.get("zc", float("nan"))),
                         u_max=opt["u_max"], state_names=tuple(names))


def law(des: PreviewDesign):
    """Law (8) as a :class:`synth.law.Law`.

    ``x = X``, ``r = [p_ref(k), ..., p_ref(k+NL)]`` (NL + 1),
    ``z = [sum_{i<k} e(i)]``; ``u = -G_I (z + e(k)) - G_X X - sum_j G_d(j)
    r[j]`` and ``z_next = z + e(k)``, ``e(k) = C X(k) - p_ref(k)``.

    No certificate (``Law.certificate`` is None): the DARE (9) makes the
    preview law the minimiser of the unconstrained quadratic cost (7) for
    every state (linear plant, no constraint in the design: u_max is a
    guard), so its value function certifies closed-loop stability globally,
    with no region to leave; its decrease over one sample depends on the
    reference beyond the preview window, not in (x, r, z), and the nominal
    decrease holds at every state by the DARE itself. Leaving the linear
    regime is the SATURATED bit. What that stability needs of a run (the DARE
    solved, the jerk unclipped, the model's plant, the exact state) is
    ``Law.premises`` (:func:`premises`), checked by verify.
    """
    import casadi as ca

    from synth.law import Law, make_step

    g = des.gains
    NL, n = g.n_preview, g.A.shape[0]
    x = ca.SX.sym("x", n)
    r = ca.SX.sym("r", NL + 1)
    z = ca.SX.sym("z", 1)
    e = ca.mtimes(ca.DM(g.C), x) - r[0]
    s = z + e
    u = -g.G_I * s - ca.mtimes(ca.DM(g.G_X).T, x) - ca.mtimes(ca.DM(g.G_d).T, r[1:])
    step = make_step("preview", x, r, z, u, s)
    C = g.C[0].copy()
    # range of the error sum: module docstring, "Range of z"
    z_bound = des.u_max / abs(g.G_I) if g.G_I != 0 else np.inf

    def numpy_step(xv, rv, zv):
        # straight from eq. (8): error, its running sum, the three terms
        xv = np.asarray(xv, float).reshape(n)
        rv = np.asarray(rv, float).reshape(NL + 1)
        e_k = float(C @ xv) - rv[0]
        e_sum = float(np.asarray(zv, float).reshape(1)[0]) + e_k
        return np.array([g.u(xv, e_sum, rv[1:])]), np.array([e_sum])

    return Law(
        name="preview", step=step, numpy_step=numpy_step, z0=np.zeros(1), z_min=-z_bound, z_max=z_bound,
        u_min=np.array([-des.u_max]), u_max=np.array([des.u_max]), period=des.dt,
        x_names=tuple(des.state_names),
        r_names=tuple(f"p_ref[k+{j}]" for j in range(NL + 1)),
        z_names=("sum_e",), u_names=("jerk",),
        source="seed 001 (001_e72d8f7b1b7b8be2.txt) eqs. (7)-(9); Kajita et al. ICRA 2003",
        premises=premises(des, x, r, z, u),
    )


def premises(des: PreviewDesign, x, r, z, u_law) -> tuple:
    """What the DARE's stability claim needs (law docstring), as :class:`synth.premises.Premise` values.

    The report gives the closed-loop spectral radius of the augmented increment system: a guarantee for the
    linear loop of the design, i.e. the DARE (9) solved (its residual and the two solvers' agreement), its
    gain stabilizing, the law's jerk applied unclipped (the design has no constraint: u_max is a guard), the
    plant the design's cart-table, and its state X read exactly.
    """
    from synth.premises import Premise, unclipped

    g = des.gains
    return (
        Premise("dare", "the DARE (9) solved", "relative residual of SciPy's solution and its disagreement with "
                "the doubling solver within dare_rtol", "design", bound=g.dare.rtol, value=g.dare.worst,
                unit="(relative)"),
        Premise("stabilizing", "a stabilizing gain", "spectral radius of the augmented closed loop below 1",
                "design", bound=1.0, value=g.spectral_radius, held=g.spectral_radius < 1.0, unit="-"),
        unclipped("preview", x, r, z, u_law, [des.u_max], name="the law's jerk applied unclipped",
                  statement="|u_law| <= u_max at every sample (the design is unconstrained)", unit="m/s^3 (largest "
                  "excess)", then="the saturated stretches were shown by simulation"),
        Premise("model", "the plant is the design's cart-table (6)", "A, B, C of the plant are the design's "
                f"(zc = {des.zc:g} m, dt = {des.dt:g} s)", "model",
                then="the drawn CoM heights' runs were shown by simulation"),
        Premise("exact_state", "the exact state fed back", "X(k) read without noise", "noise",
                then="the noisy runs were shown by simulation"),
    )
