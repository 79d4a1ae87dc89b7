"""No internal error reaches a user: a diverging loop and a numpy exception in a build are said as such.

The designs use the fixture family tests/outside_families/toy_pd.py: a PD
law whose position feedback can be made positive (the loop runs away), and
whose numpy twin can be made to call a Cholesky factorization that numpy
refuses once the error leaves a window.
"""

from pathlib import Path

import numpy as np
import pytest

from verify.driver import pipeline
from verify.loops.divergence import DIVERGED_FACTOR, LoopDiverged

FAMILY = Path(__file__).resolve().parent / "outside_families" / "toy_pd.py"

DESIGN = f'''title = "a fixture"
[plant]
robot = "arm2"
[reference]
kind = "sinusoids"
offset = [0.3, 0.6]
amplitude = 0.0
frequency = 0.5
duration = 1.0
[law]
family = "{FAMILY}"
rate_hz = 1000.0
[law.options]
{{options}}
[scenario]
kind = "joint_tracking"
initial_offset = [{{offset}}, 0.0]
[codegen]
prefix = "fixture"
target = false
'''


def _design(tmp_path, options: str, offset: float) -> Path:
    path = tmp_path / "fixture.toml"
    path.write_text(DESIGN.format(options=options, offset=offset))
    return path


def test_a_diverging_loop_is_reported_as_divergence(tmp_path):
    path = _design(tmp_path, "kp = 2000.0\npush = true\nu_limit = 1e9", 0.01)
    with pytest.raises(pipeline.BuildFailed) as info:
        pipeline.build(path, tmp_path / "build", duration=0.5, with_plots=False, check_golden=False)
    exc = info.value
    msg = str(exc)
    assert str(path) in msg and "stage 'closed loop: the numpy step'" in msg and "diverged" in msg
    cause = exc.cause
    assert isinstance(cause, LoopDiverged)
    # positive feedback kp on the shoulder's inertia runs away within a fraction of a second (the loop's
    # time constant is sqrt(M11 / kp) ~ 10 ms); the time, the state entry and the last state are named
    assert 0.0 < cause.t < 0.5 and f"t = {cause.t:.4f} s" in msg
    assert cause.signal in ("q_shoulder", "q_elbow", "v_shoulder", "v_elbow") and cause.signal in msg
    assert np.all(np.isfinite(cause.last_state)) and "last finite state" in msg
    # the last state before the end is already far past anything the arm can do (10 rad/s limit)
    assert np.abs(cause.last_state[2:]).max() > 10.0
    # nothing installed: the refusal's record is all its folder holds (verify.driver.refused)
    assert [f.name for f in (tmp_path / "build" / "fixture").iterdir()] == ["refused.md"]


def test_a_runaway_that_stays_finite_is_divergence_too():
    """A state that grows past every physical bound without overflowing: the crossing time in closed form."""
    import types

    import plants
    from verify.loops.divergence import check_run

    plant = plants.load("arm2")
    period, slope = 1e-3, 5000.0                      # the elbow's speed grows 5000 rad/s every second
    t = np.arange(400) * period
    x = np.zeros((t.size, 4))
    x[:, 3] = slope * t
    traj = types.SimpleNamespace(x=x, period=period)
    with pytest.raises(LoopDiverged) as info:
        check_run(traj, plant, "numpy step")
    # first sample with slope t > 100 x 10 rad/s (the URDF's elbow limit): t > 0.2 s
    t_cross = DIVERGED_FACTOR * plant.v_max[1] / slope
    assert info.value.t == pytest.approx(period * (np.floor(t_cross / period + 1e-9) + 1))
    assert info.value.signal == "v_elbow" and "numpy step run" in str(info.value)
    check_run(types.SimpleNamespace(x=x[:150], period=period), plant, "numpy step")   # 0.149 s: inside


