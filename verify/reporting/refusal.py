"""``refused.md``: what a refused build had computed, so that a refusal shows its figures (issue 29).

A build refused at design time (the design problem has no acceptable
solution: :class:`synth.errors.DesignError`) or at a gate (a check failed, a
stage failed on its numbers, the board's table refused what the design asks)
installs nothing; this page says why in figures:

- what refused it: the error, and the binding figure against its bound (the design's own
  ``DesignError.binding``, each failed check, each failed gate of board readiness);
- the board values the design file left to their defaults, "assumed", and an effort limit that is
  likely a placeholder (:mod:`verify.board.assumptions`), when the build got to the measured loop;
- the design's gains and figures: its summary, or what the family had computed when it refused
  (``DesignError.figures``);
- the checks that ran, when the build got to them;
- every option in force, from the design file or its default ("default", marked).

The page is text only; :mod:`verify.driver.refused` decides when a refusal writes it and where.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .report import _cell, _escape, check_result, figures_lines


def _value(v):
    """An option's value as one cell (numpy arrays from a schema's validation as lists)."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    return _cell(v)


def _schema_rows(schema, given: dict, *, skip=()) -> list[str]:
    """One row per option of ``schema``: its value in force and whether the design file gave it."""
    rows = ["| option | value in force | from | unit | meaning |", "|---|---|---|---|---|"]
    # an option the pipeline fills in itself (a family's r(t): the [reference] table) is not the table's to give
    filled = {name: None for name in skip if name in schema.names and name not in given and schema[name].required}
    try:
        values = schema.validate({**filled, **given})
    except ValueError as exc:  # the table itself was refused: show what it says, and why
        return [f"The table as the design file gives it (refused: {_escape(str(exc))}): "
                + (", ".join(f"`{k} = {_value(v)}`" for k, v in given.items()) or "empty") + "."]
    for o in schema:
        if o.name in skip:
            continue
        if o.name in given:
            value, src = _value(values[o.name]), "design file"
        elif values.get(o.name) is None:
            value, src = "not set (its rule: the meaning)", "**default**"
        else:
            value, src = _value(values[o.name]), "**default**"
        rows.append(f"| `{o.name}` | {value} | {src} | {_escape(o.unit)} | {_escape(o.doc)} |")
    return rows


def options_lines(cfg: dict, path, *, has_board: bool | None) -> list[str]:
    """Every option in force, per table of the design file, defaults marked.

    Parameters
    ----------
    cfg : dict
        The design file, validated (:func:`verify.driver.design_file.load`).
    path : path
        The design file (an outside family's file is relative to its folder).
    has_board : bool or None
        Whether the design has a board layer (None: unknown, the build stopped before it was decided; the
        ``[board]`` table is then shown when the file has one).
    """
    import synth
    from synth import references

    from ..board.table import BOARD_OPTIONS, ESTIMATOR_ONLY
    from ..campaigns.campaign_table import OPTIONS as CAMPAIGN_OPTIONS
    from ..scenarios import scenario_module

    path = Path(path)
    law = cfg["law"]
    lines = ["## Options in force", "",
             "Every option of every table, from the design file or its **default** (a default of \"not set\" is "
             "derived by its rule, whose value the design's figures above give).", "",
             "### `[law]`", "", "| option | value in force | from |", "|---|---|---|",
             f"| `family` | {_escape(str(law['family']))} | design file |",
             f"| `rate_hz` | {_value(law['rate_hz'])} | design file |", ""]
    plant = cfg["plant"]
    lines += ["### `[plant]`", "", "| option | value in force | from |", "|---|---|---|"]
    lines += [f"| `{k}` | {_escape(str(plant[k]))} | design file |" for k in ("robot", "urdf") if k in plant]
    lines += [f"| `options.{k}` | {_value(v)} | design file |" for k, v in plant.get("options", {}).items()] + [""]

    def schema_of(title, get):
        try:
            return get()
        except (ValueError, ImportError) as exc:  # the table names what does not exist: say so, and go on
            lines.extend([f"### `{title}`", "", f"Not shown: {_escape(str(exc))}.", ""])
            return None

    sections = []
    fam = schema_of("[law.options]", lambda: synth.family(law["family"], base_dir=path.parent))
    if fam is not None:
        sections.append(("[law.options]", fam.OPTIONS, law.get("options", {}), ("reference",)))
    if "reference" in cfg:
        kind = cfg["reference"]["kind"]
        fn = schema_of("[reference]", lambda: references.constructor(kind))
        if fn is not None:
            sections.append((f"[reference] (kind = \"{kind}\")", getattr(fn, "OPTIONS", None),
                             {k: v for k, v in cfg["reference"].items() if k != "kind"}, ()))
    kind = cfg["scenario"]["kind"]
    mod = schema_of("[scenario]", lambda: scenario_module(kind))
    if mod is not None:
        sections.append((f"[scenario] (kind = \"{kind}\")", getattr(mod, "OPTIONS", None),
                         {k: v for k, v in cfg["scenario"].items() if k != "kind"}, ("reference",)))
    if has_board or (has_board is None and "board" in cfg):
        board = cfg.get("board", {})
        estimator = board.get("estimator", BOARD_OPTIONS["estimator"].default)
        other = tuple(k for k, est in ESTIMATOR_ONLY.items() if est != estimator)  # the other estimator's
        sections.append((f"[board] (estimator = \"{estimator}\")", BOARD_OPTIONS, board, other))
    if "campaign" in cfg:
        sections.append(("[campaign]", CAMPAIGN_OPTIONS, cfg["campaign"], ()))
    for title, schema, given, skip in sections:
        lines += [f"### `{title}`", ""]
        lines += (_schema_rows(schema, given, skip=skip) if schema is not None else
                  ["(no schema) " + ", ".join(f"`{k} = {_value(v)}`" for k, v in given.items())])
        lines += [""]
    if "campaign" not in cfg:
        lines += ["### `[campaign]`", "", "None: the design file has no `[campaign]` table (no robustness campaign, "
                  "no statement).", ""]
    cg = cfg.get("codegen", {})
    lines += ["### `[codegen]`", "", "| option | value in force | from |", "|---|---|---|",
              f"| `prefix` | {_escape(str(cg.get('prefix')))} | design file |",
              f"| `target` | {_value(cg.get('target', True))} | {'design file' if 'target' in cg else '**default**'} |",
              ""]
    return lines


