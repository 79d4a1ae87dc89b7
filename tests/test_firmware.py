"""Tests of the firmware image: the clock setup (PIOSC 16 MHz -> PLL
120 MHz) run from the reset vector in unicorn with the System Control
status bits modelled, the register-level board I/O (ADC0, PWM0, GPIO,
WDT0) and the order of the loop step, the budgets (stack, flash, SRAM,
cycles), and the QEMU boot smoke test with the clock code.

The portable board layer (``c/<p>_board.{h,c}``) is helper fw-board's; the
builds here use a minimal stand-in with the same API (FIRMWARE.md),
written by the test, so the image links.

The expected register values are recomputed here from the datasheet
formulas and tables (fVCO = fXTAL / ((Q+1)(N+1)) * (MINT + MFRAC/1024),
SysClk = fVCO / (PSYSDIV+1); the MEMTIM0 table row for 100 < f <= 120 MHz:
BCHT 0x6, BCE 0, WS 5; PWM count-down period LOAD + 1), not read back
from codegen.render.
"""

import dataclasses
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

import codegen
from codegen import budget, build, qemu, render
from codegen import spec as spec_mod
from tests.codegen_laws import arm_law

HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
NEED_ARM = pytest.mark.skipif(
    not HAVE_ARM, reason="arm-none-eabi-gcc not found: install with "
    "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
HAVE_QEMU = shutil.which("qemu-system-arm") is not None
P = "arm2ct"

#: The stand-in board's calibration (ours, for the test): counts outside
#: [COUNTS_MIN, COUNTS_MAX] are a sensor fault; 2048 counts = 0 rad.
COUNTS_MIN, COUNTS_MAX = 100, 3995
#: EK-TM4C1294XL crystal and the target clock (board user's guide; the
#: datasheet's 120 MHz maximum).
XTAL_HZ, SYSCLK_HZ = 25_000_000, 120_000_000


@dataclasses.dataclass(frozen=True)
class Board:
    """Stand-in for fw-board's BoardSpec: only the attributes the firmware
    templates read (codegen.render.BOARD_ATTRIBUTES)."""

    adc_channels: tuple = (0, 1)
    pwm_hz: float = 20_000.0
    pwm_pins: tuple = ("PF1", "PF2")
    dir_pins: tuple = ("PL0", "PL1")
    inb_pins: tuple = ("PH2", "PN2")
    enable_pins: tuple = ("PM0", "PM1")
    safe_state: str = "coast"
    # the stand-in board layer below has no x or u for a frame: no telemetry (tests/test_firmware_loop.py has it)
    telemetry_hz: float = 0.0
    telemetry_baud: int = 115200
    image: str = "run"
    counts_at_min: tuple = (COUNTS_MIN, COUNTS_MIN)
    counts_at_max: tuple = (COUNTS_MAX, COUNTS_MAX)
    output_timing: str = "next_tick"


@dataclasses.dataclass(frozen=True)
class BoardEndOfStep(Board):
    """The same board writing its duty as soon as the step ends."""

    output_timing: str = "end_of_step"


def _board_sources(p, spec, nq):
    """Minimal c/<p>_board.{h,c} with FIRMWARE.md's API: counts -> q
    (linear, range-checked), v = 0, r = 0, the law, |u| / u_max -> duty."""
    P_ = p.upper()
    h = f"""#ifndef {P_}_BOARD_H
#define {P_}_BOARD_H
#include <stdint.h>
#include "{p}_controller.h"
#define {P_}_NQ {nq}
#define {P_}_STATUS_SENSOR_FAULT 8u
#define {P_}_STATUS_DRIVERS_OFF 16u
typedef struct {{ {p}_state_t ctl; uint32_t k; unsigned off; }} {p}_board_t;
void {p}_board_init({p}_board_t *b);
unsigned {p}_fw_step({p}_board_t *b, const uint16_t counts[{P_}_NQ],
                     float duty[{P_}_NQ], uint8_t dir[{P_}_NQ]);
#endif
"""
    umax = ", ".join(f"{float(v)!r}f" for v in spec.u_max)
    c = f"""#include "{p}_board.h"
static const float {p}_umax[{P_}_NU] = {{ {umax} }};
void {p}_board_init({p}_board_t *b)
{{
    {p}_init(&b->ctl);
    b->k = 0u;
    b->off = 0u;
}}
unsigned {p}_fw_step({p}_board_t *b, const uint16_t counts[{P_}_NQ],
                     float duty[{P_}_NQ], uint8_t dir[{P_}_NQ])
{{
    float x[{P_}_NX];
    float r[{P_}_NR];
    float u[{P_}_NU];
    unsigned status;
    int i;
    for (i = 0; i < {P_}_NX; ++i) x[i] = 0.0f;
    for (i = 0; i < {P_}_NR; ++i) r[i] = 0.0f;
    for (i = 0; i < {P_}_NQ; ++i) {{
        if (counts[i] < {COUNTS_MIN}u || counts[i] > {COUNTS_MAX}u) b->off = 1u;
        x[i] = ((float)counts[i] - 2048.0f) * 0.0015f;
    }}
    status = {p}_step(&b->ctl, x, r, u);
    for (i = 0; i < {P_}_NQ; ++i) {{
        float t = i < {P_}_NU ? u[i] : 0.0f;
        float m = t < 0.0f ? -t : t;
        dir[i] = (uint8_t)(t < 0.0f);
        duty[i] = b->off ? 0.0f : m / {p}_umax[i];
    }}
    if (b->off) status |= {P_}_STATUS_SENSOR_FAULT | {P_}_STATUS_DRIVERS_OFF;
    b->k = b->k + 1u;
    return status;
}}
"""
    return h, c


def build_with_board(law, board, root, prefix=P, *, patch=None):
    """Emit the law's C, add the stand-in board layer, render the firmware
    with ``board`` and build the ELF (the assembly fw-board's pipeline will
    do). ``patch(path, text) -> text`` may rewrite a firmware source first.

    Returns
    -------
    codegen.Artifacts
        With ``target_elf`` set.
    """
    art = codegen.emit(law, os.path.join(root, "out"), prefix=prefix, target=False)
    out = art.out_dir
    spec = spec_mod.law_spec(law, prefix)
    nq = len(board.adc_channels) if board is not None else 0
    controller = [(f"c/{prefix}_law.c", True), (f"c/{prefix}_controller.c", False)]
    if board is not None:
        h, c = _board_sources(prefix, spec, nq)
        for name, text in ((f"{prefix}_board.h", h), (f"{prefix}_board.c", c)):
            with open(os.path.join(out, "c", name), "w") as fh:
                fh.write(text)
        controller.append((f"c/{prefix}_board.c", False))
    ctx, sched = render.context(spec, art.digest, board=board)
    firmware = render.firmware_sources(ctx, out)
    if patch is not None:
        for src, _ in firmware:
            path = os.path.join(out, src)
            with open(path) as fh:
                text = fh.read()
            with open(path, "w") as fh:
                fh.write(patch(src, text))
    tb = build.build_target(out, prefix, controller, firmware)
    build.gate_symbols(tb["elf"], out)
    with open(art.manifest) as fh:
        man = json.load(fh)
    man["systick"] = dict(sched, cpu_hz=render.CPU_HZ)
    with open(art.manifest, "w") as fh:
        json.dump(man, fh)
    return dataclasses.replace(art, target_elf=os.path.join(out, tb["elf"]))


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The shipped emit() image (no board: weak hooks)."""
    return codegen.emit(arm_law(), tmp_path_factory.mktemp("plain") / "out", prefix=P)


@pytest.fixture(scope="module")
def boarded(tmp_path_factory):
    """An image with the register-level I/O and the stand-in board layer."""
    if not HAVE_ARM:
        pytest.skip("arm-none-eabi-gcc not found")
    return build_with_board(arm_law(), Board(), str(tmp_path_factory.mktemp("board")))


# ------------------------------------------------------------------- clock

def test_clock_plan_matches_the_datasheet_formulas():
    plan = render.clock_plan()
    mint, mfrac = plan["pllfreq0"] & 0x3FF, (plan["pllfreq0"] >> 10) & 0x3FF
    q, n = (plan["pllfreq1"] >> 8) & 0x1F, plan["pllfreq1"] & 0x1F
    psysdiv = plan["rsclkcfg_run"] & 0x3FF
    fvco = XTAL_HZ / ((q + 1) * (n + 1)) * (mint + mfrac / 1024)
    assert fvco / (psysdiv + 1) == SYSCLK_HZ
    # TivaWare 2.1.4 (SYSCTL#22 workaround), 25 MHz, VCO 480: MINT 96,
    # N divisor 5, Q divisor 2, PSYSDIV 1.
    assert (mint, mfrac, n + 1, q + 1, psysdiv) == (96, 0, 5, 2, 1)
    assert plan["pllfreq0"] & (1 << 23)  # PLLPWR
    # RSCLKCFG: MEMTIMU | USEPLL | PLLSRC = MOSC, OSCSRC = PIOSC.
    assert plan["rsclkcfg_run"] == (1 << 31) | (1 << 28) | (3 << 24) | 1
    # MEMTIM0 row 100 < f <= 120 MHz: BCHT 0x6, BCE 0, WS 5, flash and
    # EEPROM halves equal, reserved bits 4 and 20 set.
    half = (0x6 << 6) | (0 << 5) | 5 | (1 << 4)
    assert plan["memtim0"] == (half << 16) | half == 0x01950195
    assert plan["flash_wait_states"] == 5
    assert plan["oscrng"] == 1  # 25 MHz >= 10 MHz: high-range drive
    with pytest.raises(ValueError, match="not reachable exactly"):
        render.clock_plan(cpu_hz=100_000_000)
    with pytest.raises(ValueError, match="no exact PLL setting"):
        render.clock_plan(xtal_hz=13_560_000)


def _check_clock(res):
    """The clock check: raise AssertionError naming what is wrong."""
    assert res["loop_started"], f"the loop never started: {res['violations']}"
    assert not res["violations"], res["violations"]
    assert res["sysclk_hz"] == SYSCLK_HZ, f"system clock {res['sysclk_hz']} Hz"
    assert res["rsclkcfg"] == 0x13000001, f"RSCLKCFG {res['rsclkcfg']:#010x}"
    assert res["memtim_effective"] == 0x01950195, f"MEMTIM0 {res['memtim_effective']:#010x}"
    assert (res["pllfreq0"], res["pllfreq1"]) == (0x00800060, 0x00000104)
    assert res["moscctl"] & 0x1C == 0x10  # NOXTAL and PWRDN clear, OSCRNG set


@NEED_ARM
@pytest.mark.parametrize("which", ["plain", "boarded"])
def test_reset_reaches_120mhz_before_the_loop(which, request):
    """From the reset vector to the SysTick enable: MOSC up, PLL locked,
    MEMTIM0 for 120 MHz in force at the switch, RSCLKCFG on the PLL, and
    the SysTick reload of a 1 kHz loop at 120 MHz."""
    art = request.getfixturevalue(which)
    emu = budget.Tm4c1294(art.target_elf)
    res = emu.boot()
    _check_clock(res)
    assert res["systick_reload"] == SYSCLK_HZ // 1000 - 1
    assert emu.read_u32(f"{P}_clock_status") == 0
    assert budget.boot_clock(art.target_elf)["ok"]


def _drop(line):
    def patch(src, text):
        if src.endswith("_startup.c"):
            assert line in text, line
            text = text.replace(line, "")
        return text
    return patch


def _memtim_after_switch(src, text):
    if src.endswith("_startup.c"):
        write = f"    {P.upper()}_SYSCTL_MEMTIM0 = {P.upper()}_MEMTIM0_RUN;\n"
        switch = f"    {P.upper()}_SYSCTL_RSCLKCFG = {P.upper()}_RSCLKCFG_RUN;\n"
        assert write in text and switch in text
        text = text.replace(write, "").replace(switch, switch + write)
    return text


@NEED_ARM
@pytest.mark.parametrize("patch, why", [
    (_drop(f"{P.upper()}_SYSCTL_RSCLKCFG = {P.upper()}_RSCLKCFG_RUN;"), "system clock"),
    (_drop(f"{P.upper()}_SYSCTL_PLLFREQ0 = {P.upper()}_PLLFREQ0_RUN;"), "never started"),
    (_memtim_after_switch, "memory timing"),
], ids=["no-switch", "no-pll-power", "memtim-after-switch"])
def test_clock_check_catches_a_broken_setup(tmp_path, patch, why):
    """The same image with the PLL switch removed, the PLL never powered,
    or MEMTIM0 written after the switch: the check fails and says why."""
    art = build_with_board(arm_law(), None, str(tmp_path), patch=patch)
    emu = budget.Tm4c1294(art.target_elf)
    res = emu.boot()
    with pytest.raises(AssertionError, match=why):
        _check_clock(res)
    assert not budget.boot_clock(art.target_elf)["ok"]
    if why == "never started":  # the PLL lock timed out: no loop, fault kept
        assert emu.read_u32(f"{P}_clock_status") == 2  # CLOCK_FAIL_PLL
        assert emu.read_u32(f"{P}_fw_fault") == 0x20000000 | 2


def test_systick_reload_derives_from_the_one_clock_constant():
    sched = render.systick_schedule(1e-3)
    assert sched["reload"] + 1 == render.CPU_HZ // 1000
    sched = render.systick_schedule(1e-3, cpu_hz=60_000_000)
    assert sched["reload"] + 1 == 60_000


# ------------------------------------------------------------- board I/O

def _gpio(base_letter):
    return 0x40058000 + 0x1000 * "ABCDEFGHJKLMNPQ".index(base_letter)


@NEED_ARM
def test_io_init_registers_and_safe_start(boarded):
    emu = budget.Tm4c1294(boarded.target_elf)
    assert emu.boot()["loop_started"]
    pwm, adc, wdt = 0x40028000, 0x40038000, 0x40000000
    load = SYSCLK_HZ // 20_000 - 1  # count-down period LOAD + 1 = 6000
    for gen in (0, 1):  # PF1 = M0PWM1 (gen 0, B), PF2 = M0PWM2 (gen 1, A)
        assert emu.peek(pwm + 0x50 + 0x40 * gen) == load
        assert emu.peek(pwm + 0x40 + 0x40 * gen) & 1  # generator enabled
    assert emu.peek(pwm + 0x008) == 0  # outputs off until the first command
    # ADC0 SS0: AIN0 at step 0, AIN1 at step 1, END|IE at step 1, enabled.
    assert emu.peek(adc + 0x040) == 0x10 and emu.peek(adc + 0x044) == 0x60
    assert emu.peek(adc + 0x000) & 1
    # Pins: PE3/PE2 analog, PF1/PF2 alternate function 6, PL0/1 and PM0/1 outputs.
    e, f, l, m = (_gpio(c) for c in "EFLM")
    assert emu.peek(e + 0x528) & 0x0C == 0x0C and emu.peek(e + 0x51C) & 0x0C == 0
    assert emu.peek(f + 0x420) & 0x06 == 0x06 and emu.peek(f + 0x52C) & 0xFF0 == 0x660
    assert emu.peek(l + 0x400) & 0x03 == 0x03 and emu.peek(m + 0x400) & 0x03 == 0x03
    for mask in (1, 2):  # enable pins PM0, PM1 written low
        assert emu.peek(m + (mask << 2)) == 0
    # Watchdog: 3 periods of 120000 cycles, NMI | reset | on, stalled by the debugger.
    assert emu.peek(wdt + 0x000) == 3 * 120_000
    assert emu.peek(wdt + 0x008) == 0x7 and emu.peek(wdt + 0x418) & 0x100


@NEED_ARM
def test_loop_step_order_delay_and_pwm(boarded):
    """Step 1 computes a command but writes nothing (one sample of delay);
    step 2 writes step 1's duty: CMP = round(duty * 6000) - 1 on the
    generator of each pin, the output on, the direction pin, drivers on."""
    emu = budget.Tm4c1294(boarded.target_elf)
    assert emu.boot()["loop_started"]
    pwm, l, m = 0x40028000, _gpio("L"), _gpio("M")
    emu.adc_counts = [2600, 1500]
    emu.call(f"{P}_loop_step")
    assert emu.peek(pwm + 0x008) == 0  # nothing written yet
    duty = emu.read_floats(f"{P}_duty", 2)
    dirs = emu.mem_read(emu.symbols[f"{P}_dir"][0], 2)
    assert np.all(duty > 0) and np.all(duty <= 1)
    emu.adc_counts = [2048, 2048]
    emu.call(f"{P}_loop_step")
    n = np.rint(duty.astype(np.float64) * 6000).astype(int)
    assert emu.peek(pwm + 0x5C + 0x40 * 0) == n[0] - 1  # PF1: gen 0 CMPB
    assert emu.peek(pwm + 0x58 + 0x40 * 1) == n[1] - 1  # PF2: gen 1 CMPA
    assert emu.peek(pwm + 0x008) == (1 << 1) | (1 << 2)
    for i, mask in enumerate((1, 2)):
        assert emu.peek(l + (mask << 2)) == (mask if dirs[i] else 0)
        assert emu.peek(m + (mask << 2)) == mask  # driver enabled
    assert emu.read_u32(f"{P}_fw_fault") == 0


@NEED_ARM
def test_end_of_step_writes_the_duty_in_the_same_step(tmp_path):
    """output_timing = end_of_step: the first step's own duty is on the pins when it returns."""
    art = build_with_board(arm_law(), BoardEndOfStep(), str(tmp_path))
    emu = budget.Tm4c1294(art.target_elf)
    assert emu.boot()["loop_started"]
    pwm = 0x40028000
    emu.adc_counts = [2600, 1500]
    emu.call(f"{P}_loop_step")
    duty = emu.read_floats(f"{P}_duty", 2)
    n = np.rint(duty.astype(np.float64) * 6000).astype(int)
    assert emu.peek(pwm + 0x5C + 0x40 * 0) == n[0] - 1 and emu.peek(pwm + 0x58 + 0x40 * 1) == n[1] - 1
    assert emu.peek(pwm + 0x008) == (1 << 1) | (1 << 2)
    assert emu.read_u32(f"{P}_fw_fault") == 0


@NEED_ARM
@pytest.mark.parametrize("cause", ["sensor", "adc", "overrun", "watchdog"])
def test_faults_end_in_the_safe_state(boarded, cause):
    """A sensor fault from the step, an ADC time-out, an overrun and the
    watchdog NMI each turn the PWM outputs off and the enables low, and
    the reason stays in <p>_fw_fault."""
    emu = budget.Tm4c1294(boarded.target_elf)
    assert emu.boot()["loop_started"]
    pwm, m = 0x40028000, _gpio("M")
    emu.adc_counts = [2600, 1500]
    emu.call(f"{P}_loop_step")
    emu.call(f"{P}_loop_step")
    assert emu.peek(pwm + 0x008) != 0  # running, drivers on
    if cause == "sensor":
        emu.adc_counts = [4095, 1500]
    elif cause == "adc":
        emu.adc_stuck = True
    elif cause == "overrun":
        emu.scs[0xD04] = 1 << 26  # PENDSTSET: the next tick came during the step
    if cause == "watchdog":
        emu.max_instructions = 2000
        with pytest.raises(budget.BudgetError, match="did not return"):
            emu.call(f"{P}_nmi_handler")  # waits for the watchdog reset
        expect = 0x08000000
    else:
        emu.call(f"{P}_loop_step")
        expect = dict(sensor=0x04000000 | 8 | 16, adc=0x02000000, overrun=0x01000000)[cause]
    assert emu.peek(pwm + 0x008) == 0
    for mask in (1, 2):
        assert emu.peek(m + (mask << 2)) == 0
    fault = emu.read_u32(f"{P}_fw_fault")
    assert fault & expect == expect, hex(fault)
    if cause != "watchdog":  # latched: a good step does not re-enable the drivers
        emu.adc_counts, emu.adc_stuck = [2048, 2048], False
        emu.scs[0xD04] = 0
        emu.call(f"{P}_loop_step")
        assert emu.peek(pwm + 0x008) == 0


def test_io_context_refuses_bad_boards():
    ok = Board()
    cases = [
        (dict(pwm_pins=("PF1", "PL5")), "no M0PWM output"),
        (dict(dir_pins=("PC2", "PL1")), "JTAG"),
        (dict(dir_pins=("PF1", "PL1")), "already used"),
        (dict(dir_pins=("PI0", "PL1")), "not a TM4C1294NCPDT pin"),
        (dict(dir_pins=("PG2", "PL1")), "not a TM4C1294NCPDT pin"),  # port G has 2 pins
        (dict(pwm_hz=19_000.0), "below 20000"),
        (dict(pwm_hz=2e6), "fewer than 100"),
        (dict(adc_channels=(0, 0)), "distinct"),
        (dict(adc_channels=(0, 20)), "distinct"),
        (dict(enable_pins=("PM0", "PM1", "PM2")), "one per joint"),
        (dict(counts_at_min=(1,)), "1 entries for 2 joints"),
        (dict(adc_channels=tuple(range(9)), pwm_pins=("PF1",) * 9), "1..8"),
    ]
    for change, msg in cases:
        with pytest.raises(ValueError, match=msg):
            render.io_context(dataclasses.replace(ok, **change), period_cycles=120_000)
    with pytest.raises(ValueError, match="WDTLOAD"):
        render.io_context(ok, period_cycles=2 ** 31)
    shared = render.io_context(dataclasses.replace(ok, enable_pins=("PM0",)),
                               period_cycles=120_000)["io"]
    assert [j["enable"]["name"] for j in shared["joints"]] == ["PM0", "PM0"]
    fast = render.io_context(dataclasses.replace(ok, pwm_hz=1e6), period_cycles=120_000)["io"]
    assert fast["pwm_load"] == 119  # 120 MHz / 1 MHz = 120 counts
    assert render.io_context(None, period_cycles=120_000) == dict(has_board=False, io=None)
    assert set(render.BOARD_ATTRIBUTES) == {f.name for f in dataclasses.fields(Board)}


@NEED_ARM
def test_strict_flags_and_clean_symbols_with_the_board(boarded):
    """The board build went through build_target with -std=c99 -pedantic
    -Werror -Wdouble-promotion -Wfloat-conversion and the double/heap gate;
    the I/O object exports only prefixed symbols."""
    obj = os.path.join(boarded.out_dir, "firmware", "obj", f"{P}_io.o")
    out = subprocess.run(["arm-none-eabi-nm", "-g", "--defined-only", obj],
                         capture_output=True, text=True, check=True).stdout
    names = [ln.split()[-1] for ln in out.splitlines() if ln.strip()]
    assert names and all(n.startswith(f"{P}_") for n in names), names
    for flag in ("-Werror", "-pedantic", "-Wfloat-conversion", "-Wdouble-promotion"):
        assert flag in build.WARN_FLAGS


@NEED_ARM
def test_flash_image_for_lm4flash(boarded):
    """firmware/<p>.bin (what lm4flash writes from address 0) is the flash
    content of the ELF: text + data, starting with the vector table."""
    image = os.path.join(boarded.out_dir, "firmware", f"{P}.bin")
    data = open(image, "rb").read()
    size = build.size_berkeley([boarded.target_elf], boarded.out_dir)[boarded.target_elf]
    assert len(data) == size["text"] + size["data"]
    sp, reset = np.frombuffer(data[:8], dtype="<u4")
    assert sp == 0x20000000 + 256 * 1024  # initial SP: top of SRAM
    emu = budget.Tm4c1294(boarded.target_elf)
    assert reset == emu.symbols[f"{P}_reset_handler"][0]  # Thumb bit set in both


# ---------------------------------------------------------------- budgets

def _counts_samples(seed, n=20):
    rng = np.random.default_rng(seed)
    return [rng.integers(COUNTS_MIN, COUNTS_MAX, 2) for _ in range(n)]


def _state_samples(seed, n=20):
    rng = np.random.default_rng(seed)
    return [(np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)],
             np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2),
                   rng.uniform(-10, 10, 2)]) for _ in range(n)]


