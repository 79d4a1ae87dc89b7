"""verify.checks.requirements: the board gates' requirements are the design file's, with today's defaults."""

import pytest

from synth.options import OptionError
from verify.checks import loop_margins, readiness
from verify.checks.requirements import requirements


def test_the_defaults_are_the_gates_constants():
    r = requirements(None)
    assert (r.gain_margin_db, r.phase_margin_deg, r.delay_over_latency) == (
        loop_margins.GAIN_MARGIN_MIN_DB, loop_margins.PHASE_MARGIN_MIN_DEG, loop_margins.DELAY_MARGIN_OVER_LATENCY)
    assert (r.saturated_share, r.error_ratio) == (readiness.MAX_SATURATED_SHARE, readiness.MAX_ERROR_RATIO_TO_IDEAL)
    assert r.changed == () and "all defaults" in r.lines()[0]


def test_a_changed_requirement_needs_its_reason():
    with pytest.raises(OptionError, match="reason"):
        requirements({"gain_margin_db": 3.5})
    r = requirements({"gain_margin_db": 3.5, "reason": "the law's own loop has 3.8 dB"})
    assert r.changed == ("gain_margin_db",)
    assert "**changed** from 6.0" in r.lines()[0] and "the law's own loop has 3.8 dB" in r.lines()[0]


@pytest.mark.parametrize("table, words", [({"gain_margin": 3.0}, "gain_margin"), ({"saturated_share": 1.5}, "1"),
                                          ({"reason": 3}, "reason")])
def test_bad_requirements_are_refused_naming_the_key(table, words):
    with pytest.raises(OptionError, match=words):
        requirements(table)


def _margins(gain_db, phase_deg):
    rec = {"disk_margin_alpha": 0.5, "disk_gain_margin_upper_db": gain_db, "disk_phase_margin_deg": phase_deg,
           "delay_margin_s": 1.0, "t_s": 0.0}
    return {"latency_s": 1e-4, "stable": True, "spectral_radius": 0.9, "per_joint": {"j": dict(rec)},
            "multiloop": dict(rec), "points": []}


def test_the_gate_judges_by_the_requirements_in_force():
    m = _margins(3.88, 24.8)
    assert not loop_margins.gate(m)[0]
    r = requirements({"gain_margin_db": 3.5, "phase_margin_deg": 22.0, "reason": "stated"})
    assert loop_margins.gate(m, min_gain_db=r.gain_margin_db, min_phase_deg=r.phase_margin_deg)[0]
