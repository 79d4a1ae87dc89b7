"""Seed 001 scenario: ZMP step figures, the Table I / II variants of the design files, the LMI constraint checks.

The pipeline builds the variants of a design file; here a few lines stand in
for it (deep-merge each ``[[variants]]`` row, and each ``[variant_grid]``
point, over the design file's tables; design; run the numpy law in the
scenario's loop; ``variant_metrics``) so that the scenario's functions are
tested on rows made from real runs.
"""

import copy
import dataclasses
import itertools
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import plants
import synth
from synth.errors import DesignError
from synth.options import OptionError
from verify.loops.closed_loop import STATUS_SATURATED, simulate
from verify.loops.controllers import NumpyController
from verify.scenarios import seed001

DESIGNS = Path(__file__).resolve().parents[1] / "designs"

#: the verify loop (LinearSimulator + NumpyController) against the nominal preview loop of synth
#: (PreviewGains.track): the same arithmetic but the preview sum in another order, round-off only
LOOP_ABS = 1e-12

#: Table I as reproduced at the design file's settings, our figures to the paper's printed 0.01 %
TABLE1_OURS = [(23.53, 57.28), (0.73, 36.48), (5.36, 62.35)]
#: Table II: ours (the paper prints overshoots of 79-99 %; our reconstruction has none)
TABLE2_OURS = [(1.47, 0.0), (0.07, 0.0), (0.61, 0.0)]

#: the RMS of Table I at T = 0.2 s, zc = 0.48 m, NL = 10 (percentage points), and the least RMS a
#: T = 1 ms setting of the grid reaches: measured 0.39 and 38.5
TABLE1_RMS_MAX = 0.4
AXIS_DT_RMS_MIN = 30.0


def _merge(base, over):
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def _nested(point):
    """{"plant.options.dt": 1e-3} -> {"plant": {"options": {"dt": 1e-3}}}."""
    out = {}
    for key, v in point.items():
        *path, last = key.split(".")
        d = out
        for p in path:
            d = d.setdefault(p, {})
        d[last] = v
    return out


def _build(cfg):
    plant = plants.load(cfg["plant"]["robot"], **cfg["plant"].get("options", {}))
    fam = synth.family(cfg["law"]["family"])
    des = fam.design(plant, rate_hz=cfg["law"]["rate_hz"], **cfg["law"].get("options", {}))
    law = fam.law(des)
    opts = {k: v for k, v in cfg["scenario"].items() if k not in ("kind", "walking_plot")}
    return plant, des, law, seed001.make(plant, law, des, **opts)


def _variant_rows(path, *, grid=True):
    """Rows {"name", "grid", "paper", "metrics", "error"} of a design file's variants (and grid points)."""
    cfg = tomllib.loads(Path(path).read_text())
    base = {k: v for k, v in cfg.items() if k not in ("variants", "variant_grid")}
    axes = {k: v for k, v in cfg.get("variant_grid", {}).items() if k != "name"} if grid else {}
    points = [{}] + ([dict(zip(axes, vals)) for vals in itertools.product(*axes.values())] if axes else [])
    rows = []
    for point in points:
        for var in cfg["variants"]:
            over = _merge(_nested(point), {k: v for k, v in var.items() if k not in ("name", "paper")})
            try:
                _, _, law, scen = _build(_merge(base, over))
                metrics, error = scen.variant_metrics(simulate(scen, NumpyController(law))), None
            except DesignError as exc:
                metrics, error = None, str(exc)
            rows.append({"name": var["name"], "grid": point, "paper": var["paper"], "metrics": metrics,
                         "error": error})
    return rows


def _ours(rows):
    return [(round(r["metrics"]["undershoot_pct"], 2), round(r["metrics"]["overshoot_pct"], 2)) for r in rows]


def test_table1_reproduced_from_the_declared_variants():
    rows = _variant_rows(DESIGNS / "cart_table_preview.toml", grid=False)
    assert [r["name"] for r in rows] == ["Table I, R = 1e-15, Q = 1e-2 I", "Table I, R = 1, Q = 1e-2 I",
                                         "Table I, R = 1, Q = I"]
    # the paper's figures, cited in the design file (seed 001 Table I)
    assert [(r["paper"]["undershoot_pct"], r["paper"]["overshoot_pct"]) for r in rows] == \
        [(23.0, 57.55), (0.0, 36.48), (5.5, 62.4)]
    assert _ours(rows) == TABLE1_OURS
    assert all(r["metrics"]["saturated_samples"] == 0 for r in rows)
    summary, lines = seed001.variants_summary(rows)
    assert summary["rms_pp"] < TABLE1_RMS_MAX and summary["reproduced"]
    assert any("reproduced" in line for line in lines)


