"""Reporting: a build's report.md, its plots and the summary table.

Public names: :mod:`~verify.reporting.report` (``write_report``,
``summary_text``, ``verification_scope``, the ``plot_*`` functions). May use
every job below the driver.
"""
