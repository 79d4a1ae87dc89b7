"""The premises of a law's certificate: what its proof needs, stated by the family, checked by verify.

A certificate (``Law.certificate``, a design's LMI or Riccati solution, an
L2 gain) is a claim *under assumptions*: bounds on the model, a region the
state stays in, a model class, a disturbance. A family that claims one lists
those assumptions in ``Law.premises`` as :class:`Premise` values, and
:mod:`verify.checks.premises` checks each where it can (along the nominal
run, over the campaign's drawn plants, on the board's measured loop): the
report then says "the proof covers this run" only when every premise held,
and otherwise which one failed, where, by how much, and what was shown only
by simulation (issue 29).

Kinds (``Premise.kind``):

``"design"``
    Decided when the design is built (an LMI's eigenvalue certificate, a
    gain above its bound): ``value`` against ``bound`` (``value <= bound``
    holds), or ``held`` given directly.
``"run"``
    A pointwise inequality along a run: ``figure(x, r, z, tau, a) <=
    bound`` with x the plant's true state, r the law's reference, z the
    law's internal state, tau the torque on the pins and a the plant's true
    acceleration at that instant (verify supplies it from the run's plant:
    the nominal model or a drawn one; NaN on a plant without forward
    dynamics, the cart-table, so a figure that needs it fails there),
    evaluated at both ends of every period (the held torque is furthest
    from the continuous law at the end). :func:`unclipped` and
    :func:`continuous_law` are two such premises that several families share.
    ``readings`` are other torques for the same figure, evaluated at the
    same states (e.g. the paper's law and a feedforward variant).
``"certificate"``
    The law's own certificate margin ``>= 0`` along the run (a region the
    proof needs: the joint box of certified constants, an invariant
    ellipsoid, the barrier set).
``"initial"``
    Like ``"run"``, at the first sample only (the state the proof starts from).
``"model"``
    The plant is the model (the proof has no uncertainty): holds on the
    nominal plant, fails on a drawn one by its largest link-parameter factor.
``"noise"``
    The law reads the exact state or output: fails where the readings are
    noisy or quantised (the campaign, the measured loop).
``"unchecked"``
    A premise no run can check (a basin with no computable radius): ``why``
    says so; the proof then never covers a run by itself.

A family module depends on nothing of verify: the figures are CasADi
functions of the step's own signals, the checks are verify's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca

KINDS = ("design", "run", "certificate", "initial", "model", "noise", "unchecked")


@dataclass(frozen=True, eq=False)
class Premise:
    """One assumption of a law's proof (module docstring).

    Attributes
    ----------
    key : str
        Identifier (metrics.json), e.g. ``"perturbation_bound_4"``.
    name : str
        Short name with its source, e.g. ``"perturbation bound (4)"``.
    statement : str
        What the proof needs, in words and symbols.
    kind : str
        One of :data:`KINDS`.
    bound : float
        The figure's bound (``figure <= bound`` holds); 0 for an equality
        up to rounding (``model``, ``noise``).
    unit : str
        The figure's unit.
    value : float or None
        ``design``: the design's figure.
    held : bool or None
        ``design``: the verdict, when it is not ``value <= bound``.
    figure : casadi.Function or None
        ``run``/``initial``: SX ``(x, r, z, tau, a) -> figure`` (1 x 1).
    readings : dict
        ``run``: name -> SX ``(x, r, z) -> tau``, the torque of each reading of the law at a state.
    why : str
        ``unchecked``: why no run can check it; otherwise, optionally, how the figure is read.
    then : str
        What a run shows instead, only by simulation, when the premise fails.
    tighten : callable or None
        ``run``: ``tighten(least_bound) -> dict``: the certificate re-solved with the least bound for
        which the premise held where it was checked (``dict`` with ``holds`` and the figures).
    """

    key: str
    name: str
    statement: str
    kind: str
    bound: float = 0.0
    unit: str = ""
    value: float | None = None
    held: bool | None = None
    figure: ca.Function | None = None
    readings: dict = field(default_factory=dict)
    why: str = ""
    then: str = ""
    tighten: Callable | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"premise {self.key!r}: kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind in ("run", "initial"):
            f = self.figure
            if not (isinstance(f, ca.Function) and f.n_in() == 5 and f.n_out() == 1 and f.numel_out(0) == 1):
                raise ValueError(f"premise {self.key!r}: a {self.kind} premise needs figure (x, r, z, tau, a) -> "
                                 "scalar as a casadi.Function")
        for name, g in self.readings.items():
            if not (isinstance(g, ca.Function) and g.n_in() == 3 and g.n_out() == 1):
                raise ValueError(f"premise {self.key!r}: reading {name!r} must be a casadi.Function (x, r, z) -> tau")
        if self.kind == "design" and self.value is None and self.held is None:
            raise ValueError(f"premise {self.key!r}: a design premise needs its value or its verdict")
        if self.kind == "unchecked" and not self.why:
            raise ValueError(f"premise {self.key!r}: say why it cannot be checked")

    def design_verdict(self) -> bool | None:
        """A design premise's verdict: ``held`` if given, else ``value <= bound``."""
        if self.held is not None:
            return bool(self.held)
        return None if self.value is None else bool(self.value <= self.bound)


