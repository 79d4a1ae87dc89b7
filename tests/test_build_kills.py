"""Builds that lose nothing: a build killed at any point leaves the last good one, and the next build cleans up."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from verify.driver.pipeline import KILL_AT_ENV, build

SOURCE = Path(__file__).resolve().parent.parent / "designs" / "cart_table_lmi.toml"
#: a short run: the kill points are what matters, not the run
DURATION = "1.0"


@pytest.fixture(scope="module")
def design(tmp_path_factory) -> Path:
    """cart_table_lmi without its table of variants (the paper's rows are not what is tested here)."""
    text = SOURCE.read_text(encoding="utf-8")
    p = tmp_path_factory.mktemp("design") / SOURCE.name
    p.write_text(text[:text.index("[[variants]]")], encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def good_build(design, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    return build(design, out, duration=float(DURATION), with_plots=False)


def _killed_build(design: Path, out: Path, point: str) -> int:
    env = {**os.environ, KILL_AT_ENV: point}
    r = subprocess.run([sys.executable, "-m", "verify.driver.pipeline", "--out", str(out), "--duration", DURATION,
                        "--no-plots", str(design)], env=env, capture_output=True, text=True, timeout=300)
    return r.returncode


# after codegen and before the install (the whole build written, nothing installed); between the two renames
@pytest.mark.parametrize("point", ["before_install", "between_renames"])
def test_a_kill_keeps_the_last_good_build_and_the_next_build_cleans_up(design, good_build, tmp_path, point):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(good_build, out / good_build.name)
    before = (out / good_build.name / "metrics.json").read_text()
    rc = _killed_build(design, out, point)
    assert rc == -9  # SIGKILL: nothing ran after the kill point
    left = sorted(p.name for p in out.iterdir())
    assert any(n.startswith(".") for n in left)  # the killed build's temporaries are still there...
    if point != "between_renames":
        assert (out / good_build.name / "metrics.json").read_text() == before
    # ...the next build of the design restores the last good build if it was set aside, removes the rest,
    # and installs the new one
    new = build(design, out, duration=float(DURATION), with_plots=False)
    assert sorted(p.name for p in out.iterdir()) == [good_build.name]
    assert json.loads((new / "metrics.json").read_text())["verification"] == "pass"


def test_kill_between_the_renames_restores_the_set_aside_build(design, good_build, tmp_path):
    """The one window where no build/<name> exists: the old one is .<name>.old.<pid> and comes back."""
    import shutil

    from verify.driver.pipeline import _recover

    out = tmp_path / "out"
    shutil.copytree(good_build, out / good_build.name)
    before = (out / good_build.name / "metrics.json").read_text()
    assert _killed_build(design, out, "between_renames") == -9
    assert not (out / good_build.name).exists()
    _recover(out, good_build.name)
    assert (out / good_build.name / "metrics.json").read_text() == before
    assert sorted(p.name for p in out.iterdir()) == [good_build.name]