@NEED_ARM
@pytest.mark.parametrize("which", ["plain", "boarded"])
def test_budget_present_and_consistent(which, request):
    art = request.getfixturevalue(which)
    samples = _counts_samples(1) if which == "boarded" else _state_samples(1)
    b = budget.compute(art.out_dir, P, samples=samples)
    for key in ("stack_bytes", "flash_bytes", "sram_bytes", "cycles_per_step", "load_pct"):
        assert key in b and key in b["limits"], key
    assert 0 < b["stack_bytes"] <= b["limits"]["stack_bytes"] == render.STACK_BYTES
    assert 0 < b["flash_bytes"] <= 1024 * 1024 and 0 < b["sram_bytes"] <= 256 * 1024
    size = build.size_berkeley([art.target_elf], art.out_dir)[art.target_elf]
    assert b["flash_bytes"] == size["text"] + size["data"]
    sections = subprocess.run(["arm-none-eabi-size", "-A", art.target_elf], capture_output=True,
                              text=True, check=True).stdout
    reserve = next(int(ln.split()[1]) for ln in sections.splitlines()
                   if ln.startswith(".stack_reserve"))
    assert render.STACK_BYTES <= reserve < render.STACK_BYTES + 8  # + alignment to 8
    assert b["sram_bytes"] == size["data"] + size["bss"] - reserve + b["stack_bytes"]
    assert b["cycles_per_step_low"] <= b["cycles_per_step"]
    assert b["load_pct"] == pytest.approx(100 * b["cycles_per_step"] / 120_000, abs=1e-3)
    assert b["flash_wait_states"] == 5
    # The deepest stack path of the tick goes through the controller's step (then its law or its
    # out-of-line checks, whichever is deeper).
    path = b["stack"]["levels"]["priority0"]["path"]
    assert path[:2] == [f"{P}_systick_handler", f"{P}_loop_step"] and f"{P}_step" in path
    if which == "boarded":
        assert b["stack"]["levels"]["nmi"]["root"] == f"{P}_nmi_handler"
        assert "ADC conversions (2 x 1 us)" in b["cycle_model"]
    assert budget.misses(b) == []


