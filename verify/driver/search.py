"""The search space of tuning and its cheapest gate: candidates of a design and their build-time margins.

:func:`candidates` draws a seeded, deterministic sample of the grid of what a
design is free to choose (the family's bounded options, the board's estimator
and its parameters, the rate where allowed: :data:`TUNE_OPTIONS`, the design
file's ``[tune]``); :func:`linear` gives a candidate the build-time margins of
the loop that runs and its least slack over the
``[board.requirements]``. :mod:`verify.driver.tune` runs the search with
whole builds; :mod:`verify.driver.advice` uses the same figures one step from
a failing design.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from synth.options import Option, Schema

from ..checks.requirements import margin_slack

from . import design_file
from .toml_out import toml_value

__all__ = ["TUNE_OPTIONS", "LAW_GRID", "Candidate", "candidates", "linear", "merged"]

TUNE_OPTIONS = Schema(
    "[tune]",
    Option("law_options", None, "-", "the family's options to search, {name = [values]}; default: every float "
           "option with a bound in the family's schema and a value in force, at LAW_GRID multiples of it inside "
           "its bounds", kind="any"),
    Option("estimators", None, "-", "the board estimators to try (default: the one in force and \"observer\")",
           kind="any"),
    Option("observer_noise_scales", [0.25, 0.5, 1.0, 2.0], "-", "observer: torque noises to try, as multiples of "
           "the one in force (its default, verify.board.table)", kind="vector", low=0.0, low_open=True),
    Option("observer_disturbance", [False, True], "-", "observer: with and without the disturbance state",
           kind="any"),
    Option("cutoff_scales", [0.5, 1.0, 2.0, 4.0], "-", "filtered_difference: cut-off frequencies to try, as "
           "multiples of the one in force (below half the loop rate)", kind="vector", low=0.0, low_open=True),
    Option("rates_hz", None, "Hz", "the loop rates the search may choose (default: only the design's)",
           kind="vector", low=0.0, low_open=True),
    Option("linear_candidates", 48, "-", "at most this many candidates get the build-time margins (a seeded "
           "sample of the grid; the design as it stands always)", kind="int", low=1),
    Option("builds", 4, "-", "at most this many whole builds (measured loop, firmware in the loop, short "
           "campaign) of the best candidates by their margins", kind="int", low=1),
    Option("minutes", 15.0, "min", "stop starting whole builds after this long", low=0.0, low_open=True),
    Option("seed", 0, "-", "the sample of the grid is numpy's default_rng(seed)'s", kind="int"),
)

#: the multiples of a family option's value in force that the default grid tries (ours: a factor of 4
#: each way in factors of 2, the designs' own sweeps move gains by about that much)
LAW_GRID = (0.25, 0.5, 1.0, 2.0, 4.0)


@dataclass
class Candidate:
    """One point of the search: its overrides of the design file, its figures and the gate that bound it."""

    index: int
    overrides: dict
    score: float = -math.inf
    margins: str = ""
    margins_pass: bool = False
    built: bool = False
    ready: bool | None = None
    bound_by: str = "not reached"
    figures: dict = field(default_factory=dict)

    def label(self) -> str:
        return _flat_text(self.overrides) or "the design as it stands"


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _flat_text(d: dict) -> str:
    return ", ".join(f"{k} = {toml_value(v)}" for k, v in _flat(d).items())


def _law_axes(st, table: dict) -> dict:
    """``{option: [values]}`` of the family options the search moves."""
    from synth import family as family_of

    fam = family_of(st.cfg["law"]["family"], base_dir=Path(st.path).parent)
    in_force = dict(fam.OPTIONS.defaults(), **st.cfg["law"].get("options", {}))
    given = table.get("law_options")
    if given is not None:
        if not isinstance(given, dict) or not all(isinstance(v, list) and v for v in given.values()):
            raise ValueError(f"{st.path}: [tune] law_options must be a table {{name = [values, ...]}}")
        unknown = sorted(set(given) - set(fam.OPTIONS.names))
        if unknown:
            raise ValueError(f"{st.path}: [tune] law_options {unknown} are not options of family "
                             f"{st.cfg['law']['family']!r} (its options: {', '.join(fam.OPTIONS.names)})")
        return {k: list(v) for k, v in given.items()}
    axes = {}
    for o in fam.OPTIONS:
        v = in_force.get(o.name)
        if o.kind != "float" or not isinstance(v, (int, float)) or isinstance(v, bool) or v == 0:
            continue
        if o.low is None and o.high is None:
            continue
        vals = []
        for f in LAW_GRID:
            x = float(v) * f
            if o.low is not None and (x < o.low or (o.low_open and x <= o.low)):
                continue
            if o.high is not None and (x > o.high or (o.high_open and x >= o.high)):
                continue
            vals.append(x)
        if len(vals) > 1:
            axes[o.name] = vals
    return axes


def candidates(st, table: dict, spec) -> list:
    """The seeded sample of the grid, as override tables of the design file; the design itself first."""
    opt = TUNE_OPTIONS.validate(dict(table))
    law_axes = _law_axes(st, opt)
    board = dict(st.cfg.get("board", {}))
    ests = opt["estimators"] or sorted({board.get("estimator", "filtered_difference"), "observer"})
    board_points = []
    for est in ests:
        if est == "observer":
            for dist in opt["observer_disturbance"]:
                for s in opt["observer_noise_scales"]:
                    board_points.append({"estimator": "observer", "observer_disturbance": bool(dist),
                                         "_noise_scale": float(s)})
        elif est == "filtered_difference":
            from ..board.table import DEFAULT_CUTOFF_DIVISOR

            rate = float(st.cfg["law"]["rate_hz"])
            cut = float(board.get("cutoff_hz") or rate / DEFAULT_CUTOFF_DIVISOR)
            for f in opt["cutoff_scales"]:
                if cut * f < rate / 2:
                    board_points.append({"estimator": est, "cutoff_hz": round(cut * f, 6)})
        else:
            board_points.append({"estimator": est})
    rates = [float(r) for r in (opt["rates_hz"] or [st.cfg["law"]["rate_hz"]])]
    names = sorted(law_axes)
    here = {n: st.cfg["law"].get("options", {}).get(n) for n in names}
    base_rate = float(st.cfg["law"]["rate_hz"])
    # structured first: the board alone (the law as it stands), then one law option at a time with each
    # estimator's board as it is or at its defaults, then joint samples of the whole grid (seeded)
    points = [(base_rate, bp, {}) for bp in board_points]
    firsts = [bp for bp in board_points if bp.get("_noise_scale", 1.0) == 1.0 and "cutoff_hz" not in bp] or board_points[:1]
    for n in names:
        for v in law_axes[n]:
            if here[n] is None or v != here[n]:
                points += [(base_rate, bp, {n: v}) for bp in firsts]
    points += [(r, bp, {}) for r in rates if r != base_rate for bp in firsts]
    grid = list(itertools.product(rates, board_points, *[law_axes[n] for n in names]))
    rng = np.random.default_rng(opt["seed"])
    for k in rng.permutation(len(grid)).tolist():
        rate, bp, *vals = grid[k]
        points.append((rate, bp, {n: v for n, v in zip(names, vals)}))
        if len(points) >= 4 * opt["linear_candidates"]:
            break
    out = [Candidate(0, {})]
    noise = None  # the observer's torque noise in force, read once
    for rate, bp, law_vals in points:
        ov: dict = {}
        if rate != base_rate:
            ov.setdefault("law", {})["rate_hz"] = rate
        law_vals = {n: v for n, v in law_vals.items() if v != here.get(n)}
        if law_vals:
            ov.setdefault("law", {})["options"] = law_vals
        b = {k2: v for k2, v in bp.items() if not k2.startswith("_")}
        if "_noise_scale" in bp:
            if noise is None:
                noise = _base_noise(st, board)
            b["observer_torque_noise"] = [float(round(bp["_noise_scale"] * x, 6)) for x in noise]
        b = {k2: v for k2, v in b.items() if board.get(k2) != v}
        if b:
            ov["board"] = b
        out.append(Candidate(len(out), _clean(ov)))
    seen, unique = set(), []
    for c in out:
        key = json.dumps(c.overrides, sort_keys=True)
        if key not in seen:
            seen.add(key)
            unique.append(c)
    unique = unique[:opt["linear_candidates"]]
    for i, c in enumerate(unique):
        c.index = i
    return unique


def _clean(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            v = _clean(v)
            if not v:
                continue
        out[k] = v
    return out


def _base_noise(st, board: dict) -> list:
    """The observer torque noise in force, per joint (its default from the board table when unset)."""
    from ..board import table as board_mod

    given = board.get("observer_torque_noise")
    if given is not None:
        base = np.broadcast_to(np.asarray(given, float), (st.plant.nq,))
    else:
        from .stages import board_of

        cfg = design_file.deep_merge(st.cfg, {"board": {"estimator": "observer"}})
        cfg["board"] = {k: v for k, v in cfg["board"].items() if k not in board_mod.ESTIMATOR_ONLY or
                        board_mod.ESTIMATOR_ONLY[k] == "observer"}
        probe = _stages(st, cfg)
        spec, _ = board_of(probe)
        base = np.asarray(spec.observer.extra["observer_options"]["torque_noise"], float)
    return [float(b) for b in base]


def merged(st, overrides: dict) -> dict:
    """The design's configuration with a candidate's overrides (a board key of another estimator dropped)."""
    from ..board.table import ESTIMATOR_ONLY

    cfg = design_file.deep_merge(st.cfg, overrides)
    board = cfg.get("board")
    if board is not None:
        est = board.get("estimator", "filtered_difference")
        for k, owner in ESTIMATOR_ONLY.items():
            if owner != est:
                board.pop(k, None)
    cfg.pop("variants", None)
    cfg.pop("variant_grid", None)
    cfg.pop("compare_with", None)
    return cfg


def _stages(st, cfg):
    from .stages import prepare_config

    return prepare_config(design_file.validate(cfg, st.path), st.path, name=st.name)


#: stage 1's even grid of operating points along r(t) (verify.checks.loop_margins.DEFAULT_POINTS is the gate's):
#: a screen that ranks the candidates; each whole build then judges its own on the gate's denser grid
SCREEN_POINTS = 9


def linear(st, c: Candidate, *, points_n: int | None = None) -> None:
    """Stage 1: the build-time margins of candidate ``c``, scored against the requirements.

    ``points_n``: the even grid's size (default the gate's own grid and refinement; the tune's stage 1 passes
    :data:`SCREEN_POINTS`)."""
    from ..board import table as board_mod
    from ..checks import loop_margins
    from .stages import board_of, board_requirements

    try:
        cst = _stages(st, merged(st, c.overrides))
        spec, why = board_of(cst)
        if spec is None:
            c.margins, c.bound_by = f"no board: {why}", "no board"
            return
        lat = spec.period if spec.output_timing == "next_tick" else board_mod.OBSERVER_PROVISIONAL_LATENCY * spec.period
        m = loop_margins.design_margins(cst, spec, latency_s=lat, points_n=points_n)
        req = board_requirements(cst)
        ok, text = loop_margins.gate(m, min_gain_db=req.gain_margin_db, min_phase_deg=req.phase_margin_deg,
                                     delay_over_latency=req.delay_over_latency, multiloop=req.multiloop)
    except Exception as exc:  # a candidate the family or the board refuses: that is its binding gate
        c.margins, c.bound_by = f"refused: {type(exc).__name__}: {str(exc)[:200]}", "refused at design"
        return
    c.margins_pass = ok
    c.figures["margins"] = text
    c.score = margin_slack(m, req)
    ml = m["multiloop"]
    c.margins = (("stable" if m["stable"] else f"unstable (spectral radius {float(m['spectral_radius']):.4g})")
                 + f"; all joints ±{float(ml['disk_gain_margin_upper_db']):.3g} dB, "
                   f"{float(ml['disk_phase_margin_deg']):.3g}°")
    c.bound_by = "passed the margins" if ok else "loop margins"


