"""Seed 001 experiments: ZMP steps on the cart-table; Tables I and II as declared variants.

Seed 001 (``001_e72d8f7b1b7b8be2.txt``) shows 100-sample responses of the
ZMP output to a step of about 0.1 m in the reference (Figs. 2-5 for the
preview controller, Figs. 7-10 for the LMI controller; the amplitude is
read off the axes) and tabulates undershoot and overshoot for three
settings of the weights (Tables I, II).

Reading of the paper (ours, tested): the plotted "output position" is the
plant output of eq. (6), the ZMP ``p``; the step is at sample 0; the
percentages are relative to the step height (:func:`verify.checks.metrics.step_response`).

The tables are not coded here: their rows are ``[[variants]]`` of
``designs/cart_table_preview.toml`` (Table I) and
``designs/cart_table_lmi.toml`` (Table II), each with the paper's figures,
and the search over the figures' axis-label sample period T = 1e-3 s is
the ``[variant_grid]`` of the preview design file. The pipeline builds and
runs every variant; this module gives each run's figures
(:func:`step_figures`, the ``variant_metrics`` hook) and what the table
shows against the paper (:func:`variants_summary`): Table I is reproduced
at the preview design file's settings (T = 0.2 s, zc = 0.48 m, NL = 10,
found by our search, not given by the paper) and is not consistent with
T = 1e-3 s.
"""

from __future__ import annotations

import json
import math
from functools import partial

import numpy as np

from synth.options import Option, Schema

from ..loops.closed_loop import STATUS_SATURATED
from ..checks.metrics import step_response
from .base import Check, Scenario

#: options of ``[scenario] kind = "zmp_step"``
OPTIONS = Schema(
    "scenario 'zmp_step'",
    Option("step", None, "m", "ZMP reference step at sample 0 (default: 0.1 m for preview control, read off "
           "seed 001 Figs. 2-5; for the LMI law the design's own step, which its x_c(0) belongs to)",
           low=0.0, low_open=True),
    Option("n_samples", 100, "samples", "length of the run (seed 001 Figs. 2-10 show 100 samples)",
           kind="int", low=1, high=10_000_000),
    Option("duration", None, "s", "length of the run, overriding n_samples (short runs)", low=0.0, low_open=True),
    Option("walking_plot", False, "-", "also draw a walking gait's ZMP and CoM over its footprints "
           "(biped6, synth.references.walking; ours)", kind="bool"),
    Option("signal", "zmp", "-", "the signal of the figures and the table: 'zmp' (the plant output p of eq. 6, "
           "our reading of the figures' label 'output position x') or 'com' (the CoM position x, the label read "
           "literally); the LMI constraints are on the ZMP either way", kind="str", choices=("zmp", "com")),
)

#: the figures' signal -> the row of the cart-table state [x, dx, ddx] it is (ZMP: the plant's C)
SIGNAL_NAMES = {"zmp": "ZMP p (m)", "com": "CoM x (m)"}

#: the ZMP step read off the axes of seed 001 Figs. 2-5 (m)
PAPER_STEP = 0.1

#: the sample period printed on the figures' axes (seed 001, Figs. 2-11: "sample period = 10^-3 s")
PAPER_AXIS_DT = 1e-3

#: figures of a variant compared with the paper's (the ``paper`` table of a variant)
FIGURES = ("undershoot_pct", "overshoot_pct")

#: a setting reproduces a table when its figures are within this RMS (percentage
#: points) of the paper's: the paper prints them to 0.01-0.5 points and reads
#: them off plots, so ~1 point is the reading accuracy; 2 leaves a margin and is
#: still far below the 38 points of the best T = 1 ms setting
CONSISTENT_RMS_PP = 2.0

#: relative tolerance when matching a grid point's T to the axis label's, and
#: a scenario's step to the LMI design's: both are decimals typed in a design
#: file, equal to round-off when they are meant to be equal
DT_MATCH_RTOL = 1e-9
STEP_MATCH_RTOL = 1e-9


def _is_lmi(design) -> bool:
    from synth.laws.lmi_output_feedback import LmiOutputFeedbackDesign

    return isinstance(design, LmiOutputFeedbackDesign)


