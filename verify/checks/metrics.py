"""Figures of merit of a closed-loop run."""

from __future__ import annotations

import numpy as np

from ..loops.closed_loop import STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_SATURATED, Trajectory


def tracking_metrics(traj: Trajectory, output_names=()) -> dict:
    """RMS / max tracking error per output, MSE, control energy, status counts.

    Control energy is ``int |u_i|^2 dt`` with u held over each period (the
    integral is exact for the zero-order hold).
    """
    e = traj.error
    T = traj.period
    names = list(output_names) or [f"y{i}" for i in range(e.shape[1])]
    energy = (traj.u ** 2).sum(axis=0) * T
    return {
        "outputs": names,
        "rms_error": np.sqrt((e ** 2).mean(axis=0)).tolist(),
        "max_abs_error": np.abs(e).max(axis=0).tolist(),
        "final_abs_error": np.abs(e[-1]).tolist(),
        "mse": float((e ** 2).mean()),
        "int_e2_dt": ((e ** 2).sum(axis=0) * T).tolist(),
        "control_energy": energy.tolist(),
        "control_energy_total": float(energy.sum()),
        "max_abs_u": np.abs(traj.u).max(axis=0).tolist(),
        "samples": int(len(traj.t)),
        "saturated_samples": int(np.count_nonzero(traj.status & STATUS_SATURATED)),
        "nonfinite_samples": int(np.count_nonzero(traj.status & STATUS_NONFINITE_INPUT)),
        "fault_samples": int(np.count_nonzero(traj.status & STATUS_FAULT)),
    }


def trajectory_agreement(a: Trajectory, b: Trajectory) -> dict:
    """How far two runs of the same scenario drift apart (outputs and inputs)."""
    dy = np.abs(a.output - b.output).max(axis=0)
    du = np.abs(a.u - b.u).max(axis=0)
    return {"max_abs_output_diff": dy.tolist(), "max_abs_u_diff": du.tolist(),
            "max_output_diff": float(dy.max()), "max_u_diff": float(du.max())}


def running_mse(err) -> np.ndarray:
    """Running mean (over samples and columns) of the squared error up to each sample."""
    err = np.asarray(err, float).reshape(len(err), -1)
    e2 = (err ** 2).mean(axis=1)
    return np.cumsum(e2) / np.arange(1, len(e2) + 1)


def mse_over_time(traj: Trajectory) -> np.ndarray:
    """Running mean squared error of a run up to each sample (seed 000, Fig. 9 style)."""
    return running_mse(traj.error)


#: an error column that starts at (round-off) zero has risen at once: |e| of
#: an exactly-tracked joint stays at the ~1e-16 level, which this slack admits
RISE_ZERO_SLACK = 1e-12


def rise_time(t, err, fraction: float = 0.1) -> float:
    """First time at which every column of |err| has come below ``fraction`` of its initial value.

    Returns nan if that never happens within the run (an infinitely slow
    rise, for comparisons).
    """
    err = np.abs(np.asarray(err, float).reshape(len(t), -1))
    reached = np.all(err <= fraction * err[0] + RISE_ZERO_SLACK, axis=1)
    return float(np.asarray(t)[np.argmax(reached)]) if np.any(reached) else float("nan")


def settling_time(t, err, band: float) -> float:
    """First time after which every |err| stays within ``band`` (t[0] if always, nan if never)."""
    err = np.abs(np.asarray(err, float).reshape(len(t), -1))
    bad = np.any(err > band, axis=1)
    if not np.any(bad):
        return float(t[0])
    last = int(np.nonzero(bad)[0][-1])
    return float(t[last + 1]) if last + 1 < len(t) else float("nan")


def step_response(y, step: float) -> tuple[float, float]:
    """Undershoot and overshoot of a step response, in percent of the step height.

    Undershoot is the largest excursion opposite to the step, ``-min(y)``
    for a positive step; overshoot is ``max(y) - step``; both clipped at 0
    and divided by ``|step|``. (Our definitions: seed 001 Table I uses the
    words without defining them.)
    """
    if not (np.isfinite(step) and step != 0):
        raise ValueError(f"step must be a non-zero finite height, got {step!r}")
    y = np.asarray(y, float) * np.sign(step)
    h = abs(step)
    return max(0.0, -float(np.min(y))) / h * 100.0, max(0.0, float(np.max(y)) - h) / h * 100.0


