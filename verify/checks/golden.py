"""Golden figures: the numbers the README and the reports quote, pinned per design.

``designs/golden/<design>.json`` holds, for each run length (``"full"``:
the design's own duration, as ``make synth`` runs it; ``"short"``: the
window of the end-to-end test), a set of figures of ``metrics.json`` by
dotted path (``"tracking.numpy.rms_error"``). Each figure is an entry

    {"value": ..., "class": "...", "spread": ..., "tol": ...}

``class`` names how its tolerance is derived (:data:`verify.checks.tolerances.GOLDEN_CLASSES`
holds the derivation of each): the figure may move by at most ``tol``
(absolute; per element for a list), which is the larger of the class's own
floor (ulps of a double or float32 computation, the solver's accuracy) and
:data:`verify.checks.tolerances.SPREAD_FACTOR` times ``spread``, the largest
deviation of the figure measured when the design was built under the
perturbations that stand for another machine (:mod:`verify.campaigns.perturb`:
solver tolerances x100 and /100, every input moved by a few ulps, the
rounding along the run and of the Riccati solves moved by a few ulps, BLAS
on one thread and on several). A figure that those perturbations move by more
than :data:`verify.checks.tolerances.UNDETERMINED_REL` is not determined by the
mathematics (one feasible point among many) and is not pinned; an
``"at_least"`` figure (a certified margin) is pinned from below instead.

A build compares its figures with the file (check ``golden``: a drift fails
the build like any other check). ``make golden`` rewrites the values from
fresh builds and then measures the spreads (``python -m verify.campaigns.perturb
--record``); the diff is reviewed like code.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import tolerances

#: the golden files live beside the design files
GOLDEN_DIR = "golden"
#: the end-to-end test's run length, s (every design is built this long in `make test`)
SHORT_DURATION = 0.5

#: figures pinned by default when a design has no golden file yet (dotted paths; lists allowed)
DEFAULT_KEYS = ("tracking.numpy.rms_error", "tracking.numpy.max_abs_error", "tracking.numpy.control_energy_total",
                "tracking.generated_c.rms_error", "per_step.samples")


def golden_path(design_path) -> Path:
    p = Path(design_path)
    return p.parent / GOLDEN_DIR / f"{p.stem}.json"


def lookup(metrics: dict, dotted: str):
    """The value at a dotted path of metrics.json (KeyError naming the path if absent)."""
    v = metrics
    for part in dotted.split("."):
        if isinstance(v, list):
            v = v[int(part)]
        elif isinstance(v, dict) and part in v:
            v = v[part]
        else:
            raise KeyError(f"metrics.json has no {dotted!r} (missing {part!r})")
    return v


#: figures measured along a double-precision simulation (the numpy step's runs, a compared design's, the
#: variants'): thousands of steps whose roundings another machine makes differently, not one double
#: evaluation; their class "simulated" takes its tolerance from the perturbation members' spread, the
#: rounding member's (verify.campaigns.perturb "rounding_ulps") first among them (issue 29)
SIMULATED_PREFIXES = ("tracking.", "scenario.", "variants_summary.")
#: the figures under those prefixes that a scenario computes from the design, not along a run
#: (seed 000's gains by reading of the garbled text, seed 002's model bounds): "double"
DESIGN_FIGURE_PREFIXES = ("scenario.gain_lambda_by_reading", "scenario.model_bounds")


def classify(dotted: str, value) -> str:
    """The class of a figure (its tolerance's derivation, :data:`verify.checks.tolerances.GOLDEN_CLASSES`)."""
    leaf = dotted.rsplit(".", 1)[-1]
    if isinstance(value, (bool, str)) or value is None:
        return "exact"
    if isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value) \
            or isinstance(value, int) and not isinstance(value, bool):
        return "count"
    if "relative_margin" in dotted and "certified" not in dotted:
        return "at_least"
    if "generated_c" in dotted or dotted.startswith(("campaign.", "measured_loop.", "firmware_in_the_loop.")):
        return "float32_loop"
    if dotted.startswith("design_summary.") and ("gamma_star" in leaf or "gamma_max" in leaf):
        return "bisection"
    if dotted.startswith(SIMULATED_PREFIXES) and not dotted.startswith(DESIGN_FIGURE_PREFIXES):
        return "simulated"
    return "double"


