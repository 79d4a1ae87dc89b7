"""The README's figures are golden figures, and its example runs.

Each number the README quotes about a design is listed here with the
golden figure it comes from (``designs/golden/<design>.json``, full run)
and the precision it is quoted at: a figure that drifts fails the golden
check of `make synth` and this test fails until the README says the new
number; a README edit that no golden figure supports fails too.
"""

import json
import re
from pathlib import Path

import pytest

#: the README example's two closed loops agree to this (rad): float32 against double through a
#: stable 1 s loop; 100x the measured 9.5e-9, far below any real disagreement (> 1e-4)
EXAMPLE_AGREEMENT_RAD = 1e-6

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")

#: (design, golden key (full run), how it is quoted, transform, the README text that must contain it)
QUOTED = [
    ("arm2_pdff", "design_summary.k_M", "{:.4f}", None, "k_M = {}"),
    ("arm2_pdff", "design_summary.k_C1", "{:.4f}", None, "k_C1 = {}"),
    ("arm2_pdff", "design_summary.k_C2", "{:.4f}", None, "k_C2 = {}"),
    ("arm2_pdff", "design_summary.k_g", "{:.2f}", None, "k_g = {}"),
    ("arm2_pdff", "design_summary.Kp_diag.0", "{:.0f}", None, "Kp = {} >"),
    ("arm2_pdff", "design_summary.kp_lower_bound", "{:.1f}", None, "> {}, Kv"),
    ("arm2_pdff", "design_summary.Kv_diag.0", "{:.1f}", None, "Kv = {} >"),
    ("arm2_pdff", "design_summary.kv_lower_bound", "{:.2f}", None, "> {};"),
    ("arm2_pdff", "scenario.numpy_cartesian_error_max_second_half_m", "{:.3f}", 1e3, "within {} mm of the circle"),
    ("arm2_pdff", "scenario.numpy_cartesian_error_max_m", "{:.1f}", 1e3, "start transient {} mm"),
    ("arm3_hinf_block", "scenario.gain_lambda_by_reading.paper.0", "{:.4f}", None, "λ0 = {},"),
    ("arm3_hinf_block", "scenario.gain_lambda_by_reading.paper.1", "{:.4f}", None, "λ1 = {} against"),
    ("arm3_hinf_block", "scenario.hinf_block_rise_time_10pct_s", "{:.2f}", None, "10 % rise {} s vs"),
    ("arm3_hinf_block", "scenario.hinf_pd_gravity_rise_time_10pct_s", "{:.2f}", None, "vs {} s, set by the ramp"),
    ("arm3_hinf_block", "scenario.hinf_continuous_rise_time_10pct_s", "{:.2f}", None, "faster (0.77 vs {} s)"),
    ("arm3_hinf_block", "scenario.hinf_block_steady_rms_error_rad.2", "{:.4f}", None, "steady RMS {} vs"),
    ("arm3_hinf_block", "scenario.hinf_pd_gravity_steady_rms_error_rad.0", "{:.4f}", None, "vs {} rad), lower"),
    ("arm3_hinf_block", "scenario.hinf_continuous_steady_rms_error_rad.2", "{:.4f}", None, "(0.0223 vs {} rad)"),
    ("arm3_hinf_block", "scenario.hinf_block_mse_final", "{:.3f}", None, "lower MSE ({} vs"),
    ("arm3_hinf_block", "scenario.hinf_pd_gravity_mse_final", "{:.3f}", None, "vs {}), not faster"),
    ("arm3_hinf_block", "scenario.hinf_continuous_mse_final", "{:.3f}", None, "higher MSE (0.259 vs {})"),
    ("cart_table_preview", "variants_summary.rms_pp", "{:.2f}", None, "reproduce it to {} points RMS"),
    ("cart_table_preview", "variants_summary.at_axis_dt.best_rms_pp", "{:.1f}", None, "closer than {} points"),
    ("cart_table_lmi", "variants_summary.rms_pp", "{:.1f}", None, "ours 0 %, {} points RMS off"),
    ("biped6_blf", "scenario.barrier.numpy.margin_min", "{:.3f}", None, "smallest margin {})"),
    ("biped6_blf", "scenario.comparison.ratios.J_e_hip_blf_over_pid", "{:.1f}", None, "ratios {}/"),
    ("biped6_blf", "scenario.comparison.ratios.J_e_knee_blf_over_pid", "{:.0f}", None, "/{} and"),
    ("biped6_blf", "scenario.comparison.ratios.J_c_hip_pid_over_blf", "{:.2f}", None, "and {}/"),
    ("biped6_blf", "scenario.comparison.ratios.J_c_knee_pid_over_blf", "{:.2f}", None, "/{} against"),
    ("arm3_pdff_waypoints", "scenario.numpy.worst_rms_error", "{:.4f}", None, "worst RMS joint error {} rad, range"),
    ("biped6_sinusoids_hinf_continuous", "scenario.numpy.worst_rms_error", "{:.4f}", None,
     "worst RMS joint error {} rad |"),
]


def golden_values(design: str, sec: str = "full") -> dict:
    """The pinned values of a section of ``designs/golden/<design>.json``: dotted key -> value.

    Reads either format: a flat value per key, or an entry ``{"value", "class", "spread", "tol"}``
    (``{"min", "class": "at_least"}`` for a lower bound), as verify.checks.golden writes them now.
    """
    data = json.loads((ROOT / "designs" / "golden" / f"{design}.json").read_text(encoding="utf-8"))
    out = {}
    for key, e in (data.get(sec) or {}).items():
        if isinstance(e, dict) and "class" in e:
            out[key] = e["min"] if e["class"] == "at_least" else e["value"]
        else:
            out[key] = e
    return out


