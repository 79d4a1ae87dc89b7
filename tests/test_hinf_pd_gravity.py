"""The gravity-compensated H-infinity regulator (synth/laws/hinf_pd_gravity.py).

Checked against things the design does not use: the CasADi step against the
numpy step (Pinocchio's gravity) on seeded random states; the certificate's
HJI inequality re-evaluated at states of another seed; the closed-form
matrices Q, P_V of the docstring by hand; refusals.
"""

import numpy as np
import pytest

import plants
import synth
from synth.errors import DesignError
from synth.laws import hinf_pd_gravity as hpg
from synth.options import OptionError

#: float64 agreement of the two implementations of the same formula (N m); ours
STEP_ATOL = 1e-9
#: states of the independent HJI re-check (a seed the design does not use)
RECHECK_SAMPLES, RECHECK_SEED = 3000, 12345


@pytest.fixture(scope="module")
def arm3():
    return plants.load("arm3")


@pytest.fixture(scope="module")
def designed(arm3):
    d = hpg.design(arm3, rate_hz=100.0, samples=300)
    return d, hpg.law(d)


def test_registered_family_and_step_matches_numpy_step(arm3, designed):
    assert synth.family("hinf_pd_gravity") is hpg
    d, law = designed
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(arm3.q_min, arm3.q_max)
        x = np.concatenate([q, rng.uniform(-arm3.v_max, arm3.v_max)])
        r = np.concatenate([rng.uniform(arm3.q_min, arm3.q_max), rng.normal(size=6)])
        u_c = np.array(law.step(x, r, np.zeros(0))[0]).ravel()
        u_np, z = law.numpy_step(x, r, np.zeros(0))
        assert np.allclose(u_c, u_np, atol=STEP_ATOL) and z.size == 0
        # the regulator: tau = g(q) - Kp (q - q_d) - Kv v, v_d and a_d unused
        g = np.array(arm3.gravity_torque(q)).ravel()
        assert np.allclose(u_np, g - d.kp * (q - r[:3]) - d.kv * x[3:], atol=STEP_ATOL)


def test_certificate_matrices_by_hand_and_positive(designed):
    d, _ = designed
    b = d.bounds
    kp, kv, kvm = d.kp.min(), d.kv.min(), d.kv.max()
    Q, PV = hpg.certificate_matrices(d.eps, kp=kp, kv=kv, kv_max=kvm, gamma=d.gamma, rho=d.rho, m_min=b["m_min"],
                                     m_max=b["m_max"], k_c1=b["k_C1"])
    g2 = d.gamma ** 2
    assert Q[0, 0] == pytest.approx(d.eps * kp - d.eps ** 2 / (2 * g2) - d.rho ** 2 / 2)
    assert Q[1, 1] == pytest.approx(kv - d.eps * (b["m_max"] + b["k_C1"]) - 1 / (2 * g2) - d.rho ** 2 / 2)
    assert Q[0, 1] == pytest.approx(-d.eps * (kvm + 1 / g2) / 2)
    assert np.linalg.eigvalsh(Q)[0] == pytest.approx(d.q_min_eig) and d.q_min_eig > 0
    assert np.linalg.eigvalsh(PV)[0] == pytest.approx(d.pv_min_eig) and d.pv_min_eig > 0
    # the H-infinity damping floor
    assert d.kappa == pytest.approx(1 / (2 * g2) + d.rho ** 2 / 2) and np.all(d.kv > d.kappa)


def test_hji_inequality_holds_at_independent_states_and_is_not_vacuous(arm3, designed):
    d, _ = designed
    res, scale = hpg.hji_residuals(arm3, d.kp, d.kv, d.eps, d.gamma, d.rho, d.q_min_eig,
                                   samples=RECHECK_SAMPLES, seed=RECHECK_SEED)
    assert np.all(res <= hpg.HJI_ROUNDOFF_REL * scale)
    # a decay rate 20x the certified one is not admitted somewhere: the check can fail
    res20, _ = hpg.hji_residuals(arm3, d.kp, d.kv, d.eps, d.gamma, d.rho, 20 * d.q_min_eig,
                                 samples=RECHECK_SAMPLES, seed=RECHECK_SEED)
    assert np.any(res20 > 0)


