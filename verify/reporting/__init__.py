"""Reporting: a build's report.md, its plots and the summary table.

Public names: :mod:`~verify.reporting.report` (``write_report``,
``summary_text``, ``verification_scope``, the ``plot_*`` functions),
:mod:`~verify.reporting.verdict` (a build's console verdict, the assumed board
values of its report's verdict) and :mod:`~verify.reporting.refusal` (the
``refused.md`` of a refused build). May use every job below the driver.
"""
