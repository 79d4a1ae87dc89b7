"""Plots (matplotlib, Agg) and report.md of a design's build."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..scenarios.base import check_status  # noqa: E402

# a legend placed "best" tests every drawn point against every spot: seconds a figure on a 50 s run; the
# reports' legends go top right (the scenarios' plots run in the same process, after this import)
matplotlib.rcParams["legend.loc"] = "upper right"


#: a figure 1000 pixels wide shows no more: longer series are drawn as their
#: min/max envelope over this many buckets (every peak kept), which makes a
#: 50 s run at 1 kHz a few times faster to draw
MAX_PLOT_POINTS = 4000


def _fmt_bound(v):
    return "-" if v is None else f"{v:.3g}"


def _fmt_where(b):
    if b.get("at_sample") is None:
        return ""
    return (f" (sample {b['at_sample']}, u[{b['output']}]: {b['err_at_worst']:.3g} against "
            f"{b['bound_at_worst']:.3g})")


def envelope(t, y, max_points: int = MAX_PLOT_POINTS):
    """``(t, y)`` reduced to the min and the max of each of ``max_points / 2`` buckets, in time order.

    A series of at most ``max_points`` samples is returned as it is.
    """
    t, y = np.asarray(t), np.asarray(y)
    if t.size <= max_points:
        return t, y
    buckets = max_points // 2
    edges = np.linspace(0, t.size, buckets + 1).astype(int)
    idx = []
    for a, b in zip(edges[:-1], edges[1:]):
        lo, hi = a + int(np.argmin(y[a:b])), a + int(np.argmax(y[a:b]))
        idx.extend(sorted((lo, hi)))
    idx = np.array(idx)
    return t[idx], y[idx]


def _plot(ax, t, y, *args, **kwargs):
    ax.plot(*envelope(t, y), *args, **kwargs)


def _outputs_figure(trajs: dict, path: Path, *, output_names, title: str) -> None:
    """Each output against its desired value, and the tracking error, for every run."""
    first = next(iter(trajs.values()))
    ny = first.output.shape[1]
    fig, axes = plt.subplots(ny, 2, figsize=(10, 2.2 * ny), squeeze=False, sharex=True)
    for i in range(ny):
        ax, ae = axes[i]
        _plot(ax, first.t, first.desired[:, i], "k--", lw=1, label="desired")
        for label, tr in trajs.items():
            _plot(ax, tr.t, tr.output[:, i], lw=1, label=label)
            _plot(ae, tr.t, tr.error[:, i], lw=1, label=label)
        ax.set_ylabel(output_names[i] if i < len(output_names) else f"y{i}", fontsize=8)
        ae.set_ylabel("error", fontsize=8)
    axes[0][0].legend(fontsize=7)
    axes[0][0].set_title(title, fontsize=9)
    axes[0][1].set_title("tracking error (desired - output)", fontsize=9)
    axes[-1][0].set_xlabel("t (s)")
    axes[-1][1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _inputs_figure(trajs: dict, path: Path, *, u_names, u_max, title: str) -> None:
    """Each input of every run, with its limits dotted."""
    nu = next(iter(trajs.values())).u.shape[1]
    fig, axes = plt.subplots(nu, 1, figsize=(7, 1.9 * nu), squeeze=False, sharex=True)
    for i in range(nu):
        ax = axes[i][0]
        for label, tr in trajs.items():
            _plot(ax, tr.t, tr.u[:, i], lw=1, label=label)
        ax.axhline(u_max[i], color="r", lw=0.6, ls=":")
        ax.axhline(-u_max[i], color="r", lw=0.6, ls=":")
        ax.set_ylabel(u_names[i] if i < len(u_names) else f"u{i}", fontsize=8)
    axes[0][0].legend(fontsize=7)
    axes[0][0].set_title(title, fontsize=9)
    axes[-1][0].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_tracking(trajs: dict, out_dir: Path, *, output_names, u_names, u_max, title: str) -> list[str]:
    """Output vs desired, error, and inputs with their limits, for each run."""
    _outputs_figure(trajs, out_dir / "tracking.png", output_names=output_names, title=f"{title}: output vs desired")
    _inputs_figure(trajs, out_dir / "inputs.png", u_names=u_names, u_max=u_max,
                   title=f"{title}: control input (limits dotted)")
    files = ["tracking.png", "inputs.png"]
    first = next(iter(trajs.values()))
    if first.disturbance.size and np.any(first.disturbance != 0):
        fig, ax = plt.subplots(figsize=(7, 2.5))
        for j in range(first.disturbance.shape[1]):
            _plot(ax, first.t, first.disturbance[:, j], lw=1)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("disturbance")
        ax.set_title(f"{title}: disturbance applied to the plant", fontsize=9)
        fig.tight_layout()
        fig.savefig(out_dir / "disturbance.png", dpi=100)
        plt.close(fig)
        files.append("disturbance.png")
    return files


def plot_measured_loop(trajs: dict, out_dir: Path, *, output_names, u_names, u_max, title: str) -> list[str]:
    """The ideal-state run beside the measured loop: outputs and errors, then the applied inputs."""
    _outputs_figure(trajs, out_dir / "measured_loop.png", output_names=output_names,
                    title=f"{title}: ideal state vs measured loop")
    _inputs_figure(trajs, out_dir / "measured_inputs.png", u_names=u_names, u_max=u_max,
                   title=f"{title}: torque applied (measured loop: from duty and direction, at the board's latency)")
    return ["measured_loop.png", "measured_inputs.png"]


#: the words a report and summary.md put on a build that verified less than the design and the statement ask
SHORT_RUN = "short run: not a full verification"
#: the words a build gets only when every part of its statement ran at full length (issue 29)
FULL_VERIFICATION = "Full verification"
#: a length this close to the asked one (relative) is the asked one: a window of n periods against a run of
#: n periods differs by the rounding of n x T only
SAME_LENGTH_REL = 1e-6


def _shorter(got: float, asked: float) -> bool:
    return got < asked * (1 - SAME_LENGTH_REL)


def verification_scope(*, command: str, run_s: float | None, design_run_s: float | None, campaign: dict,
                       full_campaign_run_s: float | None, firmware_loop) -> dict:
    """What a build verified against what the design and the campaign's statement ask (metrics ``scope``).

    A build is a full verification only when every part of its statement ran at full length: the
    design's whole run, the campaign with its statement's N runs of the full campaign's length, and
    (a design with a board) firmware in the loop over the whole run. Anything less is "short", with a
    sentence per part left out or cut short; a design without a campaign is short ("no campaign"), never
    full (issue 29).

    Parameters
    ----------
    command : str
        The command that wrote the build (``synth-build --duration 0.5 designs/x.toml``, ``make synth``).
    run_s, design_run_s : float or None
        This build's run length and the design file's own (None: no closed-loop run, the full campaign's page).
    campaign : dict
        ``metrics["campaign"]`` (verify.campaigns.campaign.summarize): ``runs``, ``required_runs`` (the statement's
        N = ceil(ln(1/delta) / ln(1/(1 - epsilon))), 1375 for the defaults), ``duration_s``.
    full_campaign_run_s : float or None
        The run length of the full campaign (``[campaign] duration``, else the design's run).
    firmware_loop : dict, str or None
        ``metrics["firmware_in_the_loop"]``: its ``window_s`` against the design's run; ``applies`` False for a
        design without a board (not part of its statement); a string when it was skipped (no target build);
        None where the page runs no firmware (the full campaign's page).

    Returns
    -------
    dict
        The figures, ``short`` (True unless every part ran at full length) and ``shortfalls`` (a sentence each).
    """
    shortfalls = []
    if run_s is None:
        shortfalls.append("this page holds the campaign alone: the design's own run and firmware in the loop are "
                          "its build's (`make synth`, `make fil`)")
    elif design_run_s is not None and _shorter(run_s, design_run_s):
        shortfalls.append(f"the run is {run_s:g} s of the design's {design_run_s:g} s")
    camp = {"applies": bool(campaign.get("applies"))}
    if camp["applies"]:
        camp.update(runs=campaign["runs"], required_runs=campaign["required_runs"], run_s=campaign["duration_s"],
                    full_run_s=full_campaign_run_s, epsilon=campaign["epsilon"], delta=campaign["delta"])
        if camp["runs"] < camp["required_runs"]:
            shortfalls.append(f"the campaign has {camp['runs']} of the {camp['required_runs']} runs its statement "
                              f"needs")
        if full_campaign_run_s is not None and _shorter(camp["run_s"], full_campaign_run_s):
            shortfalls.append(f"each campaign run is {camp['run_s']:g} s of the full campaign's "
                              f"{full_campaign_run_s:g} s")
    else:
        camp["reason"] = campaign.get("reason", "not run")
        shortfalls.append(f"no campaign ({camp['reason']}): no robustness statement")
    fil = {"applies": run_s is not None}
    if isinstance(firmware_loop, dict) and firmware_loop.get("applies") is False:
        fil = {"applies": False, "reason": firmware_loop.get("reason", "no board")}
    elif isinstance(firmware_loop, dict):
        fil["run_s"] = firmware_loop.get("window_s")
        fil["full_run_s"] = design_run_s
        if fil["run_s"] is None:
            shortfalls.append("firmware in the loop did not run: " + "; ".join(firmware_loop.get("failures", [])))
        elif design_run_s is not None and _shorter(fil["run_s"], design_run_s):
            shortfalls.append(f"firmware in the loop ran {fil['run_s']:g} s of the design's {design_run_s:g} s "
                              "(`make fil` runs all of it)")
    elif isinstance(firmware_loop, str):
        fil["reason"] = firmware_loop
        shortfalls.append(f"no firmware in the loop ({firmware_loop})")
    return {"command": command, "run_s": run_s, "design_run_s": design_run_s, "campaign": camp,
            "firmware_loop": fil, "short": bool(shortfalls), "shortfalls": shortfalls}


def scope_lines(scope: dict) -> list[str]:
    """The top of report.md: the command, the run, the campaign and firmware in the loop against what is asked."""
    c = scope["campaign"]
    rows = []
    if scope["run_s"] is not None:
        rows.append(f"| run length | {scope['run_s']:g} s | {scope['design_run_s']:g} s (the design file's) |")
    if c["applies"]:
        full = f" of {c['full_run_s']:g} s" if c.get("full_run_s") is not None else ""
        rows.append(f"| robustness campaign | {c['runs']} runs of {c['run_s']:g} s | {c['required_runs']} runs{full} "
                    f"(the statement at ε = {c['epsilon']:g}, δ = {c['delta']:g}: N = ⌈ln(1/δ) / ln(1/(1 − ε))⌉) |")
    else:
        rows.append(f"| robustness campaign | no campaign: {c['reason']} | a `[campaign]` table and its statement's "
                    "N runs |")
    f = scope.get("firmware_loop") or {}
    if f.get("applies") and f.get("run_s") is not None:
        rows.append(f"| firmware in the loop | {f['run_s']:g} s | {f['full_run_s']:g} s (the design's run; "
                    "`make fil`) |")
    elif f.get("applies"):
        rows.append(f"| firmware in the loop | did not run{': ' + f['reason'] if f.get('reason') else ''} | the "
                    "design's run |")
    elif "reason" in f:
        rows.append(f"| firmware in the loop | not part of this design: {f['reason']} | - |")
    verdict = (f"**{SHORT_RUN}**: " + "; ".join(scope["shortfalls"]) + "." if scope["short"] else
               f"**{FULL_VERIFICATION}**: the design's whole run, every run the campaign's statement needs at its "
               "full length, and firmware in the loop over the whole run.")
    return ["## What this build verified", "",
            f"Written by `{scope['command']}`. Every figure in this report is of the runs of that build.", "",
            "| | this build | asked |", "|---|---|---|", *rows, "", verdict, ""]


def measured_loop_lines(m: dict, ideal: dict) -> list[str]:
    """The measured-loop section of report.md from ``metrics["measured_loop"]`` and the ideal C run's tracking."""
    lines = ["## Measured loop (the loop that runs on the board)", ""]
    if not m.get("applies"):
        return lines + [f"No board layer: {m.get('reason')}.", ""]
    b = m["board"]
    lines += ["The host build's `fw_step` in the loop: the simulated joint angles become 12-bit ADC counts "
              "(calibration, rounding), the board converts them back, checks their range, estimates the "
              "velocity, makes r(k) itself, runs the law and turns the torque into PWM duty and a direction "
              "bit; the torque reaches the plant when the board writes it: "
              + (f"{1e3 * m['output_latency']['latency_s']:.4g} ms after the sample "
                 f"(`output_timing = \"{m['output_latency']['output_timing']}\"`: {m['output_latency']['source']})."
                 if m.get("output_latency") else "a period late (the next tick).")
              + " Board readiness is at the top of this report.", ""]
    lines += [f"- {n}" for n in m.get("notes", [])] + [""]
    lines += ["| joint | ADC | PWM | direction (INA) | enable (EN/DIAG) | counts at q_min / q_max | rad per count | "
              "N m per unit duty |", "|---|---|---|---|---|---|---|---|"]
    adc = b["adc"]
    for i, row in enumerate(b["pin_map"]):
        lines.append(f"| {row['joint']} | {row['adc']} | {row['pwm']} | {row['dir']} | {row['enable']} | "
                     f"{adc['counts_at_min'][i]} / {adc['counts_at_max'][i]} | {adc['rad_per_count'][i]:.4g} | "
                     f"{b['actuator_constant'][i]:.4g} |")
    tm = m["tracking"]
    lines += ["", "| run | RMS error | max error | control energy ∫u² dt | saturated samples |",
              "|---|---|---|---|---|",
              f"| ideal state (generated C) | {_fmt_list(ideal['rms_error'])} | {_fmt_list(ideal['max_abs_error'])} | "
              f"{_fmt_list(ideal['control_energy'])} | {ideal['saturated_samples']} / {ideal['samples']} |",
              f"| measured loop | {_fmt_list(tm['rms_error'])} | {_fmt_list(tm['max_abs_error'])} | "
              f"{_fmt_list(tm['control_energy'])} | {tm['saturated_samples']} / {tm['samples']} |", ""]
    ve = m["velocity_estimate"]
    ref = m["reference"]
    d = m["difference_from_ideal"]
    lines += [f"- Largest output difference from the ideal-state run {d['max_output_diff']:.3g}, input difference "
              f"{d['max_u_diff']:.3g}; RMS error ratio measured / ideal {_fmt_list(m['rms_error_ratio_to_ideal'])}.",
              f"- Velocity estimate: RMS error {_fmt_list(ve['rms_error'])}, max {_fmt_list(ve['max_abs_error'])} "
              f"(rad/s or m/s).",
              f"- r(k) on the board ({b['reference']['kind']}"
              + (f", {b['reference']['storage']}, {b['reference']['stored_rows']} rows, "
                 f"{b['reference']['table_bytes']} bytes of flash" if b['reference']['kind'] == "table" else "")
              + f"): worst error {ref['max_error_over_tolerance']:.3g} of its tolerance ({ref['tolerance_rule']}).",
              f"- Sensor-fault samples {m['sensor_fault_samples']}, drivers-off samples {m['drivers_off_samples']}"
              + (f" (from sample {m['first_drivers_off']['sample']}, t = {m['first_drivers_off']['t']:.4g} s: "
                 f"{m['first_drivers_off']['reason']})" if m.get("first_drivers_off") else "") + ".",
              ""]
    gated = "gate the build" if m["gated"] else ("are **reported only**: the design file sets [board] measured_loop "
                                                 "= \"report\" (see its reason there)")
    lines += [f"Its checks {gated}:", "", "| check | result | figures |", "|---|---|---|"]
    for c in m["checks"]:
        # a failed gating check fails the build; what an installed report shows failed is reported only
        result = check_result(c) if check_status(c) != "fail" else (
            "**FAIL**" if m["gated"] or c["name"] == "board_reference" else "fails (reported, not gated)")
        lines.append(f"| {c['name']} | {result} | {_escape(c['figures'])} |")
    return lines + [""]


def _first(traj, k: int):
    """``traj`` over its first ``k`` samples (itself when it has no more)."""
    if len(traj.t) <= k:
        return traj
    from ..loops.closed_loop import Trajectory

    return Trajectory(t=traj.t[:k], x=traj.x[:k + 1], y=traj.y[:k], r=traj.r[:k], u=traj.u[:k],
                      status=traj.status[:k], desired=traj.desired[:k], output=traj.output[:k],
                      disturbance=traj.disturbance[:k], period=traj.period,
                      z=None if traj.z is None else traj.z[:k + 1])


def plot_firmware_loop(fil_run, out_dir: Path, *, output_names, u_names, u_max, title: str) -> list[str]:
    """The firmware-in-the-loop run beside the host run it is compared with: outputs and errors, then torques."""
    # the FIL run may have stopped early: the host run over the same samples
    trajs = {"host loop (fw_step, host build)": _first(fil_run.host, len(fil_run.trajectory.t)),
             "firmware in the loop (the image)": fil_run.trajectory}
    _outputs_figure(trajs, out_dir / "firmware_loop.png", output_names=output_names,
                    title=f"{title}: host loop vs firmware in the loop")
    _inputs_figure(trajs, out_dir / "firmware_inputs.png", u_names=u_names, u_max=u_max,
                   title=f"{title}: torque from the pins (FIL) and from the host loop's duty")
    return ["firmware_loop.png", "firmware_inputs.png"]


def firmware_loop_lines(m) -> list[str]:
    """The firmware-in-the-loop section of report.md from ``metrics["firmware_in_the_loop"]``."""
    lines = ["### Firmware in the loop (the whole image against the plant, verify.board.firmware_loop)", ""]
    if not isinstance(m, dict):
        return lines + [f"Firmware in the loop: {m}.", ""]
    if not m.get("pass", False) and "samples_run" not in m:
        return lines + [f"**FAIL**: {'; '.join(m.get('failures', []))}.", ""]
    w, share, cyc = m["worst"], m["period_share_pct"], m["cycles_per_step"]
    cm = m["cost_model"]
    lines += ["The linked ELF runs from its reset vector in the emulated TM4C1294 (clock setup, board init, "
              "SysTick interrupt, WFI, watchdog), its ADC inputs the potentiometer counts of the simulated "
              "angles, its PWM, direction and enable pins read back as the torque over each period; compared "
              "with the host loop of the same board layer (`fw_step` on the host, the duty the pins carry).", "",
              "| figure | value |", "|---|---|",
              f"| result | **{'pass' if m['pass'] else 'FAIL'}** |",
              f"| periods run | {m['samples_run']} of {m['samples']} ({m.get('window_s', float('nan')):.3g} s) |",
              f"| largest angle difference FIL - host | {m['max_output_diff']:.3g} rad at t = {w['t']:.4g} s, "
              f"{w['output']} (tolerance {m['tolerance']:.3g} rad: {m['tolerance_rule']}) |",
              f"| largest torque difference | {m['max_torque_diff']:.3g} N m = {m['max_torque_diff_pwm_counts']:.3g} "
              f"PWM counts at t = {m['worst_torque']['t']:.4g} s ({m['worst_torque']['output']}); "
              f"{m['torque_samples_differing']} samples differ |",
              f"| share of the period per step (tick to exception return) | max {share['max']:.3g} %, mean "
              f"{share['mean']:.3g} % ({cyc['max']:.0f} / {cyc['mean']:.0f} cycles of {m['period_cycles']:.0f}) |",
              f"| the image's own longest step (SysTick count) | {m['step_cycles_max_firmware']} cycles |",
              f"| overruns (the image's counter) / missed ticks | {m['overruns']} / {m['missed_ticks']} |",
              f"| watchdog resets / kicks | {m['watchdog_resets']} / {m['watchdog_kicks']} |",
              f"| loop steps of the image / fault word | {m['firmware_steps']} / {m['fw_fault']:#010x} |",
              f"| emulation | {m['emulation_s']:.3g} s, {m['emulation_us_per_step']:.0f} us per period |", "",
              f"Instruction clock: {cm['cycles_per_instruction']:g} cycles per instruction + "
              f"{cm['cycles_per_taken_branch']:g} per taken branch ({cm['source']}), exception entry and return "
              "and the ADC conversions added.", ""]
    if m.get("difference_from_measured_loop"):
        d = m["difference_from_measured_loop"]
        lines += [f"Against the measured loop above: max |q_FIL - q_measured| = {d['max_abs_q_diff']:.3g} rad "
                  f"({d['note']}).", ""]
    if m["failures"]:
        lines += ["Failures: " + "; ".join(m["failures"]) + ".", ""]
    return lines


def campaign_lines(m: dict, *, full_command: str = "make campaign") -> list[str]:
    """The robustness-campaign section of report.md from ``metrics["campaign"]`` (verify.campaigns.campaign)."""
    lines = ["### Robustness campaign (verify.campaigns.campaign, on Dask)", ""]
    if not m.get("applies", False):
        return lines + [f"No campaign: {m.get('reason', 'not run')}.", ""]
    sp = m["spreads"]
    pct = m["rms_error_percentiles"]
    robot = "saturated" not in m["outside_runs"]  # the cart-table's runs count saturation instead
    kind = ("short campaign (`[campaign] short_runs` of `short_duration`, run by every build)" if m.get("short")
            else "full campaign")
    drawn = (f"every link's mass, centre-of-mass offset and inertia drawn off the model by up to ±{100 * sp['mass']:g} %, "
             f"±{100 * sp['com']:g} %, ±{100 * sp['inertia']:g} %" if (sp["mass"] or sp["inertia"]) else
             f"the CoM height drawn off the model by up to ±{100 * sp['com']:g} %")
    lines += [f"The {kind}: {m['runs']} runs of {m['duration_s']:g} s ({m['samples_per_run']} samples), each with "
              f"{drawn} (uniform, independent, seed {m['seed']}), reading noise {m['noise']:g} {m['noise_unit']}; "
              f"{m['loop']}. "
              + (f"The full campaign ({m['required_runs']} runs: ε = {m['epsilon']:g}, δ = {m['delta']:g}) is "
                 f"`{full_command}`." if m.get("short") else ""), "",
              f"**{m['statement']}.**", "",
              "| figure | value |", "|---|---|",
              f"| runs passed | {m['runs'] - m['failures']} of {m['runs']} |",
              f"| the model's own plant, no noise, in the same loop | {_nominal(m['nominal'])} |",
              f"| stable (finite, final error below {m['stable_error']:g}) | {100 * m['stable_fraction']:.1f} % |",
              (f"| inside joint ranges and actuator limits | {100 * m['within_limits_fraction']:.1f} % (runs "
               f"outside: {', '.join(f'{k} {v}' for k, v in m['outside_runs'].items())}) |" if robot else
               f"| u within its limits unsaturated (the plant has no joints) | "
               f"{100 * m['within_limits_fraction']:.1f} % |"),
              *([f"| runs with the drivers off (sensor fault) | {m['drivers_off_runs']} |"] if robot else []),
              f"| RMS tracking error: median / 90 % / 99 % / worst | {_cell(pct['50'])} / {_cell(pct['90'])} / "
              f"{_cell(pct['99'])} / {_cell(m['worst_rms_error'])} |",
              f"| worst run | #{m['worst_run']['index']} (factors {_fmt_list(m['worst_run']['factors'], '{:.3f}')}) |",
              f"| one-sided bound on the failure probability (confidence 1 - {m['delta']:g}) | "
              f"{m['failure_probability_bound']:.3g} |",
              f"| speed | {m['wall_s']:.3g} s on {m['cores']} core(s): "
              f"{_cell(m['runs_per_second_per_core'])} runs per second per core |"]
    c = m.get("certificate", {})
    if c.get("applies"):
        mp = c["min_margin_percentiles"]
        lines += [f"| certificate: runs outside the proof (margin < 0 at some sample) | {c['runs_outside']} of "
                  f"{m['runs']} (the same runs as the status bit: {'yes' if c['same_runs'] else 'NO'}) |",
                  f"| certificate: smallest margin of a run, 1 % / 10 % / 50 % | {_cell(mp['1'])} / {_cell(mp['10'])} "
                  f"/ {_cell(mp['50'])} |"]
    r = m.get("replay", {})
    if r.get("text"):
        lines += [f"| worst run replayed | {r['text']} |"]
    lines += [""]
    return lines


def _nominal(n: dict) -> str:
    if n["passed"]:
        return f"passes (RMS error {n['rms_error']:.3g})"
    why = [w for w, bad in (("unstable or not tracking", not n["stable"]), ("leaves its limits", not n["within_limits"]),
                            (f"drivers off in {n['drivers_off_samples']} samples", n["drivers_off_samples"] > 0)) if bad]
    return "**fails** too (" + ", ".join(why) + "): see the measured loop above"


def campaign_title(results: list) -> str:
    """How many runs, how many failed and why (the failed runs by reason, verify.campaigns.campaign.failure_reasons)."""
    from ..campaigns.campaign_table import failure_reasons

    reasons = failure_reasons(results)
    failed = sum(reasons.values())
    if not failed:
        return f"{len(results)} runs, all passed"
    return (f"{len(results)} runs, {failed} failed: "
            + ", ".join(f"{v} {k}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])))


def plot_campaign(results: list, worst, nominal, out_dir: Path, *, output_names, title: str,
                  stable_error: float | None = None) -> list[str]:
    """Histograms of the runs' final error (with ``stable_error``), RMS error (and smallest certificate
    margin), and the worst run beside the nominal."""
    import textwrap

    import matplotlib.pyplot as plt

    rms = np.array([r["rms_error"] for r in results], float)
    final = np.array([r["final_max_error"] for r in results], float)
    margins = np.array([r.get("min_margin") if r.get("min_margin") is not None else np.nan for r in results], float)
    has_margin = np.isfinite(margins).any()
    cols = 3 if has_margin else 2
    fig, axes = plt.subplots(1, cols, figsize=(5 * cols, 3.8), squeeze=False)
    ax = axes[0, 0]
    ax.hist(final[np.isfinite(final)], bins=30, color="C2")
    if stable_error is not None:
        ax.axvline(stable_error, color="r", lw=1.2, label=f"stable_error = {stable_error:g}")
        ax.legend(fontsize=8)
    ax.set_xlabel("largest error over the last part of a run")
    ax.set_ylabel("runs")
    ax.set_title("a run is stable below stable_error", fontsize=9)
    ax = axes[0, 1]
    ax.hist(rms[np.isfinite(rms)], bins=30, color="C0")
    ax.set_xlabel("RMS tracking error of a run (worst output)")
    ax.set_ylabel("runs")
    ax.set_title(f"not shown: {int((~np.isfinite(rms)).sum())} runs whose state became non-finite", fontsize=9)
    if has_margin:
        ax = axes[0, 2]
        ax.hist(margins[np.isfinite(margins)], bins=30, color="C1")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel("smallest certificate margin of a run")
        ax.set_title("margin < 0: outside the proof")
    fig.suptitle("\n".join(textwrap.wrap(f"{title}: campaign of {campaign_title(results)}", 110)), fontsize=10)
    fig.tight_layout()
    fig.savefig(out_dir / "campaign_histograms.png", dpi=110)
    plt.close(fig)
    names = ["campaign_histograms.png"]
    if worst is not None:
        # the nominal run over the campaign's run length (a short campaign's runs are a window of the run)
        trajs = ({"nominal plant (measured loop)": _first(nominal, len(worst.t)), "worst run of the campaign": worst}
                 if nominal is not None else {"worst run of the campaign": worst})
        _outputs_figure(trajs, out_dir / "campaign_worst.png", output_names=output_names,
                        title=f"{title}: the campaign's worst run")
        names.append("campaign_worst.png")
    return names


def _fmt_list(values, fmt="{:.3g}"):
    return ", ".join(fmt.format(v) for v in values)


def _cell(v) -> str:
    """A value as words a person reads in a markdown cell: never JSON (issue 23), bars and newlines escaped."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if v is None:
        return "-"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_cell(x)}" for k, x in v.items()) if v else "none"
    if isinstance(v, (list, tuple)):
        if not v:
            return "none"
        return ("; " if any(isinstance(x, (dict, list, tuple)) for x in v) else ", ").join(_cell(x) for x in v)
    return _escape(str(v))


def _escape(text: str) -> str:
    """Text safe in a markdown cell: |du|, ||v|| would end the cell; a newline would end the row."""
    return text.replace("|", "\\|").replace("\n", " ")


def _is_leaf(v) -> bool:
    """A value one cell shows: a number, a word, or a list of them."""
    return not isinstance(v, (dict, list, tuple)) or (
        isinstance(v, (list, tuple)) and not any(isinstance(x, (dict, list, tuple)) for x in v))


def _flatten(v, prefix: str = "") -> list[tuple[str, object]]:
    """``(dotted key, value)`` rows of a nested dict, dotted as metrics.json's keys; lists stay one value."""
    if isinstance(v, dict) and v:
        rows = []
        for k, x in v.items():
            rows += _flatten(x, f"{prefix}.{k}" if prefix else str(k))
        return rows
    return [(prefix, v)]


def _table(head: list[str], rows: list[list]) -> list[str]:
    return (["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            + ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows])


def nested_lines(name: str, value) -> list[str]:
    """A nested figure of metrics.json as its own small table (issue 23: no JSON in a report's cells).

    A dict of runs, joints or cases whose entries share their keys becomes one table with a column per
    entry and a row per (dotted) key; a list of records a table with a row per record; anything else a
    table of dotted key and value. The full data stays in metrics.json under the same keys.
    """
    lines = [f"**{name}**", ""]
    if isinstance(value, (list, tuple)) and value and all(isinstance(x, dict) for x in value):
        keys = list(dict.fromkeys(k for x in value for k in x))
        return lines + _table(keys, [[x.get(k, "") for k in keys] for x in value]) + [""]
    if isinstance(value, dict) and len(value) > 1 and all(isinstance(x, dict) and x for x in value.values()):
        flat = {col: dict(_flatten(x)) for col, x in value.items()}
        keys = list(dict.fromkeys(k for f in flat.values() for k in f))
        shared = sum(all(k in f for f in flat.values()) for k in keys)
        if shared >= len(keys) / 2:  # mostly the same figures per entry: one column each
            return lines + _table(["figure", *map(str, value)],
                                  [[k, *[f.get(k, "") for f in flat.values()]] for k in keys]) + [""]
    return lines + _table(["figure", "value"], [[k, v] for k, v in _flatten(value)]) + [""]


def figures_lines(title: str, figures: dict) -> list[str]:
    """A section of figures: one table of the plain ones, then a small table per nested one."""
    plain = [[k, v] for k, v in figures.items() if _is_leaf(v)]
    lines = [title, ""]
    if plain:
        lines += _table(["figure", "value"], plain) + [""]
    for k, v in figures.items():
        if not _is_leaf(v):
            lines += nested_lines(k, v)
    return lines


def check_result(c: dict) -> str:
    """The result cell of a check: pass, **FAIL** or "not applicable" (which is no pass, issue 23)."""
    status = check_status(c)
    return {"pass": "pass", "fail": "**FAIL**"}.get(status, status)


def checks_lines(checks: list) -> list[str]:
    """The verification checks as a markdown table (every applicable one passed in an installed build)."""
    counts = {s: sum(check_status(c) == s for c in checks) for s in ("pass", "fail", "not applicable")}
    lines = ["## Verification", "",
             "Every check below that applies gates the build: had one failed, this build would not have been "
             "installed. A check that does not apply to this design says why; it is not counted as a pass.", "",
             f"{counts['pass']} passed, {counts['fail']} failed, {counts['not applicable']} not applicable.", "",
             "| check | result | figures |", "|---|---|---|"]
    for c in checks:
        lines.append(f"| {c['name']} | {check_result(c)} | {_escape(c['figures'])} |")
    return lines + [""]


def variants_lines(rows: list) -> list[str]:
    """The variants of a design file as one markdown table: our figures beside the paper's."""
    if not rows:
        return []
    mkeys = sorted({k for r in rows if r["metrics"] for k, v in r["metrics"].items()
                    if isinstance(v, (int, float, bool)) and not isinstance(v, list)})
    pkeys = sorted({k for r in rows for k in r["paper"]})
    gkeys = sorted({k for r in rows for k in r["grid"]})
    head = ["variant"] + gkeys + mkeys + [f"paper {k}" for k in pkeys]
    lines = ["### Variants", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["name"]] + [_cell(r["grid"].get(k, "")) for k in gkeys]
        if r["error"]:
            cells += [f"no design: {r['error'][:80]}"] + [""] * (len(mkeys) - 1)
        else:
            cells += [_cell(r["metrics"].get(k, "")) for k in mkeys]
        cells += [_cell(r["paper"].get(k, "")) for k in pkeys]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def write_report(out_dir: Path, *, name: str, title: str, design, law, scenario, metrics: dict,
                 plots: list[str], variant_lines: list[str] = ()) -> None:
    """Write ``report.md``: design, law, verification, closed-loop results, variants, generated code."""
    from ..checks.readiness import verdict_lines
    from .premises import premises_lines
    from .verdict import assumption_lines

    m = metrics
    lines = [f"# {name}: {title}", ""]
    if m.get("scope"):
        lines += scope_lines(m["scope"])
    if m.get("board_readiness"):
        lines += verdict_lines(m["board_readiness"])
    lines += assumption_lines(m.get("board_assumptions"))
    lines += [f"Law: {law.source}.", ""]
    lines += ["## Design", ""] + list(design.report_lines()) + [""]
    lines += checks_lines(m["checks"])
    lines += premises_lines(m.get("certificate_premises"))
    lines += ["## Experiment", "", f"Scenario: {scenario.name}, {scenario.duration:g} s, "
              f"controller at {1 / law.period:g} Hz.", ""]
    lines += [f"- {n}" for n in scenario.notes] + [""]
    lines += ["## Closed loop", "",
              "Runs of the same scenario: the law's independent numpy implementation (Pinocchio, the paper's "
              "equations), the generated float32 C (host build) in the loop"
              + (f", and the compared design `{m['compared_with']}` (its numpy implementation)"
                 if m.get("compared_with") else "") + ".", "",
              "| run | RMS error | max error | control energy ∫u² dt | saturated samples |", "|---|---|---|---|---|"]
    for label, tm in m["tracking"].items():
        lines.append(f"| {label} | {_fmt_list(tm['rms_error'])} | {_fmt_list(tm['max_abs_error'])} | "
                     f"{_fmt_list(tm['control_energy'])} | {tm['saturated_samples']} / {tm['samples']} |")
    lines += ["", f"Outputs: {', '.join(m['tracking']['numpy']['outputs'])}.", ""]
    ps = m["per_step"]
    lines += ["### Generated C against the numpy implementation", "",
              f"- Per step (same x, r, z fed to both, {ps['samples']} samples of the run): max |u_C - u_numpy| = "
              f"{ps['max_abs_u']:.3g} ({ps['max_rel_u']:.2e} of the input scale {ps['u_scale']:.4g}); "
              f"each difference against its own bound, the float32 rounding error of the printed step at "
              f"that sample from a running error analysis of its expression graph (`verify/checks/step_bound.py`; "
              f"median bound {_fmt_bound(ps['bound']['median_bound'])}): worst difference / bound = "
              f"{ps['bound']['max_ratio']:.3g}{_fmt_where(ps['bound'])}: "
              f"**{'pass' if ps['pass'] else 'FAIL'}**. "
              f"Max |z_C - z_ref| = {ps['max_abs_z']:.3g}.",
              f"- Whole run: max output difference between the two closed loops "
              f"{m['agreement']['max_output_diff']:.3g}, max input difference {m['agreement']['max_u_diff']:.3g}.",
              ""]
    if m.get("scenario") and getattr(scenario, "extra_report", None):
        lines += list(scenario.extra_report(m["scenario"])) + [""]
    if m.get("measured_loop"):
        lines += measured_loop_lines(m["measured_loop"], m["tracking"]["generated_c"])
    pil = m.get("pil")
    if isinstance(pil, dict):
        lines += ["### Processor in the loop (target ELF in an emulated Cortex-M4)", "",
                  f"- The first {pil['samples']} samples of the generated-C run replayed on the linked firmware "
                  f"(unicorn): u differs from the host float32 build by at most {pil['max_abs_u_diff']:.3g} "
                  f"= {pil['max_eps_of_scale']:.2g} float32 eps of the input scale (tolerance "
                  f"{pil['tolerance_eps_of_scale']:g}): **{'pass' if pil['pass'] else 'FAIL'}**; bit-identical in "
                  f"{100 * pil['bit_identical_fraction']:.1f} % of the samples (max {pil['max_ulp']} ulp of u itself, "
                  f"where u is a small difference of large terms); status flags differ in "
                  f"{pil['status_mismatches']} samples.",
                  f"- Instructions per step over the first {pil['instructions_counted_samples']} samples: mean "
                  f"{pil['instructions_mean']:.0f}, max {pil['instructions_max']} "
                  f"(unicorn's count; a close lower bound, see codegen/pil.py), i.e. about "
                  f"{pil['instructions_max'] / 120:.1f}-{2 * pil['instructions_max'] / 120:.1f} us at 120 MHz for "
                  f"CPI 1-2, against a period of {law.period * 1e6:.0f} us.", ""]
    elif pil:
        lines += [f"Processor in the loop: {pil}.", ""]
    if m.get("variants"):
        lines += variants_lines(m["variants"]) + list(variant_lines)
    if m.get("scenario"):
        lines += figures_lines("### Scenario figures (metrics.json `scenario`)", m["scenario"])
    b = m.get("budget")
    if isinstance(b, dict):
        lim = b["limits"]
        lines += ["### Firmware budget (TM4C1294 image, codegen.budget)", "",
                  "| budget | value | limit |", "|---|---|---|",
                  f"| stack (worst call path, ISR and exceptions included) | {b['stack_bytes']} B | {lim['stack_bytes']} B |",
                  f"| flash | {b['flash_bytes']} B | {lim['flash_bytes']} B |",
                  f"| SRAM (static) | {b['sram_bytes']} B | {lim['sram_bytes']} B |",
                  f"| cycles per step (5 flash wait states; {b['cycles_per_step_low']} at 0) | {b['cycles_per_step']} | "
                  f"{lim['cycles_per_step']} |",
                  f"| share of the period | {b['load_pct']:.3g} % | {lim['load_pct']:g} % |", "",
                  f"Cycle model: {b['cycle_model']}. No open emulator is cycle-accurate: the cycles are an "
                  "estimate from the emulated instruction count.", ""]
    elif b:
        lines += [f"Firmware budget: {b}.", ""]
    fil = m.get("firmware_in_the_loop")
    if fil and not (isinstance(fil, dict) and fil.get("applies") is False):  # robot designs with a board
        lines += firmware_loop_lines(fil)
    if m.get("campaign"):
        lines += campaign_lines(m["campaign"])
    cg = m["codegen"]
    lines += ["## Generated code", "", f"- Prefix `{cg['prefix']}`, digest `{cg['digest']}`.",
              f"- Target: {cg['target']}."]
    lines.append("")
    if cg.get("sizes"):
        lines += figures_lines("### Sizes (bytes; metrics.json `codegen.sizes`)", cg["sizes"])
    lines += ["## Plots", ""] + ([f"![{p}]({p})" for p in plots] if plots else
                                     ["(none drawn in this build: `verify.driver.pipeline.build(..., with_plots=False)`)"]) + [""]
    (out_dir / "report.md").write_text("\n".join(lines), encoding="utf-8")


def _scope_cells(m: dict) -> tuple[str, str, str]:
    """summary.md's run, campaign and verdict cells of one build (builds before issue 23: from their figures)."""
    sc = m.get("scope")
    if sc is None:
        return f"{m.get('duration_s', float('nan')):g} s of ?", "?", "unknown (built before reports said)"
    run = f"{sc['run_s']:g} s of {sc['design_run_s']:g} s"
    c = sc["campaign"]
    full = f" of {c['full_run_s']:g} s" if c.get("full_run_s") is not None else ""
    camp = (f"{c['runs']} of {c['required_runs']}, each {c['run_s']:g} s{full}" if c["applies"]
            else "no campaign")
    return run, camp, (f"**{SHORT_RUN}**" if sc["short"] else "full")


def summary_text(metrics: list, failures: dict, *, command: str) -> str:
    """summary.md from the builds' metrics.json (one row each) and the failures of the last run."""
    from ..checks.readiness import summary_cell

    rows = ["| design | law | ready to flash | run (design's own) | campaign runs (statement's N) | verified | "
            "per-step max rel. u error (C vs numpy) | RMS tracking error (C) | flash / SRAM (B) | target | checks |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    commands = set()
    for m in metrics:
        tc = m["tracking"]["generated_c"]
        fp = m["codegen"].get("sizes", {}).get("footprint", {})
        checks = m.get("checks", [])
        n = {s: sum(check_status(c) == s for c in checks) for s in ("pass", "fail", "not applicable")}
        counted = f"{n['pass']} passed" + (f", {n['not applicable']} not applicable" if n["not applicable"] else "")
        run, camp, verdict = _scope_cells(m)
        if m.get("scope"):
            commands.add(m["scope"]["command"])
        rows.append(f"| [{m['design']}]({m['design']}/report.md) | {m['law']['family']} | "
                    f"{summary_cell(m.get('board_readiness'))} | {run} | {camp} | {verdict} | "
                    f"{m['per_step']['max_rel_u']:.2e} | {_fmt_list(tc['rms_error'])} | "
                    f"{fp.get('flash_bytes', '-')} / {fp.get('sram_bytes', '-')} | {m['codegen']['target']} | "
                    f"{counted} |")
    others = sorted(commands - {command})
    text = ("# Builds\n\n"
            f"Written by `{command}` from each `<design>/metrics.json` in this folder"
            + (f"; some builds listed were written by an earlier command: {', '.join(f'`{c}`' for c in others)}"
               if others else "") + ". "
            f"A build is \"{SHORT_RUN}\" unless every part of its statement ran at full length: its design's "
            "whole run, its robustness campaign with every run its statement needs (a build without a campaign is "
            "short), and firmware in the loop over the whole run; its report says what was left out.\n\n"
            + "\n".join(rows) + "\n")
    if failures:
        text += "\n## Failed in the last run (the previous build, if any, is kept)\n\n"
        text += "\n".join(f"- `{d}`: {msg}" for d, msg in sorted(failures.items())) + "\n"
    return text

