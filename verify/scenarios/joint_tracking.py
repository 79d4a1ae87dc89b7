"""Joint-space tracking for any fixed-base robot and any robot law (kind ``"joint_tracking"``).

The experiment of a design file that is not a paper's: the robot (any
URDF loaded as a :class:`plants.RigidBodyPlant`) follows the design file's
``[reference]`` r(t) (kinds ``waypoints``, ``sinusoids``, ``csv`` work for
any number of joints) under a law of the robot-law convention
``x = [q, v]``, ``r = [q_d, v_d, a_d]``, ``u = tau`` (pd_feedforward,
hinf_block, hinf_continuous, blf, pid).

Wiring: the plant is integrated by RK4 substeps with the law's output held
over each period (:class:`verify.loops.plant_sim.RobotSimulator`), a
disturbance torque is added at the joints, the robot starts at
``q_d(0) + initial_offset`` with ``v_d(0)``. Checks (a failed one fails the
build): every state of both runs inside the joint position range and the
velocity limits of the URDF and every input inside its torque limits
(:func:`limit_checks`, shared by every robot experiment; reported only when
the design file says ``joint_range = "report"`` with its reason); the
tracking error after ``settle_time`` below ``error_bound`` when the design
file sets one.
"""

from __future__ import annotations

from functools import partial

import casadi as ca
import numpy as np

from plants import RigidBodyPlant

from synth.options import REQUIRED, Option, OptionError, Schema
from synth.references.joint_space import per_joint

from ..checks.metrics import JOINT_LIMIT_KINDS, joint_limit_figures
from ..loops.plant_sim import RobotSimulator
from .base import Check, Scenario

#: the two options every robot experiment's schema carries: whether the joint
#: limits gate the build, and the design file's reason when they do not
LIMIT_OPTIONS = (
    Option("joint_range", "check", "-", "joint range, velocity and torque limits over the whole run: 'check' "
           "(a violation fails the build) or 'report' (a reproduced paper behaviour; needs joint_range_reason)",
           kind="str", choices=("check", "report")),
    Option("joint_range_reason", None, "-", "with joint_range = 'report': why the design may leave its limits "
           "(a sentence citing the paper's behaviour it reproduces)", kind="any"),
)

#: options of the ``[scenario]`` table (all defaults ours)
OPTIONS = Schema(
    "experiment 'joint_tracking'",
    Option("duration", None, "s", "simulated time (default: the reference's duration)", low=0.0, low_open=True),
    Option("substeps", 10, "-", "RK4 steps per controller period (ours: 10, 0.1 ms at 1 kHz)", kind="int",
           low=1, high=1000),
    Option("compiled", False, "-", "compile the plant integrator to C with gcc (worth it for long runs)",
           kind="bool"),
    Option("initial_offset", 0.0, "rad or m", "start position minus q_d(0), per joint (one number: every joint)",
           kind="vector"),
    Option("disturbance", {"kind": "none"}, "-", "joint disturbance torque: a table with kind = none, constant, "
           "steps or sinusoids and its options (see DISTURBANCES)", kind="table"),
    Option("settle_time", 0.0, "s", "the tracking-error bound applies from this time on", low=0.0),
    Option("error_bound", None, "rad or m", "bound on |q_d - q| per joint after settle_time (a failing "
           "check); not set: no bound", kind="vector", low=0.0, low_open=True),
    *LIMIT_OPTIONS,
)

#: disturbance kind -> the options of its table
DISTURBANCES = {
    "none": Schema("disturbance kind 'none'"),
    "constant": Schema(
        "disturbance kind 'constant'",
        Option("torque", REQUIRED, "N m or N", "torque per joint (one number: every joint)", kind="vector")),
    "steps": Schema(
        "disturbance kind 'steps'",
        Option("start", REQUIRED, "s", "start of each window", kind="vector", low=0.0),
        Option("stop", REQUIRED, "s", "end of each window (after its start)", kind="vector", low=0.0),
        Option("torque", REQUIRED, "N m or N", "torque of each window: a list of one number per window (every "
               "joint), or a list of rows of one number per joint", kind="matrix")),
    "sinusoids": Schema(
        "disturbance kind 'sinusoids'",
        Option("amplitude", REQUIRED, "N m or N", "amplitude per joint (one number: every joint)", kind="vector"),
        Option("frequency", REQUIRED, "Hz", "frequency per joint (one number: every joint)", kind="vector",
               low=0.0),
        Option("phase", 0.0, "rad", "phase per joint (one number: every joint)", kind="vector")),
}


