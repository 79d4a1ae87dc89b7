"""The board values a build took by default, stated as assumptions; an effort limit that is likely a placeholder.

The measured loop, firmware in the loop and the campaigns run the board the
``[board]`` table describes; what the table leaves out comes from
:data:`verify.board.table.BOARD_OPTIONS`' defaults (seed 003's rig) or their
rules, the actuator constant from the URDF's effort limit. None of those was
measured on the user's robot, so the report's verdict lists each one as
"assumed" (issue 29).

The URDFs of example-robot-data often hold placeholders in their effort
limits (the TriFinger finger's 1000 N m; 10 N m on an SO-101 gripper whose
loop needs milli-newton-metres). An actuator constant taken from such a limit
makes the board's torque step (one PWM count of it) coarse against the
torques the loop applies, and the measured loop then fails for a reason that
has nothing to do with the law. A default effort limit is flagged as a likely
placeholder on a joint when either figure the build measured says so:

- its torque step is above :data:`verify.checks.readiness.TORQUE_STEP_SHARE` (a tenth) of the RMS torque the
  ideal-state loop applies on that joint (the share at which the readiness gate names the torque step as the
  limit), or
- it is above :data:`PLACEHOLDER_EFFORT_RATIO` times the largest torque the ideal-state loop applies there.
"""

from __future__ import annotations

from ..checks.readiness import TORQUE_STEP_SHARE
from .table import BOARD_OPTIONS, DEFAULT_CUTOFF_DIVISOR

#: an effort limit above this many times the largest torque the ideal-state loop applies on its joint is likely a
#: placeholder: a real actuator sized for the task has a few times the peak it meets, not two orders of magnitude
#: (ours; the finger of example-robot-data: 1000 N m against ~0.1-1 N m used)
PLACEHOLDER_EFFORT_RATIO = 100.0

#: [board] options that are a build's policy, not a value of the rig: never "assumed"
POLICY_OPTIONS = ("measured_loop",)
#: the pin options: one line, "the default pin map", when none is given
PIN_OPTIONS = ("adc_channels", "pwm_pins", "dir_pins", "enable_pins")
#: the options of one estimator only (verify.board.table.ESTIMATOR_ONLY): assumed only for the estimator in force
ESTIMATOR_OPTIONS = {"cutoff_hz": "filtered_difference", "alpha": "alpha_beta", "beta": "alpha_beta"}


def _placeholder(spec, resolution: dict | None) -> list[dict]:
    """Per joint whose URDF effort limit looks like a placeholder: the figures and the reasons."""
    if not resolution:
        return []
    out = []
    counts = resolution["pwm_counts"]
    for j, joint in enumerate(resolution["joints"]):
        act, step = resolution["actuator_constant"][j], resolution["torque_step"][j]
        rms, peak = resolution["ideal_rms_torque"][j], resolution["ideal_peak_torque"][j]
        if not peak > 0:  # the ideal-state loop applies no torque on this joint: nothing to judge the limit by
            continue
        reasons = []
        if step > TORQUE_STEP_SHARE * rms:
            reasons.append(f"its torque step, one of the {counts} PWM counts, {step:.3g} N m, is {step / rms:.3g} x the "
                           f"RMS torque the ideal-state loop applies there ({rms:.3g} N m; above {TORQUE_STEP_SHARE:g} x)")
        if act > PLACEHOLDER_EFFORT_RATIO * peak:
            reasons.append(f"{act:.4g} N m is {act / peak:.3g} x the largest torque the ideal-state loop applies "
                           f"there ({peak:.3g} N m; above {PLACEHOLDER_EFFORT_RATIO:g} x)")
        if reasons:
            out.append({"joint": joint, "effort_limit": act, "torque_step": step, "ideal_rms_torque": rms,
                        "ideal_peak_torque": peak, "reasons": reasons})
    return out


def assess(table: dict, spec, resolution: dict | None) -> dict:
    """The board values taken by default, each with the value in force, and the likely placeholder efforts.

    Parameters
    ----------
    table : dict
        The design file's ``[board]`` table (what the user stated).
    spec : codegen.board.BoardSpec
        The board in force (:func:`verify.board.table.board_spec`).
    resolution : dict or None
        ``metrics["measured_loop"]["resolution"]`` (:func:`verify.checks.readiness.board_resolution`): the torque
        step and the ideal-state loop's RMS and peak torque per joint.

    Returns
    -------
    dict
        ``assumed``: one entry per defaulted value (``option``, ``value``, ``unit``, ``rule``: where the value came
        from); ``placeholder``: the joints whose default actuator constant, the URDF effort limit, is likely a
        placeholder (``joint``, the figures, ``reasons``); ``actuator_from_urdf``.
    """
    given = set(table)
    assumed = []

    def add(option, value, rule=""):
        assumed.append({"option": option, "value": value, "unit": BOARD_OPTIONS[option].unit, "rule": rule})

    from_urdf = "actuator_constant" not in given
    if from_urdf:
        add("actuator_constant", list(spec.actuator_constant), "the URDF effort limit: torque at full duty")
    for key, value in (("counts_at_min", spec.counts_at_min), ("counts_at_max", spec.counts_at_max)):
        if key not in given:
            add(key, list(value), "the default calibration, not this robot's potentiometers")
    if "estimator" not in given:
        add("estimator", spec.estimator, "the velocity estimate from the measured angles")
    for key, est in ESTIMATOR_OPTIONS.items():
        if key in given or spec.estimator != est:
            continue
        if key == "cutoff_hz":
            add(key, spec.cutoff_hz, f"a {DEFAULT_CUTOFF_DIVISOR:g}th of the loop rate")
        else:
            add(key, getattr(spec, key))
    handled = {"actuator_constant", "counts_at_min", "counts_at_max", "estimator", *ESTIMATOR_OPTIONS, *PIN_OPTIONS,
               *POLICY_OPTIONS}
    for o in BOARD_OPTIONS:  # the rest of the rig: the sensor, PWM, fault thresholds, output timing, r(k) storage
        if o.name not in given and o.name not in handled:
            add(o.name, o.default)
    if not given & set(PIN_OPTIONS):
        assumed.append({"option": "pins", "value": "the default pin map", "unit": "-",
                        "rule": "docs/WIRING.md; the design's own map is at the top of firmware/<prefix>_io.c"})
    return {"assumed": assumed, "actuator_from_urdf": from_urdf,
            "placeholder": _placeholder(spec, resolution) if from_urdf else []}


__all__ = ["PLACEHOLDER_EFFORT_RATIO", "assess"]