def limit_violations(t, values, lo, hi) -> list[dict]:
    """Where ``values`` (N, n) leave ``[lo, hi]``: per offending column, the first time and the worst value.

    Returns a list of ``{"index", "first_time_s", "worst_value", "worst_time_s", "samples", "limit"}``,
    empty when everything is inside. The worst value is the one farthest outside its bound.
    """
    t = np.asarray(t, float)
    v = np.asarray(values, float).reshape(len(t), -1)
    lo = np.broadcast_to(np.asarray(lo, float), v.shape[1:])
    hi = np.broadcast_to(np.asarray(hi, float), v.shape[1:])
    out = []
    for j in range(v.shape[1]):
        excess = np.maximum(v[:, j] - hi[j], lo[j] - v[:, j])  # > 0 outside
        bad = excess > 0
        if not np.any(bad):
            continue
        k, w = int(np.argmax(bad)), int(np.argmax(excess))
        out.append({"index": j, "first_time_s": float(t[k]), "worst_value": float(v[w, j]),
                    "worst_time_s": float(t[w]), "samples": int(bad.sum()), "limit": [float(lo[j]), float(hi[j])]})
    return out


#: |u| within this fraction of tau_max counts as "at the torque limit": the
#: clipped output of the float32 C law is tau_max rounded to float32
#: (relative error <= 6e-8), so this slack admits it; ours
TORQUE_AT_LIMIT_REL = 1e-6

#: the limits :func:`joint_limit_figures` checks, in report order
JOINT_LIMIT_KINDS = ("position", "velocity", "torque")


def _limit_kind_figures(t, values, lo, hi, joint_names) -> dict:
    """Violations (with joint names) and the closest approach of one kind of limit over a run."""
    v = np.asarray(values, float).reshape(len(t), -1)
    lo = np.broadcast_to(np.asarray(lo, float), v.shape[1:])
    hi = np.broadcast_to(np.asarray(hi, float), v.shape[1:])
    margin = np.minimum(hi - v, v - lo)  # < 0 outside
    k, j = np.unravel_index(int(np.argmin(margin)), margin.shape)
    violations = [{"joint": joint_names[o["index"]], **{key: val for key, val in o.items() if key != "index"}}
                  for o in limit_violations(t, v, lo, hi)]
    return {"samples": int(v.shape[0]), "samples_outside": int(np.count_nonzero((margin < 0).any(axis=1))),
            "violations": violations,
            "closest": {"joint": joint_names[j], "time_s": float(np.asarray(t)[k]), "value": float(v[k, j]),
                        "margin": float(margin[k, j])},
            "room": margin.min(axis=0).tolist()}


def joint_limit_figures(traj: Trajectory, plant) -> dict:
    """Joint range, velocity and torque limits of a robot over a whole run, each violation with time and joint.

    Parameters
    ----------
    traj : verify.loops.closed_loop.Trajectory
        A run of a robot law (plant state ``x = [q, v]``; every state,
        including the one after the last sample, is checked).
    plant : plants.RigidBodyPlant
        Gives ``q_min, q_max`` (position), ``v_max`` (|v|) and ``tau_max`` (|u|).

    Returns
    -------
    dict
        ``position``, ``velocity``, ``torque``: each ``{"samples",
        "samples_outside", "violations" (per joint: "joint", "first_time_s",
        "worst_value", "worst_time_s", "samples", "limit"), "closest"
        ("joint", "time_s", "value", "margin": the smallest distance to a
        bound, < 0 outside), "room" (per joint, the smallest distance)}``;
        ``torque`` also has ``at_limit`` (per joint: samples with |u| at
        tau_max, and the first time) and ``saturated_samples`` (samples the
        controller flagged SATURATED, whatever its own limit); ``inside``
        (no violation of any kind).
    """
    n = plant.nq
    names = tuple(plant.joint_names)
    t_state = np.arange(len(traj.x)) * traj.period
    q, v = traj.x[:, :n], traj.x[:, n:2 * n]
    tau = np.asarray(plant.tau_max, float)
    out = {"position": _limit_kind_figures(t_state, q, plant.q_min, plant.q_max, names),
           "velocity": _limit_kind_figures(t_state, v, -np.asarray(plant.v_max, float), plant.v_max, names),
           "torque": _limit_kind_figures(traj.t, traj.u, -tau, tau, names)}
    at = np.abs(traj.u) >= tau * (1.0 - TORQUE_AT_LIMIT_REL)
    out["torque"]["at_limit"] = [{"joint": names[j], "samples": int(at[:, j].sum()),
                                  "first_time_s": float(traj.t[int(np.argmax(at[:, j]))])}
                                 for j in range(n) if at[:, j].any()]
    out["torque"]["saturated_samples"] = int(np.count_nonzero(traj.status & STATUS_SATURATED))
    out["inside"] = not any(out[k]["violations"] for k in JOINT_LIMIT_KINDS)
    return out