def _floor(cls: str, value: float) -> float:
    """The class's own tolerance of one number (before the measured spread)."""
    return tolerances.GOLDEN_CLASSES[cls]["floor_rel"] * abs(value) + tolerances.GOLDEN_ABS


def tolerance(cls: str, value, spread):
    """``max(floor, SPREAD_FACTOR * spread)`` per element (module docstring)."""
    if isinstance(value, list):
        spread = spread if isinstance(spread, list) else [spread] * len(value)
        return [tolerance(cls, v, s) for v, s in zip(value, spread)]
    if cls == "exact":
        return 0.0
    return max(_floor(cls, float(value)), tolerances.SPREAD_FACTOR * float(spread or 0.0))


def entry(dotted: str, value, spread=0.0, low=None) -> dict:
    """A golden entry: the value, its class and its tolerance (``min`` instead for an "at_least" figure)."""
    cls = classify(dotted, value)
    if cls == "at_least":
        return {"value": value, "class": cls, "min": _min_half([value]) if low is None else low}
    return {"value": value, "class": cls, "spread": spread, "tol": tolerance(cls, value, spread)}


def _close(got, e: dict) -> bool:
    want, cls, tol = e["value"], e["class"], e.get("tol", 0.0)
    if cls == "at_least":
        return _at_least(got, e["min"])
    if isinstance(want, list) or isinstance(got, list):
        if not (isinstance(want, list) and isinstance(got, list) and len(want) == len(got)):
            return False
        tols = tol if isinstance(tol, list) else [tol] * len(want)
        return all(_close(g, {"value": w, "class": cls, "tol": t}) for g, w, t in zip(got, want, tols))
    if cls == "exact" or isinstance(want, (bool, str)) or want is None:
        return got == want
    if isinstance(got, bool) or not isinstance(got, (int, float)):
        return False
    a, b = float(got), float(want)
    return abs(a - b) <= tol or (math.isnan(a) and math.isnan(b))


def _at_least(got, low) -> bool:
    if isinstance(low, list):
        return isinstance(got, list) and len(got) == len(low) and all(_at_least(g, m) for g, m in zip(got, low))
    if isinstance(low, dict):
        return isinstance(got, dict) and all(k in got and _at_least(got[k], m) for k, m in low.items())
    return isinstance(got, (int, float)) and not isinstance(got, bool) and float(got) >= float(low)


def section(duration_override) -> str:
    """``"full"`` for the design's own run length, ``"short"`` for the end-to-end window, else None."""
    if duration_override is None:
        return "full"
    if float(duration_override) == SHORT_DURATION:  # the test passes the constant itself
        return "short"
    return None


def load(design_path, sec: str) -> dict:
    """The entries of one section of a design's golden file (empty when there is none)."""
    gp = golden_path(design_path)
    return (json.loads(gp.read_text()).get(sec) or {}) if gp.is_file() else {}


def values(design_path, sec: str = "full") -> dict:
    """The pinned values of one section: dotted key -> value (the README's figures come from here)."""
    return {k: (e["min"] if e["class"] == "at_least" else e["value"]) for k, e in load(design_path, sec).items()}


def compare(design_path, metrics: dict, duration_override) -> tuple[bool, str] | None:
    """Compare a build's figures with its golden file; None when there is nothing to compare."""
    sec = section(duration_override)
    gold = load(design_path, sec) if sec is not None else {}
    if not gold:
        return None
    name = golden_path(design_path).name
    drift = []
    for key, e in gold.items():
        try:
            got = lookup(metrics, key)
        except (KeyError, IndexError, ValueError) as exc:
            drift.append(f"{key}: {exc}")
            continue
        if not _close(got, e):
            bound = f">= {e['min']}" if e["class"] == "at_least" else f"{e['value']} +- {_short(e['tol'])}"
            drift.append(f"{key} = {_short(got)} (golden {bound}, class {e['class']})")
    n = len(gold)
    if drift:
        return False, (f"{len(drift)} of {n} golden figures ({name}, {sec} run) drifted: " + "; ".join(drift[:6])
                       + ("; ..." if len(drift) > 6 else "") + ". If the change is intended, run `make golden` "
                       "and review the diff")
    return True, f"{n} figures of {name} ({sec} run) within their derived tolerances"


