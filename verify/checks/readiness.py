"""Board readiness: whether a design's firmware image may be flashed onto the robot.

An image is shipped (``firmware/<prefix>.elf`` and ``.bin`` installed) only
when the loop that runs on the board passes everything that can be checked
before the robot moves:

* **measured loop** -- the host build's board layer against the plant
  (12-bit angles, the velocity estimate, the output latency of
  ``[board] output_timing``): its own checks (drivers never off, the
  experiment's joint range, velocity, torque and law-specific checks), and
  two bounds of ours that a loop chattering at its limit or losing its
  accuracy to the board fails: at most :data:`MAX_SATURATED_SHARE` of the
  samples saturated, and an RMS tracking error at most
  :data:`MAX_ERROR_RATIO_TO_IDEAL` times the ideal-state loop's on every
  output (a measured joint's: the ideal error and its count's quantization
  noise in quadrature, :func:`resolution_floor`); a failed one names the
  board's limit on that joint (:func:`resolution_limit`);
* **firmware in the loop** -- the linked image from its reset vector in the
  emulated TM4C1294 against the plant, within half an ADC count of the
  measured loop, no overrun, no watchdog reset, every step within the
  latency the loop was verified with;
* **short campaign** -- every one of its runs (drawn plants, sensor noise)
  stable and within the limits;
* **loop margins** -- when they are computed (:mod:`verify.checks.loop_margins`).

``[board] measured_loop = "gate"`` (the default) fails the build when a
gate fails; ``"report"`` builds the host C and the report and ships no
image. Either way the report opens with "ready to flash: yes" or "no" and
the reasons (:func:`verdict_lines`), and ``summary.md`` has the column.
"""

from __future__ import annotations

import numpy as np

#: at most this share of the measured loop's samples may have a saturated input: a loop that sits at
#: its torque limit has no authority left for a disturbance, and one that switches between the two
#: limits chatters (arm2_pdff on the board: 81 %); the designs that pass measure 0 % (ours)
MAX_SATURATED_SHARE = 0.05

#: the measured loop's RMS tracking error may be at most this many times the ideal-state loop's on
#: every output: the board's 12-bit angles and estimated velocity cost accuracy, but a loop that
#: loses more than this to them does not do what the design says (the designs that pass measure
#: 0.7-1.2; arm2_pdff's elbow 46) (ours)
MAX_ERROR_RATIO_TO_IDEAL = 3.0

#: an RMS error below this (in the output's unit) is at the ADC's resolution: its ratio is not judged
#: (a joint that stays at its set point has an ideal-state error of ~0); ours, a tenth of a 12-bit
#: count of a 2 pi joint. An output that is a measured joint is judged against more: the ideal-state
#: error and the quantization noise of one count, Delta / sqrt(12) (Widrow & Kollar 2008, ch. 4), in
#: quadrature, the least error a loop that reads that count can have (resolution_floor)
RATIO_FLOOR = 1.5e-4


def _joint_of(output: str) -> str:
    """The joint of a measured-loop output name: "arm_left_2_joint (rad)" -> "arm_left_2_joint"."""
    return output.split(" (")[0]


def resolution_floor(measured: dict, names) -> np.ndarray:
    """Per output: the quantization noise Delta / sqrt(12) of the joint's count (0 for an output that is not a
    measured joint)."""
    res = measured.get("resolution") or {}
    joints = res.get("joints", [])
    out = np.zeros(len(names))
    for i, name in enumerate(names):
        j = _joint_of(name)
        if j in joints:
            out[i] = res["rad_per_count"][joints.index(j)] / np.sqrt(12.0)
    return out

#: the image files that are not installed when the design is not ready
IMAGE_SUFFIXES = (".elf", ".bin", ".hex")


#: a joint whose torque step (one PWM count of its actuator constant) is above this share of the RMS torque the
#: ideal-state loop applies there cannot apply the law's corrections: the torque resolution is then named as the
#: limit of a failed measured loop (ours: a tenth, where the step's quantization noise, ~step / sqrt(12), is
#: about 3 % of the signal)
TORQUE_STEP_SHARE = 0.1
#: the ideal-state loop's peak torque above this share of a joint's limit leaves the board's noise no headroom:
#: named as the limit of a saturated measured loop (ours)
TORQUE_HEADROOM_SHARE = 0.9


