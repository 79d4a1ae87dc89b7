"""LMI robust dynamic output feedback (seed 001 eqs. (10)-(29)): certificates, constraints, options."""

import numpy as np
import pytest

import plants
from synth.errors import DesignError
from synth.laws import lmi_output_feedback as lmi
from synth.options import OptionError

#: relative slack on the constraint and cost bounds checked along a simulated
#: regulation run: the LMIs hold them with equality at the optimum and Clarabel
#: solves to ~1e-8, so the simulated figures touch the bounds to that accuracy
BOUND_RTOL = 1e-6

#: CasADi step vs the numpy step on O(1) random inputs (double precision); the
#: controller matrices reach ~1e3, so z_next carries round-off of that size
STEP_REL = 1e-12
Z_ABS = 1e-9

#: static gain N (11) = 1 / DC gain, computed by a linear solve: round-off only
DC_ABS = 1e-8

#: Clarabel meets an asked eigenvalue margin to its absolute tolerance (~1e-8)
SOLVER_ABS = 1e-8

#: samples of the regulation run: spectral radius <= 0.981, so 3000 samples leave
#: 0.981^6000 < 1e-49 of the cost
N_REGULATION = 3000


@pytest.fixture(scope="module")
def plant():
    return plants.load("cart_table", dt=0.2, zc=0.48)


@pytest.fixture(scope="module", params=[(1e-15, 1e-2), (1.0, 1e-2), (1.0, 1.0)], ids=["R1e-15", "R1Q1e-2", "R1Q1"])
def des(plant, request):
    R, Q = request.param
    return lmi.design(plant, rate_hz=5.0, R=R, Q=Q)


def test_certificate_every_named_lmi(des):
    c = des.certificate
    for k in ("min_eig_lmi18", "min_eig_S", "min_eig_init", "min_eig_input19", "min_eig_output20"):
        assert c[k] > 0, k  # synth.solvers.lmi.solve re-checked each one's eigenvalues
    assert c["min_eig_S"] > lmi.OPTIONS["margin"].default - SOLVER_ABS  # S >= margin I as asked
    assert c["max_eig_decrease"] <= lmi.OPTIONS["cert_tol"].default
    assert c["min_eig_W"] > 0
    assert des.solver["status"] in ("optimal", "optimal_inaccurate")


def test_lyapunov_and_cost_bound_in_original_coordinates(des):
    # independent of the LMI variables: simulate the regulation problem from x_e(0) = [x0; x_c(0)]
    # and check KBM's guarantee J = sum x'Qx + u'Ru <= gamma, and the constraints along the way
    Acl, _, Cp, Ku = des.closed_loop()
    assert np.abs(np.linalg.eigvals(Acl)).max() < 1
    xe = np.concatenate([des.x0, des.xc0])
    J = 0.0
    for _ in range(N_REGULATION):
        u = float((Ku @ xe)[0])
        J += float(xe[:3] @ des.Q @ xe[:3]) + des.R[0, 0] * u * u
        assert abs(u) <= des.u_max * (1 + BOUND_RTOL)
        xe = Acl @ xe
        assert abs(float((Cp @ xe)[0])) <= des.p_max * (1 + BOUND_RTOL)
    assert J <= des.gamma * (1 + BOUND_RTOL)


def test_static_gain_is_one(des):
    # closed form: the plant is a triple integrator, so the loop has unity DC gain and N = 1
    assert des.N == pytest.approx(1.0, abs=DC_ABS)


def test_step_response_settles_on_the_reference(des):
    # the closed-loop matrices with input p_ref (not the Law): from rest, x_c(0) of the design step
    Acl, Bref, Cp, _ = des.closed_loop()
    h = des.step
    xe = np.concatenate([np.zeros(3), des.xc0])
    for _ in range(N_REGULATION):
        xe = Acl @ xe + Bref[:, 0] * h
    assert float((Cp @ xe)[0]) == pytest.approx(h, abs=BOUND_RTOL * h)


