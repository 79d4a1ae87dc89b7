"""A law family from outside the package: the example (examples/slotine_li) and one installed by entry point.

The example is Slotine & Li's adaptive law (IJRR 1987), written as a user
would, in a file beside its design file; these tests build it end to end
through every gate of the pipeline (short runs), check its regressor against
Pinocchio's inverse dynamics, and build the same file installed as a
package that registers it in the entry-point group.
"""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import plants
import synth
from synth.contract import check_family
from verify.driver import pipeline

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "slotine_li"
DESIGN = EXAMPLE / "arm2_slotine_li.toml"
SHORT_S = 0.5


def _passed_build(out: Path) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    assert m["verification"] == "pass"
    return m


def test_the_example_builds_through_every_gate(tmp_path):
    m = _passed_build(pipeline.build(DESIGN, tmp_path, duration=SHORT_S, with_plots=False, check_golden=False))
    names = {c["name"] for c in m["checks"]}
    # the gates a built-in robot law meets: per-step, target, certificate bit, limits, board, budget, FIL
    for gate in ("per_step", "certificate", "joint_range (generated_c)", "board_reference",
                 "budget", "firmware_in_the_loop", "board readiness"):
        assert gate in names, f"{gate} did not run: {sorted(names)}"
    if m["codegen"]["target"] == "built":
        assert "pil" in names
    assert m["law"]["family"] == "slotine_li.py" and m["law"]["nz"] == 2
    assert m["per_step"]["pass"] and m["per_step"]["bound"]["max_ratio"] <= 1.0
    # its board is ready: the measured loop, firmware in the loop, the campaign and the margins pass
    assert m["board_readiness"]["ready"], m["board_readiness"]["reasons"]


def test_the_regressor_at_the_true_parameters_is_pinocchios_inverse_dynamics():
    """Y(q, v, v, a) 1 = M a + C v + g: the CasADi step's and the numpy twin's Y against pin.rnea of the whole arm."""
    plant = plants.load("arm2")
    fam = synth.family(str(EXAMPLE / "slotine_li.py"))
    design = fam.design(plant, rate_hz=1000.0, theta0=1.0, lam=7.0)
    law = fam.law(design)
    rng = np.random.default_rng(22)
    model, data = plant.pin_model, plant.pin_model.createData()
    for _ in range(5):
        q, v, a = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2), rng.uniform(-3, 3, 2)
        # on the reference itself (q~ = 0) v_r = v, a_r = a, s = 0: tau = Y theta = M a + C v + g
        x, r = np.concatenate([q, v]), np.concatenate([q, v, a])
        tau = pin.rnea(model, data, q, v, a)
        np.testing.assert_allclose(law.evaluate(x, r, law.z0)[0], tau, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(law.numpy_step(x, r, law.z0)[0], tau, rtol=1e-9, atol=1e-9)


def test_the_adaptation_moves_a_wrong_estimate_toward_the_urdf(tmp_path):
    """Started 30 % light, the estimate of the arm's first body (which carries the gravity load) rises."""
    st = pipeline.prepare(DESIGN, duration=1.0)
    from verify.loops.controllers import NumpyController
    from verify.loops.closed_loop import simulate

    traj = simulate(st.scenario, NumpyController(st.law))
    assert traj.z[0, 0] == pytest.approx(0.7)
    assert abs(traj.z[-1, 0] - 1.0) < 0.5 * abs(traj.z[0, 0] - 1.0)


def test_every_built_in_family_keeps_the_contract():
    for name in synth.FAMILIES:
        check_family(synth.family(name, check=False), name)


def _install(site: Path, dist: str, entry: str, target: str) -> None:
    """A distribution on ``site`` (a folder on sys.path) that registers ``entry = target`` in the group."""
    info = site / f"{dist}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{synth.ENTRY_POINT_GROUP}]\n{entry} = {target}\n")


def test_a_family_installed_by_entry_point_builds(tmp_path, monkeypatch):
    site = tmp_path / "site"
    (site / "byo_laws").mkdir(parents=True)
    (site / "byo_laws" / "__init__.py").write_text("")
    shutil.copy(EXAMPLE / "slotine_li.py", site / "byo_laws" / "adaptive.py")
    _install(site, "byo_laws", "byo_slotine_li", "byo_laws.adaptive")
    monkeypatch.syspath_prepend(str(site))
    assert "byo_slotine_li" in synth.installed_families()
    design = tmp_path / "arm2_byo.toml"
    design.write_text(DESIGN.read_text().replace('family = "slotine_li.py"', 'family = "byo_slotine_li"')
                      .replace('prefix = "arm2sl"', 'prefix = "arm2byo"'))
    m = _passed_build(pipeline.build(design, tmp_path / "build", duration=SHORT_S, with_plots=False,
                                     check_golden=False))
    assert m["law"]["family"] == "byo_slotine_li"
    # the installed module is the one that ran: the dotted name reaches the same module
    assert synth.family("byo_laws.adaptive") is sys.modules["byo_laws.adaptive"]