def step_figures(run, *, step: float, design, c_zmp=None) -> dict:
    """Figures of one ZMP-step run: under/overshoot (%), max |u|, saturated samples; for the LMI law the constraints.

    Under/overshoot are of the scenario's output (the ZMP, or the CoM x
    with ``signal = "com"``). The output constraint is on the ZMP
    ``p = c_zmp x`` (default: the scenario's output), read in deviation
    from the reference, ``|p - p_ref| <= p_max``, from sample 1 on: sample 0
    is the initial deviation itself (the invariant ellipsoid bounds p(k+1)
    given x(k); seed 001 eqs. (26)-(28), our reading); ``max_abs_p`` is the
    literal ``|p|`` beside it.
    """
    y = run.output[:, 0]
    und, ovs = step_response(y, step)
    m = {"undershoot_pct": und, "overshoot_pct": ovs, "max_abs_u": float(np.abs(run.u).max()),
         "saturated_samples": int(np.count_nonzero(run.status & STATUS_SATURATED)), "samples": int(len(y))}
    if _is_lmi(design):
        p = y if c_zmp is None else run.x[:len(y)] @ np.asarray(c_zmp, float)
        m["max_abs_p_dev"] = float(np.abs(p[1:] - step).max()) if len(p) > 1 else 0.0
        m["max_abs_p"] = float(np.abs(p).max())
        m["u_max"], m["p_max"] = design.u_max, design.p_max
        m["constraints_hold"] = bool(m["max_abs_u"] <= design.u_max and m["saturated_samples"] == 0
                                     and m["max_abs_p_dev"] <= design.p_max)
        m.update(gamma=design.gamma, initial_condition=design.initial_condition,
                 controller_start=design.controller_start, x0_level=design.certificate["x0_level"],
                 guaranteed=design.guaranteed)
        # both readings of the figures' signal from the same run (the CoM x is the first state)
        com = run.x[:len(y), 0]
        m["by_signal"] = {name: dict(zip(FIGURES, step_response(sig, step))) for name, sig in (("zmp", p), ("com", com))}
    return m


def constraint_checks(runs: dict, scenario_metrics: dict | None = None, *, step: float, design, c_zmp=None) -> list:
    """The LMI design's constraints at every sample of every run (seed 001 eqs. (23)-(28), Table II).

    ``|u| <= u_max`` (and the law never saturated: the ellipsoid promises
    that the unsaturated ``C_c x_c`` stays inside, so a saturated sample is
    a violation even though the clipped u is not) and
    ``|p - p_ref| <= p_max`` from sample 1 on. A violation fails the build.
    """
    inputs, outputs, ok_u, ok_p = [], [], True, True
    for label, run in runs.items():
        f = step_figures(run, step=step, design=design, c_zmp=c_zmp)
        ok_u &= f["max_abs_u"] <= design.u_max and f["saturated_samples"] == 0
        ok_p &= f["max_abs_p_dev"] <= design.p_max
        inputs.append(f"{label}: max |u| = {f['max_abs_u']:.4g}, {f['saturated_samples']} saturated samples")
        outputs.append(f"{label}: max |p - p_ref| = {f['max_abs_p_dev']:.4g} m")
    return [
        Check("input_constraint", bool(ok_u), f"{'; '.join(inputs)} (limit u_max = {design.u_max:g} m/s^3, "
              "no saturation)"),
        Check("output_constraint", bool(ok_p), f"{'; '.join(outputs)} for k >= 1 (limit p_max = "
              f"{design.p_max:g} m)"),
    ]


def _rms(rows) -> float:
    """RMS difference (percentage points) between ours and the paper's figures over rows."""
    d = [r["metrics"][k] - r["paper"][k] for r in rows for k in FIGURES if k in r.get("paper", {})]
    return float(np.sqrt(np.mean(np.square(d)))) if d else float("nan")


def _fmt_point(grid: dict, keys=None) -> str:
    """``dt = 0.001, zc = 0.2`` (the last part of each grid key; only ``keys`` if given)."""
    return ", ".join(f"{k.split('.')[-1]} = {v:g}" if isinstance(v, (int, float)) else f"{k.split('.')[-1]} = {v}"
                     for k, v in grid.items() if keys is None or k in keys)


