"""Running closed loops: a controller against the plant simulator, in Python or compiled C; nothing here judges a run.

Public names: :mod:`~verify.loops.plant_sim` (``RobotSimulator``,
``LinearSimulator``, ``rk4_step``), :mod:`~verify.loops.controllers`
(``NumpyController``, ``CasadiController``, ``FirmwareController``),
:mod:`~verify.loops.closed_loop` (``simulate``, ``Trajectory``, the status
flags), :mod:`~verify.loops.compiled_loop` (``run``, ``board_loop``,
``state_loop``), :mod:`~verify.loops.numpy_runs` (the kept numpy runs),
:mod:`~verify.loops.divergence` (``LoopDiverged``, ``check_run``),
:mod:`~verify.loops.progress` (``bar``). Imports no other job of verify.
"""
