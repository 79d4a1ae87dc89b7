"""Tests of verify.board.firmware_loop: the whole image of arm2_pdff in the loop of its plant.

The right image agrees with the host closed loop of its board layer (an
independent run: the host build's ``<p>_fw_step`` in
:class:`verify.loops.controllers.FirmwareController`); a wrong image -- the
SysTick reload 2 % off in the ELF, the ADC calibration 1.2 % off, the
watchdog kicks lost, a step that overruns -- fails, each for its reason.
"""

import dataclasses
import shutil

import numpy as np
import pytest

import codegen
from codegen import budget
from codegen.board import HostBoard
from codegen.emulator import Tm4c1294
from verify.board import table as board_mod, firmware_loop
from verify.driver import pipeline

HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
pytestmark = pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found: install with "
                                "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
DESIGN = "designs/arm2_pdff.toml"
#: the test window: the end-to-end test's (tests/test_designs.py), the start-up transient
WINDOW_S = 0.5
#: the reload written into the deliberately wrong image: 2 % long, 2.4 ms late after the window
RELOAD_FACTOR = 1.02
#: counts at q_max of the deliberately wrong calibration: 40 counts (1.2 % of the span) low
COUNTS_AT_MAX_OFF = board_mod.COUNTS_AT_MAX - 40


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(stages, spec, artifacts, host run) of arm2_pdff on the test window."""
    st = pipeline.prepare(DESIGN, duration=WINDOW_S)
    spec, why = pipeline.board_of(st)
    assert spec is not None, why
    art = codegen.emit(st.law, str(tmp_path_factory.mktemp("fil")), prefix=st.cfg["codegen"]["prefix"],
                       board=spec)
    spec = pipeline.board_timing(art, spec, st=st)[0]  # the latency the image writes its duty at, as built
    host = firmware_loop.host_run(art, spec, st.scenario)
    return st, spec, art, host


def test_the_image_in_the_loop_matches_the_host_loop(built):
    st, spec, art, host = built
    res = firmware_loop.run(art, spec, st.scenario, host=host)
    m = res.metrics
    assert m["pass"], m["failures"]
    n = st.scenario.n_steps()
    assert m["samples"] == m["samples_run"] == m["firmware_steps"] == n
    assert m["overruns"] == 0 and m["watchdog_resets"] == 0 and m["fw_fault"] == 0
    assert m["watchdog_kicks"] == n
    assert m["max_output_diff"] <= m["tolerance"]
    for key in ("pass", "samples", "overruns", "watchdog_resets", "max_output_diff", "tolerance", "worst",
                "period_share_pct"):
        assert key in m, key
    # the same C on two processors, newlib vs glibc only: the torques agree to the PWM count
    assert m["max_torque_diff_pwm_counts"] <= firmware_loop.FIL_TORQUE_COUNTS
    np.testing.assert_array_equal(res.trajectory.status, host.status)
    # the run actually moved the arm (not a loop that never commanded anything)
    assert np.ptp(res.trajectory.x[:, 0]) > 100 * m["tolerance"]
    assert np.any(res.trajectory.u != 0)


def test_share_of_the_period_is_the_budgets_step_cost(built):
    """The FIL run's cycles from tick to return against codegen.budget's estimate of the same loop
    step (called directly on the counts of a sample of the run): the step plus the handler's few
    instructions, on the same cost model."""
    st, spec, art, host = built
    res = firmware_loop.run(art, spec, st.scenario, host=host, n_steps=50)
    k = 40
    counts = spec.counts(host.x[k, :spec.nq])
    emu = Tm4c1294(art.target_elf)
    assert emu.boot()["loop_started"]
    for kk in range(k + 1):  # the estimator's history up to sample k, then the step of sample k counted
        emu.adc_counts = list(spec.counts(host.x[kk, :spec.nq]))
        _, n_ins, n_br = emu.call(f"{art.prefix}_loop_step")
    assert list(emu.adc_counts) == list(counts)
    c = budget.cycles(n_ins, n_br, adc_channels=spec.nq)
    busy = [t_out - t_in for _, t_in, t_out in res.systick_log]
    # handler entry/return, the systick handler's own instructions (tens of cycles)
    assert c["cycles_high"] <= busy[k] <= c["cycles_high"] + 100, (busy[k], c)
    assert res.metrics["period_share_pct"]["max"] == pytest.approx(100 * max(busy) / 120_000)


def _reload_off_image(tmp_path, elf, prefix):
    """The same ELF with the SysTick reload literal of <p>_main scaled by RELOAD_FACTOR."""
    from elftools.elf.elffile import ELFFile

    out = tmp_path / "reload_off.elf"
    data = bytearray(open(elf, "rb").read())
    with open(elf, "rb") as fh:
        ef = ELFFile(fh)
        main = next(s for s in ef.get_section_by_name(".symtab").iter_symbols() if s.name == f"{prefix}_main")
        text = ef.get_section_by_name(".text")
        lo = main["st_value"] - text["sh_addr"] + text["sh_offset"]
        hi = lo + main["st_size"]
    old = (120_000 - 1).to_bytes(4, "little")
    at = data.find(old, lo & ~3, hi)
    assert at >= 0, "no reload literal in the main function"
    data[at:at + 4] = int((120_000 * RELOAD_FACTOR) - 1).to_bytes(4, "little")
    out.write_bytes(bytes(data))
    return str(out)


def test_fails_when_the_systick_reload_is_off(built, tmp_path):
    st, spec, art, host = built
    bad = dataclasses.replace(art, target_elf=_reload_off_image(tmp_path, art.target_elf, art.prefix))
    m = firmware_loop.run(bad, spec, st.scenario, host=host).metrics
    assert not m["pass"]
    assert m["systick_period_cycles"] == round(120_000 * RELOAD_FACTOR)
    assert m["firmware_steps"] < m["samples"]  # 2 % fewer ticks than periods
    assert m["max_output_diff"] > m["tolerance"]
    assert any("loop steps" in f for f in m["failures"]) and any("|q_FIL - q_host|" in f for f in m["failures"])


def test_fails_when_the_adc_calibration_is_off(built, tmp_path):
    """The image rendered with counts_at_max 40 counts low; the real sensor (the spec) and the host
    run of the right image are the reference."""
    st, spec, art, host = built
    wrong = board_mod.board_spec({"counts_at_max": COUNTS_AT_MAX_OFF}, st.plant, st.law,
                                 reference=st.reference, duration=st.scenario.duration)
    bad = codegen.emit(st.law, str(tmp_path / "cal_off"), prefix=art.prefix, board=wrong)
    m = firmware_loop.run(bad, spec, st.scenario, host=host).metrics
    assert not m["pass"]
    assert m["max_output_diff"] > m["tolerance"]
    assert m["overruns"] == 0 and m["watchdog_resets"] == 0  # the loop ran fine; it controlled the wrong angles


class LostKicks(Tm4c1294):
    """Fixture: the watchdog never sees the image's kicks (a stalled bus to WDT0)."""

    def __init__(self, elf, **kw):
        super().__init__(elf, **kw)
        self.watchdog.ignore_kicks = True