def _table_lines(rows) -> list:
    lmi = any("max_abs_p_dev" in (r.get("metrics") or {}) for r in rows)
    head = "| variant | undershoot % (ours / paper) | overshoot % (ours / paper) | max abs u |"
    sep = "|---|---|---|---|"
    if lmi:
        head += " max abs (p - p_ref) | constraints |"
        sep += "---|---|"
    out = [head, sep]
    for r in rows:
        if r.get("error"):
            out.append(f"| {r['name']} | no design: {r['error']} |" + " |" * (4 if lmi else 2))
            continue
        m, p = r["metrics"], r.get("paper", {})
        cell = lambda k: f"{m[k]:.2f} / {p[k]:g}" if k in p else f"{m[k]:.2f} / -"  # noqa: E731
        line = f"| {r['name']} | {cell('undershoot_pct')} | {cell('overshoot_pct')} | {m['max_abs_u']:.3g} |"
        if lmi:
            line += f" {m['max_abs_p_dev']:.3g} | {'hold' if m['constraints_hold'] else 'VIOLATED'} |"
        out.append(line)
    return out


def _grid_value(point: dict, key: str, default=float("nan")):
    """A grid point's value of ``"plant.options.dt"``: the dotted key as declared, or nested tables."""
    if key in point:
        return point[key]
    d = point
    for part in key.split("."):
        if not isinstance(d, dict) or part not in d:
            return default
        d = d[part]
    return d


def _grid_points(rows) -> list:
    """One entry per grid point: its rows, RMS vs the paper (None when a row has no design)."""
    points = {}
    for r in rows:  # grouped by value (the grid may hold nested tables), in the order met
        points.setdefault(json.dumps(r["grid"], sort_keys=True, default=str), []).append(r)
    out = []
    for rs in points.values():
        failed = [r for r in rs if r.get("error")]
        out.append({"point": dict(rs[0]["grid"]), "rows": len(rs), "rms_pp": None if failed else _rms(rs),
                    "saturated": (None if failed else any(r["metrics"].get("saturated_samples", 0) for r in rs)),
                    "error": failed[0]["error"] if failed else None})
    return out


