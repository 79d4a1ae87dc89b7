"""Seed 000 experiments: Block Control H-infinity on the 3-DOF arm and the biped.

Osuna-Ibarra et al. 2017 (000_25ec0fb1e5f90452.txt). This module holds the
paper's printed numbers (Section 5's delta, gamma, weights and gains, the
two experiments' references and disturbances) and wires the experiments
from small functions:

* ``experiment = "section6"``: the 3-DOF manipulator holds the constant
  reference ``[pi, 3pi/4, 5pi/9]`` rad under the disturbance
  ``w(t) = [pi cos 2pi t, pi cos 4pi t, pi cos 6pi t]`` N m (Section 6).
  The law's command ramps to the reference from the start state over
  ``reference_ramp`` s (ours: the paper gives no start state, and the bare
  step from rest at q = 0 saturates tau and takes the arm out of its range;
  the ``[[variants]]`` of arm3_hinf_block show it); the errors, MSE and rise
  time are to the paper's constant reference. The design file's
  ``compare_with`` names the comparison designs (a list: the gravity-
  compensated H-infinity regulator of the cited form and a computed-torque
  H-infinity law); the pipeline runs each in this scenario and hands them
  to the hooks (``compared`` and ``compared.others``): speed, rejection and
  running MSE of all (Fig. 9), the joint positions (Fig. 8), and the
  paper's claims answered from the Block Control side against each
  (metrics, not checks: a "no" describes the paper's claim, it does not
  fail the build). Every robot run's joint range, velocity and torque
  limits are checks (:func:`verify.scenarios.joint_tracking.limit_checks`).
* ``experiment = "section5"``: the 6-DOF biped tracks the walking
  reference of the design file's ``[reference]`` table under the printed
  disturbance ``f = [0.1 0.2 0.3 0.3 0.2 0.1]`` N m on 0-5 s and 10-15 s
  (Section 5, Figs. 2-6).

Not in the text (our choices, stated in the report): initial states, the
command's ramp, the duration of Section 6, the integrator (RK4,
``substeps`` per period, zero-order hold), the settling band and the
steady-state window.
"""

from __future__ import annotations

from functools import partial

import casadi as ca
import numpy as np

from synth.laws import hinf_block
from synth.options import REQUIRED, Option, OptionError, Schema
from synth.references.joint_space import min_jerk
from synth.solvers import game_riccati

from ..loops.closed_loop import STATUS_FAULT, STATUS_NONFINITE_INPUT
from ..checks.metrics import joint_limit_figures, mse_over_time, rise_time, running_mse, settling_time
from ..loops.plant_sim import RobotSimulator
from .base import Scenario
from .joint_tracking import LIMIT_OPTIONS, limit_checks, limit_mode, limit_report_lines

# ----------------------------------------------------------------------------
# the paper's printed numbers

#: seed 000 Sec. 5: delta = 0.01 s
PAPER_DELTA = 0.01
#: seed 000 Sec. 5: gamma_i = 3.2
PAPER_GAMMA = 3.2
#: seed 000 Sec. 5: L0 = L1 = L2 = L3 = I6 (the scalar of the identity)
PAPER_L = 1.0
#: seed 000 Sec. 5: C_i = [[0_6, 0_6], [0_6, I6]], as the block pattern of the
#: hinf_block option C (C_i = kron(C, I_n))
PAPER_C = ((0.0, 0.0), (0.0, 1.0))
#: seed 000 Sec. 5: D_i = [0_6, I6]', as the pattern of the option D (D_i = kron(D, I_n))
PAPER_D = (0.0, 1.0)
#: seed 000 Sec. 5, printed gains F_i = [lambda0 I6, lambda1 I6]
PAPER_LAMBDA = (-1.4916, -0.6203)
#: seed 000 Sec. 6: constant reference (rad)
SECTION6_REFERENCE = np.array([np.pi, 3 * np.pi / 4, 5 * np.pi / 9])
#: seed 000 Sec. 5: disturbance levels (N m) ...
SECTION5_DISTURBANCE = np.array([0.1, 0.2, 0.3, 0.3, 0.2, 0.1])
#: ... applied on these windows (s), zero otherwise
SECTION5_PUSH_WINDOWS = ((0.0, 5.0), (10.0, 15.0))