# ----------------------------------------------------------------------------
# parts

def _per_joint(name: str, value, plant) -> np.ndarray:
    return per_joint(name, value, plant, where="experiment 'joint_tracking'")


def check_robot_law(plant, law) -> None:
    """Refuse a plant that is not a rigid-body robot or a law outside the robot-law convention."""
    if not isinstance(plant, RigidBodyPlant):
        raise ValueError(f"experiment 'joint_tracking' is for fixed-base URDF robots (plants.RigidBodyPlant), "
                         f"got {type(plant).__name__}; give [plant] robot = ... or urdf = ...")
    n = plant.nq
    if (law.nx, law.nr, law.nu) != (2 * n, 3 * n, n):
        raise ValueError(f"experiment 'joint_tracking': law {law.name!r} has nx = {law.nx}, nr = {law.nr}, "
                         f"nu = {law.nu}; a robot law for {plant.name} has x = [q, v] ({2 * n}), "
                         f"r = [q_d, v_d, a_d] ({3 * n}) and u = tau ({n})")


def disturbance_torque(table: dict, plant):
    """The disturbance ``d(t)`` of a ``disturbance`` table, written with CasADi operations.

    Returns ``(d, description)``; ``d`` is None for kind ``"none"``. ``d``
    accepts a CasADi SX or DM time (the simulator evaluates it at the RK4
    stage times).
    """
    table = dict(table)
    kind = table.pop("kind", None)
    if kind not in DISTURBANCES:
        raise OptionError(f"experiment 'joint_tracking': disturbance kind {kind!r}; allowed: "
                          f"{', '.join(DISTURBANCES)} (e.g. disturbance = {{ kind = \"constant\", torque = 1.0 }})",
                          "disturbance")
    opt = DISTURBANCES[kind].validate(table)
    if kind == "none":
        return None, "no disturbance torque"
    if kind == "constant":
        tau = ca.DM(_per_joint("disturbance torque", opt["torque"], plant))
        return (lambda t: tau), f"constant disturbance torque {np.array(tau).ravel().round(4).tolist()}"
    if kind == "sinusoids":
        amp = ca.DM(_per_joint("disturbance amplitude", opt["amplitude"], plant))
        w = ca.DM(2 * np.pi * _per_joint("disturbance frequency", opt["frequency"], plant))
        phi = ca.DM(_per_joint("disturbance phase", opt["phase"], plant))
        return (lambda t: amp * ca.sin(w * t + phi)), (
            f"sinusoidal disturbance torque, amplitude {np.array(amp).ravel().round(4).tolist()}, frequency "
            f"{(np.array(w).ravel() / (2 * np.pi)).round(4).tolist()} Hz")
    start, stop = opt["start"].reshape(-1), opt["stop"].reshape(-1)
    torque = opt["torque"]
    rows = torque.reshape(-1, 1) if torque.ndim < 2 else torque
    if not (start.size == stop.size == rows.shape[0]):
        raise ValueError(f"experiment 'joint_tracking': disturbance steps: {start.size} starts, {stop.size} stops "
                         f"and {rows.shape[0]} torque rows; give one of each per window")
    if np.any(stop <= start):
        k = int(np.argmax(stop <= start))
        raise ValueError(f"experiment 'joint_tracking': disturbance window {k} stops at {stop[k]:g} s, not after "
                         f"its start {start[k]:g} s")
    windows = [(float(a), float(b), ca.DM(_per_joint(f"disturbance torque of window {k}", row, plant)))
               for k, (a, b, row) in enumerate(zip(start, stop, rows))]

    def steps(t):
        return sum(((t >= a) * (t < b)) * tau for a, b, tau in windows)

    return steps, "disturbance torque steps " + "; ".join(
        f"[{a:g}, {b:g}) s: {np.array(tau).ravel().round(4).tolist()}" for a, b, tau in windows)