def variants_summary(rows) -> tuple:
    """What the variants show against the paper: RMS per setting, best grid point, the T = 1 ms figure.

    Parameters
    ----------
    rows : list of dict
        ``{"name", "grid", "paper", "metrics", "error"}`` as in metrics.json
        ``variants``: rows with ``grid == {}`` are the table at the design
        file's own settings; the others are the grid search.

    Returns
    -------
    (dict, list of str)
        ``table``, ``rms_pp`` (the table at the design's settings),
        ``reproduced``; ``grid`` (per point: ``point``, ``rms_pp``,
        ``saturated``, ``error``), ``best_grid_point``, and ``at_axis_dt``
        (the best point at the figures' T = 1e-3 s and whether the table is
        consistent with it); and markdown lines.
    """
    table = [r for r in rows if not r["grid"]]
    grid = [r for r in rows if r["grid"]]
    out, lines = {}, []
    if table:
        ok = [r for r in table if not r.get("error")]
        out["table"] = [{"name": r["name"], "paper": r.get("paper", {}), "error": r.get("error"),
                         **{k: (r["metrics"] or {}).get(k) for k in FIGURES}} for r in table]
        out["rms_pp"] = _rms(ok)
        out["reproduced"] = bool(len(ok) == len(table) and out["rms_pp"] <= CONSISTENT_RMS_PP)
        lines += ["### The paper's table at this design's settings", ""] + _table_lines(table) + [""]
        lines.append(f"RMS difference from the paper: {out['rms_pp']:.2f} percentage points over {len(ok)} rows: "
                     + ("reproduced" if out["reproduced"] else "not reproduced")
                     + f" (within {CONSISTENT_RMS_PP:g} points RMS counts as reproduced).")
        if any(r["metrics"].get("saturated_samples", 0) for r in ok):
            lines.append("Some rows saturated the law's input: their figures are not the unconstrained law's.")
        lines.append("")
    if grid and _is_lmi_rows(rows):
        readings, rlines = lmi_readings(table, grid)
        out["readings"] = readings
        lines += rlines
    elif grid:
        pts = _grid_points(grid)
        solved = [p for p in pts if p["rms_pp"] is not None]
        out["grid"] = pts
        best = min(solved, key=lambda p: p["rms_pp"]) if solved else None
        out["best_grid_point"] = best
        # axes with one value are the grid's fixed settings; the table shows the others
        fixed = {k: v for k, v in pts[0]["point"].items() if all(p["point"].get(k) == v for p in pts)}
        varying = [k for k in pts[0]["point"] if k not in fixed]
        lines += ["### Grid search against the paper's table", "",
                  f"{len(pts)} grid points x {len(grid) // max(len(pts), 1)} rows at {_fmt_point(fixed)}; "
                  f"{len(pts) - len(solved)} points without a design (DesignError)."]
        if best is not None:
            lines.append(f"Best grid point: {_fmt_point(best['point'], varying)}, {best['rms_pp']:.2f} percentage "
                         "points RMS from the paper.")
        axis = [p for p in solved if math.isclose(float(_grid_value(p["point"], "plant.options.dt")),
                                                   PAPER_AXIS_DT, rel_tol=DT_MATCH_RTOL)]
        if axis:
            ab = min(axis, key=lambda p: p["rms_pp"])
            consistent = ab["rms_pp"] <= CONSISTENT_RMS_PP
            out["at_axis_dt"] = {"dt": PAPER_AXIS_DT, "points": len(axis), "best_rms_pp": ab["rms_pp"],
                                 "best_point": ab["point"], "consistent": bool(consistent),
                                 "any_saturated": bool(any(p["saturated"] for p in axis))}
            lines.append(f"At the figures' axis-label sample period T = {PAPER_AXIS_DT:g} s (seed 001 Figs. 2-11) "
                         f"the best of {len(axis)} points ({_fmt_point(ab['point'], varying)}) is {ab['rms_pp']:.1f} "
                         f"percentage points RMS from the table: the table is "
                         f"{'consistent' if consistent else 'not consistent'} with T = {PAPER_AXIS_DT:g} s.")
            if out["at_axis_dt"]["any_saturated"]:
                lines.append("Some of these runs saturated the law's input (raise law.options.u_max in the grid).")
        lines += ["", "| grid point | RMS vs paper (points) |", "|---|---|"]
        lines += [f"| {_fmt_point(p['point'], varying)} | "
                  + (f"{p['rms_pp']:.2f} |" if p["rms_pp"] is not None else f"no design: {p['error']} |")
                  for p in pts]
        lines.append("")
    return out, lines


def _is_lmi_rows(rows) -> bool:
    return any("initial_condition" in (r.get("metrics") or {}) for r in rows)


#: defaults of the readings' keys (the design file's own settings, for rows with grid == {})
_READING_DEFAULTS = {"initial_condition": "plant_block", "controller_start": "certified"}


def _reading_of(row) -> dict:
    """initial_condition, controller_start of a row (its grid point over the defaults)."""
    out = dict(_READING_DEFAULTS)
    for k, v in row["grid"].items():
        out[k.split(".")[-1]] = v
    return out