def binding_lines(exc: BaseException, metrics: dict | None) -> list[str]:
    """What refused the build, and the figure that bound it against its bound."""
    lines = ["## What refused it", "", f"**{type(exc).__name__}**: {_escape(str(exc))}", ""]
    b = getattr(exc, "binding", None)
    if b:
        lines += ["| binding figure | value | must be | bound |", "|---|---|---|---|",
                  f"| {_escape(b['figure'])} | {_value(b['value'])} | {b['must']} | {_value(b['bound'])} "
                  f"({_escape(b['bound_name'])}) |", ""]
    failed = getattr(exc, "failed", None)
    if failed:
        lines += ["The checks that failed, each figure against its bound:", "",
                  "| check | figures |", "|---|---|"]
        lines += [f"| {c.name} | {_escape(c.figures)} |" for c in failed] + [""]
    ready = (metrics or {}).get("board_readiness") or {}
    gates = [g for g in ready.get("gates", []) if g.get("applies") and not g.get("pass")]
    if gates:
        lines += ["Board readiness: the gates that failed:", "", "| gate | figure |", "|---|---|"]
        lines += [f"| {g['name']} | {_escape(g['figure'])} |" for g in gates] + [""]
    cause = getattr(exc, "cause", None)
    if cause is not None and getattr(exc, "stage", None):
        lines += [f"Stage: {exc.stage}; cause: {type(cause).__name__}: {_escape(str(cause))}.", ""]
    return lines


def design_lines(*, design=None, summary: dict | None = None, so_far: dict | None = None) -> list[str]:
    """The design's gains and figures: its report lines and summary, or what it had computed when it refused."""
    lines = ["## The design's gains and figures", ""]
    if design is not None:
        lines += list(design.report_lines()) + [""]
    if summary:
        lines += figures_lines("### Every figure of the design (metrics.json `design_summary`)", summary)
    elif so_far:
        lines += figures_lines("### What the design had computed when it refused", so_far)
    if design is None and not summary and not so_far:
        lines += ["The design refused before it computed figures it could show; its message above gives the "
                  "figure it stopped on.", ""]
    return lines


def refusal_text(*, name: str, command: str, exc: BaseException, cfg: dict, path, design=None,
                 summary: dict | None = None, metrics: dict | None = None, has_board: bool | None = None,
                 assumptions: dict | None = None, previous_build: str | None = None) -> str:
    """The whole ``refused.md``.

    Parameters
    ----------
    name : str
        The design (its file's stem).
    command : str
        The command that was refused.
    exc : BaseException
        The refusal.
    cfg : dict
        The design file, validated.
    path : path
        The design file.
    design : object, optional
        The family's design (``summary()``, ``report_lines()``), when the build got that far.
    summary : dict, optional
        ``design.summary()`` as JSON-able figures.
    metrics : dict, optional
        The build's metrics when it reached its checks (their table, board readiness).
    has_board : bool, optional
        Whether the design has a board layer (None: not decided).
    assumptions : dict, optional
        :func:`verify.board.assumptions.assess`.
    previous_build : str, optional
        The command of the last build that passed, whose files stay beside this page.
    """
    from .verdict import assumption_lines

    kept = (f" The other files in this folder are the last build that passed (written by `{previous_build}`), "
            "not this one." if previous_build else "")
    lines = [f"# {name}: refused", "",
             f"Refused by `{command}`: nothing of this build was installed.{kept}", ""]
    lines += binding_lines(exc, metrics)
    if assumptions:
        lines += assumption_lines(assumptions)
    lines += design_lines(design=design, summary=summary, so_far=getattr(exc, "figures", None) or None)
    if metrics and metrics.get("checks"):
        lines += ["## The checks that ran", "", "| check | result | figures |", "|---|---|---|"]
        lines += [f"| {c['name']} | {check_result(c)} | {_escape(c['figures'])} |" for c in metrics["checks"]] + [""]
    lines += options_lines(cfg, path, has_board=has_board)
    return "\n".join(lines) + "\n"
