"""Tests of codegen.emulator: the TM4C1294 models against the ARMv7-M and TM4C1294 datasheet rules.

A small test image (written here, linked with arm-none-eabi-gcc) exercises
the core side: SysTick (ticks every RVR + 1 cycles, CVR counting down,
PENDSTSET while the handler overruns), exception entry and return (the
thread's R0-R3, R12, SP and S0 survive the handler that clobbers them),
WFI (the core sleeps: no instructions between ticks), the watchdog (NMI at
the first time-out, a counted reset at the second, the image booting
again). The board I/O of a real image (arm2_pdff's) exercises ADC0's
sequencer and FIFO and the PWM/GPIO read-back; unmodelled addresses fail
naming the address. The unicorn facts the emulator relies on (WFI stops
the run, an EXC_RETURN branch raises interrupt 8) are checked on
hand-assembled Thumb code.
"""

import dataclasses
import shutil
import struct
import subprocess

import numpy as np
import pytest

import codegen
from codegen.emulator import EXCEPTION_ENTRY_CYCLES, EmulatorError, Tm4c1294
from verify.driver import pipeline

HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
NEED_ARM = pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found: install with "
                              "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
#: SysTick reload of the test image: a tick every 1000 cycles
RELOAD = 999

TEST_IMAGE = r"""
#include <stdint.h>
#define REG(a) (*(volatile uint32_t *)(a))
volatile uint32_t t_cfg_wdt, t_spin;                                  /* set by the test before boot */
volatile uint32_t t_boots, t_ticks, t_pend_seen, t_bad, t_wakes, t_nmi;  /* SRAM is never cleared here */
void t_reset(void);
void t_systick(void);
void t_nmi_handler(void);
void t_fault(void);
__attribute__((section(".isr_vector"), used)) void (*const t_vectors[16])(void) = {
    (void (*)(void))0x20010000u, t_reset, t_nmi_handler, t_fault, t_fault, t_fault, t_fault,
    0, 0, 0, 0, t_fault, t_fault, 0, t_fault, t_systick};

void t_systick(void)
{
    uint32_t i;
    t_ticks++;
    for (i = 0; i < t_spin; ++i) {
        __asm__ volatile ("nop");
    }
    if (REG(0xE000ED04u) & (1u << 26)) {  /* ICSR.PENDSTSET: the next tick came during this one */
        t_pend_seen++;
    }
    /* clobber what the exception frame must give back */
    __asm__ volatile ("mov r0, #1\n mov r1, #2\n mov r2, #3\n mov r3, #4\n mov r12, #5\n vmov s0, r0"
                      ::: "r0", "r1", "r2", "r3", "r12", "s0", "memory");
}

void t_nmi_handler(void)
{
    t_nmi++;
    for (;;) {
    }
}

void t_fault(void)
{
    for (;;) {
    }
}

void t_reset(void)
{
    t_boots++;
    if (t_cfg_wdt != 0u) {
        REG(0x40000C00u) = 0x1ACCE551u;
        REG(0x40000000u) = t_cfg_wdt;
        REG(0x40000008u) = 7u;  /* INTTYPE (NMI) | RESEN | INTEN */
        REG(0x40000C00u) = 0u;
    }
    REG(0xE000E014u) = RELOAD;
    REG(0xE000E018u) = 0u;
    REG(0xE000E010u) = 7u;
    __asm__ volatile (
        "movw r6, #0\n movt r6, #0x4040\n vmov s0, r6\n mov r7, sp\n"
        "mov r0, #0x11\n mov r1, #0x22\n mov r2, #0x33\n mov r3, #0x44\n mov r12, #0x55\n"
        "1: wfi\n"
        "cmp r0, #0x11\n bne 2f\n cmp r1, #0x22\n bne 2f\n cmp r2, #0x33\n bne 2f\n"
        "cmp r3, #0x44\n bne 2f\n cmp r12, #0x55\n bne 2f\n mov r5, sp\n cmp r5, r7\n bne 2f\n"
        "vmov r5, s0\n cmp r5, r6\n bne 2f\n"
        "movw r4, #:lower16:t_wakes\n movt r4, #:upper16:t_wakes\n ldr r5, [r4]\n add r5, #1\n str r5, [r4]\n"
        "b 1b\n"
        "2: movw r4, #:lower16:t_bad\n movt r4, #:upper16:t_bad\n mov r5, #1\n str r5, [r4]\n b 1b\n"
        ::: "r0", "r1", "r2", "r3", "r4", "r5", "r6", "r7", "r12", "s0", "memory");
}
"""

