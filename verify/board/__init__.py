"""The board's loop: the ``[board]`` table that gives the board layer, and the firmware image run in the emulated TM4C1294.

Public names: :mod:`~verify.board.table` (``BOARD_OPTIONS``, ``board_spec``,
``output_latency``, ``applies``), :mod:`~verify.board.firmware_loop`
(``run``, ``gate``). May use loops, checks and scenarios.
"""