def test_table1_not_consistent_with_the_axis_sample_period():
    cfg = tomllib.loads((DESIGNS / "cart_table_preview.toml").read_text())
    g = cfg["variant_grid"]
    # the grid the search runs: T = 1 ms (and the loop rate with it), zc and NL as declared
    assert (g["plant.options.dt"], g["law.rate_hz"]) == ([1e-3], [1000.0])
    assert g["plant.options.zc"] == [0.2, 0.3, 0.5, 0.8, 1.0] and g["law.options.n_preview"] == [1, 10, 100, 200]
    rows = _variant_rows(DESIGNS / "cart_table_preview.toml")
    summary, lines = seed001.variants_summary(rows)
    assert len(summary["grid"]) == 20 and all(p["rms_pp"] is not None for p in summary["grid"])
    axis = summary["at_axis_dt"]
    assert axis["points"] == 20 and not axis["consistent"] and not axis["any_saturated"]
    assert axis["best_rms_pp"] > AXIS_DT_RMS_MIN
    assert summary["best_grid_point"]["rms_pp"] == axis["best_rms_pp"]
    assert any("not consistent with T = 0.001 s" in line for line in lines)
    assert summary["rms_pp"] < TABLE1_RMS_MAX  # the design's own settings do reproduce it


def test_table2_rows_and_constraints():
    rows = _variant_rows(DESIGNS / "cart_table_lmi.toml", grid=False)
    assert _ours(rows) == TABLE2_OURS
    assert all(r["metrics"]["constraints_hold"] and r["metrics"]["guaranteed"] for r in rows)
    summary, lines = seed001.variants_summary(rows)
    assert not summary["reproduced"]  # the paper's 79-99 % overshoots are not reproduced
    assert "grid" not in summary and "readings" not in summary and any("constraints" in line for line in lines)


def test_table2_under_each_reading_of_the_initial_condition():
    """The declared readings of (21) side by side: gamma*, certificate, constraints, Table II rows."""
    cfg = tomllib.loads((DESIGNS / "cart_table_lmi.toml").read_text())
    g = cfg["variant_grid"]
    assert g["law.options.initial_condition"] == ["plant_block", "state_zero", "controller_block"]
    assert g["law.options.controller_start"] == ["certified", "zero"] and len(g) == 3
    rows = _variant_rows(DESIGNS / "cart_table_lmi.toml")
    summary, lines = seed001.variants_summary(rows)
    readings = {json.dumps(r["reading"], sort_keys=True): r for r in summary["readings"]["rows"]}
    assert len(readings) == 12

    def reading(ic, cs, sig):
        return readings[json.dumps({"initial_condition": ic, "controller_start": cs, "signal": sig}, sort_keys=True)]

    default = reading("plant_block", "certified", "zmp")
    assert default["guaranteed"] and default["constraints_hold"] and default["rows"] == 6  # table rows + grid point
    # the ZMP figures are the run's own (its output); the CoM ones come from the same runs' states
    own = [r for r in rows if not r["grid"]]
    assert [(n, u, o) for n, u, o in default["figures"][:3]] == [
        (r["name"], r["metrics"]["undershoot_pct"], r["metrics"]["overshoot_pct"]) for r in own]
    # x_c(0) = 0 under the default LMIs: outside the ellipsoid (not certified), the overshoot of Table II's order
    # (79-99 %; ours 82 % and more since every LMI is solved strictly inside, synth.solvers.lmi.Interior)
    zero = reading("plant_block", "zero", "zmp")
    assert not zero["guaranteed"] and zero["x0_level_max"] > 1 and min(o for _, _, o in zero["figures"]) > 75
    # the state_zero reading has no design at Table II's p_max (the output constraint cannot be met)
    assert reading("state_zero", "zero", "zmp")["error"] and "output constraint" in reading(
        "state_zero", "zero", "zmp")["error"]
    # the closest reading is the one of smallest RMS, and the sentence says whether it meets the bound
    solved = [r for r in summary["readings"]["rows"] if r["rms_pp"] is not None]
    best = min(solved, key=lambda r: r["rms_pp"])
    assert summary["readings"]["closest"] == best["reading"] and best["rms_pp"] < default["rms_pp"]
    assert summary["readings"]["closest_satisfies_output_bound"] == (best["max_abs_p_dev"] <= 0.1)
    assert any(line.startswith("Closest to the printed table:") for line in lines)
    # the signal: CoM x and ZMP runs of the same design differ in their figures, not in their constraints
    com = reading("plant_block", "zero", "com")
    assert com["gamma"] == zero["gamma"] and com["max_abs_p_dev"] == zero["max_abs_p_dev"]
    assert com["figures"] != zero["figures"]


@pytest.fixture(scope="module")
def lmi_run():
    cfg = tomllib.loads((DESIGNS / "cart_table_lmi.toml").read_text())
    plant, des, law, scen = _build(cfg)
    return des, law, scen, simulate(scen, NumpyController(law))


