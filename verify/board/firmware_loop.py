"""Firmware in the loop: the complete TM4C1294 image, from its reset vector, closed around the simulated plant.

The ELF that would be flashed runs in :class:`codegen.emulator.Tm4c1294`
(reset handler, clock setup, board init, the SysTick interrupt and its
loop step, WFI between steps, the watchdog), on the emulated instruction
clock. Each control period k:

1. the plant's joint angles q(k T) become potentiometer counts by the
   board calibration (``BoardSpec.counts``: the same quantization the host
   :class:`verify.loops.controllers.FirmwareController` uses) and are connected
   to the AIN channels of the board's pin map;
2. the image runs for one period of the instruction clock: the tick at
   k T enters the SysTick handler (the PWM writes the previous step's
   command, ADC0 converts the channels now, ``<p>_fw_step``, the watchdog
   kick, the overrun check), returns, and sleeps in WFI until the next tick;
3. the actuator pins are read back (:func:`actuator_torque`): PWM0 compare
   and load registers of each joint's output -> duty, its INA and INB pins ->
   sign (or the brake), its enable pin -> driver on/off, through the actuator constant;
4. the plant (the scenario's simulator, the integrator the host loop uses)
   is integrated over the period with that torque held.

The plant starts at the scenario's x0 at the first tick of the loop (the
boot before it is not simulated: the robot is held at rest with the
drivers off, which the image guarantees until its first command). The
ADC samples the angle at the tick (the conversion starts a few us later;
neglected, as in the host loop). Plant time is the runner's period T; the
image's ticks come when its own SysTick says: an image whose reload or
clock is off samples and commands at other instants than the plant's
periods, and its run drifts from the host run (the inputs it reads are
those of the latest period boundary).

The run is compared with the host closed loop of the same board layer
(the host build's ``<p>_fw_step`` with the same estimator, quantization
and one-sample delay) sample by sample; see :data:`FIL_ANGLE_COUNTS`.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass

import numpy as np

from codegen.board import STATUS_DRIVERS_OFF, HostBoard
from codegen.emulator import EmulatorError, Tm4c1294

from ..loops.controllers import FirmwareController
from ..loops.closed_loop import Trajectory, simulate

__all__ = ["FIL_ANGLE_COUNTS", "FIL_TORQUE_COUNTS", "FirmwareLoopRun", "actuator_torque", "host_run",
           "run"]

#: The FIL run and the host run are the same C (the board layer and the law) built for two
#: processors: they differ only where newlib's and glibc's sinf/cosf differ (~1 ulp, see the
#: PIL check), which can move a duty across a PWM count boundary now and then. The board sees
#: the plant only through its potentiometers: a difference of joint angle below half an ADC
#: count (of the finest-calibrated joint) is below what the firmware can resolve, and a wrong
#: image (a reload or a calibration a few per cent off) moves the angles by many counts (ours).
FIL_ANGLE_COUNTS = 0.5
#: The applied torques may differ by the PWM counts such a 1-ulp rounding moves a duty, plus
#: the count those propagate through the velocity estimate when an angle crosses an ADC code
#: boundary differently (ours); reported against it, gated through the angles above.
FIL_TORQUE_COUNTS = 2.0


@dataclass(frozen=True, eq=False)
class FirmwareLoopRun:
    """A firmware-in-the-loop run.

    Attributes
    ----------
    metrics : dict
        See :func:`run`.
    trajectory : verify.loops.closed_loop.Trajectory or None
        The FIL run (u = torque decoded from the pins, status = the image's
        ``<p>_last_status`` after each period, y = the plant state: the
        image's estimate stays in the image); None when the image did not
        start its loop.
    host : verify.loops.closed_loop.Trajectory
        The host closed loop it was compared with.
    systick_log : list of (int, float, float)
        Per SysTick handler run: tick number, the cycle of the tick, the
        cycle of its exception return (:attr:`codegen.emulator.Tm4c1294.systick_log`).
    telemetry : TelemetryWatch or None
        The image's state after each period and its frames' check (``metrics["telemetry"]``).
    """

    metrics: dict
    trajectory: Trajectory | None
    host: Trajectory
    systick_log: list = ()
    telemetry: object = None


def actuator_torque(emu: Tm4c1294, spec) -> tuple[np.ndarray, dict]:
    """The joint torques the drivers make from the pins as the image left them.

    Per joint, as the VNH5019 reads its inputs: duty from PWM0
    (:meth:`Tm4c1294.pwm_duty` of its output on its pin), INA from the
    direction pin and INB from its own pin (driven outputs; INA high, INB
    low = negative torque), the driver on when its enable pin is a driven
    output at high level. An enabled driver with INA != INB drives
    ``spec.torque(duty, INA)``; INA = INB is the brake (no drive torque: the
    brake's damping of a moving joint is not modelled); a disabled driver
    coasts (0).

    Returns
    -------
    (numpy.ndarray, dict)
        Torque (nq,) and ``{"duty", "dir", "inb", "enabled", "braking", "undriven_dir"}``
        (the last: enabled joints whose INA or INB pin is not an output).
    """
    n = spec.nq
    duty, direction, enabled = np.zeros(n), np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    inb, braking = np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    undriven = []
    for j in range(n):
        on_driven, on = emu.pin(spec.enable_pins[j])
        enabled[j] = on_driven and on
        d_driven, d = emu.pin(spec.dir_pins[j])
        b_driven, b = emu.pin(spec.inb_pins[j])
        direction[j], inb[j] = int(d), int(b)
        if enabled[j] and not (d_driven and b_driven):
            undriven.append(j)
        braking[j] = enabled[j] and d == b
        duty[j] = emu.pwm_duty(spec.pwm_outputs[j], spec.pwm_pins[j])
    tau = np.where(enabled & ~braking, spec.torque(duty, direction), 0.0)
    return tau, {"duty": duty, "dir": direction, "inb": inb, "enabled": enabled, "braking": braking,
                 "undriven_dir": undriven}


class TelemetryWatch:
    """The image's telemetry frames (:mod:`codegen.telemetry`) against its emulated state, bit for bit.

    After each period :meth:`record` keeps what the step left in the image's
    memory: the counts it read (``<p>_counts``), the board's x and u (through
    ``<p>_board_offsets``), the law's z (the board struct starts with the
    wrapper state, which starts with z), ``<p>_last_status`` and
    ``<p>_fw_fault``, and the counts the harness connected to the ADC.
    :meth:`check` decodes every byte UART0 sent and compares each frame with
    the state of its step: counts, q, v, u, status and fault bit for bit, the
    counts also with the harness's; the margin bit for bit with the image's
    own ``<p>_certificate`` called on the step's x, r(k) (``<p>_board_reference``)
    and z before it; no frame missing between the first and the last, none
    dropped, no byte lost in the FIFO.
    """

    def __init__(self, emu, spec, prefix):
        self.emu, self.spec, self.p = emu, spec, prefix
        self.enabled = f"{prefix}_telemetry_poll" in emu.symbols
        self.states = []
        if self.enabled:
            addr, _ = emu.symbols[f"{prefix}_board_offsets"]
            self.off_x, self.off_u, self.off_k, self.board_size = struct.unpack("<4I", emu.mem_read(addr, 16))
            self.board_addr = emu.symbols[f"{prefix}_board"][0]
            self.counts_addr = emu.symbols[f"{prefix}_counts"][0]

    def record(self, fed_counts):
        if not self.enabled:
            return
        e, n = self.emu, self.spec.nq
        raw = e.mem_read(self.board_addr, self.board_size)
        self.states.append({
            "steps": e.read_u32(f"{self.p}_steps"),
            "counts": np.frombuffer(e.mem_read(self.counts_addr, 2 * n), "<u2").copy(),
            "fed": np.asarray(fed_counts, dtype=np.uint16).copy(),
            "x": raw[self.off_x:self.off_x + 8 * n], "u": raw[self.off_u:self.off_u + 4 * n],
            "z_after": raw[:self.off_x], "k_after": struct.unpack_from("<I", raw, self.off_k)[0],
            "status": e.read_u32(f"{self.p}_last_status"), "fault": e.read_u32(f"{self.p}_fw_fault")})

    def check(self) -> dict:
        from codegen import telemetry

        if not self.enabled:
            return {"enabled": False, "failures": []}
        e, n, fails = self.emu, self.spec.nq, []
        frames, info = telemetry.decode(e.uart0.received())
        by_step = {s["steps"] - 1: (i, s) for i, s in enumerate(self.states)}
        mismatched = []
        margins = 0
        for f in frames:
            if f.seq not in by_step:
                mismatched.append(f"frame of step {f.seq}: no such step was run")
                continue
            i, s = by_step[f.seq]
            want = {"counts": s["counts"].tobytes(), "q": s["x"][:4 * n], "v": s["x"][4 * n:],
                    "u": s["u"]}
            got = {"counts": f.counts.astype("<u2").tobytes(), "q": f.q.astype("<f4").tobytes(),
                   "v": f.v.astype("<f4").tobytes(), "u": f.u.astype("<f4").tobytes()}
            bad = [k for k in want if want[k] != got[k]]
            if not np.array_equal(f.counts, s["fed"]):
                bad.append("counts (as the harness fed the ADC)")
            if (f.status, f.fault) != (s["status"], s["fault"]):
                bad.append("status/fault")
            if f.margin is not None and i > 0:  # z before the step: the state the previous period left
                margins += 1
                if self._margin(f, s, self.states[i - 1]["z_after"]) != f.margin.tobytes():
                    bad.append("margin")
            if bad:
                mismatched.append(f"frame of step {f.seq}: {', '.join(bad)} differ from the image's state")
        seqs = [f.seq for f in frames]
        d = self._decimation()
        built = e.read_u32(f"{self.p}_telemetry_frames")
        frame_bytes = telemetry.frame_bytes(n, bool(frames and frames[0].margin is not None))
        in_flight = built - len(frames)
        ring = 2 * frame_bytes  # at least this much ring and the FIFO may still hold frames at the end
        if mismatched:
            fails.append(f"telemetry: {len(mismatched)} frame(s) differ from the emulated state: {mismatched[0]}")
        if seqs != list(range(0, d * len(seqs), d)):
            fails.append(f"telemetry: frames of steps {seqs[:6]}...: not every {d}th step from 0")
        if info["bad_crc"] or info["bad_header"] or info["skipped_bytes"]:
            fails.append(f"telemetry: the stream did not decode cleanly: {info}")
        dropped = frames[-1].dropped if frames else 0
        if dropped or e.uart0.lost or e.uart0.unrouted:
            fails.append(f"telemetry: {dropped} frame(s) dropped, {e.uart0.lost} byte(s) lost in the FIFO, "
                         f"{e.uart0.unrouted} byte(s) sent with PA1 not routed to UART0")
        if self.states and not frames:
            fails.append("telemetry: no frame reached the virtual COM port")
        if in_flight < 0 or in_flight * frame_bytes > 4 * ring + telemetry.FIFO_BYTES:
            fails.append(f"telemetry: {built} frames built, {len(frames)} received")
        return {"enabled": True, "frames_decoded": len(frames), "frames_built": built, "in_flight_at_end": in_flight,
                "decimation": d, "frame_bytes": frame_bytes, "margins_compared": margins,
                "mismatched_frames": len(mismatched), "dropped": dropped, "bytes": len(e.uart0.received()),
                "uart_baud": e.uart0.baud, "uart_bytes_lost": e.uart0.lost, "failures": fails}

    def _decimation(self) -> int:
        from codegen import telemetry

        sp = self.spec
        return telemetry.plan(nq=sp.nq, has_margin=f"{self.p}_certificate" in self.emu.symbols, rate_hz=sp.rate_hz,
                              telemetry_hz=sp.telemetry_hz, baud=sp.telemetry_baud)["decimation"]

    def _margin(self, f, s, z_before) -> bytes:
        """The image's own certificate at the frame's x, r(k) and z (called in the emulator after the run)."""
        e, n, p = self.emu, self.spec.nq, self.p
        base = e.initial_sp - 8192
        x_at, r_at, z_at = base, base + 256, base + 512
        e.mem_write(x_at, s["x"])
        e.call(f"{p}_board_reference", s["k_after"] - 1, r_at)
        e.mem_write(z_at, z_before)
        e.call(f"{p}_certificate", x_at, r_at, z_at)
        return e.float_result_bits()


def host_run(art, spec, scenario, n_steps=None) -> Trajectory:
    """The host closed loop the FIL run is compared with.

    :class:`verify.loops.controllers.FirmwareController` on the host build's
    ``<p>_fw_step`` (the same estimator, ADC quantization and one-sample
    delay), which applies the duty the PWM pins carry
    (:meth:`codegen.board.BoardSpec.pin_duty`): the I/O layer caps the high
    time at LOAD of LOAD + 1 counts, one count below the full duty the board
    layer may command.
    """
    with open(art.manifest, encoding="utf-8") as fh:
        man = json.load(fh)
    hb = HostBoard(art.host_lib, art.prefix, spec, nx=int(man["nx"]), nr=int(man["nr"]))
    return simulate(scenario, FirmwareController(hb), n_steps=n_steps)


def run(art, spec, scenario, *, n_steps: int | None = None, host: Trajectory | None = None,
        emulator=Tm4c1294) -> FirmwareLoopRun:
    """Run the image ``art.target_elf`` in the loop of ``scenario``'s plant and compare with the host loop.

    Parameters
    ----------
    art : codegen.Artifacts
        A build with a board layer (``target_elf``, ``host_lib``, ``manifest``).
    spec : codegen.board.BoardSpec
        The board the image runs on: its calibration turns angles into
        counts, its pin map says which registers are which joint.
    scenario : verify.scenarios.Scenario
        Plant simulator, x0, duration (its reference is not used: the
        board makes its own r(k)).
    n_steps : int, optional
        Control periods (default: the scenario's, or the host run's length).
    host : verify.loops.closed_loop.Trajectory, optional
        The host closed loop to compare with; :func:`host_run` of ``art``
        when not given (a test compares a deliberately wrong image with the
        host run of the right one).
    emulator : callable
        ``emulator(elf) -> Tm4c1294`` (test fixtures substitute a deliberately wrong model or image).

    Returns
    -------
    FirmwareLoopRun
        ``metrics``: ``pass``, ``samples``, ``overruns`` (the image's own
        ``<p>_overruns``), ``missed_ticks``, ``watchdog_resets``, ``firmware_steps``
        (``<p>_steps``), ``fw_fault``, ``max_output_diff`` (largest |q_FIL - q_host|,
        rad), ``tolerance`` (rad), ``worst`` (time, sample, output), ``max_torque_diff``
        (N m and PWM counts), ``period_share_pct`` (max and mean share of the
        period from the tick to the handler's return, on the instruction
        clock), ``cycles_per_step``, ``step_cycles_max_firmware`` (the image's own
        measurement), ``systick_period_cycles``, ``sysclk_hz``, ``boot``,
        ``cost_model``, ``emulation_s`` and ``emulation_us_per_step``, ``failures``
        (why it did not pass).
    """
    sim = scenario.simulator
    if host is None:
        host = host_run(art, spec, scenario, n_steps)
    N = len(host.t) if n_steps is None else min(int(n_steps), len(host.t))
    n, p = spec.nq, art.prefix
    T = sim.period
    metrics = {"samples": N, "overruns": None, "watchdog_resets": 0, "failures": []}
    if not art.target_elf:
        metrics.update({"pass": False, "failures": ["no target build"]})
        return FirmwareLoopRun(metrics, None, host)
    t0 = time.perf_counter()
    emu = emulator(art.target_elf)
    boot = emu.boot()
    metrics["boot"] = {k: boot[k] for k in ("loop_started", "instructions", "sysclk_hz", "systick_reload",
                                             "violations")}
    metrics["cost_model"] = dict(emu.cost_model, source="codegen.budget.cycles, conservative end")
    if not boot["loop_started"] or boot["violations"]:
        metrics.update({"pass": False, "failures": [f"the loop did not start: {boot['violations']}, fw_fault "
                                                    f"{emu.read_u32(f'{p}_fw_fault'):#010x}"]})
        return FirmwareLoopRun(metrics, None, host, list(emu.systick_log))
    f_sys = float(emu.sysclk_hz)
    period_cycles = T * f_sys  # the plant's period on the emulated clock
    first = emu.systick_enabled_at + round(period_cycles)  # the nominal first tick: plant time 0
    channels = spec.adc_channels
    xs, us, st, outs, ds, rs, dists = [np.asarray(scenario.x0, float).copy()], [], [], [], [], [], []
    error = None
    x = xs[0]
    # output_timing = end_of_step: the pins change when the step writes them, inside the period; the
    # plant gets the torque of the pins before the write until the latency the host loop was verified
    # with (sim.switch_at), the new one after it; every step's time is checked against that latency below
    sim = sim.with_switch_at(spec.switch_at) if spec.switch_at is not None else sim
    split = spec.switch_at is not None
    on_pins = np.zeros(n)
    watch = TelemetryWatch(emu, spec, p)
    try:
        emu.run_until(first)
        for k in range(N):
            t = k * T
            counts = spec.counts(sim.measure(x)[:n])
            emu.analog_inputs = {ch: int(c) for ch, c in zip(channels, counts)}
            emu.run_until(first + round((k + 1) * period_cycles))
            watch.record(counts)
            tau, _ = actuator_torque(emu, spec)
            x_next = sim.step(x, np.concatenate([on_pins, tau]) if split else tau, t)
            on_pins = tau
            if not np.all(np.isfinite(x_next)):
                raise FloatingPointError(f"plant state became non-finite at t = {t + T:.4g} s")
            us.append(tau)
            st.append(emu.read_u32(f"{p}_last_status"))
            outs.append(np.asarray(scenario.output(x), float))
            # functions of t only: the host run's samples at the same instants
            ds.append(host.desired[k])
            rs.append(host.r[k])
            dists.append(host.disturbance[k])
            x = x_next
            xs.append(x)
    except (EmulatorError, FloatingPointError) as exc:
        error = f"{type(exc).__name__}: {exc}"
        metrics["failures"].append(error)
    elapsed = time.perf_counter() - t0
    K = len(us)
    traj = Trajectory(t=np.arange(K) * T, x=np.array(xs), y=np.array([sim.measure(v) for v in xs[:-1]]),
                      r=np.array(rs), u=np.array(us).reshape(K, n), status=np.array(st, dtype=int),
                      desired=np.array(ds), output=np.array(outs), disturbance=np.array(dists), period=T)
    metrics.update(_figures(emu, spec, art, traj, host, K, N, period_cycles))
    metrics["telemetry"] = watch.check()
    metrics["failures"] += metrics["telemetry"].pop("failures")
    metrics["emulation_s"] = round(elapsed, 3)
    metrics["emulation_us_per_step"] = round(1e6 * elapsed / max(K, 1), 1)
    fails = metrics["failures"]
    if K < N and error is None:
        fails.append(f"ran {K} of {N} samples")
    if metrics["max_output_diff"] > metrics["tolerance"]:
        w = metrics["worst"]
        fails.append(f"|q_FIL - q_host| = {metrics['max_output_diff']:.3g} rad at t = {w['t']:.4g} s ({w['output']}) "
                     f"> {metrics['tolerance']:.3g} rad")
    if metrics["overruns"]:
        fails.append(f"{metrics['overruns']} overrun(s) counted by the image")
    if metrics["watchdog_resets"]:
        fails.append(f"{metrics['watchdog_resets']} watchdog reset(s)")
    if metrics["firmware_steps"] != K:
        fails.append(f"the image ran {metrics['firmware_steps']} loop steps in {K} periods")
    if split:
        latency_cycles = sim.switch_at * f_sys
        metrics["latency"] = {"verified_s": sim.switch_at, "verified_cycles": latency_cycles,
                              "step_cycles_max": metrics["cycles_per_step"]["max"]}
        worst = metrics["cycles_per_step"]["max"]
        if worst is not None and worst > latency_cycles:
            fails.append(f"a step took {worst:.0f} cycles, beyond the {latency_cycles:.0f} of the latency the "
                         "loop was verified with (the duty reached the pins later)")
    host_off = bool(np.any(np.asarray(host.status[:K]) & STATUS_DRIVERS_OFF))
    if bool(metrics["fw_fault"]) != host_off:
        fails.append(f"fw_fault {metrics['fw_fault']:#010x} while the host loop "
                     + ("put the drivers off" if host_off else "kept the drivers on"))
    metrics["pass"] = not fails
    return FirmwareLoopRun(metrics, traj if K else None, host, list(emu.systick_log), watch)


def _figures(emu, spec, art, traj, host, K, N, period_cycles) -> dict:
    """Differences from the host run, counters of the image, the share of the period per step."""
    n, p = spec.nq, art.prefix
    q_f = traj.x[:K + 1, :n]
    q_h = host.x[:K + 1, :n]
    dq = np.abs(q_f - q_h) if K else np.zeros((1, n))
    k, j = np.unravel_index(int(np.argmax(dq)), dq.shape)
    du = np.abs(traj.u[:K] - host.u[:K]) if K else np.zeros((1, n))
    counts_per_nm = (spec.pwm_load + 1) / np.asarray(spec.actuator_constant)
    kt, jt = np.unravel_index(int(np.argmax(du)), du.shape)
    log = [(tick, t_in, t_out) for tick, t_in, t_out in emu.systick_log if t_in is not None]
    busy = np.array([t_out - t_in for _, t_in, t_out in log]) if log else np.zeros(0)
    tol = FIL_ANGLE_COUNTS * float(np.min(np.abs(spec.rad_per_count)))
    status_diff = int(np.count_nonzero(np.asarray(traj.status[:K]) != np.asarray(host.status[:K])))
    return {
        "max_output_diff": float(dq.max()), "tolerance": tol,
        "tolerance_rule": f"{FIL_ANGLE_COUNTS:g} ADC count of the finest-calibrated joint "
                          f"({float(np.min(np.abs(spec.rad_per_count))):.4g} rad per count)",
        "max_output_diff_per_joint": dq.max(axis=0).tolist(),
        "worst": {"t": float(k * traj.period), "sample": int(k), "output": f"q[{spec.joint_names[j]}]",
                  "fil": float(q_f[k, j]) if K else None, "host": float(q_h[k, j]) if K else None},
        "max_torque_diff": float(du.max()),
        "max_torque_diff_pwm_counts": float(du[kt, jt] * counts_per_nm[jt]),
        "torque_diff_tolerance_pwm_counts": FIL_TORQUE_COUNTS,
        "torque_samples_differing": int(np.count_nonzero(du.max(axis=1) > 0)),
        "worst_torque": {"t": float(kt * traj.period), "output": f"tau[{spec.joint_names[jt]}]"},
        "status_samples_differing": status_diff,
        "overruns": emu.read_u32(f"{p}_overruns"),
        "missed_ticks": int(emu.missed_ticks),
        "watchdog_resets": int(emu.watchdog_resets),
        "watchdog_kicks": int(emu.watchdog.kicks),
        "firmware_steps": emu.read_u32(f"{p}_steps"),
        "firmware_ticks": emu.read_u32(f"{p}_ticks"),
        "fw_fault": emu.read_u32(f"{p}_fw_fault"),
        "step_cycles_max_firmware": emu.read_u32(f"{p}_step_cycles_max"),
        "cycles_per_step": {"max": float(busy.max()) if busy.size else None,
                            "mean": float(busy.mean()) if busy.size else None},
        "period_share_pct": {"max": float(100 * busy.max() / period_cycles) if busy.size else None,
                             "mean": float(100 * busy.mean() / period_cycles) if busy.size else None},
        "period_cycles": float(period_cycles),
        "systick_period_cycles": emu.systick_period_cycles,
        "sysclk_hz": emu.sysclk_hz,
        "instructions": emu.instructions,
        "samples_run": int(K),
        "samples": int(N),
    }


# ------------------------------------------------------------------------------------------------
# the pipeline's gate and `make fil`

#: Window of the FIL run in every build (`make synth`): the first 0.5 s, or the whole run when
#: shorter -- the window of the end-to-end test's builds (tests/test_designs.py, the "short"
#: goldens), so both runs check the same samples; it holds the start-up transient where the loop
#: is busiest (saturation, the estimator's first samples) at 1-2 s of emulation per design (ours).
#: `make fil` runs the whole duration (:func:`main`).
SYNTH_WINDOW_S = 0.5


def gate(st, art, spec, *, window_s: float | None = SYNTH_WINDOW_S, measured: Trajectory | None = None):
    """The pipeline's firmware-in-the-loop step: ``(metrics, checks, run)``.

    Parameters
    ----------
    st : verify.driver.stages.Stages
    art : codegen.Artifacts
    spec : codegen.board.BoardSpec
    window_s : float or None
        Seconds run (None: the scenario's whole duration).
    measured : verify.loops.closed_loop.Trajectory, optional
        The pipeline's measured loop (full duty reachable); its difference
        from the FIL run is reported (not gated).

    Returns
    -------
    (dict or str, list of Check, FirmwareLoopRun or None)
        A "skipped" string and no check without a target build.
    """
    from ..scenarios import Check

    if not art.target_elf:
        return "skipped: no target build", [], None
    sc = st.scenario
    n = sc.n_steps() if window_s is None else min(sc.n_steps(), int(round(window_s / sc.simulator.period)))
    try:
        res = run(art, spec, sc, n_steps=n)
    except FloatingPointError as exc:  # the host loop itself diverged: nothing to compare with
        m = {"pass": False, "samples": n, "failures": [f"the host loop diverged: {exc}"],
             "window_s": n * sc.simulator.period}
        return m, [Check("firmware_in_the_loop", False, f"FAILED: {m['failures'][0]}")], None
    m = dict(res.metrics)
    m["window_s"] = n * sc.simulator.period
    if measured is not None and res.trajectory is not None:
        k = min(len(res.trajectory.x), len(measured.x))
        dq = np.abs(res.trajectory.x[:k, :spec.nq] - measured.x[:k, :spec.nq])
        m["difference_from_measured_loop"] = {
            "max_abs_q_diff": float(dq.max()),
            "note": "the measured loop's driver model reaches full duty; the pins give at most LOAD / (LOAD + 1)"}
    share = m.get("period_share_pct", {}).get("max")
    figures = (f"the image from its reset vector, {m['samples_run'] if 'samples_run' in m else 0} of {n} periods "
               f"against the plant: max |q_FIL - q_host| = {m.get('max_output_diff', float('nan')):.3g} rad "
               f"(tolerance {m.get('tolerance', float('nan')):.3g} rad), overruns {m.get('overruns')}, watchdog "
               f"resets {m.get('watchdog_resets')}, "
               + (f"step {share:.3g} % of the period (instruction clock)" if share is not None else "no step ran")
               + ("" if m["pass"] else "; FAILED: " + "; ".join(m["failures"])))
    return m, [Check("firmware_in_the_loop", bool(m["pass"]), figures)], res
