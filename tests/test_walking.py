"""Walking references for biped6: geometry from the plant, IK round trips, joint ranges, ZMP in the support polygon."""

import re

import numpy as np
import pinocchio as pin
import pytest

import plants
from synth.options import OptionError, Schema
from synth.references import JointTrajectory, walking
from synth.solvers import preview_gains

#: closed-form kinematics against CasADi's tree and Pinocchio (double precision,
#: a few rotations and additions of 0.5 m vectors): observed ~1e-16 m
KIN_ABS = 1e-12

#: the seed's printed geometry (seed 003: hip width 33.81 cm, thigh 45.72 cm, shank 41.19 cm) vs the URDF
SEED_GEOMETRY_ABS = 1e-12

#: trapezoidal integration of v (a) over the 50 Hz table against q (v): the
#: trapezoid error ~ dt^2/12 x the third (fourth) derivative of q
TRAPEZOID_Q_ABS = 2e-3
TRAPEZOID_V_ABS = 6e-2

#: ZMP of the cart-table inside the footprints at every sample (m; ours: 1 cm)
ZMP_MARGIN_MIN = 0.01

#: the legs at the end of the walk: the preview loop leaves ~3e-5 m of lateral CoM
END_POSE_ABS = 1e-4


@pytest.fixture(scope="module")
def biped():
    return plants.load("biped6")


@pytest.fixture(scope="module")
def legs(biped):
    return walking.geometry(biped)


@pytest.fixture(scope="module")
def ref(biped):
    return walking.walking_reference(biped, rate_hz=50.0, duration=8.0)


