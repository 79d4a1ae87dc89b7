"""synth.references: the kinds registry, JointTrajectory, the limit check, the seed-002 circle."""

import numpy as np
import pinocchio as pin
import pytest

import plants
from synth import references
from synth.options import OptionError, Schema
from synth.references import JointTrajectory, check_within_limits, circle
from verify.checks import tolerances

RATE = 1000.0
#: the circle's IK and Pinocchio's forward kinematics agree to double precision (a few ulp of 0.3 m)
FK_ABS = 1e-12
#: J(q_d) v_d against the closed-form tool velocity (m/s, magnitude ~1): products of O(1) terms
VEL_ABS = 1e-10

CIRCLE = dict(center=[0.2, 0.2], radius=0.073, turns_per_second=2.0, duration=1.0)  # seed 002 Sec. IV


@pytest.fixture(scope="module")
def arm2():
    return plants.load("arm2")


@pytest.mark.parametrize("kind", sorted(references.KINDS))
def test_kinds_resolve_to_constructors_with_a_schema(kind):
    f = references.constructor(kind)
    assert callable(f) and isinstance(f.OPTIONS, Schema)
    assert kind in f.OPTIONS.owner


def test_unknown_kind_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown reference kind 'spiral'; known: circle, csv, sinusoids"):
        references.constructor("spiral")
    assert {"circle", "walking", "waypoints", "sinusoids", "csv"} <= set(references.KINDS)


def test_circle_lands_on_the_circle(arm2):
    """Pinocchio's forward kinematics of q_d(t) is on the circle, and J(q_d) v_d is its velocity."""
    ref = circle(arm2, rate_hz=RATE, **CIRCLE)
    model = arm2.pin_model
    data = model.createData()
    fid = model.getFrameId("tool")
    w = 2 * np.pi * CIRCLE["turns_per_second"]
    r = CIRCLE["radius"]
    for t in np.linspace(0, 1, 13):
        q, v, _ = ref.sample(t)
        pin.framesForwardKinematics(model, data, q)
        p = data.oMf[fid].translation
        assert p[0] == pytest.approx(0.2 - r * np.sin(w * t), abs=FK_ABS)
        assert p[2] == pytest.approx(0.2 + r * np.cos(w * t), abs=FK_ABS)
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        pdot = J @ v
        assert pdot[0] == pytest.approx(-r * w * np.cos(w * t), abs=VEL_ABS)
        assert pdot[2] == pytest.approx(-r * w * np.sin(w * t), abs=VEL_ABS)


def test_circle_refusals(arm2):
    with pytest.raises(OptionError, match="'radius'"):
        circle(arm2, rate_hz=RATE, **{**CIRCLE, "radius": -0.1})
    with pytest.raises(OptionError, match="unknown option"):
        circle(arm2, rate_hz=RATE, **CIRCLE, centre=[0, 0])
    with pytest.raises(ValueError, match="leaves the workspace"):
        circle(arm2, rate_hz=RATE, **{**CIRCLE, "radius": 0.3})
    with pytest.raises(ValueError, match="needs a 2-joint planar arm, arm3 has 3"):
        circle(plants.load("arm3"), rate_hz=RATE, **CIRCLE)
    with pytest.raises(ValueError, match="elbow must be"):
        circle(arm2, rate_hz=RATE, **CIRCLE, elbow=0)
    with pytest.raises(ValueError, match="velocity exceeds its limit"):
        circle(arm2, rate_hz=RATE, **{**CIRCLE, "turns_per_second": 40.0})


def _hand_built(name, q_of_t, v_of_t, n):
    return JointTrajectory(name=name, duration=1.0,
                           sample=lambda t: (q_of_t(t), v_of_t(t), np.zeros(n)))


def test_check_within_limits_names_joint_time_value(arm2):
    """A loop sample outside the range or above the velocity limit is refused with its figures."""
    vmax = arm2.v_max[1]
    spike = _hand_built("spike", lambda t: np.zeros(2),
                        lambda t: np.array([0.0, 1.5 * vmax if abs(t - 0.25) < tolerances.CLOSED_FORM_F64 else 0.0]), 2)
    with pytest.raises(ValueError, match=rf"'spike': joint '{arm2.joint_names[1]}' velocity exceeds its limit "
                                         rf"{vmax:.6g} of arm2: peak {1.5 * vmax:.6g} at t = 0.25 s"):
        check_within_limits(spike, arm2, RATE)
    wrong_n = _hand_built("three", lambda t: np.zeros(3), lambda t: np.zeros(3), 3)
    with pytest.raises(ValueError, match="q_d has 3 entries per sample, arm2 has 2 joints"):
        check_within_limits(wrong_n, arm2, RATE)
    nan = _hand_built("nan", lambda t: np.array([np.nan if t > 0.5 else 0.0, 0.0]), lambda t: np.zeros(2), 2)
    with pytest.raises(ValueError, match="q_d of joint .* is not finite at t = 0.501 s"):
        check_within_limits(nan, arm2, RATE)


def test_samples_and_sup_norms_without_a_vectorized_sampler():
    """samples() loops over sample() when there is no sample_many; sup_norms on the loop grid."""
    traj = JointTrajectory(name="line", duration=1.0,
                           sample=lambda t: (np.array([t, -t]), np.array([1.0, -1.0]) * (1 + t), np.array([2 * t, 0.0])))
    Q, V, A = traj.samples([0.0, 0.5])
    assert Q.tolist() == [[0.0, -0.0], [0.5, -0.5]]
    v, a = traj.sup_norms(10.0)
    assert v == pytest.approx(2 * np.sqrt(2)) and a == pytest.approx(2.0)
    assert traj.r(0.5).tolist() == [0.5, -0.5, 1.5, -1.5, 1.0, 0.0]


def test_loop_times_cover_the_duration_on_the_grid():
    from synth.references.joint_trajectory import loop_times

    ts = loop_times(0.3, 1000.0)  # 0.3 * 1000 is 300.00000000000006 in floating point
    assert len(ts) == 301 and ts[-1] == 0.3 and np.allclose(np.diff(ts), 1e-3)
    ts = loop_times(0.9996, 1000.0)  # off the grid: the last sample before the end
    assert len(ts) == 1000 and ts[-1] == pytest.approx(0.999)
