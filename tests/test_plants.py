"""plants: CasADi recursive algorithms against Pinocchio, properties, loaders."""


import casadi as ca
import numpy as np
import pytest

import plants
from plants.reference import PinocchioDynamics
from verify.checks import tolerances
from tests.foreign_robots import erd_urdf

N_STATES = 100


ROBOT_CASES = [*plants.ROBOTS, "ur5", "panda"]  # panda has prismatic finger joints


def _load(name):
    if name == "ur5":
        return plants.load_urdf(erd_urdf("ur_description/urdf/ur5_robot.urdf"))
    if name == "panda":
        return plants.load_urdf(erd_urdf("panda_description/urdf/panda.urdf"))
    return plants.load(name)


def _rel(a, b):
    a = np.asarray(a, float).reshape(np.shape(b))
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


@pytest.mark.parametrize("name", ROBOT_CASES)
def test_casadi_matches_pinocchio(name):
    plant = _load(name)
    ref = PinocchioDynamics(plant)
    rng = np.random.default_rng(12)
    worst = {}
    for _ in range(N_STATES):
        q, v = plant.random_state(rng)
        a = rng.normal(size=plant.nq) * 5
        tau = rng.normal(size=plant.nq) * 0.5 * plant.tau_max
        pairs = {
            "crba": (plant.mass_matrix(q), ref.M(q)),
            "coriolis": (plant.coriolis_matrix(q, v), ref.C(q, v)),
            "gravity": (plant.gravity_torque(q), ref.g(q)),
            "nle": (plant.bias(q, v), ref.h(q, v)),
            "rnea": (plant.inverse_dynamics(q, v, a), ref.rnea(q, v, a)),
            "aba": (plant.forward_dynamics(q, v, tau), ref.aba(q, v, tau)),
        }
        for k, (mine, theirs) in pairs.items():
            worst[k] = max(worst.get(k, 0.0), _rel(mine, theirs))
    assert max(worst.values()) < tolerances.MODEL_REL_F64, worst


ROBOT_CASES_TWO_VELOCITY = [*plants.ROBOTS, "ur5", "panda"]


