"""Progress bars for the long runs (tqdm), shown on a terminal only.

A closed-loop run or a replay longer than :data:`MIN_SAMPLES` samples gets
a bar on stderr when stderr is a terminal (each worker process of the
parallel ``make synth`` on its own line); in CI and in logs it stays quiet.
"""

from __future__ import annotations

import os
import sys

#: runs shorter than this finish in a few seconds at most: no bar
MIN_SAMPLES = 20_000

#: set to "0" to silence every bar
ENV = "SYNTH_PROGRESS"

#: the terminal line of this process's bars: each worker of the parallel build has its own
_position = 0


def set_line(position: int) -> None:
    """Draw this process's bars on terminal line ``position`` (0: the first below the prompt)."""
    global _position
    _position = int(position)


class _Quiet:
    def update(self, n=1):
        pass

    def close(self):
        pass


def bar(total: int, desc: str):
    """A tqdm bar over ``total`` samples, or a silent stand-in (same ``update``/``close``)."""
    if total < MIN_SAMPLES or os.environ.get(ENV) == "0" or not sys.stderr.isatty():
        return _Quiet()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="sample", unit_scale=True, leave=False, file=sys.stderr,
                mininterval=0.5, position=_position)