EXPERIMENTS = ("section6", "section5")
#: options that only the Section 6 experiment uses
SECTION6_ONLY = ("settle_band", "steady_from", "reference_ramp")
#: Section 6 duration when the design file gives none (ours: the error has
#: settled well before, and the paper's Fig. 9 spans ~10 s)
SECTION6_DURATION = 10.0

OPTIONS = Schema(
    "experiment 'seed000'",
    Option("experiment", REQUIRED, "-", "seed 000 experiment: 'section6' (3-DOF arm, constant reference, "
           "sinusoidal disturbance, comparison) or 'section5' (6-DOF biped, walking reference, printed push)",
           kind="str", choices=EXPERIMENTS),
    Option("duration", None, "s", "simulated time; default 10 s for section6 (ours), the reference's duration "
           "for section5", low=0.0, low_open=True),
    Option("substeps", 10, "-", "RK4 steps per controller period, zero-order hold (ours)", kind="int", low=1),
    Option("settle_band", 0.05, "rad", "section6: settling time is when every joint error stays within this "
           "band (ours)", low=0.0, low_open=True),
    Option("steady_from", 5.0, "s", "section6: start of the window of the steady-state rejection figures "
           "(ours)", low=0.0),
    Option("reference_ramp", 1.0, "s", "section6: the law's command goes from q(0) to the paper's constant "
           "reference along a rest-to-rest quintic over this time, then holds it (ours: seed 000 gives no start "
           "state; 0 = the bare step from q(0) = 0, which saturates tau and leaves the joint range)", low=0.0),
    Option("compiled", False, "-", "compile the plant integrator with gcc (faster long runs)", kind="bool"),
    *LIMIT_OPTIONS,
)


def section5_weights(n):
    """C_i, D_i of seed 000 Sec. 5 for n joints (printed for n = 6)."""
    return hinf_block.weight_matrices(PAPER_C, PAPER_D, n)


def paper_block_gains(*, reading="exact", n=1):
    """The game of one Block Control step with seed 000 Sec. 5's numbers, solved.

    With L0 = L1 = I and the printed C_i, D_i every matrix is a Kronecker
    product with I_n, so the n = 1 problem gives lambda0, lambda1.

    Returns
    -------
    synth.solvers.game_riccati.GameRiccatiSolution
    """
    A, B = hinf_block.block_matrices(n, PAPER_DELTA, PAPER_L, PAPER_L)
    C, D = section5_weights(n)
    return game_riccati.design_game(A, B, C, D, PAPER_GAMMA, reading=reading, name="seed 000 Section 5 block")


def section6_disturbance(t):
    """w(t) = pi [cos 2 pi t, cos 4 pi t, cos 6 pi t] N m (seed 000 Sec. 6); CasADi or float t."""
    return ca.vertcat(*[np.pi * ca.cos(2 * np.pi * k * t) for k in (1, 2, 3)])


def section5_disturbance(t):
    """The printed piecewise-constant f_k (seed 000 Sec. 5); CasADi or float t."""
    on = ca.logic_or(*[ca.logic_and(t >= a, t < b) for a, b in SECTION5_PUSH_WINDOWS])
    return ca.if_else(on, ca.DM(SECTION5_DISTURBANCE), ca.DM.zeros(len(SECTION5_DISTURBANCE)))


def _numpy_disturbance(disturbance, t):
    return np.array(disturbance(t), float).reshape(-1)


# ----------------------------------------------------------------------------
# figures of a run (generic: candidates for verify/checks/metrics.py)

def comparison_figures(t, err, *, band, steady_from):
    """Speed and rejection figures of a run (used for both laws of Section 6)."""
    mse = running_mse(err)
    steady = t >= steady_from
    has_steady = bool(np.any(steady))  # a run shorter than steady_from has no steady-state window
    return {
        "mse_final": float(mse[-1]),
        "rise_time_10pct_s": rise_time(t, err, 0.1),
        "settling_time_s": settling_time(t, err, band),
        "steady_rms_error_rad": np.sqrt((err[steady] ** 2).mean(axis=0)).tolist() if has_steady else None,
        "steady_max_abs_error_rad": np.abs(err[steady]).max(axis=0).tolist() if has_steady else None,
    }


# ----------------------------------------------------------------------------
# the joint limits of every run (both experiments)

