"""Campaigns: one design against many drawn plants (Dask), and every design built as another machine would build it.

Public names: :mod:`~verify.campaigns.campaign` (``stage``, ``summarize``,
``local_client``), :mod:`~verify.campaigns.campaign_table` (the
``[campaign]`` schema, ``sample_size``, ``failure_bound``),
:mod:`~verify.campaigns.perturb` (``make perturb``, the goldens' spreads).
May use loops, checks, scenarios and board.
"""
