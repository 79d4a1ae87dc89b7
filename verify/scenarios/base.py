"""What an experiment is: the inputs of a closed-loop run, its extras and its checks.

Runs handed to the hooks are a dict label -> :class:`verify.loops.closed_loop.Trajectory`
with the labels ``"numpy"`` (the law's independent numpy implementation)
and ``"generated_c"`` (the host C build in the loop). When the design file
declares ``compare_with``, the compared design's numpy run in this same
scenario comes as a :class:`Compared`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


#: the three states of a check in report.md and metrics.json (``checks[i]["status"]``)
PASS, FAIL, NOT_APPLICABLE = "pass", "fail", "not applicable"


@dataclass(frozen=True)
class Check:
    """A verification check of a design: a failed one fails the design's build.

    Attributes
    ----------
    name : str
        Short name (``"per_step"``, ``"pil"``, ``"joint_range"``, ...).
    passed : bool
        False fails the build. A check that does not apply does not fail it
        (``passed`` is True) but is no pass either: its :attr:`status` says so.
    figures : str
        What was measured against which limit, in words with numbers; for a
        check that does not apply, why not.
    applies : bool
        False: the check has nothing to judge in this design (a certificate
        for a law without one, a board, a campaign); reported as
        "not applicable" with ``figures`` as the reason, never as "pass".
    """

    name: str
    passed: bool
    figures: str
    applies: bool = True

    @classmethod
    def not_applicable(cls, name: str, reason: str) -> "Check":
        """A check that does not apply to this design, and why (it neither passes nor fails the build)."""
        return cls(name, True, reason, applies=False)

    @property
    def status(self) -> str:
        """``"pass"``, ``"fail"`` or ``"not applicable"``."""
        if not self.applies:
            return NOT_APPLICABLE
        return PASS if self.passed else FAIL

    def as_dict(self) -> dict:
        # "pass" stays a bool for the readers of older metrics.json (an inapplicable check does not fail
        # the build: True); "status" is the one to count passes by
        return {"name": self.name, "pass": bool(self.passed), "status": self.status, "figures": self.figures}


def check_status(c: dict) -> str:
    """The status of a check as metrics.json stores it (``"pass"`` / ``"fail"`` from an older file's bool)."""
    return c.get("status") or (PASS if c.get("pass") else FAIL)


@dataclass(frozen=True, eq=False)
class Compared:
    """The design a design file is compared with, run in this design's scenario.

    Attributes
    ----------
    design_name : str
        Stem of the compared design file.
    family : str
        Its law family.
    law, design : object
        Its Law and design (built from its own design file).
    trajectory : verify.loops.closed_loop.Trajectory
        Its numpy implementation in the loop of this scenario.
    others : tuple of Compared
        The further designs when ``compare_with`` is a list (this one is
        the list's first); empty otherwise.
    """

    design_name: str
    family: str
    law: object
    design: object
    trajectory: object
    others: tuple = ()


@dataclass(frozen=True, eq=False)
class Scenario:
    """One closed-loop experiment.

    Attributes
    ----------
    name : str
        Short title for the report.
    duration : float
        Simulated time (s).
    x0 : numpy.ndarray
        Initial plant state.
    reference : callable
        ``reference(t) -> r`` in the law's r layout.
    simulator : object
        Plant simulator with ``period``, ``step(x, u, t) -> x_next`` and
        ``measure(x) -> law x``.
    desired : callable
        ``desired(t) -> y_d``: what the plant output should follow (for
        error metrics).
    reference_many, desired_many : callable or None
        ``reference_many(ts) -> (len(ts), nr)`` and ``desired_many(ts) ->
        (len(ts), ny)``: the same values as ``reference`` and ``desired`` at
        many times at once (a run computes them once, as arrays); None: one
        call per sample.
    output : callable
        ``output(x) -> y``: the plant output compared with ``desired``.
    output_many : callable or None
        ``output_many(xs) -> (len(xs), ny)``: ``output`` of every row of
        ``xs`` at once; None: one call per sample.
    output_names : tuple of str
        Labels (with units) of y.
    disturbance : callable or None
        ``disturbance(t)`` as applied to the plant, numpy (for plots).
    extra_metrics : callable or None
        ``extra_metrics(runs, compared) -> dict`` of scenario-specific
        figures (runs: label -> Trajectory; compared: :class:`Compared` or None).
    extra_plots : callable or None
        ``extra_plots(runs, compared, out_dir) -> list of file names``.
    extra_report : callable or None
        ``extra_report(scenario_metrics) -> list of markdown lines`` for
        report.md, from the dict ``extra_metrics`` returned (e.g. a table
        beside a paper's).
    checks : callable or None
        ``checks(runs, scenario_metrics) -> list of Check``: the checks
        particular to the experiment (joint range, constraints, barrier).
        A failed one fails the build. Figures that only describe a
        paper's claim (e.g. "faster: no") are metrics, not checks.
    variant_metrics : callable or None
        ``variant_metrics(run) -> dict``: the figures of one variant's numpy
        run for the variants table (default: the tracking metrics).
    variants_summary : callable or None
        ``variants_summary(rows) -> (dict, list of markdown lines)``: what a
        table of variants shows against the paper (rows as in
        metrics.json ``variants``).
    notes : tuple of str
        Markdown lines for the report (assumptions, chosen numbers).
    """

    name: str
    duration: float
    x0: np.ndarray
    reference: Callable
    simulator: object
    desired: Callable
    output: Callable
    output_names: tuple = ()
    disturbance: Callable | None = None
    extra_metrics: Callable | None = None
    extra_plots: Callable | None = None
    extra_report: Callable | None = None
    checks: Callable | None = None
    variant_metrics: Callable | None = None
    variants_summary: Callable | None = None
    notes: tuple = field(default_factory=tuple)
    reference_many: Callable | None = None
    desired_many: Callable | None = None
    output_many: Callable | None = None

    def references(self, ts) -> np.ndarray:
        """r at the times ``ts``, shape (len(ts), nr)."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        if self.reference_many is not None:
            return np.asarray(self.reference_many(ts), dtype=float).reshape(ts.size, -1)
        return np.array([np.asarray(self.reference(t), dtype=float) for t in ts]).reshape(ts.size, -1)

    def desireds(self, ts) -> np.ndarray:
        """The desired output at the times ``ts``, shape (len(ts), ny)."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        if self.desired_many is not None:
            return np.asarray(self.desired_many(ts), dtype=float).reshape(ts.size, -1)
        return np.array([np.asarray(self.desired(t), dtype=float) for t in ts]).reshape(ts.size, -1)

    def outputs(self, xs) -> np.ndarray:
        """The plant output of every state row of ``xs``, shape (len(xs), ny)."""
        xs = np.asarray(xs, dtype=float)
        n = len(xs)
        if self.output_many is not None:
            return np.asarray(self.output_many(xs), dtype=float).reshape(n, -1)
        return np.array([np.asarray(self.output(x), dtype=float) for x in xs]).reshape(n, -1)

    def n_steps(self) -> int:
        """Number of controller samples in the run."""
        return int(round(self.duration / self.simulator.period))