def _lookup_flat(design, key):
    """Golden values by dotted key; an index into a list value follows a final .N."""
    full = golden_values(design)
    if key in full:
        return full[key]
    head, _, idx = key.rpartition(".")
    return full[head][int(idx)]


@pytest.mark.parametrize("design, key, fmt, scale, text", QUOTED, ids=[f"{q[0]}:{q[1]}" for q in QUOTED])
def test_quoted_figure_is_the_golden_one(design, key, fmt, scale, text):
    value = _lookup_flat(design, key) * (scale or 1.0)
    quoted = text.format(fmt.format(value).replace("-", "−"))
    assert quoted in README, f"README should say {quoted!r} ({design} {key} = {value})"


def test_biped_hinf_block_window_range_is_the_golden_one():
    full = golden_values("biped6_hinf_block")
    vals = [v for k, vs in full.items() if k.startswith("scenario.rms_error_") for v in vs]
    assert f"RMS joint error {min(vals):.4f}–{max(vals):.4f} rad per window" in README


def test_the_example_runs(tmp_path, monkeypatch):
    block = re.search(r"The same stages by hand.*?```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(tmp_path)  # it writes build/my_arm
    namespace = {}
    exec(compile(block, "README example", "exec"), namespace)  # noqa: S102 - our own README
    assert (tmp_path / "build" / "my_arm" / "manifest.json").is_file()
    # float32 C against the double numpy step over 1 s of a stable loop (measured 9.5e-9 rad)
    assert abs(namespace["traj_c"].output - namespace["traj_np"].output).max() < EXAMPLE_AGREEMENT_RAD


def _campaign_rows():
    """The README's short-campaign table: design -> its cells."""
    block = README.split("## Robustness campaigns", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = cells[1:]
    return rows


def test_campaign_table_is_the_golden_short_campaigns():
    rows = _campaign_rows()
    designs = sorted(p.stem for p in (ROOT / "designs").glob("*.toml"))
    assert sorted(rows) == designs, "every design's short campaign has a row"
    for name, cells in rows.items():
        g = golden_values(name)
        n = g["campaign.runs"]
        want = [f"{n - g['campaign.failures']} of {n}", f"{100 * g['campaign.stable_fraction']:.0f} %",
                f"{100 * g['campaign.within_limits_fraction']:.0f} %", str(g["campaign.certificate.runs_outside"]),
                # a figure the perturbation test moves by more than 1 % is not pinned, nor quoted (verify.checks.golden)
                f"{g['campaign.worst_rms_error']:.3g}" if "campaign.worst_rms_error" in g else "not pinned",
                "passes" if g["campaign.nominal.passed"] else "fails"]
        assert cells == want, f"README campaign row of {name}: {cells} (golden: {want})"


def test_the_short_build_campaign_figure_is_the_golden_short_one():
    # the README says why a --duration 0.5 build's campaign differs from the table's (full build), with
    # both figures: the golden short section and the full one
    short, full = golden_values("arm2_pdff", "short"), golden_values("arm2_pdff")
    said = (f"arm2_pdff: {short['campaign.runs'] - short['campaign.failures']} of {short['campaign.runs']} passed "
            f"against {full['campaign.runs'] - full['campaign.failures']} of {full['campaign.runs']} here")
    assert said in " ".join(README.split()), f"README should say {said!r}"


def test_the_readme_points_to_nothing_outside_the_repository():
    # relative links and paths that climb out of the clone (../shared/seeds/ was one)
    outside = re.findall(r"(?<![\w.])\.\./[\w./-]*", README)
    assert not outside, f"README points outside the repository: {outside}"
    assert "shared/seeds" not in README
    for cited in ("Osuna-Ibarra", "Sellami", "Kelly", "Salgado", "1994", "2015", "2017", "2019",
                  "PD control with computed feedforward of robot manipulators: a design procedure"):
        assert cited in " ".join(README.split()), f"README should cite the seed papers ({cited!r})"



def test_the_designs_said_to_ship_are_the_gated_ones():
    """README's "Six of the nine board designs ship": the ones named are the board designs whose readiness gates
    their build (measured_loop = "gate", the default; a gated design that is not ready fails its build, which
    tests/test_designs.py runs), the others say measured_loop = "report" with their reason."""
    import tomllib

    said = README.split("board designs ship an image:", 1)[1].split("\n\n", 1)[0]
    shipped, rest = said.split("do not", 1)
    boards = {}
    for p in sorted((ROOT / "designs").glob("*.toml")):
        cfg = tomllib.loads(p.read_text(encoding="utf-8"))
        if cfg["plant"].get("robot") != "cart_table":  # every robot design has a board; the cart-table none
            boards[p.stem] = cfg.get("board", {}).get("measured_loop", "gate")
    named = set(re.findall(r"`([a-z0-9_]+)`", shipped))
    assert named == {d for d, mode in boards.items() if mode == "gate"}
    assert set(re.findall(r"`([a-z0-9_]+)`", rest)) >= {d for d, mode in boards.items() if mode == "report"}
    words = {6: "Six", 7: "Seven", 5: "Five", 4: "Four"}
    assert said.strip() and README.count(f"{words[len(named)]} of the {_number(len(boards))} board designs ship")


def _number(n: int) -> str:
    return {9: "nine", 10: "ten", 8: "eight"}[n]