@NEED_ARM
def test_static_stack_bound_covers_the_measured_stack(boarded):
    """Paint the stack, run loop steps in unicorn, find the deepest byte
    written: the static bound of the SysTick path is at least that."""
    b = budget.stack_usage(boarded.out_dir, P)
    emu = budget.Tm4c1294(boarded.target_elf)
    assert emu.boot()["loop_started"]
    top = emu.initial_sp - 256  # where Tm4c1294.call puts SP
    span = 4096
    emu.mem_write(top - span, b"\xa5" * span)
    for counts in _counts_samples(2, 5):
        emu.adc_counts = list(counts)
        emu.call(f"{P}_loop_step")
    painted = emu.mem_read(top - span, span)
    used = span - next(i for i, c in enumerate(painted) if c != 0xA5)
    static = b["levels"]["priority0"]["bytes"]
    assert 0 < used <= static, (used, static)


def _mini_image(tmp_path, body):
    """A minimal linked image (vector table + C body) laid out as an emit
    output, for the stack analysis alone."""
    fw = tmp_path / "firmware"
    (fw / "obj").mkdir(parents=True)
    (fw / "m.c").write_text(
        "#include <stdint.h>\nextern uint32_t _estack;\nvoid r(void);\n"
        "__attribute__((section(\".isr_vector\"), used)) void (* const v[2])(void) = "
        "{ (void (*)(void))0x20040000u, r };\n" + body)
    ld = fw / "m.ld"
    ld.write_text("ENTRY(r)\nMEMORY { FLASH (rx) : ORIGIN = 0, LENGTH = 1024K\n"
                  "SRAM (rwx) : ORIGIN = 0x20000000, LENGTH = 256K }\n"
                  "SECTIONS { .isr_vector : { KEEP(*(.isr_vector)) } > FLASH\n"
                  ".text : { *(.text*) *(.rodata*) } > FLASH\n"
                  ".bss : { *(.bss*) } > SRAM }\n")
    flags = ["-mcpu=cortex-m4", "-mthumb", "-O1", "-fstack-usage", "-ffunction-sections"]
    build.run(["arm-none-eabi-gcc"] + flags + ["-c", "m.c", "-o", "obj/m.o"], str(fw))
    build.run(["arm-none-eabi-gcc"] + flags + ["-nostartfiles", "-nostdlib", "-T", "m.ld",
                                               "-o", "mini.elf", "obj/m.o"], str(fw))
    return str(tmp_path)


