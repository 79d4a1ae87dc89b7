"""Every design file through the whole pipeline on a short window, with its golden figures.

This is the end-to-end test: design file -> plant -> r(t) -> design -> law
-> generated C (host and target) -> closed loops (numpy implementation,
generated C, compared design) -> variants -> checks. A build installs only
when every check passed, so a built design here is a verified one; its
figures are then held to ``designs/golden/<design>.json`` (``"short"``).
"""

import json
from pathlib import Path

import pytest

from verify import attack
from verify.checks import golden
from verify.driver.pipeline import build

DESIGNS = sorted((Path(__file__).resolve().parent.parent / "designs").glob("*.toml"))
#: steps of the seeded attack on each design's generated step, under AddressSanitizer and UBSan
#: (a fraction of a second each); `make fuzz` runs libFuzzer for longer
ATTACK_STEPS = 5_000


@pytest.fixture(scope="module")
def out_root(tmp_path_factory):
    return tmp_path_factory.mktemp("builds")


@pytest.mark.parametrize("design", DESIGNS, ids=[d.stem for d in DESIGNS])
def test_design_builds_verified_and_matches_its_golden_figures(design, out_root, tmp_path):
    # plots only for one design (drawing them is half of a short build; tests/test_report.py and
    # tests/test_pipeline.py check them too)
    out = build(design, out_root, duration=golden.SHORT_DURATION, with_plots=design.stem == "arm2_pdff")
    m = json.loads((out / "metrics.json").read_text())
    assert m["verification"] == "pass"
    names = [c["name"] for c in m["checks"]]
    assert "per_step" in names
    # a golden check that does not apply is still listed (with why): the figures must have been compared
    assert any(c["name"] == "golden" and c.get("status", "pass") != "not applicable" for c in m["checks"]), (f"{design.name} has no short-run golden figures: run `make golden` "
                               "and review designs/golden/")
    assert m["tracking"]["generated_c"]["nonfinite_samples"] == 0
    assert m["per_step"]["samples"] == m["tracking"]["generated_c"]["samples"] > 0
    report = (out / "report.md").read_text(encoding="utf-8")
    # every gating check passed; a board that is not ready (measured_loop = "report") shows its failed
    # gates in the verdict at the top and ships no image
    assert "## Verification" in report
    assert "**FAIL**" not in report.split("## Verification", 1)[1].split("\n## ", 1)[0]
    ready = m.get("board_readiness") or {}
    if ready.get("applies"):
        images = list((out / "firmware").glob("*.elf")) + list((out / "firmware").glob("*.bin"))
        assert bool(images) == ready["ready"], (ready["reasons"], images)
        assert ready["ready"] or "**Ready to flash: no**" in report
    # the generated step of this very build attacked: u finite and limited, documented status bits,
    # z kept on refused input and always inside its stated range (verify.attack)
    proc = attack.run(attack.build(out, dest=tmp_path / "attack"), ATTACK_STEPS, seed=7)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"{ATTACK_STEPS} steps attacked, invariants held" in proc.stdout
