"""Seed 002 experiment: the 2-DOF arm's end effector tracks a circle (kind ``"circle"``).

Kelly & Salgado 1994 (002_0c0594017a519086.txt), Section IV: the point
turns on a circle of radius 0.073 m twice per second (the numbers are the
design file's ``[reference]`` options, :func:`synth.references.circle`).
The robot starts at rest at the circle's first point (our choice: the
velocity error at t = 0 is the whole desired velocity, which exercises the
transient the paper's stability bounds are about). Figures: the tool's
Cartesian error on the path (Pinocchio forward kinematics); checks: the
joint range, velocity and torque limits of both runs over the whole run
(:func:`verify.scenarios.joint_tracking.limit_checks`), reported with the
time and joint of every violation.
"""

from __future__ import annotations

import numpy as np

from plants.reference import PinocchioDynamics

from synth.options import Option, Schema

from ..loops.plant_sim import RobotSimulator
from .base import Scenario
from ..checks.metrics import joint_limit_figures
from .joint_tracking import LIMIT_OPTIONS, check_robot_law, limit_checks, limit_mode, limit_report_lines

#: options of the ``[scenario]`` table
OPTIONS = Schema(
    "experiment 'circle' (seed 002)",
    Option("substeps", 10, "-", "RK4 steps per controller period (ours: 10, 0.1 ms at 1 kHz)", kind="int",
           low=1, high=1000),
    Option("duration", None, "s", "simulated time (default: the reference's duration)", low=0.0, low_open=True),
    Option("tool_frame", "tool", "-", "URDF frame whose path is compared with the circle", kind="any"),
    *LIMIT_OPTIONS,
)


def tool_path(dyn, Q, tool_frame: str) -> np.ndarray:
    """World positions of the tool frame for joint positions Q (rows), Pinocchio forward kinematics."""
    return np.array([dyn.frame_translation(q, tool_frame) for q in Q])


def cartesian_errors(run, dyn, n: int, tool_frame: str) -> dict:
    """RMS, max and second-half max of the tool's distance from its desired point."""
    pd = tool_path(dyn, run.desired, tool_frame)
    pa = tool_path(dyn, run.x[:len(run.t), :n], tool_frame)
    err = np.linalg.norm(pd - pa, axis=1)
    half = len(err) // 2
    return {"cartesian_error_rms_m": float(np.sqrt((err ** 2).mean())),
            "cartesian_error_max_m": float(err.max()),
            "cartesian_error_max_second_half_m": float(err[half:].max())}


def circle_metrics(runs: dict, compared, dyn, plant, tool_frame: str) -> dict:
    """Cartesian figures of every run (and of the compared design's run), keyed ``<label>_<figure>``, and the
    joint-limit figures of each under ``joint_limits``."""
    labelled = dict(runs)
    if compared is not None:
        labelled[f"compared_{compared.design_name}"] = compared.trajectory
    out = {"joint_limits": {}}
    for label, run in labelled.items():
        key = label.replace(" ", "_")
        out.update({f"{key}_{k}": v for k, v in cartesian_errors(run, dyn, plant.nq, tool_frame).items()})
        out["joint_limits"][key] = joint_limit_figures(run, plant)
    return out


def bounds_figures(design) -> dict:
    """The Kelly constants of a pd_feedforward design, certified beside sampled, and its gains against both.

    Empty for a design without model bounds. ``k_h = k_M a_sup + k_C2 v_sup^2 + k_g``
    (the uniqueness bound of seed 002 Sec. III-A) is formed from either set.
    """
    b = getattr(design, "bounds", None)
    if b is None or not getattr(b, "sampled", None):
        return {}
    names = ("k_M", "k_C1", "k_C2", "k_g", "m_min", "m_max")
    cert = {k: float(getattr(b, k)) for k in names}
    samp = {k: float(b.sampled[k]) for k in names}

    def k_h(c):
        return c["k_M"] * design.a_sup + c["k_C2"] * design.v_sup ** 2 + c["k_g"]

    S = np.asarray(design.scale if getattr(design, "scale", None) is not None else np.eye(len(design.Kp)), float)
    kp_min = float(np.linalg.eigvalsh(S @ np.asarray(design.Kp, float) @ S).min())  # K~p = S Kp S, the bounds' coordinates
    return {"certified": cert, "sampled": samp, "certified_over_sampled": {k: cert[k] / samp[k] for k in names},
            "eig_certified": bool(b.eig_certified), "kp_min": kp_min, "k_h_certified": k_h(cert),
            "k_h_sampled": k_h(samp), "kp_above_certified_k_h": bool(kp_min > k_h(cert))}


