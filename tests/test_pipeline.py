"""verify.driver.pipeline: the gates, comparisons, variants and bad-input errors of a build."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from verify.checks import step_bound, tolerances
from verify.driver.design_file import load as load_design_file
from verify.driver.pipeline import VerificationFailed, build, main

DESIGNS = Path(__file__).resolve().parent.parent / "designs"
#: "it tracks" (ours): the tool within 1 mm of the circle in the second half of a 1 s run (the start
#: transient, an initial velocity error of ~0.9 m/s, has decayed; measured 0.12 mm)
TRACKS_WITHIN_M = 1e-3


def _with(tmp_path, src_name, old, new):
    src = (DESIGNS / src_name).read_text()
    assert old in src
    p = tmp_path / src_name
    p.write_text(src.replace(old, new))
    return p


@pytest.fixture(scope="module")
def arm2_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("build")
    return build(DESIGNS / "arm2_pdff.toml", out, duration=1.0)


def test_arm2_build_tracks_the_circle_and_matches_reference(arm2_build):
    m = json.loads((arm2_build / "metrics.json").read_text())
    # the generated C agrees with the independent numpy step at every step
    ps = m["per_step"]
    assert ps["pass"] and 0.0 < ps["bound"]["max_ratio"] <= 1.0 and ps["bound"]["unbounded"] == 0
    assert "tolerance" not in ps and ps["max_rel_u"] > 0.0
    assert m["per_step"]["samples"] == 1000 and m["verification"] == "pass"
    # ...and over the whole closed loop
    assert m["agreement"]["max_output_diff"] < tolerances.TRAJ_REL_F32
    # it tracks: the tool is within 1 mm of the circle once the start transient
    # (initial velocity error ~0.9 m/s) has decayed
    assert m["scenario"]["generated_c_cartesian_error_max_second_half_m"] < TRACKS_WITHIN_M
    assert m["tracking"]["generated_c"]["nonfinite_samples"] == 0
    for f in ("report.md", "tracking.png", "inputs.png", "path.png", "manifest.json",
              "c/arm2pd_controller.h", "c/arm2pd_law.c", "host/libarm2pd.so"):
        assert (arm2_build / f).is_file(), f
    report = (arm2_build / "report.md").read_text()
    assert "per step" in report.lower() and "pass" in report


def test_arm2_firmware_has_no_double_symbols(arm2_build):
    import subprocess

    if shutil.which("arm-none-eabi-nm") is None:
        pytest.skip("arm-none-eabi-gcc not installed: target build skipped (apt-get install gcc-arm-none-eabi)")
    elf = arm2_build / "firmware" / "arm2pd.elf"
    syms = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    names = {line.split()[-1] for line in syms.splitlines() if line.strip()}
    bad = {s for s in names if s.startswith("__aeabi_d") or s in ("__aeabi_f2d", "__aeabi_i2d", "sin", "cos", "sqrt")}
    assert not bad
    # the step's trig is its own (codegen.fastmath): no libm sinf/cosf or range reduction in the image
    from codegen.build import STEP_LIBM

    assert "arm2pd_step" in names and not (names & STEP_LIBM)
    assert not [n for n in names if "rem_pio2" in n]


def test_generated_c_nonfinite_inputs(arm2_build):
    from codegen.host import STATUS_NONFINITE_INPUT, HostController
    from codegen.pipeline import Artifacts

    man = json.loads((arm2_build / "manifest.json").read_text())
    art = Artifacts(out_dir=str(arm2_build), prefix="arm2pd", digest=man["digest"], c_dir=str(arm2_build / "c"),
                    header=str(arm2_build / "c/arm2pd_controller.h"), host_lib=str(arm2_build / "host/libarm2pd.so"),
                    target_elf=None, manifest=str(arm2_build / "manifest.json"), sizes={})
    c = HostController(art)
    x = np.array([0.5, -1.0, 0.0, 0.0])
    r = np.zeros(6)
    for bad in (np.nan, np.inf, -np.inf):
        xb = x.copy()
        xb[1] = bad
        u, status = c.step(xb, r)
        assert status & STATUS_NONFINITE_INPUT
        assert np.all(u == 0.0)  # u_safe of the PD law: zero torque
        rb = r.copy()
        rb[4] = bad
        u, status = c.step(x, rb)
        assert status & STATUS_NONFINITE_INPUT and np.all(u == 0.0)


def test_unknown_option_in_design_file(tmp_path):
    p = _with(tmp_path, "arm2_pdff.toml", "bandwidth = 30.0", "bandwith = 30.0")
    with pytest.raises(ValueError, match=r"arm2_pdff.toml: \[law.options\] .*unknown option\(s\) \['bandwith'\]; allowed: .*bandwidth"):
        build(p, tmp_path / "out")
    assert not (tmp_path / "out" / "arm2_pdff").exists()


def test_unknown_top_level_key(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text((DESIGNS / "arm2_pdff.toml").read_text() + "\n[plotting]\ndpi = 3\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['plotting'\] in the top level"):
        load_design_file(p)


def test_malformed_toml(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[plant\nrobot = 'arm2'\n")
    with pytest.raises(ValueError, match="malformed TOML"):
        load_design_file(p)


def test_gains_below_kelly_bound_in_design_file(tmp_path):
    from synth.errors import DesignError

    p = _with(tmp_path, "arm2_pdff.toml", "kv = [21.7, 4.0]", "kp = 10.0\nkv = 5.0")
    with pytest.raises(DesignError, match="equilibrium-uniqueness bound"):
        build(p, tmp_path / "out")
    # nothing built: the refusal's record is all there is (verify.driver.refused)
    out = tmp_path / "out"
    assert sorted(f.relative_to(out).as_posix() for f in out.rglob("*")) == ["arm2_pdff", "arm2_pdff/refused.md"]


def test_failed_build_leaves_previous_build_untouched(tmp_path, arm2_build):
    out = tmp_path / "out"
    shutil.copytree(arm2_build, out / "arm2_pdff")
    before = (out / "arm2_pdff" / "metrics.json").read_text()
    p = _with(tmp_path, "arm2_pdff.toml", 'prefix = "arm2pd"', 'prefix = "2bad prefix"')
    with pytest.raises(ValueError):
        build(p, out)
    assert (out / "arm2_pdff" / "metrics.json").read_text() == before
    assert sorted(x.name for x in out.iterdir()) == ["arm2_pdff"]


def test_arm2_processor_in_the_loop(arm2_build):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed: no target build to run (apt-get install gcc-arm-none-eabi)")
    pil = json.loads((arm2_build / "metrics.json").read_text())["pil"]
    assert pil["samples"] == 1000
    assert pil["status_mismatches"] == 0
    assert pil["max_eps_of_scale"] <= tolerances.PIL_MAX_EPS_OF_SCALE
    # most samples are bit-identical: only libm's trig differs between newlib and glibc
    assert pil["bit_identical_fraction"] > 0.5
    assert 100 < pil["instructions_max"] < 5000


def test_float32_ulp_distance():
    from verify.checks.per_step import float32_ulp_distance

    a = np.float32(1.5)
    b = np.nextafter(np.nextafter(a, np.float32(2)), np.float32(2))
    assert float32_ulp_distance([a], [b])[0] == 2
    # across zero: the smallest subnormals either side are 2 apart (+0 and -0 coincide)
    tiny = np.nextafter(np.float32(0), np.float32(1))
    assert float32_ulp_distance([tiny], [-tiny])[0] == 2
    assert float32_ulp_distance([0.0], [-0.0])[0] == 0


def test_design_with_a_urdf_path(tmp_path):
    """[plant] urdf = "<path>" (relative to the design file) instead of a shipped robot name."""
    import plants

    shutil.copy(plants.ROBOTS_DIR / "arm2.urdf", tmp_path / "my_arm.urdf")
    p = _with(tmp_path, "arm2_pdff.toml", 'robot = "arm2"', 'urdf = "my_arm.urdf"')
    out = build(p, tmp_path / "out", duration=0.2, with_plots=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["per_step"]["pass"] and m["per_step"]["samples"] == 200


def test_plant_table_needs_exactly_one_source(tmp_path):
    p = _with(tmp_path, "arm2_pdff.toml", 'robot = "arm2"', 'robot = "arm2"\nurdf = "x.urdf"')
    with pytest.raises(ValueError, match="exactly one of robot"):
        load_design_file(p)


def test_main_builds_in_parallel_and_reports_every_failure(tmp_path, capsys):
    bad = _with(tmp_path, "arm2_pdff.toml", "bandwidth = 30.0", "bandwith = 30.0")
    out = tmp_path / "out"
    rc = main(["--jobs", "2", "--duration", "0.2", "--no-plots", "--out", str(out), str(bad), str(DESIGNS / "arm2_pdff.toml")])
    assert rc == 1  # one design failed...
    # ...and the others were still built, in full
    assert (out / "arm2_pdff" / "metrics.json").is_file()
    err = capsys.readouterr().err
    assert "unknown option(s) ['bandwith']" in err and "1 design(s) failed" in err
    assert "arm2_pdff](arm2_pdff/report.md)" in (out / "summary.md").read_text()


@pytest.mark.parametrize("old, new, words", [
    ("bandwidth = 30.0", "bandwidth = -30.0", "option 'bandwidth' = -30.0: below the range"),
    ("bandwidth = 30.0", "bandwidth = nan", "option 'bandwidth' = nan: not finite"),
    ("rate_hz = 1000.0", "rate_hz = 1e9", "rate_hz"),
    ('prefix = "arm2pd"', 'prefix = "arm2pd"\ntarget = "false"', "true or false"),
])
def test_bad_values_are_refused_naming_file_table_and_key(tmp_path, old, new, words):
    p = _with(tmp_path, "arm2_pdff.toml", old, new)
    with pytest.raises(ValueError) as exc:
        build(p, tmp_path / "out")
    assert words in str(exc.value) and "arm2_pdff.toml" in str(exc.value)
    assert not (tmp_path / "out" / "arm2_pdff").exists()


def test_a_failed_check_fails_the_build_and_keeps_the_last_good_one(tmp_path, arm2_build, monkeypatch):
    """An impossible per-step bound (0 at every sample): the check fails, nothing is installed, the old build stays."""
    out = tmp_path / "out"
    shutil.copytree(arm2_build, out / "arm2_pdff")
    before = (out / "arm2_pdff" / "metrics.json").read_text()
    monkeypatch.setattr(step_bound, "step_error_bound", lambda law, X, R, Z: np.zeros((len(X), law.nu)))
    with pytest.raises(VerificationFailed) as exc:
        build(DESIGNS / "arm2_pdff.toml", out, duration=0.2, with_plots=False)
    assert [c.name for c in exc.value.failed] == ["per_step"]
    assert "per_step: generated C vs numpy step" in str(exc.value) and "worst |du| / float32 bound = inf" in str(exc.value)
    assert (out / "arm2_pdff" / "metrics.json").read_text() == before
    assert sorted(x.name for x in out.iterdir()) == ["arm2_pdff"]  # no half-written or hidden folder
    # and the command exits non-zero, naming the check
    assert main(["--duration", "0.2", "--out", str(out), str(DESIGNS / "arm2_pdff.toml")]) == 1
    assert "verification failed" in (out / "summary.md").read_text()


@pytest.mark.parametrize("module, name, value, checks", [
    # the image's run, 0 rad off: it fails, and so the board is not ready to flash either
    ("verify.board.firmware_loop", "FIL_ANGLE_COUNTS", -1.0, ["firmware_in_the_loop", "board readiness"]),
    # C vs numpy margin: ~1e-7, on the C run and on the campaign's worst run
    ("verify.checks.per_step", "CERTIFICATE_REL_F32", 1e-15, ["certificate", "campaign: certificate"]),
    ("verify.checks.tolerances", "COMPILED_LOOP_REL", -1.0, ["campaign: replay"]),  # C loop vs Python loop: 0 apart
])
def test_the_firmware_loop_certificate_and_campaign_checks_fail_the_build_too(tmp_path, arm2_build, monkeypatch,
                                                                              module, name, value, checks):
    """The newer gates bind like the others: an impossible tolerance fails the build, nothing is installed."""
    import importlib

    out = tmp_path / "out"
    shutil.copytree(arm2_build, out / "arm2_pdff")
    before = (out / "arm2_pdff" / "metrics.json").read_text()
    monkeypatch.setattr(importlib.import_module(module), name, value)
    with pytest.raises(VerificationFailed) as exc:
        build(DESIGNS / "arm2_pdff.toml", out, duration=0.2, with_plots=False)
    assert [c.name for c in exc.value.failed] == checks
    assert (out / "arm2_pdff" / "metrics.json").read_text() == before
    assert sorted(x.name for x in out.iterdir()) == ["arm2_pdff"]


def test_compare_with_a_missing_or_foreign_design(tmp_path):
    p = tmp_path / "arm2_pdff.toml"
    p.write_text('compare_with = "nope"\n' + (DESIGNS / "arm2_pdff.toml").read_text())
    with pytest.raises(ValueError, match="compare_with = 'nope': no design file"):
        build(p, tmp_path / "out", duration=0.1)
    shutil.copy(DESIGNS / "cart_table_preview.toml", tmp_path / "ct.toml")
    p.write_text('compare_with = "ct"\n' + (DESIGNS / "arm2_pdff.toml").read_text())
    with pytest.raises(ValueError, match="another plant or signal layout"):
        build(p, tmp_path / "out", duration=0.1)
    # in a list, each design is checked the same way
    p.write_text('compare_with = ["arm2_pdff", "nope"]\n' + (DESIGNS / "arm2_pdff.toml").read_text())
    with pytest.raises(ValueError, match="compare_with = 'nope': no design file"):
        build(p, tmp_path / "out", duration=0.1)


def test_variants_are_built_and_tabulated(tmp_path):
    p = tmp_path / "arm2_pdff.toml"
    p.write_text((DESIGNS / "arm2_pdff.toml").read_text()
                 + '\n[[variants]]\nname = "slow"\nlaw.options = { kp = 310.0 }\n'
                 + '\n[[variants]]\nname = "fast"\nlaw.options = { kp = 360.0 }\n')
    out = build(p, tmp_path / "out", duration=0.2, with_plots=False)
    m = json.loads((out / "metrics.json").read_text())
    rows = {r["name"]: r for r in m["variants"]}
    assert set(rows) == {"slow", "fast"} and all(r["error"] is None for r in rows.values())
    # a faster loop tracks better: the variants are really different designs
    assert rows["fast"]["metrics"]["cartesian_error_rms_m"] < rows["slow"]["metrics"]["cartesian_error_rms_m"]
    assert "### Variants" in (out / "report.md").read_text()


def test_console_entry_point_is_the_pipeline():
    import tomllib

    pyproject = tomllib.loads((DESIGNS.parent / "pyproject.toml").read_text())
    assert pyproject["project"]["scripts"]["synth-build"] == "verify.driver.pipeline:main"


def test_a_missed_budget_fails_the_build_saying_by_how_much(tmp_path, monkeypatch):
    """A loop budget below the step's measured share of the period: the budget check fails the build."""
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed: no image, no budget (apt-get install gcc-arm-none-eabi)")
    from codegen import budget

    monkeypatch.setattr(budget, "LOAD_LIMIT_PCT", 1e-4)  # % of the 0.2 s period = 24 cycles: no step fits
    with pytest.raises(VerificationFailed) as exc:
        build(DESIGNS / "cart_table_lmi.toml", tmp_path / "out", duration=1.0, with_plots=False)
    assert [c.name for c in exc.value.failed] == ["budget"]
    assert "MISSED: cycles_per_step" in str(exc.value) and "load_pct" in str(exc.value) and "(by " in str(exc.value)
    assert [f.name for f in (tmp_path / "out" / "cart_table_lmi").iterdir()] == ["refused.md"]  # nothing installed
