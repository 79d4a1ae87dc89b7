"""Joint calibration from the board itself: the calibration image, its stream, the stops, the design file.

The calibration image (``[board]`` as the design has it, ``image =
"calibration"``: :func:`build_image`) never enables a driver -- the I/O
layer's ``<p>_io_write``, the only code that drives an enable pin high, is
not linked in, and the enable pins stay low from ``<p>_io_init`` on -- and
sends every joint's raw ADC counts on the telemetry (docs/TELEMETRY.md,
flags bit 1). The person moves each joint by hand to its q_min stop, holds
it, then to its q_max stop and holds it; :func:`stops` finds in the stream,
per joint, the lowest and the highest count held for :data:`HOLD_S` (a
single-sample glitch is not a stop) and which of the two came first (that
one is q_min's: a reversed potentiometer reads fewer counts at q_max);
:func:`check_span` refuses a calibration the design cannot use;
``synth-calibrate`` (:mod:`verify.driver.calibrate`) writes ``counts_at_min``
and ``counts_at_max`` into the design file.

:func:`emulated_recording` runs the calibration image in the emulated
TM4C1294 while a scripted person moves the joints (the recorded stream the
tests calibrate from, and a way to try the command without a board).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from codegen import telemetry
from codegen.board import ADC_FULL_SCALE

__all__ = ["HOLD_S", "RESOLUTION_FACTOR", "build_image", "drivers_off_run", "emulated_recording", "stops",
           "check_span", "CalibrationError"]

#: a stop is a count held this long (ours: a person holds a joint at its stop for a second; half of it is
#: far longer than a glitch of one sample)
HOLD_S = 0.5
#: the measured span may give at most this many times the radians per count the design was verified with
#: (ours: a coarser angle than that is a different loop; build and verify the design with it first, or use
#: more of the potentiometer's travel)
RESOLUTION_FACTOR = 2.0


class CalibrationError(ValueError):
    """A stream or a span the calibration cannot use, with what to do."""


def build_image(st, spec, out_dir):
    """The calibration image of a design: :func:`codegen.emit` with the design's board and ``image = "calibration"``.

    Parameters
    ----------
    st : verify.driver.stages.Stages
        The prepared design (its law: the image links the board layer's calibration, not the loop).
    spec : codegen.board.BoardSpec
    out_dir : str

    Returns
    -------
    (codegen.Artifacts, codegen.board.BoardSpec)
        The build (``firmware/<prefix>.elf`` to flash) and the calibration image's board.
    """
    import codegen

    cal = dataclasses.replace(spec, image="calibration", safe_state="coast")
    art = codegen.emit(st.law, out_dir, prefix=st.cfg["codegen"]["prefix"], board=cal)
    return art, cal


def drivers_off_run(art, spec, counts_of_t, duration_s, *, emulator=None):
    """Run the calibration image in the emulated TM4C1294 and check its drivers at every period.

    Parameters
    ----------
    art : codegen.Artifacts
    spec : codegen.board.BoardSpec
    counts_of_t : callable
        ``t -> counts (nq,)``: what the potentiometers read at time t.
    duration_s : float

    Returns
    -------
    dict
        ``stream`` (the bytes UART0 sent), ``periods``, ``enable_low_every_period``
        (every enable pin a driven output at low level after every period),
        ``pwm_off_every_period``, ``io_write_linked`` (False: the code that
        enables a driver is not in the image), ``fw_fault``, ``frames``.
    """
    from codegen.emulator import Tm4c1294

    emu = (emulator or Tm4c1294)(art.target_elf)
    boot = emu.boot()
    if not boot["loop_started"] or boot["violations"]:
        raise CalibrationError(f"the calibration image did not start its loop: {boot['violations']}")
    period = 1.0 / spec.rate_hz
    cyc = period * float(emu.sysclk_hz)
    first = emu.systick_enabled_at + round(cyc)
    emu.run_until(first)
    n = int(round(duration_s / period))
    en_low = pwm_off = True
    for k in range(n):
        c = np.asarray(counts_of_t(k * period), dtype=int)
        emu.analog_inputs = {ch: int(v) for ch, v in zip(spec.adc_channels, c)}
        emu.run_until(first + round((k + 1) * cyc))
        en_low &= all(emu.pin(p) == (True, False) for p in spec.enable_pins)
        pwm_off &= all(emu.pwm_duty(o, p) == 0.0 for o, p in zip(spec.pwm_outputs, spec.pwm_pins))
    stream = emu.uart0.received()
    frames, info = telemetry.decode(stream)
    return {"stream": stream, "periods": n, "enable_low_every_period": bool(en_low),
            "pwm_off_every_period": bool(pwm_off), "io_write_linked": f"{art.prefix}_io_write" in emu.symbols,
            "fw_fault": emu.read_u32(f"{art.prefix}_fw_fault"), "frames": len(frames), "decode": info}


def emulated_recording(art, spec, *, hold_s=1.0, move_s=1.0, lows=None, highs=None, noise=1.0, seed=0):
    """A calibration session on the emulated board: the stream a person moving every joint to its stops makes.

    Joint by joint, in order: from mid-span to ``lows[j]`` (moving for ``move_s``), held ``hold_s``, to
    ``highs[j]``, held ``hold_s``, back to mid-span; the other joints rest at mid-span. ``noise``: counts RMS
    of the ADC (seeded).

    Returns
    -------
    (bytes, dict)
        The stream and :func:`drivers_off_run`'s checks.
    """
    n = spec.nq
    lows = np.asarray(spec.counts_at_min if lows is None else lows, float)
    highs = np.asarray(spec.counts_at_max if highs is None else highs, float)
    mid = 0.5 * (lows + highs)
    seg = 3 * move_s + 2 * hold_s
    rng = np.random.default_rng(seed)

    def counts(t):
        c = mid.copy()
        j = int(t // seg)
        if j < n:
            s = t - j * seg
            path = [(move_s, mid[j], lows[j]), (hold_s, lows[j], lows[j]), (move_s, lows[j], highs[j]),
                    (hold_s, highs[j], highs[j]), (move_s, highs[j], mid[j])]
            for dur, a, b in path:
                if s <= dur:
                    c[j] = a + (b - a) * s / dur
                    break
                s -= dur
        return np.clip(np.rint(c + noise * rng.standard_normal(n)), 0, ADC_FULL_SCALE)

    run = drivers_off_run(art, spec, counts, n * seg + move_s)
    return run.pop("stream"), run


def stops(frames, *, nq, rate_hz, decimation, hold_s=HOLD_S) -> dict:
    """Per joint, the lowest and highest count held for ``hold_s``, and which came first.

    Parameters
    ----------
    frames : list of codegen.telemetry.Frame
        The calibration image's frames (flags bit 1), in stream order.
    nq, rate_hz, decimation
        The design's joints and loop rate, the telemetry's decimation (frames are ``decimation / rate_hz`` apart).

    Returns
    -------
    dict
        ``counts_at_min``, ``counts_at_max`` (lists of int: the first-reached stop is q_min's),
        ``low``, ``high``, ``frames``, ``hold_frames``.

    Raises
    ------
    CalibrationError
        No calibration frames, frames of another joint count, or a joint that held no stop.
    """
    cal = [f for f in frames if f.calibration]
    if not cal:
        raise CalibrationError("no frame of the calibration image in the stream (flags bit 1): flash the image "
                               "synth-calibrate --build wrote, and read its port")
    if any(len(f.counts) != nq for f in cal):
        raise CalibrationError(f"frames of {len(cal[0].counts)} joints; the design has {nq}: the image of another "
                               "design")
    w = max(1, int(math.ceil(hold_s * rate_hz / decimation)))
    if len(cal) < 2 * w:
        raise CalibrationError(f"{len(cal)} frames ({len(cal) * decimation / rate_hz:.2g} s): too short to hold "
                               f"two stops of {hold_s:g} s per joint")
    c = np.array([f.counts for f in cal], dtype=float)
    out = {"counts_at_min": [], "counts_at_max": [], "low": [], "high": [], "frames": len(cal), "hold_frames": w}
    for j in range(nq):
        win = np.lib.stride_tricks.sliding_window_view(c[:, j], w)
        held_low = win.max(axis=1)    # the highest count of the window: the window sits at or below it
        held_high = win.min(axis=1)
        lo, hi = float(held_low.min()), float(held_high.max())
        t_lo, t_hi = int(np.argmin(held_low)), int(np.argmax(held_high))
        lo_c = int(round(np.median(c[t_lo:t_lo + w, j])))
        hi_c = int(round(np.median(c[t_hi:t_hi + w, j])))
        out["low"].append(lo_c)
        out["high"].append(hi_c)
        first_low = t_lo < t_hi
        out["counts_at_min"].append(lo_c if first_low else hi_c)
        out["counts_at_max"].append(hi_c if first_low else lo_c)
        if hi - lo < 1:
            raise CalibrationError(f"joint {j}: its count never moved ({lo:.0f}): was it moved to both stops?")
    return out


def check_span(spec, counts_at_min, counts_at_max) -> list[str]:
    """Why a measured calibration cannot be used (empty: it can).

    Against the potentiometer's range: both stops at least ``range_margin``
    counts inside 0..4095 (the ends are what a broken wire or a short reads,
    and the firmware's accepted span is the calibrated one widened by the
    margin). Against the joint's range and the design's resolution: the span
    gives the joint's range in at most :data:`RESOLUTION_FACTOR` x the
    radians per count the design was verified with.
    """
    out = []
    m = spec.range_margin
    for j, name in enumerate(spec.joint_names):
        a, b = int(counts_at_min[j]), int(counts_at_max[j])
        for what, c in (("q_min", a), ("q_max", b)):
            if not m <= c <= ADC_FULL_SCALE - m:
                out.append(f"joint {name!r}: {c} counts at its {what} stop, within range_margin = {m} of the "
                           f"ADC's end (0 or {ADC_FULL_SCALE}): the potentiometer's travel ends before the joint's "
                           "(shift the pot on its shaft, or check its wiring)")
        span = abs(b - a)
        joint = abs(spec.q_at_max[j] - spec.q_at_min[j])
        verified = abs(spec.rad_per_count[j])
        if span == 0 or joint / span > RESOLUTION_FACTOR * verified:
            need = int(math.ceil(joint / (RESOLUTION_FACTOR * verified)))
            out.append(f"joint {name!r}: a span of {span} counts for its {joint:.4g} rad range gives "
                       f"{joint / max(span, 1):.4g} rad per count; the design was verified at {verified:.4g} "
                       f"(a span of {abs(spec.counts_at_max[j] - spec.counts_at_min[j])} counts) and takes at most "
                       f"{RESOLUTION_FACTOR:g} x that: at least {need} counts (more of the potentiometer's travel "
                       "over the joint's, e.g. a gear, or a design verified at the coarser resolution)")
    return out