def start_state(reference, plant, offset) -> np.ndarray:
    """``[q_d(0) + offset, v_d(0)]``, refused when it is outside the joint range."""
    q0, v0, _ = reference.sample(0.0)
    q0 = np.asarray(q0, float) + offset
    for j, name in enumerate(plant.joint_names):
        if not plant.q_min[j] <= q0[j] <= plant.q_max[j]:
            raise ValueError(f"experiment 'joint_tracking': the start position of joint {name!r}, q_d(0) + "
                             f"initial_offset = {q0[j]:.6g}, is outside its range [{plant.q_min[j]:.6g}, "
                             f"{plant.q_max[j]:.6g}]; lower initial_offset")
    return np.concatenate([q0, np.asarray(v0, float)])


# ----------------------------------------------------------------------------
# figures and checks of a run

def error_figures(run, plant, settle_time: float) -> dict:
    """Per-joint RMS and max |q_d - q|, the worst joint, and the max error after settle_time."""
    names = plant.joint_names
    e = run.error
    rms = np.sqrt((e ** 2).mean(axis=0))
    mx = np.abs(e).max(axis=0)
    after = run.t >= settle_time
    mx_after = np.abs(e[after]).max(axis=0) if after.any() else np.full(plant.nq, np.nan)
    worst = int(np.argmax(mx))
    return {"rms_error": dict(zip(names, rms.tolist())), "max_abs_error": dict(zip(names, mx.tolist())),
            "max_abs_error_after_settle": dict(zip(names, mx_after.tolist())),
            "worst_joint": names[worst], "worst_max_abs_error": float(mx[worst]),
            "worst_rms_error": float(rms.max())}


def run_figures(run, plant, settle_time: float) -> dict:
    """Everything the experiment reports of one run (error figures and :func:`verify.checks.metrics.joint_limit_figures`)."""
    lim = joint_limit_figures(run, plant)
    return {**error_figures(run, plant, settle_time),
            "range_violations": lim["position"]["samples_outside"],
            "velocity_violations": lim["velocity"]["samples_outside"],
            "torque_violations": lim["torque"]["samples_outside"], "limits": lim,
            "peak_velocity_fraction": float((np.abs(run.x[:, plant.nq:]) / plant.v_max).max())}


def experiment_metrics(runs: dict, compared, plant, settle_time: float) -> dict:
    """:func:`run_figures` of every run, and of the compared design's run under ``"compared"``."""
    out = {label: run_figures(run, plant, settle_time) for label, run in runs.items()}
    if compared is not None:
        out["compared"] = {"design": compared.design_name, **run_figures(compared.trajectory, plant, settle_time)}
    return out


# ----------------------------------------------------------------------------
# the joint-limit gate of every robot experiment (seed000, seed002, seed003, joint_tracking)

#: check name and words of each limit kind of :func:`verify.checks.metrics.joint_limit_figures`
_LIMIT_WORDS = {"position": ("joint_range", "position", "range"),
                "velocity": ("velocity_limit", "velocity", "velocity limit"),
                "torque": ("torque_limit", "torque", "torque limit")}


def limit_mode(opt: dict, where: str) -> tuple:
    """``(mode, reason)`` from validated options holding :data:`LIMIT_OPTIONS` (OptionError on a bad pair)."""
    mode, reason = opt.pop("joint_range"), opt.pop("joint_range_reason")
    if mode == "report" and not (isinstance(reason, str) and reason.strip()):
        raise OptionError(f"{where}: joint_range = 'report' needs joint_range_reason, a sentence saying which "
                          "paper behaviour leaves the limits", "joint_range_reason")
    if mode == "check" and reason is not None:
        raise OptionError(f"{where}: joint_range_reason is given but joint_range = 'check' (the limits gate the "
                          "build); remove the reason or set joint_range = 'report'", "joint_range_reason")
    return mode, reason


