"""verify.checks.metrics against closed forms."""

import numpy as np
import pytest

from verify.loops.closed_loop import STATUS_SATURATED, Trajectory
from verify.checks.metrics import (joint_limit_figures, limit_violations, mse_over_time, rise_time, settling_time,
                                   step_response, tracking_metrics, trajectory_agreement)


def _traj(err, u, period=0.01, status=None):
    n = len(err)
    err = np.asarray(err, float).reshape(n, -1)
    return Trajectory(t=np.arange(n) * period, x=np.zeros((n + 1, 2)), y=np.zeros((n, 2)), r=np.zeros((n, 1)),
                      u=np.asarray(u, float).reshape(n, -1), status=np.zeros(n, int) if status is None else status,
                      desired=err, output=np.zeros_like(err), disturbance=np.zeros((n, 1)), period=period)


def test_tracking_metrics_closed_form():
    # e = 1 on the first half, 0 on the second; u = 2 always; one saturated sample
    n, T = 100, 0.01
    e = np.r_[np.ones(50), np.zeros(50)]
    st = np.zeros(n, int)
    st[3] = STATUS_SATURATED
    m = tracking_metrics(_traj(e, 2.0 * np.ones(n), T, st), ["q (rad)"])
    assert m["rms_error"] == [pytest.approx(np.sqrt(0.5))]
    assert m["max_abs_error"] == [1.0] and m["final_abs_error"] == [0.0]
    assert m["int_e2_dt"] == [pytest.approx(50 * T)]
    assert m["control_energy_total"] == pytest.approx(4.0 * n * T)  # exact for the zero-order hold
    assert m["saturated_samples"] == 1 and m["samples"] == n and m["outputs"] == ["q (rad)"]


def test_mse_over_time_and_agreement():
    e = np.array([1.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(mse_over_time(_traj(e, np.zeros(4))), [1.0, 0.5, 2 / 3, 0.5])
    a, b = _traj(e, np.zeros(4)), _traj(e, np.r_[0.0, 0.0, 0.3, 0.0])
    ag = trajectory_agreement(a, b)
    assert ag["max_u_diff"] == pytest.approx(0.3) and ag["max_output_diff"] == 0.0


def test_rise_and_settling_of_an_exponential():
    # e(t) = exp(-t/tau): 10 % at tau ln 10; within 0.05 after tau ln 20
    tau, dt = 0.5, 1e-4
    t = np.arange(0, 5, dt)
    e = np.exp(-t / tau)
    assert rise_time(t, e, 0.1) == pytest.approx(tau * np.log(10), abs=2 * dt)
    assert settling_time(t, e, 0.05) == pytest.approx(tau * np.log(20), abs=2 * dt)
    assert np.isnan(rise_time(t, np.ones_like(t), 0.1))
    assert np.isnan(settling_time(t, np.r_[np.zeros(len(t) - 1), 1.0], 0.05))


#: the peak of a step response sampled every 1 ms (20001 points over 20 s) is found to ~1e-6
#: relative (the peak is flat: error ~ (w dt)^2 / 8); 1e-4 with room
STEP_SAMPLING_REL = 1e-4


def test_step_response_of_a_second_order_system():
    # unit step of w^2/(s^2 + 2 zeta w s + w^2): overshoot exp(-pi zeta / sqrt(1 - zeta^2))
    from scipy import signal

    zeta, w = 0.3, 2.0
    t = np.linspace(0, 20, 20001)
    _, y = signal.step(([w * w], [1, 2 * zeta * w, w * w]), T=t)
    und, ovs = step_response(0.1 * y, 0.1)
    assert und == 0.0
    assert ovs == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2)), rel=STEP_SAMPLING_REL)
    und, ovs = step_response(np.r_[-0.02, 0.05, 0.1], 0.1)
    assert (und, ovs) == (pytest.approx(20.0), 0.0)
    assert step_response(-np.r_[0.0, 0.12, 0.1], -0.1)[1] == pytest.approx(20.0)  # a negative step
    with pytest.raises(ValueError):
        step_response([0.0], 0.0)