LINKER = """
MEMORY { FLASH (rx) : ORIGIN = 0, LENGTH = 1M
         SRAM (rwx) : ORIGIN = 0x20000000, LENGTH = 256K }
SECTIONS {
  .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
  .text : { *(.text*) *(.rodata*) } > FLASH
  .bss (NOLOAD) : { *(.bss*) *(COMMON) } > SRAM
}
"""


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    d = tmp_path_factory.mktemp("emu")
    (d / "t.c").write_text(TEST_IMAGE.replace("RELOAD;", f"{RELOAD}u;"))
    (d / "t.ld").write_text(LINKER)
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16",
                    "-O1", "-nostdlib", "-nostartfiles", "-T", "t.ld", "t.c", "-o", "t.elf"], cwd=d, check=True)
    return str(d / "t.elf")


def booted(elf, **config):
    emu = Tm4c1294(elf)
    for name, value in config.items():
        emu.mem_write(emu.symbols[name][0], struct.pack("<I", value))
    assert emu.boot()["loop_started"]
    return emu, emu.systick_enabled_at


def u32(emu, name):
    return emu.read_u32(name)


@NEED_ARM
def test_systick_ticks_every_reload_plus_one_cycles(image):
    emu, t0 = booted(image)
    emu.run_until(t0 + 10 * (RELOAD + 1) + 500)
    assert u32(emu, "t_ticks") == 10 and emu.ticks == 10
    assert [t for _, t, _ in emu.systick_log] == [t0 + k * (RELOAD + 1) for k in range(1, 11)]
    assert all(t_out - t_in > EXCEPTION_ENTRY_CYCLES for _, t_in, t_out in emu.systick_log)
    # CVR counts down from RVR to 0 and reloads: 300 cycles after the 11th tick it reads RVR + 1 - 300
    emu.run_until(t0 + 11 * (RELOAD + 1) + 300)
    assert emu.sleeping
    assert emu.peek(0xE000E018) == RELOAD + 1 - 300


@NEED_ARM
def test_exception_frame_gives_the_thread_its_registers_back(image):
    """The handler clobbers R0-R3, R12 and S0; after each return the thread finds its values and SP."""
    emu, t0 = booted(image)
    emu.run_until(t0 + 20 * (RELOAD + 1) + 500)
    assert u32(emu, "t_bad") == 0
    assert u32(emu, "t_wakes") == 20  # the thread resumed after the WFI once per tick


@NEED_ARM
def test_wfi_sleeps_until_the_next_tick(image):
    emu, t0 = booted(image)
    emu.run_until(t0 + 100 * (RELOAD + 1) + 500)
    per_tick = emu.instructions / 100
    # the handler and the thread's check are ~40 instructions; a core spinning instead of sleeping
    # would execute ~(RELOAD + 1) / 2 per tick at 2 cycles each
    assert per_tick < 100, per_tick


@NEED_ARM
def test_a_handler_longer_than_the_period_sees_the_next_tick_pending(image):
    emu, t0 = booted(image, t_spin=100)
    emu.run_until(t0 + 20 * (RELOAD + 1) + 1)
    busy = [t_out - t_in for _, t_in, t_out in emu.systick_log]
    assert len(busy) > 5 and min(busy) > RELOAD + 1  # every run overran its slot
    assert u32(emu, "t_pend_seen") == len(busy)  # and saw the next tick pending at its end
    assert u32(emu, "t_bad") == 0  # tail-chained entries keep the thread's frame intact
    assert emu.ticks == 20 and emu.missed_ticks > 0  # ticks while one was pending are lost


@NEED_ARM
def test_watchdog_nmi_then_a_counted_reset(image):
    load = 2500
    emu, t0 = booted(image, t_cfg_wdt=load)
    start = emu.watchdog.loaded_at
    emu.run_until(start + load + 1 + 200)  # first time-out: RIS, NMI (the handler spins)
    assert u32(emu, "t_nmi") == 1 and emu.watchdog.ris == 1 and emu.watchdog_resets == 0
    ticks = u32(emu, "t_ticks")
    emu.run_until(start + 2 * (load + 1) + 10)  # second time-out with RIS still set: reset
    assert emu.watchdog_resets == 1
    assert u32(emu, "t_ticks") == ticks  # no tick was taken while the NMI ran (it preempts SysTick)
    emu.run_until(emu.cycles + 3 * (RELOAD + 1))
    assert u32(emu, "t_boots") == 2  # booted again from the reset vector; SRAM kept
    assert emu.systick_started and u32(emu, "t_ticks") > ticks