#: what to change when a run leaves a limit, per kind (the options of the design file that move it)
LIMIT_FIXES = {
    "position": ("slow or shrink the reference ([reference]), lower the start offset ([scenario] initial_offset "
                 "or q0_offset) or stiffen the law ([law.options])"),
    "velocity": ("slow the reference ([reference]: longer times, lower frequency or speed), or damp the law "
                 "([law.options])"),
    "torque": ("soften the law's gains ([law.options]), lower the disturbance ([scenario] disturbance) or the start "
               "offset, or slow the reference ([reference])"),
}
#: the way out when leaving the limits is the paper's own behaviour
REPORT_FIX = "a paper's own behaviour: [scenario] joint_range = \"report\" with joint_range_reason"


def _relative_excess(w: dict) -> float:
    """How far a violation's worst value is outside its limit, relative to the limit's span."""
    lo, hi = w["limit"]
    return max(w["worst_value"] - hi, lo - w["worst_value"]) / max(hi - lo, 1e-300)


def _violation_text(unit: str, w: dict) -> str:
    return (f"joint {w['joint']!r} {unit} peaks at {w['worst_value']:.6g} at t = {w['worst_time_s']:.4g} s "
            f"(limit [{w['limit'][0]:.6g}, {w['limit'][1]:.6g}]; first outside at t = {w['first_time_s']:.4g} s, "
            f"{w['samples']} samples)")


def limit_checks(runs: dict, plant, *, mode: str = "check", reason: str | None = None) -> list:
    """Joint range, velocity and torque limits over the whole of every run: one Check per kind and run.

    A violation fails the build, unless ``mode == "report"`` (the design
    file states it as a reproduced paper behaviour, ``reason``): then the
    check passes and its figures say so and why.
    """
    checks = []
    for label, run in runs.items():
        figs = joint_limit_figures(run, plant)
        for kind in JOINT_LIMIT_KINDS:
            name, unit, bound = _LIMIT_WORDS[kind]
            f = figs[kind]
            if f["violations"]:
                # the worst joint first: the one furthest outside relative to its limit's size
                worst = sorted(f["violations"], key=_relative_excess, reverse=True)
                figures = (f"{label}: {unit} outside the {bound} in {f['samples_outside']} of {f['samples']} samples: "
                           + "; ".join(_violation_text(unit, w) for w in worst)
                           + f"; to fix: {LIMIT_FIXES[kind]} ({REPORT_FIX})")
            else:
                c = f["closest"]
                figures = (f"{label}: all {f['samples']} samples inside the {bound}; closest: joint {c['joint']!r} "
                           f"{unit} {c['value']:.6g} at t = {c['time_s']:.4g} s (margin {c['margin']:.4g})")
            passed = not f["violations"]
            if mode == "report" and not passed:
                figures = f"reported, not gated (design file: joint_range = 'report': {reason}) - " + figures
                passed = True
            checks.append(Check(f"{name} ({label})", passed, figures))
    return checks


def _figure(v) -> str:
    """A margin for the report: a number, or "inf" (a continuous joint has no position bound; metrics.json says "inf")."""
    return f"{v:.3g}" if isinstance(v, (int, float)) else str(v)


