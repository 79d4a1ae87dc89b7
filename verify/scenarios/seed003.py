"""Seed 003 experiment: the suspended biped tracks a walking gait; Table II beside ours.

Seed ``003_f14b4773b26e8d85.txt``, Section IV: Simulink, fixed-step
Runge-Kutta at 10 us, hip and knee of one leg over ~50 s, the barrier law
compared with a PID; Figs. 3-4 (hip/knee tracking), 5-6 (control norm,
log scale), 7-8 (error norm) and Table II (``J_e = int |e|^2 dt``,
``J_c = int |u|^2 dt`` per joint).

Here: the plant is integrated with fixed-step RK4 at ``rk4_step`` (default
10 us, as in the seed) with the controller held over its own period (ZOH),
by the compiled integrator of :mod:`verify.loops.plant_sim`. The reference is the
design file's ``[reference]`` (``kind = "walking"``: footsteps, ZMP preview
and leg IK, :func:`synth.references.walking.walking`). Table II and the
figures use the left leg's hip flexion and knee (:data:`TABLE_II_JOINTS`).

The PID run beside the BLF one (or the BLF beside the PID) is the design
file's ``compare_with``: the pipeline builds that design from its own file
and runs it in this scenario (``compared``).

What is checked (a failure fails the build): no sample of q outside
``[q_min, q_max]``, of |v| above v_max or of |u| above tau_max over the whole
run (``joint_range``, ``velocity_limit``, ``torque_limit``:
:func:`verify.scenarios.joint_tracking.limit_checks`), and for a BLF design the barrier set
never left (margin ``1 - ||Delta||_P^2 / (2 x+) > 0`` at every sample) with a
finite adaptive gain (``barrier_set``). What is only reported: Table II
beside ours and whether the paper's ordering (PID smaller error, BLF smaller
control energy) is reproduced - a paper's claim, not a property of the build.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from synth.laws.blf import BLFDesign, barrier_margin, barrier_z
from synth.options import Option, OptionError, Schema

from ..loops.closed_loop import STATUS_FAULT
from ..checks.metrics import joint_limit_figures
from ..loops.plant_sim import RobotSimulator
from .base import Check, Scenario
from .joint_tracking import LIMIT_OPTIONS, limit_checks, limit_mode, limit_report_lines

OPTIONS = Schema(
    "experiment 'seed003_gait'",
    Option("duration", None, "s",
           "simulated time; unset: the reference's duration (seed 003 Figs. 3-8 show ~50 s)",
           low=0.0, low_open=True),
    Option("rk4_step", 10e-6, "s",
           "fixed Runge-Kutta step of the plant (seed 003 Sec. IV: 10 us); must divide the loop period",
           low=0.0, low_open=True),
    Option("q0_offset", 0.02, "rad",
           "initial position error added to every joint, at the reference's velocity (ours)"),
    Option("compiled", True, "-",
           "compile the plant integrator with gcc (ours; at 10 us steps the uncompiled one is ~100x slower)",
           kind="bool"),
    *LIMIT_OPTIONS,
)

#: Table II of seed 003 (units not stated in the seed): index -> (BLF, PID)
PAPER_TABLE_II = {
    "J_e_hip": (2.5892e4, 9.0636e3),
    "J_c_hip": (7.4752e6, 9.6471e6),
    "J_e_knee": (1.8016e4, 1.1642e3),
    "J_c_knee": (8.1580e5, 1.0912e6),
}

#: the ratios seed 003 Sec. IV states in words ("Jc,h of ... the PID ... is
#: 1.2905 greater", "1.3376 times bigger"; "Je,h and Je,k ... 2.8567 and
#: 15.4752 times bigger"): they follow from Table II and check its transcription
PAPER_RATIOS_TEXT = {
    "J_c_hip_pid_over_blf": 1.2905,
    "J_c_knee_pid_over_blf": 1.3376,
    "J_e_hip_blf_over_pid": 2.8567,
    "J_e_knee_blf_over_pid": 15.4752,
}

#: the joints of Table II: seed 003 compares "a single lower limb", hip
#: (sagittal, Table I) and knee; ours: the left leg
TABLE_II_JOINTS = {"hip": "l_hip_flex", "knee": "l_knee"}

#: how close period / rk4_step must be to an integer: both are decimal inputs
#: whose ratio is an integer up to float rounding (~1e-12); ours
SUBSTEP_INTEGER_REL = 1e-6

#: u^2 floor of the log-scale control plots, so a zero sample stays on the axis (N^2 m^2); ours
LOG_PLOT_FLOOR = 1e-12


# ---------------------------------------------------------------------------
# wiring
# ---------------------------------------------------------------------------

def table_ii_indices(plant) -> dict:
    """Joint index of each Table II joint in the plant (ValueError if absent)."""
    names = tuple(plant.joint_names)
    missing = [j for j in TABLE_II_JOINTS.values() if j not in names]
    if missing:
        raise ValueError(f"experiment 'seed003_gait' is for the suspended biped (biped6): the plant "
                         f"{plant.name!r} has no joint(s) {missing} for Table II")
    return {k: names.index(j) for k, j in TABLE_II_JOINTS.items()}


def substeps_per_period(period: float, rk4_step: float) -> int:
    """RK4 steps per controller period (OptionError unless rk4_step divides it)."""
    ratio = period / rk4_step
    if round(ratio) < 1 or abs(ratio - round(ratio)) > SUBSTEP_INTEGER_REL * ratio:
        raise OptionError(f"experiment 'seed003_gait': option 'rk4_step' = {rk4_step:g} s must divide the "
                          f"controller period {period:g} s (ratio {ratio:.6g})", "rk4_step")
    return int(round(ratio))


def run_duration(duration, reference) -> float:
    """The simulated time: the option, or the reference's duration."""
    if duration is None:
        return float(reference.duration)
    if duration > reference.duration:
        raise OptionError(f"experiment 'seed003_gait': option 'duration' = {duration:g} s is longer than the "
                          f"reference ({reference.duration:g} s); lengthen [reference] duration", "duration")
    return float(duration)