def test_lmi_constraint_checks_pass_on_the_design(lmi_run):
    des, _, scen, run = lmi_run
    checks = scen.checks({"numpy": run}, scen.extra_metrics({"numpy": run}, None))
    assert [c.name for c in checks] == ["input_constraint", "output_constraint"]
    assert all(c.passed for c in checks), [c.figures for c in checks]
    assert "u_max = 0.5" in checks[0].figures and "p_max = 0.1" in checks[1].figures


def test_lmi_constraint_checks_fail_on_a_violation(lmi_run):
    des, _, scen, run = lmi_run
    x = run.x.copy()
    x[:, 0] -= 0.02  # the CoM, so the ZMP p = x - zc/g ddx: |p - p_ref| reaches 0.11 > p_max
    off = dataclasses.replace(run, x=x)
    sat = dataclasses.replace(run, status=run.status | STATUS_SATURATED)
    by_name = {c.name: c for c in scen.checks({"numpy": run, "generated_c": off}, {})}
    assert by_name["input_constraint"].passed and not by_name["output_constraint"].passed
    assert "generated_c" in by_name["output_constraint"].figures
    by_name = {c.name: c for c in scen.checks({"numpy": sat}, {})}
    assert not by_name["input_constraint"].passed


def test_preview_scenario_equals_the_nominal_preview_loop():
    cfg = tomllib.loads((DESIGNS / "cart_table_preview.toml").read_text())
    plant, des, law, scen = _build(cfg)
    run = simulate(scen, NumpyController(law))
    tr = des.gains.track(np.full(100 + des.n_preview, 0.1))
    np.testing.assert_allclose(run.output[:, 0], tr.p, atol=LOOP_ABS)
    np.testing.assert_allclose(run.u[:, 0], tr.u, atol=LOOP_ABS)
    assert scen.checks is None  # the preview law has no constraint in the seed
    m = scen.extra_metrics({"numpy": run}, None)["numpy"]
    assert (round(m["undershoot_pct"], 2), round(m["overshoot_pct"], 2)) == TABLE1_OURS[1]
    assert scen.extra_report({"numpy": m})[2].startswith("| numpy | 0.73 | 36.48")


def test_summary_of_hand_built_rows_with_a_failed_point():
    def row(name, grid, und, ovs, error=None):
        metrics = None if error else {"undershoot_pct": und, "overshoot_pct": ovs, "max_abs_u": 1.0,
                                      "saturated_samples": 0}
        return {"name": name, "grid": grid, "paper": {"undershoot_pct": 10.0, "overshoot_pct": 20.0},
                "metrics": metrics, "error": error}

    a = {"plant.options.dt": 1e-3, "plant.options.zc": 0.3}
    b = {"plant.options.dt": 1e-3, "plant.options.zc": 0.5}
    rows = [row("r1", {}, 11.0, 21.0), row("r1", a, 13.0, 24.0), row("r1", b, 0, 0, error="no solution")]
    summary, lines = seed001.variants_summary(rows)
    assert summary["rms_pp"] == pytest.approx(1.0)  # sqrt((1 + 1) / 2)
    assert summary["reproduced"]
    assert summary["grid"][1]["rms_pp"] is None and summary["grid"][1]["error"] == "no solution"
    assert summary["best_grid_point"]["point"] == a
    assert summary["best_grid_point"]["rms_pp"] == pytest.approx(np.sqrt((9 + 16) / 2))
    assert summary["at_axis_dt"]["points"] == 1 and not summary["at_axis_dt"]["consistent"]
    assert any("no design: no solution" in line for line in lines)


def test_make_refusals(lmi_run):
    des, law, _, _ = lmi_run
    plant = plants.load("cart_table", dt=0.2, zc=0.48)
    with pytest.raises(ValueError, match="LMI design was made for a 0.09 m step"):
        seed001.make(plant, law, des, step=0.1)
    with pytest.raises(ValueError, match=r"\[reference\]"):
        seed001.make(plant, law, des, reference=object())
    with pytest.raises(OptionError, match="unknown option"):
        seed001.make(plant, law, des, table_search=True)
    with pytest.raises(OptionError, match="'n_samples'"):
        seed001.make(plant, law, des, n_samples=0)
    with pytest.raises(ValueError, match="needs a synth.laws.preview"):
        seed001.make(plant, law, object())


def test_plots_are_drawn_in_verify(tmp_path):
    cfg = tomllib.loads((DESIGNS / "cart_table_preview.toml").read_text())
    assert cfg["scenario"]["walking_plot"] is True
    plant, des, law, _ = _build(cfg)
    scen = seed001.make(plant, law, des, walking_plot=True, n_samples=20)
    run = simulate(scen, NumpyController(law))
    names = scen.extra_plots({"numpy": run}, None, tmp_path)
    assert names == ["zmp_step.png", "walking_zmp.png"]
    assert all((tmp_path / n).stat().st_size > 0 for n in names)
