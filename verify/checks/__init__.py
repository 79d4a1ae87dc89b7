"""Judging runs: per-sample bounds, comparisons, metrics, margins, goldens and readiness, with their tolerances.

Public names: :mod:`~verify.checks.tolerances` (every tolerance, per
precision, in one place), :mod:`~verify.checks.step_bound`
(``step_error_bound``, ``ratio_figures``), :mod:`~verify.checks.per_step`
(``per_step_comparison``, ``certificate_comparison``,
``processor_in_the_loop``), :mod:`~verify.checks.metrics`,
:mod:`~verify.checks.loop_margins` (``design_margins``, ``gate``),
:mod:`~verify.checks.golden` (``compare``), :mod:`~verify.checks.readiness`
(``verdict_lines``). May use :mod:`verify.loops` only.
"""