def initial_state(plant, reference, q0_offset: float) -> np.ndarray:
    """``x0 = [q_d(0) + q0_offset, v_d(0)]`` (OptionError if q0 is outside the joint ranges)."""
    q_d, v_d, _ = reference.sample(0.0)
    q0 = np.asarray(q_d, float) + q0_offset
    if np.any(q0 < plant.q_min) or np.any(q0 > plant.q_max):
        raise OptionError(f"experiment 'seed003_gait': option 'q0_offset' = {q0_offset:g} rad puts q(0) = "
                          f"{np.round(q0, 4).tolist()} outside the joint ranges; lower q0_offset", "q0_offset")
    return np.concatenate([q0, np.asarray(v_d, float)])


def check_start_in_barrier(design: BLFDesign, x0, reference, q0_offset: float) -> float:
    """Barrier margin of the initial error (OptionError if the run would start outside)."""
    m0 = float(barrier_margin(design, np.asarray(x0) - reference.r(0.0)[:2 * design.n])[0])
    if not m0 > 0:
        raise OptionError(f"experiment 'seed003_gait': option 'q0_offset' = {q0_offset:g} rad starts outside the "
                          f"BLF barrier set (margin {m0:.3g} <= 0); lower q0_offset", "q0_offset")
    return m0


def _desired_q(reference, t):
    return reference.sample(t)[0]


def _joint_positions(n: int, x):
    return np.asarray(x)[:n]


def _joint_positions_many(n: int, xs):
    return np.asarray(xs)[:, :n]


def scenario_notes(reference, rk4_step: float, substeps: int, period: float, q0_offset: float) -> tuple:
    """Report lines: the reference's notes and what this experiment chose."""
    return tuple(reference.notes) + (
        f"Plant: RK4 at a fixed {rk4_step * 1e6:g} us step ({substeps} substeps per {period * 1e3:g} ms "
        "controller period, ZOH), as seed 003 Sec. IV; compiled integrator (verify.loops.plant_sim).",
        f"Start: q(0) = q_d(0) + {q0_offset:g} rad on every joint (ours), at the reference's velocity.",
        f"Table II: J_e = int e^2 dt (rad^2 s), J_c = int u^2 dt (N^2 m^2 s) of {TABLE_II_JOINTS['hip']} and "
        f"{TABLE_II_JOINTS['knee']}; the seed does not state its units, so compare ratios.")


