"""verify.checks.golden: a drifted figure fails, tolerances derived per class and spread, the files cover every design."""

import copy
import json
from pathlib import Path

import pytest

from verify.checks import golden, tolerances

DESIGNS = sorted((Path(__file__).resolve().parent.parent / "designs").glob("*.toml"))

METRICS = {"design_summary": {"kp": 2.0, "relative_margins": {"a": 0.01}}, "scenario": {"claim": False},
           "campaign": {"failures": 3},
           "tracking": {"numpy": {"rms_error": [0.1, 0.2]}, "generated_c": {"rms_error": [0.1, 0.2]}}}
#: spreads measured (as verify.campaigns.perturb --record would) for the toy figures
SPREADS = {"design_summary.kp": 1e-6, "tracking.numpy.rms_error": [0.0, 0.0],
           "tracking.generated_c.rms_error": [1e-5, 0.0], "campaign.failures": 1}


@pytest.fixture
def design(tmp_path):
    d = tmp_path / "toy.toml"
    d.write_text("")
    (tmp_path / "golden").mkdir()
    keys = ["design_summary.kp", "design_summary.relative_margins", "tracking.numpy.rms_error",
            "tracking.generated_c.rms_error", "scenario.claim", "campaign.failures"]
    full = {k: golden.entry(k, golden.lookup(METRICS, k), SPREADS.get(k, 0.0)) for k in keys}
    (tmp_path / "golden" / "toy.json").write_text(json.dumps({"full": full}))
    return d


def test_classes_name_their_derivation():
    assert golden.classify("scenario.claim", False) == "exact"
    assert golden.classify("campaign.failures", 3) == "count"
    assert golden.classify("tracking.generated_c.rms_error", [0.1]) == "float32_loop"
    assert golden.classify("campaign.worst_rms_error", 0.1) == "float32_loop"
    assert golden.classify("design_summary.gamma_star_step1", 1.0) == "bisection"
    assert golden.classify("design_summary.lmi_relative_margins", {"a": 1.0}) == "at_least"
    # figures measured along a double simulation say so (issue 29); a design's own figure is a double one,
    # and so are a scenario's figures of the design
    assert golden.classify("tracking.numpy.rms_error", [0.1]) == "simulated"
    assert golden.classify("scenario.joint_range.numpy.worst_excursion_deg", -0.68) == "simulated"
    assert golden.classify("variants_summary.rms_pp", 0.1) == "simulated"
    assert golden.classify("design_summary.x_plus", 8.8) == "double"
    assert golden.classify("scenario.model_bounds.sampled.k_M", 1.0) == "double"
    assert golden.classify("scenario.gain_lambda_by_reading.exact", [1.0, 2.0]) == "double"
    assert all(c["why"] and c["floor_rel"] >= 0 for c in tolerances.GOLDEN_CLASSES.values())


def test_tolerance_is_the_larger_of_floor_and_spread():
    # a double figure with no spread: 1e4 unit roundoffs of its value (plus the absolute floor)
    e = golden.entry("design_summary.kp", 2.0, 0.0)
    assert e["tol"] == pytest.approx(2.0 * 1e4 * tolerances.EPS_F64_UNIT + tolerances.GOLDEN_ABS)
    # a measured spread above the floor: SPREAD_FACTOR times it
    assert golden.entry("design_summary.kp", 2.0, 1e-6)["tol"] == pytest.approx(tolerances.SPREAD_FACTOR * 1e-6)
    # per element for a list
    tol = golden.entry("tracking.generated_c.rms_error", [0.1, 0.2], [1e-5, 0.0])["tol"]
    assert tol[0] == pytest.approx(tolerances.SPREAD_FACTOR * 1e-5)
    assert tol[1] == pytest.approx(0.2 * tolerances.GOLDEN_CLASSES["float32_loop"]["floor_rel"] + tolerances.GOLDEN_ABS)


def test_unchanged_figures_pass(design):
    ok, text = golden.compare(design, METRICS, None)
    assert ok and "6 figures" in text
    assert golden.compare(design, METRICS, 3.0) is None  # no golden section for an arbitrary window