def lmi_readings(table, grid) -> tuple:
    """Seed 001 Table II under each reading of the garbled (21), side by side.

    Parameters
    ----------
    table, grid : list of dict
        Variant rows at the design's own settings (the default reading) and
        at each grid point (a reading: ``law.options.initial_condition``,
        ``law.options.controller_start``); each run gives the figures of
        both signals, the ZMP p and the CoM x (``by_signal``).

    Returns
    -------
    (dict, list of str)
        ``{"rows": [per reading: reading, rms_pp, gamma (per Table II row),
        guaranteed, constraints_hold, max_abs_p_dev, max_abs_p, error],
        "closest": the reading with the smallest RMS, "closest_satisfies_output_bound"}``
        and markdown lines.
    """
    groups = {}
    for r in list(table) + list(grid):
        key = json.dumps(_reading_of(r), sort_keys=True)
        groups.setdefault(key, []).append(r)
    rows = []
    for key, rs in groups.items():
        failed = [r for r in rs if r.get("error")]
        ok = [r for r in rs if not r.get("error")]
        ms = [r["metrics"] for r in ok]
        for signal in ("zmp", "com"):  # each run gives both readings of the plotted signal
            reading = {**json.loads(key), "signal": signal}
            figs = [{"name": r["name"], "paper": r.get("paper", {}), "metrics": r["metrics"]["by_signal"][signal]}
                    for r in ok]
            rows.append({
                "reading": reading, "rows": len(rs), "error": failed[0]["error"] if failed else None,
                "rms_pp": _rms(figs) if ok and not failed else None,
                "gamma": [m["gamma"] for m in ms], "guaranteed": bool(ms and all(m["guaranteed"] for m in ms)),
                "x0_level_max": max((m["x0_level"] for m in ms), default=None),
                "constraints_hold": bool(ms and all(m["constraints_hold"] for m in ms)),
                "max_abs_p_dev": max((m["max_abs_p_dev"] for m in ms), default=None),
                "max_abs_p": max((m["max_abs_p"] for m in ms), default=None),
                "figures": [(f["name"], f["metrics"]["undershoot_pct"], f["metrics"]["overshoot_pct"]) for f in figs],
            })
    solved = [r for r in rows if r["rms_pp"] is not None]
    closest = min(solved, key=lambda r: r["rms_pp"]) if solved else None
    out = {"rows": rows, "closest": closest["reading"] if closest else None,
           "closest_rms_pp": closest["rms_pp"] if closest else None,
           "closest_satisfies_output_bound": (closest["max_abs_p_dev"] <= table_p_max(table + grid)
                                              if closest else None),
           "closest_guaranteed": closest["guaranteed"] if closest else None}
    fmt = lambda rd: (f"(21) {rd['initial_condition']}, x_c(0) {rd['controller_start']}, "  # noqa: E731
                      f"{rd['signal'].upper()}")
    lines = ["### Table II under each reading of the initial-condition LMI (21)", "",
             "| reading | γ* (Table II rows) | x_e(0) inside the ellipsoid (certificate) | constraints in the run | "
             "max abs(p - p_ref) / max abs(p) (m) | undershoot / overshoot % per row (ours) | RMS vs Table II (points) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["error"]:
            why = r["error"].split("): ")[-1].replace("|", "\\|")  # the constraints that cannot be met, the fix
            lines.append(f"| {fmt(r['reading'])} | no design (Clarabel finds no solution): {why} | | | | | |")
            continue
        figs = "; ".join(f"{u:.1f} / {o:.1f}" for _, u, o in r["figures"])
        lines.append(f"| {fmt(r['reading'])} | {', '.join(f'{g:.3g}' for g in r['gamma'])} | "
                     f"{'yes' if r['guaranteed'] else 'no (level up to ' + format(r['x0_level_max'], '.3g') + ')'} | "
                     f"{'hold' if r['constraints_hold'] else 'VIOLATED'} | {r['max_abs_p_dev']:.3g} / "
                     f"{r['max_abs_p']:.3g} | {figs} | {r['rms_pp']:.1f} |")
    paper = "; ".join(f"{t['paper'].get('undershoot_pct', float('nan')):g} / {t['paper'].get('overshoot_pct', float('nan')):g}"
                      for t in table if t.get("paper"))
    lines += ["", f"Table II (seed 001), undershoot / overshoot % per row: {paper}. The default reading "
              "((21) plant_block, x_c(0) certified, ZMP) is the design that guarantees the constraints."]
    if closest is not None:
        pm = table_p_max(table + grid)
        lines.append(
            f"Closest to the printed table: {fmt(closest['reading'])}, {closest['rms_pp']:.1f} points RMS; its runs "
            + ("satisfy" if out["closest_satisfies_output_bound"] else "do **not** satisfy")
            + f" the paper's output bound read as |p - p_ref| <= {pm:g} m (ours; max {closest['max_abs_p_dev']:.3g} m)"
            + (f", not the literal |p| <= {pm:g} m (up to {closest['max_abs_p']:.3g} m)," if closest["max_abs_p"] > pm
               else f" and the literal |p| <= {pm:g} m,")
            + " and the input bound "
            + ("(constraints hold)" if closest["constraints_hold"] else "(constraints VIOLATED)")
            + ", but the certificate does " + ("" if closest["guaranteed"] else "**not** ")
            + "guarantee them for this start (x_e(0)' W x_e(0) "
            + (f"up to {closest['x0_level_max']:.3g} > 1)." if not closest["guaranteed"] else "<= 1)."))
    return out, lines + [""]


def table_p_max(rows) -> float:
    """The output bound p_max of the LMI rows (one value: Table II's)."""
    return max(r["metrics"]["p_max"] for r in rows if r.get("metrics"))


def step_report(scenario_metrics: dict) -> list:
    """Report lines: the figures of this design's runs."""
    lines = ["| run | undershoot % | overshoot % | max abs u | saturated samples |", "|---|---|---|---|---|"]
    for label, m in scenario_metrics.items():
        lines.append(f"| {label} | {m['undershoot_pct']:.2f} | {m['overshoot_pct']:.2f} | {m['max_abs_u']:.3g} | "
                     f"{m['saturated_samples']} |")
    return lines + [""]


def plot_step(runs, compared, out_dir, *, step: float, design, dt: float) -> list:
    """``zmp_step.png``: ZMP and CoM of each run against the reference (seed 001 Figs. 2-5, 7-10)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    traces = dict(runs)
    if compared is not None:
        traces[f"{compared.design_name} (numpy)"] = compared.trajectory
    for label, traj in traces.items():
        k = np.arange(len(traj.t))
        ax.plot(k, traj.output[:, 0], label=f"ZMP p ({label})", lw=1)
        ax.plot(k, traj.x[:-1, 0], "--", label=f"CoM x ({label})", lw=1)
    ax.axhline(step, color="k", lw=0.8, label="reference")
    if _is_lmi(design):
        ax.axhline(step + design.p_max, color="r", lw=0.6, ls=":", label="p_ref +- p_max")
        ax.axhline(step - design.p_max, color="r", lw=0.6, ls=":")
    ax.set_xlabel(f"sample (T = {dt:g} s)")
    ax.set_ylabel("position [m]")
    ax.legend(fontsize=7)
    ax.set_title("ZMP step (seed 001, Figs. 2-5 / 7-10)")
    fig.tight_layout()
    fig.savefig(out_dir / "zmp_step.png", dpi=110)
    plt.close(fig)
    return ["zmp_step.png"]


def plot_walking(ref, path):
    """ZMP (reference and cart-table) inside the footprints, with the CoM, top view.

    ``ref`` is a :class:`synth.references.walking.WalkingReference`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    o = ref.plan.options
    fig, ax = plt.subplots(figsize=(8, 4))
    holds = {(round(f[0], 6), round(f[1], 6)) for fs in ref.feet for f in fs if f[2] == 0.0}
    for x, y in sorted(holds):
        ax.add_patch(Rectangle((x - o["foot_length"] / 2, y - o["foot_width"] / 2), o["foot_length"],
                               o["foot_width"], fill=False, ec="0.5"))
    ax.plot(ref.zmp_ref[:, 0], ref.zmp_ref[:, 1], "k--", lw=1, label="ZMP reference")
    ax.plot(ref.zmp[:, 0], ref.zmp[:, 1], "r", lw=1, label="ZMP (cart-table)")
    ax.plot(ref.com[:, 0], ref.com[:, 1], "b", lw=1.5, label="CoM")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"walking: min ZMP margin in support polygon {ref.zmp_margin.min() * 1000:.1f} mm")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