def make(plant, law, design, *, reference, **options) -> Scenario:
    """Build the seed 003 gait-tracking experiment.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
        The suspended biped (joints of :data:`TABLE_II_JOINTS` needed).
    law : synth.law.Law
    design : object
        The law's design; a :class:`synth.laws.blf.BLFDesign` adds the
        barrier-set check.
    reference : synth.references.JointTrajectory
        The design file's ``[reference]`` (``kind = "walking"``).
    **options
        See :data:`OPTIONS`.

    Raises
    ------
    synth.options.OptionError
        Bad options, no reference, a start outside the joint ranges or the
        barrier set (names the key).
    """
    opt = OPTIONS.validate(options)
    mode, reason = limit_mode(opt, "experiment 'seed003_gait'")
    if reference is None:
        raise OptionError("experiment 'seed003_gait' needs the design file's [reference] table "
                          "(kind = \"walking\", duration = 50.0)", "reference")
    joints = table_ii_indices(plant)
    duration = run_duration(opt["duration"], reference)
    substeps = substeps_per_period(law.period, opt["rk4_step"])
    x0 = initial_state(plant, reference, opt["q0_offset"])
    if isinstance(design, BLFDesign):
        check_start_in_barrier(design, x0, reference, opt["q0_offset"])
    sim = RobotSimulator(plant, period=law.period, substeps=substeps, compiled=opt["compiled"])
    parts = dict(plant=plant, law=law, design=design, joints=joints)
    return Scenario(
        name="seed 003 gait tracking (suspended biped)", duration=duration, x0=x0, reference=reference.r,
        simulator=sim, desired=partial(_desired_q, reference), output=partial(_joint_positions, plant.nq),
        reference_many=reference.r_many, desired_many=reference.q_many,
        output_many=partial(_joint_positions_many, plant.nq),
        output_names=tuple(f"{j} (rad)" for j in plant.joint_names),
        extra_metrics=partial(extra_metrics, **parts),
        extra_plots=partial(extra_plots, **parts),
        extra_report=partial(extra_report, mode=mode, reason=reason),
        checks=partial(checks, plant=plant, mode=mode, reason=reason),
        notes=scenario_notes(reference, opt["rk4_step"], substeps, law.period, opt["q0_offset"]))


# ---------------------------------------------------------------------------
# figures of one run
# ---------------------------------------------------------------------------

def table_ii(traj, joints: dict) -> dict:
    """J_e = int e^2 dt and J_c = int u^2 dt of the Table II joints (rad^2 s, N^2 m^2 s).

    Rectangle rule over the samples (u is held over each period, ZOH).
    """
    e, u, T = traj.error, traj.u, traj.period
    out = {}
    for name in ("hip", "knee"):
        j = joints[name]
        out[f"J_e_{name}"] = float(np.sum(e[:, j] ** 2) * T)
        out[f"J_c_{name}"] = float(np.sum(u[:, j] ** 2) * T)
    return out


def joint_range_figures(traj, plant) -> dict:
    """:func:`verify.checks.metrics.joint_limit_figures` of a run, and its worst position excursion in degrees.

    ``worst_excursion_deg`` (negative: the closest approach to a bound,
    inside the range) is the figure the biped designs' golden files pin.
    """
    figs = joint_limit_figures(traj, plant)
    return {**figs, "worst_excursion_deg": float(np.degrees(-figs["position"]["closest"]["margin"]))}


def adaptive_gain(law, traj) -> np.ndarray:
    """K(t) diagonals along a run: the controller's own state where the run recorded it.

    Otherwise (a run without ``traj.z``, or one that did not start from this
    law's z0) replayed with ``law.numpy_step`` on
    the run's (x, r): the double-precision K the controller's inputs would
    give. The replay stops at the first non-finite K (the last row is then
    that K), as the controller stops advancing its state there (FAULT).
    """
    z0 = np.asarray(law.z0, float)
    with np.errstate(over="ignore"):  # a z0 beyond float32 (a test's overflowing K(0)) is inf there
        z0_f32 = z0.astype(np.float32)
    if traj.z is not None and traj.z.shape[1] == law.nz and (
            np.array_equal(traj.z[0], z0) or np.array_equal(traj.z[0], z0_f32)):  # C: float32 z
        return np.asarray(traj.z, float)
    z = np.array(law.z0, float)
    zs = [z]
    for y, r in zip(traj.y, traj.r):
        with np.errstate(all="ignore"):  # an overflowing K is the finding, reported by the caller
            _, z = law.numpy_step(y, r, z)
        z = np.asarray(z, float)
        zs.append(z)
        if not np.all(np.isfinite(z)):
            break
    return np.array(zs)