@pytest.mark.parametrize("name", ROBOT_CASES_TWO_VELOCITY)
def test_two_velocity_rnea_is_the_christoffel_form(name):
    """M a + C(q, v) w + g by the two-velocity RNEA against the matrix path and Pinocchio's matrices.

    The matrix path is the CRBA matrix and the Christoffel C of its
    derivatives (plants.rbd.christoffel_coriolis); Pinocchio's is crba,
    computeCoriolisMatrix and computeGeneralizedGravity. Pinocchio 4.1's
    C agrees with the Christoffel one here; the symmetry C(q, v) w = C(q, w) v
    is what singles out the Christoffel C among the C with the right C v
    and dM/dt = C + C' (a one-sided RNEA gives the right C v, not this).
    """
    plant = _load(name)
    ref = PinocchioDynamics(plant)
    rng = np.random.default_rng(21)
    f = plant.inverse_dynamics_two_velocity
    worst = {}
    for _ in range(N_STATES // 4):
        q, v = plant.random_state(rng)
        w = rng.uniform(-plant.v_max, plant.v_max)
        a = rng.normal(size=plant.nq) * 5
        mine = np.array(f(q, v, w, a)).ravel()
        matrix = (np.array(plant.mass_matrix(q)) @ a + np.array(plant.coriolis_matrix(q, v)) @ w
                  + np.array(plant.gravity_torque(q)).ravel())
        pin_path = ref.M(q) @ a + ref.C(q, v) @ w + ref.g(q)
        g = np.array(plant.gravity_torque(q)).ravel()
        swapped = np.array(f(q, w, v, a)).ravel()
        worst["matrix path"] = max(worst.get("matrix path", 0.0), _rel(mine, matrix))
        worst["pinocchio"] = max(worst.get("pinocchio", 0.0), _rel(mine, pin_path))
        worst["C(v) w = C(w) v"] = max(worst.get("C(v) w = C(w) v", 0.0), _rel(mine - g, swapped - g))
        worst["w = v is rnea"] = max(worst.get("w = v is rnea", 0.0), _rel(f(q, v, v, a), ref.rnea(q, v, a)))
    assert max(worst.values()) < tolerances.MODEL_REL_F64, worst


@pytest.mark.parametrize("name", ROBOT_CASES_TWO_VELOCITY)
def test_mass_times_and_its_inverse_against_pinocchio(name):
    """M(q) a by RNEA and M(q)^-1 b by ABA (no matrix formed) against Pinocchio's crba and a dense solve."""
    plant = _load(name)
    ref = PinocchioDynamics(plant)
    rng = np.random.default_rng(22)
    worst = 0.0
    for _ in range(N_STATES // 4):
        q, _ = plant.random_state(rng)
        a = rng.normal(size=plant.nq)
        M = ref.M(q)
        worst = max(worst, _rel(plant.mass_times(q, a), M @ a),
                    _rel(plant.mass_inverse_times(q, a), np.linalg.solve(M, a)))
    assert worst < tolerances.MODEL_REL_F64


@pytest.mark.parametrize("name", plants.ROBOTS)
def test_mdot_minus_2c_is_skew(name):
    plant = _load(name)
    q = ca.SX.sym("q", plant.nq)
    v = ca.SX.sym("v", plant.nq)
    M = plant.mass_matrix(q)
    Mdot = ca.jtimes(M, q, v)
    S = ca.Function("S", [q, v], [Mdot - 2 * plant.coriolis_matrix(q, v)])
    rng = np.random.default_rng(3)
    for _ in range(N_STATES):
        qq, vv = plant.random_state(rng)
        Sn = np.array(S(qq, vv))
        assert np.max(np.abs(Sn + Sn.T)) < tolerances.IDENTITY_REL_F64 * max(1.0, np.max(np.abs(Sn)))


@pytest.mark.parametrize("name", ["arm2", "arm3"])
def test_energy_conserved_unforced(name):
    """RK4 without torque or damping: energy drift shrinks like h^4."""
    from verify.loops.plant_sim import RobotSimulator

    plant = _load(name)
    rng = np.random.default_rng(5)
    q, v = plant.random_state(rng, v_scale=0.3)
    x0 = np.concatenate([q, v])
    E = plant.energy
    E0 = float(E(q, v))
    scale = abs(E0) + float(0.5 * v @ np.array(plant.mass_matrix(q)) @ v) + 1.0
    drifts = []
    for substeps in (5, 10):
        sim = RobotSimulator(plant, period=0.01, substeps=substeps)
        x = x0.copy()
        for k in range(100):  # 1 s
            x = sim.step(x, np.zeros(plant.nq), k * 0.01)
        drifts.append(abs(float(E(x[:plant.nq], x[plant.nq:])) - E0) / scale)
    assert drifts[1] < tolerances.ENERGY_REL_RK4
    # fourth order: halving h divides the drift by ~16 (allow 8 for round-off)
    assert drifts[0] / max(drifts[1], 1e-16) > 8 or drifts[0] < tolerances.RK4_DRIFT_FLOOR


def test_energy_function_against_pinocchio():
    import pinocchio as pin

    plant = plants.load("arm3")
    data = plant.pin_model.createData()
    rng = np.random.default_rng(8)
    for _ in range(20):
        q, v = plant.random_state(rng)
        ke = pin.computeKineticEnergy(plant.pin_model, data, q, v)
        pe = pin.computePotentialEnergy(plant.pin_model, data, q)
        assert abs(float(plant.energy(q, v)) - (ke + pe)) < tolerances.IDENTITY_REL_F64 * (1 + abs(ke + pe))


def test_frame_translation_against_pinocchio():
    plant = plants.load("biped6")
    ref = PinocchioDynamics(plant)
    rng = np.random.default_rng(9)
    f = plant.frame_translation("l_foot")
    for _ in range(20):
        q, _ = plant.random_state(rng)
        assert np.allclose(np.array(f(q)).ravel(), ref.frame_translation(q, "l_foot"), atol=tolerances.CLOSED_FORM_F64)
    # all joints zero: straight legs, documented foot position
    assert np.allclose(np.array(f(np.zeros(6))).ravel(), [0, 0.16905, -0.8691], atol=tolerances.CLOSED_FORM_F64)
    with pytest.raises(ValueError, match="no frame 'nose'"):
        plant.frame_translation("nose")


def test_limits_from_urdf():
    plant = plants.load("biped6")
    deg = np.pi / 180
    assert np.allclose(plant.q_min[[1, 2]], [-10 * deg, 5 * deg])
    assert np.allclose(plant.q_max[[1, 2]], [35 * deg, 60 * deg])
    assert np.all(plant.tau_max == 80)


def test_missing_urdf(tmp_path):
    with pytest.raises(FileNotFoundError, match="URDF not found"):
        plants.load_urdf(tmp_path / "nope.urdf")


def test_malformed_urdf(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ValueError, match="not well-formed XML"):
        plants.load_urdf(p)


def test_urdf_without_limits(tmp_path):
    src = (plants.ROBOTS_DIR / "arm2.urdf").read_text()
    bad = src.replace('<limit lower="-2.8" upper="2.8" effort="15" velocity="10"/>', "")
    p = tmp_path / "nolimit.urdf"
    p.write_text(bad)
    with pytest.raises(ValueError, match="has no <limit>"):
        plants.load_urdf(p)


def test_a_continuous_joint_is_an_angle_without_position_limits(tmp_path):
    """Issue 22 item 4 (was refused): the elbow made continuous keeps its effort and velocity limits only."""
    src = (plants.ROBOTS_DIR / "arm2.urdf").read_text()
    p = tmp_path / "cont.urdf"
    p.write_text(src.replace('name="elbow" type="revolute"', 'name="elbow" type="continuous"'))
    plant = plants.load_urdf(p)
    assert plant.continuous == (False, True)
    assert plant.q_min[0] == pytest.approx(-np.pi) and plant.q_min[1] == -np.inf and plant.q_max[1] == np.inf
    np.testing.assert_array_equal(plant.tau_max, [150.0, 15.0])


def test_unknown_plant_name():
    with pytest.raises(ValueError, match="unknown plant 'arm9'"):
        plants.load("arm9")


def test_foreign_urdf_without_limits_is_a_clear_error():
    """example-robot-data's double pendulum has no position limits."""
    with pytest.raises(ValueError, match="needs finite position limits"):
        plants.load_urdf(erd_urdf("double_pendulum_description/urdf/double_pendulum.urdf"))


@pytest.mark.parametrize("name", [*plants.ROBOTS, "ur5"])
def test_scaled_links_match_pinocchio_with_the_scaled_model(name):
    """forward_dynamics_scaled against Pinocchio's ABA on a copy of the model with each link's mass, COM and
    inertia scaled by the same factors (drawn in [0.8, 1.2], seeded); factors of 1 give the nominal ABA."""
    import pinocchio as pin

    plant = _load(name)
    rng = np.random.default_rng(21)
    n = plant.nq
    ones = np.ones(3 * n)
    worst = 0.0
    for _ in range(20):
        f = rng.uniform(0.8, 1.2, 3 * n)
        model = plant.pin_model.copy()
        for i in range(n):
            nominal = model.inertias[i + 1]
            model.inertias[i + 1] = pin.Inertia(nominal.mass * f[3 * i], nominal.lever * f[3 * i + 1],
                                                nominal.inertia * f[3 * i + 2])
        data = model.createData()
        q, v = plant.random_state(rng)
        tau = rng.normal(size=n) * 0.5 * plant.tau_max
        theirs = pin.aba(model, data, q, v, tau)
        worst = max(worst, _rel(plant.forward_dynamics_scaled(q, v, tau, f), theirs))
        nominal_a = np.asarray(plant.forward_dynamics(q, v, tau), float).reshape(-1)
        assert _rel(plant.forward_dynamics_scaled(q, v, tau, ones), nominal_a) < tolerances.MODEL_REL_F64
    assert worst < tolerances.MODEL_REL_F64, worst