@pytest.mark.parametrize("path, value, drifts", [
    # kp's tolerance is 4 x its spread 1e-6
    (("design_summary", "kp"), 2.0 + 5e-6, True),
    (("design_summary", "kp"), 2.0 + 3e-6, False),
    # the float32 run's first element: 4 x 1e-5
    (("tracking", "generated_c", "rms_error"), [0.1 + 3e-5, 0.2], False),
    (("tracking", "generated_c", "rms_error"), [0.1 + 5e-5, 0.2], True),
    # the numpy run has no spread: its floor of 1e4 double roundoffs (a "simulated" figure's spread comes from
    # the rounding member; without one it keeps the double floor)
    (("tracking", "numpy", "rms_error"), [0.1 + 1e-9, 0.2], True),
    (("tracking", "numpy", "rms_error"), [0.1 + 1e-14, 0.2], False),
    (("scenario", "claim"), True, True),            # a paper's claim answered differently
    (("tracking", "numpy", "rms_error"), [0.1], True),  # a list of another length
    (("campaign", "failures"), 8, True),            # a count beyond 4 x its spread of 1
    (("campaign", "failures"), 7, False),
    # a certified margin is pinned from below, at half its measured value
    (("design_summary", "relative_margins"), {"a": 0.004}, True),
    (("design_summary", "relative_margins"), {"a": 0.006}, False),
])
def test_a_drifted_figure_fails_naming_it(design, path, value, drifts):
    m = copy.deepcopy(METRICS)
    d = m
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    ok, text = golden.compare(design, m, None)
    assert ok is (not drifts)
    if drifts:
        assert ".".join(path) in text and "make golden" in text


def test_a_missing_figure_fails(design):
    m = copy.deepcopy(METRICS)
    del m["design_summary"]["kp"]
    ok, text = golden.compare(design, m, None)
    assert not ok and "design_summary.kp" in text


def test_update_keeps_the_keys_spreads_and_writes_the_values(design):
    m = copy.deepcopy(METRICS)
    m["design_summary"]["kp"] = 3.0
    golden.update(design, m, None)
    assert golden.compare(design, m, None)[0]
    data = json.loads(golden.golden_path(design).read_text())
    assert data["full"]["design_summary.kp"]["value"] == 3.0 and data["full"]["design_summary.kp"]["spread"] == 1e-6
    golden.update(design, m, golden.SHORT_DURATION)  # a new section takes the keys of the other
    data = json.loads(golden.golden_path(design).read_text())
    assert set(data["short"]) == set(data["full"]) and data["short"]["design_summary.kp"]["value"] == 3.0


def test_record_spreads_measures_and_drops_what_is_not_determined(design):
    near = copy.deepcopy(METRICS)
    near["design_summary"]["kp"] = 2.0 + 2e-7
    near["tracking"]["numpy"]["rms_error"] = [0.1 * (1 + 0.5), 0.2]  # moves by 50 %: not determined
    near["scenario"]["claim"] = True                                  # flips: not determined
    res = golden.record_spreads(design, "full", [METRICS, near])
    data = json.loads(golden.golden_path(design).read_text())["full"]
    assert data["design_summary.kp"]["spread"] == pytest.approx(2e-7)
    assert "tracking.numpy.rms_error" in res["dropped"] and "tracking.numpy.rms_error" not in data
    assert "scenario.claim" in res["dropped"]
    assert data["design_summary.relative_margins"]["min"] == {"a": pytest.approx(0.005)}


@pytest.mark.parametrize("design", DESIGNS, ids=[d.stem for d in DESIGNS])
def test_every_design_has_full_and_short_golden_figures_with_derived_tolerances(design):
    data = json.loads(golden.golden_path(design).read_text())
    assert data.get("full") and data.get("short")
    for sec in ("full", "short"):
        for key, e in data[sec].items():
            assert e["class"] == golden.classify(key, e["value"]), key
            if e["class"] == "at_least":
                assert e["min"] is not None, key
            else:
                assert e["tol"] == pytest.approx(golden.tolerance(e["class"], e["value"], e["spread"])), key
