"""The closed loop in C (verify.loops.compiled_loop) against the Python loop it replaces."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import codegen
from codegen.host import HostController
from verify.loops import compiled_loop
from verify.driver import pipeline
from verify.loops.controllers import NumpyController
from verify.loops.closed_loop import simulate
from verify.checks.tolerances import COMPILED_LOOP_REL

DESIGNS_DIR = Path(__file__).resolve().parent.parent / "designs"

#: arm2: no disturbance, 1 kHz; arm3_hinf_block: seed 000's Section 6 disturbance inside the integrator,
#: 100 Hz; biped6_blf: an internal state z (the adaptive gain) recorded every sample
CASES = {"arm2_pdff": 0.3, "arm3_hinf_block": 1.0, "biped6_blf": 0.2}


@pytest.fixture(scope="module", params=sorted(CASES))
def built(request, tmp_path_factory):
    st = pipeline.prepare(DESIGNS_DIR / f"{request.param}.toml", duration=CASES[request.param])
    art = codegen.emit(st.law, tmp_path_factory.mktemp("c"), prefix=st.cfg["codegen"]["prefix"], target=False)
    return st, HostController(art)


def test_compiled_loop_gives_the_python_loop_run(built):
    st, ctl = built
    py = simulate(st.scenario, ctl, loop="python")
    c = simulate(st.scenario, ctl, loop="compiled")
    for name in ("x", "y", "r", "u", "z", "desired", "output", "disturbance"):
        a, b = getattr(py, name), getattr(c, name)
        assert a.shape == b.shape, name
        np.testing.assert_allclose(b, a, rtol=COMPILED_LOOP_REL, atol=COMPILED_LOOP_REL * max(1.0, np.abs(a).max(initial=0)),
                                   err_msg=name)
    np.testing.assert_array_equal(c.status, py.status)
    # "auto" takes the compiled loop for this pair; the run starts from z0 again
    np.testing.assert_array_equal(simulate(st.scenario, ctl).u, c.u)
    assert np.array_equal(c.z[0], st.law.z0.astype(np.float32).astype(float)) or st.law.nz == 0


def test_compiled_loop_refuses_a_python_controller(built):
    st, _ = built
    with pytest.raises(ValueError, match="compiled loop runs a generated-C HostController or a FirmwareController"):
        simulate(st.scenario, NumpyController(st.law), loop="compiled")
    with pytest.raises(ValueError, match="loop must be"):
        simulate(st.scenario, NumpyController(st.law), loop="fast")


def test_an_unstable_loop_stops_at_the_same_sample_in_both(tmp_path):
    st = pipeline.prepare(DESIGNS_DIR / "arm2_pdff.toml", duration=0.05)
    ctl = HostController(codegen.emit(st.law, tmp_path, prefix="arm2pd", target=False))
    # huge initial velocities: the state overflows to inf within the first period
    bad = dataclasses.replace(st.scenario, x0=np.full_like(st.scenario.x0, 1e300))
    msgs = []
    for loop in ("python", "compiled"):
        with pytest.raises(FloatingPointError) as exc:
            simulate(bad, ctl, loop=loop)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1] and "non-finite at t = " in msgs[0]


def test_references_at_once_are_the_per_sample_ones(built):
    st, _ = built
    sc = st.scenario
    ts = np.arange(sc.n_steps()) * sc.simulator.period
    np.testing.assert_array_equal(sc.references(ts), np.array([sc.reference(t) for t in ts]))
    np.testing.assert_array_equal(sc.desireds(ts), np.array([sc.desired(t) for t in ts]))


def test_the_measured_loop_in_c_is_the_python_one(built, tmp_path):
    """FirmwareController (potentiometers, fw_step, PWM pins, driver, delay) compiled against its Python step."""
    from codegen.board import HostBoard
    from verify.loops.controllers import FirmwareController

    st, _ = built
    spec, _ = pipeline.board_of(st)
    law = st.law
    art = codegen.emit(law, tmp_path, prefix=st.cfg["codegen"]["prefix"], target=False, board=spec)

    def controller(**kw):
        return FirmwareController(HostBoard(art.host_lib, art.prefix, spec, nx=law.nx, nr=law.nr, nz=law.nz), **kw)

    py_ctl, c_ctl = controller(), controller()
    py = simulate(st.scenario, py_ctl, loop="python")
    c = simulate(st.scenario, c_ctl, loop="compiled")
    for name in ("x", "u", "z", "r"):
        np.testing.assert_allclose(getattr(c, name), getattr(py, name), rtol=COMPILED_LOOP_REL,
                                   atol=COMPILED_LOOP_REL * max(1.0, np.abs(getattr(py, name)).max(initial=0)))
    np.testing.assert_array_equal(c.status, py.status)
    for key in ("counts", "status"):
        np.testing.assert_array_equal(np.asarray(c_ctl.log[key]), np.asarray(py_ctl.log[key]))
    np.testing.assert_allclose(np.asarray(c_ctl.log["tau_cmd"]), np.asarray(py_ctl.log["tau_cmd"]),
                               rtol=COMPILED_LOOP_REL, atol=COMPILED_LOOP_REL)
    # injected glitches stay in the Python loop, which models them
    glitchy = controller(glitches={3: [0] * spec.nq})
    assert not compiled_loop.applies(st.scenario, glitchy)


#: one RK4 period of the CasADi integrator vs the same RK4 written over Pinocchio's ABA: the same
#: arithmetic in a different order (ABA recursions), ~1e-14 relative per evaluation over 10 substeps
SCALED_PERIOD_REL = 1e-10


def test_a_scaled_plant_is_one_compiled_integrator_for_every_draw(tmp_path):
    """RobotSimulator(scaled_links=True): the link factors are an input; the period matches RK4 over
    Pinocchio's ABA on a scaled copy of the model, compiled and CasADi steps agree, and the compiled
    loop gives the Python loop's run on the drawn plant."""
    import pinocchio as pin

    from verify.loops.plant_sim import RobotSimulator

    st = pipeline.prepare(DESIGNS_DIR / "arm2_pdff.toml", duration=0.2)
    plant, sc = st.plant, st.scenario
    n = plant.nq
    f = np.random.default_rng(3).uniform(0.8, 1.2, 3 * n)
    vm = RobotSimulator(plant, period=sc.simulator.period, substeps=sc.simulator.substeps, scaled_links=True)
    cc = RobotSimulator(plant, period=sc.simulator.period, substeps=sc.simulator.substeps, scaled_links=True,
                        compiled=True, cache_dir=tmp_path)
    vm.link_factors = cc.link_factors = f
    # the independent path: a scaled copy of the Pinocchio model, RK4 in numpy
    model = plant.pin_model.copy()
    for i in range(n):
        nom = model.inertias[i + 1]
        model.inertias[i + 1] = pin.Inertia(nom.mass * f[3 * i], nom.lever * f[3 * i + 1], nom.inertia * f[3 * i + 2])
    data = model.createData()

    def rhs(x, tau):
        return np.concatenate([x[n:], pin.aba(model, data, x[:n], x[n:], tau)])

    x0, u, h = np.array([0.3, -0.5, 0.4, 1.0]), np.array([2.0, -1.0]), vm.dt
    x = x0.copy()
    for _ in range(vm.substeps):
        k1 = rhs(x, u)
        k2 = rhs(x + 0.5 * h * k1, u)
        k3 = rhs(x + 0.5 * h * k2, u)
        k4 = rhs(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(vm.step(x0, u, 0.0), x, rtol=SCALED_PERIOD_REL, atol=SCALED_PERIOD_REL)
    np.testing.assert_allclose(cc.step(x0, u, 0.0), vm.step(x0, u, 0.0), rtol=COMPILED_LOOP_REL, atol=0)
    assert not np.allclose(vm.step(x0, u, 0.0), RobotSimulator(plant, period=vm.period,
                                                               substeps=vm.substeps).step(x0, u, 0.0))
    # the whole loop on the drawn plant, C and Python
    drawn = dataclasses.replace(sc, simulator=cc)
    ctl = HostController(codegen.emit(st.law, tmp_path / "c", prefix="arm2pd", target=False))
    a, b = simulate(drawn, ctl, loop="python"), simulate(drawn, ctl, loop="compiled")
    np.testing.assert_allclose(b.x, a.x, rtol=COMPILED_LOOP_REL, atol=COMPILED_LOOP_REL)
    with pytest.raises(ValueError, match="positive finite"):
        cc.link_factors = -f
    with pytest.raises(ValueError, match="scaled_links=True"):
        sc.simulator.link_factors = f