@NEED_ARM
def test_stack_analysis_refuses_recursion(tmp_path):
    body = ("volatile int g;\n__attribute__((noinline)) int f(int n) "
            "{ volatile int a[8]; a[0] = n; return n > 0 ? f(n - 1) + a[0] : 0; }\n"
            "void r(void) { g = f(g); for (;;) {} }\n")
    with pytest.raises(budget.BudgetError, match="recursion in the call graph: f -> f"):
        budget.stack_usage(_mini_image(tmp_path, body), "mini")


@NEED_ARM
def test_stack_analysis_sums_the_frames_along_the_path(tmp_path):
    body = ("volatile int g;\n"
            "__attribute__((noinline)) int leaf(int n) { volatile int a[16]; a[3] = n; return a[3]; }\n"
            "__attribute__((noinline)) int mid(int n) { volatile int b[4]; b[0] = leaf(n); return b[0]; }\n"
            "void r(void) { g = mid(g); for (;;) {} }\n")
    root = _mini_image(tmp_path, body)
    frames = {}
    with open(os.path.join(root, "firmware", "obj", "m.su")) as fh:
        for line in fh:
            loc, size, _ = line.split("\t")
            frames[loc.rsplit(":", 1)[1]] = int(size)
    res = budget.stack_usage(root, "mini")
    assert res["levels"]["thread"]["path"] == ["r", "mid", "leaf"]
    assert res["levels"]["thread"]["bytes"] == frames["r"] + frames["mid"] + frames["leaf"]
    assert res["stack_bytes"] == res["levels"]["thread"]["bytes"]  # no handlers