#: the walking gait drawn by ``walking_plot`` (ours): 10 s of biped6's default gait at 50 Hz
WALKING_PLOT = {"robot": "biped6", "rate_hz": 50.0, "duration": 10.0}


def plot_walking_zmp(runs, compared, out_dir) -> list:
    """``walking_zmp.png``: the ZMP preview planning of a walking gait (seed 001's application)."""
    import plants
    from synth.references import walking

    ref = walking.walking_reference(plants.load(WALKING_PLOT["robot"]), rate_hz=WALKING_PLOT["rate_hz"],
                                    duration=WALKING_PLOT["duration"])
    plot_walking(ref, out_dir / "walking_zmp.png")
    return ["walking_zmp.png"]


def _plots(runs, compared, out_dir, *, step, design, dt, walking_plot):
    names = plot_step(runs, compared, out_dir, step=step, design=design, dt=dt)
    if walking_plot:
        names += plot_walking_zmp(runs, compared, out_dir)
    return names


def _metrics(runs, compared, *, step, design, c_zmp):
    return {label: step_figures(run, step=step, design=design, c_zmp=c_zmp) for label, run in runs.items()}


def _step_height(design, step):
    """The step of the run: the option, else 0.1 m (preview) or the LMI design's own step."""
    if not _is_lmi(design):
        return PAPER_STEP if step is None else step
    if step is not None and abs(step - design.step) > STEP_MATCH_RTOL * design.step:
        raise ValueError(f"zmp_step: the LMI design was made for a {design.step:g} m step (its x_c(0) belongs to "
                         f"it); use step = {design.step:g} or redesign with step = {step:g}")
    return design.step


