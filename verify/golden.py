"""Golden figures: the numbers the README and the reports quote, pinned per design.

``designs/golden/<design>.json`` holds, for each run length (``"full"``:
the design's own duration, as ``make synth`` runs it; ``"short"``: the
window of the end-to-end test), a set of figures of ``metrics.json`` by
dotted path (``"tracking.numpy.rms_error"``). A build compares its figures
with the file (check ``golden``: a drift fails the build like any other
check); ``make golden`` rewrites the files from fresh builds, and the diff
is reviewed like code.

Tolerances are per precision (:mod:`verify.tolerances`): figures of the
generated float32 C run get ``GOLDEN_REL_F32``, everything else (designs
and numpy runs in double) ``GOLDEN_REL_F64``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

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


def _tol(dotted: str) -> float:
    # the campaign's runs are the generated float32 C in the loop
    f32 = "generated_c" in dotted or dotted.startswith("campaign.")
    return tolerances.GOLDEN_REL_F32 if f32 else tolerances.GOLDEN_REL_F64


def _close(a, b, rel: float) -> bool:
    if isinstance(a, list) or isinstance(b, list):
        return isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and all(
            _close(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str) or a is None:
        return a == b
    a, b = float(a), float(b)
    return math.isclose(a, b, rel_tol=rel, abs_tol=tolerances.GOLDEN_ABS) or (math.isnan(a) and math.isnan(b))


def section(duration_override) -> str:
    """``"full"`` for the design's own run length, ``"short"`` for the end-to-end window, else None."""
    if duration_override is None:
        return "full"
    if float(duration_override) == SHORT_DURATION:  # the test passes the constant itself
        return "short"
    return None


def compare(design_path, metrics: dict, duration_override) -> tuple[bool, str] | None:
    """Compare a build's figures with its golden file; None when there is nothing to compare."""
    sec = section(duration_override)
    gp = golden_path(design_path)
    if sec is None or not gp.is_file():
        return None
    gold = json.loads(gp.read_text()).get(sec)
    if not gold:
        return None
    drift = []
    for key, want in gold.items():
        try:
            got = lookup(metrics, key)
        except (KeyError, IndexError, ValueError) as exc:
            drift.append(f"{key}: {exc}")
            continue
        if not _close(got, want, _tol(key)):
            drift.append(f"{key} = {got} (golden {want}, rel. tol. {_tol(key):g})")
    n = len(gold)
    if drift:
        return False, (f"{len(drift)} of {n} golden figures ({gp.name}, {sec} run) drifted: " + "; ".join(drift[:6])
                       + ("; ..." if len(drift) > 6 else "") + ". If the change is intended, run `make golden` "
                       "and review the diff")
    return True, f"{n} figures of {gp.name} ({sec} run) within their per-precision tolerances"


def update(design_path, metrics: dict, duration_override) -> Path | None:
    """Rewrite this run's section of the golden file (keys kept; defaults for a new file)."""
    sec = section(duration_override)
    if sec is None:
        return None
    gp = golden_path(design_path)
    data = json.loads(gp.read_text()) if gp.is_file() else {}
    keys = list(data.get(sec) or data.get("full") or data.get("short") or DEFAULT_KEYS)
    data[sec] = {k: lookup(metrics, k) for k in keys}
    gp.parent.mkdir(parents=True, exist_ok=True)
    gp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return gp