def board_resolution(spec, ideal, v_err) -> dict:
    """What the board resolves on each joint, beside what the ideal-state loop needs there.

    Parameters
    ----------
    spec : codegen.board.BoardSpec
    ideal : verify.loops.closed_loop.Trajectory
        The ideal-state run of the generated C (its u per joint).
    v_err : numpy.ndarray (samples, joints)
        The measured loop's velocity-estimate error.

    Returns
    -------
    dict
        Per joint: ``rad_per_count``, ``torque_step`` (the actuator constant
        over the PWM period's counts, N m or N), ``actuator_constant``,
        ``ideal_rms_torque``, ``ideal_peak_torque``, ``velocity_noise_rms``.
    """
    u = np.asarray(ideal.u, dtype=float)
    act = np.abs(np.asarray(spec.actuator_constant, dtype=float))
    return {"joints": list(spec.joint_names), "rad_per_count": np.abs(np.asarray(spec.rad_per_count, float)).tolist(),
            "pwm_counts": int(spec.pwm_period_counts), "actuator_constant": act.tolist(),
            "torque_step": (act / spec.pwm_period_counts).tolist(),
            "ideal_rms_torque": np.sqrt((u ** 2).mean(axis=0)).tolist(),
            "ideal_peak_torque": np.abs(u).max(axis=0).tolist(),
            "velocity_noise_rms": np.sqrt((np.asarray(v_err, float) ** 2).mean(axis=0)).tolist()}


def resolution_limit(measured: dict, joint: str, *, saturated: bool = False) -> str:
    """The board's limit on one joint, in words with its figures and the option to change ("" if none found)."""
    res = measured.get("resolution")
    if not res or joint not in res["joints"]:
        return ""
    j = res["joints"].index(joint)
    step, rms, peak = res["torque_step"][j], res["ideal_rms_torque"][j], res["ideal_peak_torque"][j]
    act = res["actuator_constant"][j]
    if saturated and peak > TORQUE_HEADROOM_SHARE * act:
        return (f"; the limit: the ideal-state loop already needs {peak:.4g} of joint '{joint}''s {act:.4g} at full "
                f"duty ({100 * peak / act:.3g} %, above {100 * TORQUE_HEADROOM_SHARE:g} %), which leaves the board's "
                "measurement noise no headroom: move the reference away from the pose that loads it ([reference]), "
                "or give the actuator's real torque at full duty ([board] actuator_constant; default the URDF effort)")
    if step > TORQUE_STEP_SHARE * rms:
        return (f"; the limit: the board's torque step on joint '{joint}', one of the PWM period's {res['pwm_counts']} "
                f"counts of its actuator constant {act:.4g}, is {step:.3g}, {step / max(rms, 1e-300):.3g} x the "
                f"RMS torque the ideal-state loop applies there ({rms:.3g}; at most {TORQUE_STEP_SHARE:g} x): give "
                "the actuator's real torque at full duty ([board] actuator_constant; the default, the URDF effort "
                "limit, is often a placeholder)")
    return (f"; the board resolves joint '{joint}' to {res['rad_per_count'][j]:.3g} rad or m per count and "
            f"{step:.3g} per PWM count, and its velocity estimate is off by {res['velocity_noise_rms'][j]:.3g} RMS: "
            "synth-build --tune searches the board's estimator and the law's options against this gate")


def _gate(name: str, passed: bool, figure: str, applies: bool = True) -> dict:
    return {"name": name, "applies": applies, "pass": bool(passed) if applies else None, "figure": figure}