def _targets(biped, n=30, seed=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(biped.q_min, biped.q_max, size=(n, 6))


def test_geometry_read_from_the_plant_is_the_seeds(legs):
    # seed 003 (003_f14b4773b26e8d85.txt): hips 33.81 cm apart, thigh 45.72 cm, shank 41.19 cm
    for side, y in (("l", 0.3381 / 2), ("r", -0.3381 / 2)):
        leg = legs[side]
        np.testing.assert_allclose(leg.hip, [0.0, y, 0.0], atol=SEED_GEOMETRY_ABS)
        assert leg.thigh == pytest.approx(0.4572, abs=SEED_GEOMETRY_ABS)
        assert leg.shank == pytest.approx(0.4119, abs=SEED_GEOMETRY_ABS)
        assert (leg.flex_sign, leg.knee_sign, leg.knee_bend) == (-1.0, 1.0, 1.0)
    assert (legs["l"].abd_sign, legs["r"].abd_sign) == (1.0, -1.0)
    assert legs["l"].joints == (0, 1, 2) and legs["r"].joints == (3, 4, 5)
    np.testing.assert_allclose(walking.fk(legs, np.zeros(6)), [[0, 0.16905, -0.8691], [0, -0.16905, -0.8691]],
                               atol=SEED_GEOMETRY_ABS)


def test_ik_round_trip_closed_form(biped, legs):
    q = _targets(biped)
    feet = walking.fk(legs, q)  # vectorized over the 30 poses
    q2 = walking.ik(legs, feet[:, 0], feet[:, 1])
    np.testing.assert_allclose(walking.fk(legs, q2), feet, atol=KIN_ABS)
    np.testing.assert_allclose(q2, q, atol=KIN_ABS)  # unique inside the ranges (knee > 0)
    # the vectorized IK equals the IK of each pose alone
    for i in range(0, 30, 7):
        np.testing.assert_array_equal(walking.ik(legs, feet[i, 0], feet[i, 1]), q2[i])


def test_ik_round_trip_casadi_and_pinocchio(biped, legs):
    fl, fr = biped.frame_translation("l_foot"), biped.frame_translation("r_foot")
    model = biped.pin_model
    data = model.createData()
    il, ir = model.getFrameId("l_foot"), model.getFrameId("r_foot")
    for q in _targets(biped, 15, seed=4):
        feet = walking.fk(legs, q)  # targets from random joint angles
        qi = walking.ik(legs, feet[0], feet[1])
        np.testing.assert_allclose(np.array(fl(qi)).ravel(), feet[0], atol=KIN_ABS)
        np.testing.assert_allclose(np.array(fr(qi)).ravel(), feet[1], atol=KIN_ABS)
        pin.framesForwardKinematics(model, data, qi)
        np.testing.assert_allclose(data.oMf[il].translation, feet[0], atol=KIN_ABS)
        np.testing.assert_allclose(data.oMf[ir].translation, feet[1], atol=KIN_ABS)


def test_sign_conventions(legs):
    # hip_flex > 0 swings the foot forward; hip_abd > 0 moves it outward; knee > 0 lifts it backward
    L, R = legs["l"], legs["r"]
    assert walking.leg_fk(L, [0, 0.2, 0])[0] > 0 and walking.leg_fk(R, [0, 0.2, 0])[0] > 0
    assert walking.leg_fk(L, [0.1, 0, 0])[1] > L.hip[1] and walking.leg_fk(R, [0.1, 0, 0])[1] < R.hip[1]
    assert walking.leg_fk(L, [0, 0, 0.3])[0] < 0


def _modified_biped(tmp_path, old, new):
    text = (plants.ROBOTS_DIR / "biped6.urdf").read_text()
    assert old in text
    path = tmp_path / "biped_mod.urdf"
    path.write_text(text.replace(old, new, 1))  # the first occurrence: the left leg
    return plants.load_urdf(path)


def test_geometry_follows_the_urdf(tmp_path):
    # a longer left thigh (0.5 m): read from the tree, and the IK still round-trips through the plant
    text_old = '<origin xyz="0 0 -0.4572" rpy="0 0 0"/>\n    <axis xyz="0 1 0"/>'
    b = _modified_biped(tmp_path, text_old, text_old.replace("-0.4572", "-0.5", 1))
    legs = walking.geometry(b)
    assert legs["l"].thigh == pytest.approx(0.5) and legs["r"].thigh == pytest.approx(0.4572)
    q = np.array([0.05, 0.3, 0.6, -0.05, 0.2, 0.4])
    feet = walking.fk(legs, q)
    np.testing.assert_allclose(np.array(b.frame_translation("l_foot")(q)).ravel(), feet[0], atol=KIN_ABS)
    np.testing.assert_allclose(walking.ik(legs, feet[0], feet[1]), q, atol=KIN_ABS)


def test_geometry_the_closed_form_cannot_model_is_refused(tmp_path, biped):
    knee = '<origin xyz="0 0 -0.4572" rpy="0 0 0"/>'
    b = _modified_biped(tmp_path, knee, '<origin xyz="0.05 0 -0.4572" rpy="0 0 0"/>')
    with pytest.raises(ValueError, match="straight below"):
        walking.geometry(b)
    with pytest.raises(ValueError, match="biped order"):
        walking.geometry(plants.load("arm2"))


def test_reference_inside_joint_ranges_and_feet_track(ref, biped, legs):
    assert np.all(ref.q >= biped.q_min) and np.all(ref.q <= biped.q_max)
    # the IK'd feet, relative to the pelvis, equal the planned world feet minus the pelvis
    pel = np.column_stack([ref.com, np.full(len(ref.t), ref.plan.options["pelvis_height"])])
    np.testing.assert_allclose(walking.fk(legs, ref.q), ref.feet - pel[:, None, :], atol=KIN_ABS)
    assert len(ref.plan.steps) >= 3


def test_zmp_inside_support_polygon(ref):
    assert ref.zmp_margin.min() > ZMP_MARGIN_MIN
    # single support: the polygon is the stance footprint, so the margin has a closed form
    o = ref.plan.options
    sw = ref.plan.swinging(ref.t)
    single = np.flatnonzero(sw >= 0)
    assert single.size
    stance = ref.feet[single, 1 - sw[single], :2]
    d = np.abs(ref.zmp[single] - stance)
    closed = np.minimum(o["foot_length"] / 2 - d[:, 0], o["foot_width"] / 2 - d[:, 1])
    np.testing.assert_allclose(ref.zmp_margin[single], closed, atol=KIN_ABS)


def test_com_comes_from_the_one_preview_loop(ref):
    # the CoM at the preview samples is the state of preview_gains.track on the plan's ZMP reference
    o = ref.plan.options
    Tp = o["preview_dt"]
    NL = int(round(o["preview_time"] / Tp))
    ct = plants.load("cart_table", dt=Tp, zc=o["pelvis_height"])
    g = preview_gains.solve(ct.A, ct.B, ct.C, Q=[o["Qe"], 0, 0, 0], R=o["R"], n_preview=NL)
    tr = g.track(ref.plan.zmp_ref(np.arange(300 + NL) * Tp))
    np.testing.assert_allclose(ref.com_at(np.arange(300) * Tp), tr.X[:, :, 0], atol=KIN_ABS)


def test_velocity_and_acceleration_consistent(ref):
    # trapezoidal integration of v reproduces q; of a reproduces v (independent of the finite differences)
    dt = ref.t[1] - ref.t[0]
    q_int = ref.q[0] + np.concatenate([np.zeros((1, 6)), np.cumsum(0.5 * (ref.v[1:] + ref.v[:-1]) * dt, axis=0)])
    assert np.abs(q_int - ref.q).max() < TRAPEZOID_Q_ABS
    v_int = ref.v[0] + np.concatenate([np.zeros((1, 6)), np.cumsum(0.5 * (ref.a[1:] + ref.a[:-1]) * dt, axis=0)])
    assert np.abs(v_int - ref.v).max() < TRAPEZOID_V_ABS


def test_callable_any_rate(ref):
    q, v, a = ref(3.3)
    assert q.shape == v.shape == a.shape == (6,)
    np.testing.assert_allclose(q, ref.q_at(3.3), atol=KIN_ABS)
    # a sample time gets its table row, equal to the direct computation
    row = ref(ref.t[100])
    for x, y in zip(row, ref.qva_at(ref.t[100])):
        np.testing.assert_allclose(x, y, atol=KIN_ABS, rtol=KIN_ABS)
    np.testing.assert_array_equal(row[0], ref.q[100])


def test_walking_kind_returns_a_joint_trajectory(biped):
    traj = walking.walking(biped, rate_hz=50.0, duration=6.0)
    assert isinstance(traj, JointTrajectory) and traj.duration == 6.0
    q, v, a = traj(2.0)
    assert q.shape == (6,)
    assert "joint limits" in traj.notes[0]
    assert isinstance(walking.walking.OPTIONS, Schema)
    assert set(walking.walking.OPTIONS.names) == {"duration", *walking.GAIT.names}


@pytest.mark.parametrize("bad,match", [
    ({"stride": 0.3}, "unknown option"),
    ({"step_length": -0.1}, "'step_length'"),
    ({"n_steps": 1}, "'n_steps'"),
    ({"n_steps": True}, "'n_steps'"),
    ({"swing_height": "0.04"}, "'swing_height'"),
    ({"preview_dt": float("nan")}, "'preview_dt'"),
])
def test_bad_options(biped, bad, match):
    with pytest.raises(OptionError, match=match):
        walking.walking(biped, rate_hz=50.0, duration=8.0, **bad)


def test_bad_values_name_the_joint_or_the_reach(biped, legs):
    with pytest.raises(ValueError, match=re.escape("leaves its range")):
        walking.walking_reference(biped, rate_hz=20.0, duration=8.0, swing_height=0.15)
    with pytest.raises(ValueError, match="out of reach"):
        walking.leg_ik(legs["l"], [0.0, 0.16905, -0.9])
    with pytest.raises(OptionError, match="duration"):
        walking.walking(biped, rate_hz=50.0, duration=0.0)


def test_feet_end_side_by_side_and_pelvis_over_them(ref):
    # plan: every foothold advances the front foot by step_length (first by half); the last one closes up
    L = ref.plan.options["step_length"]
    ends = [s[4] for s in ref.plan.steps]
    assert ends[0][0] == pytest.approx(L / 2)
    assert ends[-1][0] == pytest.approx(ends[-2][0])
    q_end = ref(ref.plan.t_end + 5.0)[0]
    np.testing.assert_allclose(q_end[:3], q_end[3:], atol=END_POSE_ABS)  # mirror pose: abduction outward on both


def test_many_times_at_once_are_the_per_sample_values(ref):
    # table rows at the sample times, the exact IK with central differences between them
    ts = np.concatenate([ref.t[::7], [0.013, 3.3333, ref.t[-1] - 0.004]])
    Q, V, A = ref.many(ts)
    for k, t in enumerate(ts):
        q, v, a = ref(t)
        np.testing.assert_array_equal(Q[k], q)
        np.testing.assert_array_equal(V[k], v)
        np.testing.assert_array_equal(A[k], a)
