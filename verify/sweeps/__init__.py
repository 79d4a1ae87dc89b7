"""Benchmarks and sweeps: whole builds run for figures (``make bench``, ``make foreign``, ``make misra``).

Public names: :mod:`~verify.sweeps.bench`, :mod:`~verify.sweeps.bench_scaling`,
:mod:`~verify.sweeps.foreign_sweep`, :mod:`~verify.sweeps.misra`. May use
every job, the driver included.
"""