def compared_designs(compared) -> list:
    """Every compared design: the first of ``compare_with`` and the further ones (``Compared.others``)."""
    return [] if compared is None else [compared, *getattr(compared, "others", ())]


def limit_metrics(runs, compared, plant) -> dict:
    """``joint_limits``: :func:`verify.checks.metrics.joint_limit_figures` of every run and of each compared one."""
    figs = {label: joint_limit_figures(tr, plant) for label, tr in runs.items()}
    for c in compared_designs(compared):
        figs[f"compared {c.design_name}"] = joint_limit_figures(c.trajectory, plant)
    return {"joint_limits": figs}


def limits_report(sm, *, mode, reason) -> list[str]:
    """The joint-limit table of the report."""
    return limit_report_lines(sm.get("joint_limits", {}), mode=mode, reason=reason)


# ----------------------------------------------------------------------------
# the printed gains beside the design's (both experiments)


def _is_section5_design(design) -> bool:
    """delta, gamma, L_i, C, D of the design are the printed ones of Sec. 5."""
    return bool(np.isclose(design.delta, PAPER_DELTA) and np.isclose(design.gamma, PAPER_GAMMA)
                and all(np.array_equal(Li, PAPER_L * np.eye(design.n)) for Li in design.L)
                and np.array_equal(design.C, np.array(PAPER_C)) and np.array_equal(design.D, np.array(PAPER_D)))


def printed_gain_metrics(design) -> dict:
    """Step 1's lambda0, lambda1 under each reading beside the printed ones (hinf_block designs only)."""
    if not isinstance(design, hinf_block.HinfBlockDesign) or not design.readings:
        return {}
    return {"gain_lambda_by_reading": {k: [v[0], v[1]] for k, v in design.readings.items()},
            "gain_lambda_printed": list(PAPER_LAMBDA),
            "gain_design_has_section5_parameters": _is_section5_design(design)}


def printed_gain_report(sm) -> list[str]:
    """Markdown: the readings' gains against seed 000 Sec. 5's printed ones."""
    if "gain_lambda_by_reading" not in sm:
        return []
    lines = ["### The printed gains of seed 000 Section 5", "",
             "| reading of eq. (3) | λ0 | λ1 |", "|---|---|---|"]
    for k, (l0, l1) in sm["gain_lambda_by_reading"].items():
        lines.append(f"| {k} | {_fmt(l0, '.4f')} | {_fmt(l1, '.4f')} |")
    l0, l1 = sm["gain_lambda_printed"]
    lines += [f"| printed (seed 000 Section 5) | {l0:.4f} | {l1:.4f} |", ""]
    lines.append("The design has the printed δ, γ, L_i, C_i, D_i, so the rows compare like with like."
                 if sm["gain_design_has_section5_parameters"] else
                 "The design's δ, γ, L_i, C_i or D_i differ from the printed ones: the printed row is for "
                 "reference only.")
    return lines + [""]


def _fmt(v, spec=".4g"):
    """A figure for the report (metrics may hold non-finite numbers as strings, e.g. "nan")."""
    if isinstance(v, (list, tuple)):
        return ", ".join(_fmt(x, spec) for x in v)
    return v if isinstance(v, str) else format(float(v), spec)


# ----------------------------------------------------------------------------
# Section 6: constant reference, sinusoidal disturbance, the comparison


def section6_labels(law, compared) -> tuple:
    """Label of this design's run and of each compared one (law names; the design name where a name repeats)."""
    mine, others, seen = law.name, [], {law.name}
    for c in compared_designs(compared):
        label = c.law.name if c.law.name not in seen else c.design_name
        seen.add(label)
        others.append(label)
    return mine, others


def _never_is_slow(x):
    """Rise time for ordering: never reached (nan, or "nan" after a JSON round trip) is infinitely slow."""
    x = float(x)
    return np.inf if np.isnan(x) else x


#: the law whose claim seed 000 Section 6 makes
CLAIMANT = "hinf_block"


