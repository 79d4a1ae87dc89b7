"""Every limit message names the quantity, its peak and when, and the option that fixes it (issue 23 item 5).

The peaks are computed here from closed forms (the minimum-jerk segment's
peak speed 15/8 d/T at mid-segment; a sinusoid's 2 pi f A at t = 0) or
placed by hand in a synthetic run, not read back from the code under test.
"""

import re

import numpy as np
import pytest

import plants
from synth.references.joint_space import sinusoids, waypoints
from verify.loops.closed_loop import Trajectory
from verify.scenarios.joint_tracking import limit_checks

RATE = 1000.0


@pytest.fixture(scope="module")
def arm3():
    return plants.load("arm3")


def test_waypoint_position_names_the_peak_and_the_positions(arm3):
    # rest to rest from 0 to 3.4 rad in 1 s: q_d peaks at the waypoint itself, 3.4 rad at t = 1 s
    with pytest.raises(ValueError) as exc:
        waypoints(arm3, rate_hz=RATE, positions=[[0, 0, 0], [0, 3.4, 0]], times=[0, 1])
    msg = str(exc.value)
    assert "joint 'shoulder' position leaves its range [-3.3, 3.3] of arm3: peak 3.4 at t = 1 s" in msg, msg
    assert "first over at t = 0.845 s" in msg, msg  # where the quintic crosses 3.3: s(t) = 3.3 / 3.4
    assert "`positions`" in msg and "`times`" not in msg, msg


def test_waypoint_velocity_names_the_peak_and_longer_times(arm3):
    # 3 rad in 0.5 s: the minimum-jerk peak speed 15/8 * 3 / 0.5 = 11.25 rad/s, at mid-segment t = 0.25 s
    with pytest.raises(ValueError) as exc:
        waypoints(arm3, rate_hz=RATE, positions=[[0, 0, 0], [3, 0, 0]], times=[0, 0.5])
    msg = str(exc.value)
    peak = 15 / 8 * 3 / 0.5
    m = re.search(r"joint 'yaw' velocity exceeds its limit (\S+) of arm3: peak (\S+) at t = (\S+) s", msg)
    assert m, msg
    assert float(m.group(1)) == pytest.approx(arm3.v_max[0], rel=1e-6)
    assert float(m.group(2)) == pytest.approx(peak, rel=1e-6) and float(m.group(3)) == pytest.approx(0.25)
    assert "give longer `times`" in msg and "range" not in msg.split(";")[-1], msg  # the fix is about time


def test_sinusoid_velocity_names_the_peak_and_the_frequency(arm3):
    with pytest.raises(ValueError) as exc:
        sinusoids(arm3, rate_hz=RATE, amplitude=1.0, frequency=2.0, duration=1.0)
    msg = str(exc.value)
    m = re.search(r"velocity exceeds its limit \S+ of arm3: peak (\S+) at t = 0 s", msg)
    assert m and float(m.group(1)) == pytest.approx(2 * np.pi * 2.0 * 1.0, rel=1e-5), msg
    assert "`frequency`" in msg, msg


def _run(arm3, q=None, v=None, u=None, n=100, period=0.01):
    nq = arm3.nq
    x = np.zeros((n + 1, 2 * nq))
    uu = np.zeros((n, nq))
    for arr, (k, j, val) in ((x, q or (0, 0, 0.0)), (x, (v[0], nq + v[1], v[2]) if v else (0, 0, 0.0)),
                             (uu, u or (0, 0, 0.0))):
        arr[k, j] = val
    t = np.arange(n) * period
    return Trajectory(t=t, x=x, y=x[:n], r=np.zeros((n, 3 * nq)), u=uu, status=np.zeros(n, int),
                      desired=np.zeros((n, nq)), output=x[:n, :nq], disturbance=np.zeros((n, nq)), period=period)


@pytest.mark.parametrize("kind, name, option", [("position", "joint_range", "initial_offset"),
                                                ("velocity", "velocity_limit", "[reference]"),
                                                ("torque", "torque_limit", "[law.options]")])
def test_run_limit_check_names_the_peak_its_time_and_the_fix(arm3, kind, name, option):
    j, k = 1, 37  # the shoulder, at sample 37: t = 0.37 s
    limit = {"position": arm3.q_max[j], "velocity": arm3.v_max[j], "torque": arm3.tau_max[j]}[kind]
    peak = 1.5 * limit
    run = _run(arm3, **{{"position": "q", "velocity": "v", "torque": "u"}[kind]: (k, j, peak)})
    checks = {c.name: c for c in limit_checks({"generated_c": run}, arm3)}
    c = checks[f"{name} (generated_c)"]
    assert not c.passed and c.status == "fail"
    assert f"joint 'shoulder' {kind} peaks at {peak:.6g} at t = 0.37 s" in c.figures, c.figures
    assert option in c.figures and "joint_range = \"report\"" in c.figures, c.figures
    others = [c for n, c in checks.items() if not n.startswith(name)]
    assert all(c.passed for c in others), [c.figures for c in others if not c.passed]
