"""The ``[board]`` table of a design file: its schema and the :class:`codegen.board.BoardSpec` it gives.

Defaults are seed 003's rig (``003_f14b4773b26e8d85.txt``, Sec. II, Fig. 2):
linear actuators with embedded 10 kOhm potentiometers read by the
TM4C129's 12-bit ADC, VNH5019 H-bridges (Pololu carrier) driven by PWM
above 20 kHz with direction and enable pins, no velocity sensor. Every
other number is ours and says so. The schema lives here and not in
``codegen.board`` because codegen never imports synth (the stages import
only backwards, ``tests/test_layout.py``).

What is measured: the joint angles only (one potentiometer per joint);
the law's x = [q, v] is [the calibrated angle, the estimator's velocity].
Linear designs (the cart-table laws of seed 001) have no board here: the
cart-table is a model of a walking robot's centre of mass whose input is
the CoM jerk, a set-point for the joint controllers and not a driver
output, and whose state (CoM position, velocity, acceleration; the ZMP)
no sensor of the seed-003 rig measures; they keep the ideal-state loop
(:func:`applies` says why).
"""

from __future__ import annotations

import math

import numpy as np

from codegen import board as cb
from codegen import launchpad
from codegen.render import CPU_HZ
from synth.options import Option, OptionError, Schema
from synth.references import JointTrajectory
from synth.references.joint_trajectory import PERIODIC_MATCH_REL, tabulate

#: 10 % and 90 % of the 12-bit full scale: the actuator's potentiometer spans more than the joint's
#: travel, so its ends (0 and 4095: a broken wire or a short) lie outside the calibrated span (ours)
COUNTS_AT_MIN = 410
COUNTS_AT_MAX = 3686

