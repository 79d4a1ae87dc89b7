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


# ----------------------------------------------------------------------------
# breaches that name the real cause (issue 29): the family's file, the item, the guide's section


def _row(what: str):
    from verify.driver.refusals import ROWS

    return next(r for r in ROWS if r.what == what)


def _guide_sections() -> set:
    return {line[3:].strip() for line in (ROOT / "docs" / "WRITING_A_LAW.md").read_text().splitlines()
            if line.startswith("## ")}


def test_every_section_a_breach_names_is_a_section_of_the_guide():
    import re

    from synth import contract, law

    named = {contract.CONTRACT, contract.TWINS, contract.OPTIONS_SECTION, law.CERTIFICATE, law.INTERNAL_STATE}
    named |= {section for _, section in contract.LAW_FIELDS.values()}
    assert named <= _guide_sections(), named - _guide_sections()
    # and every section a message of the catalogue names is one
    from verify.driver.refusals import ROWS, refusal

    for row in ROWS:
        if row.family_old:
            for section in re.findall(r'WRITING_A_LAW\.md, section "([^"]+)"', str(refusal(row))):
                assert section in _guide_sections(), (row.what, section)


def test_a_law_built_without_its_numpy_twin_names_the_file_the_item_the_line_and_the_section():
    from verify.driver.refusals import refusal

    exc = refusal(_row("outside family: a Law built without its numpy twin"))
    text = str(exc)
    assert type(exc).__name__ == "ContractError" and "missing 1 required positional argument" not in text
    # the line of the family's file where the Law is built, found in the file itself
    line = next(i for i, s in enumerate((EXAMPLE / "slotine_li.py").read_text().splitlines(), 1)
                if s.strip().startswith("return Law("))
    assert f"at line {line} of slotine_li.py without numpy_step" in text
    assert "(file " in text and "slotine_li.py) breaks the family contract" in text
    assert 'section "The two implementations, and why they must be independent"' in text


def test_a_step_of_the_wrong_length_is_blamed_before_its_limits(tmp_path):
    from verify.driver.refusals import Row, SL, refusal

    text = str(refusal(_row("outside family: a step whose u has the wrong length")))
    assert "the step returns u of 1 entry" in text and "the step's u is what is wrong, not the limits" in text
    assert "must be scalars or have the step's" not in text  # the old message, which blamed the limits
    # limits of the wrong length on a right step: then the limits are named
    limits = "u_min=-np.asarray(d.plant.tau_max, float), u_max=np.asarray(d.plant.tau_max, float)"
    exc = refusal(Row("limits", SL, "", "", "ContractError", "", family_old=limits,
                      family_new="u_min=-np.ones(3), u_max=np.ones(3)"))
    assert "u_min and u_max have 3 and 3 entries; the step's u and a robot law on arm2 (2 joints) have 2" in str(exc)