def section6_claim(block: dict, other: dict) -> dict:
    """Seed 000 Sec. 6's claim (Block Control faster, better rejection, lower MSE) against one other law.

    Parameters
    ----------
    block, other : dict
        :func:`comparison_figures` of the Block Control run and of the other law's run.

    Returns
    -------
    dict
        ``faster``, ``better_rejection`` (None without a steady-state
        window), ``lower_mse``. They describe the paper's claim; none is a
        verification check.
    """
    a, b = block, other
    better = (None if a["steady_rms_error_rad"] is None or b["steady_rms_error_rad"] is None
              else bool(max(a["steady_rms_error_rad"]) < max(b["steady_rms_error_rad"])))
    return {"faster": bool(_never_is_slow(a["rise_time_10pct_s"]) < _never_is_slow(b["rise_time_10pct_s"])),
            "better_rejection": better,
            "lower_mse": bool(a["mse_final"] < b["mse_final"])}


def section6_claims(figures: dict) -> dict:
    """``section6_claims``: other law label -> :func:`section6_claim`, when one run is the Block Control law's."""
    if CLAIMANT not in figures or len(figures) < 2:
        return {}
    return {"section6_claims": {k: section6_claim(figures[CLAIMANT], f) for k, f in figures.items() if k != CLAIMANT}}


def section6_metrics(runs, compared, *, plant, law, design, band, steady_from) -> dict:
    """Figures of this design's numpy run and of each compared design's run, the claims, the gains, the limits."""
    mine, others = section6_labels(law, compared)
    own = _own_run(runs)
    figures = {mine: comparison_figures(own.t, own.error, band=band, steady_from=steady_from)}
    for label, c in zip(others, compared_designs(compared)):
        figures[label] = comparison_figures(c.trajectory.t, c.trajectory.error, band=band, steady_from=steady_from)
    out = {f"{name}_{k}": v for name, figs in figures.items() for k, v in figs.items()}
    out["section6_laws"] = {label: (c.design_name, c.family) for label, c in zip(others, compared_designs(compared))}
    out.update(section6_claims(figures))
    out.update(printed_gain_metrics(design))
    out.update(limit_metrics(runs, compared, plant))
    return out


