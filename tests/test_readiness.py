"""verify.checks.readiness: no image ships whose loop on the board fails; the verdict and its reasons."""

import copy
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from verify.checks import readiness
from verify.driver.pipeline import VerificationFailed, build

ROOT = Path(__file__).resolve().parent.parent


def _measured(saturated=0, ratios=(1.0, 1.1), rms=(0.01, 0.02), checks_pass=True):
    return {"applies": True, "tracking": {"saturated_samples": saturated, "samples": 1000, "rms_error": list(rms),
                                          "outputs": ["q0", "q1"]},
            "rms_error_ratio_to_ideal": list(ratios),
            "checks": [{"name": "board_reference", "pass": True, "figures": "r(k) ok"},
                       {"name": "measured_loop: safe_state", "pass": checks_pass, "figures": "drivers on"}]}


CAMPAIGN_OK = {"applies": True, "runs": 32, "failures": 0}
FIL_OK = {"pass": True, "failures": []}


def test_a_loop_within_every_bound_is_ready():
    r = readiness.assess(measured=_measured(), fil=FIL_OK, campaign=CAMPAIGN_OK,
                         margins={"pass": True, "text": "+-9 dB"})
    assert r["applies"] and r["ready"] and not r["reasons"]
    assert [g["name"] for g in r["gates"]] == ["measured_loop: safe_state", "measured_loop: saturation",
                                               "measured_loop: error against the ideal state",
                                               "firmware_in_the_loop", "short campaign", "loop margins"]
    assert readiness.verdict_lines(r)[0] == "**Ready to flash: yes**"
    assert readiness.summary_cell(r) == "yes"


@pytest.mark.parametrize("change, gate", [
    ({"measured": _measured(saturated=51)}, "measured_loop: saturation"),        # 5.1 % > 5 %
    ({"measured": _measured(ratios=(1.0, 3.2))}, "measured_loop: error against the ideal state"),
    ({"measured": _measured(checks_pass=False)}, "measured_loop: safe_state"),
    ({"fil": {"pass": False, "failures": ["2 overruns"]}}, "firmware_in_the_loop"),
    ({"campaign": {"applies": True, "runs": 32, "failures": 1, "failure_reasons": {"velocity limit": 1}}},
     "short campaign"),
    ({"margins": {"pass": False, "text": "elbow +-1.3 dB"}}, "loop margins"),
])
def test_any_failed_gate_makes_it_not_ready_and_says_which(change, gate):
    args = {"measured": _measured(), "fil": FIL_OK, "campaign": CAMPAIGN_OK, "margins": {"pass": True, "text": ""}}
    args.update(change)
    r = readiness.assess(**args)
    assert not r["ready"]
    assert [g["name"] for g in r["gates"] if g["applies"] and not g["pass"]] == [gate]
    assert r["reasons"][0].startswith(gate) and gate in readiness.summary_cell(r)
    assert readiness.verdict_lines(r)[0].startswith("**Ready to flash: no**")


def test_a_bring_up_build_reports_the_performance_gates_and_gates_the_rest():
    """torque_scale < 1: the error against the ideal state and the short campaign are reported, not gated; the
    safety gates (the measured loop's checks, saturation, firmware in the loop, the margins) still gate."""
    slow = {"measured": _measured(ratios=(1.0, 7.1)), "fil": FIL_OK, "margins": {"pass": True, "text": ""},
            "campaign": {"applies": True, "runs": 32, "failures": 32, "failure_reasons": {"not settled": 32}}}
    assert not readiness.assess(**slow)["ready"]
    r = readiness.assess(**slow, torque_scale=0.3)
    assert r["ready"]
    skipped = {g["name"]: g for g in r["gates"] if not g["applies"]}
    assert set(skipped) == set(readiness.PERFORMANCE_GATES)
    assert all("bring-up build (torque_scale 0.3)" in g["figure"] for g in skipped.values())
    for change in ({"fil": {"pass": False, "failures": ["2 overruns"]}},
                   {"measured": _measured(ratios=(1.0, 7.1), checks_pass=False)}):
        assert not readiness.assess(**dict(slow, **change), torque_scale=0.3)["ready"]