def limit_report_lines(figures_by_run: dict, *, mode: str = "check", reason: str | None = None) -> list:
    """Markdown: the joint-limit figures of every run (label -> :func:`verify.checks.metrics.joint_limit_figures`)."""
    if not figures_by_run:
        return []
    lines = ["### Joint range, velocity and torque limits over the whole run", "",
             "| run | limit | samples outside | violations (joint: first time, samples, worst value at time) | "
             "closest approach | torque at its limit |", "|---|---|---|---|---|---|"]
    for label, figs in figures_by_run.items():
        for kind in JOINT_LIMIT_KINDS:
            f = figs[kind]
            viol = "; ".join(f"{w['joint']}: {w['first_time_s']:.3g} s, {w['samples']}, {w['worst_value']:.4g} "
                             f"at {w['worst_time_s']:.3g} s" for w in f["violations"]) or "none"
            c = f["closest"]
            sat = ""
            if kind == "torque":
                sat = ("; ".join(f"{a['joint']}: {a['samples']} from {a['first_time_s']:.3g} s" for a in f["at_limit"])
                       or "never") + f" (SATURATED flag: {f['saturated_samples']} samples)"
            lines.append(f"| {label} | {_LIMIT_WORDS[kind][2]} | {f['samples_outside']} of {f['samples']} | {viol} | "
                         f"{c['joint']} {c['value']:.4g} at {c['time_s']:.3g} s (margin {_figure(c['margin'])}) | {sat} |")
    lines.append("")
    if mode == "report":
        lines += [f"The limits are **reported, not gated** for this design (design file: joint_range = 'report'): "
                  f"{reason}", ""]
    else:
        lines += ["A sample outside a limit in this design's own runs fails its build (checks joint_range, "
                  "velocity_limit, torque_limit); the compared design's run is reported only.", ""]
    return lines


def error_bound_checks(runs: dict, plant, settle_time: float, bound) -> list:
    """max |q_d - q| after settle_time below the bound, per joint, on every run."""
    if bound is None:
        return []
    checks = []
    for label, run in runs.items():
        after = run.t >= settle_time
        if not after.any():
            checks.append(Check.not_applicable(f"tracking_error ({label})",
                                               f"{label}: the run ends at {run.t[-1]:.4g} s, before "
                                               f"settle_time = {settle_time:g} s"))
            continue
        e = np.abs(run.error[after]).max(axis=0)
        ratio = e / bound
        j = int(np.argmax(ratio))
        checks.append(Check(
            f"tracking_error ({label})", bool(np.all(e < bound)),
            f"{label}: after {settle_time:g} s the largest error relative to its bound is joint "
            f"{plant.joint_names[j]!r}: {e[j]:.4g} against {bound[j]:.4g}"))
    return checks


def report_lines(metrics: dict, *, mode: str = "check", reason: str | None = None) -> list:
    """A table per joint of the error figures of every run, and the joint-limit table."""
    labels = [k for k, v in metrics.items() if isinstance(v, dict) and "rms_error" in v]
    if not labels:
        return []
    joints = list(metrics[labels[0]]["rms_error"])
    lines = ["| joint | " + " | ".join(f"RMS error ({k}) | max error ({k})" for k in labels) + " |",
             "|---|" + "---|---|" * len(labels)]
    for j in joints:
        cells = " | ".join(f"{metrics[k]['rms_error'][j]:.4g} | {metrics[k]['max_abs_error'][j]:.4g}" for k in labels)
        lines.append(f"| {j} | {cells} |")
    lines.append("")
    for k in labels:
        lines.append(f"- {k}: {metrics[k]['range_violations']} states outside the joint range, "
                     f"{metrics[k]['velocity_violations']} above the velocity limits, "
                     f"{metrics[k]['torque_violations']} inputs above the torque limits; peak speed "
                     f"{metrics[k]['peak_velocity_fraction']:.3g} of the limit.")
    lines.append("")
    return lines + limit_report_lines({k: metrics[k]["limits"] for k in labels}, mode=mode, reason=reason)