def make(plant, law, design, *, reference=None, **options) -> Scenario:
    """ZMP step scenario on the cart-table for the preview or the LMI controller.

    Parameters
    ----------
    plant : plants.LinearPlant or control.StateSpace
    law : synth.law.Law
    design : synth.laws.preview.PreviewDesign or synth.laws.lmi_output_feedback.LmiOutputFeedbackDesign
    reference : None
        The ZMP reference is the step; a design file's ``[reference]`` is refused.
    **options
        See :data:`OPTIONS`.
    """
    from plants import as_linear_plant
    from synth.laws.preview import PreviewDesign

    from ..loops.plant_sim import LinearSimulator

    opt = OPTIONS.validate(options)
    if reference is not None:
        raise ValueError("zmp_step: the reference is the ZMP step of the scenario; remove the design file's "
                         "[reference] table")
    is_lmi = _is_lmi(design)
    if not (is_lmi or isinstance(design, PreviewDesign)):
        raise ValueError("zmp_step needs a synth.laws.preview or synth.laws.lmi_output_feedback design, got "
                         f"{type(design).__name__}")
    plant = as_linear_plant(plant, who="zmp_step")
    step = _step_height(design, opt["step"])
    duration = opt["n_samples"] * plant.dt if opt["duration"] is None else opt["duration"]
    C = plant.C[0].copy()
    signal = opt["signal"]
    out_row = C if signal == "zmp" else np.eye(plant.nx)[0]  # the CoM x is the first state (seed 001 eq. 4)
    r = np.full(law.nr, step)
    notes = (
        f"Cart-table (seed 001 eq. 6): T = {plant.dt:g} s, zc = {plant.params.get('zc', float('nan')):g} m; "
        f"ZMP step of {step:g} m at sample 0 from rest; {int(round(duration / plant.dt))} samples "
        "(Figs. 2-10 show 100).",
        f"Signal of the figures and tables: {SIGNAL_NAMES[signal]}"
        + (" (our reading of the figures' 'output position x')." if signal == "zmp" else
           " (the figures' label 'output position x' read literally)."),
        "Undershoot = -min(y)/step, overshoot = (max(y) - step)/step of that signal, in percent (our definitions).",
    )
    if is_lmi:
        notes += (f"The constraints are read in deviation from the reference: |u| <= {design.u_max:g}, "
                  f"|p - p_ref| <= {design.p_max:g} m for k >= 1 (checked at every sample: a violation fails "
                  f"the build); the controller starts at the design's x_c(0) ({design.controller_start}; "
                  f"reading of (21): {design.initial_condition}).",)
    figures = partial(step_figures, step=step, design=design, c_zmp=C)
    return Scenario(
        name="ZMP step (seed 001)", duration=float(duration), x0=np.zeros(plant.nx),
        reference=lambda t: r, simulator=LinearSimulator(plant, measure="output" if is_lmi else "state"),
        desired=lambda t: np.array([step]), output=lambda x: np.array([out_row @ x]),
        output_names=(SIGNAL_NAMES[signal],),
        extra_metrics=partial(_metrics, step=step, design=design, c_zmp=C),
        extra_plots=partial(_plots, step=step, design=design, dt=plant.dt, walking_plot=opt["walking_plot"]),
        extra_report=step_report,
        checks=partial(constraint_checks, step=step, design=design, c_zmp=C) if is_lmi else None,
        variant_metrics=figures, variants_summary=variants_summary, notes=notes)