def test_misses_say_by_how_much():
    b = dict(stack_bytes=9000, flash_bytes=10, sram_bytes=10, cycles_per_step=70_000,
             load_pct=58.3, limits=dict(stack_bytes=8192, flash_bytes=1 << 20,
                                        sram_bytes=1 << 18, cycles_per_step=60_000,
                                        load_pct=50.0))
    missed = budget.misses(b)
    assert missed[0] == "stack_bytes 9000 > 8192 (by 808 bytes, 9.9 %)"
    assert any(m.startswith("load_pct 58.3 > 50 (by 8.3 % of the period") for m in missed)
    with pytest.raises(budget.BudgetError, match="misses its budget: stack_bytes 9000"):
        budget.require(b)
    ok = dict(b, stack_bytes=100, cycles_per_step=10, load_pct=1.0)
    assert budget.require(ok) is ok


def test_cycle_model_bounds():
    c = budget.cycles(1000, 100, adc_channels=6)
    assert c["flash_wait_states"] == 5
    assert c["adc_wait_cycles"] == 6 * 120  # 1 us per conversion at 120 MHz
    assert c["cycles_low"] == 1000 + 100 + budget.EXCEPTION_CYCLES_LOW + 720
    assert c["cycles_high"] == 2000 + 100 * 8 + budget.EXCEPTION_CYCLES_HIGH + 720


# ------------------------------------------------------------------- QEMU

@NEED_ARM
@pytest.mark.skipif(not HAVE_QEMU, reason="qemu-system-arm not found: apt-get install "
                    "qemu-system-arm")
@pytest.mark.parametrize("which", ["plain", "boarded"])
def test_qemu_smoke_runs_with_the_clock_code(which, request):
    """The smoke build (-D<P>_QEMU_MPS2 skips the TM4C1294 clock and I/O
    registers QEMU's mps2-an386 does not have) runs 20 SysTick steps; the
    shipped startup still contains the clock setup."""
    art = request.getfixturevalue(which)
    res = qemu.smoke(art, steps=20, timeout=60)
    assert res["returncode"] == 0, res
    with open(os.path.join(art.out_dir, "firmware", f"{P}_startup.c")) as fh:
        text = fh.read()
    assert f"clock = {P}_clock_init();" in text and f"#ifndef {P.upper()}_QEMU_MPS2" in text