BOARD_OPTIONS = Schema(
    "[board]",
    Option("sensor", "potentiometer", "-", "joint sensor: a potentiometer per joint on the 12-bit ADC "
           "(seed 003 Sec. II: 10 kOhm, +-5 %, in each linear actuator)", kind="str", choices=("potentiometer",)),
    Option("counts_at_min", COUNTS_AT_MIN, "counts", "ADC count at each joint's q_min (one number: every joint); "
           "per-joint calibration, the pots' +-5 % tolerance (seed 003) makes it per joint (ours: 10 % of full "
           "scale)", kind="vector", low=0, high=cb.ADC_FULL_SCALE),
    Option("counts_at_max", COUNTS_AT_MAX, "counts", "ADC count at each joint's q_max (one number: every joint; "
           "below counts_at_min: a reversed pot) (ours: 90 % of full scale)", kind="vector", low=0,
           high=cb.ADC_FULL_SCALE),
    Option("range_margin", 82, "counts", "a count more than this outside [counts_at_min, counts_at_max] is a "
           "sensor fault: drivers off (ours: 2 % of full scale)", kind="int", low=0, high=cb.ADC_FULL_SCALE),
    Option("slew_limit", 4.0, "-", "a count that moved more than slew_limit x v_max x T (plus one count) since "
           "the previous sample is a glitch, a sensor fault (ours)", low=1.0, high=1e6),
    Option("adc_channels", None, "-", "AINx per joint (default AIN0-3, AIN8-11: PE3, PE2, PE1, PE0, PE5, PE4, "
           "PB4, PB5)", kind="vector", low=0, high=19),
    Option("pwm_hz", 20e3, "Hz", "PWM frequency of the drivers (seed 003 Sec. II: the VNH5019 carrier supports "
           "> 20 kHz; at and above 20 kHz the switching is inaudible)", low=20e3, high=50e3),
    Option("pwm_pins", None, "-", "M0PWM pin per joint, e.g. \"PF1\" (default PF1, PF2, PF3, PG0, PG1, PK4, PK5, "
           "PF0)", kind="any"),
    Option("dir_pins", None, "-", "direction GPIO per joint, to the carrier's INA (default PL0-PL5, PH0, PH1)",
           kind="any"),
    Option("inb_pins", None, "-", "GPIO per joint to the carrier's INB, driven to NOT INA (a standard VNH5019 "
           "carrier takes INA and INB as two inputs; no inverter) (default PH2, PN2, PN3, PP2, PH3, PA6, PQ3, "
           "PP3: each beside its INA on the same header where a pin is free; docs/WIRING.md)", kind="any"),
    Option("enable_pins", None, "-", "enable GPIO per joint, to the carrier's EN/DIAG (ENA and ENB joined) "
           "(default PM0-PM7)", kind="any"),
    Option("safe_state", "coast", "-", "what a fault puts the drivers in: 'coast' (EN low, both half bridges "
           "off: the joints free; what the EN pull-down holds while the board is in reset, so it needs no "
           "running code) or 'brake' (INA = INB = 1 with EN high: the VNH5019's brake to VCC, a back-driven "
           "joint is damped; it needs the running firmware, so at reset and boot the drivers still coast) "
           "(ours: coast)", kind="str", choices=tuple(cb.SAFE_STATES)),
    Option("actuator_constant", None, "N m", "joint torque per unit duty, per joint (default: the URDF effort "
           "limit, so that full duty gives the joint's torque limit; ours)", kind="vector", low=0.0,
           low_open=True),
    Option("torque_scale", 1.0, "-", "bring-up: every joint's commanded torque is multiplied by this before "
           "torque -> duty, for the first motion of a new rig (docs/BRING_UP.md); the loops are verified with the "
           "scaled torque; at most 1: it can only reduce the torque (more torque per duty is actuator_constant) "
           "(ours: 1, the law's own torque)", low=0.0, low_open=True, high=1.0),
    Option("telemetry_hz", None, "Hz", "telemetry frames per second on UART0, the debugger's virtual COM port "
           "(docs/TELEMETRY.md): the loop rate over a whole number of steps, within what the line carries; "
           "0: none (default: the largest rate up to 50 Hz that does, ours: a smooth live plot)", low=0.0),
    Option("telemetry_baud", 115200, "baud", "UART0's baud rate, 8N1: a standard rate (9600 .. 921600); "
           "115200 is every serial terminal's usual rate (ours)", kind="int", low=9600, high=921600),
    Option("estimator", "filtered_difference", "-", "velocity estimate from the measured angles (the rig "
           "measures no velocity): a first-order filtered difference, an alpha-beta tracker, or the model-based "
           "observer (synth.observer: the robot's dynamics predicted with the torque the pins carried, corrected "
           "by a steady-state Kalman gain, predicted to when the torque lands)", kind="str",
           choices=cb.ESTIMATORS),
    Option("cutoff_hz", None, "Hz", "filtered_difference: cut-off frequency of the first-order filter, below "
           "half the loop rate (default: a twentieth of the loop rate, ours: 50 Hz at 1 kHz, where a one-count "
           "flip of a 12-bit pot on a +-2 pi joint, 3.8 mrad, moves the estimate by 1 rad/s)", low=0.0,
           low_open=True),
    Option("alpha", 0.5, "-", "alpha_beta: position gain (ours)", low=0.0, low_open=True, high=1.0),
    Option("beta", 0.1, "-", "alpha_beta: velocity gain, 0 < beta < 4 - 2 alpha for a stable tracker (ours)",
           low=0.0, low_open=True, high=4.0, high_open=True),
    Option("observer_torque_noise", None, "N m", "observer: RMS of the torque its model does not know, per joint "
           "(one number: every joint); larger is a faster observer that trusts the model less and lets more count "
           "noise into v (default: a fifth of each joint's RMS torque along the reference, the campaigns' +-20 % "
           "masses, and at least 1 % of its actuator constant; ours)", kind="vector", low=0.0, low_open=True),
    Option("observer_disturbance", False, "-", "observer: estimate an integrating disturbance torque per joint "
           "(a constant or slow load the model lacks: seed 000's arm runs under pi cos(2 pi k t) N m)", kind="bool"),
    Option("observer_disturbance_noise", None, "N m/sqrt(s)", "observer with the disturbance state: its random "
           "walk per joint (default: the torque noise per sqrt(s); ours)", kind="vector", low=0.0, low_open=True),
    Option("reference_storage", "float32", "-", "a tabulated r(k): float32 rows, or int16 codes with a "
           "per-column offset and step (half the flash, a quantization of 1/65534 of each column's span)",
           kind="str", choices=("float32", "int16")),
    Option("measured_loop", "gate", "-", "the board's readiness (measured loop, firmware in the loop, short "
           "campaign, loop margins) gates the build, or is only reported: then a design that is not ready builds "
           "its host C and report and ships no firmware image (a design file that says \"report\" gives its "
           "reason beside it)", kind="str", choices=("gate", "report")),
    Option("output_timing", "end_of_step", "-", "when the step's duty reaches the pins: 'end_of_step' (written as "
           "soon as the step ends: the latency is the step's worst time from the cycle model plus the I/O "
           "writes, a few per cent of the period) or 'next_tick' (written at the start of the next period: a "
           "full period of latency, which the 100 Hz laws of seed 000 do not survive); ours",
           kind="str", choices=cb.OUTPUT_TIMINGS),
)

#: default cut-off of the filtered difference: the loop rate over this (ours; see the option's doc)
DEFAULT_CUTOFF_DIVISOR = 20.0

#: options that belong to one estimator only: given for the other one, they are refused
ESTIMATOR_ONLY = {"cutoff_hz": "filtered_difference", "alpha": "alpha_beta", "beta": "alpha_beta",
                  "observer_torque_noise": "observer", "observer_disturbance": "observer",
                  "observer_disturbance_noise": "observer"}
