"""verify.sweeps.foreign_sweep: its 24 design files are valid design files, with the amplitudes and rates it states."""

import tomllib

import numpy as np
import pytest

import plants
from tests.foreign_robots import erd_urdf
from verify.driver import design_file
from verify.sweeps import foreign_sweep


@pytest.mark.parametrize("robot", sorted(foreign_sweep.ROBOTS))
def test_every_case_is_a_valid_design_file(tmp_path, robot):
    plant = plants.load_urdf(str(erd_urdf(foreign_sweep.ROBOTS[robot])))
    half = 0.5 * (np.asarray(plant.q_max) - np.asarray(plant.q_min))
    for family in foreign_sweep.FAMILIES:
        path = tmp_path / f"{robot}_{family}.toml"
        path.write_text(foreign_sweep.design_text(robot, family, actuator=0.5 if robot == "finger" else None))
        cfg = design_file.validate(tomllib.loads(path.read_text()), path)
        assert cfg["law"]["family"] == family and "options" not in cfg["law"]
        assert cfg["law"]["rate_hz"] == (100.0 if family in ("hinf_block", "hinf_pd_gravity") else 1000.0)
        np.testing.assert_allclose(cfg["reference"]["amplitude"], np.minimum(0.1, 0.4 * half), atol=1e-6)
        assert ("board" in cfg) == (robot == "finger")


def test_the_failure_line_names_the_limit():
    text = ("== a.toml\nrefused: a.toml: VerificationFailed: a: ...; the limit: the board's torque step on joint 'j' "
            "is 0.167\n   its options, figures and the binding figure: b/a/refused.md\nsummary: x")
    assert foreign_sweep.first_failure(text) == "VerificationFailed: the board's torque step on joint 'j' is 0.167"
    assert foreign_sweep.first_failure("failed (an internal error): a.toml: KeyError: 'x'") == "KeyError: 'x'"
    assert foreign_sweep.first_failure("ready to flash: b/a/report.md in 1 s; checks passed: per_step") == ""
