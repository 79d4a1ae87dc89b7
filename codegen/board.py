"""The board layer of a robot design: pin map, calibration, estimator, r(k), as portable float32 C.

What the firmware does every period (docs: FIRMWARE.md): the I/O layer
writes the duty computed at the previous step, reads the ADC sequencer
(one raw 12-bit count per joint) and calls ``<p>_fw_step`` (this module's
C, rendered from ``templates/board.{h,c}.j2``, built for the host and the
target):

1. counts -> rad by a per-joint linear calibration; a count outside the
   calibrated span widened by a margin, or one that moved farther than
   the joint can move in one period (a glitch), is a sensor fault;
2. velocity estimate from the counts (the rig measures no velocity):
   a first-order filtered difference, an alpha-beta tracker, or the
   model-based observer of :mod:`synth.observer` (the robot's dynamics
   predicted with the torque the pins carried, corrected by a Kalman
   gain, handed to the law at the instant its torque lands), printed
   with the law's printer and wrapper as ``<p>_obs_law.{c,h}`` and
   ``<p>_obs_controller.{c,h}``;
3. r(k) generated on the board: a CasADi closed form of t printed as
   float32 C, or a table of float32 (or scaled int16) rows in flash at the
   loop rate, with repeated stretches (a periodic gait) stored once;
4. the law's wrapper ``<p>_step``;
5. torque -> duty in [0, 1] (rounded to the PWM's counts) and a direction
   bit, by a per-joint actuator constant (N m per unit duty);
6. any fault (sensor, non-finite, the law's FAULT) latches the safe state:
   drivers off (duty 0, enable pins low), the status says why, until
   ``<p>_board_init``.

:class:`BoardSpec` holds every number of it, already validated; it is
built from a design file's ``[board]`` table by :mod:`verify.board.table` (the
stages only import backwards: codegen never imports synth, so the option
schema lives there). This module also has the TM4C1294NCPDT / EK-TM4C1294XL
pin tables (:data:`AIN_PINS`, :data:`M0PWM_PINS`, :data:`GPIO_PINS`,
:data:`RESERVED_PINS`), the C rendering (:func:`write_sources`) and the
ctypes binding of the host build (:class:`HostBoard`).

Pin map (defaults; joint i in the order of q, up to 8 joints; the header
positions, :mod:`codegen.launchpad`, are in docs/WIRING.md):

====== ========== ============= ========= ========= ===========
joint  ADC        PWM           INA       INB       enable
====== ========== ============= ========= ========= ===========
0      AIN0 PE3   M0PWM1 PF1    PL0       PH2       PM0
1      AIN1 PE2   M0PWM2 PF2    PL1       PN2       PM1
2      AIN2 PE1   M0PWM3 PF3    PL2       PN3       PM2
3      AIN3 PE0   M0PWM4 PG0    PL3       PP2       PM3
4      AIN8 PE5   M0PWM5 PG1    PL4       PH3       PM4
5      AIN9 PE4   M0PWM6 PK4    PL5       PA6       PM5
6      AIN10 PB4  M0PWM7 PK5    PH0       PQ3       PM6
7      AIN11 PB5  M0PWM0 PF0    PH1       PP3       PM7
====== ========== ============= ========= ========= ===========

The VNH5019 carrier (seed 003 Sec. II: Pololu's, PWM > 20 kHz) takes PWM,
INA, INB and EN: INA is the direction pin (``dir_pins``) and INB its own
GPIO (``inb_pins``) driven to its complement, so a standard carrier needs
no extra part; dir = 0 gives positive torque. The enable pin drives the
carrier's EN/DIAG lines (ENA and ENB joined; low: both half bridges off).
The safe state (``safe_state``) is ``coast``, EN low, or ``brake``: INA =
INB = 1 with EN high (the VNH5019's brake to VCC: both high-side switches
on whatever PWM does; PWM stays off). PF0 (M0PWM0, joint 7) also lights
the board's LED D4.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import os

import numpy as np

from .cfloat import c_float
from .errors import CodegenError

__all__ = ["ADC_FULL_SCALE", "AIN_PINS", "M0PWM_PINS", "GPIO_PINS", "RESERVED_PINS", "DEFAULT_PINS", "SAFE_STATES",
           "PWM_PCTL", "MAX_JOINTS", "STATUS_SENSOR_FAULT", "STATUS_DRIVERS_OFF", "BoardReference",
           "BoardSpec", "write_sources", "source_files", "HostBoard"]

#: TM4C129 ADC: 12 bits (seed 003 Sec. II: "dual 12-bit 2MSPS ADCs"), codes 0..4095
ADC_FULL_SCALE = 4095
#: sample sequencer 0 takes 8 steps and PWM module 0 has 8 outputs: at most 8 joints per board
MAX_JOINTS = 8

#: analog inputs of the TM4C1294NCPDT (datasheet, "ADC signals"): AINx -> pin
AIN_PINS = {0: "PE3", 1: "PE2", 2: "PE1", 3: "PE0", 4: "PD7", 5: "PD6", 6: "PD5", 7: "PD4", 8: "PE5", 9: "PE4",
            10: "PB4", 11: "PB5", 12: "PD3", 13: "PD2", 14: "PD1", 15: "PD0", 16: "PK0", 17: "PK1", 18: "PK2",
            19: "PK3"}
#: PWM module 0 outputs (datasheet, "PWM signals"): pin -> M0PWMx; generator = x // 2
M0PWM_PINS = {"PF0": 0, "PF1": 1, "PF2": 2, "PF3": 3, "PG0": 4, "PG1": 5, "PK4": 6, "PK5": 7}
#: GPIOPCTL port-mux value of M0PWMx on those pins (datasheet, "GPIO pins and alternate functions")
PWM_PCTL = 6
#: the GPIO pins of the 128-pin TM4C1294NCPDT: port -> number of pins (bits 0 .. n-1)
GPIO_PINS = {"A": 8, "B": 6, "C": 8, "D": 8, "E": 6, "F": 5, "G": 2, "H": 4, "J": 2, "K": 8, "L": 8, "M": 8,
             "N": 6, "P": 6, "Q": 5}
#: pins the EK-TM4C1294XL uses for itself, refused in a [board] table: pin -> why
RESERVED_PINS = {
    "PA0": "UART0 RX to the debugger's virtual COM port", "PA1": "UART0 TX to the debugger's virtual COM port",
    "PC0": "JTAG/SWD TCK", "PC1": "JTAG/SWD TMS", "PC2": "JTAG TDI", "PC3": "JTAG/SWD TDO",
    "PD7": "NMI, locked (GPIOLOCK) after reset", "PB0": "USB0 VBUS", "PB1": "USB0 ID",
    "PL6": "USB0 D+ (not routed to a header)", "PL7": "USB0 D- (not routed to a header)",
    "PJ0": "user switch SW1", "PJ1": "user switch SW2",
}
#: default pins of joint i (module docstring): ADC channel, PWM pin, direction pin (INA), INB pin, enable
#: pin; every one on a BoosterPack header but PF0 (breakout row X11; codegen.launchpad), INB next to INA on
#: the same header where a free pin is there
DEFAULT_PINS = {
    "adc_channels": (0, 1, 2, 3, 8, 9, 10, 11),
    "pwm_pins": ("PF1", "PF2", "PF3", "PG0", "PG1", "PK4", "PK5", "PF0"),
    "dir_pins": ("PL0", "PL1", "PL2", "PL3", "PL4", "PL5", "PH0", "PH1"),
    "inb_pins": ("PH2", "PN2", "PN3", "PP2", "PH3", "PA6", "PQ3", "PP3"),
    "enable_pins": ("PM0", "PM1", "PM2", "PM3", "PM4", "PM5", "PM6", "PM7"),
}
#: what the drivers are put in on a fault (BoardSpec.safe_state): the reason of each
SAFE_STATES = {
    "coast": "EN low: both half bridges of every carrier off (outputs open, the joint free); the state the "
             "EN pull-down also holds while the TM4C1294 is in reset or not yet running, so it needs no code",
    "brake": "INA = INB = 1 with EN high: the VNH5019's brake to VCC (both high-side switches on, shorting the "
             "motor: a back-driven joint is damped); PWM stays off, which the brake does not need (a 0 on PWM "
             "only turns the low-side switches off). Needs the TM4C1294 running to drive EN high: at reset, "
             "boot and in the calibration image the drivers coast",
}

#: status bits the board adds to the wrapper's (SATURATED 1, NONFINITE_INPUT 2, FAULT 4)
STATUS_SENSOR_FAULT = 8
STATUS_DRIVERS_OFF = 16
#: wrapper status bits that put the drivers off (latched): NONFINITE_INPUT | FAULT
_LAW_FAULT_BITS = 2 | 4
#: int16 storage of a table: codes -32767..32767 (-32768 unused, so the code range is symmetric)
INT16_CODES = 32767


def parse_pin(name: str):
    """``"PF1"`` -> ``("F", 1)``; ValueError naming what is wrong."""
    if not (isinstance(name, str) and len(name) == 3 and name[0] == "P" and name[2].isdigit()):
        raise ValueError(f"{name!r} is not a pin name like 'PF1' (P, the port letter, the bit)")
    port, bit = name[1], int(name[2])
    if port not in GPIO_PINS or bit >= GPIO_PINS[port]:
        raise ValueError(f"{name!r} is not a pin of the TM4C1294NCPDT (ports "
                         + ", ".join(f"P{p}0-P{p}{n - 1}" for p, n in GPIO_PINS.items()) + ")")
    return port, bit


@dataclasses.dataclass(frozen=True, eq=False)
class BoardReference:
    """r(k) as the board generates it.

    Attributes
    ----------
    kind : {"closed_form", "table"}
    n_samples : int
        Samples of the experiment, ``k = 0 .. n_samples - 1``; past them the
        last one is held (r(k) = r(n_samples - 1)).
    function : casadi.Function or None
        closed_form: ``t -> r`` (one scalar input, an (nr, 1) output),
        evaluated on the board at ``t = min(k, n_samples - 1) / rate_hz`` in float32.
    rows : numpy.ndarray or None
        table: the stored rows (n_rows, nr), double (rounded to float32 or
        int16 codes when printed).
    segments : tuple of (start, offset, length, count)
        table: row of sample k = ``rows[offset + (k - start) % length]`` for
        ``start <= k < start + count`` (see ``synth.references.ReferenceTable``).
    storage : {"float32", "int16"}
        table: float32 rows, or int16 codes with a per-column offset and step.
    max_repeat_error : numpy.ndarray or None
        table: largest |r(k) - stored row| per column over the repeated samples.
    """

    kind: str
    n_samples: int
    function: object = None
    rows: np.ndarray | None = None
    segments: tuple = ()
    storage: str = "float32"
    max_repeat_error: np.ndarray | None = None

    def __post_init__(self):
        if self.kind not in ("closed_form", "table"):
            raise ValueError(f"board reference kind must be 'closed_form' or 'table', got {self.kind!r}")
        if self.n_samples < 1:
            raise ValueError("board reference: at least one sample")
        if self.kind == "table":
            if self.storage not in ("float32", "int16"):
                raise ValueError(f"board reference storage must be 'float32' or 'int16', got {self.storage!r}")
            rows = np.asarray(self.rows, float)
            if rows.ndim != 2 or not np.all(np.isfinite(rows)):
                raise ValueError("board reference: rows must be a finite (n_rows, nr) array")
            if self.storage == "float32" and not np.all(np.isfinite(rows.astype(np.float32))):
                raise ValueError("board reference: a row value overflows float32")
            covered = 0
            for start, offset, length, count in self.segments:
                if start != covered or length < 1 or count < 1 or offset + min(length, count) > len(rows):
                    raise ValueError(f"board reference: segments {self.segments} do not tile 0..{self.n_samples - 1}")
                covered += count
            if covered != self.n_samples:
                raise ValueError(f"board reference: segments cover {covered} samples, not {self.n_samples}")
            rows.setflags(write=False)
            object.__setattr__(self, "rows", rows)
        elif self.function is None or self.function.n_in() != 1 or self.function.n_out() != 1:
            raise ValueError("board reference: a closed form is a casadi.Function t -> r")

    @property
    def nr(self) -> int:
        return int(self.function.size1_out(0)) if self.kind == "closed_form" else int(self.rows.shape[1])

    @property
    def int16_offset_step(self):
        """Per column ``(offset, step)`` of the int16 codes: value = offset + step * code."""
        lo, hi = self.rows.min(axis=0), self.rows.max(axis=0)
        offset = 0.5 * (lo + hi)
        # one code of room at each end: offset and step are rounded to float32 below
        step = np.where(hi > lo, (hi - lo) / (2 * INT16_CODES - 2), 1.0)
        return offset.astype(np.float32), step.astype(np.float32)

    def stored_values(self) -> np.ndarray:
        """The rows as the board holds them: int16 codes (int) or float32 values."""
        if self.storage == "float32":
            return self.rows.astype(np.float32)
        offset, step = self.int16_offset_step
        codes = np.rint((self.rows - offset.astype(float)) / step.astype(float))
        return np.clip(codes, -INT16_CODES, INT16_CODES).astype(np.int16)

    def rows_as_read(self) -> np.ndarray:
        """The rows as the board reads them back (float32 arithmetic), as float64."""
        v = self.stored_values()
        if self.storage == "float32":
            return v.astype(np.float64)
        offset, step = self.int16_offset_step
        return (offset + step * v.astype(np.float32)).astype(np.float64)

    @property
    def table_bytes(self) -> int:
        """Flash of the table: rows, segments (4 words each), int16 offsets and steps."""
        if self.kind != "table":
            return 0
        per = 4 if self.storage == "float32" else 2
        extra = 8 * self.nr if self.storage == "int16" else 0
        return per * self.rows.size + 16 * len(self.segments) + extra

    def summary(self) -> dict:
        out = {"kind": self.kind, "n_samples": self.n_samples}
        if self.kind == "table":
            out.update(storage=self.storage, stored_rows=int(self.rows.shape[0]),
                       segments=[list(s) for s in self.segments], table_bytes=self.table_bytes,
                       max_repeat_error=np.asarray(self.max_repeat_error, float).tolist()
                       if self.max_repeat_error is not None else None)
        return out

    def digest_parts(self):
        yield f"{self.kind}:{self.n_samples}:{self.storage}".encode()
        if self.kind == "closed_form":
            yield self.function.serialize().encode()
        else:
            yield np.ascontiguousarray(self.stored_values()).tobytes()
            yield json.dumps([list(s) for s in self.segments]).encode()


#: when the duty reaches the pins (BoardSpec.output_timing)
OUTPUT_TIMINGS = ("end_of_step", "next_tick")
#: the velocity estimators the board layer prints (BoardSpec.estimator)
ESTIMATORS = ("filtered_difference", "alpha_beta", "observer")


def observer_prefix(prefix: str) -> str:
    """The symbol prefix of a board's observer: ``<prefix>_obs`` (every symbol still starts with the design's)."""
    return f"{prefix}_obs"


@dataclasses.dataclass(frozen=True, eq=False)
class BoardSpec:
    """Every number of a robot design's board layer, validated (built by :func:`verify.board.table.board_spec`).

    Attributes
    ----------
    nq : int
        Measured joints (one ADC channel, one driver each).
    joint_names : tuple of str
    rate_hz : float
        Loop rate (Hz), the law's.
    adc_channels : tuple of int
        AINx of each joint (ADC0 sample sequencer 0, step i = joint i).
    adc_pins : tuple of str
        The pins of those channels (:data:`AIN_PINS`).
    counts_at_min, counts_at_max : tuple of int
        Calibration: the ADC count at each joint's q_min and q_max (a
        reversed pot has counts_at_min > counts_at_max).
    q_at_min, q_at_max : tuple of float
        The joint angles those counts stand for (the plant's limits), rad.
    range_margin : int
        A count more than this outside [counts_at_min, counts_at_max] is a sensor fault.
    counts_low, counts_high : tuple of int
        The accepted counts per joint (the span widened by the margin, within 0..4095).
    rad_per_count : tuple of float
        Calibration slope per joint (negative for a reversed pot).
    slew_limit : float
        A reading that moved more than slew_limit x v_max x T since the
        previous sample (plus one count of quantization) is a glitch.
    max_step_counts : tuple of int
        That bound in counts per joint (65535: no bound, the joint has no velocity limit).
    pwm_hz : float
        Requested PWM frequency (Hz); ``pwm_hz_actual`` is what the counter gives.
    pwm_clock_hz : int
        PWM counter clock (the system clock, divider 1).
    pwm_load : int
        PWMnLOAD in count-down mode: pwm_clock_hz / pwm_hz - 1 (rounded); the
        period is pwm_load + 1 counts, the duty resolution 1 / (pwm_load + 1).
    pwm_pins, pwm_outputs, pwm_generators : tuple
        Pin, M0PWMx and PWM generator (x // 2) of each joint.
    dir_pins, inb_pins, enable_pins : tuple of str
        GPIO outputs of each joint: direction (INA), INB (driven to NOT INA while running) and
        enable (EN/DIAG, ENA and ENB joined).
    actuator_constant : tuple of float
        N m per unit duty per joint: torque = constant x duty x (dir ? -1 : 1).
    estimator : {"filtered_difference", "alpha_beta", "observer"}
    cutoff_hz : float or None
        filtered_difference: v(k) = a v(k-1) + (1 - a)(q(k) - q(k-1)) / T, a = exp(-2 pi cutoff T).
    alpha, beta : float or None
        alpha_beta: q_p = q_h + T v; e = q(k) - q_p; q_h = q_p + alpha e; v += (beta / T) e.
    observer : synth.law.Law or None
        observer: the observer's step as a law (read by attribute only, as the law is:
        :func:`synth.observer.law`), x = [q_meas, tau_a, tau_b, first], z = its state, u = the
        [q, v] the law gets; None for the other estimators.
    output_timing : {"end_of_step", "next_tick"}
        When the step's duty reaches the pins: as soon as the step ends (the
        latency is the step's time) or at the next tick (a full period).
    latency_s : float or None
        ``end_of_step``: the bound on the time from the tick to the write that
        the loops are run with (set from the image's cycle count,
        :func:`verify.board.table.output_latency`; None: not known yet, the period
        is the bound). Not part of the sources or their digest.
    reference : BoardReference
    notes : tuple of str
        What was chosen and why (report lines).
    safe_state : {"coast", "brake"}
        What a fault puts the drivers in (:data:`SAFE_STATES`).
    torque_scale : float
        Bring-up scale, 0 < s <= 1: torque -> duty commands s x the law's torque
        (duty = s |u| / actuator_constant); 1 outside bring-up.
    telemetry_hz : float or None
        Frames per second on UART0 (:mod:`codegen.telemetry`; None: its default rate, 0: none).
    telemetry_baud : int
        UART0's baud rate.
    image : {"run", "calibration"}
        The firmware built: the loop, or the calibration image (drivers never
        enabled, the raw counts on the telemetry: ``synth-calibrate``).
    """

    nq: int
    joint_names: tuple
    rate_hz: float
    adc_channels: tuple
    adc_pins: tuple
    counts_at_min: tuple
    counts_at_max: tuple
    q_at_min: tuple
    q_at_max: tuple
    range_margin: int
    counts_low: tuple
    counts_high: tuple
    rad_per_count: tuple
    slew_limit: float
    max_step_counts: tuple
    pwm_hz: float
    pwm_clock_hz: int
    pwm_load: int
    pwm_pins: tuple
    pwm_outputs: tuple
    pwm_generators: tuple
    dir_pins: tuple
    enable_pins: tuple
    actuator_constant: tuple
    estimator: str
    cutoff_hz: float | None
    alpha: float | None
    beta: float | None
    reference: BoardReference
    notes: tuple = ()
    output_timing: str = "next_tick"
    latency_s: float | None = None
    observer: object = None
    inb_pins: tuple = ()
    safe_state: str = "coast"
    torque_scale: float = 1.0
    telemetry_hz: float | None = None
    telemetry_baud: int = 115200
    image: str = "run"

    def __post_init__(self):
        n = self.nq
        if not 1 <= n <= MAX_JOINTS:
            raise ValueError(f"board: {n} joints; a board drives 1 to {MAX_JOINTS}")
        for f in ("joint_names", "adc_channels", "adc_pins", "counts_at_min", "counts_at_max", "q_at_min",
                  "q_at_max", "counts_low", "counts_high", "rad_per_count", "max_step_counts", "pwm_pins",
                  "pwm_outputs", "pwm_generators", "dir_pins", "inb_pins", "enable_pins", "actuator_constant"):
            if len(getattr(self, f)) != n:
                raise ValueError(f"board: {f} has {len(getattr(self, f))} entries for {n} joints")
        if not 0 < self.pwm_load < 65536:
            raise ValueError(f"board: PWM load {self.pwm_load} does not fit the 16-bit PWM counter")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"board: unknown estimator {self.estimator!r}, one of {ESTIMATORS}")
        if (self.estimator == "observer") != (self.observer is not None):
            raise ValueError("board: the observer's step is given exactly when estimator = 'observer'")
        if self.observer is not None:
            o = self.observer
            if (o.nx, o.nr, o.nu, o.period) != (3 * n + 1, 0, 2 * n, self.period):
                raise ValueError(f"board: the observer maps (x[{o.nx}], r[{o.nr}]) -> u[{o.nu}] at {o.period} s; "
                                 f"the board needs x = [q_meas, tau_a, tau_b, first] ({3 * n + 1}), no r, u = "
                                 f"[q, v] ({2 * n}) at {self.period} s")
        if self.output_timing not in OUTPUT_TIMINGS:
            raise ValueError(f"board: output_timing {self.output_timing!r}, one of {OUTPUT_TIMINGS}")
        if self.safe_state not in SAFE_STATES:
            raise ValueError(f"board: safe_state {self.safe_state!r}, one of {tuple(SAFE_STATES)}")
        if self.image not in ("run", "calibration"):
            raise ValueError(f"board: image {self.image!r}: 'run' or 'calibration'")
        if not 0.0 < self.torque_scale <= 1.0:
            raise ValueError(f"board: torque_scale {self.torque_scale!r}: 0 < s <= 1 (a bring-up scale only "
                             "reduces the torque)")

    # -- derived numbers ---------------------------------------------------------------------------

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def switch_at(self) -> float | None:
        """When the torque changes inside a period (s after the tick): None for ``next_tick`` (it
        changes at the tick, a period late), the latency for ``end_of_step`` (the period while unknown)."""
        if self.output_timing == "next_tick":
            return None
        return min(self.latency_s if self.latency_s is not None else self.period, self.period)

    @property
    def pwm_period_counts(self) -> int:
        return self.pwm_load + 1

    @property
    def pwm_hz_actual(self) -> float:
        return self.pwm_clock_hz / self.pwm_period_counts

    @property
    def filter_pole(self) -> float:
        """a = exp(-2 pi cutoff T) of the filtered difference (None for alpha_beta)."""
        return math.exp(-2.0 * math.pi * self.cutoff_hz * self.period) if self.estimator == "filtered_difference" \
            else None

    # -- the models of the hardware (the host loop uses them) --------------------------------------

    def counts(self, q, noise=None) -> np.ndarray:
        """The ADC model: joint angles (rad) -> counts, the calibration inverted and rounded to the nearest code.

        An ideal converter (no offset beyond the calibration), clipped to the
        12-bit range 0..4095; ``noise`` (nq,), in counts, is added to the
        reading before it is rounded (None: none).
        """
        q = np.asarray(q, float).reshape(self.nq)
        c = np.asarray(self.counts_at_min, float) + (q - np.asarray(self.q_at_min)) / np.asarray(self.rad_per_count)
        if noise is not None:
            c = c + np.asarray(noise, float).reshape(self.nq)
        return np.clip(np.rint(c), 0, ADC_FULL_SCALE).astype(np.uint16)

    def joint_angle(self, counts) -> np.ndarray:
        """The calibration in closed form (double): counts -> rad."""
        c = np.asarray(counts, float).reshape(self.nq)
        return np.asarray(self.q_at_min) + (c - np.asarray(self.counts_at_min)) * np.asarray(self.rad_per_count)

    def pin_duty(self, duty) -> np.ndarray:
        """The duty a PWM pin carries for a commanded duty: the I/O layer's rule (``<p>_duty_counts``).

        n = (uint32)(d * (LOAD + 1) + 0.5) in float32, at most LOAD (the compare
        register holds n - 1 and the generator's high time is CMP + 1 counts);
        d <= 0 or NaN: the output off. The high time is n of LOAD + 1 counts, so
        a full duty gives LOAD / (LOAD + 1), not 1.
        """
        d = np.minimum(np.asarray(duty, dtype=np.float32), np.float32(1.0))
        n = np.floor(d * np.float32(self.pwm_load + 1) + np.float32(0.5)).astype(np.float64)
        n = np.where(d > 0, np.minimum(n, self.pwm_load), 0.0)
        return n / (self.pwm_load + 1)

    def torque(self, duty, direction) -> np.ndarray:
        """The driver model: duty in [0, 1] and a direction bit -> joint torque (N m).

        The physical driver: ``torque_scale`` is already in the duty the board commands."""
        sign = np.where(np.asarray(direction).reshape(self.nq) != 0, -1.0, 1.0)
        return sign * np.asarray(self.actuator_constant) * np.asarray(duty, float).reshape(self.nq)

    # -- reports -----------------------------------------------------------------------------------

    def pin_map(self) -> list:
        """One dict per joint: name, ADC channel and pin, PWM output and pin, direction (INA), INB and enable pins."""
        return [{"joint": self.joint_names[i], "adc": f"AIN{self.adc_channels[i]} {self.adc_pins[i]}",
                 "pwm": f"M0PWM{self.pwm_outputs[i]} {self.pwm_pins[i]}", "dir": self.dir_pins[i],
                 "inb": self.inb_pins[i], "enable": self.enable_pins[i]} for i in range(self.nq)]

    def pin_map_lines(self) -> list:
        """The pin map as a markdown table."""
        lines = ["| joint | ADC | PWM | direction (INA) | INB | enable (EN/DIAG) | counts at q_min / q_max | "
                 "rad per count | N m per unit duty |", "|---|---|---|---|---|---|---|---|---|"]
        for i, row in enumerate(self.pin_map()):
            lines.append(f"| {row['joint']} | {row['adc']} | {row['pwm']} | {row['dir']} | {row['inb']} | "
                         f"{row['enable']} | "
                         f"{self.counts_at_min[i]} / {self.counts_at_max[i]} | {self.rad_per_count[i]:.4g} | "
                         f"{self.actuator_constant[i]:.4g} |")
        return lines

    def summary(self) -> dict:
        """JSON-able description (manifest.json, metrics.json)."""
        return {
            "nq": self.nq, "rate_hz": self.rate_hz, "pin_map": self.pin_map(),
            "adc": {"channels": list(self.adc_channels), "full_scale": ADC_FULL_SCALE,
                    "counts_at_min": list(self.counts_at_min), "counts_at_max": list(self.counts_at_max),
                    "range_margin": self.range_margin, "counts_low": list(self.counts_low),
                    "counts_high": list(self.counts_high), "rad_per_count": list(self.rad_per_count),
                    "slew_limit": self.slew_limit, "max_step_counts": list(self.max_step_counts)},
            "pwm": {"hz": self.pwm_hz, "hz_actual": self.pwm_hz_actual, "clock_hz": self.pwm_clock_hz,
                    "load": self.pwm_load, "outputs": list(self.pwm_outputs), "pctl": PWM_PCTL},
            "actuator_constant": list(self.actuator_constant), "torque_scale": self.torque_scale,
            "estimator": ({"kind": self.estimator, "cutoff_hz": self.cutoff_hz, "alpha": self.alpha,
                           "beta": self.beta} if self.observer is None else
                          dict(self.observer.extra.get("observer", {}), kind="observer")),
            "output_timing": self.output_timing,
            "safe_state": self.safe_state,
            "telemetry": {"hz": self.telemetry_hz, "baud": self.telemetry_baud}, "image": self.image,
            "reference": self.reference.summary(),
        }

    def digest_parts(self):
        """Bytes that identify the board sources (for the build digest)."""
        yield json.dumps(self.summary(), sort_keys=True).encode()
        yield from self.reference.digest_parts()
        if self.observer is not None:
            yield self.observer.step.serialize().encode()


# ------------------------------------------------------------------------------------------------
# C sources


def _pin_init(name: str) -> str:
    port, bit = parse_pin(name)
    return f"{{'{port}', {bit}u}}"


def _context(spec: BoardSpec, law_spec, digest: str) -> dict:
    """The template context of board.{h,c}.j2."""
    p = law_spec.prefix
    n = spec.nq
    ref = spec.reference
    ctx = dict(
        p=p, P=p.upper(), digest=digest, law_name=law_spec.name.replace("*/", "* /"),
        source_lines=[s.replace("*/", "* /") for s in (law_spec.source or "(none)").splitlines()] or ["(none)"],
        nq=n, nr=law_spec.nr, joint_names=list(spec.joint_names), rate_f=c_float(spec.rate_hz),
        rate_repr=f"{spec.rate_hz:g}", period_f=c_float(spec.period),
        counts_low=[f"{c}u" for c in spec.counts_low], counts_high=[f"{c}u" for c in spec.counts_high],
        counts_ref=[str(int(c)) for c in spec.counts_at_min], q_ref=[c_float(v) for v in spec.q_at_min],
        rad_per_count=[c_float(v) for v in spec.rad_per_count],
        max_step=[f"{c}u" for c in spec.max_step_counts],
        # the bring-up scale folded into the constant: s / k, exactly 1 / k at s = 1
        inv_k=[c_float(spec.torque_scale / k) for k in spec.actuator_constant], torque_scale=spec.torque_scale,
        estimator=spec.estimator,
        fd_a=c_float(spec.filter_pole if spec.estimator == "filtered_difference" else 0.0),
        # the filtered difference on count differences: (1 - a) / T x rad per count, per joint
        fd_b=[c_float((1.0 - spec.filter_pole) * spec.rate_hz * g) if spec.estimator == "filtered_difference"
              else c_float(0.0) for g in spec.rad_per_count],
        ab_alpha=c_float(spec.alpha or 0.0), ab_beta_over_t=c_float((spec.beta or 0.0) * spec.rate_hz),
        pwm_load=spec.pwm_load, pwm_counts=spec.pwm_period_counts, pwm_counts_f=c_float(spec.pwm_period_counts),
        pwm_hz_actual=int(round(spec.pwm_hz_actual)), pwm_clock_hz=spec.pwm_clock_hz, pwm_pctl=PWM_PCTL,
        adc_channels=[f"{c}u" for c in spec.adc_channels], pwm_outputs=[f"{c}u" for c in spec.pwm_outputs],
        adc_pins=[_pin_init(x) for x in spec.adc_pins], pwm_pins=[_pin_init(x) for x in spec.pwm_pins],
        dir_pins=[_pin_init(x) for x in spec.dir_pins], enable_pins=[_pin_init(x) for x in spec.enable_pins],
        inb_pins=[_pin_init(x) for x in spec.inb_pins],
        pin_rows=[f"{r['joint']}: {r['adc']}, {r['pwm']}, INA {r['dir']}, INB {r['inb']}, enable {r['enable']}"
                  for r in spec.pin_map()],
        ref_kind=ref.kind, ref_samples=ref.n_samples, ref_last=ref.n_samples - 1, ref_storage=ref.storage,
        slew_check=any(c < 65535 for c in spec.max_step_counts),
    )
    if spec.observer is not None:
        # the torque the pins carry, as the board computes it back from the duty it wrote:
        # k x min(n, LOAD) / (LOAD + 1) x sign (the generator's high time, BoardSpec.pin_duty)
        ctx.update(obs_p=observer_prefix(p), obs_P=observer_prefix(p).upper(),
                   k_act=[c_float(k) for k in spec.actuator_constant])
    if ref.kind == "table":
        values = ref.stored_values()
        if ref.storage == "float32":
            # hex float literals: exact, and fast to print for tables of 10^5 numbers
            fmt = np.vectorize(lambda v: float(v).hex() + "f", otypes=[object])
        else:
            fmt = np.vectorize(lambda v: str(int(v)), otypes=[object])
        text = fmt(values)
        ctx.update(ref_rows=[", ".join(row) for row in text], ref_n_rows=len(values),
                   ref_segments=[f"{{{a}u, {b}u, {c}u, {d}u}}" for a, b, c, d in ref.segments],
                   ref_n_segments=len(ref.segments))
        if ref.storage == "int16":
            offset, step = ref.int16_offset_step
            ctx.update(ref_offset=[c_float(v) for v in offset], ref_step=[c_float(v) for v in step])
    return ctx


def reference_function(spec: BoardSpec, prefix: str):
    """The closed form renamed ``<prefix>_ref`` (dense SX ``t -> r``) for CasADi's code generator, or None."""
    import casadi as ca

    ref = spec.reference
    if ref.kind != "closed_form":
        return None
    f = ref.function if ref.function.is_a("SXFunction") else ref.function.expand()
    t = ca.SX.sym("t")
    r = ca.densify(ca.reshape(f(t), -1, 1))
    return ca.Function(f"{prefix}_ref", [t], [r], ["t"], ["r"])


def source_files(spec: BoardSpec, prefix: str) -> list:
    """The board's C sources for the build, ``[(path relative to the build root, is_casadi_file)]``."""
    out = [(f"c/{prefix}_board.c", False)]
    if spec.reference.kind == "closed_form":
        out.append((f"c/{prefix}_ref.c", True))
    if spec.observer is not None:
        op = observer_prefix(prefix)
        out += [(f"c/{op}_law.c", True), (f"c/{op}_controller.c", False)]
    return out


def write_sources(spec: BoardSpec, law_spec, c_dir: str, digest: str) -> list:
    """Write ``<p>_board.{h,c}`` (and ``<p>_ref.{c,h}`` for a closed form) into ``c_dir``.

    Parameters
    ----------
    spec : BoardSpec
    law_spec : codegen.spec.LawSpec
        The law the board runs (prefix, sizes).
    c_dir : str
    digest : str
        The build digest, printed in every header.

    Returns
    -------
    list of str
        The files written.

    Raises
    ------
    CodegenError
        The law is not a robot law of the board's joints (x = [q, v], u = tau)
        or r(k) has another length than the law's r.
    """
    from . import casadi_c, render

    n = spec.nq
    if (law_spec.nx, law_spec.nu) != (2 * n, n):
        raise CodegenError(f"board of {n} joints: the law has nx = {law_spec.nx}, nu = {law_spec.nu}; the board "
                           f"measures q ({n}), estimates v ({n}) and drives tau ({n})")
    if spec.reference.nr != law_spec.nr:
        raise CodegenError(f"board reference r(k) has {spec.reference.nr} entries, the law's r has {law_spec.nr}")
    ctx = _context(spec, law_spec, digest)
    p = law_spec.prefix
    written = []
    fn = reference_function(spec, p)
    if fn is not None:
        written += list(casadi_c.generate(fn, c_dir))
    if spec.observer is not None:
        written += write_observer_sources(spec.observer, observer_prefix(p), c_dir, digest)
    for name in ("board.h", "board.c"):
        path = os.path.join(c_dir, f"{p}_{name}")
        render.render(f"{name}.j2", ctx, path)
        written.append(path)
    return written


def write_observer_sources(observer, prefix: str, c_dir: str, digest: str) -> list:
    """The observer's step printed as the law's is: ``<prefix>_law.{c,h}`` and its wrapper ``<prefix>_controller.{c,h}``.

    The same printer (:func:`codegen.casadi_c.generate`) and the same wrapper
    templates, so the observer gets the law's guards: non-finite inputs, its
    output limits and its state range (``synth.observer``'s wide bounds: an
    observer past them has lost the robot).
    """
    from . import casadi_c, render
    from . import spec as spec_mod

    ospec = spec_mod.law_spec(observer, prefix)
    fn = casadi_c.law_function(ospec)
    written = list(casadi_c.generate(fn, c_dir))
    ctx, _ = render.context(ospec, digest)
    reaching = casadi_c.nonfinite_reaching_inputs(fn)
    ctx = dict(ctx, x_tested=[i for i in range(ospec.nx) if (0, i) not in reaching], r_tested=[])
    for name in ("controller.h", "controller.c"):
        path = os.path.join(c_dir, f"{prefix}_{name}")
        render.render(f"{name}.j2", ctx, path)
        written.append(path)
    return written


def digest_parts(spec: BoardSpec):
    """Bytes of the board for the build digest (the spec and the board templates are read by the caller)."""
    yield b"board\0"
    yield from spec.digest_parts()


# ------------------------------------------------------------------------------------------------
# the host build through ctypes


class HostBoard:
    """The board functions of the host library: ``<p>_fw_step`` and what it uses, as a Python object.

    Parameters
    ----------
    host_lib : str
        ``out_dir/host/lib<prefix>.so`` built by :func:`codegen.emit` with a board.
    prefix : str
    spec : BoardSpec
    nx, nr : int
        The law's sizes.
    nz : int
        The law's internal state size (read back by :attr:`z`).

    Notes
    -----
    The library is loaded from a private copy (see :mod:`codegen.host`),
    so each HostBoard has its own static state.
    """

    def __init__(self, host_lib: str, prefix: str, spec: BoardSpec, *, nx: int, nr: int, nz: int = 0):
        from .host import _load_private

        self.spec = spec
        self.prefix = prefix
        self.nq, self.nx, self.nr, self.nz = spec.nq, int(nx), int(nr), int(nz)
        self._lib = lib = _load_private(host_lib)
        size = lib[f"{prefix}_board_size"]
        size.restype, size.argtypes = ctypes.c_size_t, []
        self._board = ctypes.create_string_buffer(size())
        self._init = lib[f"{prefix}_board_init"]
        self._init.restype, self._init.argtypes = None, [ctypes.c_void_p]
        self._fw_step = lib[f"{prefix}_fw_step"]
        self._fw_step.restype = ctypes.c_uint
        self._fw_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._reference = lib[f"{prefix}_board_reference"]
        self._reference.restype, self._reference.argtypes = None, [ctypes.c_uint32, ctypes.c_void_p]
        self._measure = lib[f"{prefix}_board_measure"]
        self._measure.restype, self._measure.argtypes = ctypes.c_uint, [ctypes.c_void_p, ctypes.c_void_p]
        self._estimate = lib[f"{prefix}_board_estimate"]
        self._estimate.restype, self._estimate.argtypes = None, [ctypes.c_void_p, ctypes.c_void_p]
        self._latch = lib[f"{prefix}_board_latch"]
        self._latch.restype, self._latch.argtypes = ctypes.c_uint, [ctypes.c_void_p, ctypes.c_uint]
        self._duty = np.zeros(self.nq, dtype=np.float32)
        self._dir = np.zeros(self.nq, dtype=np.uint8)
        self.reset()

    def reset(self):
        """``<p>_board_init``: estimator, sample counter, controller state, latch cleared."""
        self._init(self._board)

    def step(self, counts):
        """One ``<p>_fw_step``: ``counts`` (nq,) -> (duty float32 (nq,), dir uint8 (nq,), status)."""
        c = np.ascontiguousarray(np.asarray(counts).reshape(self.nq), dtype=np.uint16)
        status = self._fw_step(self._board, c.ctypes.data, self._duty.ctypes.data, self._dir.ctypes.data)
        return self._duty.copy(), self._dir.copy(), int(status)

    def reference(self, k: int) -> np.ndarray:
        """``<p>_board_reference(k)``: r(k) as the board generates it (float32 values as float64)."""
        r = np.zeros(max(self.nr, 1), dtype=np.float32)
        self._reference(int(k), r.ctypes.data)
        return r[:self.nr].astype(np.float64)

    def measure(self, counts):
        """``<p>_board_measure``: counts -> (q rad (nq,), status: SENSOR_FAULT when a count is out of range)."""
        c = np.ascontiguousarray(np.asarray(counts).reshape(self.nq), dtype=np.uint16)
        q = np.zeros(self.nq, dtype=np.float32)
        status = self._measure(c.ctypes.data, q.ctypes.data)
        return q.astype(np.float64), int(status)

    @property
    def z(self) -> np.ndarray:
        """The law's internal state z (float32 values as float64): the board struct starts with the
        wrapper state, which starts with z."""
        return np.frombuffer(self._board.raw, dtype=np.float32, count=self.nz).astype(np.float64)

    def c_entry(self) -> tuple[int, int, int]:
        """Addresses of ``<p>_fw_step``, ``<p>_board_estimate`` and this board's state struct.

        For a loop written in C that calls the board itself (``verify.loops.compiled_loop``); the
        state stays owned by this object.
        """
        addr = ctypes.c_void_p
        return (ctypes.cast(self._fw_step, addr).value, ctypes.cast(self._estimate, addr).value,
                ctypes.addressof(self._board))

    def monitor_entry(self) -> tuple[int, int | None]:
        """Addresses of ``<p>_board_reference`` and of the law's ``<p>_certificate`` (None without one).

        For a loop written in C that evaluates the certificate on what each step saw
        (``verify.loops.compiled_loop.board_loop``).
        """
        addr = ctypes.c_void_p
        try:
            cert = self._lib[f"{self.prefix}_certificate"]
        except AttributeError:
            cert = None
        return (ctypes.cast(self._reference, addr).value,
                None if cert is None else ctypes.cast(cert, addr).value)

    def estimate(self) -> np.ndarray:
        """The x = [q, v_hat] the law got at the latest step (``<p>_board_estimate``)."""
        x = np.zeros(self.nx, dtype=np.float32)
        self._estimate(self._board, x.ctypes.data)
        return x.astype(np.float64)

    def latch(self, reason: int) -> int:
        """``<p>_board_latch``: put the drivers off with ``reason`` (e.g. an overrun bit of the I/O layer)."""
        return int(self._latch(self._board, int(reason)))