def test_sampled_loop_check_matches_a_scalar_closed_form():
    # one joint, m = 1: Phi's spectral radius for kp T^2 = 0.25, kv T = 1 (stable) and kv T = 5 (unstable)
    T = 0.01
    ok = hpg.sampled_radius([np.eye(1)], np.array([0.25 / T ** 2]), np.array([1.0 / T]), T)
    Phi = np.array([[1 - 0.125, T - T / 2], [-0.25 / T, 0.0]])
    assert ok == pytest.approx(np.abs(np.linalg.eigvals(Phi)).max())
    assert hpg.sampled_radius([np.eye(1)], np.array([0.25 / T ** 2]), np.array([5.0 / T]), T) > 1


def test_refusals(arm3):
    with pytest.raises(DesignError, match="sampled at 100 Hz is unstable"):
        hpg.design(arm3, rate_hz=100.0, bandwidth=200.0, samples=10)
    with pytest.raises(DesignError, match="HJI matrix Q positive definite"):
        hpg.design(arm3, rate_hz=100.0, bandwidth=1.0, samples=10)  # eps kp > rho^2/2 and P_V > 0 clash
    for bad in ({"gamma": -1.0}, {"bandwidth": float("nan")}, {"damping": "1"}, {"samples": 0}, {"kp": 3.0}):
        with pytest.raises(OptionError):
            hpg.design(arm3, rate_hz=100.0, **bad)


def test_default_weights_fit_a_light_robot():
    """Defaults on a robot with a light wrist (the TriFinger finger of example-robot-data) at 100 Hz: the derived
    gamma, rho and bandwidth keep the damping floor within the lightest joint's budget (m_j from Pinocchio's crba
    on a grid of the joint box, computed here), leave each velocity pole at the board's filter corner
    (verify.board.table's divisor) and give an HJI matrix Q (the docstring's entries, written here) positive at eps_w;
    the design then passes its own checks. arm3 with the seed's options keeps gamma = 3.2, rho = 0.1."""
    import itertools

    from plants.model import configuration_box
    from plants.reference import PinocchioDynamics
    from synth.solvers.model_bounds import model_bounds
    from tests.foreign_robots import erd_urdf
    from verify.board.table import DEFAULT_CUTOFF_DIVISOR

    assert hpg.ESTIMATOR_CUTOFF_DIVISOR == DEFAULT_CUTOFF_DIVISOR
    finger = plants.load_urdf(erd_urdf("finger_edu_description/robots/finger_edu.urdf"))
    rate = 100.0
    d = hpg.design(finger, rate_hz=rate)
    w_est = 2 * np.pi * rate / DEFAULT_CUTOFF_DIVISOR
    assert d.bandwidth == pytest.approx(min(80.0, w_est / (2 * d.damping)), rel=1e-12)
    dyn = PinocchioDynamics(finger)
    lo, hi = configuration_box(finger)
    grid = [np.linspace(lo[i], hi[i], hpg.SAMPLED_GRID) for i in range(finger.nq)]
    m_j = 1.0 / np.max([np.diag(np.linalg.inv(dyn.M(np.array(q)))) for q in itertools.product(*grid)], axis=0)
    kappa_cap = 0.5 * m_j.min() * w_est
    assert d.kappa == pytest.approx(1 / (2 * d.gamma ** 2) + d.rho ** 2 / 2, rel=1e-12)
    assert d.kappa <= kappa_cap * (1 + 1e-9)
    assert d.gamma > 3.2 and d.rho < 0.1  # the seed's level does not fit this robot: both moved
    mb = model_bounds(finger)
    kp, kv_pd = d.bandwidth ** 2 * m_j, 2 * d.damping * d.bandwidth * m_j
    eps = 0.5 * kv_pd.min() / (mb.m_max + mb.k_C1)
    kv = kv_pd + d.kappa
    g2 = d.gamma ** 2
    Q = np.array([[eps * kp.min() - eps ** 2 / (2 * g2) - d.rho ** 2 / 2, -eps * (kv.max() + 1 / g2) / 2],
                  [-eps * (kv.max() + 1 / g2) / 2, kv.min() - eps * (mb.m_max + mb.k_C1) - d.kappa]])
    assert np.linalg.eigvalsh(Q)[0] > 0
    assert d.rho_sampled < 1.0 and d.q_min_eig > 0
    seed = hpg.design(plants.load("arm3"), rate_hz=100.0, gamma=3.2, bandwidth=80.0, damping=0.5)
    assert seed.gamma == 3.2 and seed.rho == 0.1 and seed.bandwidth == 80.0