#: the observer's default torque noise: this fraction of each joint's RMS torque along the reference (the
#: campaigns draw masses, centres of mass and inertias within +-20 %: the model's torque is off by about
#: that much), and at least OBSERVER_NOISE_FLOOR of the joint's actuator constant (ours)
OBSERVER_NOISE_FRACTION = 0.2
OBSERVER_NOISE_FLOOR = 0.01
#: samples of the reference the default torque noise and the operating point are read from (ours)
OBSERVER_REFERENCE_SAMPLES = 201
#: the observer's provisional latency for ``end_of_step`` before the image's cycle count is known, as a
#: fraction of the period (ours: the laws here take 0.2-5 % of it); the build then re-designs the observer
#: at the measured latency (verify.driver.stages.board_timing)
OBSERVER_PROVISIONAL_LATENCY = 0.01

#: PWM module clock divider (PWMCC.USEPWM = 0: the system clock); 16-bit counter
PWM_CLOCK_HZ = CPU_HZ


def applies(plant, law) -> str | None:
    """None when the design gets a board; else why it keeps the ideal-state loop only."""
    from plants import RigidBodyPlant

    if not isinstance(plant, RigidBodyPlant):
        return ("linear design: the cart-table's input is the CoM jerk (a set-point for the joint controllers, "
                "not a driver output) and its state (CoM position, velocity, acceleration; the ZMP) is not "
                "measured by the seed-003 rig (joint potentiometers only); it keeps the ideal-state loop")
    n = plant.nq
    if (law.nx, law.nu) != (2 * n, n):
        return f"the law has nx = {law.nx}, nu = {law.nu}, not a robot law x = [q, v], u = tau of {n} joints"
    if n > cb.MAX_JOINTS:
        return f"{n} joints: one TM4C129 board drives at most {cb.MAX_JOINTS} (8 PWM outputs, 8 sequencer steps)"
    return None


def _fail(key: str, value, why: str):
    raise OptionError(f"[board] option {key!r} = {value!r}: {why}", key)


def _per_joint(key: str, value, n: int, names) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size != n:
        _fail(key, value, f"{arr.size} entries; give one number or one per joint ({n}: {', '.join(names)})")
    return arr


def _pins(key: str, value, n: int, names, default) -> tuple:
    pins = tuple(default[:n]) if value is None else value
    if isinstance(pins, str) or not isinstance(pins, (list, tuple)) or len(pins) != n:
        _fail(key, value, f"give a list of {n} pin names like \"PF1\", one per joint ({', '.join(names)})")
    for pin in pins:
        try:
            cb.parse_pin(pin)
        except ValueError as exc:
            _fail(key, value, str(exc))
        if pin in cb.RESERVED_PINS:
            _fail(key, value, f"{pin} is the EK-TM4C1294XL's {cb.RESERVED_PINS[pin]}; choose another pin")
        if not launchpad.header_of(pin):
            _fail(key, value, f"{pin} is not routed to any header of the EK-TM4C1294XL (BoosterPack X6-X9 or "
                  f"the breakout rows X11; {launchpad.SOURCE}): nothing to wire it to; choose another pin")
    return tuple(pins)


def _reference(reference, law, duration: float, storage: str) -> cb.BoardReference:
    """r(k) on the board: the closed form of a JointTrajectory that has one, else a table of r(k T)."""
    rate = law.rate_hz
    n_samples = int(math.floor(duration * rate + 1e-9)) + 1
    if isinstance(reference, JointTrajectory):
        f = reference.closed_form_r()
        if f is not None and f.size1_out(0) == law.nr:
            return cb.BoardReference(kind="closed_form", n_samples=n_samples, function=f)
        table = reference.table(rate, duration)
    else:
        table = tabulate(reference, duration, rate)
    return cb.BoardReference(kind="table", n_samples=table.n_samples, rows=np.asarray(table.rows),
                             segments=tuple(tuple(int(v) for v in s) for s in table.segments), storage=storage,
                             max_repeat_error=np.asarray(table.max_repeat_error))


#: what the board does with a continuous joint (an unbounded revolute joint; docs/INTERFACES.md, "The board")
CONTINUOUS_POLICY = (
    "Continuous joints: the potentiometer is single-turn, so its calibration maps counts_at_min .. counts_at_max "
    "onto one turn, [c - pi, c + pi] rad, centred on the middle c of the joint's reference over the experiment; "
    "the firmware does not unwrap: a reading past either end (the wiper crossing the pot's dead band when the "
    "joint turns out of the window) is outside the calibrated span or an impossible jump, i.e. a sensor fault, "
    "and the board goes to its safe state. A reference that turns the joint over more than 0.9 turn (ours: room "
    "for the range margin and the tracking error at the ends) is refused: it needs a multi-turn sensor.")


