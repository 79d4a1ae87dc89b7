"""Robot laws on the recursive dynamics: their steps grow linearly with the joints and agree with the numpy twins.

The step of every robot law family is built on RNEA (and its two-velocity
variant) rather than on the M and C matrices, so its CasADi graph grows
like n. Measured on chains of one repeated block of three links (3, 6 and
9 joints: only n differs): the graph size s(n) is linear when the second
block adds what the first did beyond it, ``|s(9) - 2 s(6) + s(3)| <=
LINEAR_TOL (s(9) - s(6))``; a quadratic part shows as a second difference
of its own size. The matrix form of the hinf_continuous terms
(M alpha + C v_r + g from the CRBA and Christoffel matrices) is measured
too, to show that the test tells the two apart.
The numpy twins (Pinocchio's matrices) check each step on robots of
example-robot-data.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import plants
import synth
from tests.foreign_robots import erd_urdf
from verify.sweeps import bench_scaling

#: second difference of the graph sizes over the first (ours: 0 for a graph that is exactly linear in the
#: blocks; up to ~5 % is seen, from CasADi folding constants differently at the first block's joints: 10 of
#: 190 instructions for the pid step's RNEA at its constant mid-range configuration). A quadratic part gives
#: 18 a / (45 a + 3 b) <= 0.4 of its own (s = a n^2 + b n) and a cubic more; the matrix form of the
#: hinf_continuous terms measures 0.74, pid's dense gain matrices 0.31
LINEAR_TOL = 0.1
CHAIN_JOINTS = (3, 6, 9)
#: CasADi step vs numpy step (Pinocchio's matrices), double precision, relative to max(1, |u|)
#: (the same equations evaluated in another order: ~1e-13 observed)
STEP_REL_F64 = 1e-9
FAMILIES = bench_scaling.FAMILIES


def chain_urdf(n: int) -> str:
    """A serial chain of n identical links (ours): revolute joints about z, y, x in turn, 0.2 m apart."""
    axes = ("0 0 1", "0 1 0", "1 0 0")
    links = ['<link name="base"/>']
    joints = []
    for i in range(n):
        links.append(f'''<link name="l{i}"><inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="1.0"/>
            <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial></link>''')
        parent = "base" if i == 0 else f"l{i - 1}"
        joints.append(f'''<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>
            <origin xyz="{0.0 if i == 0 else 0.2} 0 0" rpy="0 0 0"/><axis xyz="{axes[i % 3]}"/>
            <limit lower="-2.5" upper="2.5" effort="100" velocity="5"/></joint>''')
    return f'<?xml version="1.0"?><robot name="chain{n}">{"".join(links)}{"".join(joints)}</robot>'


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    d = tmp_path_factory.mktemp("chains")
    out = {}
    for n in CHAIN_JOINTS:
        path = d / f"chain{n}.urdf"
        path.write_text(chain_urdf(n))
        out[n] = plants.load_urdf(path)
    return out


def matrix_form_size(plant) -> int:
    """SX instructions of M(q) alpha + C(q, v) v_r + g(q) from the CRBA and Christoffel matrices."""
    n = plant.nq
    q, v, vr, al = (ca.SX.sym(k, n) for k in ("q", "v", "vr", "al"))
    tau = ca.mtimes(plant.mass_matrix(q), al) + ca.mtimes(plant.coriolis_matrix(q, v), vr) + plant.gravity_torque(q)
    return ca.Function("matrix_form", [q, v, vr, al], [tau]).n_instructions()


def second_difference(sizes: dict) -> float:
    """``|s(9) - 2 s(6) + s(3)| / (s(9) - s(6))`` of graph sizes by joints."""
    s3, s6, s9 = (sizes[n] for n in CHAIN_JOINTS)
    return abs(s9 - 2 * s6 + s3) / (s9 - s6)


def chain_law(family, plant, chain3):
    """The family's law on a chain; for hinf_pd_gravity from the 3-joint chain's design, its gains tiled.

    hinf_pd_gravity's design refuses the longer chains (its HJI check finds
    no eps: the family's conservatism, not the step's), and its step's graph
    does not depend on the gains' values, so the 3-joint design with this
    plant and the per-joint gains repeated gives the step a design of its
    own would.
    """
    if family != "hinf_pd_gravity" or plant.nq == chain3.nq:
        return bench_scaling.design_law(family, plant)
    mod = synth.family(family)
    d3 = mod.design(chain3, rate_hz=1000.0, samples=200)
    reps = plant.nq // chain3.nq
    return mod.law(dataclasses.replace(d3, plant=plant, kp=np.tile(d3.kp, reps), kv=np.tile(d3.kv, reps)))


@pytest.mark.parametrize("family", FAMILIES)
def test_step_graph_grows_linearly_with_the_joints(chains, family):
    sizes = {n: chain_law(family, plant, chains[3]).step.n_instructions() for n, plant in chains.items()}
    assert second_difference(sizes) <= LINEAR_TOL, (family, sizes)


def test_the_linearity_test_refuses_the_matrix_form(chains):
    sizes = {n: matrix_form_size(plant) for n, plant in chains.items()}
    assert second_difference(sizes) > 5 * LINEAR_TOL, sizes


@pytest.fixture(scope="module")
def ur5():
    return plants.load_urdf(erd_urdf("ur_description/urdf/ur5_robot.urdf"))


@pytest.mark.parametrize("family", FAMILIES)
def test_step_matches_its_numpy_twin_on_a_foreign_robot(ur5, family):
    """The CasADi step (recursive) against the family's numpy step (Pinocchio's M, C, g) on the UR5."""
    law = bench_scaling.design_law(family, ur5)
    rng = np.random.default_rng(5)
    for _ in range(10):
        x, r = bench_scaling._random_inputs(ur5, law, rng)
        z = law.z0 + 0.1 * rng.normal(size=law.z0.shape)
        u, z_next = law.evaluate(x, r, z)
        u_ref, z_ref = law.numpy_step(x, r, z)
        scale = max(1.0, np.abs(u_ref).max())
        assert np.abs(u - u_ref).max() <= STEP_REL_F64 * scale, family
        assert np.abs(z_next - z_ref).max(initial=0.0) <= STEP_REL_F64 * max(1.0, np.abs(z_ref).max(initial=0.0)), \
            family