def test_a_numpy_exception_names_the_design_the_stage_and_the_cause(tmp_path):
    path = _design(tmp_path, "window = 0.05", 0.1)   # starts outside the window: numpy's Cholesky refuses
    with pytest.raises(pipeline.BuildFailed) as info:
        pipeline.build(path, tmp_path / "build", duration=0.2, with_plots=False, check_golden=False)
    msg = str(info.value)
    assert str(path) in msg and "stage 'closed loop: the numpy step'" in msg
    assert "LinAlgError" in msg and "not positive definite" in msg and "t = 0.0000 s" in msg


def test_a_runaway_internal_state_fails_the_build_and_installs_nothing(tmp_path):
    """Through the pipeline: the fixture's internal state squares itself from 10 (10^(2^k)); the wrappers keep
    the last finite state (STATUS_FAULT), and the per-step comparison's own z path says the law's internal state
    diverged, at t = 8 T, naming the entry; the build exits with BuildFailed and installs nothing."""
    path = _design(tmp_path, "square_z = true", 0.0)
    with pytest.raises(pipeline.BuildFailed) as info:
        pipeline.build(path, tmp_path / "build", duration=0.2, with_plots=False, check_golden=False)
    msg = str(info.value)
    assert "stage 'per-step comparison (C step vs numpy step)'" in msg and "internal state diverged" in msg
    assert isinstance(info.value.cause, LoopDiverged) and info.value.cause.t == pytest.approx(0.008)
    assert "= inf first" in msg and "LinAlgError" not in msg
    # nothing installed: the refusal's record is all its folder holds (verify.driver.refused)
    assert [f.name for f in (tmp_path / "build" / "fixture").iterdir()] == ["refused.md"]


def _runaway_law():
    """A one-state law whose internal state squares itself each sample: z(k) = 10^(2^k), inf from z(9)."""
    import types

    def numpy_step(x, r, z):
        return np.zeros(1), z * z
    return types.SimpleNamespace(u_min=np.array([-1.0]), u_max=np.array([1.0]), nu=1, nz=1, z0=np.array([10.0]),
                                 numpy_step=numpy_step, z_names=("k_gain",))


def test_a_runaway_internal_state_is_the_laws_divergence():
    """The per-step comparison runs the numpy twin's own z path: when it leaves float range, the build says the
    law's internal state diverged, when and which entry (10^(2^k) passes 1.8e308 at k = 9: the sample at
    t = 8 T, fed z = 1e256, returns inf), and no numpy warning or LinAlgError reaches the user."""
    import types
    import warnings

    from verify.checks.per_step import per_step_comparison

    law, period = _runaway_law(), 1e-3
    traj = types.SimpleNamespace(t=np.arange(20) * period, y=np.zeros((20, 2)), r=np.zeros((20, 1)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow warning would fail here
        with pytest.raises(LoopDiverged) as info:
            per_step_comparison(law, traj, lambda y, r, z: (np.zeros(1), z))
    msg = str(info.value)
    assert info.value.t == pytest.approx(8 * period) and info.value.signal == "k_gain"
    assert "internal state diverged" in msg and "k_gain = inf first" in msg and "t = 0.0080 s" in msg
    assert info.value.last_state[0] == pytest.approx(10.0 ** 256)


def test_a_non_finite_internal_state_in_a_run_is_divergence():
    """check_run also reads the run's z: a controller state that is not finite is the law's divergence."""
    import types

    import plants
    from verify.loops.divergence import check_run

    plant = plants.load("arm2")
    z = np.ones((30, 2))
    z[17, 1] = np.nan
    traj = types.SimpleNamespace(x=np.zeros((30, 4)), z=z, period=1e-3)
    with pytest.raises(LoopDiverged) as info:
        check_run(traj, plant, "generated C", ("kq_shoulder", "kq_elbow"))
    assert info.value.signal == "kq_elbow" and info.value.t == pytest.approx(0.017)
    assert "generated C run" in str(info.value) and "kq_elbow = nan first" in str(info.value)
    check_run(types.SimpleNamespace(x=np.zeros((30, 4)), z=np.ones((30, 2)), period=1e-3), plant, "generated C")
