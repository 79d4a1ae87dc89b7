"""verify.reporting.report: tables and plots from metrics (the end-to-end test writes whole reports)."""

import numpy as np

from verify.loops.closed_loop import Trajectory
from verify.reporting.report import checks_lines, plot_tracking, variants_lines


def test_checks_table_shows_each_check_and_its_figures():
    lines = checks_lines([{"name": "per_step", "pass": True, "figures": "worst |du| / float32 bound = 0.31"},
                          {"name": "joint_range", "pass": False, "figures": "q1 reaches 5.79 rad at 0.31 s"}])
    text = "\n".join(lines)
    assert "| per_step | pass | worst \\|du\\| / float32 bound = 0.31 |" in text
    assert "| joint_range | **FAIL** | q1 reaches 5.79 rad at 0.31 s |" in text


def test_variants_table_sets_ours_beside_the_paper():
    rows = [{"name": "R = 1", "grid": {"law.options.n_preview": 10}, "paper": {"overshoot_pct": 36.48},
             "metrics": {"overshoot_pct": 36.123456, "constraints_hold": True, "series": [1, 2]}, "error": None},
            {"name": "R = 1", "grid": {"law.options.n_preview": 1}, "paper": {"overshoot_pct": 36.48},
             "metrics": None, "error": "DARE has no stabilizing solution"}]
    lines = variants_lines(rows)
    assert lines[2] == "| variant | law.options.n_preview | constraints_hold | overshoot_pct | paper overshoot_pct |"
    assert lines[4] == "| R = 1 | 10 | yes | 36.12 | 36.48 |"  # lists are not tabulated
    assert lines[5].startswith("| R = 1 | 1 | no design: DARE has no stabilizing solution")
    assert variants_lines([]) == []


def test_tracking_plots_are_written(tmp_path):
    n = 50
    t = np.arange(n) * 0.01
    tr = Trajectory(t=t, x=np.zeros((n + 1, 2)), y=np.zeros((n, 2)), r=np.zeros((n, 3)),
                    u=np.sin(t)[:, None], status=np.zeros(n, int), desired=np.cos(t)[:, None],
                    output=np.cos(t)[:, None] * 0.9, disturbance=np.zeros((n, 1)), period=0.01)
    files = plot_tracking({"numpy": tr, "generated_c": tr}, tmp_path, output_names=("q (rad)",), u_names=("tau",),
                          u_max=np.array([1.0]), title="toy")
    assert files and all((tmp_path / f).stat().st_size > 1000 for f in files)
    assert {(tmp_path / f).read_bytes()[:8] for f in files} == {b"\x89PNG\r\n\x1a\n"}


def test_plot_envelope_keeps_every_peak_and_the_time_order():
    from verify.reporting.report import MAX_PLOT_POINTS, envelope

    rng = np.random.default_rng(5)
    t = np.arange(50_000) * 1e-3
    y = np.sin(t) + 0.01 * rng.standard_normal(t.size)
    y[12_345] = 7.0  # a one-sample spike must survive
    te, ye = envelope(t, y)
    assert te.size <= MAX_PLOT_POINTS and np.all(np.diff(te) >= 0)
    assert ye.max() == y.max() == 7.0 and ye.min() == y.min()
    assert set(te) <= set(t)
    short_t, short_y = envelope(t[:100], y[:100])
    assert short_t is not None and np.array_equal(short_y, y[:100])


# ----------------------------------------------------------------------------
# whole builds (issue 23): what a report says it verified, where a build writes, readable tables,
# checks that do not apply

import json  # noqa: E402
import re  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from verify.driver import pipeline  # noqa: E402

DESIGNS = Path(__file__).resolve().parent.parent / "designs"

#: a cart-table preview design with nothing but the law: no board (a linear plant), no certificate (the
#: preview law has none), no campaign table, no target build; its own run is n_samples x dt = 20 s
BARE_DESIGN = """
title = "bare preview law"
[plant]
robot = "cart_table"
[plant.options]
dt = 0.2
zc = 0.48
[law]
family = "preview"
rate_hz = 5.0
[law.options]
R = 1.0
Q = 0.01
n_preview = 10
[scenario]
kind = "zmp_step"
step = 0.1
n_samples = 100
[codegen]
prefix = "bare"
target = false
"""
BARE_OWN_RUN_S = 100 * 0.2


def json_cells(text: str) -> list[str]:
    """Cells of the markdown tables of ``text`` that hold JSON: an object or array of quoted items, a quoted key.

    (An interval such as ``[0.01, 0.36] kg m^2`` is words, not JSON.)
    """
    bad = []
    for line in text.splitlines():
        if not line.startswith("|"):
            continue
        for cell in re.split(r"(?<!\\)\|", line.strip().strip("|")):
            c = cell.strip()
            if re.search(r"[\[{]\s*[\"']", c) or re.search(r"[\"']\s*:\s", c):
                bad.append(c)
    return bad


