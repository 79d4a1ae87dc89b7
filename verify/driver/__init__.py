"""Driving a build: a design file through every stage and gate to build/<design>/, or to a refusal that installs nothing.

Public names: :mod:`~verify.driver.pipeline` (``build``, ``main``: the
``synth-build`` command), :mod:`~verify.driver.stages` (``prepare``,
``board_of``, ``board_timing``), :mod:`~verify.driver.design_file`
(``load``, ``validate``), :mod:`~verify.driver.full_campaign` (``make
campaign``), :mod:`~verify.driver.full_fil` (``make fil``),
:mod:`~verify.driver.refusals` and :mod:`~verify.driver.options_doc` (``make
docs``). May use every job; only sweeps and attack use it.
"""
