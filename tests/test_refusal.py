"""A refused build still shows its figures (issue 29): ``<out>/<design>/refused.md`` and nothing else.

verify.driver.refused decides when a refusal writes the page and where; verify.reporting.refusal writes it.
Refused at design time (a design problem: gains below Kelly's bound) and at a gate (board readiness, through
``make foreign``'s own command on example-robot-data's finger, whose URDF effort limit is a placeholder).
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest

import plants
import synth
from plants.model import configuration_box
from plants.reference import PinocchioDynamics
from verify.driver import pipeline
from verify.driver.refused import REFUSED_MD

from tests.foreign_robots import erd_urdf

DESIGNS = Path(__file__).resolve().parent.parent / "designs"
KELLY_GAINS = ("kv = [21.7, 4.0]", "kp = 10.0\nkv = 5.0")


def _table_row(text: str, first_cell: str) -> list[str]:
    """The cells of the markdown row of ``text`` whose first cell is ``first_cell``."""
    row = next(r for r in text.splitlines() if r.startswith(f"| {first_cell} |"))
    return [c.strip() for c in row.strip().strip("|").split("|")]


def _design_time(tmp_path) -> Path:
    src = (DESIGNS / "arm2_pdff.toml").read_text()
    assert KELLY_GAINS[0] in src
    path = tmp_path / "arm2_pdff.toml"
    path.write_text(src.replace(*KELLY_GAINS))
    return path


def test_a_design_time_refusal_writes_its_figures_and_nothing_else(tmp_path):
    path = _design_time(tmp_path)
    with pytest.raises(synth.DesignError, match="equilibrium-uniqueness bound") as exc:
        pipeline.build(path, tmp_path / "out", duration=0.2, with_plots=False)
    folder = tmp_path / "out" / "arm2_pdff"
    assert [f.name for f in folder.iterdir()] == [REFUSED_MD]
    assert exc.value.refusal_record == folder / REFUSED_MD
    page = (folder / REFUSED_MD).read_text(encoding="utf-8")
    # the bound k_h against which Kp was refused, as the design of the shipped file (same reference and box,
    # its own gains) computes it: the page shows the design's figure, not a number of its own
    k_h = pipeline.prepare(DESIGNS / "arm2_pdff.toml", duration=0.2).design.summary()["kp_lower_bound"]
    figure, value, must, bound = _table_row(page, "lambda_min(Kp)")
    assert (float(value), must) == (10.0, "above") and bound == f"{k_h:.4g} (k_h)"
    assert _table_row(page, "k_h")[1] == f"{k_h:.4g}"  # and what else the design had computed
    assert _table_row(page, "k_g")[1] == f"{pipeline.prepare(DESIGNS / 'arm2_pdff.toml').design.bounds.k_g:.4g}"
    # the options in force: the file's and the defaults, marked
    assert _table_row(page, "`kp`")[1:3] == ["10", "design file"]
    assert _table_row(page, "`zeta`")[1:3] == ["1", "**default**"]
    assert _table_row(page, "`seed`")[1:3] == ["0", "**default**"]  # [campaign]
    assert _table_row(page, "`cutoff_hz`")[1:3] == ["150", "design file"]  # [board]
    assert _table_row(page, "`robot`")[1:3] == ["arm2", "design file"]  # [plant]
    assert "The table as the design file gives it" not in page  # every table's options were shown in force
    assert "`make synth`" not in page and "Refused by `verify.driver.pipeline.build(" in page


def test_the_refused_line_names_the_page(tmp_path, capsys):
    path = _design_time(tmp_path)
    assert pipeline.main(["--duration", "0.2", "--no-plots", "--out", str(tmp_path / "out"), str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"refused: {path}: DesignError: ")
    assert f"its options, figures and the binding figure: {tmp_path / 'out' / 'arm2_pdff' / REFUSED_MD}" in err


def test_a_refusal_beside_the_last_good_build_leaves_it_and_says_whose_it_is(tmp_path):
    folder = tmp_path / "out" / "arm2_pdff"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"scope": {"command": "make synth"}}))
    (folder / "report.md").write_text("the last good report\n")
    with pytest.raises(synth.DesignError):
        pipeline.build(_design_time(tmp_path), tmp_path / "out", duration=0.2, with_plots=False)
    assert sorted(f.name for f in folder.iterdir()) == ["metrics.json", REFUSED_MD, "report.md"]
    assert (folder / "report.md").read_text() == "the last good report\n"
    page = (folder / REFUSED_MD).read_text(encoding="utf-8")
    assert "the last build that passed (written by `make synth`), not this one" in page


def test_a_refusal_of_the_input_writes_nothing(tmp_path):
    src = (DESIGNS / "arm2_pdff.toml").read_text()
    path = tmp_path / "arm2_pdff.toml"
    path.write_text(src.replace("bandwidth = 30.0", "bandwith = 30.0"))
    with pytest.raises(ValueError, match="unknown option"):
        pipeline.build(path, tmp_path / "out", duration=0.2, with_plots=False)
    assert not (tmp_path / "out" / "arm2_pdff").exists()  # nothing was computed: the message is all there is


@pytest.fixture(scope="module")
def foreign(tmp_path_factory):
    """``make foreign``'s finger x pid case, by its own command (its build a subprocess of 2 s, default options)."""
    from verify.sweeps import foreign_sweep

    erd_urdf(foreign_sweep.ROBOTS["finger"])  # skips without example-robot-data
    out = tmp_path_factory.mktemp("foreign")
    assert foreign_sweep.main(["--out", str(out), "--robots", "finger", "--families", "pid"]) == 0
    (row,) = json.loads((out / "table.json").read_text())
    return out, row


def test_a_refused_case_of_make_foreign_leaves_its_gains_and_its_binding_figure(foreign):
    out, row = foreign
    assert not row["built"] and row["refused_md"] == f"build/finger_pid/{REFUSED_MD}", row
    folder = out / "build" / "finger_pid"
    assert [f.name for f in folder.iterdir()] == [REFUSED_MD]  # nothing else installed
    page = (folder / REFUSED_MD).read_text(encoding="utf-8")
    # the gains: Kp = 3 omega^2 M(q_mid) (synth.laws.pid), M here from Pinocchio's CRBA, the independent path
    plant = plants.load_urdf(str(erd_urdf("finger_edu_description/robots/finger_edu.urdf")))
    omega = float(_table_row(page, "omega")[1])
    M = PinocchioDynamics(plant).M(0.5 * np.add(*configuration_box(plant)))
    for j, joint in enumerate(plant.joint_names):
        cells = _table_row(page, joint)
        assert float(cells[2]) == pytest.approx(3 * omega ** 2 * M[j, j], rel=1e-3), (joint, cells)
    # the binding figure against its bound: the gate that failed, and the limit it names
    gate, figure = _table_row(page, "measured_loop: error against the ideal state")
    ratio = float(re.search(r", ([\d.]+) x the ideal-state loop's", figure).group(1))
    assert ratio > 3 and "(at most 3 x" in figure and "the board's torque step" in figure
    # why: the actuator constant was the URDF's 1000 N m, assumed, and flagged
    assert "- `actuator_constant` = 1000, 1000, 1000 N m: **assumed**" in page
    assert page.count("**likely a placeholder**") == 3
    # and the table of make foreign points at it
    assert _table_row((out / "table.md").read_text(), "finger_pid")[-1] == "[refused.md](build/finger_pid/refused.md)"