def barrier_figures(traj, law, design: BLFDesign) -> dict:
    """Barrier margin per sample, clip activity and the adaptive gain of one BLF run."""
    n = design.n
    delta = traj.y - traj.r[:, :2 * n]
    m = barrier_margin(design, delta)
    k = int(np.argmin(m))
    zs = adaptive_gain(law, traj)
    # a controller holds its last finite K when (12) overflows and flags FAULT
    finite = bool(np.all(np.isfinite(zs))) and not np.any(traj.status & STATUS_FAULT)
    kstar = np.concatenate([design.kq_star, design.kv_star])
    return {"margin_min": float(m[k]), "margin_min_t": float(k * traj.period),
            "samples_outside": int(np.count_nonzero(~(m > 0))), "samples": int(m.size),
            "samples_clipped": int(np.count_nonzero(barrier_z(design, delta) >= design.z_clip)),
            "adaptive_gain_finite": finite,
            "adaptive_gain_max_abs": float(np.max(np.abs(zs))) if finite else float("inf"),
            "adaptive_gain_max_rel_change": float(np.max(np.abs(zs - kstar) / np.abs(kstar))) if finite else float("inf"),
            "adaptive_gain_final": zs[-1].tolist()}


def comparison(own_family: str, own: dict, other_family: str, other: dict) -> dict | None:
    """Ours against the paper's Table II ratios and ordering, when one run is BLF and the other PID."""
    if {own_family, other_family} != {"blf", "pid"}:
        return None
    blf, pid = (own, other) if own_family == "blf" else (other, own)
    ratios = {"J_e_hip_blf_over_pid": blf["J_e_hip"] / pid["J_e_hip"],
              "J_e_knee_blf_over_pid": blf["J_e_knee"] / pid["J_e_knee"],
              "J_c_hip_pid_over_blf": pid["J_c_hip"] / blf["J_c_hip"],
              "J_c_knee_pid_over_blf": pid["J_c_knee"] / blf["J_c_knee"]}
    t = PAPER_TABLE_II
    paper = {"J_e_hip_blf_over_pid": t["J_e_hip"][0] / t["J_e_hip"][1],
             "J_e_knee_blf_over_pid": t["J_e_knee"][0] / t["J_e_knee"][1],
             "J_c_hip_pid_over_blf": t["J_c_hip"][1] / t["J_c_hip"][0],
             "J_c_knee_pid_over_blf": t["J_c_knee"][1] / t["J_c_knee"][0]}
    ordering = {"pid_smaller_error_hip": ratios["J_e_hip_blf_over_pid"] > 1,
                "pid_smaller_error_knee": ratios["J_e_knee_blf_over_pid"] > 1,
                "blf_smaller_control_energy_hip": ratios["J_c_hip_pid_over_blf"] > 1,
                "blf_smaller_control_energy_knee": ratios["J_c_knee_pid_over_blf"] > 1}
    return {"ratios": ratios, "ratios_paper": paper, "paper_ordering_reproduced": ordering,
            "paper_ordering_reproduced_all": all(ordering.values())}


# ---------------------------------------------------------------------------
# hooks
# ---------------------------------------------------------------------------

def extra_metrics(runs, compared, *, plant, law, design, joints) -> dict:
    """Table II of every run, the joint-range and barrier figures, and the paper's comparison.

    Keys: ``own_family``; ``compared`` (design, family or None);
    ``table_ii`` (run label or ``"compared"`` -> indices); ``table_ii_paper``;
    ``joint_range`` (label or ``"compared"`` -> :func:`verify.checks.metrics.joint_limit_figures`); ``barrier`` (run
    label -> figures, for a BLF design: what :func:`checks` reads) and
    ``barrier_compared`` (the compared design's, when it is BLF: reported
    only); ``comparison`` (ratios against the paper's, or None).
    """
    out = {"own_family": law.name, "compared": None, "table_ii": {}, "joint_range": {}, "barrier": {},
           "barrier_compared": None,
           "table_ii_paper": {k: {"blf": v[0], "pid": v[1]} for k, v in PAPER_TABLE_II.items()},
           "comparison": None}
    for label, traj in runs.items():
        out["table_ii"][label] = table_ii(traj, joints)
        out["joint_range"][label] = joint_range_figures(traj, plant)
        if isinstance(design, BLFDesign):
            out["barrier"][label] = barrier_figures(traj, law, design)
    if compared is not None:
        out["compared"] = {"design": compared.design_name, "family": compared.family}
        out["table_ii"]["compared"] = table_ii(compared.trajectory, joints)
        out["joint_range"]["compared"] = joint_range_figures(compared.trajectory, plant)
        if isinstance(compared.design, BLFDesign):
            out["barrier_compared"] = barrier_figures(compared.trajectory, compared.law, compared.design)
        own = out["table_ii"].get("numpy", next(iter(out["table_ii"].values())))
        out["comparison"] = comparison(law.name, own, compared.family, out["table_ii"]["compared"])
    return out


