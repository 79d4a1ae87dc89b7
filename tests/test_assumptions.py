"""verify.board.assumptions (issue 29): the board values a build took by default are "assumed" in the verdict, and a
URDF effort limit that is likely a placeholder is flagged, from figures the build measured."""

import json
from pathlib import Path

import numpy as np
import pytest

from verify.board import assumptions
from verify.checks.readiness import TORQUE_STEP_SHARE
from verify.driver import pipeline
from verify.driver.stages import board_of

from tests.foreign_robots import erd_urdf

DESIGNS = Path(__file__).resolve().parent.parent / "designs"


@pytest.fixture(scope="module")
def arm2():
    st = pipeline.prepare(DESIGNS / "arm2_pdff.toml", duration=0.2)
    spec, _ = board_of(st)
    return st, spec


def _resolution(spec, rms, peak):
    act = np.asarray(spec.actuator_constant, float)
    return {"joints": list(spec.joint_names), "pwm_counts": spec.pwm_period_counts, "actuator_constant": act.tolist(),
            "torque_step": (act / spec.pwm_period_counts).tolist(), "ideal_rms_torque": list(rms),
            "ideal_peak_torque": list(peak)}


def test_each_criterion_flags_an_effort_limit_on_its_own(arm2):
    st, spec = arm2
    table = {k: v for k, v in st.cfg["board"].items() if k != "actuator_constant"}
    step = np.asarray(spec.actuator_constant) / spec.pwm_period_counts
    peak_ok = np.asarray(spec.actuator_constant) / 10  # well below 100 x
    # joint 0: torque step above a tenth of its RMS torque (rms just under step / share); joint 1: fine
    res = _resolution(spec, rms=[0.9 * step[0] / TORQUE_STEP_SHARE, 2 * step[1] / TORQUE_STEP_SHARE], peak=peak_ok)
    (flag,) = assumptions.assess(table, spec, res)["placeholder"]
    assert flag["joint"] == spec.joint_names[0] and len(flag["reasons"]) == 1 and "torque step" in flag["reasons"][0]
    # joint 1 above 100 x the peak the loop uses; its step fine (RMS large)
    peak = [peak_ok[0], spec.actuator_constant[1] / (1.01 * assumptions.PLACEHOLDER_EFFORT_RATIO)]
    res = _resolution(spec, rms=[2 * step[0] / TORQUE_STEP_SHARE, 2 * step[1] / TORQUE_STEP_SHARE], peak=peak)
    (flag,) = assumptions.assess(table, spec, res)["placeholder"]
    assert flag["joint"] == spec.joint_names[1] and len(flag["reasons"]) == 1 and "largest torque" in flag["reasons"][0]
    # a stated actuator constant is the user's: not assumed, never flagged
    given = assumptions.assess({**table, "actuator_constant": list(spec.actuator_constant)}, spec, res)
    assert given["placeholder"] == [] and "actuator_constant" not in [a["option"] for a in given["assumed"]]


def test_what_the_design_file_states_is_not_assumed(arm2):
    st, spec = arm2
    stated = set(st.cfg["board"])
    assert {"estimator", "cutoff_hz"} <= stated  # arm2_pdff states its estimator
    listed = {a["option"] for a in assumptions.assess(st.cfg["board"], spec, None)["assumed"]}
    assert not listed & stated
    assert {"actuator_constant", "counts_at_min", "counts_at_max"} <= listed  # the rig values it leaves out
    everything = assumptions.assess({}, spec, None)
    assert {"estimator", "cutoff_hz", "pins"} <= {a["option"] for a in everything["assumed"]}
    assert "measured_loop" not in {a["option"] for a in everything["assumed"]}  # a build policy, not a rig value


@pytest.fixture(scope="module")
def finger_report(tmp_path_factory):
    """example-robot-data's finger (URDF effort 1000 N m) with pid on default options, its readiness reported."""
    from verify.sweeps import foreign_sweep

    erd_urdf(foreign_sweep.ROBOTS["finger"])  # skips without example-robot-data
    root = tmp_path_factory.mktemp("finger")
    path = root / "finger_pid.toml"
    path.write_text(foreign_sweep.design_text("finger", "pid") + '[board]\nmeasured_loop = "report"\n')
    out = pipeline.build(path, root / "out", duration=0.5, with_plots=False, check_golden=False)
    return json.loads((out / "metrics.json").read_text()), (out / "report.md").read_text(encoding="utf-8")


def test_the_verdict_lists_the_assumed_board_and_flags_the_placeholder(finger_report):
    m, report = finger_report
    verdict = report.split("## Design", 1)[0]  # the report's opening: scope, readiness and what it assumed
    assert "- `actuator_constant` = 1000, 1000, 1000 N m: **assumed** (the URDF effort limit" in verdict
    for option in ("counts_at_min", "counts_at_max", "estimator", "cutoff_hz"):
        (line,) = [x for x in verdict.splitlines() if x.startswith(f"- `{option}` = ")]
        assert "**assumed**" in line, line
    res = m["measured_loop"]["resolution"]
    flagged = {p["joint"]: p for p in m["board_assumptions"]["placeholder"]}
    assert set(flagged) == set(res["joints"])  # every joint of the finger
    for j, joint in enumerate(res["joints"]):
        step, rms, peak = 1000.0 / res["pwm_counts"], res["ideal_rms_torque"][j], res["ideal_peak_torque"][j]
        assert flagged[joint]["torque_step"] == pytest.approx(step, rel=1e-12)
        # both criteria hold on the finger, each from the ideal-state run's own torques
        assert step > TORQUE_STEP_SHARE * rms and 1000.0 > assumptions.PLACEHOLDER_EFFORT_RATIO * peak
        assert len(flagged[joint]["reasons"]) == 2
        assert f"**likely a placeholder**: the URDF effort limit of joint '{joint}', 1000 N m" in verdict
