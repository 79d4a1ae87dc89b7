"""The perturbation test on the end-to-end window: every design built as another machine would build it.

Each member of :data:`verify.campaigns.perturb.PERTURBATIONS` (solver tolerances
x100 and /100, every input moved by a few ulps, the rounding along every run
and of the Riccati solves moved by a few ulps, BLAS on one thread) builds
each design in a process of its own, with every gate and the golden
figures of the short window on: the build must install. The nominal build
(BLAS on this machine's cores) is the end-to-end test itself
(tests/test_designs.py); ``make perturb`` runs every member full length.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from plants.perturbation import ENV, Perturbation, current
from verify.checks import golden, tolerances
from verify.campaigns import perturb

DESIGNS = sorted((Path(__file__).resolve().parent.parent / "designs").glob("*.toml"))
#: the members run here; blas_4_threads runs in `make perturb` (the nominal run already has several)
MEMBERS = ("solver_tol_x100", "solver_tol_div100", "inputs_ulps", "rounding_ulps", "blas_1_thread")


@pytest.mark.parametrize("member", MEMBERS)
@pytest.mark.parametrize("design", DESIGNS, ids=[d.stem for d in DESIGNS])
def test_every_gate_and_golden_holds_on_another_machine(member, design, tmp_path):
    code, text = perturb.run_member(member, [design], tmp_path, duration=golden.SHORT_DURATION)
    assert code == 0, f"{design.stem} under {member} ({perturb.PERTURBATIONS[member][0]}):\n{text[-3000:]}"
    assert (tmp_path / design.stem / "metrics.json").is_file()


def test_perturbation_moves_inputs_by_at_most_its_ulps_and_is_seeded():
    p = Perturbation(input_ulps=4, seed=3)
    moved = [p.move(0.1, "d", i) for i in range(200)]
    ulp = abs(float(__import__("numpy").spacing(0.1)))
    assert max(abs(m - 0.1) for m in moved) <= 4 * ulp * (1 + 1e-12)
    assert len(set(moved)) > 1 and moved == [p.move(0.1, "d", i) for i in range(200)]
    assert Perturbation().move(0.1, "d") == 0.1


def test_environment_carries_the_member_and_refuses_unknown_keys(monkeypatch):
    monkeypatch.setenv(ENV, perturb.PERTURBATIONS["solver_tol_x100"][1][ENV])
    assert current().solver_tol_scale == 100.0
    from synth.solvers import lmi

    assert lmi.solver_options()["tol_feas"] == pytest.approx(100 * lmi.SOLVER_TOL)
    monkeypatch.setenv(ENV, '{"solver_scale": 2}')
    with pytest.raises(ValueError, match="unknown keys.*solver_scale"):
        current()
    monkeypatch.delenv(ENV)
    assert current().is_identity


ROUNDING = Perturbation(rounding_ulps=tolerances.PERTURB_ROUNDING_ULPS, seed=5)


def _ulps_between(a, b):
    """Signed count of doubles from a to b (same sign, both finite)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ia, ib = a.view(np.int64), b.view(np.int64)
    return np.where(a >= 0, ib - ia, ia - ib)


def test_rounding_moves_each_state_by_its_seeded_ulps_and_leaves_zeros():
    x = np.array([0.3, -2.0, 0.0, 1e-300, np.inf, 7.5e3])
    moved = ROUNDING.round_state(x, 0.25)
    k = ROUNDING.state_moves(0.25, x.size)
    assert np.abs(k).max() <= tolerances.PERTURB_ROUNDING_ULPS and len(set(k.tolist())) > 1
    finite = np.isfinite(x) & (x != 0)
    np.testing.assert_array_equal(_ulps_between(x[finite], moved[finite]), k[finite])
    assert moved[2] == 0.0 and moved[4] == np.inf
    # seeded and counter-based: the same time and state give the same moves, another time or stream others
    np.testing.assert_array_equal(ROUNDING.round_state(x, 0.25), moved)
    assert not np.array_equal(ROUNDING.state_moves(0.5, 64), ROUNDING.state_moves(0.25, 64))
    assert not np.array_equal(ROUNDING.state_moves(0.25, 64, 1), ROUNDING.state_moves(0.25, 64))
    np.testing.assert_array_equal(Perturbation().round_state(x, 0.25), x)
    with pytest.raises(ValueError, match="rounding_ulps"):
        Perturbation(rounding_ulps=-1)


@pytest.mark.parametrize("switch_at", [None, 4e-4])
def test_the_c_integrator_moves_the_state_as_round_state_does(switch_at, tmp_path):
    """The hash and the ulp steps in C (verify.loops.plant_sim.PLANT_C) are the Python ones, bit for bit."""
    import plants
    from verify.loops.plant_sim import RobotSimulator

    plant = plants.load("arm2")
    kw = dict(period=1e-3, substeps=4, compiled=True, cache_dir=tmp_path, switch_at=switch_at)
    nominal, moved = RobotSimulator(plant, rounding=Perturbation(), **kw), RobotSimulator(plant, rounding=ROUNDING, **kw)
    x = np.array([0.3, -0.2, 0.5, 0.1])
    u = np.array([1.0, -0.5] * (1 if switch_at is None else 2))
    for k in range(20):
        t = k * 1e-3
        np.testing.assert_array_equal(moved.step(x, u, t), ROUNDING.round_state(nominal.step(x, u, t), t))
    # the CasADi virtual machine's path moves it in Python
    vm = RobotSimulator(plant, period=1e-3, substeps=4, rounding=ROUNDING, switch_at=switch_at)
    vm_nominal = RobotSimulator(plant, period=1e-3, substeps=4, rounding=Perturbation(), switch_at=switch_at)
    np.testing.assert_array_equal(vm.step(x, u, 0.003), ROUNDING.round_state(vm_nominal.step(x, u, 0.003), 0.003))