def test_law_step_equals_numpy_step(des):
    law = lmi.law(des)
    assert (law.nx, law.nr, law.nz, law.nu) == (1, 1, 3, 1)
    assert law.u_max.tolist() == [des.u_max]
    np.testing.assert_array_equal(law.z0, des.xc0)
    rng = np.random.default_rng(2)
    for _ in range(20):
        x, r, z = rng.normal(size=1), rng.normal(size=1), rng.normal(size=3)
        u, zn = law.evaluate(x, r, z)
        ur, znr = law.numpy_step(x, r, z)
        np.testing.assert_allclose(u, ur, rtol=STEP_REL, atol=Z_ABS)
        np.testing.assert_allclose(zn, znr, rtol=STEP_REL, atol=Z_ABS)


def test_input_constraint_too_tight_is_named(plant):
    with pytest.raises(DesignError, match=r"input constraint \(19\)/\(25\).*cannot be met.*raise u_max"):
        lmi.design(plant, rate_hz=5.0, u_max=0.01)


def test_papers_step_equal_to_p_max_has_no_interior(plant):
    with pytest.raises(DesignError, match="output constraint"):
        lmi.design(plant, rate_hz=5.0, step=0.1)


def test_readings_of_the_initial_condition(plant, des):
    """Each reading's start condition holds at its solution, checked on W rebuilt from X, Y (not the LMI)."""
    x0 = np.array([-0.09, 0.0, 0.0])
    R, Q = float(des.R[0, 0]), float(des.Q[0, 0])
    # default: x0' X^-1 x0 <= 1 and x_c(0) the minimiser, level 1 at the optimum (the constraint is active)
    assert des.initial_condition == "plant_block" and des.guaranteed
    assert x0 @ np.linalg.solve(des.X, x0) <= 1 + BOUND_RTOL
    # controller_block: x0' Y^-1 x0 <= 1 instead; the best start is outside the ellipsoid (no guarantee)
    cb = lmi.design(plant, rate_hz=5.0, R=R, Q=Q, initial_condition="controller_block")
    assert x0 @ np.linalg.solve(cb.Y, x0) <= 1 + BOUND_RTOL and not cb.guaranteed
    assert cb.gamma < des.gamma  # a weaker condition: a smaller cost bound
    # the controller started at 0 under the default LMIs: outside, reported, not refused
    z = lmi.design(plant, rate_hz=5.0, R=R, Q=Q, controller_start="zero")
    assert np.array_equal(z.xc0, np.zeros(3)) and not z.guaranteed and z.gamma == pytest.approx(des.gamma)
    assert "OUTSIDE the invariant ellipsoid" in "\n".join(z.report_lines())
    # state_zero: [x0; 0] inside, certified with x_c(0) = 0 (feasible for a smaller step; Table II column 2)
    sz = lmi.design(plant, rate_hz=5.0, R=1.0, Q=1e-2, step=0.05, initial_condition="state_zero")
    x0s = np.array([-0.05, 0.0, 0.0])
    assert np.array_equal(sz.xc0, np.zeros(3)) and sz.guaranteed and x0s @ sz.Y @ x0s <= 1 + BOUND_RTOL
    with pytest.raises(DesignError, match="output constraint"):
        lmi.design(plant, rate_hz=5.0, R=R, Q=Q, initial_condition="state_zero")


def test_statespace_plant_is_accepted(plant):
    control = pytest.importorskip("control")
    a = lmi.design(plant, rate_hz=5.0)
    b = lmi.design(control.ss(plant.A, plant.B, plant.C, plant.D, plant.dt), rate_hz=5.0)
    assert a.gamma == pytest.approx(b.gamma, rel=BOUND_RTOL)


@pytest.mark.parametrize("bad,match", [
    ({"x_max": 1.0}, "unknown option"),
    ({"u_max": 0.0}, "'u_max'"),
    ({"p_max": float("inf")}, "'p_max'"),
    ({"step": -0.1}, "'step'"),
    ({"R": "1"}, "'R'"),
    ({"Q": [1.0, 1.0]}, "Q must be"),
    ({"Q": -1.0}, "positive semidefinite"),
    ({"initial_condition": "X"}, "'initial_condition'"),
    ({"controller_start": 0.0}, "'controller_start'"),
])
def test_bad_options(plant, bad, match):
    with pytest.raises(OptionError, match=match):
        lmi.design(plant, rate_hz=5.0, **bad)


def test_bad_rate(plant):
    with pytest.raises(ValueError, match="dt = 1/rate_hz"):
        lmi.design(plant, rate_hz=100.0)