def test_a_joint_at_its_set_point_is_not_judged_by_its_ratio():
    # ideal error 0 on a joint that does not move: its ratio is inf, its measured error below the ADC's resolution
    r = readiness.assess(measured=_measured(ratios=(1.0, float("nan")), rms=(0.01, 1e-5)), fil=FIL_OK,
                         campaign=CAMPAIGN_OK)
    assert r["ready"]
    r = readiness.assess(measured=_measured(ratios=(1.0, float("nan")), rms=(0.01, 1e-2)), fil=FIL_OK,
                         campaign=CAMPAIGN_OK)
    assert not r["ready"]


def _resolved(measured, *, rad_per_count=(1e-3, 1.92e-3), act=(20.0, 1000.0), rms_u=(5.0, 0.0046),
              peak_u=(8.0, 0.01)):
    out = copy.deepcopy(measured)
    out["tracking"]["outputs"] = ["shoulder (rad)", "finger (rad)"]
    out["resolution"] = {"joints": ["shoulder", "finger"], "rad_per_count": list(rad_per_count), "pwm_counts": 6000,
                         "actuator_constant": list(act), "torque_step": [a / 6000 for a in act],
                         "ideal_rms_torque": list(rms_u), "ideal_peak_torque": list(peak_u),
                         "velocity_noise_rms": [0.1, 0.2]}
    return out


def test_a_measured_joint_is_judged_against_its_counts_quantization_noise():
    """A joint whose ideal-state error (5e-6 rad) is far below one count (1.92 mrad) is judged against the ideal
    error and the count's quantization noise Delta / sqrt(12) in quadrature (closed form), at most 3 x."""
    quant = 1.92e-3 / np.sqrt(12.0)
    allowed = np.sqrt(5e-6 ** 2 + quant ** 2)
    for rms, ok in ((2.9 * allowed, True), (3.1 * allowed, False)):
        m = _resolved(_measured(ratios=(1.0, rms / 5e-6), rms=(0.01, rms)))
        gate = [g for g in readiness.measured_loop_bounds(m) if g["name"].endswith("ideal state")][0]
        assert gate["pass"] is ok, gate
        assert f"{rms / allowed:.3g} x" in gate["figure"] and f"{quant:.3g}" in gate["figure"]
    # without the board's resolution (no measured joint) the ratio to the ideal alone is judged, as before
    gate = [g for g in readiness.measured_loop_bounds(_measured(ratios=(1.0, 300.0), rms=(0.01, 1.5e-3)))
            if g["name"].endswith("ideal state")][0]
    assert not gate["pass"]


def test_a_failed_measured_loop_names_the_boards_limit():
    """The torque step (actuator constant / PWM counts: 1000 / 6000 = 0.167 N m) above a tenth of the ideal loop's
    RMS torque names [board] actuator_constant; a saturated loop whose ideal run needs more than 90 % of a
    joint's full-duty torque names that joint and the pose; otherwise the counts and the velocity estimate."""
    m = _resolved(_measured(ratios=(1.0, 400.0), rms=(0.01, 0.02)))
    text = "; ".join(readiness.assess(measured=m, fil=FIL_OK, campaign=CAMPAIGN_OK)["reasons"])
    assert "torque step on joint 'finger'" in text and "0.167" in text and "actuator_constant" in text
    m = _resolved(_measured(saturated=400), peak_u=(19.5, 0.001), rms_u=(5.0, 0.1))
    text = "; ".join(readiness.assess(measured=m, fil=FIL_OK, campaign=CAMPAIGN_OK)["reasons"])
    assert "joint 'shoulder''s 20 at full duty (97.5 %" in text and "[reference]" in text
    m = _resolved(_measured(ratios=(1.0, 400.0), rms=(0.01, 0.02)), act=(20.0, 1.0), rms_u=(5.0, 0.1))
    text = "; ".join(readiness.assess(measured=m, fil=FIL_OK, campaign=CAMPAIGN_OK)["reasons"])
    assert "resolves joint 'finger' to 0.00192 rad" in text and "synth-build --tune" in text


def test_no_board_or_no_image_is_not_applicable():
    r = readiness.assess(measured={"applies": False, "reason": "linear design"}, fil="n/a", campaign=CAMPAIGN_OK)
    assert r["applies"] is False and readiness.summary_cell(r).startswith("not applicable")
    # a design built without its target (codegen target = false): no image to flash, nothing to decide
    r = readiness.assess(measured=_measured(), fil="skipped: no target build", campaign=CAMPAIGN_OK)
    assert r["applies"] is False and "no firmware image was built" in r["reason"]