def _turn_window(plant, reference, duration: float, joints) -> tuple[np.ndarray, np.ndarray]:
    """The one-turn calibration window of each continuous joint (:data:`CONTINUOUS_POLICY`)."""
    r = getattr(reference, "r", reference)
    ts = np.linspace(0.0, float(duration), 2001)
    q_d = np.array([np.asarray(r(t), dtype=float)[:plant.nq] for t in ts])[:, joints]
    low, high = q_d.min(axis=0), q_d.max(axis=0)
    centre = 0.5 * (low + high)
    for j, lo, hi in zip(joints, low, high):
        if hi - lo > 0.9 * 2.0 * np.pi:  # the margin of range_margin counts at each end, and the tracking error
            raise OptionError(f"[board] joint {plant.joint_names[j]!r} is continuous and its reference turns it over "
                              f"{hi - lo:.4g} rad ({(hi - lo) / (2 * np.pi):.3g} turns): more than the 0.9 turn a "
                              "single-turn potentiometer measures without a wrap; slow the reference or measure "
                              "this joint with a multi-turn sensor (not modelled)", "counts_at_max")
    return centre - np.pi, centre + np.pi


def board_spec(table: dict, plant, law, *, reference, duration: float, disturbance_rms=None,
               design_duration: float | None = None) -> cb.BoardSpec:
    """The :class:`codegen.board.BoardSpec` of a design: its ``[board]`` table over the defaults.

    Parameters
    ----------
    table : dict
        The design file's ``[board]`` table ({} for the defaults).
    plant : plants.RigidBodyPlant
    law : synth.law.Law
        A robot law (x = [q, v], u = tau) of the plant's joints.
    reference : synth.references.JointTrajectory or callable
        What the law's r is in the experiment: a JointTrajectory whose r(t)
        is the scenario's reference (its closed form, if it has one, is
        printed as C; a table otherwise), or the scenario's ``reference(t)``
        itself (tabulated).
    duration : float
        Length of the experiment (s): the samples r(k) covers.
    disturbance_rms : array_like, optional
        RMS per joint of the experiment's disturbance torque (N m): the observer's default torque noise
        includes it (the disturbance is torque its model does not know).
    design_duration : float, optional
        Length of the design's own experiment (s; default ``duration``): what the image is designed over
        (the observer's operating point, a continuous joint's turn window), so that a shorter build
        (``--duration``) verifies the same observer and calibration as the full one.

    Raises
    ------
    synth.options.OptionError
        Naming the key: unknown key, wrong type, out of range (PWM below
        20 kHz, ...), a pin that is not a TM4C1294 pin, is reserved by the
        EK-TM4C1294XL, is not an ADC or PWM pin where one is needed, or is
        used twice; an estimator option given for the other estimator; a
        calibration with equal counts at both ends.
    ValueError
        The design has no board (:func:`applies`).
    """
    design_duration = float(duration if design_duration is None else design_duration)
    why = applies(plant, law)
    if why is not None:
        raise ValueError(f"no board for this design: {why}")
    opt = BOARD_OPTIONS.validate(dict(table))
    for key, kind in ESTIMATOR_ONLY.items():
        if key in table and opt["estimator"] != kind:
            _fail(key, table[key], f"is an option of estimator {kind!r}, the table chooses {opt['estimator']!r}")
    n, names = plant.nq, tuple(plant.joint_names)
    rate, T = law.rate_hz, law.period
    notes = []

    # ADC and calibration
    ch = np.asarray(cb.DEFAULT_PINS["adc_channels"][:n] if opt["adc_channels"] is None else opt["adc_channels"],
                    float).reshape(-1)
    if ch.size != n or np.any(ch != np.round(ch)):
        _fail("adc_channels", table.get("adc_channels"), f"give {n} whole AIN numbers 0..19, one per joint "
              f"({', '.join(names)})")
    channels = tuple(int(c) for c in ch)
    adc_pins = tuple(cb.AIN_PINS[c] for c in channels)
    for c, pin in zip(channels, adc_pins):
        if pin in cb.RESERVED_PINS:
            _fail("adc_channels", list(channels), f"AIN{c} is on {pin}, the EK-TM4C1294XL's "
                  f"{cb.RESERVED_PINS[pin]}; choose another channel")
    c_min = _per_joint("counts_at_min", opt["counts_at_min"], n, names)
    c_max = _per_joint("counts_at_max", opt["counts_at_max"], n, names)
    for key, arr in (("counts_at_min", c_min), ("counts_at_max", c_max)):
        if np.any(arr != np.round(arr)):
            _fail(key, table.get(key), "counts are whole numbers")
    if np.any(c_min == c_max):
        j = int(np.argmax(c_min == c_max))
        _fail("counts_at_max", table.get("counts_at_max", COUNTS_AT_MAX),
              f"joint {names[j]!r} has the same count at q_min and q_max: no calibration")
    q_lo, q_hi = np.array(plant.q_min, dtype=float), np.array(plant.q_max, dtype=float)
    turn = np.flatnonzero(np.asarray(getattr(plant, "continuous", ()) or [False] * n, dtype=bool))
    if turn.size:  # continuous joints: one turn of the potentiometer around the reference (CONTINUOUS_POLICY)
        q_lo[turn], q_hi[turn] = _turn_window(plant, reference, design_duration, turn)
        notes.append(CONTINUOUS_POLICY + " Here: " + ", ".join(
            f"{names[j]} [{q_lo[j]:.4g}, {q_hi[j]:.4g}] rad" for j in turn) + ".")
    if not (np.all(np.isfinite(q_lo)) and np.all(np.isfinite(q_hi))):
        raise ValueError(f"board: {plant.name} has a joint without position limits; the potentiometer "
                         "calibration maps the joint range onto the ADC counts")
    rad_per_count = (q_hi - q_lo) / (c_max - c_min)
    margin = opt["range_margin"]
    low = np.maximum(np.minimum(c_min, c_max) - margin, 0).astype(int)
    high = np.minimum(np.maximum(c_min, c_max) + margin, cb.ADC_FULL_SCALE).astype(int)
    v_max = np.asarray(plant.v_max, float)
    slew = opt["slew_limit"]
    step = np.where(np.isfinite(v_max), np.ceil(slew * v_max * T / np.abs(rad_per_count)) + 1, 65535)
    max_step = tuple(int(min(s, 65535)) for s in step)

    # PWM and pins
    load = int(round(PWM_CLOCK_HZ / opt["pwm_hz"])) - 1
    pwm_pins = _pins("pwm_pins", opt["pwm_pins"], n, names, cb.DEFAULT_PINS["pwm_pins"])
    for pin in pwm_pins:
        if pin not in cb.M0PWM_PINS:
            _fail("pwm_pins", opt["pwm_pins"], f"{pin} has no PWM output; the M0PWM pins are "
                  + ", ".join(f"{p} (M0PWM{x})" for p, x in cb.M0PWM_PINS.items()))
    dir_pins = _pins("dir_pins", opt["dir_pins"], n, names, cb.DEFAULT_PINS["dir_pins"])
    inb_pins = _pins("inb_pins", opt["inb_pins"], n, names, cb.DEFAULT_PINS["inb_pins"])
    enable_pins = _pins("enable_pins", opt["enable_pins"], n, names, cb.DEFAULT_PINS["enable_pins"])
    seen = {}
    for key, pins in (("adc_channels", adc_pins), ("pwm_pins", pwm_pins), ("dir_pins", dir_pins),
                      ("inb_pins", inb_pins), ("enable_pins", enable_pins)):
        for i, pin in enumerate(pins):
            if pin in seen:
                _fail(key, table.get(key, list(pins)), f"pin {pin} (joint {names[i]!r}) is used twice: also "
                      f"{seen[pin]}")
            seen[pin] = f"{key}[{i}] (joint {names[i]!r})"
    outputs = tuple(cb.M0PWM_PINS[pin] for pin in pwm_pins)

    # actuators and estimator
    k_act = (np.asarray(plant.tau_max, float) if opt["actuator_constant"] is None
             else _per_joint("actuator_constant", opt["actuator_constant"], n, names))
    if not np.all(np.isfinite(k_act)):
        raise ValueError(f"board: {plant.name} has a joint without an effort limit; give [board] "
                         "actuator_constant (N m per unit duty)")
    est = opt["estimator"]
    cutoff = (opt["cutoff_hz"] or rate / DEFAULT_CUTOFF_DIVISOR) if est == "filtered_difference" else None
    if cutoff is not None and cutoff >= rate / 2:
        _fail("cutoff_hz", cutoff, f"must be below half the loop rate ({rate / 2:g} Hz)")
    alpha = opt["alpha"] if est == "alpha_beta" else None
    beta = opt["beta"] if est == "alpha_beta" else None
    if beta is not None and beta >= 4 - 2 * alpha:
        _fail("beta", beta, f"the alpha-beta tracker is unstable for beta >= 4 - 2 alpha = {4 - 2 * alpha:g}")

    scale = float(opt["torque_scale"])
    if scale < 1.0:
        notes.append(f"Bring-up torque scale {scale:g}: the drivers get {scale:g} x the law's torque (torque -> "
                     f"duty divides by actuator_constant / {scale:g}); every loop of this build runs with it.")

    from codegen import telemetry

    try:
        tele = telemetry.plan(nq=n, has_margin=getattr(law, "certificate", None) is not None, rate_hz=rate,
                              telemetry_hz=opt["telemetry_hz"], baud=int(opt["telemetry_baud"]))
    except ValueError as exc:
        key = "telemetry_baud" if str(exc).startswith("telemetry_baud") else "telemetry_hz"
        _fail(key, table.get(key), str(exc))
    notes.append(f"Telemetry on UART0 (the debugger's virtual COM port, docs/TELEMETRY.md): {tele['frame_bytes']}-"
                 f"byte frames at {tele['hz']:g} Hz (every {tele['decimation']} steps), {tele['baud']} baud, "
                 f"{100 * tele['line_share']:.0f} % of the line." if tele["enabled"] else
                 "Telemetry: none (telemetry_hz = 0).")

    ref = _reference(reference, law, duration, opt["reference_storage"])
    obs = None
    if est == "observer":
        latency = T if opt["output_timing"] == "next_tick" else OBSERVER_PROVISIONAL_LATENCY * T
        obs = observer_law(plant, law, reference=reference, duration=design_duration, latency_s=latency,
                           rad_per_count=rad_per_count, actuator_constant=k_act, table=opt,
                           disturbance_rms=disturbance_rms)
    notes.append(f"Measured: the joint angles, by potentiometers on the 12-bit ADC, counts "
                 f"{[int(c) for c in c_min]} at q_min and {[int(c) for c in c_max]} at q_max "
                 f"({np.round(np.abs(rad_per_count), 6).tolist()} rad per count); a count outside the span by "
                 f"more than {margin} or a jump of more than {slew:g} x v_max x T is a sensor fault.")
    if obs is None:
        notes.append(("Velocity: filtered difference of the counts, first order, cut-off "
                      f"{cutoff:g} Hz." if est == "filtered_difference" else
                      f"Velocity: alpha-beta tracker, alpha = {alpha:g}, beta = {beta:g}.")
                     + " The law gets [measured q, estimated v].")
    else:
        notes.append(obs.extra["observer_notes"])
    notes.append(f"Drivers: PWM at {PWM_CLOCK_HZ / (load + 1):g} Hz ({load + 1} counts per period), torque = "
                 f"{np.round(k_act, 4).tolist()} N m x duty, direction bit per joint on INA, INB its "
                 f"complement; safe state {opt['safe_state']}: {cb.SAFE_STATES[opt['safe_state']]}.")
    notes.append("r(k) on the board: " + ("closed form (CasADi, float32 C)" if ref.kind == "closed_form" else
                                          f"table in flash ({ref.storage}, {ref.rows.shape[0]} rows, "
                                          f"{ref.table_bytes} bytes)") + ".")
    return cb.BoardSpec(
        nq=n, joint_names=names, rate_hz=float(rate), adc_channels=channels, adc_pins=adc_pins,
        counts_at_min=tuple(int(c) for c in c_min), counts_at_max=tuple(int(c) for c in c_max),
        q_at_min=tuple(float(v) for v in q_lo), q_at_max=tuple(float(v) for v in q_hi), range_margin=int(margin),
        counts_low=tuple(int(c) for c in low), counts_high=tuple(int(c) for c in high),
        rad_per_count=tuple(float(v) for v in rad_per_count), slew_limit=float(slew), max_step_counts=max_step,
        pwm_hz=float(opt["pwm_hz"]), pwm_clock_hz=int(PWM_CLOCK_HZ), pwm_load=load, pwm_pins=pwm_pins,
        pwm_outputs=outputs, pwm_generators=tuple(x // 2 for x in outputs), dir_pins=dir_pins,
        enable_pins=enable_pins, actuator_constant=tuple(float(k) for k in k_act), estimator=est,
        cutoff_hz=cutoff, alpha=alpha, beta=beta, reference=ref, notes=tuple(notes),
        output_timing=opt["output_timing"], observer=obs, inb_pins=inb_pins, safe_state=opt["safe_state"],
        torque_scale=scale, telemetry_hz=opt["telemetry_hz"], telemetry_baud=int(opt["telemetry_baud"]))


def _reference_samples(reference, law, duration: float, n: int) -> np.ndarray:
    """r(t) at ``n`` instants across the experiment, rows [q_d, v_d, a_d]."""
    f = reference.r if hasattr(reference, "r") else reference
    ts = np.linspace(0.0, max(duration - law.period, 0.0), n)
    return np.array([np.asarray(f(t), float).reshape(-1) for t in ts])


def observer_law(plant, law, *, reference, duration: float, latency_s: float, rad_per_count, actuator_constant,
                 table: dict, disturbance_rms=None):
    """The board's observer (:mod:`synth.observer`) as a law, from the ``[board]`` table's observer options.

    Its gain is designed at the reference's middle sample (q_d, v_d and the torque of a_d there); its default
    torque noise is :data:`OBSERVER_NOISE_FRACTION` of each joint's RMS torque along the reference and the
    experiment's disturbance RMS (root sum of squares), at least :data:`OBSERVER_NOISE_FLOOR` of its actuator
    constant.
    """
    from synth import observer

    n = plant.nq
    R = _reference_samples(reference, law, duration, OBSERVER_REFERENCE_SAMPLES)
    if R.shape[1] < 3 * n:
        raise ValueError(f"board: the observer needs r = [q_d, v_d, a_d] of {n} joints, the law's r has {R.shape[1]}")
    tau = np.array([np.asarray(plant.inverse_dynamics(r[:n], r[n:2 * n], r[2 * n:3 * n]), float).reshape(n)
                    for r in R])
    k_act = np.asarray(actuator_constant, float).reshape(n)
    if table.get("observer_torque_noise") is None:
        w = np.zeros(n) if disturbance_rms is None else np.asarray(disturbance_rms, float).reshape(n)
        model = OBSERVER_NOISE_FRACTION * np.sqrt(np.mean(tau ** 2, axis=0))
        sigma = np.maximum(np.hypot(model, w), OBSERVER_NOISE_FLOOR * k_act)
    else:
        sigma = _per_joint("observer_torque_noise", table["observer_torque_noise"], n, plant.joint_names)
    dist = bool(table.get("observer_disturbance", False))
    dn = table.get("observer_disturbance_noise")
    if dn is not None:
        dn = _per_joint("observer_disturbance_noise", dn, n, plant.joint_names)
    mid = R[len(R) // 2]
    od = observer.design(plant, period=law.period, latency_s=latency_s, rad_per_count=rad_per_count,
                         torque_noise=sigma, disturbance=dist, disturbance_noise=dn,
                         operating_point=(mid[:n], mid[n:2 * n], tau[len(R) // 2]))
    obs = observer.law(od)
    obs.extra["observer_notes"] = od.notes[0] + " The law gets the observer's [q, v]."
    obs.extra["observer_options"] = {"torque_noise": od.torque_noise.tolist(), "disturbance": dist,
                                     "disturbance_noise": (od.disturbance_noise.tolist() if dist else None)}
    obs.extra["observer_design"] = od
    return obs


def retimed_observer(spec: cb.BoardSpec, plant, law, latency_s: float) -> cb.BoardSpec:
    """The spec with its observer re-designed to predict over ``latency_s`` (the image's measured latency).

    The same noise options and operating point; only the latency (the split of the last period and the
    prediction to the landing instant) changes. A spec without an observer is returned as it is.
    """
    if spec.observer is None:
        return spec
    from dataclasses import replace as _replace

    from synth import observer

    od = spec.observer.extra["observer_design"]
    new = observer.design(plant, period=od.period, latency_s=latency_s, rad_per_count=od.rad_per_count,
                          torque_noise=od.torque_noise, disturbance=od.disturbance,
                          disturbance_noise=od.disturbance_noise if od.disturbance else None,
                          operating_point=od.operating_point)
    obs = observer.law(new)
    obs.extra.update({k: v for k, v in spec.observer.extra.items() if k != "observer"},
                     observer_notes=new.notes[0] + " The law gets the observer's [q, v].", observer_design=new)
    notes = tuple(obs.extra["observer_notes"] if n.startswith("Observer:") else n for n in spec.notes)
    return _replace(spec, observer=obs, notes=notes)


# ------------------------------------------------------------------------------------------------
# r(k) on the board against the experiment's r(t)

EPS_F32 = float(np.finfo(np.float32).eps)

#: a float32 table row against the double r(k T): the repeat tolerance of the table
#: (synth.references.joint_trajectory.PERIODIC_MATCH_REL) plus one float32 epsilon of the column's
#: scale for the rounding of the stored value (half an ulp of a value below the scale is below that)
REF_TABLE_F32_REL = PERIODIC_MATCH_REL + EPS_F32

#: an int16 table row: half a code step (the quantization), the repeat tolerance of the table, and
#: the float32 arithmetic of offset + step x code, 2 epsilons of the column's scale
REF_INT16_STEPS = 0.5
REF_INT16_F32_REL = PERIODIC_MATCH_REL + 2.0 * EPS_F32

#: a closed form evaluated in float32: t = k / rate is correctly rounded (half an ulp of t, times
#: |dr/dt|), and the expression rounds at each of its operations: measured up to 22 epsilons of the
#: column's scale beside the t term (the circle's a_d through acos and atan2, the biped's sinusoids);
#: 64 epsilons leave a margin of 3 and still flag a wrong term (> 1e-4 of the scale)
REF_CLOSED_FORM_EPS = 64.0


def reference_agreement(spec: cb.BoardSpec, board_reference, r, n_samples: int | None = None, *,
                        r_many=None) -> dict:
    """r(k) of the board against the experiment's r(k T), at every sample.

    Parameters
    ----------
    spec : codegen.board.BoardSpec
    board_reference : callable
        ``k -> r`` of the board (``codegen.board.HostBoard.reference``).
    r : callable
        The experiment's ``r(t)`` (``Scenario.reference``).
    n_samples : int, optional
        Samples compared (default: the reference's own, ``spec.reference.n_samples``).
    r_many : callable, optional
        ``ts -> (len(ts), nr)``: the same r at many times at once (``Scenario.references``),
        used instead of one call of ``r`` per sample.

    Returns
    -------
    dict
        ``samples``, ``kind``, ``max_abs_error`` and ``tolerance`` per
        column, ``max_error_over_tolerance`` (the worst column, <= 1 passes),
        ``worst`` (column and sample) and ``pass``.
    """
    ref = spec.reference
    n = ref.n_samples if n_samples is None else int(n_samples)
    ks = np.arange(n)
    if r_many is not None:
        R = np.asarray(r_many(ks / spec.rate_hz), float).reshape(n, -1)
    else:
        R = np.array([np.asarray(r(k / spec.rate_hz), float) for k in ks])
    B = np.array([board_reference(int(k)) for k in ks])
    err = np.abs(B - R)
    scale = np.maximum(np.abs(R).max(axis=0), np.finfo(float).tiny)
    if ref.kind == "table" and ref.storage == "float32":
        tol = REF_TABLE_F32_REL * scale
        how = f"float32 table: {REF_TABLE_F32_REL / EPS_F32:g} float32 eps of each column's scale"
    elif ref.kind == "table":
        _, step = ref.int16_offset_step
        tol = REF_INT16_STEPS * step.astype(float) + REF_INT16_F32_REL * scale
        how = (f"int16 table: {REF_INT16_STEPS:g} code step + {REF_INT16_F32_REL / EPS_F32:g} float32 eps of each "
               "column's scale")
    else:
        t_end = (ref.n_samples - 1) / spec.rate_hz
        rate = np.abs(np.diff(R, axis=0)).max(axis=0) * spec.rate_hz if n > 1 else np.zeros(R.shape[1])
        half_ulp_t = 0.5 * float(np.spacing(np.float32(max(t_end, 1e-30))))
        tol = REF_CLOSED_FORM_EPS * EPS_F32 * scale + half_ulp_t * rate
        how = (f"closed form in float32: {REF_CLOSED_FORM_EPS:g} float32 eps of each column's scale + half an ulp "
               f"of t ({half_ulp_t:.3g} s) x |dr/dt|")
    ratio = err / tol
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return {"samples": int(n), "kind": ref.kind, "tolerance_rule": how, "max_abs_error": err.max(axis=0).tolist(),
            "tolerance": tol.tolist(), "max_error_over_tolerance": float(ratio[k, j]),
            "worst": {"column": int(j), "sample": int(k), "board": float(B[k, j]), "python": float(R[k, j])},
            "pass": bool(ratio[k, j] <= 1.0)}


# ------------------------------------------------------------------------------------------------
# when the duty reaches the pins


#: the latency is the worst step time seen times (1 + this): the budget prices 25 samples of the
#: ideal-state run and the emulator the loop with the robot held at rest, and the loop may take a
#: costlier path through the wrapper's checks when the robot moves (biped6_hinf_block's walking run:
#: 26 % above its at-rest steps over 20 periods); firmware in the loop checks every step of its run
#: against the bound (ours)
LATENCY_MARGIN = 0.5


def output_latency(spec, budget, emulated_cycles: float | None = None) -> dict:
    """The output latency the board's loops are verified with (``[board] output_timing``).

    ``next_tick``: a full period (the duty computed at k is written at k + 1).
    ``end_of_step``: the step's worst time, the larger of the budget's cycle
    model (:mod:`codegen.budget`: ``cycles_per_step``, from the tick through
    the exception entry, the ADC conversions, the step, the I/O writes and
    the exception return: a bound on when the write happens) and the image's
    own SysTick handler on the emulator's instruction clock
    (``emulated_cycles``: :func:`codegen.emulator.loop_step_cycles`, the
    clock firmware in the loop checks every step against; it prices the
    ADC polling loop instruction by instruction, so it reads up to ~40 %
    above the budget), plus :data:`LATENCY_MARGIN`, at the configured core
    clock. Without a target build (no cycle count) the bound is the period:
    the loop is then verified as if the duty came a period late.

    Returns
    -------
    dict
        ``output_timing``, ``latency_s``, ``latency_cycles`` (None for a
        period), ``share_of_period``, ``source``.
    """
    T = spec.period
    cycles = budget.get("cycles_per_step") if isinstance(budget, dict) else None
    if spec.output_timing == "next_tick":
        return {"output_timing": "next_tick", "latency_s": T, "latency_cycles": None, "share_of_period": 1.0,
                "source": "the duty computed at sample k is written at the tick of k + 1"}
    if cycles is None or cycles >= T * CPU_HZ:
        return {"output_timing": "end_of_step", "latency_s": T, "latency_cycles": None, "share_of_period": 1.0,
                "source": "no cycle count of the step within the period (no target build, or an overrun): "
                          "bounded by the period"}
    worst = max(float(cycles), float(emulated_cycles or 0.0))
    bound = min(worst * (1.0 + LATENCY_MARGIN), T * CPU_HZ)
    lat = bound / CPU_HZ
    return {"output_timing": "end_of_step", "latency_s": lat, "latency_cycles": int(math.ceil(bound)),
            "share_of_period": lat / T, "step_cycles": int(cycles),
            "emulated_step_cycles": None if emulated_cycles is None else int(emulated_cycles),
            "source": f"the step's worst time, tick to return with the I/O writes (the larger of the budget's "
                      f"{int(cycles)} cycles and the image's {int(emulated_cycles or 0)} on the emulator's "
                      f"clock), plus {100 * LATENCY_MARGIN:g} %, at {CPU_HZ / 1e6:g} MHz"}
