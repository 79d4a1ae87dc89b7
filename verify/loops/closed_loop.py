"""Closed-loop runs: any controller against the scenario's plant simulator, sampled as a :class:`Trajectory`.

:func:`simulate` runs a controller of :mod:`verify.loops.controllers` (or
``codegen.host.HostController``, ``codegen.pil.PilController``) against
the continuous-time plant, held at the controller's rate; a generated-C
controller against a robot plant runs in the compiled loop
(:mod:`verify.loops.compiled_loop`), everything else in the Python loop
here. Both give the same run. The wrapper's status flags are re-exported
from codegen, their one definition.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import progress

#: samples between two updates of a progress bar
PROGRESS_EVERY = 1000

# the wrapper's status flags, one definition (the generated C's)
from codegen.host import (STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_NULL_ARG, STATUS_OK,  # noqa: F401
                          STATUS_OUTSIDE_CERTIFICATE, STATUS_SATURATED, STATUS_Z_INVALID)
from codegen.board import STATUS_DRIVERS_OFF, STATUS_SENSOR_FAULT  # noqa: F401

from . import divergence


class StepRaised(ArithmeticError):
    """A controller's step raised a numpy or linear-algebra error inside the loop (the message says when)."""


@dataclass
class Trajectory:
    """A closed-loop run sampled at the controller rate.

    Attributes
    ----------
    t : (N,) sample times; x : (N+1, nx) plant states (x[k] at t[k], last
    one after the run); y : (N, nx_law) what the controller saw;
    r : (N, nr) its reference input; u : (N, nu) its output;
    status : (N,) status flags; desired, output : (N, ny) the tracked
    signal and the plant's output at each sample; disturbance : (N, nd);
    z : (N+1, nz) the controller's internal state (z[k] before sample k,
    the last one after the run), or None for a controller without one.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u: np.ndarray
    status: np.ndarray
    desired: np.ndarray
    output: np.ndarray
    disturbance: np.ndarray
    period: float
    z: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """Tracking error desired - output at each sample."""
        return self.desired - self.output


def simulate(scenario, controller, *, n_steps: int | None = None, loop: str = "auto") -> Trajectory:
    """Run ``controller`` against the scenario's plant simulator.

    Parameters
    ----------
    scenario : verify.scenarios.Scenario
    controller : object with ``reset()`` and ``step(x, r) -> (u, status)``
        (and optionally a ``z`` property, recorded each sample).
    n_steps : int, optional
        Number of samples (default: the scenario's duration).
    loop : {"auto", "python", "compiled"}
        ``"compiled"`` runs plant and generated-C step in one C loop
        (:mod:`verify.loops.compiled_loop`; a host C controller against a robot
        plant only), ``"python"`` the loop below, ``"auto"`` the compiled
        one wherever it applies. Both give the same run.
    """
    from . import compiled_loop

    if loop not in ("auto", "python", "compiled"):
        raise ValueError(f"loop must be 'auto', 'python' or 'compiled', got {loop!r}")
    switch_at = getattr(controller, "switch_at", None)
    if switch_at is not None:  # a board that writes its duty inside the period: the plant sees it there
        scenario = replace(scenario, simulator=scenario.simulator.with_switch_at(switch_at))
    sim = scenario.simulator
    N = scenario.n_steps() if n_steps is None else int(n_steps)
    if loop == "compiled" and not compiled_loop.applies(scenario, controller):
        raise ValueError(f"the compiled loop runs a generated-C HostController or a FirmwareController (no "
                         f"glitches) against a RobotSimulator, not {type(controller).__name__} against "
                         f"{type(sim).__name__}")
    if loop != "python" and compiled_loop.applies(scenario, controller):
        run = compiled_loop.run(scenario, controller, N)
    else:
        run = _python_loop(scenario, controller, N)
    return _trajectory(scenario, N, run)


def _trajectory(scenario, N: int, run: dict) -> Trajectory:
    """The :class:`Trajectory` of a run's arrays: the tracked signal, output and disturbance from the scenario."""
    sim = scenario.simulator
    t = np.arange(N) * sim.period
    x = run["x"]
    return Trajectory(
        t=t, x=x, y=run["y"], r=run["r"], u=run["u"], status=run["status"],
        desired=scenario.desireds(t),
        output=scenario.outputs(x[:N]),
        disturbance=sim.disturbance_samples(t), period=sim.period, z=run["z"])


# a step whose numbers overflow returns non-finite values, which the wrapper semantics turn into
# STATUS_FAULT (as the generated C does); numpy's warnings about them would only be noise
@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def _python_loop(scenario, controller, N: int) -> dict:
    sim = scenario.simulator
    controller.reset()
    x = np.asarray(scenario.x0, dtype=float).copy()
    has_z = hasattr(controller, "z")
    xs, ys, us, st = [x], [], [], []
    zs = [np.array(controller.z, dtype=float)] if has_z else None
    R = scenario.references(np.arange(N) * sim.period)
    split = getattr(sim, "switch_at", None) is not None
    shown = progress.bar(N, f"{type(controller).__name__} loop")
    state_names = divergence.state_names(sim, x.size)
    names = divergence.state_names(sim, len(sim.measure(x)))
    for k in range(N):
        if k % PROGRESS_EVERY == 0:
            shown.update(min(PROGRESS_EVERY, N - k))
        t = k * sim.period
        y = sim.measure(x)
        r = R[k]
        try:
            u, status = controller.step(y, r)
        except (np.linalg.LinAlgError, ArithmeticError) as exc:  # the step's own numerics: say when and where
            raise StepRaised(f"{type(controller).__name__} raised {type(exc).__name__} at t = {t:.4f} s ({exc}); "
                             f"the state it read: {divergence._state_text(names, y)}") from exc
        ys.append(y)
        # a split period's input is [u_before, u_after]: the run records the torque after the switch
        us.append(np.asarray(u, dtype=float)[len(u) // 2:] if split else np.asarray(u, dtype=float))
        st.append(status)
        if has_z:
            zs.append(np.array(controller.z, dtype=float))
        x = sim.step(x, u, t)
        if not np.isfinite(x).all():
            raise divergence.non_finite(t + sim.period, xs[-1], x, state_names)
        xs.append(x)
    shown.close()
    n_y = len(sim.measure(np.asarray(scenario.x0, dtype=float)))
    return {"x": np.array(xs), "y": np.array(ys).reshape(N, n_y), "r": R,
            "u": np.array(us).reshape(N, -1), "status": np.array(st, dtype=int),
            "z": np.array(zs) if has_z else None}