def plot_runs(runs: dict, compared, reference, plant, disturbance, out_dir) -> list:
    """Positions of every run against q_d(t), one panel per joint, and the disturbance torque."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = plant.nq
    all_runs = dict(runs)
    if compared is not None:
        all_runs[f"{compared.design_name} (compared)"] = compared.trajectory
    t = next(iter(all_runs.values())).t
    fig, axes = plt.subplots(n + 1, 1, figsize=(7, 1.6 * (n + 1)), sharex=True, squeeze=False)
    Qd = reference.samples(t)[0]
    for j in range(n):
        ax = axes[j, 0]
        ax.plot(t, Qd[:, j], "k--", lw=1, label="q_d")
        for label, run in all_runs.items():
            ax.plot(run.t, run.x[:-1, j], lw=1, label=label)
        ax.set_ylabel(f"{plant.joint_names[j]}", fontsize=7)
    axes[0, 0].legend(fontsize=6)
    D = np.array([disturbance(tt) for tt in t])
    for j in range(n):
        axes[n, 0].plot(t, D[:, j], lw=1, label=plant.joint_names[j])
    axes[n, 0].legend(fontsize=6, ncol=min(n, 3))
    axes[n, 0].set_ylabel("disturbance\n(N m or N)", fontsize=7)
    axes[n, 0].set_xlabel("t (s)")
    fig.suptitle(f"{plant.name}: joint positions vs reference", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_dir / "joint_tracking.png", dpi=100)
    plt.close(fig)
    return ["joint_tracking.png"]


# ----------------------------------------------------------------------------
# the experiment

def make(plant, law, design, *, reference, **options) -> Scenario:
    """Wire the joint-tracking experiment (options: :data:`OPTIONS`).

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    law : synth.law.Law
        A robot law: x = [q, v], r = [q_d, v_d, a_d], u = tau.
    design : object
        The law's design (not used: the experiment only wires parts).
    reference : synth.references.JointTrajectory
        The design file's ``[reference]`` (required).

    Raises
    ------
    synth.options.OptionError, ValueError
        Bad options, no reference, a plant or law outside the convention,
        a duration past the reference's, a start state outside the range.
    """
    opt = OPTIONS.validate(options)
    mode, reason = limit_mode(opt, "experiment 'joint_tracking'")
    check_robot_law(plant, law)
    if reference is None:
        raise ValueError("experiment 'joint_tracking' needs the design file's [reference] table (kind = "
                         "\"waypoints\", \"sinusoids\" or \"csv\", see synth.references)")
    duration = reference.duration if opt["duration"] is None else opt["duration"]
    if duration > reference.duration:
        raise ValueError(f"experiment 'joint_tracking': duration = {duration:g} s is longer than the reference "
                         f"({reference.duration:g} s), which is checked against the limits only over its own "
                         "duration; lengthen the reference (e.g. hold) or shorten the run")
    offset = _per_joint("initial_offset", opt["initial_offset"], plant)
    bound = None if opt["error_bound"] is None else _per_joint("error_bound", opt["error_bound"], plant)
    settle = opt["settle_time"]
    dist, dist_text = disturbance_torque(opt["disturbance"], plant)
    sim = RobotSimulator(plant, period=law.period, substeps=opt["substeps"], disturbance=dist,
                         compiled=opt["compiled"])
    n = plant.nq
    return Scenario(
        name=f"joint tracking: {plant.name}, reference {reference.name!r}", duration=float(duration),
        x0=start_state(reference, plant, offset), reference=reference.r, simulator=sim,
        desired=lambda t: reference.sample(t)[0], output=lambda x: x[:n],
        reference_many=reference.r_many, desired_many=reference.q_many,
        output_names=tuple(f"{j} (rad)" for j in plant.joint_names), disturbance=sim.disturbance,
        extra_metrics=lambda runs, compared: experiment_metrics(runs, compared, plant, settle),
        extra_plots=lambda runs, compared, out_dir: plot_runs(runs, compared, reference, plant, sim.disturbance,
                                                              out_dir),
        extra_report=partial(report_lines, mode=mode, reason=reason),
        checks=lambda runs, metrics: (limit_checks(runs, plant, mode=mode, reason=reason)
                                      + error_bound_checks(runs, plant, settle, bound)),
        variant_metrics=lambda run: run_figures(run, plant, settle),
        notes=reference.notes + (
            f"Plant {plant.name} ({n} joints), integrated by RK4 with {opt['substeps']} substeps per "
            f"{law.period * 1e3:g} ms controller period (zero-order hold); start at q_d(0) + "
            f"{np.round(offset, 4).tolist()} with v_d(0); {dist_text}.",
            "Checks: every state inside the URDF joint range and velocity limits, every input inside the torque "
            "limits" + (" (reported, not gated: " + reason + ")" if mode == "report" else "")
            + (f"; |q_d - q| below {np.round(bound, 6).tolist()} after {settle:g} s." if bound is not None else "."),
        ))