def _fmt_run(label: str) -> str:
    return {"numpy": "numpy", "generated_c": "generated C", "compared": "compared design"}.get(label, label)


def checks(runs, scenario_metrics, *, plant, mode="check", reason=None) -> list:
    """Joint range, velocity and torque limits (every run) and, for a BLF design, ``barrier_set``.

    Failures fail the build (the limits only reported when the design file
    says ``joint_range = "report"``). Reads the barrier figures
    :func:`extra_metrics` computed for ``runs``.
    """
    out = limit_checks(runs, plant, mode=mode, reason=reason)
    br = scenario_metrics["barrier"]
    if br:
        parts, ok = [], True
        for label in runs:
            f = br[label]
            ok &= f["samples_outside"] == 0 and f["adaptive_gain_finite"]
            parts.append(f"{_fmt_run(label)}: smallest margin {f['margin_min']:.4g} at t = {f['margin_min_t']:.3f} s, "
                         f"{f['samples_outside']} of {f['samples']} samples outside, z clipped at "
                         f"{f['samples_clipped']}, max |K| {f['adaptive_gain_max_abs']:.6g} "
                         f"({'finite' if f['adaptive_gain_finite'] else 'NOT finite'})")
        out.append(Check("barrier_set", bool(ok),
                         "margin 1 - ||Delta||_P^2/(2 x+) > 0 at every sample and K(t) finite: " + "; ".join(parts)))
    return out


def extra_report(scenario_metrics, *, mode="check", reason=None) -> list:
    """Table II (seed 003) beside ours, the paper's ordering, the barrier and range figures."""
    sm = scenario_metrics
    own_fam = sm["own_family"]
    own = sm["table_ii"].get("numpy")
    if own is None:
        return []
    cmp_ = sm.get("compared")
    other = sm["table_ii"].get("compared")
    cols = [f"ours {own_fam.upper()} (this design)"]
    if other is not None:
        cols.append(f"ours {cmp_['family'].upper()} ({cmp_['design']})")
    lines = ["### Table II (seed 003) beside ours", "",
             "| index | paper BLF | paper PID | " + " | ".join(cols) + " |",
             "|---|---|---|" + "---|" * len(cols)]
    for key, (pb, pp) in PAPER_TABLE_II.items():
        row = [f"{own[key]:.4g}"] + ([f"{other[key]:.4g}"] if other is not None else [])
        lines.append(f"| {key} | {pb:.5g} | {pp:.5g} | " + " | ".join(row) + " |")
    lines += ["", f"Ours: numpy runs, {TABLE_II_JOINTS['hip']} and {TABLE_II_JOINTS['knee']}, rad^2 s and "
              "N^2 m^2 s; the paper's units are not stated, so the ratios are what compare.", ""]
    c = sm.get("comparison")
    if c is not None:
        r, rp, o = c["ratios"], c["ratios_paper"], c["paper_ordering_reproduced"]
        yn = {True: "yes", False: "no"}
        lines.append(
            f"- Error: J_e(BLF)/J_e(PID) = {r['J_e_hip_blf_over_pid']:.3g} (hip), "
            f"{r['J_e_knee_blf_over_pid']:.3g} (knee); paper {rp['J_e_hip_blf_over_pid']:.4g}, "
            f"{rp['J_e_knee_blf_over_pid']:.4g}. PID smaller error: hip {yn[o['pid_smaller_error_hip']]}, "
            f"knee {yn[o['pid_smaller_error_knee']]}.")
        lines.append(
            f"- Control energy: J_c(PID)/J_c(BLF) = {r['J_c_hip_pid_over_blf']:.3g} (hip), "
            f"{r['J_c_knee_pid_over_blf']:.3g} (knee); paper {rp['J_c_hip_pid_over_blf']:.4g}, "
            f"{rp['J_c_knee_pid_over_blf']:.4g}. BLF smaller control energy: hip "
            f"{yn[o['blf_smaller_control_energy_hip']]}, knee {yn[o['blf_smaller_control_energy_knee']]}.")
        lines.append(f"- The paper's ordering (PID smaller error, BLF smaller control energy) is "
                     f"{'reproduced on both joints' if c['paper_ordering_reproduced_all'] else 'not fully reproduced'} "
                     "(a paper's claim: reported, not a check).")
    barrier = dict(sm["barrier"])
    if sm.get("barrier_compared") is not None:
        barrier["compared"] = sm["barrier_compared"]
    for label, f in barrier.items():
        lines.append(f"- Barrier set ({_fmt_run(label)}): smallest margin 1 - ||Delta||_P^2/(2 x+) "
                     f"{f['margin_min']:.4g} at t = {f['margin_min_t']:.3f} s, samples outside "
                     f"{f['samples_outside']}, z clipped at {f['samples_clipped']} samples; max |K(t)| entry "
                     f"{f['adaptive_gain_max_abs']:.6g}, largest relative change of K(t) from K* "
                     f"{f['adaptive_gain_max_rel_change']:.3g}.")
    lines.append("")
    lines += limit_report_lines({_fmt_run(k): v for k, v in sm["joint_range"].items()}, mode=mode, reason=reason)
    return lines


