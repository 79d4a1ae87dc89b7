"""A closed loop that diverges, said as divergence: the time, the joint, the last finite state.

Both loops (:func:`verify.loops.closed_loop.simulate`'s Python loop and the
compiled one of :mod:`verify.loops.compiled_loop`) raise :class:`LoopDiverged`
when the plant state becomes non-finite, with one message; the pipeline
also asks :func:`check_run` of every run of a robot before it compares
the runs, because a loop can run away without overflowing (the torques
saturate, the state grows large but finite) and the comparison's numpy
step would then fail on numbers no robot reaches (a numpy overflow or a
LinAlgError instead of the cause).
"""

from __future__ import annotations

import numpy as np

#: a robot state this many times past its URDF velocity limit, or this many half-ranges from the
#: middle of a bounded joint's range, is no tracking error but a run-away loop (ours: 100x is far past
#: any run the experiments' own limit checks report; they fail a run long before)
DIVERGED_FACTOR = 100.0


class LoopDiverged(FloatingPointError):
    """The closed loop diverged.

    Attributes
    ----------
    t : float
        Time (s) of the first state that is not finite (or past the run-away bound).
    signal : str
        The state entry that went first (``q_<joint>`` / ``v_<joint>``, or a state name).
    last_state : numpy.ndarray
        The last state before it (finite).
    """

    def __init__(self, message: str, *, t: float, signal: str, last_state):
        super().__init__(message)
        self.t = float(t)
        self.signal = signal
        self.last_state = np.asarray(last_state, dtype=float)


def state_names(sim, nx: int) -> list[str]:
    """Names of the simulator's state entries: ``q_<joint>``, ``v_<joint>`` for a robot, else its own or x[i]."""
    plant = getattr(sim, "plant", None)
    joints = getattr(plant, "joint_names", None)
    if joints is not None and 2 * len(joints) == nx:
        return [f"q_{j}" for j in joints] + [f"v_{j}" for j in joints]
    names = list(getattr(plant, "state_names", ()) or ())
    return names if len(names) == nx else [f"x[{i}]" for i in range(nx)]


def _state_text(names, x) -> str:
    return ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, np.asarray(x, dtype=float)))


def non_finite(t: float, x_last, x_new, names, why: str = "") -> LoopDiverged:
    """The LoopDiverged of a state that became non-finite at time t (``x_last`` the finite state before)."""
    x_new = np.asarray(x_new, dtype=float)
    bad = np.flatnonzero(~np.isfinite(x_new))
    i = int(bad[0]) if bad.size else 0
    return LoopDiverged(
        f"the closed loop diverged: plant state became non-finite at t = {t:.4f} s ({names[i]} = {x_new[i]:g} "
        f"first); last finite state: {_state_text(names, x_last)}; the closed loop is unstable or the integrator "
        "step too large" + (f" ({why})" if why else ""), t=t, signal=names[i], last_state=x_last)


def law_state_diverged(t: float, z_last, z_new, names, *, label: str, cause: str = "") -> LoopDiverged:
    """The LoopDiverged of a law whose internal state z became non-finite (or whose step failed on it) at t.

    Parameters
    ----------
    t : float
        Time (s) of the sample.
    z_last : array_like
        The last finite internal state.
    z_new : array_like or None
        The state the step returned (None: the step raised, ``cause`` says what).
    names : sequence of str
        The law's ``z_names`` (``z[i]`` when it has none).
    label : str
        Which run or check (e.g. ``"per-step comparison, numpy step"``).
    cause : str
        The step's own error, quoted.
    """
    z_last = np.asarray(z_last, dtype=float).reshape(-1)
    names = list(names) if len(names) == z_last.size else [f"z[{i}]" for i in range(z_last.size)]
    if z_new is not None:
        z_new = np.asarray(z_new, dtype=float).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(z_new))
        i = int(bad[0]) if bad.size else int(np.argmax(np.abs(z_last)))
        first = f"{names[i]} = {z_new[i]:g} first"
    else:
        i = int(np.argmax(np.abs(z_last))) if z_last.size else 0
        first = f"the step failed: {cause}" if cause else "the step failed"
    largest = f"; the largest entry before: {names[i]} = {z_last[i]:.6g}" if z_last.size else ""
    return LoopDiverged(
        f"the law's internal state diverged ({label}) at t = {t:.4f} s ({first}){largest}; the law does not hold "
        "this robot here (its adaptive or integral state runs away: lower the gains or the rate's demands, or check "
        "the design's limits)", t=t, signal=names[i] if z_last.size else "z", last_state=z_last)


def check_run(traj, plant, label: str, z_names=()) -> None:
    """Raise :class:`LoopDiverged` if a robot run left every physical bound (:data:`DIVERGED_FACTOR`).

    Parameters
    ----------
    traj : verify.loops.closed_loop.Trajectory
    plant : object
        A :class:`plants.RigidBodyPlant` (other plants have no physical bound: nothing is checked).
    label : str
        Which run (``"numpy step"``, ``"generated C"``), for the message.
    z_names : sequence of str
        The law's internal state names: a non-finite z is the law's divergence.
    """
    Z = getattr(traj, "z", None)
    if Z is not None and np.size(Z):
        Z = np.asarray(Z, dtype=float)
        rows = np.flatnonzero(~np.all(np.isfinite(Z), axis=1))
        if rows.size:  # the law's own state ran away (an adaptive gain past float range)
            k = int(rows[0])
            raise law_state_diverged(k * traj.period, Z[k - 1] if k > 0 else Z[0], Z[k], z_names,
                                     label=f"{label} run")
    if not hasattr(plant, "v_max") or traj.x.shape[1] != 2 * plant.nq:
        return
    n = plant.nq
    X = np.asarray(traj.x, dtype=float)
    lo, hi = np.asarray(plant.q_min, float), np.asarray(plant.q_max, float)
    bounded = np.isfinite(lo) & np.isfinite(hi)  # a continuous joint has no position bound
    lo, hi = np.where(bounded, lo, 0.0), np.where(bounded, hi, 0.0)
    mid = 0.5 * (lo + hi)
    half = np.where(bounded, 0.5 * (hi - lo), np.inf)
    limit = np.concatenate([DIVERGED_FACTOR * half, DIVERGED_FACTOR * np.asarray(plant.v_max, float)])
    dev = np.abs(X - np.concatenate([mid, np.zeros(n)]))
    with np.errstate(invalid="ignore"):
        past = ~(dev <= limit)  # NaN counts as past
    rows = np.flatnonzero(past.any(axis=1))
    if rows.size == 0:
        return
    k = int(rows[0])
    names = state_names(type("S", (), {"plant": plant})(), X.shape[1])
    i = int(np.flatnonzero(past[k])[0])
    t = k * traj.period
    last = X[k - 1] if k > 0 else X[0]
    what = "limit" if i >= n else "half-range from the middle of its range"
    raise LoopDiverged(
        f"the closed loop diverged ({label} run): at t = {t:.4f} s {names[i]} = {X[k, i]:.6g}, more than "
        f"{DIVERGED_FACTOR:g} times its {what} ({limit[i] / DIVERGED_FACTOR:.4g}); last state before: "
        f"{_state_text(names, last)}; the law does not hold this robot here (lower the gains or the rate's "
        "demands, or check the design's limits)", t=t, signal=names[i], last_state=last)


__all__ = ["DIVERGED_FACTOR", "LoopDiverged", "check_run", "law_state_diverged", "non_finite", "state_names"]