class SlowCore(Tm4c1294):
    """Fixture: 150 cycles per instruction, so one step takes longer than its period (not than the
    watchdog's three periods)."""

    def __init__(self, elf, **kw):
        super().__init__(elf, cycles_per_instruction=150.0, cycles_per_branch=0.0, **kw)


def test_lost_watchdog_kicks_are_counted_resets(built):
    st, spec, art, host = built
    m = firmware_loop.run(art, spec, st.scenario, host=host, n_steps=40, emulator=LostKicks).metrics
    assert not m["pass"]
    # WDTLOAD = 3 periods: NMI at the first time-out, reset at the second, then the image boots again
    assert m["watchdog_resets"] >= 1
    assert any("watchdog reset" in f for f in m["failures"])


def test_overruns_come_from_the_images_own_counter(built):
    st, spec, art, host = built
    m = firmware_loop.run(art, spec, st.scenario, host=host, n_steps=10, emulator=SlowCore).metrics
    assert not m["pass"]
    assert m["overruns"] >= 1 and m["fw_fault"] & 0x01000000  # <P>_FW_FAULT_OVERRUN, drivers off
    assert m["period_share_pct"]["max"] > 100


def test_pin_duty_is_the_io_layers_rule(built):
    """n = round(d (LOAD + 1)) counts high, at most LOAD (CMP = n - 1 < LOAD), 0 off."""
    _, spec, _, _ = built
    L = spec.pwm_load
    n = np.array([0, 1, 2, L // 2, L - 1, L, L + 1])
    d = (n / (L + 1)).astype(np.float32)
    np.testing.assert_array_equal(spec.pin_duty(d), np.minimum(n, L) / (L + 1))
    assert spec.pin_duty(np.float32([-0.5]))[0] == 0.0
    assert spec.pin_duty(np.float32([np.nan]))[0] == 0.0


def test_gate_in_the_pipeline_shape(built):
    st, spec, art, host = built
    m, checks, res = firmware_loop.gate(st, art, spec, window_s=0.05, measured=host)
    assert [c.name for c in checks] == ["firmware_in_the_loop"] and checks[0].passed
    assert m["window_s"] == pytest.approx(0.05) and m["samples"] == 50
    assert "difference_from_measured_loop" in m


# ------------------------------------------------------------------------------------------------
# telemetry on UART0


def _run_keeping_the_emulator(built):
    st, spec, art, host = built
    kept = {}

    def make(elf):
        kept["emu"] = Tm4c1294(elf)
        return kept["emu"]

    res = firmware_loop.run(art, spec, st.scenario, host=host, emulator=make)
    return res, kept["emu"]


def test_every_telemetry_frame_is_the_emulated_state_of_its_step(built):
    """Every frame the image sends over UART0 decodes (CRC, version, length), comes every decimation-th step with
    none dropped, and holds that step's counts, q, v, u, status, fault and certificate margin bit for bit as the
    image's memory has them (verify.board.firmware_loop.TelemetryWatch); independently of the image, the counts
    are those the harness fed the ADC and q is the host build's calibration of them, bit for bit."""
    from codegen import telemetry

    st, spec, art, host = built
    res, emu = _run_keeping_the_emulator(built)
    t = res.metrics["telemetry"]
    assert res.metrics["pass"], res.metrics["failures"]
    n_steps = st.scenario.n_steps()
    assert t["enabled"] and t["mismatched_frames"] == 0 and t["dropped"] == 0 and t["uart_bytes_lost"] == 0
    assert t["frames_decoded"] + t["in_flight_at_end"] == t["frames_built"] == -(-n_steps // t["decimation"])
    assert t["margins_compared"] == t["frames_decoded"] - 1  # the certificate's, at every frame but step 0's
    assert abs(t["uart_baud"] / spec.telemetry_baud - 1) < 0.01  # the divisors give the baud rate asked
    frames, info = telemetry.decode(emu.uart0.received())
    assert len(frames) == t["frames_decoded"] and not info["bad_crc"]
    hb = HostBoard(art.host_lib, art.prefix, spec, nx=2 * spec.nq, nr=st.law.nr)
    for f in frames:
        q, _ = hb.measure(f.counts)
        assert q.astype(np.float32).tobytes() == f.q.tobytes(), f.seq
    assert np.ptp([f.q[0] for f in frames]) > 0 and any(np.any(f.u != 0) for f in frames)  # the arm moved


def test_telemetry_check_fails_on_a_wrong_frame_or_a_corrupted_byte(built):
    """The comparison is not vacuous: one bit of a recorded u flipped, or one byte of the stream corrupted, fails."""
    res, emu = _run_keeping_the_emulator(built)
    watch = res.telemetry
    assert watch.check()["failures"] == []
    d = watch.check()["decimation"]
    k = next(i for i, s in enumerate(watch.states) if (s["steps"] - 1) % d == 0 and i > 0)  # a frame's step
    good = watch.states[k]["u"]
    flipped = bytearray(good)
    flipped[0] ^= 1
    watch.states[k]["u"] = bytes(flipped)
    assert any("differ from the emulated state" in f for f in watch.check()["failures"])
    watch.states[k]["u"] = good
    b, end = emu.uart0.sent[len(emu.uart0.sent) // 2]
    emu.uart0.sent[len(emu.uart0.sent) // 2] = (b ^ 0x40, end)
    assert any("did not decode cleanly" in f for f in watch.check()["failures"])