def test_withheld_image_leaves_the_sources_and_the_reasons(tmp_path):
    fw = tmp_path / "firmware"
    fw.mkdir()
    for name in ("p.elf", "p.bin", "p_main.c", "p.map"):
        (fw / name).write_text("x")
    removed = readiness.withhold_image(fw, {"reasons": ["short campaign: 0 of 32 runs"]})
    assert removed == ["p.bin", "p.elf"]
    assert sorted(f.name for f in fw.iterdir()) == ["NOT_READY.md", "p.map", "p_main.c"]
    assert "0 of 32 runs" in (fw / "NOT_READY.md").read_text()


def _unready_design(tmp_path, mode):
    """arm2_pdff with a board that cannot carry it: a 2 Hz velocity filter and the duty a period late."""
    src = ROOT / "designs" / "arm2_pdff.toml"
    text = src.read_text()
    cfg = tomllib.loads(text)
    assert cfg["board"]["measured_loop"] == "gate" and "campaign" in cfg
    text = (text.replace(f"cutoff_hz = {cfg['board']['cutoff_hz']}", "cutoff_hz = 2.0")
            .replace('measured_loop = "gate"', f'measured_loop = "{mode}"\noutput_timing = "next_tick"'))
    assert tomllib.loads(text)["board"] == {**cfg["board"], "cutoff_hz": 2.0, "measured_loop": mode,
                                            "output_timing": "next_tick"}
    path = tmp_path / f"arm2_unready_{mode}.toml"
    path.write_text(text)
    return path


def test_a_design_that_is_not_ready_ships_no_image(tmp_path):
    out = build(_unready_design(tmp_path, "report"), tmp_path / "out", duration=0.5, with_plots=False,
                check_golden=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["board_readiness"]["applies"] and not m["board_readiness"]["ready"]
    fw = out / "firmware"
    assert not list(fw.glob("*.elf")) and not list(fw.glob("*.bin")) and (fw / "NOT_READY.md").is_file()
    assert list(fw.glob("*.c"))  # the sources stay: the report describes them
    assert "**Ready to flash: no** (no firmware image was installed)" in (out / "report.md").read_text()
    summary = (tmp_path / "out" / "summary.md").read_text() if (tmp_path / "out" / "summary.md").exists() else ""
    assert summary == "" or "**no**" in summary


def test_a_gated_design_that_is_not_ready_fails_and_installs_nothing(tmp_path):
    path = _unready_design(tmp_path, "gate")
    with pytest.raises(VerificationFailed, match="board readiness: not ready to flash"):
        build(path, tmp_path / "out", duration=0.5, with_plots=False, check_golden=False)
    # nothing of the build is installed; the refusal leaves its figures alone (issue 29, verify.driver.refused)
    assert [f.name for f in (tmp_path / "out" / path.stem).iterdir()] == ["refused.md"]


def test_the_image_of_a_ready_design_is_installed(tmp_path):
    cfg_text = (ROOT / "designs" / "biped6_pid.toml").read_text()
    assert 'measured_loop = "report"' not in cfg_text  # a design that gates its readiness
    out = build(ROOT / "designs" / "biped6_pid.toml", tmp_path / "out", duration=0.5, with_plots=False,
                check_golden=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["board_readiness"]["ready"] and list((out / "firmware").glob("*.elf"))
    assert not (out / "firmware" / "NOT_READY.md").exists()
    assert copy.deepcopy(m["loop_margins"]["gate"]["pass"]) is True


def test_the_report_quotes_the_design_files_reason():
    lines = readiness.design_file_reason(ROOT / "designs" / "arm3_hinf_block.toml")
    assert lines and any("dB" in line for line in lines)  # the margins sweep of the family's gains
    r = readiness.assess(measured=_measured(saturated=500), fil=FIL_OK, campaign=CAMPAIGN_OK)
    r["design_file_reason"] = ["no gains reach +-6 dB"]
    text = "\n".join(readiness.verdict_lines(r))
    assert "The design file's reason" in text and "> no gains reach +-6 dB" in text
