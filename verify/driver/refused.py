"""Where a refused build leaves its figures: ``<out>/<design>/refused.md`` (issue 29).

A build refused at design time (:class:`synth.errors.DesignError`) or at a
gate (a failed check, a stage that failed on its numbers, a refusal of what
the design asks of the board or the code generator once the design exists)
installs nothing of itself, and writes one page that shows what it had
computed (:func:`verify.reporting.refusal.refusal_text`). A refusal of the
design file's input before anything was computed (malformed TOML, an unknown
or out-of-range option, a family that breaks the contract) writes nothing:
its message names the key and the fix, and there is no figure to show.

The page goes to ``<out>/<design>/``: into a new folder holding that page
alone, or, where the last build that passed is installed, beside it (that
build stays, as every refusal leaves it; the page says whose files those
are). The next build that passes replaces the folder, page and all.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import synth

from . import design_file

#: the page's name in <out>/<design>/
REFUSED_MD = "refused.md"


def writes_record(exc: BaseException, *, prepared: bool) -> bool:
    """Whether a refusal shows figures: a design-time refusal, or any refusal once the design existed."""
    return isinstance(exc, synth.DesignError) or prepared


def _previous_command(folder: Path) -> str | None:
    """The command of the last build that passed, installed in ``folder`` (None: no build there)."""
    try:
        m = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return (m.get("scope") or {}).get("command") or "an earlier build"


def record(design_path, out_root, exc: BaseException, *, command: str, st=None, metrics: dict | None = None,
           has_board: bool | None = None) -> Path | None:
    """Write ``<out_root>/<design>/refused.md`` for a refusal; its path, or None when the refusal shows no figures.

    Parameters
    ----------
    design_path : path
        The design file.
    out_root : path
        The output root (``--out``).
    exc : BaseException
        The refusal.
    command : str
        The command that was refused.
    st : verify.driver.stages.Stages, optional
        The prepared design, when the build got past :func:`verify.driver.stages.prepare`.
    metrics : dict, optional
        The build's metrics, when it reached its checks.
    has_board : bool, optional
        Whether the design has a board layer (None: not decided).
    """
    from ..reporting.refusal import refusal_text
    from .stages import _json_safe

    if not writes_record(exc, prepared=st is not None):
        return None
    path = Path(design_path)
    try:
        cfg = st.cfg if st is not None else design_file.load(path)
    except (OSError, ValueError):  # the file itself is refused: its message is all there is
        return None
    folder = Path(out_root) / (st.name if st is not None else path.stem)
    design = st.design if st is not None else None
    summary = (metrics or {}).get("design_summary") or (_json_safe(design.summary()) if design is not None else None)
    text = refusal_text(name=folder.name, command=command, exc=exc, cfg=cfg, path=path, design=design,
                        summary=summary, metrics=metrics, has_board=has_board,
                        assumptions=(metrics or {}).get("board_assumptions"),
                        previous_build=_previous_command(folder))
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{REFUSED_MD}.{os.getpid()}"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, folder / REFUSED_MD)  # whole or not at all: a kill never leaves half a page
    return folder / REFUSED_MD
