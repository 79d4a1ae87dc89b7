"""Margins of the loop as it runs (verify.checks.loop_margins), each figure against something independent.

- the plant's linearization against finite differences of its articulated-body
  forward dynamics, the law's against finite differences of its numpy step
  (the Pinocchio path);
- the latency's discretization against a numerical integration of the plant
  with the torque switched inside the period;
- the estimators against a transcription of board.c.j2's recursion;
- SISO margins against python-control (``stability_margins``,
  ``disk_margins``), against the disk read off a dense Nyquist sweep, and
  against the definition (a factor on the disk's boundary, stable below the
  margin, unstable above it);
- the multi-loop μ bound against μ's definition (the largest spectral radius
  over diagonal phase rotations), and the multi-loop disk margin against
  independent factors in both joints;
- the delay margin against the whole number of periods of extra delay, built
  with python-control, at which a closed-loop pole leaves the unit disk;
- the quantization's RMS effect against a seeded simulation;
- a real design (arm2_pdff) against its own design-time sampled check.
"""

import json
import math

import control
import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from verify.checks import loop_margins as lm

T = 0.01  # s, 100 Hz: the slow loops of seed 000
MASS = 1.0


def double_integrator(kp, kd, *, mass=MASS, latency=0.0, estimator=lm.VelocityEstimator(), period=T):
    """A 1-joint robot m q'' = tau under u = -kp q - kd v̂ (the PD law's Jacobians)."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0 / mass]])
    Jx = np.array([[-kp, -kd]])
    return lm.loop_model(A, B, Jx, np.zeros((1, 0)), np.zeros((0, 2)), np.zeros((0, 0)), period=period,
                         latency_s=latency, estimator=estimator)


def python_control_loop(kp, kd, *, mass=MASS, period=T):
    """L = K P (negative feedback) of the same loop, built by python-control's own ZOH discretization."""
    P = control.c2d(control.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / mass]], np.eye(2), 0), period, "zoh")
    return control.ss([], [], [], np.array([[kp, kd]])) * P


def closed_form_L(kp, kd, w, *, mass=MASS, latency, cutoff_hz=None, period=T):
    """L(e^{jωT}) of the double integrator with a fractional latency and a filtered difference, by hand.

    Over a period the input is u(k-1) on [0, f) and u(k) on [f, T): with
    Γ(t) = [t²/2, t]/m and Φ(t) = [[1, t], [0, 1]], x+ = Φ(T) x + Γ(T - f) u(k) +
    Φ(T - f) Γ(f) u(k-1); the filtered difference is b (1 - z^-1) / (1 - a z^-1).
    """
    f = latency
    g_now = np.array([(period - f) ** 2 / 2, period - f]) / mass
    g_prev = np.array([f ** 2 / 2 + (period - f) * f, f]) / mass
    z = np.exp(1j * np.asarray(w) * period)
    # (zI - Φ)^-1 for Φ = [[1, T], [0, 1]]: [[1/(z-1), T/(z-1)^2], [0, 1/(z-1)]]
    gin0 = g_now[0] + g_prev[0] / z
    gin1 = g_now[1] + g_prev[1] / z
    q = gin0 / (z - 1) + period * gin1 / (z - 1) ** 2
    v = gin1 / (z - 1)
    if cutoff_hz is not None:
        a = math.exp(-2 * math.pi * cutoff_hz * period)
        v = (1 - a) / period * (1 - 1 / z) / (1 - a / z) * q
    return kp * q + kd * v


