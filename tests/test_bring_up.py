"""docs/BRING_UP.md: its commands, run as written (the board replaced by the emulated TM4C1294)."""

import re
import shlex
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "BRING_UP.md"
HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None


def _blocks(kind):
    """The lines of the page's fenced blocks of ``kind`` (sh: run here; sh-bench: need the board), in order."""
    text = DOC.read_text(encoding="utf-8")
    return [[ln for ln in b.splitlines() if ln.strip()] for b in re.findall(rf"```{kind}\n(.*?)```", text, re.S)]


def _scripts():
    """console script -> module, from pyproject.toml (what pip installs as .venv/bin/<script>)."""
    table = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["scripts"]
    return {name: target.split(":")[0] for name, target in table.items()}


def test_bench_commands_name_this_toolchain_or_openocd():
    scripts = _scripts()
    bench = [ln for b in _blocks("sh-bench") for ln in b]
    assert bench and all(shlex.split(ln)[0] in set(scripts) | {"openocd"} for ln in bench), bench
    assert {"synth-calibrate", "synth-monitor", "synth-build"} <= set(scripts)


@pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found")
def test_the_pages_commands_run_in_order(tmp_path):
    """Every sh block, in page order, in a folder holding designs/arm2_pdff.toml; before the last block (the
    monitor on a bench run's recording) a recording of the image in firmware in the loop stands for the bench."""
    from verify.driver import monitor, pipeline

    (tmp_path / "designs").mkdir()
    shutil.copy(ROOT / "designs" / "arm2_pdff.toml", tmp_path / "designs" / "arm2_pdff.toml")
    scripts = _scripts()
    blocks = _blocks("sh")
    assert len(blocks) >= 6
    outputs = []
    for i, block in enumerate(blocks):
        if any("run.bin" in ln for ln in block) and not (tmp_path / "run.bin").exists():
            st = pipeline.prepare(str(tmp_path / "my_arm2.toml"))
            spec, _ = pipeline.board_of(st)
            (tmp_path / "run.bin").write_bytes(monitor.simulated_stream(st, spec, st.scenario.n_steps(),
                                                                        str(tmp_path / "sim")))
        for line in block:
            argv = shlex.split(line)
            assert argv[0] in scripts, f"not a console script of pyproject.toml: {line}"
            res = subprocess.run([sys.executable, "-m", scripts[argv[0]], *argv[1:]], cwd=tmp_path,
                                 capture_output=True, text=True, timeout=900,
                                 env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
            assert res.returncode == 0, f"{line}\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}"
            outputs.append((line, res.stdout))
    text = "\n".join(out for _, out in outputs)
    # what the page calls a good reading
    assert "enable pins low every period: True, PWM off: True, driver-enabling code linked: False" in text
    assert "wrote my_arm2.toml" in text and "(the calibration image)" in text
    assert "fault 0x00000000" in text and "| rms_error (rad) |" in text
    report = (tmp_path / "build" / "my_arm2" / "report.md").read_text(encoding="utf-8")
    assert "**Ready to flash: yes**" in report and "Bring-up torque scale" not in report
    assert (tmp_path / "run.csv").is_file() and (tmp_path / "drivers_off.csv").is_file()