def bounds_report(sm) -> list:
    """Markdown: the certified and the sampled Kelly constants side by side, and the gains against them."""
    f = sm.get("model_bounds") or {}
    if not f:
        return []
    lines = ["### Kelly's constants (seed 002 Property 2): certified beside sampled", "",
             "| constant | certified (interval branch and bound) | sampled maximum (grid + local ascent) | "
             "certified / sampled |", "|---|---|---|---|"]
    for k in ("k_M", "k_C1", "k_C2", "k_g", "m_min", "m_max"):
        lines.append(f"| {k} | {f['certified'][k]:.10g} | {f['sampled'][k]:.10g} | "
                     f"{f['certified_over_sampled'][k]:.10g} |")
    lines += ["", f"The gains are checked against the certified constants: λmin(Kp) = {f['kp_min']:.6g} "
              f"{'>' if f['kp_above_certified_k_h'] else '<='} k_h = {f['k_h_certified']:.6g} N m/rad "
              f"(from the sampled constants k_h would be {f['k_h_sampled']:.6g}). m_min, m_max are "
              + ("certified too." if f["eig_certified"] else "the sampled minimum and the interval maximum (the "
                 "interval lower bound of eig(M) was not positive within the budget)."), ""]
    return lines


def plot_path(runs: dict, compared, reference, dyn, n: int, tool_frame: str, out_dir) -> list:
    """The tool's path of every run against the desired circle (seed 002, Fig. 4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labelled = dict(runs)
    if compared is not None:
        labelled[f"{compared.design_name} (compared)"] = compared.trajectory
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    for label, run in labelled.items():
        pa = tool_path(dyn, run.x[:, :n], tool_frame)
        ax.plot(pa[:, 0], pa[:, 2], label=f"tool ({label})", lw=1)
    period = min(1.0, reference.duration)
    pd = tool_path(dyn, reference.samples(np.linspace(0.0, period, 200))[0], tool_frame)
    ax.plot(pd[:, 0], pd[:, 2], "k--", lw=1, label="desired circle")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    ax.set_title("End-effector path (seed 002, Fig. 4)")
    fig.tight_layout()
    fig.savefig(out_dir / "path.png", dpi=110)
    plt.close(fig)
    return ["path.png"]


def make(plant, law, design, *, reference, **options) -> Scenario:
    """Build the circle-tracking scenario (options: :data:`OPTIONS`).

    Parameters
    ----------
    reference : synth.references.JointTrajectory
        The circle in joint space (the design file's ``[reference]``, shared
        with the design).

    Raises
    ------
    synth.options.OptionError, ValueError
        Bad options, no reference, an unknown tool frame, a law outside the
        robot-law convention, a duration past the reference's.
    """
    opt = OPTIONS.validate(options)
    mode, reason = limit_mode(opt, "experiment 'circle'")
    check_robot_law(plant, law)
    if reference is None:
        raise ValueError("experiment 'circle' needs the design file's [reference] table (kind = \"circle\")")
    tool_frame = opt["tool_frame"]
    if not isinstance(tool_frame, str) or not plant.pin_model.existFrame(tool_frame):
        raise ValueError(f"experiment 'circle': tool_frame = {tool_frame!r} is not a frame of {plant.name}")
    duration = reference.duration if opt["duration"] is None else opt["duration"]
    if duration > reference.duration:
        raise ValueError(f"experiment 'circle': duration = {duration:g} s is longer than the reference "
                         f"({reference.duration:g} s)")
    n = plant.nq
    sim = RobotSimulator(plant, period=law.period, substeps=opt["substeps"])
    dyn = PinocchioDynamics(plant)
    q0 = reference.sample(0.0)[0]
    return Scenario(
        name="circle tracking (seed 002, Sec. IV)", duration=float(duration),
        x0=np.concatenate([q0, np.zeros(n)]), reference=reference.r, simulator=sim,
        desired=lambda t: reference.sample(t)[0], output=lambda x: x[:n],
        reference_many=reference.r_many, desired_many=reference.q_many,
        output_names=tuple(f"{j} (rad)" for j in plant.joint_names),
        extra_metrics=lambda runs, compared: {**circle_metrics(runs, compared, dyn, plant, tool_frame),
                                              "model_bounds": bounds_figures(design)},
        extra_report=lambda sm: bounds_report(sm) + limit_report_lines(sm.get("joint_limits", {}), mode=mode,
                                                                      reason=reason),
        extra_plots=lambda runs, compared, out_dir: plot_path(runs, compared, reference, dyn, n, tool_frame,
                                                              out_dir),
        checks=lambda runs, metrics: limit_checks(runs, plant, mode=mode, reason=reason),
        variant_metrics=lambda run: cartesian_errors(run, dyn, n, tool_frame),
        notes=reference.notes + (
            f"Plant: continuous-time model integrated by RK4 with {opt['substeps']} substeps per "
            f"{law.period * 1e3:g} ms controller period (ZOH); starts at rest on the circle's first point.",))
