"""Advice from evidence: when the board's loop margins fail, the knobs one step away that were measured to help.

A failed margins gate does not get a menu. Every knob one step from the
design as it stands (the observer instead of another estimator; the
observer's torque noise halved and doubled, its disturbance state toggled;
the filtered difference's cut-off halved and doubled; each family option
with bounds in its schema halved and doubled, inside the bounds) has its
build-time margins computed (:func:`verify.driver.search.linear`, the same
figures the gate judges), and the advice names only those that moved the
binding figure (the least slack over the requirements) the right way, by
how much, best first. A setting the design file already has is never a
step. When none helps, it says so and names the limit: the law's own loop
on the exact state when that already misses the requirement (no estimator
gives more than the law has), else the board's.
"""

from __future__ import annotations

import math

__all__ = ["margin_advice", "neighbours"]

#: the factors of one step of a continuous knob (ours: a factor of 2 each way)
STEP = (0.5, 2.0)
#: at most this many knobs named, best first (ours)
MAX_NAMED = 3


def neighbours(st, spec) -> list:
    """The override tables one step from the design: ``[(words, overrides)]``."""
    from . import search

    board = dict(st.cfg.get("board", {}))
    out = []
    est = spec.estimator
    if est != "observer":
        out.append(('[board] estimator = "observer"', {"board": {"estimator": "observer"}}))
    else:
        base = spec.observer.extra["observer_options"]
        for f in STEP:
            noise = [round(f * x, 6) for x in base["torque_noise"]]
            out.append((f"[board] observer_torque_noise x {f:g} ({noise} N m)",
                        {"board": {"observer_torque_noise": noise}}))
        d = not base["disturbance"]
        out.append((f"[board] observer_disturbance = {str(d).lower()}", {"board": {"observer_disturbance": d}}))
    if est == "filtered_difference":
        for f in STEP:
            c = spec.cutoff_hz * f
            if c < spec.rate_hz / 2:
                out.append((f"[board] cutoff_hz = {c:.4g}", {"board": {"cutoff_hz": c}}))
    axes = search._law_axes(st, {"law_options": None})
    in_force = dict(st.cfg["law"].get("options", {}))
    for name, vals in sorted(axes.items()):
        from synth import family as family_of

        cur = in_force.get(name, family_of(st.cfg["law"]["family"], base_dir=st.path.parent).OPTIONS[name].default)
        for f in STEP:
            v = float(cur) * f
            if any(math.isclose(v, x) for x in vals):
                out.append((f"[law.options] {name} = {v:.4g}", {"law": {"options": {name: v}}}))
    return [(w, ov) for w, ov in out if not _already(board, st.cfg, ov)]


def _already(board: dict, cfg: dict, ov: dict) -> bool:
    """Whether every key of ``ov`` is already set so in the design file."""
    for table, keys in ov.items():
        have = board if table == "board" else cfg.get(table, {})
        for k, v in keys.items():
            if isinstance(v, dict):
                if any(have.get(k, {}).get(k2) != v2 for k2, v2 in v.items()):
                    return False
            elif have.get(k) != v:
                return False
    return True


def margin_advice(st, spec, *, base_score: float, exact_score: float | None) -> str:
    """The "to fix" of a failed margins gate, from the knobs one step away that were measured.

    Parameters
    ----------
    base_score : float
        The design's own least slack over the requirements (-inf: its loop is unstable).
    exact_score : float or None
        The same on the exact state with no latency (the law's own loop), or None when not computed.
    """
    from . import search

    tried = []
    for words, ov in neighbours(st, spec):
        c = search.Candidate(len(tried) + 1, ov)
        search.linear(st, c)
        tried.append((words, c))
    better = sorted([(w, c) for w, c in tried if c.score > base_score], key=lambda wc: -wc[1].score)
    if better:
        named = []
        for w, c in better[:MAX_NAMED]:
            gain = "from unstable" if not math.isfinite(base_score) else f"by {c.score - base_score:.3g}"
            named.append(f"{w} ({c.margins}; the least slack {gain} to {c.score:.3g})")
        passing = [w for w, c in better if c.margins_pass]
        if passing:
            tail = ""
        elif exact_score is not None and exact_score < 0:
            tail = "; none of them passes alone; " + _law_limit(exact_score)
        else:
            tail = "; none of them passes alone: synth-build --tune searches them together"
        return ("to fix (measured one step from this design, of " + str(len(tried)) + " tried): " + "; ".join(named)
                + tail)
    if exact_score is not None and exact_score < 0:
        return (f"no knob one step away helps (of {len(tried)} tried); {_law_limit(exact_score)}; change the law's "
                "gains, or state a lower requirement with its reason ([board.requirements])")
    return (f"no knob one step away helps (of {len(tried)} tried); the limit is the board (the estimate's lag and "
            "the output latency against the law's bandwidth): synth-build --tune searches further")


def _law_limit(exact_score: float) -> str:
    """The physical limit a failed margins gate names when the law's own exact-state loop already misses it."""
    return (f"the limit: the law's own loop on the exact state, with no latency, already misses the requirement "
            f"(least slack {exact_score:.3g}): no estimator gives more than the law has")