def extra_plots(runs, compared, out_dir, *, plant, law, design, joints) -> list:
    """Figs. 3-8 of seed 003 (tracking, control norm, error norm of hip and knee) and the barrier margin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = next(iter(runs.values()))
    curves = {f"{law.name.upper()} ({_fmt_run(k)})": v for k, v in runs.items()}
    if compared is not None:
        curves[f"{compared.family.upper()} ({compared.design_name}, numpy)"] = compared.trajectory
    kinds = (("tracking", (3, 4), "displacement (rad)", lambda tr, j: tr.output[:, j], "plot"),
             ("control", (5, 6), "u^2 (N^2 m^2)", lambda tr, j: np.maximum(tr.u[:, j] ** 2, LOG_PLOT_FLOOR), "semilogy"),
             ("error", (7, 8), "e^2 (rad^2)", lambda tr, j: tr.error[:, j] ** 2, "plot"))
    titles = {"tracking": "tracking", "control": "control norm", "error": "error norm"}
    files = []
    for kind, fig_nos, ylabel, series, how in kinds:
        for fig_no, jn in zip(fig_nos, ("hip", "knee")):
            j = joints[jn]
            fig, ax = plt.subplots(figsize=(7, 2.8))
            if kind == "tracking":
                ax.plot(first.t, first.desired[:, j], "k--", lw=1, label="target")
            for label, tr in curves.items():
                getattr(ax, how)(tr.t, series(tr, j), lw=0.8 if kind == "tracking" else 0.6, label=label)
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{TABLE_II_JOINTS[jn]} {titles[kind]} (cf. seed 003 Fig. {fig_no})", fontsize=9)
            ax.legend(fontsize=7)
            fig.tight_layout()
            name = f"fig{fig_no}_{jn}_{kind}.png"
            fig.savefig(out_dir / name, dpi=100)
            plt.close(fig)
            files.append(name)
    blf_runs = {f"BLF ({_fmt_run(k)})": (v, design) for k, v in runs.items() if isinstance(design, BLFDesign)}
    if compared is not None and isinstance(compared.design, BLFDesign):
        blf_runs[f"BLF ({compared.design_name}, numpy)"] = (compared.trajectory, compared.design)
    if blf_runs:
        fig, ax = plt.subplots(figsize=(7, 2.5))
        for label, (tr, d) in blf_runs.items():
            ax.plot(tr.t, barrier_margin(d, tr.y - tr.r[:, :2 * d.n]), lw=0.8, label=label)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("1 - ||Delta||_P^2 / (2 x+)")
        ax.set_ylim(bottom=0.0)
        ax.set_title("barrier-set margin per sample (0 = barrier)", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out_dir / "barrier_margin.png", dpi=100)
        plt.close(fig)
        files.append("barrier_margin.png")
    return files


__all__ = ["OPTIONS", "PAPER_RATIOS_TEXT", "PAPER_TABLE_II", "TABLE_II_JOINTS", "adaptive_gain", "barrier_figures",
           "checks", "comparison", "extra_metrics", "extra_plots", "extra_report", "joint_range_figures", "make",
           "table_ii"]