def test_limit_violations_name_column_time_and_worst_value():
    t = np.arange(5) * 0.1
    v = np.array([[0, 0], [0, 2.5], [0, 3.0], [-1.5, 0], [0, 0]], float)
    out = limit_violations(t, v, [-1.0, -2.0], [1.0, 2.0])
    assert [o["index"] for o in out] == [0, 1]
    assert out[0] == {"index": 0, "first_time_s": pytest.approx(0.3), "worst_value": -1.5,
                      "worst_time_s": pytest.approx(0.3), "samples": 1, "limit": [-1.0, 1.0]}
    assert out[1]["first_time_s"] == pytest.approx(0.1) and out[1]["worst_value"] == 3.0 and out[1]["samples"] == 2
    assert out[1]["worst_time_s"] == pytest.approx(0.2)
    assert limit_violations(t, 0 * v, -1.0, 1.0) == []


class _TwoJointArm:
    """The limits of a 2-joint robot (what joint_limit_figures reads of a plant)."""

    nq = 2
    joint_names = ("a", "b")
    q_min = np.array([-1.0, -2.0])
    q_max = np.array([1.0, 2.0])
    v_max = np.array([3.0, 3.0])
    tau_max = np.array([5.0, 10.0])


def test_joint_limit_figures_name_joint_time_and_worst_value_of_each_limit():
    """Position (every state incl. the last), velocity (|v|) and torque (|u|) violations by hand."""
    T, N = 0.1, 5
    x = np.zeros((N + 1, 4))
    x[2, 1] = -2.5          # joint b below -2 at t = 0.2 s
    x[5, 0] = 1.2           # joint a above 1 at the state after the run, t = 0.5 s
    x[3, 3] = -3.5          # joint b speed above 3 at t = 0.3 s
    u = np.zeros((N, 2))
    u[1, 0] = 5.0           # joint a at its torque limit (not outside)
    u[4, 1] = -12.0         # joint b above its torque limit at t = 0.4 s
    status = np.array([0, STATUS_SATURATED, 0, 0, 0])
    traj = Trajectory(t=np.arange(N) * T, x=x, y=x[:-1], r=np.zeros((N, 6)), u=u, status=status,
                      desired=np.zeros((N, 2)), output=x[:-1, :2], disturbance=np.zeros((N, 2)), period=T)
    f = joint_limit_figures(traj, _TwoJointArm())
    assert not f["inside"]
    pos = f["position"]
    assert pos["samples"] == N + 1 and pos["samples_outside"] == 2
    assert [(w["joint"], w["worst_value"]) for w in pos["violations"]] == [("a", 1.2), ("b", -2.5)]
    assert pos["violations"][0]["first_time_s"] == pytest.approx(0.5)
    assert pos["violations"][1]["worst_time_s"] == pytest.approx(0.2)
    assert pos["closest"]["joint"] == "b" and pos["closest"]["margin"] == pytest.approx(-0.5)
    vel = f["velocity"]
    assert [(w["joint"], w["worst_value"], w["limit"]) for w in vel["violations"]] == [("b", -3.5, [-3.0, 3.0])]
    tq = f["torque"]
    assert tq["samples"] == N and [(w["joint"], w["worst_value"]) for w in tq["violations"]] == [("b", -12.0)]
    assert tq["violations"][0]["first_time_s"] == pytest.approx(0.4)
    assert tq["at_limit"] == [{"joint": "a", "samples": 1, "first_time_s": pytest.approx(0.1)},
                              {"joint": "b", "samples": 1, "first_time_s": pytest.approx(0.4)}]
    assert tq["saturated_samples"] == 1
    # everything inside: no violation, the closest approach is the smallest distance to a bound
    quiet = Trajectory(t=traj.t, x=0.5 * np.ones((N + 1, 4)), y=traj.y, r=traj.r, u=np.ones((N, 2)),
                       status=np.zeros(N, int), desired=traj.desired, output=traj.output,
                       disturbance=traj.disturbance, period=T)
    g = joint_limit_figures(quiet, _TwoJointArm())
    assert g["inside"] and g["position"]["closest"] == {"joint": "a", "time_s": 0.0, "value": 0.5,
                                                        "margin": pytest.approx(0.5)}
    assert g["torque"]["room"] == pytest.approx([4.0, 9.0])