def test_both_loops_move_a_run_alike_under_the_rounding_member(monkeypatch, tmp_path):
    """The generated C against the plant, Python loop and compiled loop, under the member: the same run, and not
    the nominal one (the state is moved at every period in both)."""
    import codegen
    from codegen.host import HostController
    from verify.driver import pipeline
    from verify.loops.closed_loop import simulate

    st = pipeline.prepare(Path(__file__).resolve().parent.parent / "designs" / "arm2_pdff.toml", duration=0.2)
    ctl = HostController(codegen.emit(st.law, tmp_path, prefix="arm2pd", target=False))
    nominal = simulate(st.scenario, ctl, loop="compiled")
    sim = st.scenario.simulator
    moved_sim = type(sim)(sim.plant, period=sim.period, substeps=sim.substeps, compiled=True,
                          cache_dir=sim.cache_dir, rounding=ROUNDING)
    sc = dataclasses.replace(st.scenario, simulator=moved_sim)
    c, py = simulate(sc, ctl, loop="compiled"), simulate(sc, ctl, loop="python")
    np.testing.assert_allclose(c.x, py.x, rtol=tolerances.COMPILED_LOOP_REL, atol=0)
    assert not np.array_equal(c.x, nominal.x)
    # a few ulps a period, in a stable loop: the runs stay within rounding of each other
    np.testing.assert_allclose(c.x, nominal.x, rtol=1e-9, atol=1e-12)


def test_a_double_step_is_moved_by_the_rounding_member_and_the_generated_c_is_not():
    from types import SimpleNamespace

    from verify.loops.controllers import ROUNDING_STREAM_U, NumpyController

    u_raw, z_step = np.array([1.5, -0.25]), np.array([3.0])
    law = SimpleNamespace(u_min=np.full(2, -10.0), u_max=np.full(2, 10.0), u_safe=np.zeros(2), z0=np.array([1.0]),
                          period=1e-3, numpy_step=lambda x, r, z: (u_raw, z + z_step))
    moved, plain = NumpyController(law, rounding=ROUNDING), NumpyController(law, rounding=Perturbation())
    du = []
    for k in range(12):
        (u1, _), (u0, _) = moved.step(np.zeros(4), np.zeros(6)), plain.step(np.zeros(4), np.zeros(6))
        du.append(_ulps_between(u0, u1))
        assert np.abs(_ulps_between(plain.z, moved.z)).max() <= tolerances.PERTURB_ROUNDING_ULPS * (k + 1)
    du = np.array(du)
    assert np.abs(du).max() <= tolerances.PERTURB_ROUNDING_ULPS and np.count_nonzero(du) > 6
    assert not np.array_equal(moved.z, plain.z)
    moved.reset()  # the moves restart with the run
    np.testing.assert_array_equal(moved.step(np.zeros(4), np.zeros(6))[0],
                                  ROUNDING.round_state(u_raw, 0.0, ROUNDING_STREAM_U))


def test_the_riccati_data_is_moved_by_its_backward_error(monkeypatch):
    """Under the member dare.solve answers a problem within rounding_ulps unit roundoffs of its data's norm."""
    from synth.solvers import dare

    A = np.array([[1.0, 0.01, 5e-5], [0.0, 1.0, 0.01], [0.0, 0.0, 1.0]])
    B = np.array([[1.7e-7], [5e-5], [0.01]])
    Q, R = np.diag([1.0, 0.0, 0.0]), np.array([[1e-6]])
    K0 = dare.solve(A, B, Q, R).K
    monkeypatch.setenv(ENV, ROUNDING.as_env())
    K1 = dare.solve(A, B, Q, R).K
    rel = np.linalg.norm(K1 - K0) / np.linalg.norm(K0)
    assert 0 < rel < 1e-9  # moved, by rounding (the DARE's condition times a few unit roundoffs)
    for M, name in ((A, "A"), (Q, "Q")):
        E = current().move_normwise(M, "dare", name, symmetric=name == "Q") - M
        assert 0 < np.abs(E).max() <= tolerances.PERTURB_ROUNDING_ULPS * 2.0 ** -53 * np.linalg.norm(M)
    assert np.array_equal(current().move_normwise(Q, "dare", "Q", symmetric=True),
                          current().move_normwise(Q, "dare", "Q", symmetric=True).T)


#: issue 29: on another CPU, biped6_blf's scenario.joint_range.numpy.worst_excursion_deg moved by this much
#: (deg) from the value this machine pins
OTHER_MACHINE_EXCURSION_DEG = 1.18e-11


def test_the_rounding_member_moves_seed_003s_closest_approach_as_another_cpu_did(monkeypatch):
    """biped6_blf comes closest to its range at the top of l_hip_abd's reference (t = 47.3 s); the reference
    reaches there through the walking gait's preview DARE. The member's move times SPREAD_FACTOR, the golden
    tolerance it gives, covers what another CPU measured; the state moves alone do not (issue 29)."""
    import plants
    from synth.references import walking

    plant = plants.load("biped6")
    top = lambda: walking.walking_reference(plant, rate_hz=1000.0, duration=50.0).q[:, 0].max()
    nominal = top()
    monkeypatch.setenv(ENV, perturb.PERTURBATIONS["rounding_ulps"][1][ENV])
    moved_deg = abs(np.degrees(top() - nominal))
    assert tolerances.SPREAD_FACTOR * moved_deg >= OTHER_MACHINE_EXCURSION_DEG
    assert moved_deg < 1e-9  # still rounding, not a different gait