def section6_plots(runs, compared, out_dir, *, law, qd) -> list[str]:
    """Running MSE (Fig. 9) and joint positions (Fig. 8) of this design's runs and the compared ones."""
    import matplotlib.pyplot as plt

    mine, others = section6_labels(law, compared)
    curves = {f"{mine} ({lab})": tr for lab, tr in runs.items()}
    for label, c in zip(others, compared_designs(compared)):
        curves[f"{label} ({c.design_name}, numpy)"] = c.trajectory
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for lab, tr in curves.items():
        ax.semilogy(tr.t, mse_over_time(tr), label=lab, lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("running MSE (rad²)")
    ax.set_title("Mean squared error (seed 000, Fig. 9)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "mse.png", dpi=110)
    plt.close(fig)
    n = len(qd)
    first = next(iter(runs.values()))
    fig, axs = plt.subplots(n, 1, figsize=(6, 2.0 * n), sharex=True)
    for i in range(n):
        for lab, tr in curves.items():
            axs[i].plot(tr.t, tr.output[:, i], lw=1, label=lab)
        axs[i].axhline(qd[i], color="k", ls="--", lw=0.8, label="reference (seed 000)")
        axs[i].plot(first.t, first.r[:, i], color="0.5", ls=":", lw=0.8, label="command r(t) (ours)")
        axs[i].set_ylabel(f"q{i + 1} (rad)")
    axs[0].legend(fontsize=6)
    axs[-1].set_xlabel("time (s)")
    fig.suptitle("Joint positions (seed 000, Fig. 8)")
    fig.tight_layout()
    fig.savefig(out_dir / "positions_comparison.png", dpi=110)
    plt.close(fig)
    return ["mse.png", "positions_comparison.png"]


def section6_report(sm, *, steady_from, mode, reason) -> list[str]:
    """The claims of Sec. 6 answered from the Block Control side, against each comparison law."""
    claims = sm.get("section6_claims")
    if not claims:
        return printed_gain_report(sm) + limits_report(sm, mode=mode, reason=reason)
    blk = CLAIMANT

    def secs(name):
        v = float(sm[f"{name}_rise_time_10pct_s"])
        return "never" if np.isnan(v) else f"{v:.3g} s"

    def steady(name):
        v = sm[f"{name}_steady_rms_error_rad"]
        return "-" if v is None else _fmt(max(v))

    yes = {True: "yes", False: "**no**", None: "not measured (the run ends before the window)"}
    laws = sm.get("section6_laws", {})
    lines = [
        "### The claims of seed 000 Section 6, checked against each comparison law",
        "",
        f"The paper says the discrete Block Control law ({blk}) tracks faster, rejects ω(t) better and has a lower "
        "MSE than the continuous-time H∞ controller of Chavez-Guzmán et al. 2015; same plant, rate, command and "
        "disturbance here. Faster: reaches 10 % of the initial error to the paper's reference first; better "
        f"rejection: smaller worst steady-state RMS error (t ≥ {steady_from:g} s); lower MSE: the running MSE at "
        "the end (Fig. 9).",
        "",
        "| law | design | rise to 10 % | worst steady RMS (rad) | final running MSE (rad²) | Block Control faster | "
        "better rejection | lower MSE |",
        "|---|---|---|---|---|---|---|---|",
        f"| {blk} | (Block Control) | {secs(blk)} | {steady(blk)} | {_fmt(sm[f'{blk}_mse_final'])} | | | |",
    ]
    for other, c in claims.items():
        design, family = laws.get(other, (other, other))
        lines.append(f"| {other} | {design} | {secs(other)} | {steady(other)} | {_fmt(sm[f'{other}_mse_final'])} | "
                     f"{yes[c['faster']]} | {yes[c['better_rejection']]} | {yes[c['lower_mse']]} |")
    lines += [
        "",
        "hinf_pd_gravity is the law of the cited form (a gravity-compensated H∞ regulator with a strict Lyapunov "
        "certificate, synth/laws/hinf_pd_gravity.py); hinf_continuous is a computed-torque H∞ tracking law "
        "(synth/laws/hinf_continuous.py). Both laws' gains are ours, so the answers hold for them; they "
        "describe the paper's claims and do not fail the build.",
        "",
    ]
    return lines + printed_gain_report(sm) + limits_report(sm, mode=mode, reason=reason)


def ramped_command(q0, qd, ramp, t):
    """r(t) = [q_c, v_c, a_c]: a rest-to-rest quintic from q0 to qd over ``ramp`` s, then qd (the step if 0)."""
    if ramp <= 0.0:
        return np.concatenate([qd, np.zeros(2 * len(qd))])
    s, ds, dds = min_jerk(t / ramp)
    dq = qd - q0
    return np.concatenate([q0 + s * dq, ds / ramp * dq, dds / ramp ** 2 * dq])


def internal_state_peak(law, run) -> list | None:
    """max |z_i| / z_max_i along a run, z replayed with ``law.numpy_step`` on the run's (x, r) (None if nz = 0).

    Shows the windup of the law's integral states (seed 000's e01, e02)
    against the range the family states for them. A run of the numpy
    controller recorded that very z path (:func:`_numpy_z_path`): it is read
    instead of computed a second time.
    """
    if law.nz == 0:
        return None
    zs = _numpy_z_path(law, run)
    if zs is not None:
        peak = np.abs(zs).max(axis=0)
    else:
        z = np.array(law.z0, float)
        peak = np.abs(z)
        for y, r in zip(run.y, run.r):
            _, z = law.numpy_step(y, r, z)
            peak = np.maximum(peak, np.abs(z))
    return (peak / np.asarray(law.z_max, float)).tolist()


def _numpy_z_path(law, run):
    """The run's z record when it is the numpy replay's z path, else None.

    ``variant_metrics`` gets the variants' numpy-controller runs, whose
    record is that path unless a sample held z (the wrapper holds it on
    FAULT and NONFINITE_INPUT; the replay does not). Checked: the record
    starts at z0 exactly and its last step is ``law.numpy_step``'s to the
    bit (a C run's float32 z is not).
    """
    z = run.z
    n = len(run.t)
    if z is None or n == 0 or z.shape != (n + 1, law.nz) or not np.array_equal(z[0], law.z0):
        return None
    if np.any(np.asarray(run.status, dtype=int) & (STATUS_FAULT | STATUS_NONFINITE_INPUT)):
        return None
    _, z_last = law.numpy_step(run.y[n - 1], run.r[n - 1], z[n - 1])
    return z if np.array_equal(np.asarray(z_last, float).reshape(-1), z[n]) else None


def section6_variant_metrics(run, *, plant, law, band, steady_from) -> dict:
    """One variant's figures: speed, rejection, MSE; peak |q|, limit violations, saturation, z windup."""
    lim = joint_limit_figures(run, plant)
    figs = comparison_figures(run.t, run.error, band=band, steady_from=steady_from)
    return {**figs,
            "peak_abs_q_rad": np.abs(run.x[:, :plant.nq]).max(axis=0).tolist(),
            "peak_abs_v_rad_s": np.abs(run.x[:, plant.nq:]).max(axis=0).tolist(),
            "samples_outside_range": lim["position"]["samples_outside"],
            "samples_above_velocity_limit": lim["velocity"]["samples_outside"],
            "saturated_samples": lim["torque"]["saturated_samples"],
            "z_peak_of_range": internal_state_peak(law, run)}


def section6_variants_summary(rows) -> tuple:
    """The variants table: what the start of the Section 6 task does to each setting."""
    lines = ["### Why the Block Control law left the joint range (seed 000 Section 6, our variants)", "",
             "| variant | rise to 10 % (s) | final running MSE (rad²) | worst steady RMS (rad) | peak abs(q) (rad) | "
             "samples outside the range | above the velocity limit | τ saturated | peak abs(z) / its range |",
             "|---|---|---|---|---|---|---|---|---|"]
    summary = {}
    for row in rows:
        name = row["name"] + (f" {row['grid']}" if row["grid"] else "")
        m = row["metrics"]
        if m is None:
            lines.append(f"| {name} | no design: {row['error']} |||||||| ")
            continue
        steady = m["steady_rms_error_rad"]
        zp = m["z_peak_of_range"]
        lines.append(f"| {name} | {_fmt(m['rise_time_10pct_s'], '.3g')} | {_fmt(m['mse_final'])} | "
                     f"{_fmt(max(steady)) if steady else '-'} | {_fmt(m['peak_abs_q_rad'], '.3g')} | "
                     f"{m['samples_outside_range']} | {m['samples_above_velocity_limit']} | {m['saturated_samples']} | "
                     f"{_fmt(max(zp), '.3g') if zp else '-'} |")
        summary[name] = {"samples_outside_range": m["samples_outside_range"],
                         "saturated_samples": m["saturated_samples"]}
    lines += ["", "What the rows show. Seed 000 gives no start state; ours is rest at q = 0, so the bare constant "
              "reference is a step of up to π rad. The law (7)-(18) asks an acceleration w = O(δ⁻²) times the error, "
              "τ saturates at the first samples, the integral states e01, e02 keep integrating the unsaturated "
              "design's error (windup), and the arm overshoots out of its range; at δ = 1 ms the same step is 10× "
              "worse (τ saturated throughout), and neither the printed gains (reading = 'paper') nor smaller L2, L3 "
              "remove it. The ramped command (ours) keeps τ below its limit and the arm in range with the same "
              "steady rejection. Kept as the paper's: the law, δ, γ, L_i, C_i, D_i, the reference and ω(t); changed "
              "(ours): the command's first second.",
              "", "Each row is the design file's [[variants]] row, its numpy implementation in this scenario. The peak "
              "abs(z) is that of the law's integral states e01, e02 (seed 000 eqs. 7, 18) against the range the family "
              "certifies for them (hinf_block z_bound).", ""]
    return summary, lines


def section6(plant, law, design, *, reference, duration, substeps, settle_band, steady_from, reference_ramp,
             compiled, mode, reason):
    """The Section 6 scenario: 3-DOF arm, constant reference, sinusoidal disturbance."""
    n = plant.nq
    if n != len(SECTION6_REFERENCE):
        raise ValueError(f"experiment 'section6' is for the 3-DOF arm of seed 000 Sec. 6 (its reference has "
                         f"{len(SECTION6_REFERENCE)} joints); {plant.name} has {n} joints")
    if reference is not None:
        raise ValueError("experiment 'section6' holds the constant reference printed in seed 000 Sec. 6; "
                         "remove the design file's [reference] table")
    duration = SECTION6_DURATION if duration is None else duration
    qd = SECTION6_REFERENCE.copy()
    x0 = np.zeros(2 * n)
    sim = RobotSimulator(plant, period=law.period, substeps=substeps, disturbance=section6_disturbance,
                         compiled=compiled)
    ramp_note = (f"the law's command r(t) goes from q(0) to the reference along a rest-to-rest quintic over "
                 f"{reference_ramp:g} s, then holds it (the errors, MSE and rise time are to the paper's constant "
                 "reference from t = 0)" if reference_ramp > 0 else
                 "the law's command is the constant reference from t = 0 (a step from q(0) = 0)")
    notes = (
        "Reference [π, 3π/4, 5π/9] rad and disturbance ω(t) = [π cos 2πt, π cos 4πt, π cos 6πt] N m "
        "from seed 000 Section 6.",
        f"Our choices: start at rest at q = 0; {ramp_note}; {duration:g} s; RK4 with {substeps} substeps per "
        f"{law.period * 1e3:g} ms period, zero-order hold; settling band {settle_band:g} rad; "
        f"steady-state window t ≥ {steady_from:g} s.",
        "Comparison: the design named by the design file's compare_with, its numpy implementation run "
        "in this same simulator.",
    )
    return Scenario(
        name="seed 000 Section 6: 3-DOF arm, constant reference, sinusoidal disturbance",
        duration=duration, x0=x0, reference=partial(ramped_command, x0[:n], qd, reference_ramp), simulator=sim,
        desired=partial(_constant, qd), output=partial(_joint_positions, n),
        output_names=tuple(f"{j} (rad)" for j in plant.joint_names),
        disturbance=partial(_numpy_disturbance, section6_disturbance),
        extra_metrics=partial(section6_metrics, plant=plant, law=law, design=design, band=settle_band,
                              steady_from=steady_from),
        extra_plots=partial(section6_plots, law=law, qd=qd),
        extra_report=partial(section6_report, steady_from=steady_from, mode=mode, reason=reason),
        checks=partial(_limit_checks, plant=plant, mode=mode, reason=reason),
        variant_metrics=partial(section6_variant_metrics, plant=plant, law=law, band=settle_band,
                                steady_from=steady_from),
        variants_summary=section6_variants_summary, notes=notes)


def _constant(value, t):
    return value


def _own_run(runs):
    """The run the figures describe: the numpy one, or the only one given (e.g. the measured loop's)."""
    return runs["numpy"] if "numpy" in runs else next(iter(runs.values()))


def _limit_checks(runs, scenario_metrics, *, plant, mode, reason):
    """Joint range, velocity and torque limits of this design's runs (a violation fails the build)."""
    return limit_checks(runs, plant, mode=mode, reason=reason)


def _joint_positions(n, x):
    return x[:n]


# ----------------------------------------------------------------------------
# Section 5: the biped on the walking reference under the printed push


def section5_windows(duration):
    """Label -> (start, end) s: the two push windows of Sec. 5 and the free ones between and after."""
    (a1, b1), (a2, b2) = SECTION5_PUSH_WINDOWS
    return {f"push1_{a1:g}_{b1:g}s": (a1, b1), f"free_{b1:g}_{a2:g}s": (b1, a2),
            f"push2_{a2:g}_{b2:g}s": (a2, b2), f"free_{b2:g}s_end": (b2, duration)}


def section5_metrics(runs, compared, *, plant, design, duration) -> dict:
    """RMS joint error in each push / free window (Sec. 5, Fig. 4) and the printed gains."""
    tr = _own_run(runs)
    out = {}
    for lab, (a, b) in section5_windows(duration).items():
        m = (tr.t >= a) & (tr.t < b)
        if np.any(m):
            out[f"rms_error_{lab}_rad"] = np.sqrt((tr.error[m] ** 2).mean(axis=0)).tolist()
    out.update(printed_gain_metrics(design))
    out.update(limit_metrics(runs, compared, plant))
    return out


def section5_report(sm, *, mode, reason) -> list[str]:
    """The printed gains and the joint-limit table (Section 5)."""
    return printed_gain_report(sm) + limits_report(sm, mode=mode, reason=reason)


def section5_plots(runs, compared, out_dir, *, joint_names) -> list[str]:
    """Positions and references, error, torque and disturbance (seed 000 Figs. 2-6)."""
    import matplotlib.pyplot as plt

    tr = runs["numpy"]
    files = []
    for fname, data, ylabel, title in (
            ("fig2_positions.png", None, "q (rad)", "Positions and references (seed 000, Figs. 2-3)"),
            ("fig4_error.png", tr.error, "e1 (rad)", "Tracking error (seed 000, Fig. 4)"),
            ("fig5_torque.png", tr.u, "τ (N m)", "Input torque (seed 000, Fig. 5)"),
            ("fig6_disturbance.png", tr.disturbance, "f (N m)", "Disturbance (seed 000, Fig. 6)")):
        fig, ax = plt.subplots(figsize=(6, 3.2))
        for i, j in enumerate(joint_names):
            if data is None:
                line, = ax.plot(tr.t, tr.output[:, i], lw=1, label=j)
                ax.plot(tr.t, tr.desired[:, i], ls="--", lw=0.8, color=line.get_color())
            else:
                ax.plot(tr.t, data[:, i], lw=1, label=j)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend(fontsize=6, ncol=3)
        fig.tight_layout()
        fig.savefig(out_dir / fname, dpi=110)
        plt.close(fig)
        files.append(fname)
    return files


def _desired_positions(reference, t):
    return reference.sample(t)[0]


def section5(plant, law, design, *, reference, duration, substeps, compiled, mode, reason):
    """The Section 5 scenario: 6-DOF biped on the design file's walking reference under the printed push."""
    n = plant.nq
    if n != len(SECTION5_DISTURBANCE):
        raise ValueError(f"experiment 'section5' is for the 6-DOF biped of seed 000 Sec. 5 (its disturbance has "
                         f"{len(SECTION5_DISTURBANCE)} entries); {plant.name} has {n} joints")
    if reference is None:
        raise ValueError("experiment 'section5' tracks the design file's reference: add "
                         '[reference] kind = "walking" (with its duration) to the design file')
    duration = reference.duration if duration is None else duration
    if duration > reference.duration:
        raise OptionError(f"experiment 'seed000': option 'duration' = {duration:g} s is longer than the "
                          f"reference ({reference.duration:g} s); lengthen the [reference] duration", "duration")
    sim = RobotSimulator(plant, period=law.period, substeps=substeps, disturbance=section5_disturbance,
                         compiled=compiled)
    q0 = reference.sample(0.0)[0]
    notes = tuple(reference.notes) + (
        "Disturbance f = [0.1 0.2 0.3 0.3 0.2 0.1] N m on 0-5 s and 10-15 s, zero otherwise (seed 000 Section 5).",
        f"Our choices: start at rest on the reference's first point; {duration:g} s; RK4 with {substeps} "
        f"substeps per {law.period * 1e3:g} ms period, zero-order hold.",
    )
    return Scenario(
        name="seed 000 Section 5: 6-DOF biped tracking joint references under a push",
        duration=duration, x0=np.concatenate([q0, np.zeros(n)]), reference=reference.r, simulator=sim,
        desired=partial(_desired_positions, reference), output=partial(_joint_positions, n),
        reference_many=reference.r_many, desired_many=reference.q_many,
        output_names=tuple(f"{j} (rad)" for j in plant.joint_names),
        disturbance=partial(_numpy_disturbance, section5_disturbance),
        extra_metrics=partial(section5_metrics, plant=plant, design=design, duration=duration),
        extra_plots=partial(section5_plots, joint_names=tuple(plant.joint_names)),
        extra_report=partial(section5_report, mode=mode, reason=reason),
        checks=partial(_limit_checks, plant=plant, mode=mode, reason=reason), notes=notes)


# ----------------------------------------------------------------------------


def make(plant, law, design, *, reference, **options) -> Scenario:
    """Build a seed 000 scenario.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    law : synth.law.Law
    design : object
        The law's design (its printed gains are reported when it is a
        hinf_block design).
    reference : synth.references.JointTrajectory or None
        Section 5: the design file's walking reference (required);
        Section 6: None (the constant reference is the paper's).
    **options
        See :data:`OPTIONS`.

    Raises
    ------
    synth.options.OptionError
        Unknown or bad option, or a Section 6 option given for Section 5.
    ValueError
        The plant or the reference does not fit the experiment.
    """
    opt = OPTIONS.validate(options)
    opt["mode"], opt["reason"] = limit_mode(opt, "experiment 'seed000'")
    experiment = opt.pop("experiment")
    if experiment == "section5":
        given = sorted(set(options) & set(SECTION6_ONLY))
        if given:
            raise OptionError(f"experiment 'seed000': option(s) {given} are for experiment 'section6' only",
                              given[0])
        for k in SECTION6_ONLY:
            opt.pop(k)
        return section5(plant, law, design, reference=reference, **opt)
    return section6(plant, law, design, reference=reference, **opt)