def _probe(emu, code):
    """Thumb code in SRAM, callable by name (the emulator's call())."""
    addr = 0x20020000
    emu.mem_write(addr, code)
    emu.symbols["probe"] = (addr | 1, len(code))


@NEED_ARM
@pytest.mark.parametrize("address, words", [
    (0x4000D000, ["0x4000d000", "unmapped"]),                  # UART1: no model (UART0 is the telemetry's)
    (0x4000C800, ["0x4000c800", "UART0 + 0x800", "not modelled"]),  # UART0, no such register
    (0x40028800, ["0x40028800", "PWM0 + 0x800", "not modelled"]),  # PWM0, no such register
    (0x400FE06C, ["0x400fe06c", "System Control + 0x06c"]),      # an unmodelled System Control register
])
def test_unmodelled_accesses_fail_naming_the_address(image, address, words):
    emu, _ = booted(image)
    _probe(emu, struct.pack("<HH", 0x6808, 0x4770))  # ldr r0, [r1]; bx lr
    with pytest.raises(EmulatorError) as err:
        emu.call("probe", 0, address)
    for w in words:
        assert w in str(err.value)


def test_unicorn_facts_the_model_relies_on():
    """WFI ends emu_start with PC after it; a branch to EXC_RETURN raises interrupt 8 (EXCP_EXCEPTION_EXIT)."""
    import unicorn as uc
    import unicorn.arm_const as arm

    mu = uc.Uc(uc.UC_ARCH_ARM, uc.UC_MODE_THUMB | uc.UC_MODE_MCLASS)
    mu.ctl_set_cpu_model(arm.UC_CPU_ARM_CORTEX_M4)
    mu.mem_map(0, 0x10000)
    mu.mem_map(0x20000000, 0x10000)
    # movs r0, #1; wfi; mvn r1, #6 (0xFFFFFFF9); bx r1
    mu.mem_write(0x1000, struct.pack("<HHHHH", 0x2001, 0xBF30, 0xF06F, 0x0106, 0x4708))
    mu.reg_write(arm.UC_ARM_REG_SP, 0x20008000)
    seen = []

    def on_intr(mu_, intno, user):
        seen.append(intno)
        mu_.emu_stop()

    mu.hook_add(uc.UC_HOOK_INTR, on_intr)
    mu.emu_start(0x1001, 0, count=10)
    assert mu.reg_read(arm.UC_ARM_REG_PC) == 0x1004 and mu.reg_read(arm.UC_ARM_REG_R0) == 1 and not seen
    mu.emu_start(0x1005, 0, count=10)
    assert seen == [8] and mu.reg_read(arm.UC_ARM_REG_PC) & ~1 == 0xFFFFFFF8


# ------------------------------------------------------------------ board I/O of a real image

@pytest.fixture(scope="module")
def arm2(tmp_path_factory):
    st = pipeline.prepare("designs/arm2_pdff.toml", duration=0.05)
    spec, _ = pipeline.board_of(st)
    art = codegen.emit(st.law, str(tmp_path_factory.mktemp("arm2")), prefix=st.cfg["codegen"]["prefix"],
                       board=spec)
    return spec, art


@NEED_ARM
def test_adc_sequencer_converts_the_channels_of_its_mux(arm2):
    """io_read starts sequencer 0: step i converts the AIN channel SSMUX0/SSEMUX0 names; counts in step order."""
    spec, art = arm2
    emu = Tm4c1294(art.target_elf)
    assert emu.boot()["loop_started"]
    buf = emu.initial_sp - 4096
    ch = spec.adc_channels
    emu.analog_inputs = {ch[0]: 1234, ch[1]: 3001}
    assert emu.call(f"{art.prefix}_io_read", buf)[0] == 0
    assert struct.unpack("<2H", emu.mem_read(buf, 4)) == (1234, 3001)
    emu.analog_inputs = {ch[0]: 3001, ch[1]: 1234}
    emu.call(f"{art.prefix}_io_read", buf)
    assert struct.unpack("<2H", emu.mem_read(buf, 4)) == (3001, 1234)
    assert emu.peek(0x40038000 + 0x04C) & 0x100  # FIFO empty after both results were read
    emu.analog_inputs = {ch[0]: 1234}
    with pytest.raises(EmulatorError, match=f"AIN{ch[1]}"):
        emu.call(f"{art.prefix}_io_read", buf)


