"""The report's certificate section: the proof's premises, where each was checked, and what the proof covers."""

from __future__ import annotations

import math


def _num(v, unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        return f"{v:.4g}" + (f" {unit}" if unit else "")
    return str(v)


def _escape(text: str) -> str:
    """Text safe in a markdown cell: |tau|, ||w||^2 would end the cell (as verify.reporting.report's, restated:
    the report imports this module)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _held(h) -> str:
    return {True: "held", False: "**failed**", None: "not checked"}[h]


def _when(e: dict) -> str:
    parts = []
    if e.get("t") is not None:
        parts.append(f"t = {e['t']:.4g} s")
    if e.get("at"):
        parts.append(e["at"])
    if e.get("run") is not None:
        parts.append(f"run {e['run']}")
    if e.get("runs_outside") is not None:
        parts.append(f"{e['runs_outside']} runs outside")
    return ", ".join(parts)


def premises_lines(m) -> list[str]:
    """Markdown of metrics ``certificate_premises`` (:func:`verify.checks.premises.assess`)."""
    if not isinstance(m, dict):
        return []
    lines = ["## Certificate and its premises", ""]
    if not m.get("applies"):
        return lines + [f"No premises to check: {m.get('reason', 'none stated')}.", ""]
    head, _, why = m["verdict"].partition(": ")
    lines += [f"**{head[0].upper()}{head[1:]}**: {why}.", "",
              "| premise | what the proof needs | checked on | figure | bound | verdict | where |",
              "|---|---|---|---|---|---|---|"]
    for p in m["premises"]:
        for i, e in enumerate(p["evaluations"]):
            name = f"{p['name']}" if i == 0 else ""
            need = p["statement"] if i == 0 else ""
            fig = _num(e["value"]) + (f" ({e['figure']})" if e.get("figure") else "")
            lines.append(f"| {_escape(name)} | {_escape(need)} | {_escape(e['where'])} | {_escape(fig)} | "
                         f"{_escape(_num(e['bound']))} {_escape(p['unit'])} | {_held(e['held'])} | "
                         f"{_escape(_when(e))} |")
    lines.append("")
    for p in m["premises"]:
        if p["held"] is None and p.get("why"):
            lines.append(f"- {p['name']}: not checked: {p['why']}.")
        if p["held"] is False and p.get("then"):
            lines.append(f"- {p['name']} failed, so this was shown only by simulation: {p['then']}.")
        if p.get("why") and p["held"] is not None and p["kind"] == "run":
            lines.append(f"- {p['name']}: {p['why']}.")
    lines.append("")
    for p in m["premises"]:
        readings = [(e["where"], e.get("readings") or {}) for e in p["evaluations"] if e.get("readings")]
        if not readings:
            continue
        names = list(readings[0][1])
        lines += [f"### {p['name']}: the figure under each reading of the law (at every sample, each reading's own "
                  "torque at the run's states)", "",
                  "| reading | " + " | ".join(_escape(w) for w, _ in readings) + " |",
                  "|---|" + "---|" * len(readings)]
        for name in names:
            cells = []
            for _, rd in readings:
                v = rd.get(name)
                cells.append("-" if v is None else _num(v["max"]) + (f" (run {v['run']})" if v.get("run") is not None
                                                                     else ""))
            lines.append(f"| {_escape(name)} | " + " | ".join(cells) + " |")
        lines += ["", f"Each cell: the largest figure ({p['unit']}) over the samples, against the design's "
                      f"{_num(p['bound'])}.", ""]
    for key, t in (m.get("tightened") or {}).items():
        p = next(x for x in m["premises"] if x["key"] == key)
        least = t.get("least_bound")
        lines.append(f"- **{p['name']} tightened**: the least bound for which it held over "
                     f"{' and '.join(t.get('over', [])) or 'no run'} is {_num(least)} {p['unit']} "
                     f"(the design's: {_num(p['bound'])}).")
        rest = {k: v for k, v in t.items() if k not in ("least_bound", "over", "holds")}
        if rest:
            lines.append("  The certificate solved again with it: " + ", ".join(f"{k} = {_num(v)}"
                                                                             for k, v in rest.items())
                         + f": **it {'holds' if t.get('holds') else 'does not hold'}**.")
    lines.append("")
    return lines