def measured_loop_bounds(measured: dict, *, max_saturated_share: float = MAX_SATURATED_SHARE,
                         max_error_ratio: float = MAX_ERROR_RATIO_TO_IDEAL) -> list:
    """The two bounds on the measured loop (module docstring; the design file's ``[board.requirements]``), as gates."""
    t = measured["tracking"]
    share = t["saturated_samples"] / max(t["samples"], 1)
    ratios = np.asarray(measured["rms_error_ratio_to_ideal"], dtype=float)
    rms = np.asarray(t["rms_error"], dtype=float)
    names = t.get("outputs") or [f"output {i}" for i in range(len(ratios))]
    # against the ideal-state error and the count's quantization noise in quadrature (resolution_floor)
    with np.errstate(divide="ignore", invalid="ignore"):
        ideal = np.where(np.isfinite(ratios) & (ratios > 0), rms / ratios, 0.0)
    quant = resolution_floor(measured, names)
    allowed = np.sqrt(ideal ** 2 + quant ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        against = np.where(allowed > 0, rms / allowed, np.inf)
    # judged where the measured error is above the ADC's resolution; an ideal error of 0 gives no ratio
    judged = np.where(rms > RATIO_FLOOR, against, 0.0)
    worst = int(np.argmax(judged)) if judged.size else 0
    saturated_ok = share <= max_saturated_share
    why_saturated = ""
    if not saturated_ok and measured.get("resolution"):
        # the joint the ideal-state loop loads most, relative to its actuator
        res = measured["resolution"]
        loads = np.asarray(res["ideal_peak_torque"]) / np.maximum(np.asarray(res["actuator_constant"]), 1e-300)
        why_saturated = resolution_limit(measured, res["joints"][int(np.argmax(loads))], saturated=True)
    out = [_gate("measured_loop: saturation", saturated_ok,
                 f"{t['saturated_samples']} of {t['samples']} samples saturated ({100 * share:.3g} %, at most "
                 f"{100 * max_saturated_share:g} %)" + why_saturated)]
    if judged.size:
        error_ok = bool(np.all(judged <= max_error_ratio))
        joint = _joint_of(names[worst])
        out.append(_gate("measured_loop: error against the ideal state", error_ok,
                         f"RMS error {rms[worst]:.3g} on {names[worst]}, {float(judged[worst]):.3g} x the "
                         f"ideal-state loop's {ideal[worst]:.3g} and one count's quantization noise "
                         f"{quant[worst]:.3g} in quadrature (at most {max_error_ratio:g} x; outputs below "
                         f"{RATIO_FLOOR:g} not judged)"
                         + ("" if error_ok else resolution_limit(measured, joint))))
    return out


#: gates of the loop's performance, not of its safety: a bring-up build ([board] torque_scale < 1) reports them
#: without gating (docs/BRING_UP.md, step 5: the reduced torque tracks worse by design; the joint, velocity and
#: torque limits, firmware in the loop and the margins still gate)
PERFORMANCE_GATES = ("measured_loop: error against the ideal state", "short campaign")


def assess(*, measured: dict, fil, campaign: dict, margins: dict | None = None, latency: dict | None = None,
           requirements=None, torque_scale: float = 1.0) -> dict:
    """Every gate of board readiness and the verdict.

    Parameters
    ----------
    measured : dict
        ``metrics["measured_loop"]`` (with its ``checks``).
    fil : dict or str
        ``metrics["firmware_in_the_loop"]`` (a string when it was skipped).
    campaign : dict
        ``metrics["campaign"]`` of the short campaign.
    margins : dict, optional
        The loop margins and their gate (``{"pass": bool, "text": str, ...}``).
    latency : dict, optional
        :func:`verify.board.table.output_latency`.
    requirements : verify.checks.requirements.Requirements, optional
        The values the measured loop's bounds judge by (default: the defaults).
    torque_scale : float
        ``[board] torque_scale``: below 1 (a bring-up build) the :data:`PERFORMANCE_GATES` are reported, not gated.

    Returns
    -------
    dict
        ``applies``, ``ready`` (bool), ``gates`` (each ``name``, ``applies``,
        ``pass``, ``figure``), ``reasons`` (the failed gates' figures),
        ``latency``.
    """
    if not measured.get("applies"):
        return {"applies": False, "ready": None, "reason": measured.get("reason", "no board"), "gates": [],
                "reasons": [], "latency": None}
    if not isinstance(fil, dict):  # no target build: no image to flash, nothing to decide (the report says so)
        return {"applies": False, "ready": None, "reason": f"no firmware image was built ({fil})", "gates": [],
                "reasons": [], "latency": latency}
    gates = [_gate(c["name"], c["pass"], c["figures"]) for c in measured.get("checks", [])
             if c["name"] != "board_reference"]
    req = {} if requirements is None else {"max_saturated_share": requirements.saturated_share,
                                           "max_error_ratio": requirements.error_ratio}
    gates += measured_loop_bounds(measured, **req)
    gates.append(_gate("firmware_in_the_loop", fil.get("pass"),
                       "the image in the emulated TM4C1294 against the plant: " +
                       ("passed" if fil.get("pass") else "; ".join(fil.get("failures", [])) or "failed")))
    if campaign.get("applies"):
        n, f = campaign["runs"], campaign["failures"]
        gates.append(_gate("short campaign", f == 0, f"{n - f} of {n} runs stable and within the limits"
                           + ("" if f == 0 else f" ({campaign_failure_text(campaign)})")))
    else:
        gates.append(_gate("short campaign", False, "not applicable: " + campaign.get("reason", ""), applies=False))
    if margins is not None:
        gates.append(_gate("loop margins", margins.get("pass"), margins.get("text", "")))
    if torque_scale < 1.0:
        for g in gates:
            if g["name"] in PERFORMANCE_GATES and g["applies"]:
                g["applies"], g["pass"] = False, None
                g["figure"] = (f"bring-up build (torque_scale {torque_scale:g}): reported, not gated: {g['figure']}")
    failed = [g for g in gates if g["applies"] and not g["pass"]]
    return {"applies": True, "ready": not failed, "gates": gates,
            "reasons": [f"{g['name']}: {g['figure']}" for g in failed], "latency": latency,
            "requirements": None if requirements is None else requirements.summary(),
            "requirement_lines": [] if requirements is None else requirements.lines()}


def campaign_failure_text(campaign: dict) -> str:
    """The failed runs counted by reason (``campaign["failure_reasons"]`` when the campaign gives them)."""
    reasons = campaign.get("failure_reasons") or {}
    if not reasons:
        return f"{campaign['failures']} failed"
    return ", ".join(f"{k}: {v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]))


def verdict_lines(readiness: dict) -> list:
    """The report's opening: "ready to flash: yes/no", the latency, each gate with its figure."""
    if not readiness.get("applies"):
        return [f"**Ready to flash: not applicable** ({readiness.get('reason')})", ""]
    lines = [f"**Ready to flash: {'yes' if readiness['ready'] else 'no'}**"
             + ("" if readiness["ready"] else " (no firmware image was installed)"), ""]
    lat = readiness.get("latency")
    if lat:
        lines.append(f"- output latency: {1e3 * lat['latency_s']:.4g} ms = {100 * lat['share_of_period']:.3g} % "
                     f"of the period (`output_timing = \"{lat['output_timing']}\"`: {lat['source']})")
    lines += readiness.get("requirement_lines", [])
    for g in readiness["gates"]:
        state = "not applicable" if not g["applies"] else ("pass" if g["pass"] else "**FAIL**")
        lines.append(f"- {g['name']}: {state}: {g['figure']}")
    lines.append("")
    if not readiness["ready"] and readiness.get("design_file_reason"):
        lines += ["The design file's reason (its `[board]` table), with what was tried:", ""]
        lines += [f"> {text}" if text else ">" for text in readiness["design_file_reason"]] + [""]
    return lines


def withhold_image(firmware_dir, ready: dict) -> list:
    """Remove the image files of a design that is not ready; leave a NOT_READY.md saying why.

    The firmware sources stay (they are what the report describes); the
    linked image, the one a user could flash, does not. Returns the removed names.
    """
    from pathlib import Path

    d = Path(firmware_dir)
    if not d.is_dir():
        return []
    removed = sorted(f.name for f in d.iterdir() if f.suffix in IMAGE_SUFFIXES)
    for name in removed:
        (d / name).unlink()
    (d / "NOT_READY.md").write_text(
        "# No firmware image: this design is not ready to flash\n\n"
        + "\n".join(f"- {r}" for r in ready["reasons"]) + "\n", encoding="utf-8")
    return removed


def summary_cell(ready: dict | None) -> str:
    """``summary.md``'s column: yes, no (with the failed gates), or not applicable."""
    if not ready or not ready.get("applies"):
        return f"not applicable ({(ready or {}).get('reason') or 'no board'})"
    if ready["ready"]:
        return "yes"
    return "**no**: " + ", ".join(g["name"] for g in ready["gates"] if g["applies"] and not g["pass"])


def design_file_reason(design_path) -> list:
    """The comment lines of a design file's ``[board]`` table: where a design that is not ready states why.

    A design that says ``measured_loop = "report"`` gives its reason beside it
    (the sweep of its family's gains against the gates); the report quotes it
    under the verdict.
    """
    from pathlib import Path

    lines, inside = [], False
    for raw in Path(design_path).read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if line.startswith("["):
            inside = line.split("#", 1)[0].strip() == "[board]"
            continue
        if inside and line.startswith("#"):
            lines.append(line.lstrip("#").strip())
    return lines
