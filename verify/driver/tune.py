"""Tuning against the gates: the toolchain searches the options it is free to choose instead of advising the user.

``synth-build --tune design.toml`` (the search's own settings in the design
file's ``[tune]`` table, :data:`TUNE_OPTIONS`) searches

- the law family's options that have bounds in its schema (or those ``[tune]
  law_options`` lists, with their values), on a grid of multiples of the value
  in force (:data:`LAW_GRID`) kept inside the bounds;
- the board's estimator and its parameters: the filtered difference's cut-off,
  the observer's torque noise (multiples of the one in force) and its
  disturbance state;
- the loop rate, where ``[tune] rates_hz`` allows others.

Staged, cheapest gate first, as MATLAB's ``systune`` with
``TuningGoal.Margins`` tunes against the linear loop; ours then also runs
the nonlinear loop:

1. every candidate (a seeded, deterministic sample of the grid of at most
   ``linear_candidates``, the design as it stands always first) gets the
   build-time margins of the loop that runs (:func:`verify.checks.loop_margins.design_margins`,
   seconds each), judged against ``[board.requirements]``; its score is the
   least slack of its margins over the requirements (dB; degrees / 5);
2. the best ``builds`` of them (those that pass the margins first; among
   them, those that change fewest of the law's options, so that a paper's
   gains are kept where the board allows them; then by score) get the
   whole build (measured loop, firmware in the loop, short campaign: what
   board readiness gates), in that order, until one is ready to flash or the
   budget (builds, minutes) is spent.

The result: the chosen options as a design file ``tuned.toml`` beside the
build (the original with the changed keys; relative paths resolved against
the original's folder), the design built with them into ``<out>/<name>/``,
and a table of every candidate with the gate that bound it in its report
(``tuning.md`` and the report's "Tuning" section). When no candidate is
ready, the design as it stands is built and the table shows what was tried.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from .search import TUNE_OPTIONS, Candidate, _flat, _flat_text, SCREEN_POINTS, candidates, linear, merged
from .toml_out import to_toml, toml_value

__all__ = ["run", "table_lines"]

#: a failed gate's figure in the candidates' table is cut at this many characters (the whole text is in the
#: candidate's own figures, tuning.json)
WHY_CHARS = 160


def _whole(st, c: Candidate, out_root: Path, build) -> None:
    """Stage 2: the whole build of candidate ``c`` into ``out_root`` (not installed anywhere else)."""
    c.built = True
    try:
        path = build(st.path, out_root, cfg=merged(st, c.overrides), name=f"{st.name}.candidate{c.index}",
                     with_plots=False, check_golden=False, command="synth-build --tune (candidate)",
                     advise=False)  # the search's own table is a candidate's advice: none measured per build
    except Exception as exc:  # a failed check is this candidate's binding gate
        c.ready, c.bound_by = False, f"build failed: {str(exc).splitlines()[0][:200]}"
        return
    m = json.loads((path / "metrics.json").read_text())
    r = m.get("board_readiness", {})
    c.ready = bool(r.get("ready"))
    # the failed gates with their figures (each cut at WHY_CHARS): what bound this candidate
    c.bound_by = "ready to flash" if c.ready else "; ".join(
        (g["name"] + ": " + g["figure"])[:WHY_CHARS] for g in r.get("gates", [])
        if g.get("applies") and not g.get("pass")) or "not ready"
    c.figures["readiness"] = r.get("reasons", [])


def run(design_path, out_root="build", *, build, command: str = "synth-build --tune", with_plots: bool = True,
        duration: float | None = None) -> dict:
    """Search, then build the chosen candidate (or the design as it stands) into ``out_root/<name>/``.

    ``build`` is :func:`verify.driver.pipeline.build` (passed in: the pipeline's command line runs the
    search, so the search does not import the pipeline back).

    Returns
    -------
    dict
        ``chosen`` (its overrides, or None), ``candidates`` (every one's figures), ``tuned_toml`` (path or
        None), ``build`` (the build folder, or the exception text when it failed), ``seconds``.
    """
    import shutil
    import tempfile

    from .stages import board_of, prepare

    t0 = time.perf_counter()
    st = prepare(design_path, duration=duration)
    table = st.cfg.get("tune", {})
    opt = TUNE_OPTIONS.validate(dict(table))
    spec, why = board_of(st)
    if spec is None:  # no board, no board gates to tune against: the design is built as it stands
        result = {"design": str(design_path), "seed": opt["seed"], "candidates": [], "chosen": None, "no_board": why,
                  "tuned_toml": None}
        try:
            result["build"] = str(build(design_path, out_root, with_plots=with_plots, check_golden=True,
                                        command=command, duration=duration))
        except Exception as exc:
            result["build"] = f"failed: {type(exc).__name__}: {exc}"
        result["seconds"] = time.perf_counter() - t0
        return result
    cands = candidates(st, table, spec)
    for c in cands:
        linear(st, c, points_n=SCREEN_POINTS)
    # whole builds: the candidates that pass the margins first, among them those that change fewest of the
    # law's options (the paper's gains are kept where the board allows them), then by their margins' slack
    order = sorted(cands, key=lambda c: (not c.margins_pass, len(c.overrides.get("law", {}).get("options", {})),
                                         -c.score, c.index))
    chosen = None
    out_root = Path(out_root)
    scratch = Path(tempfile.mkdtemp(prefix=f".{st.name}.tune.", dir=out_root if out_root.exists() else None))
    try:
        for c in order[:opt["builds"]]:
            if time.perf_counter() - t0 > 60.0 * opt["minutes"]:
                break
            _whole(st, c, scratch, build)
            if c.ready:
                chosen = c
                break
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    for c in cands:
        if not c.built and c.bound_by == "passed the margins":
            c.bound_by = "passed the margins; not built (the builds' budget)"
    result = {"design": str(design_path), "seed": opt["seed"], "budget": {"builds": opt["builds"],
              "minutes": opt["minutes"], "linear_candidates": opt["linear_candidates"]},
              "candidates": [{"index": c.index, "options": _flat(c.overrides), "margins": c.margins,
                              "score": c.score if math.isfinite(c.score) else str(c.score), "built": c.built,
                              "ready": c.ready, "bound_by": c.bound_by, "figures": c.figures} for c in cands],
              "chosen": None if chosen is None else _flat(chosen.overrides)}
    tuned = None
    cfg = None
    if chosen is not None:
        cfg = merged(st, chosen.overrides)
        cfg.pop("tune", None)
    gated = st.cfg.get("board", {}).get("measured_loop", "gate") == "gate"
    if chosen is None and gated and cands[0].built:
        # the design as it stands was built in the search and is not ready: building it again would fail the same
        folder = None
        result["build"] = f"failed: the design as it stands is not ready ({cands[0].bound_by})"
    else:
        try:
            folder = build(design_path, out_root, cfg=cfg, name=st.name if cfg is not None else None,
                           with_plots=with_plots, check_golden=cfg is None, command=command, duration=duration)
            result["build"] = str(folder)
        except Exception as exc:
            folder = None
            result["build"] = f"failed: {type(exc).__name__}: {exc}"
    result["seconds"] = time.perf_counter() - t0
    lines = table_lines(result)
    if folder is not None:
        if cfg is not None:
            tuned = folder / "tuned.toml"
            tuned.write_text(to_toml(cfg, header=(
                f"tuned from {Path(design_path).name} by {command} (verify.driver.tune): {_flat_text(chosen.overrides)}; "
                f"every candidate with the gate that bound it is in report.md and tuning.md")), encoding="utf-8")
        (folder / "tuning.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        (folder / "tuning.json").write_text(json.dumps(result, indent=1, default=str) + "\n", encoding="utf-8")
        report = folder / "report.md"
        if report.exists():
            report.write_text(report.read_text(encoding="utf-8") + "\n" + "\n".join(lines) + "\n", encoding="utf-8")
    else:
        (out_root / f"{st.name}.tuning.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    result["tuned_toml"] = None if tuned is None else str(tuned)
    return result


def table_lines(result: dict) -> list:
    """The report's "Tuning" section: the choice, the budget, and every candidate with the gate that bound it."""
    chosen = result["chosen"]
    lines = ["## Tuning", "",
             f"`synth-build --tune` (seed {result['seed']}; budget: {result['budget']['builds']} whole builds, "
             f"{result['budget']['minutes']:g} min, {result['budget']['linear_candidates']} candidates' margins): "
             + ("chose " + (", ".join(f"`{k} = {toml_value(v)}`" for k, v in chosen.items()) or
                            "the design as it stands") + " (written to `tuned.toml`)" if chosen is not None else
                "no candidate was ready to flash; the design was built as it stands"), "",
             "| # | options changed | build-time margins | score | whole build | bound by |", "|---|---|---|---|---|---|"]
    for c in result["candidates"]:
        opts = ", ".join(f"{k} = {toml_value(v)}" for k, v in c["options"].items()) or "(the design as it stands)"
        score = c["score"] if isinstance(c["score"], str) else f"{c['score']:.3g}"
        whole = "not built" if not c["built"] else ("ready" if c["ready"] else "not ready")
        lines.append(f"| {c['index']} | {opts} | {c['margins']} | {score} | {whole} | {c['bound_by']} |")
    return lines + [""]
