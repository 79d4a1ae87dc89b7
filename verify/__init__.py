"""verify: the generated C in closed loop against the plant, judged against the independent path, and the build driver.

One subpackage per job (``docs/ARCHITECTURE.md`` draws them and the order
they import each other in): :mod:`verify.loops` runs closed loops,
:mod:`verify.checks` judges runs, :mod:`verify.scenarios` wires the papers'
experiments, :mod:`verify.board` models the board's loop,
:mod:`verify.campaigns` runs drawn plants, :mod:`verify.reporting` writes
reports, :mod:`verify.driver` turns a design file into a build, and
:mod:`verify.sweeps` and :mod:`verify.attack` run whole builds for figures
and for fuzzing. ``verify.pipeline`` is the one shim: ``python -m verify.pipeline``.
"""