def test_json_cells_finds_what_the_old_report_pasted():
    # the pre-issue-23 report's cell (json.dumps of the joint limits) and a Python repr are found; words are not
    assert json_cells('| joint_limits | {"numpy": {"position": {"samples": 501}}} |')
    assert json_cells("| sizes | {'text': 968} |") and json_cells('| v | ["a", "b"] |')
    assert not json_cells("| torque.at_limit | joint elbow, samples 2, first_time_s 0 | counts [410, 410] |")


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """Two builds by the command line from an empty folder, --out and the cache elsewhere."""
    root = tmp_path_factory.mktemp("issue23")
    empty, out, cache = root / "empty", root / "out", root / "cache"
    empty.mkdir()
    bare = root / "designs" / "bare_preview.toml"
    bare.parent.mkdir()
    bare.write_text(BARE_DESIGN, encoding="utf-8")
    argv = ["--duration", "0.2", "--no-plots", "--no-golden", "--out", str(out), str(DESIGNS / "arm2_pdff.toml")]
    argv_bare = ["--duration", "1.0", "--no-plots", "--out", str(out), str(bare)]
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(empty)
        mp.delenv("SYNTH_CACHE_DIR", raising=False)
        mp.setenv("XDG_CACHE_HOME", str(cache))
        assert pipeline.main(argv) == 0
        assert pipeline.main(argv_bare) == 0
    return {"empty": empty, "out": out, "cache": cache, "argv": argv, "argv_bare": argv_bare}


def _metrics(builds, name):
    return json.loads((builds["out"] / name / "metrics.json").read_text())


def _report(builds, name):
    return (builds["out"] / name / "report.md").read_text(encoding="utf-8")


def test_a_build_writes_nothing_in_the_folder_it_runs_in(builds):
    assert list(builds["empty"].iterdir()) == []
    # the compiled integrators went to the cache the docs name ($XDG_CACHE_HOME/synth-toolchain)
    assert list((builds["cache"] / "synth-toolchain").glob("*.so"))


def test_summary_names_the_command_and_marks_the_short_runs(builds):
    text = (builds["out"] / "summary.md").read_text(encoding="utf-8")
    assert "Written by `python -m verify.driver.pipeline " + " ".join(builds["argv_bare"]) + "`" in text
    rows = {r.split("]")[0].strip("| ["): r for r in text.splitlines() if r.startswith("| [")}
    assert set(rows) == {"arm2_pdff", "bare_preview"}
    assert f"| 1 s of {BARE_OWN_RUN_S:g} s | no campaign | **short run: not a full verification** |" \
        in rows["bare_preview"]
    # arm2_pdff: its circle lasts 2 s (designs/arm2_pdff.toml), the full campaign's runs too; this one: 32 of
    # the 1375 runs, 0.2 s each
    assert "| 0.2 s of 2 s | 32 of 1375, each 0.2 s of 2 s | **short run" in rows["arm2_pdff"]


def test_report_says_at_the_top_what_it_verified(builds):
    for name, argv, run in (("arm2_pdff", "argv", "0.2 s"), ("bare_preview", "argv_bare", "1 s")):
        text = _report(builds, name)
        top = text.split("## Design", 1)[0]
        assert "**short run: not a full verification**" in top
        assert "Written by `python -m verify.driver.pipeline " + " ".join(builds[argv]) + "`" in top
        assert f"| run length | {run} |" in top
    top = _report(builds, "arm2_pdff").split("## Design", 1)[0]
    assert "| robustness campaign | 32 runs of 0.2 s | 1375 runs of 2 s" in top
    scope = _metrics(builds, "arm2_pdff")["scope"]
    assert scope["short"] and scope["design_run_s"] == 2.0 and scope["campaign"]["required_runs"] == 1375


def test_no_report_cell_holds_json(builds):
    for name in ("arm2_pdff", "bare_preview"):
        text = _report(builds, name)
        assert not json_cells(text), json_cells(text)[:3]
        assert "**joint_limits**" in text or name != "arm2_pdff"  # the nested figures got their own table


def test_every_inapplicable_check_reads_not_applicable(builds):
    m = _metrics(builds, "bare_preview")
    status = {c["name"]: c["status"] for c in m["checks"]}
    for name in ("certificate", "measured_loop", "firmware_in_the_loop", "campaign", "pil", "budget"):
        assert status.get(name) == "not applicable", (name, status)
    text = _report(builds, "bare_preview")
    for c in m["checks"]:
        row = next(r for r in text.splitlines() if r.startswith(f"| {c['name']} |"))
        assert row.split("|")[2].strip() == {"pass": "pass", "fail": "**FAIL**"}.get(c["status"], c["status"]), row
        if c["status"] == "not applicable":
            assert c["pass"] is True and "pass" not in row.split("|")[2] and c["figures"], c  # and says why
    n_pass = sum(c["status"] == "pass" for c in m["checks"])
    n_na = sum(c["status"] == "not applicable" for c in m["checks"])
    assert f"{n_pass} passed, 0 failed, {n_na} not applicable." in text
    summary = (builds["out"] / "summary.md").read_text(encoding="utf-8")
    assert f"| {n_pass} passed, {n_na} not applicable |" in summary
    # arm2_pdff has a certificate, a board and a campaign: those checks pass there
    s2 = {c["name"]: c["status"] for c in _metrics(builds, "arm2_pdff")["checks"]}
    assert s2["certificate"] == s2["firmware_in_the_loop"] == s2["campaign: certificate"] == "pass"
    assert s2["golden"] == "not applicable"  # --no-golden


def test_checks_table_of_an_older_metrics_file_reads_its_bools():
    lines = checks_lines([{"name": "a", "pass": True, "figures": "x"}, {"name": "b", "pass": False, "figures": "y"},
                          {"name": "c", "pass": True, "status": "not applicable", "figures": "no board"}])
    assert "| a | pass | x |" in lines and "| b | **FAIL** | y |" in lines
    assert "| c | not applicable | no board |" in lines and "1 passed, 1 failed, 1 not applicable." in lines
