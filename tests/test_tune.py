"""verify.driver.tune: a mistuned design tuned to a ready build, the same seed the same search, the TOML it writes."""

import json
import tomllib
from pathlib import Path

import pytest

from verify.driver import design_file, search, stages, toml_out, tune
from verify.driver.pipeline import build

DESIGNS = Path(__file__).resolve().parent.parent / "designs"


def _mistuned(tmp_path):
    """arm2_pdff with the filtered difference cut at the default rate/20 = 50 Hz (its own comment: +-3.7 dB,
    below the gate's +-6 dB), a small search budget, and no comparisons or variants."""
    text = (DESIGNS / "arm2_pdff.toml").read_text().replace("cutoff_hz = 150.0", "cutoff_hz = 50.0")
    text += "\n[tune]\nlinear_candidates = 10\nbuilds = 2\nminutes = 5.0\nseed = 3\n"
    path = tmp_path / "arm2_mistuned.toml"
    path.write_text(text)
    return path


def test_the_same_seed_gives_the_same_search(tmp_path):
    path = _mistuned(tmp_path)
    st = stages.prepare(path)
    spec, _ = stages.board_of(st)
    wide = dict(st.cfg["tune"], linear_candidates=200)  # past the structured candidates: the seeded sample
    a = search.candidates(st, wide, spec)
    b = search.candidates(st, wide, spec)
    assert [c.overrides for c in a] == [c.overrides for c in b]
    assert a[0].overrides == {} and len(a) > 2
    other = search.candidates(st, dict(wide, seed=4), spec)
    assert [c.overrides for c in other] != [c.overrides for c in a]


def test_a_mistuned_design_is_tuned_to_a_ready_build(tmp_path):
    path = _mistuned(tmp_path)
    res = tune.run(path, tmp_path / "out", build=build, with_plots=False, duration=1.0)
    base = res["candidates"][0]
    assert base["options"] == {} and base["bound_by"] == "loop margins"  # the mistuned design fails its margins
    assert res["chosen"] is not None and res["chosen"] != {}
    folder = Path(res["build"])
    m = json.loads((folder / "metrics.json").read_text())
    assert m["board_readiness"]["ready"]
    tuned = folder / "tuned.toml"
    cfg = design_file.validate(tomllib.loads(tuned.read_text()), path)  # a design file the toolchain reads
    for key, value in res["chosen"].items():
        node = cfg
        for part in key.split("."):
            node = node[part]
        assert node == value
    assert "## Tuning" in (folder / "report.md").read_text()
    assert (folder / "tuning.md").read_text().count("\n| ") >= len(res["candidates"])


@pytest.mark.parametrize("value, text", [(True, "true"), (3, "3"), (0.1, "0.1"), ("a \"b\"", '"a \\"b\\""'),
                                         ([1.0, 2.5], "[1.0, 2.5]"), (float("inf"), "inf")])
def test_toml_values_read_back(value, text):
    assert toml_out.toml_value(value) == text
    assert tomllib.loads(f"x = {text}")["x"] == value


def test_a_whole_design_file_round_trips():
    cfg = design_file.read(DESIGNS / "arm3_hinf_block.toml")
    assert tomllib.loads(toml_out.to_toml(cfg, header="a\nb")) == cfg


def test_advice_names_only_knobs_measured_to_help_and_never_the_files_own(tmp_path):
    """seed 000's Block Control with the filtered difference: its loop is unstable; the advice names the
    observer (measured: from unstable to stable), and no step repeats a setting of the file."""
    from verify.driver import advice

    text = (DESIGNS / "arm3_hinf_block.toml").read_text().split("\n[[variants]]")[0]
    text = text.replace('compare_with = ["arm3_hinf_pd_gravity", "arm3_hinf_continuous"]', "")
    # the file's own estimator lines go (the design ships on the observer): the default filtered difference
    text = "\n".join(line for line in text.splitlines() if not line.startswith(("estimator", "observer_")))
    path = tmp_path / "arm3_block.toml"
    path.write_text(text)
    st = stages.prepare(path)
    spec, _ = stages.board_of(st)
    assert spec.estimator == "filtered_difference"
    steps = advice.neighbours(st, spec)
    assert ('[board] estimator = "observer"', {"board": {"estimator": "observer"}}) in steps
    assert all(ov.get("board", {}).get("cutoff_hz") != spec.cutoff_hz for _, ov in steps)
    words = advice.margin_advice(st, spec, base_score=float("-inf"), exact_score=None)
    assert 'estimator = "observer"' in words and "from unstable" in words


def test_advice_names_the_laws_own_limit_when_no_step_passes(monkeypatch):
    """A step that helps but does not pass, on a law whose own exact-state loop already misses the requirement:
    the advice names the step with its figures and the law's limit, not a search that cannot get past it."""
    from verify.driver import advice

    def fake_linear(st, c, points_n=None):
        c.score, c.margins, c.margins_pass = -0.5, "stable; all joints ±1.3 dB, 8.7°", False

    monkeypatch.setattr(advice, "neighbours", lambda st, spec: [("[law.options] gamma = 6.4",
                                                                 {"law": {"options": {"gamma": 6.4}}})])
    monkeypatch.setattr(search, "linear", fake_linear)
    words = advice.margin_advice(None, None, base_score=-0.6, exact_score=-0.4)
    assert "gamma = 6.4 (stable; all joints ±1.3 dB, 8.7°; the least slack by 0.1 to -0.5)" in words
    assert "the law's own loop on the exact state" in words and "-0.4" in words and "--tune" not in words
    words = advice.margin_advice(None, None, base_score=-0.6, exact_score=0.2)  # the law has the margin
    assert "synth-build --tune searches them together" in words


def test_a_design_without_a_board_is_built_as_it_stands(tmp_path):
    """--tune on a design with no board (seed 001's cart-table): nothing to tune against, so the design is built
    as it stands and the command succeeds, saying why (a robot of more than 8 joints is the other case)."""
    import contextlib
    import io

    from verify.driver import pipeline

    text = io.StringIO()
    with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
        rc = pipeline.main(["--tune", "--no-plots", "--duration", "1.0", "--out", str(tmp_path / "out"),
                            str(DESIGNS / "cart_table_preview.toml")])
    assert rc == 0, text.getvalue()
    assert "no board, nothing to tune" in text.getvalue()
    assert (tmp_path / "out" / "cart_table_preview" / "report.md").is_file()
    res = tune.run(DESIGNS / "cart_table_preview.toml", tmp_path / "again", build=build, with_plots=False,
                   duration=1.0)
    assert res["no_board"] and res["candidates"] == [] and not res["build"].startswith("failed")