@NEED_ARM
def test_pwm_and_direction_pins_read_back_as_commands(arm2):
    """io_write(duty, dir): CMP = n - 1 with n = round(duty (LOAD + 1)) (at most LOAD), the output and the
    drivers enabled, the direction pin at dir; the decoded duty is n / (LOAD + 1)."""
    spec, art = arm2
    emu = Tm4c1294(art.target_elf)
    assert emu.boot()["loop_started"]
    L = spec.pwm_load
    rng = np.random.default_rng(7)
    duty_addr, dir_addr = emu.initial_sp - 4096, emu.initial_sp - 4096 + 64
    for duty, direction in [(rng.uniform(0, 1, 2), rng.integers(0, 2, 2)), (np.array([1.0, 0.0]), np.array([1, 0]))]:
        emu.mem_write(duty_addr, np.asarray(duty, "<f4").tobytes())
        emu.mem_write(dir_addr, np.asarray(direction, np.uint8).tobytes())
        emu.call(f"{art.prefix}_io_write", duty_addr, dir_addr)
        for j in range(spec.nq):
            n = min(int(np.floor(np.float32(duty[j]) * np.float32(L + 1) + np.float32(0.5))), L)
            out = spec.pwm_outputs[j]
            cmp_reg = 0x40028000 + 0x40 + 0x40 * (out // 2) + (0x18 if out % 2 == 0 else 0x1C)
            if n > 0:
                assert emu.peek(cmp_reg) == n - 1
            assert emu.pwm_duty(out, spec.pwm_pins[j]) == pytest.approx(n / (L + 1), abs=0)
            assert emu.pin(spec.dir_pins[j]) == (True, bool(direction[j]))
            assert emu.pin(spec.inb_pins[j]) == (True, not direction[j])  # INB: its own pin, NOT INA
            assert emu.pin(spec.enable_pins[j]) == (True, True)
    emu.call(f"{art.prefix}_io_safe")
    assert all(emu.pwm_duty(o, p) == 0.0 for o, p in zip(spec.pwm_outputs, spec.pwm_pins))
    assert all(emu.pin(p) == (True, False) for p in spec.enable_pins)  # coast, the default: EN low


@NEED_ARM
def test_the_brake_safe_state_drives_ina_inb_high_and_boots_coasting(arm2, tmp_path):
    """safe_state = "brake": io_safe leaves PWM off, INA = INB = 1 and EN high (the VNH5019's brake to VCC), which
    firmware in the loop reads as no drive torque; from reset to the loop the drivers coast (EN low) all the same."""
    from verify.board.firmware_loop import actuator_torque

    spec, _ = arm2
    spec = dataclasses.replace(spec, safe_state="brake")
    st = pipeline.prepare("designs/arm2_pdff.toml", duration=0.05)
    art = codegen.emit(st.law, str(tmp_path), prefix=st.cfg["codegen"]["prefix"], board=spec)
    emu = Tm4c1294(art.target_elf)
    assert emu.boot()["loop_started"]
    assert all(emu.pin(p) == (True, False) for p in spec.enable_pins)  # io_init: coasting
    tau, pins = actuator_torque(emu, spec)
    assert not pins["enabled"].any() and np.all(tau == 0)
    duty_addr, dir_addr = emu.initial_sp - 4096, emu.initial_sp - 4096 + 64
    emu.mem_write(duty_addr, np.asarray([0.5, 0.5], "<f4").tobytes())
    emu.mem_write(dir_addr, bytes([1, 0]))
    emu.call(f"{art.prefix}_io_write", duty_addr, dir_addr)
    tau, pins = actuator_torque(emu, spec)
    assert pins["enabled"].all() and not pins["braking"].any() and tau[0] < 0 < tau[1]
    emu.call(f"{art.prefix}_io_safe")
    for j in range(spec.nq):
        assert emu.pin(spec.dir_pins[j]) == emu.pin(spec.inb_pins[j]) == (True, True)
        assert emu.pin(spec.enable_pins[j]) == (True, True)
        assert emu.pwm_duty(spec.pwm_outputs[j], spec.pwm_pins[j]) == 0.0
    tau, pins = actuator_torque(emu, spec)
    assert pins["braking"].all() and np.all(tau == 0)