def _short(v):
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def update(design_path, metrics: dict, duration_override) -> Path | None:
    """Rewrite this run's values in the golden file (keys and measured spreads kept; defaults for a new file)."""
    sec = section(duration_override)
    if sec is None:
        return None
    gp = golden_path(design_path)
    data = json.loads(gp.read_text()) if gp.is_file() else {}
    old = data.get(sec) or {}
    keys = list(old or data.get("full") or data.get("short") or DEFAULT_KEYS)
    new = {}
    for k in keys:
        v = lookup(metrics, k)
        was = old.get(k) if isinstance(old.get(k), dict) and "class" in old.get(k) else {}
        spread = was.get("spread", 0.0)
        if isinstance(v, list) and not (isinstance(spread, list) and len(spread) == len(v)):
            spread = 0.0
        new[k] = entry(k, v, spread, low=was.get("min"))
    data[sec] = new
    gp.parent.mkdir(parents=True, exist_ok=True)
    gp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return gp


def deviation(got, want):
    """Largest |got - want| per element (lists), or None when they cannot be compared (a flip of an exact value)."""
    if isinstance(want, dict):
        return None
    if isinstance(want, list):
        if not (isinstance(got, list) and len(got) == len(want)):
            return None
        parts = [deviation(g, w) for g, w in zip(got, want)]
        return None if any(p is None for p in parts) else parts
    if isinstance(want, (bool, str)) or want is None:
        return 0.0 if got == want else None
    if isinstance(got, bool) or not isinstance(got, (int, float)):
        return None
    d = abs(float(got) - float(want))
    return d if np.isfinite(d) else None


def record_spreads(design_path, sec: str, runs: list) -> dict:
    """Write the spreads measured over ``runs`` (metrics of perturbed builds) into a section.

    Returns ``{"kept": [...], "dropped": {key: why}}``: a figure that the
    perturbations change beyond :data:`verify.checks.tolerances.UNDETERMINED_REL`
    of its value (or flip, for an exact one) is dropped from the file.
    """
    gp = golden_path(design_path)
    data = json.loads(gp.read_text())
    gold = data.get(sec) or {}
    kept, dropped = [], {}
    for key in list(gold):
        e = gold[key]
        got = []
        for m in runs:
            try:
                got.append(lookup(m, key))
            except (KeyError, IndexError, ValueError):
                got.append(None)
        if e["class"] == "at_least":
            mins = [g for g in got if g is not None]
            if len(mins) < len(got):
                dropped[key] = "missing in a perturbed build"
                del gold[key]
                continue
            e["min"] = _min_half([e["value"], *mins])
            kept.append(key)
            continue
        devs = [deviation(g, e["value"]) for g in got]
        if any(d is None for d in devs):
            dropped[key] = "changes under the perturbations (exact value flips or shape changes)"
            del gold[key]
            continue
        spread = _max_elementwise(devs) if devs else 0.0
        rel = _max_rel(spread, e["value"])
        if rel > tolerances.UNDETERMINED_REL and e["class"] not in ("count",):
            dropped[key] = f"moves by {rel:.2g} of its value under the perturbations: not determined"
            del gold[key]
            continue
        gold[key] = entry(key, e["value"], spread)
        kept.append(key)
    data[sec] = gold
    gp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return {"kept": kept, "dropped": dropped}


def _min_half(vals):
    """AT_LEAST_FRACTION of the smallest of ``vals`` (per key or element): the bound a certified margin is
    pinned at from below, over the measured values."""
    first = vals[0]
    if isinstance(first, dict):
        return {k: _min_half([v[k] for v in vals]) for k in first}
    if isinstance(first, list):
        return [_min_half([v[i] for v in vals]) for i in range(len(first))]
    return tolerances.AT_LEAST_FRACTION * min(float(v) for v in vals)


def _max_elementwise(devs):
    if isinstance(devs[0], list):
        return [max(d[i] for d in devs) for i in range(len(devs[0]))]
    return max(devs)


def _max_rel(spread, value) -> float:
    if isinstance(value, list):
        return max((_max_rel(s, v) for s, v in zip(spread, value)), default=0.0)
    if isinstance(value, (bool, str)) or value is None:
        return 0.0
    return float(spread) / max(abs(float(value)), tolerances.GOLDEN_ABS)