#: a torque equals the law's "exactly" within this fraction of ``1 + |tau_law|``: the same inverse dynamics on
#: two paths in double agree to ~1e-14 (the model's CasADi functions against each other and Pinocchio);
#: 1e-9 as verify.checks.tolerances.MODEL_REL_F64, restated (synth does not import verify)
EXACT_TORQUE_REL = 1e-9


def torque_excess(tau_law, tau_max):
    """``max_i (|tau_law_i| - tau_max_i)`` (SX): > 0 exactly where the wrapper clips the law's torque."""
    u_max = ca.DM(list(map(float, tau_max)))
    return ca.mmax(ca.fmax(tau_law - u_max, -u_max - tau_law))


def unclipped(family: str, x, r, z, tau_law, tau_max, *, statement: str = "|tau_law| <= tau_max at every instant",
              then: str = "the saturated stretches were shown by simulation",
              name: str = "the computed torque applied unclipped", unit: str = "N m (largest excess)") -> Premise:
    """The premise "the law's output applied unclipped": its largest excess over the limit <= 0.

    ``tau_law`` is the law's own (unclipped) output as SX of the step's ``x, r, z``; the figure is evaluated
    at the run's states, not on the pins (which carry the clipped torque).
    """
    n = tau_law.numel()
    tau, a = ca.SX.sym("tau", n), ca.SX.sym("a", n)
    return Premise("unclipped", name, statement, "run", bound=0.0, unit=unit,
                   figure=run_figure(f"{family}_unclipped", x, r, z, tau, a, torque_excess(tau_law, tau_max)),
                   then=then)


def continuous_law(family: str, x, r, z, tau_law, *, then: str) -> Premise:
    """The premise "a continuous-time law": the torque on the pins is the law's at every instant.

    Figure ``|tau - tau_law(x(t), r(t))| / (1 + |tau_law|)`` against :data:`EXACT_TORQUE_REL`: held at the
    start of every period of an ideal loop, broken at its end by a zero-order hold wherever the state moved
    (and by clipping, and by the board's late write).
    """
    n = tau_law.numel()
    tau, a = ca.SX.sym("tau", n), ca.SX.sym("a", n)
    gap = ca.norm_2(tau - tau_law) / (1.0 + ca.norm_2(tau_law))
    return Premise("continuous_time", "a continuous-time law",
                   "the torque on the pins is the law's tau(x(t), r(t)) at every instant (no hold)", "run",
                   bound=EXACT_TORQUE_REL, unit="(of 1 + |tau_law|)",
                   figure=run_figure(f"{family}_continuous", x, r, z, tau, a, gap),
                   why="the figure is |tau - tau_law(x(t), r(t))| / (1 + |tau_law|); a zero-order hold alone "
                       "breaks it at the end of every period in which the state moved",
                   then=then)


def run_figure(name: str, x, r, z, tau, a, figure) -> ca.Function:
    """A run premise's figure ``(x, r, z, tau, a) -> figure`` with the standard names."""
    return ca.Function(f"{name}_premise", [x, r, z, tau, a], [figure], ["x", "r", "z", "tau", "a"], ["figure"])


def reading(name: str, x, r, z, tau) -> ca.Function:
    """A reading's torque ``(x, r, z) -> tau`` with the standard names."""
    return ca.Function(f"{name}_reading", [x, r, z], [tau], ["x", "r", "z"], ["tau"])
