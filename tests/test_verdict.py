"""verify.reporting.verdict and the scope label of a build (issue 29): verdicts that never overstate.

Every build's console line begins with its verdict (ready to flash, not ready with the failing gates, no board,
refused) and names only the checks that applied; a report says "Full verification" only when the run, the
campaign with its statement's N and firmware in the loop all ran at full length.
"""

import contextlib
import io
import json
from pathlib import Path

import pytest

from verify.driver import pipeline
from verify.reporting.report import FULL_VERIFICATION, SHORT_RUN, verification_scope
from verify.reporting.verdict import build_verdict, passed_checks

from tests.test_report import BARE_DESIGN, BARE_OWN_RUN_S

DESIGNS = Path(__file__).resolve().parent.parent / "designs"


def _main(argv) -> tuple[int, str]:
    """``synth-build argv``: its exit code and what it printed (stdout and stderr, in order)."""
    text = io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
        rc = pipeline.main(argv)
    return rc, text.getvalue()


def _line(printed: str, design: Path) -> str:
    """The build's console line: the one after its ``== <design>`` header."""
    lines = printed.splitlines()
    return lines[lines.index(f"== {design}") + 1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A design without a campaign or a board at its full length, a seed design (seed 002) at its full length,
    and a design that is not ready to flash (seed 000's H-infinity PD + gravity arm, `measured_loop = "report"`:
    the law's own exact-state loop has less margin than the gate asks), each by the command
    line, without golden figures (so that the golden check does not apply)."""
    root = tmp_path_factory.mktemp("verdicts")
    bare = root / "bare_preview.toml"
    bare.write_text(BARE_DESIGN, encoding="utf-8")
    out = root / "out"
    got = {}
    for name, path, extra in (("bare", bare, []), ("seed", DESIGNS / "arm2_pdff.toml", []),
                              ("not_ready", DESIGNS / "arm3_hinf_pd_gravity.toml", ["--duration", "0.5"])):
        rc, printed = _main([*extra, "--no-plots", "--no-golden", "--out", str(out), str(path)])
        got[name] = {"rc": rc, "line": _line(printed, path),
                     "metrics": json.loads((out / path.stem / "metrics.json").read_text()),
                     "report": (out / path.stem / "report.md").read_text(encoding="utf-8")}
    got["summary"] = (out / "summary.md").read_text(encoding="utf-8")
    return got


def test_the_console_line_begins_with_the_verdict(runs):
    assert runs["seed"]["rc"] == 0 and runs["seed"]["line"].startswith("ready to flash: ")
    assert runs["bare"]["rc"] == 0 and runs["bare"]["line"].startswith("no board: ")
    # built as its design file asks (host C and report, no image), and says first that it is not ready
    r = runs["not_ready"]
    assert r["rc"] == 0 and r["line"].startswith("not ready (failing gates: ")
    failing = [g["name"] for g in r["metrics"]["board_readiness"]["gates"] if g["applies"] and not g["pass"]]
    assert failing and r["line"].startswith(f"not ready (failing gates: {', '.join(failing)}): ")
    assert "loop margins" in failing  # the gate its design file gives the reason for


def test_the_console_line_names_only_the_checks_that_applied(runs):
    for name in ("bare", "seed", "not_ready"):
        m, line = runs[name]["metrics"], runs[name]["line"]
        named = line.split("; checks passed: ", 1)[1].split("; per-step", 1)[0].split(", ")
        assert named == [c["name"] for c in m["checks"] if c["status"] == "pass"], name
        not_applied = {c["name"] for c in m["checks"] if c["status"] == "not applicable"}
        assert "golden" in not_applied and not not_applied & set(named), (name, not_applied & set(named))
    # the bare design has no certificate, board, image or campaign: none of them is named
    assert not {"certificate", "pil", "firmware_in_the_loop", "campaign"} & set(passed_checks(runs["bare"]["metrics"]))


def test_no_campaign_is_never_a_full_verification(runs):
    r = runs["bare"]
    scope = r["metrics"]["scope"]
    assert scope["run_s"] == scope["design_run_s"] == BARE_OWN_RUN_S  # the whole run of the design
    assert scope["short"] and any(s.startswith("no campaign") for s in scope["shortfalls"])
    assert FULL_VERIFICATION not in r["report"]
    assert f"**{SHORT_RUN}**: no campaign (the design file has no [campaign] table)" in r["report"]
    row = next(x for x in runs["summary"].splitlines() if x.startswith("| [bare_preview]"))
    assert f"| {BARE_OWN_RUN_S:g} s of {BARE_OWN_RUN_S:g} s | no campaign | **{SHORT_RUN}** |" in row


def test_a_seed_design_at_its_full_length_is_short_by_its_campaign_and_its_firmware_run(runs):
    r = runs["seed"]
    scope = r["metrics"]["scope"]
    assert scope["run_s"] == scope["design_run_s"] == 2.0  # arm2_pdff's whole circle
    fil = r["metrics"]["firmware_in_the_loop"]["window_s"]
    assert fil < scope["design_run_s"]  # make synth's window of the image (make fil runs all of it)
    assert scope["shortfalls"] == [
        "the campaign has 32 of the 1375 runs its statement needs",
        "each campaign run is 1 s of the full campaign's 2 s",
        f"firmware in the loop ran {fil:g} s of the design's 2 s (`make fil` runs all of it)"]
    assert FULL_VERIFICATION not in r["report"] and f"**{SHORT_RUN}**" in r["report"]


def _campaign(runs: int, required: int, run_s: float) -> dict:
    return {"applies": True, "runs": runs, "required_runs": required, "duration_s": run_s, "epsilon": 0.01,
            "delta": 1e-6}


def test_full_verification_needs_every_part_at_full_length():
    """The label is "full" for the whole statement only; each part cut short or left out makes it short."""
    full = dict(command="c", run_s=2.0, design_run_s=2.0, campaign=_campaign(1375, 1375, 2.0),
                full_campaign_run_s=2.0, firmware_loop={"window_s": 2.0})
    assert not verification_scope(**full)["short"]
    cuts = {"run_s": 1.0, "campaign": _campaign(1374, 1375, 2.0), "full_campaign_run_s": 3.0,
            "firmware_loop": {"window_s": 0.5}}
    for key, value in cuts.items():
        scope = verification_scope(**{**full, key: value})
        assert scope["short"] and len(scope["shortfalls"]) == 1, (key, scope["shortfalls"])
    missing = {"campaign": {"applies": False, "reason": "the design file has no [campaign] table"},
               "firmware_loop": "skipped: no target build"}
    for key, value in missing.items():
        scope = verification_scope(**{**full, key: value})
        assert scope["short"] and scope["shortfalls"][0].startswith("no "), (key, scope["shortfalls"])
    # a design without a board: firmware in the loop is no part of its statement
    assert not verification_scope(**{**full, "firmware_loop": {"applies": False, "reason": "no board"}})["short"]
    # the full campaign's page holds the campaign alone
    page = verification_scope(**{**full, "run_s": None, "design_run_s": None, "firmware_loop": None})
    assert page["short"] and "the campaign alone" in page["shortfalls"][0]


def test_the_verdict_of_a_board_design_without_an_image_is_not_ready():
    ready = {"applies": False, "ready": None, "reason": "no firmware image was built (skipped: no target build)"}
    m = {"board_readiness": ready, "measured_loop": {"applies": True}}
    assert build_verdict(m) == "not ready (no firmware image was built (skipped: no target build))"
    assert build_verdict({**m, "measured_loop": {"applies": False, "reason": "linear design"}}) == "no board"