def test_plant_linearization_matches_forward_dynamics():
    import plants

    plant = plants.load("arm3")
    rng = np.random.default_rng(3)
    q, v = plant.random_state(rng, v_scale=0.3)
    a = rng.normal(size=plant.nq)
    A, B = lm.plant_linearization(plant, q, v, a)
    tau0 = np.array(plant.inverse_dynamics(q, v, a), float).reshape(-1)

    def f(x, tau):  # the articulated-body algorithm, not the M, C, g the module differentiates
        return np.array(plant.forward_dynamics(x[:3], x[3:], tau), float).reshape(-1)

    x0, h = np.concatenate([q, v]), 1e-6
    np.testing.assert_allclose(f(x0, tau0), a, rtol=1e-9, atol=1e-9)
    Ax = np.column_stack([(f(x0 + h * e, tau0) - f(x0 - h * e, tau0)) / (2 * h) for e in np.eye(6)])
    Bx = np.column_stack([(f(x0, tau0 + h * e) - f(x0, tau0 - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(A[3:], Ax, rtol=1e-6, atol=1e-6 * np.abs(Ax).max())
    np.testing.assert_allclose(A[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]))
    np.testing.assert_allclose(B[3:], Bx, rtol=1e-6, atol=1e-6 * np.abs(Bx).max())


@pytest.mark.parametrize("latency_frac", [0.0, 0.37, 1.0, 1.6])
def test_sampled_plant_matches_integration(latency_frac):
    """x(k+1) from the discretization against RK45 with the torque switched at t_k + latency."""
    A = np.array([[0.0, 1.0], [-4.0, -0.7]])
    B = np.array([[0.0], [2.0]])
    lat = latency_frac * T
    Phi, G_now, G_prev, m, f = lm.sampled_plant(A, B, T, lat)
    rng = np.random.default_rng(7)
    x0 = rng.normal(size=2)
    u = rng.normal(size=4)  # u[j] = u(k - j): the commands of this and earlier samples
    held_now, held_prev = u[m], u[m + 1]

    def rhs(t, x):
        return A @ x + B[:, 0] * (held_prev if t < f else held_now)

    x1 = x0
    for span in ((0.0, f), (f, T)):
        if span[1] > span[0]:
            x1 = solve_ivp(rhs, span, x1, rtol=1e-12, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(Phi @ x0 + G_now[:, 0] * held_now + G_prev[:, 0] * held_prev, x1, rtol=1e-9,
                               atol=1e-12)


@pytest.mark.parametrize("estimator", [lm.VelocityEstimator("filtered_difference", cutoff_hz=5.0),
                                       lm.VelocityEstimator("alpha_beta", alpha=0.5, beta=0.1)])
def test_estimator_matches_the_board_recursion(estimator):
    """The state-space estimator against step 2 of codegen/templates/board.c.j2, transcribed."""
    rng = np.random.default_rng(11)
    q = np.cumsum(rng.normal(scale=0.01, size=200))
    # the firmware: at rest at the first sample, then its recursion
    v_fw, v, q_hat = np.zeros(q.size), 0.0, q[0]
    for k in range(1, q.size):
        if estimator.kind == "filtered_difference":
            a = math.exp(-2 * math.pi * estimator.cutoff_hz * T)
            v = a * v + (1 - a) / T * (q[k] - q[k - 1])
        else:
            q_p = q_hat + T * v
            e = q[k] - q_p
            q_hat = q_p + estimator.alpha * e
            v = v + estimator.beta / T * e
        v_fw[k] = v
    A, B, C, D = estimator.matrices(T)
    s = np.array([0.0, q[0]]) if estimator.kind == "filtered_difference" else np.array([q[0], 0.0])
    v_ss = np.zeros(q.size)
    for k in range(1, q.size):
        v_ss[k] = (C @ s + D[:, 0] * q[k])[0]
        s = A @ s + B[:, 0] * q[k]
    np.testing.assert_allclose(v_ss, v_fw, rtol=1e-12, atol=1e-12 * np.abs(v_fw).max())


def test_siso_margins_match_python_control():
    """Double integrator, PD, ZOH at 100 Hz, no latency, exact velocity: python-control's margins."""
    kp, kd = 100.0, 15.0
    m = lm.margins_of_loop(double_integrator(kp, kd))["per_joint"]["u0"]
    L = python_control_loop(kp, kd)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(L)
    assert m["phase_margin_deg"] == pytest.approx(pm, rel=1e-8)
    assert m["crossover_hz"][0] == pytest.approx(wgc / (2 * math.pi), rel=1e-8)
    assert m["delay_margin_s"] == pytest.approx(math.radians(pm) / wgc, rel=1e-8)
    # the gain increase: this loop crosses -180° at the Nyquist frequency (z = -1), the end of the
    # range, which stability_margins does not search (it lists only the double integrator's -180°
    # at ω -> 0, a gain decrease to zero); L(-1) evaluated by python-control
    L_nyq = complex(np.asarray(L(np.exp(1j * math.pi))).reshape(()))
    assert L_nyq.real < 0 and abs(L_nyq.imag) < 1e-12
    assert m["gain_margin_upper_db"] == pytest.approx(-20 * math.log10(abs(L_nyq)), rel=1e-9)
    # python-control on a dense grid of its own, plus the frequency this module found the peak at
    w = np.sort(np.append(np.logspace(-3, math.log10(math.pi / T), 20001), 2 * math.pi * m["disk_margin_frequency_hz"]))
    dm, dgm, dpm = control.disk_margins(L, w)
    assert m["disk_margin_alpha"] == pytest.approx(dm, rel=1e-6)
    assert m["disk_gain_margin_upper_db"] == pytest.approx(dgm, rel=1e-6)
    assert m["disk_gain_margin_lower_db"] == pytest.approx(-dgm, rel=1e-6)
    assert m["disk_phase_margin_deg"] == pytest.approx(dpm, rel=1e-6)


def _disk(alpha, n):
    """n points of the balanced disk's boundary: f = (1 + α δ/2) / (1 - α δ/2), |δ| = 1."""
    d = np.exp(1j * np.linspace(0, 2 * np.pi, n, endpoint=False))
    return (1 + alpha * d / 2) / (1 - alpha * d / 2)


def test_siso_disk_margin_against_nyquist_sweep_and_its_definition():
    """Filtered difference and a third of a period of latency: the disk off the Nyquist plot, and by brute force."""
    kp, kd, lat, fc = 60.0, 9.0, T / 3, 10.0
    est = lm.VelocityEstimator("filtered_difference", cutoff_hz=fc)
    loop = double_integrator(kp, kd, latency=lat, estimator=est)
    m = lm.margins_of_loop(loop)["per_joint"]["u0"]
    w = np.logspace(-3, math.log10(math.pi / T), 400001)
    L = closed_form_L(kp, kd, w, latency=lat, cutoff_hz=fc)
    # (L = S^-1 - I loses the digits of S ~ 1/|L| where |L| ~ 1e7, at the lowest frequencies)
    np.testing.assert_allclose(loop.loop_transfer(w[::5000])[:, 0, 0], L[::5000], rtol=1e-6)
    # the balanced disk in the Nyquist plane: the largest α with -1 outside α-disk of every L(jω),
    # α(ω) = 2 |1 + L| / |1 - L| (Seiler et al. 2020, the SISO case)
    alpha = np.min(2 * np.abs(1 + L) / np.abs(1 - L))
    assert m["disk_margin_alpha"] == pytest.approx(alpha, rel=1e-6)
    # the definition: a factor f on the disk's boundary at the actuator, w = f u
    for scale, expect_stable in ((0.99, True), (1.01, False)):
        radii = [np.max(np.abs(np.linalg.eigvals(loop.A + f * loop.B @ loop.C)))
                 for f in _disk(scale * m["disk_margin_alpha"], 3600)]
        assert (max(radii) < 1) == expect_stable


def two_joint_loop(latency=0.0, estimator=lm.VelocityEstimator()):
    """Two coupled joints: a fixed inertia with off-diagonal coupling, a PD per joint (ours)."""
    M = np.array([[1.0, 0.45], [0.45, 0.6]])
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
    B = np.vstack([np.zeros((2, 2)), Minv])
    Jx = -np.hstack([np.diag([120.0, 40.0]), np.diag([16.0, 5.0])])
    return lm.loop_model(A, B, Jx, np.zeros((2, 0)), np.zeros((0, 4)), np.zeros((0, 0)), period=T,
                         latency_s=latency, estimator=estimator)


def test_mu_upper_bound_against_its_definition():
    """μ = max over diagonal unitary U of ρ(U M) for independent complex scalars; the bound is tight for n <= 3."""
    rng = np.random.default_rng(5)
    for _ in range(3):
        M = rng.normal(size=(3, 3)) + 1j * rng.normal(size=(3, 3))
        ub, lb, _ = lm.mu_upper_bound(M)
        a, b = np.meshgrid(*2 * [np.linspace(0, 2 * np.pi, 241)])
        U = np.exp(1j * np.stack([np.zeros(a.size), a.ravel(), b.ravel()], axis=1))
        rho = np.abs(np.linalg.eigvals(U[:, :, None] * M[None])).max()
        assert lb <= rho + 1e-12
        assert rho <= ub * (1 + 1e-9)
        assert ub == pytest.approx(rho, rel=2e-3)  # the phase grid's 1.5° step: ~1e-3 below the peak


def test_multiloop_disk_margin_against_independent_factors():
    """Two joints: every pair of disk factors below the multi-loop margin is stable; one above it is not."""
    loop = two_joint_loop(latency=T / 2)
    res = lm.margins_of_loop(loop, ["a", "b"])
    alpha = res["multiloop"]["disk_margin_alpha"]
    assert alpha <= min(r["disk_margin_alpha"] for r in res["per_joint"].values()) * (1 + 1e-9)
    assert res["multiloop"]["disk_margin_alpha_upper"] == pytest.approx(alpha, rel=1e-3)  # exact for 2 joints

    def worst(scale, n):
        f1, f2 = (g.ravel() for g in np.meshgrid(*2 * [_disk(scale * alpha, n)]))
        F = np.zeros((f1.size, 2, 2), complex)
        F[:, 0, 0], F[:, 1, 1] = f1, f2
        return np.abs(np.linalg.eigvals(loop.A[None] + loop.B[None] @ F @ loop.C[None])).max()

    assert worst(0.98, 90) < 1
    assert worst(1.03, 180) > 1


def test_latency_shrinks_the_margins():
    """A well-sampled PD loop (kd T / m small): every margin falls as the latency grows over [0, T]."""
    kp, kd = 25.0, 7.0
    taus = np.linspace(0, T, 6)
    res = [lm.margins_of_loop(double_integrator(kp, kd, latency=t))["per_joint"]["u0"] for t in taus]
    for key in ("disk_margin_alpha", "disk_phase_margin_deg", "phase_margin_deg", "delay_margin_s"):
        vals = [r[key] for r in res]
        assert all(b < a for a, b in zip(vals, vals[1:])), (key, vals)
    # a whole period of latency is z^-1 on the loop: the same crossover, T less of delay margin
    assert res[-1]["delay_margin_s"] == pytest.approx(res[0]["delay_margin_s"] - T, rel=1e-9)


def _first_unstable_delay(L, n_inputs, m_max=200):
    """Whole periods m of extra delay at which feedback(L z^-m, I) first has a pole outside the unit disk."""
    for m in range(m_max):
        delay = control.ss(np.eye(m * n_inputs, k=-n_inputs) if m else np.zeros((0, 0)),
                           np.vstack([np.eye(n_inputs), np.zeros(((m - 1) * n_inputs, n_inputs))]) if m
                           else np.zeros((0, n_inputs)),
                           np.hstack([np.zeros((n_inputs, (m - 1) * n_inputs)), np.eye(n_inputs)]) if m
                           else np.zeros((n_inputs, 0)),
                           np.zeros((n_inputs, n_inputs)) if m else np.eye(n_inputs), T)
        cl = control.feedback(L * delay, np.eye(n_inputs))
        if np.max(np.abs(cl.poles())) >= 1:
            return m
    raise AssertionError("no delay up to m_max destabilizes")


def test_delay_margin_against_whole_period_delays():
    """(m - 1) T < delay margin <= m T, m the first whole number of periods that destabilizes (python-control)."""
    kp, kd = 25.0, 7.0
    siso = double_integrator(kp, kd, latency=0.3 * T, estimator=lm.VelocityEstimator("filtered_difference",
                                                                                     cutoff_hz=8.0))
    dm = lm.margins_of_loop(siso)["per_joint"]["u0"]["delay_margin_s"]
    m = _first_unstable_delay(control.ss(siso.A, siso.B, -siso.C, 0, T), 1)
    assert m >= 3  # a figure of several periods, so the bracket says something
    assert (m - 1) * T < dm <= m * T
    # two joints, the same extra delay in both (the multi-loop delay margin)
    two = two_joint_loop(latency=0.2 * T)
    dm2 = lm.margins_of_loop(two, ["a", "b"])["multiloop"]["delay_margin_s"]
    m2 = _first_unstable_delay(control.ss(two.A, two.B, -two.C, 0, T), 2)
    assert (m2 - 1) * T < dm2 <= m2 * T


def test_low_cutoff_estimator_reduces_the_phase_margin():
    """The exact velocity, then filtered differences of lower and lower cut-off: the phase margins fall."""
    kp, kd = 25.0, 7.0
    ests = [lm.VelocityEstimator()] + [lm.VelocityEstimator("filtered_difference", cutoff_hz=c)
                                       for c in (20.0, 10.0, 5.0)]
    res = [lm.margins_of_loop(double_integrator(kp, kd, latency=T, estimator=e))["per_joint"]["u0"] for e in ests]
    for key in ("disk_phase_margin_deg", "phase_margin_deg", "delay_margin_s"):
        vals = [r[key] for r in res]
        assert all(b < a for a, b in zip(vals, vals[1:])), (key, vals)


def test_quantization_rms_against_simulation():
    """The Lyapunov RMS of u for white angle noise against a seeded run of the same closed loop."""
    loop = double_integrator(25.0, 7.0, latency=T, estimator=lm.VelocityEstimator("filtered_difference",
                                                                                   cutoff_hz=5.0))
    step = 2 * math.pi / 4096  # rad per count, a 12-bit pot over one turn
    rms = loop.noise_rms_u([step / math.sqrt(12)])[0]
    rng = np.random.default_rng(2024)
    n = rng.uniform(-step / 2, step / 2, size=200_000)  # the rounding error of a busy signal
    Acl, Bn = loop.closed_loop, loop.B @ loop.D_noise + loop.B_noise
    _, us, _ = signal.dlsim((Acl, Bn, loop.C, loop.D_noise, T), n[:, None])
    us = us[:, 0]
    assert np.sqrt(np.mean(us[1000:] ** 2)) == pytest.approx(rms, rel=0.02)


def _margins(per, multi=None, *, latency=0.01, stable=True):
    def rec(alpha, delay):
        return {**lm.disk_from_alpha(alpha), "delay_margin_s": delay, "t_s": 0.0}
    return {"latency_s": latency, "stable": stable, "spectral_radius": 0.9,
            "points": [{"t_s": 0.0, "stable": stable}],
            "per_joint": {k: rec(*v) for k, v in per.items()}, "multiloop": rec(*(multi or min(per.values())))}


def test_disk_from_alpha_closed_forms():
    """±6 dB is α = 0.6646 (MATLAB gm2dm's example); the phase from the disk's real-axis ends (python-control's
    form, cos PM = (1 + g_min g_max) / (g_min + g_max)); α >= 2: no gain limit."""
    d = lm.disk_from_alpha(0.6646)
    assert d["disk_gain_margin_upper_db"] == pytest.approx(6.0, abs=1e-3)
    g_min, g_max = 10 ** (d["disk_gain_margin_lower_db"] / 20), 10 ** (d["disk_gain_margin_upper_db"] / 20)
    pm = math.degrees(math.acos((1 + g_min * g_max) / (g_min + g_max)))
    assert d["disk_phase_margin_deg"] == pytest.approx(pm, rel=1e-12)
    assert math.isinf(lm.disk_from_alpha(2.5)["disk_gain_margin_upper_db"])


def test_gate_names_the_worst_joint_and_figure():
    ok, msg = lm.gate(_margins({"hip": (1.0, 0.05), "knee": (0.9, 0.04)}))
    assert ok and "worst joint knee" in msg
    ok, msg = lm.gate(_margins({"hip": (1.0, 0.05), "knee": (0.5, 0.04)}))
    assert not ok and "joint knee: disk gain margin" in msg and "worst joint knee" in msg
    ok, msg = lm.gate(_margins({"hip": (1.0, 0.015), "knee": (0.9, 0.04)}))
    assert not ok and "joint hip: delay margin 15 ms <= 20 ms" in msg
    ok, msg = lm.gate(_margins({"hip": (1.0, 0.05)}, multi=(0.5, 0.05)))
    assert not ok and "all joints at once" in msg
    assert lm.gate(_margins({"hip": (1.0, 0.05)}, multi=(0.5, 0.05)), multiloop=False)[0]
    ok, msg = lm.gate(_margins({"hip": (0.0, 0.0)}, stable=False))
    assert not ok and "unstable" in msg


@pytest.fixture(scope="module")
def arm2():
    from verify.driver import pipeline

    st = pipeline.prepare("designs/arm2_pdff.toml", duration=0.5)
    spec, why = pipeline.board_of(st)
    assert why is None
    return st, spec


def test_law_linearization_matches_numpy_step(arm2):
    """The CasADi Jacobians of the step against finite differences of the law's numpy step (Pinocchio)."""
    st, _ = arm2
    law = st.law
    r = np.asarray(st.scenario.reference(0.2), float)
    x = r[:4] + np.array([0.01, -0.02, 0.1, 0.05])
    Jx, _, _, _, u0 = lm.law_linearization(law, x, r, law.z0)
    np.testing.assert_allclose(u0, law.numpy_step(x, r, law.z0)[0], rtol=1e-9)
    h = 1e-6
    fd = np.column_stack([(law.numpy_step(x + h * e, r, law.z0)[0] - law.numpy_step(x - h * e, r, law.z0)[0])
                          / (2 * h) for e in np.eye(4)])
    np.testing.assert_allclose(Jx, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


def test_real_design_arm2(arm2):
    """arm2_pdff: the ideal-state loop against the design's own sampled check; the board's loops, JSON-able."""
    st, spec = arm2
    d = st.design.summary()
    ideal = lm.loop_margins(st.plant, st.law, st.scenario.reference, latency_s=0.0,
                            estimator=lm.VelocityEstimator(), times=[d["rho_sampled_time"]])
    # the design's check is Phi of the error loop with the Taylor ZOH of M(q_d)^-1 (an approximation of this:
    # its hold is exact to O((w T)^2), w the loop's fastest pole: Kv/m ~ 330 1/s on the board-tuned elbow,
    # (w T)^2 / 2 = 0.05 of a pole's step; measured 1.2e-3 in the radius, 2e-4 with the untuned elbow)
    assert ideal["stable"] and ideal["spectral_radius"] == pytest.approx(d["rho_sampled"], abs=2e-3)
    full = lm.design_margins(st, spec)
    short = lm.design_margins(st, spec, latency_s=0.02 * st.law.period)
    for m in (full, short):
        json.dumps(m, allow_nan=False)
        assert set(m["per_joint"]) == set(st.plant.joint_names)
    assert full["latency_s"] == st.law.period
    assert full["spectral_radius"] > short["spectral_radius"]
    # a period of latency (the next tick): stable with the board-tuned elbow, but short of the gate
    ok, msg = lm.gate(full)
    assert not ok and "elbow" in msg and "< ±6 dB" in msg
    assert lm.gate(short)[0]


def test_the_default_grid_finds_a_dip_between_its_points():
    """Seed 000's Block Control arm on the exact state dips at the ramp's peak velocity (t = 0.5 s of 10 s): the
    gate's default grid and refinement report the worst that a brute-force 10 ms grid over the ramp finds (to
    0.1 dB: the refinement's last step is 1/160 of the run, 62.5 ms), where five even points report the rest's."""
    from pathlib import Path

    from verify.driver import stages

    st = stages.prepare(Path(__file__).resolve().parent.parent / "designs" / "arm3_hinf_block.toml")
    spec, _ = stages.board_of(st)
    exact = lm.VelocityEstimator("exact")
    ml = lambda m: float(m["multiloop"]["disk_gain_margin_upper_db"])  # noqa: E731
    brute = lm.design_margins(st, spec, latency_s=0.0, estimator=exact, times=np.arange(0.0, 1.0, 0.01))
    default = lm.design_margins(st, spec, latency_s=0.0, estimator=exact)
    five = lm.design_margins(st, spec, latency_s=0.0, estimator=exact, times=np.linspace(0.0, 10.0, 5))
    assert ml(brute) < ml(five) - 1.0  # the dip is real and five points miss it
    assert abs(ml(default) - ml(brute)) < 0.1 and abs(default["multiloop"]["t_s"] - brute["multiloop"]["t_s"]) < 0.07
    assert len(default["points_t_s"]) == lm.DEFAULT_POINTS + 2 * lm.REFINE_ROUNDS
