"""Continuous joints (URDF "continuous", Pinocchio's revolute-unbounded joints): angles everywhere, no range check.

tests/robots/arm2_continuous.urdf is plants/robots/arm2.urdf with both
joints continuous (effort and velocity limits only). The same arm with
bounded joints is the independent reference: its Pinocchio model has one
coordinate per joint where the continuous one has (cos, sin).
"""

import json
from pathlib import Path

import numpy as np
import pytest

import plants
from plants.model import configuration_box
from plants.reference import PinocchioDynamics
from synth.options import OptionError
from synth.references import constructor
from verify.driver import pipeline
from verify.board.table import board_spec

HERE = Path(__file__).resolve().parent / "robots"
URDF = HERE / "arm2_continuous.urdf"
DESIGN = HERE / "arm2_continuous_slotine_li.toml"


@pytest.fixture(scope="module")
def arms():
    return plants.load_urdf(URDF), plants.load("arm2")


def test_continuous_joints_are_angles_without_position_limits(arms):
    cont, _ = arms
    assert cont.continuous == (True, True) and cont.pin_model.nq == 4 and cont.nq == 2
    assert np.all(np.isneginf(cont.q_min)) and np.all(np.isposinf(cont.q_max))
    np.testing.assert_array_equal(cont.v_max, [10.0, 10.0])
    np.testing.assert_array_equal(configuration_box(cont)[0], [-np.pi, -np.pi])
    q, _ = cont.random_state(np.random.default_rng(3))
    assert np.all(np.abs(q) <= np.pi)


def test_the_model_of_unwrapped_angles_is_the_bounded_arms(arms):
    """CasADi model and Pinocchio's (cos, sin) path of the continuous arm vs Pinocchio on the bounded arm."""
    cont, bounded = arms
    ref_c, ref_b = PinocchioDynamics(cont), PinocchioDynamics(bounded)
    rng = np.random.default_rng(22)
    for _ in range(8):
        q = rng.uniform(-12.0, 12.0, 2)          # several turns: no wrap anywhere
        v, a = rng.normal(size=2), rng.normal(size=2)
        tau = ref_b.rnea(q, v, a)
        np.testing.assert_allclose(ref_c.rnea(q, v, a), tau, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.array(cont.inverse_dynamics(q, v, a)).ravel(), tau, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.array(cont.mass_matrix(q)), ref_b.M(q), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(ref_c.M(q), ref_b.M(q), rtol=1e-12, atol=1e-12)


def test_a_reference_of_more_than_a_turn_is_refused_by_the_board(arms):
    cont, _ = arms
    st = pipeline.prepare(DESIGN, duration=0.2)
    ref = constructor("sinusoids")(cont, rate_hz=1000.0, offset=[0.3, 2.5], amplitude=[0.4, 3.0],
                                   frequency=0.5, duration=2.0)
    with pytest.raises(OptionError, match="joint 'elbow' is continuous and its reference turns it over 6"):
        board_spec({}, cont, st.law, reference=ref, duration=2.0)
    # inside one turn: calibrated over [c - pi, c + pi], c the middle of the reference's range
    spec = board_spec({}, cont, st.law, reference=st.reference, duration=2.0)
    qd = np.array([st.reference.r(t)[:2] for t in np.linspace(0.0, 2.0, 2001)])
    c = 0.5 * (qd.min(axis=0) + qd.max(axis=0))
    np.testing.assert_allclose(spec.q_at_min, c - np.pi)
    np.testing.assert_allclose(spec.q_at_max, c + np.pi)


def test_a_design_on_continuous_joints_builds_through_every_gate(tmp_path):
    st = pipeline.prepare(DESIGN, duration=1.0)
    assert max(st.reference.r(t)[1] for t in np.linspace(0.0, 1.0, 101)) > np.pi   # the elbow passes pi
    out = pipeline.build(DESIGN, tmp_path, duration=1.0, with_plots=False, check_golden=False)
    m = json.loads((out / "metrics.json").read_text())
    assert m["verification"] == "pass"
    names = {c["name"] for c in m["checks"]}
    assert {"per_step", "joint_range (generated_c)", "firmware_in_the_loop", "board readiness"} <= names
    # the measured loop's own checks are board readiness's (verify.checks.readiness): the image ships
    assert m["board_readiness"]["ready"]
    assert "measured_loop: safe_state" in {g["name"] for g in m["board_readiness"]["gates"]}
    assert any("Continuous joints" in n for n in m["measured_loop"]["notes"])
