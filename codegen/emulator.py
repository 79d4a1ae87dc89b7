"""The linked TM4C1294 image in unicorn, with the peripherals the firmware touches modelled.

:class:`Tm4c1294` loads the ELF as flashed and runs it on unicorn's
Cortex-M4 (``UC_MODE_THUMB | UC_MODE_MCLASS``). Two ways to run it:

* :meth:`Tm4c1294.boot` and :meth:`Tm4c1294.call` (the budget's cycle
  count, the firmware tests): from the reset vector to the SysTick enable,
  then single functions called directly;
* :meth:`Tm4c1294.run_until` (firmware in the loop, ``verify.board.firmware_loop``):
  the whole image on the emulated instruction clock -- SysTick ticks,
  exception entry and return of its handler, WFI, the watchdog and its
  reset -- while the caller sets the analog inputs and reads the actuator
  pins between control periods.

The instruction clock
---------------------
unicorn has no cycle model (TOOLCHAIN-FACTS.md). Every executed
instruction is counted by a code hook written in C (compiled once with the
host's ``cc`` into a cache folder and registered through unicorn's C API:
a Python hook per instruction would cost ~1 us each). Per instruction it
adds ``CPI`` cycles and per taken branch (a fetch discontinuity)
``BRANCH`` cycles: the cost model of :func:`codegen.budget.cycles`, its
conservative end by default (``N * CPI_HIGH + B * (BRANCH_HIGH + flash
wait states)``), so a step measured here costs what the budget estimates
for it; exception entry and return add ``EXCEPTION_ENTRY_CYCLES`` and
``EXCEPTION_RETURN_CYCLES`` (their sum is ``budget.EXCEPTION_CYCLES_HIGH``)
and a sequencer conversion ``ADC_SAMPLE_S`` per step at the core clock
(the core polls while the ADC converts). WFI jumps the clock to the next
event. The hook stops the emulation at the next event's cycle (the tick,
a watchdog time-out, the caller's end), so there is no Python code per
instruction.

Exceptions
----------
unicorn 2.1.4 has no NVIC: with an interrupt hook installed, an
exception-return branch (``bx`` to an ``EXC_RETURN`` value 0xFFFFFFxx)
raises interrupt number 8 (QEMU's ``EXCP_EXCEPTION_EXIT``) and nothing else
happens (checked by ``tests/test_emulator.py``). Entry and return are
therefore emulated here as ARMv7-M does them (ARMv7-M ARM B1.5.6-B1.5.8):
the basic frame (R0-R3, R12, LR, return address, xPSR) or, when
CONTROL.FPCA is set, the extended frame (+ S0-S15, FPSCR, reserved) pushed
on the main stack with the 8-byte alignment pad (xPSR bit 9), LR =
EXC_RETURN, IPSR = the exception number, PC = its vector; the return pops
the frame. SysTick pends while its handler runs (ICSR.PENDSTSET, which the
loop's overrun check reads) and tail-chains at the return; the watchdog's
first time-out is an NMI (preempts). Any other CPU exception (undefined
instruction, bus fault) stops the run with an :class:`EmulatorError`.

Peripherals (every register the templates write or read; any other
access -- an unmodelled register of a modelled block, or an address with
no block -- raises :class:`EmulatorError` naming the address):

* System Control: MOSCCTL/RIS (the main oscillator powers up some polls
  after NOXTAL and PWRDN are cleared), PLLFREQ0/1 and PLLSTAT (lock some
  polls after PLLPWR, or after NEWFREQ on a running PLL, if its source
  runs), RSCLKCFG (MEMTIMU applies MEMTIM0, NEWFREQ the PLL values; both
  read as 0), MEMTIM0 (held until MEMTIMU), RCGCx -> PRx ready. Every change
  of the system clock is checked against the memory timing in force:
  :attr:`Tm4c1294.violations`.
* SysTick (CSR, RVR, CVR, CALIB): counts core cycles down from RVR; CVR
  reads the count of the instruction clock; CSR.COUNTFLAG clears on read.
* SCB: ICSR (PENDSTSET/PENDSTCLR, VECTACTIVE), VTOR, CPACR and the other
  configuration registers as storage.
* ADC0 sequencer 0: PSSI.SS0 converts the steps of SSMUX0/SSEMUX0 up to the
  END step of SSCTL0 into the 8-entry FIFO (OSTAT.OV0 on overflow), the
  channel's count from :attr:`Tm4c1294.analog_inputs` (AIN channel ->
  counts, set by the harness per sample) or, for the budget's step-order
  samples, :attr:`Tm4c1294.adc_counts`; RIS.INR0 when a step has IE.
* PWM0: generators (CTL, LOAD, CMPA/B, GENA/B), ENABLE, CC, as storage;
  :meth:`Tm4c1294.pwm_duty` decodes an output's duty.
* GPIO ports A-Q (AHB): DATA masked by address bits 9:2, DIR, AFSEL, DEN,
  AMSEL, PCTL, LOCK/CR (commit only when unlocked); :meth:`Tm4c1294.pin`
  says whether a pin is driven and at which level.
* UART0 (the debugger's virtual COM port): IBRD/FBRD/LCRH/CTL/CC as
  storage, DR into a 16-byte transmit FIFO drained at the programmed baud
  rate on the instruction clock, FR (TXFF, TXFE, BUSY); the bytes reach
  :attr:`Tm4c1294.uart0` ``sent`` only when PA1 is routed to U0TX.
* WDT0: LOAD, VALUE (counts the instruction clock), CTL, ICR (reload), RIS,
  MIS, TEST, LOCK (writes ignored while locked). The first time-out sets
  RIS and raises the NMI (CTL.INTTYPE); the second with RIS still set and
  RESEN resets the device: :attr:`Tm4c1294.watchdog_resets` is counted and
  the image boots again from the reset vector (SRAM kept, every peripheral
  at its reset value), on the same clock.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import struct
import subprocess
import tempfile

import numpy as np

from . import render
from .cycles import BRANCH_HIGH, CPI_HIGH
from .errors import BudgetError, CodegenError

__all__ = ["EmulatorError", "Tm4c1294", "clock_library", "EXCEPTION_ENTRY_CYCLES", "EXCEPTION_RETURN_CYCLES",
           "FLASH", "SRAM"]

FLASH = (0x00000000, 1024 * 1024)
SRAM = (0x20000000, 256 * 1024)
_WDT0 = 0x40000000
_UART0 = 0x4000C000
_PWM0 = 0x40028000
_ADC0 = 0x40038000
_GPIO_AHB = 0x40058000
_GPIO_PORTS = "ABCDEFGHJKLMNPQ"  # AHB apertures 0x4005.8000 + 0x1000 per port (no I, no O)
_SYSCTL = 0x400FE000
_SCS = 0xE000E000
_RETURN = FLASH[0] + FLASH[1] - 16
_PIOSC_HZ = 16_000_000
#: Polls of RIS/PLLSTAT before the modelled oscillator / PLL is ready
#: (ours: small, the firmware's bounds are far larger).
_MODEL_MOSC_POLLS = 40
_MODEL_PLL_POLLS = 60
#: Exception entry: 12 cycles of stacking plus the lazy stacking of the 18
#: FP words; return: 10 cycles plus their restore (Cortex-M4 TRM, "Exception
#: handling"; ARM AN298); the sum is codegen.budget.EXCEPTION_CYCLES_HIGH.
EXCEPTION_ENTRY_CYCLES = 12 + 18
EXCEPTION_RETURN_CYCLES = 10 + 18
_EXC_NMI, _EXC_SYSTICK = 2, 15
_ICSR_PENDSTSET = 1 << 26
_ICSR_PENDSTCLR = 1 << 25
_WFI = 0xBF30
#: QEMU's EXCP_EXCEPTION_EXIT, the interrupt number unicorn reports for a branch to EXC_RETURN
_EXCP_EXCEPTION_EXIT = 8


class EmulatorError(CodegenError):
    """The image did something the emulator does not model, or faulted (names the address)."""


# ------------------------------------------------------------------ the instruction clock (C hook)

_CLOCK_C = r"""
#include <stdint.h>
/* The instruction clock of codegen.emulator: a unicorn UC_HOOK_CODE callback (called before each
 * instruction executes). Mirrored by codegen.emulator._Clock (ctypes). */
typedef struct {
    uint64_t instructions;   /* executed (counted) instructions */
    uint64_t branches;       /* taken branches: fetch discontinuities */
    uint64_t limit;          /* stop after this many instructions (0: none) */
    uint64_t prev_end;       /* address after the previous instruction (0: none yet) */
    uint64_t last_address;   /* the latest instruction counted */
    uint64_t guard;          /* not stopped at: the instruction a deadline stop left unexecuted (0: none) */
    double cycles;           /* the clock, core cycles */
    double cpi;              /* cycles per instruction */
    double branch_cycles;    /* extra cycles per taken branch */
    double deadline;         /* stop when cycles reach it (< 0: none) */
    double last_cost;        /* cycles the latest instruction added */
    uint32_t last_branch;    /* the latest instruction was a branch target */
    uint32_t stop_reason;    /* 0 none, 1 instruction limit, 2 deadline */
    int (*emu_stop)(void *uc);
} emu_clock_t;

void emu_clock_hook(void *uc, uint64_t address, uint32_t size, void *user)
{
    emu_clock_t *c = (emu_clock_t *)user;
    double cost = c->cpi;
    c->instructions += 1u;
    c->last_branch = 0u;
    if (c->prev_end != 0u && address != c->prev_end) {
        c->branches += 1u;
        cost += c->branch_cycles;
        c->last_branch = 1u;
    }
    c->cycles += cost;
    c->last_cost = cost;
    c->last_address = address;
    c->prev_end = address + size;
    if (c->stop_reason == 0u) {
        if (c->limit != 0u && c->instructions > c->limit) {
            c->stop_reason = 1u;
            c->emu_stop(uc);
        } else if (c->deadline >= 0.0 && c->cycles >= c->deadline && address != c->guard) {
            c->stop_reason = 2u;
            c->emu_stop(uc);
        }
    }
    c->guard = 0u;
}
"""


class _Clock(ctypes.Structure):
    _fields_ = [("instructions", ctypes.c_uint64), ("branches", ctypes.c_uint64), ("limit", ctypes.c_uint64),
                ("prev_end", ctypes.c_uint64), ("last_address", ctypes.c_uint64), ("guard", ctypes.c_uint64),
                ("cycles", ctypes.c_double),
                ("cpi", ctypes.c_double), ("branch_cycles", ctypes.c_double), ("deadline", ctypes.c_double),
                ("last_cost", ctypes.c_double), ("last_branch", ctypes.c_uint32), ("stop_reason", ctypes.c_uint32),
                ("emu_stop", ctypes.c_void_p)]


_CLOCK_LIB = None


def clock_library():
    """The compiled instruction-clock hook (``ctypes.CDLL``), built once per source digest.

    Built with the host C compiler (``$CC`` or ``cc``) into
    ``$CODEGEN_EMULATOR_CACHE`` (default: ``<tmp>/codegen-emulator``); the
    file name carries the source's digest, and the library is written to a
    temporary name and renamed, so concurrent builds do not collide.
    """
    global _CLOCK_LIB
    if _CLOCK_LIB is not None:
        return _CLOCK_LIB
    digest = hashlib.sha256(_CLOCK_C.encode()).hexdigest()[:16]
    cache = os.environ.get("CODEGEN_EMULATOR_CACHE") or os.path.join(tempfile.gettempdir(), "codegen-emulator")
    os.makedirs(cache, exist_ok=True)
    lib = os.path.join(cache, f"emu_clock_{digest}.so")
    if not os.path.exists(lib):
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            src = os.path.join(tmp, "emu_clock.c")
            with open(src, "w", encoding="ascii") as fh:
                fh.write(_CLOCK_C)
            out = os.path.join(tmp, "emu_clock.so")
            cc = os.environ.get("CC", "cc")
            res = subprocess.run([cc, "-O2", "-fPIC", "-shared", "-o", out, src], capture_output=True, text=True)
            if res.returncode != 0:
                raise EmulatorError(f"could not build the emulator's instruction clock with {cc}: {res.stderr}")
            os.replace(out, lib)
    _CLOCK_LIB = ctypes.CDLL(lib)
    return _CLOCK_LIB


def _budget_cost_model():
    """(cycles per instruction, extra cycles per taken branch): budget.cycles' conservative end."""
    ws = render.clock_plan()["flash_wait_states"]
    return float(CPI_HIGH), float(BRANCH_HIGH + ws)


# ------------------------------------------------------------------ peripheral models


def _unmodelled(block, base, off, what):
    raise EmulatorError(f"{what} of {base + off:#010x} ({block} + {off:#05x}): register not modelled")


class _Wdt0:
    """WDT0 on the instruction clock (see the module docstring)."""

    LOAD, VALUE, CTL, ICR, RIS, MIS, TEST, LOCK = 0x000, 0x004, 0x008, 0x00C, 0x010, 0x014, 0x418, 0xC00
    UNLOCK_KEY = 0x1ACCE551

    def __init__(self, emu):
        self.emu = emu
        self.reset()

    def reset(self):
        self.load = 0xFFFFFFFF
        self.ctl = 0
        self.ris = 0
        self.test = 0
        self.locked = False
        self.loaded_at = None  # clock cycle of the latest (re)load; None: not counting
        self.kicks = 0
        self.ignore_kicks = False  # test fixture: the kicks are lost on the way

    @property
    def running(self):
        return bool(self.ctl & 1) and self.loaded_at is not None

    def next_timeout(self):
        return None if not self.running else self.loaded_at + self.load + 1

    def value(self):
        if not self.running:
            return self.load
        return int(max(self.load - (self.emu.cycles - self.loaded_at), 0))

    def read(self, off):
        if off == self.LOAD:
            return self.load
        if off == self.VALUE:
            return self.value()
        if off == self.CTL:
            return self.ctl
        if off in (self.RIS, self.MIS):
            return self.ris
        if off == self.TEST:
            return self.test
        if off == self.LOCK:
            return 1 if self.locked else 0
        if off == self.ICR:
            _unmodelled("WDT0", _WDT0, off, "read (write-only WDTICR)")
        _unmodelled("WDT0", _WDT0, off, "read")

    def write(self, off, value):
        if off == self.LOCK:
            self.locked = value != self.UNLOCK_KEY
            return
        if off not in (self.LOAD, self.CTL, self.ICR, self.TEST):
            _unmodelled("WDT0", _WDT0, off, "write")
        if self.locked:
            self.emu.events.append(f"WDT0 + {off:#05x} written while locked: ignored")
            return
        if off == self.LOAD:
            self.load = value
            self.loaded_at = self.emu.cycles  # a LOAD write reloads the counter (datasheet)
        elif off == self.CTL:
            # INTEN (bit 0) can only be set (cleared by reset); RESEN, INTTYPE as written
            self.ctl = (value & 0x6) | (self.ctl & 1) | (value & 1)
            if self.ctl & 1 and self.loaded_at is None:
                self.loaded_at = self.emu.cycles
        elif off == self.ICR:
            if self.ignore_kicks:
                return
            self.kicks += 1
            self.ris = 0
            self.loaded_at = self.emu.cycles
        elif off == self.TEST:
            self.test = value & 0x100

    def timeout(self):
        """The counter reached 0: first time-out -> RIS (+ NMI); second with RIS set and RESEN -> reset."""
        if self.ris and self.ctl & 0x2:
            return "reset"
        self.ris = 1
        self.loaded_at = self.emu.cycles
        return "nmi" if self.ctl & 0x4 else "interrupt"


class _Pwm0:
    """PWM0 registers as storage (decoded by :meth:`Tm4c1294.pwm_duty`)."""

    _TOP = {0x000: "CTL", 0x004: "SYNC", 0x008: "ENABLE", 0x00C: "INVERT", 0x010: "FAULT", 0x014: "INTEN",
            0x018: "RIS", 0x01C: "ISC", 0x020: "STATUS", 0x024: "FAULTVAL", 0x028: "ENUPD", 0xFC0: "PP",
            0xFC8: "CC"}
    _GEN = {0x00: "CTL", 0x04: "INTEN", 0x08: "RIS", 0x0C: "ISC", 0x10: "LOAD", 0x14: "COUNT", 0x18: "CMPA",
            0x1C: "CMPB", 0x20: "GENA", 0x24: "GENB", 0x28: "DBCTL", 0x2C: "DBRISE", 0x30: "DBFALL",
            0x34: "FLTSRC0", 0x38: "FLTSRC1", 0x3C: "MINFLTPER"}

    def __init__(self):
        self.reset()

    def reset(self):
        self.regs = {}

    def _known(self, off):
        if off in self._TOP:
            return True
        return 0x040 <= off < 0x140 and (off - 0x040) % 0x40 in self._GEN

    def read(self, off):
        if not self._known(off):
            _unmodelled("PWM0", _PWM0, off, "read")
        return self.regs.get(off, 0)

    def write(self, off, value):
        if not self._known(off):
            _unmodelled("PWM0", _PWM0, off, "write")
        self.regs[off] = value


class _Uart0:
    """UART0's transmitter on the instruction clock (see the module docstring).

    Every byte written to DR starts when the shift register is free (at once
    when it is idle) and takes 10 bit times (8N1) of 16 x (IBRD + FBRD / 64)
    system clocks; the FIFO holds the written bytes that have not started, 16
    at most (FR.TXFF). A byte written while the FIFO is full is lost
    (:attr:`lost`); one written while PA1 is not routed to U0TX reaches no
    pin (:attr:`unrouted`). :attr:`sent` is ``[(byte, cycle its stop bit
    ends)]``: what the debugger's virtual COM port receives.
    """

    DR, RSR, FR, IBRD, FBRD, LCRH, CTL, IFLS, IM, RIS, MIS, ICR, CC = (0x000, 0x004, 0x018, 0x024, 0x028, 0x02C,
                                                                    0x030, 0x034, 0x038, 0x03C, 0x040, 0x044,
                                                                    0xFC8)
    DEPTH = 16

    def __init__(self, emu):
        self.emu = emu
        self.sent = []
        self.lost = 0
        self.unrouted = 0
        self.reset()

    def reset(self):
        self.regs = {self.CTL: 0x300, self.IFLS: 0x12}
        self.starts = []  # start cycles of the bytes not yet started or in the shift register
        self.busy_until = 0.0

    def byte_cycles(self):
        ibrd, fbrd = self.regs.get(self.IBRD, 0), self.regs.get(self.FBRD, 0)
        if ibrd == 0:
            raise EmulatorError("UART0 written with IBRD = 0 (no baud rate)")
        return 10 * 16 * (ibrd + fbrd / 64.0)  # UARTCC = 0: the baud clock is the system clock, the core's

    @property
    def baud(self):
        ibrd, fbrd = self.regs.get(self.IBRD, 0), self.regs.get(self.FBRD, 0)
        return None if ibrd == 0 else (self.emu.sysclk_hz or _PIOSC_HZ) / (16 * (ibrd + fbrd / 64.0))

    def _waiting(self):
        now = self.emu.cycles
        self.starts = [t for t in self.starts if t > now]
        return len(self.starts)

    def read(self, off):
        if off == self.FR:
            now = self.emu.cycles
            n = self._waiting()
            return (0x20 if n >= self.DEPTH else 0) | (0x80 if n == 0 else 0) | (0x08 if self.busy_until > now else 0) \
                | 0x10  # RXFE: nothing is received
        if off == self.DR:
            return 0
        if off in self.regs or off in (self.RSR, self.IBRD, self.FBRD, self.LCRH, self.IM, self.RIS, self.MIS,
                                       self.CC):
            return self.regs.get(off, 0)
        _unmodelled("UART0", _UART0, off, "read")

    def write(self, off, value):
        if off == self.DR:
            ctl, lcrh = self.regs.get(self.CTL, 0), self.regs.get(self.LCRH, 0)
            if not (ctl & 0x1 and ctl & 0x100):
                raise EmulatorError(f"UART0 DR written with CTL {ctl:#x}: UARTEN and TXE not both set")
            if lcrh & 0x60 != 0x60 or lcrh & 0x0E:
                raise EmulatorError(f"UART0 LCRH {lcrh:#x}: only 8 data bits, no parity, 1 stop bit are modelled")
            if self._waiting() >= (self.DEPTH if lcrh & 0x10 else 1):
                self.lost += 1
                return
            if not self.emu._pin_routed("PA1", 1):
                self.unrouted += 1
                return
            now = self.emu.cycles
            start = max(self.busy_until, now)
            self.busy_until = start + self.byte_cycles()
            self.starts.append(start)
            self.sent.append((value & 0xFF, self.busy_until))
            return
        if off in (self.RSR, self.ICR):
            return
        if off in (self.IBRD, self.FBRD, self.LCRH, self.CTL, self.IFLS, self.IM, self.CC):
            self.regs[off] = value
            return
        _unmodelled("UART0", _UART0, off, "write")

    def received(self, until=None):
        """The bytes whose stop bit has ended by cycle ``until`` (default: now)."""
        t = self.emu.cycles if until is None else until
        return bytes(b for b, end in self.sent if end <= t)


class _Gpio:
    """One GPIO port (AHB aperture)."""

    _REGS = {0x400: "DIR", 0x404: "IS", 0x408: "IBE", 0x40C: "IEV", 0x410: "IM", 0x414: "RIS", 0x418: "MIS",
             0x41C: "ICR", 0x420: "AFSEL", 0x500: "DR2R", 0x504: "DR4R", 0x508: "DR8R", 0x50C: "ODR",
             0x510: "PUR", 0x514: "PDR", 0x518: "SLR", 0x51C: "DEN", 0x520: "LOCK", 0x524: "CR", 0x528: "AMSEL",
             0x52C: "PCTL", 0x530: "ADCCTL", 0x534: "DMACTL"}
    LOCK_KEY = 0x4C4F434B

    def __init__(self, letter):
        self.letter = letter
        self.base = _GPIO_AHB + 0x1000 * _GPIO_PORTS.index(letter)
        self.reset()

    def reset(self):
        self.data = 0
        self.regs = {}
        self.locked = True
        # GPIOCR resets to 0xFF except the NMI pin PD7 (committed only after an unlock)
        self.regs[0x524] = 0x7F if self.letter == "D" else 0xFF

    def read(self, off):
        if off < 0x400:  # DATA, masked by address bits 9:2
            return self.data & (off >> 2)
        if off == 0x520:
            return 1 if self.locked else 0
        if off not in self._REGS:
            _unmodelled(f"GPIO port {self.letter}", self.base, off, "read")
        return self.regs.get(off, 0)

    def write(self, off, value):
        if off < 0x400:
            mask = (off >> 2) & 0xFF
            self.data = (self.data & ~mask) | (value & mask)
            return
        if off == 0x520:
            self.locked = value != self.LOCK_KEY
            return
        if off not in self._REGS:
            _unmodelled(f"GPIO port {self.letter}", self.base, off, "write")
        if off == 0x524 and self.locked:
            return  # GPIOCR is writable only while unlocked
        self.regs[off] = value & (0xFFFFFFFF if off == 0x52C else 0xFF)

    def bit(self, off, b):
        return bool(self.regs.get(off, 0) >> b & 1)


class Tm4c1294:
    """The linked image in unicorn with the TM4C1294 peripherals it touches (module docstring).

    Parameters
    ----------
    elf : str
        Path of the linked image.
    max_instructions : int
        Bound of one :meth:`boot` or :meth:`call`.
    cycles_per_instruction, cycles_per_branch : float, optional
        The instruction clock's cost model; default the conservative end of
        :func:`codegen.budget.cycles` (CPI_HIGH, BRANCH_HIGH + the flash wait states).

    Attributes
    ----------
    analog_inputs : dict
        AIN channel -> the count its conversion gives (set by the harness per sample).
    adc_counts : list
        Counts per sequencer step (the budget's samples); used instead of
        ``analog_inputs`` when not empty.
    adc_stuck : bool
        A conversion never completes (fault tests).
    watchdog_resets : int
        Resets by the watchdog's second time-out.
    systick_log : list of (int, float, float)
        Per SysTick handler run: the tick number, the cycle the tick came at
        and the cycle the handler returned (its exception return included).
    missed_ticks : int
        Ticks that came while a SysTick was still pending (lost).
    """

    def __init__(self, elf, *, max_instructions=5_000_000, cycles_per_instruction=None, cycles_per_branch=None):
        import unicorn as uc
        import unicorn.arm_const as arm
        from elftools.elf.elffile import ELFFile

        self._uc, self._arm = uc, arm
        self.max_instructions = int(max_instructions)
        mu = uc.Uc(uc.UC_ARCH_ARM, uc.UC_MODE_THUMB | uc.UC_MODE_MCLASS)
        mu.ctl_set_cpu_model(arm.UC_CPU_ARM_CORTEX_M4)
        mu.mem_map(FLASH[0], FLASH[1], uc.UC_PROT_READ | uc.UC_PROT_EXEC)
        mu.mem_map(SRAM[0], SRAM[1], uc.UC_PROT_ALL)
        self._wdt = _Wdt0(self)
        self._uart0 = _Uart0(self)
        self._pwm = _Pwm0()
        self._gpio = {c: _Gpio(c) for c in _GPIO_PORTS}
        self._mmio(mu, _WDT0, "WDT0", self._wdt.read, self._wdt.write)
        self._mmio(mu, _UART0, "UART0", self._uart0.read, self._uart0.write)
        self._mmio(mu, _PWM0, "PWM0", self._pwm.read, self._pwm.write)
        self._mmio(mu, _ADC0, "ADC0", self._adc_read, self._adc_write)
        for g in self._gpio.values():
            self._mmio(mu, g.base, f"GPIO port {g.letter}", g.read, g.write)
        self._mmio(mu, _SYSCTL, "System Control", self._sysctl_read, self._sysctl_write)
        self._mmio(mu, _SCS, "System Control Space", self._scs_read, self._scs_write)
        self.symbols = {}
        with open(elf, "rb") as fh:
            ef = ELFFile(fh)
            # as flashed: every loadable segment at its load address (.data's initial values in flash,
            # which the reset handler copies to SRAM), and at its run address for direct calls
            for seg in ef.iter_segments():
                if seg["p_type"] == "PT_LOAD" and seg["p_filesz"]:
                    mu.mem_write(seg["p_paddr"], seg.data())
                    if seg["p_vaddr"] != seg["p_paddr"]:
                        mu.mem_write(seg["p_vaddr"], seg.data())
            for sec in ef.iter_sections():
                if sec.name == ".isr_vector":
                    words = np.frombuffer(sec.data(), dtype="<u4")
                    self.initial_sp, self.reset = int(words[0]), int(words[1])
            for sym in ef.get_section_by_name(".symtab").iter_symbols():
                if sym["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT"):
                    self.symbols[sym.name] = (sym["st_value"], sym["st_size"])
        mu.mem_write(_RETURN, b"\x00\xbe" * 8)  # bkpt: never reached
        self._mu = mu

        # the instruction clock: a C code hook on every instruction, no Python per instruction
        lib = clock_library()
        if cycles_per_instruction is None or cycles_per_branch is None:
            cpi, bc = _budget_cost_model()
            cycles_per_instruction = cpi if cycles_per_instruction is None else cycles_per_instruction
            cycles_per_branch = bc if cycles_per_branch is None else cycles_per_branch
        from unicorn.unicorn_py3.unicorn import uclib

        self._clock = _Clock(cpi=float(cycles_per_instruction), branch_cycles=float(cycles_per_branch),
                             deadline=-1.0, emu_stop=ctypes.cast(uclib.uc_emu_stop, ctypes.c_void_p).value)
        handle = ctypes.c_size_t()
        status = uclib.uc_hook_add(mu._uch, ctypes.byref(handle), uc.UC_HOOK_CODE,
                                   ctypes.cast(lib.emu_clock_hook, ctypes.c_void_p),
                                   ctypes.cast(ctypes.pointer(self._clock), ctypes.c_void_p),
                                   ctypes.c_uint64(1), ctypes.c_uint64(0))
        if status != 0:
            raise EmulatorError(f"could not install the instruction clock hook: {uc.UcError(status)}")
        mu.hook_add(uc.UC_HOOK_MEM_UNMAPPED, self._on_unmapped)
        mu.hook_add(uc.UC_HOOK_INTR, self._on_interrupt)
        self._unmapped = None
        self._interrupt = None
        self._error = None
        self.watchdog_resets = 0
        self.systick_log = []
        self.missed_ticks = 0
        self.analog_inputs = {}
        self.adc_counts = []
        self.adc_stuck = False  # True: a conversion never completes
        self.stop_at_loop_start = True
        self.deadline_stops = 0  # runs stopped by the clock mid-code (not in WFI)
        self.deadline_stops_before = 0  # of which before the instruction that reached the deadline
        self._reset_models()

    # -- set-up

    def _mmio(self, mu, base, block, read, write):
        # an error is kept and the run stopped (returning a value: unicorn's read callback cannot
        # raise); the run's caller raises it
        def on_read(mu_, off, size, user):
            try:
                if size != 4:
                    raise EmulatorError(f"{size}-byte read of {base + off:#010x} ({block} + {off:#05x}): the "
                                        "registers are read as 32-bit words")
                return read(off)
            except EmulatorError as exc:
                self._error = self._error or exc
                mu_.emu_stop()
                return 0

        def on_write(mu_, off, size, value, user):
            try:
                if size != 4:
                    raise EmulatorError(f"{size}-byte write of {base + off:#010x} ({block} + {off:#05x}): the "
                                        "registers are written as 32-bit words")
                write(off, value & 0xFFFFFFFF)
            except EmulatorError as exc:
                self._error = self._error or exc
                mu_.emu_stop()

        mu.mmio_map(base, 0x1000, on_read, None, on_write, None)
        self._blocks = getattr(self, "_blocks", []) + [(base, block, read)]

    def _reset_models(self):
        """Every peripheral at its reset value (power-on or a watchdog reset)."""
        self.sysctl = {0x07C: 0x0000000C,  # MOSCCTL: NOXTAL | PWRDN after reset
                       0x0C0: 0x00200030}  # MEMTIM0 reset value (SLAU723A)
        self._mosc_polls = None
        self._pll_polls = None
        self._pll_applied = None
        self.mosc_running = False
        self.pll_locked = False
        self.memtim_effective = self.sysctl[0x0C0]
        self.sysclk_hz = _PIOSC_HZ
        self.violations = []
        self.events = []
        self.scs = {}
        self.systick_started = False
        self._systick_enabled_at = None
        self._next_tick = None
        self.ticks = 0
        self._fifo = []
        self.adc_ris = 0
        self.adc_ostat = 0
        self.adc_regs = {}
        self._wdt.reset()
        self._uart0.reset()
        self._pwm.reset()
        for g in self._gpio.values():
            g.reset()
        self._active = []  # exceptions being handled: [(number, exc_return, tick time or None)]
        self._nmi_pending = False
        self.sleeping = False

    # -- the instruction clock

    @property
    def instructions(self):
        return int(self._clock.instructions)

    @instructions.setter
    def instructions(self, n):
        self._clock.instructions = int(n)

    @property
    def branches(self):
        return int(self._clock.branches)

    @branches.setter
    def branches(self, n):
        self._clock.branches = int(n)

    @property
    def cycles(self):
        """The instruction clock (core cycles since power-on)."""
        return float(self._clock.cycles)

    def _restart_counts(self, limit):
        c = self._clock
        c.instructions, c.branches, c.prev_end, c.stop_reason = 0, 0, 0, 0
        c.limit = int(limit)

    # -- System Control
    def _sysctl_read(self, off):
        if off == 0x050:  # RIS
            if self._mosc_polls is not None and not self.mosc_running:
                self._mosc_polls -= 1
                if self._mosc_polls <= 0:
                    self.mosc_running = True
                    self.events.append("MOSC running")
            self._advance_pll()
            return (0x100 if self.mosc_running else 0) | (0x40 if self.pll_locked else 0)
        if off == 0x168:  # PLLSTAT
            self._advance_pll()
            return 1 if self.pll_locked else 0
        if 0xA00 <= off < 0xB00:  # PRx mirrors RCGCx
            return self.sysctl.get(off - 0x400, 0)
        if off in (0x07C, 0x0B0, 0x0C0, 0x160, 0x164) or 0x600 <= off < 0x700:
            return self.sysctl.get(off, 0)
        _unmodelled("System Control", _SYSCTL, off, "read")

    def _advance_pll(self):
        if self._pll_polls is not None and not self.pll_locked:
            self._pll_polls -= 1
            if self._pll_polls <= 0:
                src = (self.sysctl.get(0x0B0, 0) >> 24) & 0xF
                if src == 0x3 and not self.mosc_running:
                    return  # its reference is not running: no lock
                self.pll_locked = True
                self.events.append("PLL locked")

    def _start_lock(self):
        f0, f1 = self.sysctl.get(0x160, 0), self.sysctl.get(0x164, 0)
        self._pll_applied = (f0, f1, (self.sysctl.get(0x0B0, 0) >> 24) & 0xF)
        self.pll_locked = False
        self._pll_polls = _MODEL_PLL_POLLS

    def _sysctl_write(self, off, value):
        if off == 0x07C:  # MOSCCTL
            self.sysctl[off] = value
            if not value & 0xC and self._mosc_polls is None:
                self._mosc_polls = _MODEL_MOSC_POLLS
            return
        if off == 0x160:  # PLLFREQ0
            was_on = self.sysctl.get(0x160, 0) & (1 << 23)
            self.sysctl[off] = value
            if value & (1 << 23) and not was_on:
                self._start_lock()  # power-up takes the values written so far
            elif not value & (1 << 23):
                self.pll_locked, self._pll_polls = False, None
            return
        if off == 0x0B0:  # RSCLKCFG
            self.sysctl[off] = value & ~((1 << 31) | (1 << 30))
            if value & (1 << 30) and self.sysctl.get(0x160, 0) & (1 << 23):
                self._start_lock()
            if value & (1 << 31):
                self.memtim_effective = self.sysctl.get(0x0C0, 0)
            self._clock_changed(value)
            return
        if off in (0x0C0, 0x164) or 0x600 <= off < 0x700:
            self.sysctl[off] = value
            return
        _unmodelled("System Control", _SYSCTL, off, "write")

    def _clock_changed(self, value):
        cfg = value
        if cfg & (1 << 28):  # USEPLL
            if not self.pll_locked:
                self.violations.append("switched to the PLL before it locked")
                self.sysclk_hz = None
                return
            f0, f1, src = self._pll_applied
            ref = {0x0: _PIOSC_HZ, 0x3: render.XTAL_HZ}.get(src)
            mint, mfrac = f0 & 0x3FF, (f0 >> 10) & 0x3FF
            q, n = (f1 >> 8) & 0x1F, f1 & 0x1F
            vco = ref * (mint + mfrac / 1024.0) / ((q + 1) * (n + 1))
            self.sysclk_hz = vco / ((cfg & 0x3FF) + 1)
        else:
            osc = (cfg >> 20) & 0xF
            hz = {0x0: _PIOSC_HZ, 0x3: render.XTAL_HZ if self.mosc_running else None}.get(osc)
            self.sysclk_hz = None if hz is None else hz / (((cfg >> 10) & 0x3FF) + 1)
        self.events.append(f"sysclk {self.sysclk_hz}")
        if self.sysclk_hz is None:
            self.violations.append(f"system clock source not running (RSCLKCFG {cfg:#010x})")
            return
        need = next(ws for f_max, _, _, ws in render._MEMTIM0_ROWS if self.sysclk_hz <= f_max) \
            if self.sysclk_hz <= render._MEMTIM0_ROWS[-1][0] else None
        have = self.memtim_effective & 0xF
        if need is None or have < need or ((self.memtim_effective >> 16) & 0xF) < need:
            self.violations.append(
                f"{self.sysclk_hz / 1e6:g} MHz with memory timing {self.memtim_effective:#010x} "
                f"in force (needs {need} wait states)")

    # -- ADC0 sequencer 0
    _ADC_STORAGE = (0x000, 0x008, 0x014, 0x020, 0x030, 0x034, 0x038, 0x040, 0x044, 0x058, 0xFC4, 0xFC8)

    def _adc_read(self, off, consume=True):
        if off == 0x004:  # RIS
            return self.adc_ris
        if off == 0x010:  # OSTAT
            return self.adc_ostat
        if off == 0x048:  # SSFIFO0
            if not self._fifo:
                return 0
            return self._fifo.pop(0) if consume else self._fifo[0]
        if off == 0x04C:  # SSFSTAT0: EMPTY (bit 8), FULL (bit 12), HPTR/TPTR
            n = len(self._fifo)
            return (0x100 if n == 0 else 0) | (0x1000 if n >= 8 else 0) | (n & 0x7) << 4
        if off in self._ADC_STORAGE:
            return self.adc_regs.get(off, 0)
        _unmodelled("ADC0", _ADC0, off, "read")

    def _adc_write(self, off, value):
        if off == 0x028:  # PSSI
            if value & 1 and self.adc_regs.get(0x000, 0) & 1 and not self.adc_stuck:  # SS0, ACTSS.ASEN0
                self._convert_ss0()
            return
        if off == 0x00C:  # ISC: write 1 to clear
            self.adc_ris &= ~value
            return
        if off == 0x010:
            self.adc_ostat &= ~value
            return
        if off in self._ADC_STORAGE:
            self.adc_regs[off] = value
            return
        _unmodelled("ADC0", _ADC0, off, "write")

    def _convert_ss0(self):
        """One sequence of sample sequencer 0: steps up to END, each into the FIFO; the conversion time on the clock."""
        mux, emux, ctl = (self.adc_regs.get(o, 0) for o in (0x040, 0x058, 0x044))
        steps = 0
        for i in range(8):
            nib = (ctl >> (4 * i)) & 0xF
            if self.adc_counts:
                counts = int(self.adc_counts[i]) if i < len(self.adc_counts) else 0
            else:
                ch = ((mux >> (4 * i)) & 0xF) | (((emux >> (4 * i)) & 1) << 4)
                if ch not in self.analog_inputs:
                    raise EmulatorError(f"ADC0 sequencer 0 step {i} converts AIN{ch}, which has no input "
                                        f"(inputs: {sorted(self.analog_inputs)})")
                counts = int(self.analog_inputs[ch])
            if len(self._fifo) < 8:
                self._fifo.append(counts & 0xFFF)
            else:
                self.adc_ostat |= 1
            steps += 1
            if nib & 0x4:  # IE
                self.adc_ris |= 1
            if nib & 0x2:  # END
                break
        else:
            raise EmulatorError("ADC0 sequencer 0: no step has END set (SSCTL0 "
                                f"{ctl:#010x}); the sequence never ends")
        self._clock.cycles += steps * render.ADC_SAMPLE_S * (self.sysclk_hz or _PIOSC_HZ)

    # -- System Control Space (SysTick, SCB)
    _SCS_STORAGE = set([0x008, 0xD08, 0xD0C, 0xD10, 0xD14, 0xD18, 0xD1C, 0xD20, 0xD24, 0xD28, 0xD2C, 0xD88,
                        0xF34, 0xF38, 0xF3C] + list(range(0x100, 0x140, 4)) + list(range(0x180, 0x1C0, 4))
                       + list(range(0x400, 0x4F0, 4)))

    def _systick_value(self):
        rvr = self.scs.get(0x014, 0) & 0xFFFFFF
        if self._systick_enabled_at is None or self._next_tick is None:
            return self.scs.get(0x018, 0)
        return int(max(self._next_tick - self.cycles, 0)) % (rvr + 1)

    def _scs_read(self, off):
        if off == 0x010:  # SYST_CSR; COUNTFLAG (bit 16) clears on read
            v = self.scs.get(0x010, 0)
            self.scs[0x010] = v & ~(1 << 16)
            return v
        if off == 0x014:
            return self.scs.get(0x014, 0)
        if off == 0x018:
            return self._systick_value()
        if off == 0x01C:  # CALIB: NOREF, no TENMS
            return 1 << 31
        if off == 0xD04:  # ICSR: PENDSTSET and the active exception
            return (self.scs.get(0xD04, 0) & _ICSR_PENDSTSET) | (self._active[-1][0] if self._active else 0)
        if off == 0xD00:  # CPUID: Cortex-M4 r0p1
            return 0x410FC241
        if off in self._SCS_STORAGE:
            return self.scs.get(off, 0)
        _unmodelled("System Control Space", _SCS, off, "read")

    def _scs_write(self, off, value):
        if off == 0x010:  # SYST_CSR
            was = self.scs.get(0x010, 0) & 1
            self.scs[0x010] = (value & 0x7) | (self.scs.get(0x010, 0) & (1 << 16))
            if value & 1 and not was:  # ENABLE: the counter loads RVR at the next cycle
                self.systick_started = True
                self._systick_enabled_at = self.cycles
                self._next_tick = self.cycles + (self.scs.get(0x014, 0) & 0xFFFFFF) + 1
                if self.stop_at_loop_start:
                    self._mu.emu_stop()
            elif not value & 1:
                self._systick_enabled_at = self._next_tick = None
            return
        if off == 0x014:
            self.scs[0x014] = value & 0xFFFFFF
            return
        if off == 0x018:  # any write clears the counter (and COUNTFLAG); it reloads at the next cycle
            self.scs[0x010] = self.scs.get(0x010, 0) & ~(1 << 16)
            if self._systick_enabled_at is not None:
                self._next_tick = self.cycles + (self.scs.get(0x014, 0) & 0xFFFFFF) + 1
            return
        if off == 0xD04:  # ICSR: PENDSTSET / PENDSTCLR
            if value & _ICSR_PENDSTSET:
                self.scs[0xD04] = self.scs.get(0xD04, 0) | _ICSR_PENDSTSET
            if value & _ICSR_PENDSTCLR:
                self.scs[0xD04] = self.scs.get(0xD04, 0) & ~_ICSR_PENDSTSET
            return
        if off in self._SCS_STORAGE:
            self.scs[off] = value
            return
        _unmodelled("System Control Space", _SCS, off, "write")

    # -- hooks
    def _on_unmapped(self, mu, access, address, size, value, user):
        kinds = {self._uc.UC_MEM_READ_UNMAPPED: "read", self._uc.UC_MEM_WRITE_UNMAPPED: "write",
                 self._uc.UC_MEM_FETCH_UNMAPPED: "instruction fetch"}
        self._unmapped = (kinds.get(access, "access"), address, size, self._pc())
        return False

    def _on_interrupt(self, mu, intno, user):
        self._interrupt = (intno, self._pc())
        mu.emu_stop()

    def _raise_kept(self):
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def _pc(self):
        return self._mu.reg_read(self._arm.UC_ARM_REG_PC)

    def _emu_error(self, exc):
        if self._unmapped is not None:
            kind, addr, size, pc = self._unmapped
            self._unmapped = None
            where = "flash" if addr < FLASH[1] else "SRAM" if SRAM[0] <= addr < SRAM[0] + SRAM[1] else \
                "no memory or modelled peripheral there"
            return EmulatorError(f"{size}-byte {kind} of {addr:#010x} at pc {pc:#010x}: unmapped ({where})")
        return EmulatorError(f"emulation stopped at pc {self._pc():#010x}: {exc}")

    # -- budget and test runs
    def boot(self):
        """Run from the reset vector until the SysTick counter is enabled
        (the loop starts) or the instruction bound is reached.

        Returns
        -------
        dict
            ``loop_started``, ``instructions``, the System Control
            registers ``rsclkcfg``, ``memtim0`` (written), ``memtim_effective``
            (in force), ``pllfreq0``, ``pllfreq1``, ``moscctl``,
            ``sysclk_hz``, ``systick_reload`` and ``violations``.
        """
        arm = self._arm
        self._mu.reg_write(arm.UC_ARM_REG_SP, self.initial_sp)
        self._restart_counts(self.max_instructions)
        self._clock.deadline = -1.0
        try:
            self._mu.emu_start(self.reset | 1, 0xFFFFFFFF, count=0)
            self._raise_kept()
        except self._uc.UcError as exc:
            self.violations.append(f"emulation stopped: {self._emu_error(exc)}")
        except EmulatorError as exc:
            self.violations.append(f"emulation stopped: {exc}")
        self._clock.limit = 0
        return dict(loop_started=self.systick_started, instructions=self.instructions,
                    rsclkcfg=self.sysctl.get(0x0B0, 0), memtim0=self.sysctl.get(0x0C0, 0),
                    memtim_effective=self.memtim_effective,
                    pllfreq0=self.sysctl.get(0x160, 0), pllfreq1=self.sysctl.get(0x164, 0),
                    moscctl=self.sysctl.get(0x07C, 0), sysclk_hz=self.sysclk_hz,
                    systick_reload=self.scs.get(0x014), violations=list(self.violations))

    def call(self, name, *args):
        """Call function ``name`` (AAPCS, up to 4 integer arguments).

        Returns
        -------
        (int, int, int)
            r0, instructions, taken branches of the call.
        """
        arm = self._arm
        mu = self._mu
        addr = self.symbols[name][0] & ~1
        for reg, val in zip((arm.UC_ARM_REG_R0, arm.UC_ARM_REG_R1,
                             arm.UC_ARM_REG_R2, arm.UC_ARM_REG_R3), args):
            mu.reg_write(reg, int(val))
        mu.reg_write(arm.UC_ARM_REG_SP, self.initial_sp - 256)
        mu.reg_write(arm.UC_ARM_REG_LR, _RETURN | 1)
        self._restart_counts(self.max_instructions)
        self._clock.deadline = -1.0
        try:
            mu.emu_start(addr | 1, _RETURN)
            self._raise_kept()
        except self._uc.UcError as exc:
            raise self._emu_error(exc) from None
        finally:
            self._clock.limit = 0
        if mu.reg_read(arm.UC_ARM_REG_PC) & ~1 != _RETURN:
            raise BudgetError(f"{name} did not return within {self.max_instructions} "
                              "instructions")
        # The return branch to the stop address is not part of the call's cost.
        return mu.reg_read(arm.UC_ARM_REG_R0), self.instructions, max(self.branches - 1, 0)

    def float_result_bits(self) -> bytes:
        """The 4 bytes of S0: a float function's result after :meth:`call` (AAPCS-VFP, the hard-float ABI)."""
        return struct.pack("<I", self._mu.reg_read(self._arm.UC_ARM_REG_S0) & 0xFFFFFFFF)

    # -- the whole image on the instruction clock
    @property
    def systick_enabled_at(self):
        """The clock cycle the image enabled the SysTick counter at (None before)."""
        return self._systick_enabled_at

    @property
    def cost_model(self):
        """The instruction clock's ``{"cycles_per_instruction", "cycles_per_taken_branch"}``."""
        return {"cycles_per_instruction": self._clock.cpi, "cycles_per_taken_branch": self._clock.branch_cycles}

    @property
    def systick_period_cycles(self):
        """RVR + 1 as the image programmed it (None before the loop starts)."""
        return None if not self.systick_started else (self.scs.get(0x014, 0) & 0xFFFFFF) + 1

    def run_until(self, end_cycle):
        """Run the image until the instruction clock reaches ``end_cycle``.

        Delivers every event due before it: SysTick ticks (entry of its
        handler, or PENDSTSET while it runs), the watchdog's time-outs (NMI,
        then the reset), exception returns; WFI sleeps to the next event.
        Events due at ``end_cycle`` itself are left for the next call, so
        the caller can set the inputs a tick at that cycle reads.

        Raises
        ------
        EmulatorError
            An unmodelled access, a CPU fault, an exception return that does
            not match the exception taken.
        """
        clock = self._clock
        self.stop_at_loop_start = False
        while True:
            now = self.cycles
            if now >= end_cycle:
                return
            self._due_events(now)
            self._dispatch()
            nxt = min(t for t in (self._next_tick, self._wdt.next_timeout(), end_cycle) if t is not None)
            if self.sleeping:
                clock.cycles = max(nxt, now)
                continue
            clock.deadline = float(nxt)
            clock.stop_reason = 0
            clock.limit = 0
            self._interrupt = None
            pc = self._pc()
            try:
                self._mu.emu_start(pc | 1, 0xFFFFFFFF)
                self._raise_kept()
            except self._uc.UcError as exc:
                raise self._emu_error(exc) from None
            finally:
                clock.deadline = -1.0
            pc = self._pc()
            if self._interrupt is not None:
                intno, at = self._interrupt
                self._interrupt = None
                if intno == _EXCP_EXCEPTION_EXIT or (pc >= 0xFFFFFF00 and self._active):
                    self._exception_return(pc)
                    continue
                raise EmulatorError(f"CPU exception (QEMU exception number {intno}) at pc {at:#010x}: "
                                    "the image faulted")
            if clock.stop_reason == 2:
                if pc == clock.last_address:  # stopped before the instruction it counted: count it when it runs
                    clock.cycles -= clock.last_cost
                    clock.instructions -= 1
                    clock.branches -= clock.last_branch
                    clock.prev_end = 0 if clock.last_branch else pc
                    clock.guard = pc  # and do not stop before it again: it runs first on the resume
                    self.deadline_stops_before += 1
                self.deadline_stops += 1
                continue
            halfword = struct.unpack("<H", bytes(self._mu.mem_read(pc - 2, 2)))[0]
            if halfword == _WFI:
                self.sleeping = True
                continue
            raise EmulatorError(f"emulation stopped at pc {pc:#010x} for no modelled reason")

    def _due_events(self, now):
        while self._next_tick is not None and self._next_tick <= now:
            self.ticks += 1
            self.scs[0x010] = self.scs.get(0x010, 0) | (1 << 16)  # COUNTFLAG
            if self.scs.get(0x010, 0) & 0x2:  # TICKINT
                if self.scs.get(0xD04, 0) & _ICSR_PENDSTSET:
                    self.missed_ticks += 1
                self.scs[0xD04] = self.scs.get(0xD04, 0) | _ICSR_PENDSTSET
                self._tick_time = self._next_tick
            self._next_tick += (self.scs.get(0x014, 0) & 0xFFFFFF) + 1
        t = self._wdt.next_timeout()
        while t is not None and t <= now:
            what = self._wdt.timeout()
            if what == "reset":
                self._watchdog_reset()
                return
            if what == "nmi":
                self._nmi_pending = True
            t = self._wdt.next_timeout()

    def _dispatch(self):
        primask = self._mu.reg_read(self._arm.UC_ARM_REG_PRIMASK) & 1
        active = [a[0] for a in self._active]
        if self._nmi_pending and _EXC_NMI not in active:
            self._nmi_pending = False
            self._exception_entry(_EXC_NMI, None)
        elif (self.scs.get(0xD04, 0) & _ICSR_PENDSTSET) and not active and not primask:
            self.scs[0xD04] &= ~_ICSR_PENDSTSET
            self._exception_entry(_EXC_SYSTICK, getattr(self, "_tick_time", self.cycles))

    def _frame_regs(self):
        """Register ids of the exception frame, in stacking order, and of its FP extension."""
        if not hasattr(self, "_frame_ids"):
            arm = self._arm
            self._frame_ids = [arm.UC_ARM_REG_R0, arm.UC_ARM_REG_R1, arm.UC_ARM_REG_R2, arm.UC_ARM_REG_R3,
                               arm.UC_ARM_REG_R12, arm.UC_ARM_REG_LR, arm.UC_ARM_REG_PC, arm.UC_ARM_REG_XPSR]
            self._fp_ids = [getattr(arm, f"UC_ARM_REG_S{i}") for i in range(16)] + [arm.UC_ARM_REG_FPSCR]
        return self._frame_ids, self._fp_ids

    def _exception_entry(self, number, tick_time):
        """ARMv7-M exception entry (B1.5.6): push the frame on the main stack, LR = EXC_RETURN, IPSR, vector."""
        arm, mu = self._arm, self._mu
        ids, _ = self._frame_regs()
        self.sleeping = False
        control, sp = mu.reg_read_batch([arm.UC_ARM_REG_CONTROL, arm.UC_ARM_REG_SP])
        fpca = bool(control & 0x4)  # an FP context is active: the extended frame
        words = 26 if fpca else 8
        frame_sp = (sp - 4 * words) & ~0x7  # 8-byte aligned (CCR.STKALIGN), the pad flagged in xPSR bit 9
        pad = (sp - 4 * words) != frame_sp
        vals = list(mu.reg_read_batch(ids))
        vals[6] &= ~1  # the return address
        vals[7] |= (1 << 9) if pad else 0
        xpsr = vals[7]
        data = struct.pack("<8I", *[v & 0xFFFFFFFF for v in vals])
        # The FP part of the extended frame is reserved, as lazy stacking (FPCCR.LSPEN, the reset value)
        # reserves it; S0-S15 and FPSCR come back from the saved context at the return (reading them one
        # by one through the Python binding would double the cost of a step).
        context = mu.context_save() if fpca else None
        if fpca:
            data += bytes(72)
        mu.mem_write(frame_sp, data)
        exc_return = (0xFFFFFFF9 if not self._active else 0xFFFFFFF1) & ~(0x10 if fpca else 0)
        vtor = self.scs.get(0xD08, 0)
        vector = struct.unpack("<I", bytes(mu.mem_read(vtor + 4 * number, 4)))[0]
        mu.reg_write_batch([(arm.UC_ARM_REG_SP, frame_sp), (arm.UC_ARM_REG_LR, exc_return),
                            (arm.UC_ARM_REG_XPSR, (xpsr & ~0x1FF & ~(1 << 9)) | number),
                            (arm.UC_ARM_REG_PC, vector & ~1)])
        self._active.append((number, exc_return, tick_time, context))
        self._clock.cycles += EXCEPTION_ENTRY_CYCLES
        self._clock.prev_end = 0  # the vector fetch is not a taken branch of the image

    def _exception_return(self, pc):
        """ARMv7-M exception return (B1.5.8): EXC_RETURN checked, the frame popped from the stack."""
        arm, mu = self._arm, self._mu
        if not self._active:
            raise EmulatorError(f"exception return to {pc:#010x} outside an exception handler")
        number, exc_return, tick_time, context = self._active.pop()
        if (pc | 1) != exc_return:
            raise EmulatorError(f"exception {number} returned with EXC_RETURN {pc | 1:#010x}, entered with "
                                f"{exc_return:#010x}")
        ids, _ = self._frame_regs()
        sp = mu.reg_read(arm.UC_ARM_REG_SP)
        extended = not exc_return & 0x10
        words = 26 if extended else 8
        raw = struct.unpack("<8I", bytes(mu.mem_read(sp, 32)))
        xpsr = raw[7]
        if extended:  # the FP registers as they were at the entry (see _exception_entry)
            mu.context_restore(context)
        regs = list(zip(ids[:6], raw[:6])) + [(arm.UC_ARM_REG_PC, raw[6] & ~1),
                                              (arm.UC_ARM_REG_XPSR, xpsr & ~(1 << 9)),
                                              (arm.UC_ARM_REG_SP, sp + 4 * words + (4 if xpsr & (1 << 9) else 0))]
        mu.reg_write_batch(regs)
        self._clock.cycles += EXCEPTION_RETURN_CYCLES
        self._clock.prev_end = 0
        if number == _EXC_SYSTICK:
            self.systick_log.append((self.ticks, tick_time, self.cycles))

    def _watchdog_reset(self):
        """The watchdog's second time-out: the device resets and boots again (SRAM kept)."""
        arm, mu = self._arm, self._mu
        self.watchdog_resets += 1
        self._reset_models()
        self.stop_at_loop_start = False
        for i in range(13):
            mu.reg_write(getattr(arm, f"UC_ARM_REG_R{i}"), 0)
        mu.reg_write(arm.UC_ARM_REG_SP, self.initial_sp)
        mu.reg_write(arm.UC_ARM_REG_LR, 0xFFFFFFFF)
        mu.reg_write(arm.UC_ARM_REG_XPSR, 0x01000000)
        mu.reg_write(arm.UC_ARM_REG_PC, self.reset & ~1)
        self._clock.prev_end = 0

    # -- the actuator pins as the drivers see them
    def pin(self, name):
        """``(driven, level)`` of a GPIO pin like ``"PL0"``: driven = a digital output (DIR, DEN, no AFSEL)."""
        g = self._gpio[name[1]]
        b = int(name[2])
        driven = g.bit(0x400, b) and g.bit(0x51C, b) and not g.bit(0x420, b)
        return driven, bool(g.data >> b & 1)

    def _pin_routed(self, pin, pctl):
        """``pin`` is a digital pin of its alternate function ``pctl`` (AFSEL, DEN, GPIOPCTL)."""
        g = self._gpio[pin[1]]
        b = int(pin[2])
        return g.bit(0x420, b) and g.bit(0x51C, b) and (g.regs.get(0x52C, 0) >> (4 * b)) & 0xF == pctl

    @property
    def uart0(self):
        """The UART0 model: ``sent`` bytes with their times, ``received()``, ``baud``, ``lost``, ``unrouted``."""
        return self._uart0

    def pwm_duty(self, output, pin):
        """Duty in [0, 1] of M0PWM``output`` on ``pin`` (e.g. ``"PF1"``) as the pin carries it.

        0 when the pin is not routed to the PWM (AFSEL, DEN, PCTL = 6), the
        output is not enabled (PWMENABLE) or its generator is off. The
        generator actions the I/O layer uses (low at LOAD, high at the
        compare counting down, count-down mode) give a high time of CMP + 1
        of LOAD + 1 counts; any other configuration raises EmulatorError.
        """
        g = self._gpio[pin[1]]
        b = int(pin[2])
        routed = g.bit(0x420, b) and g.bit(0x51C, b) and (g.regs.get(0x52C, 0) >> (4 * b)) & 0xF == 6
        regs = self._pwm.regs
        if not routed or not regs.get(0x008, 0) >> output & 1:
            return 0.0
        base = 0x040 + 0x40 * (output // 2)
        ctl = regs.get(base, 0)
        if not ctl & 1:
            return 0.0
        if ctl & 0x2:
            raise EmulatorError(f"PWM0 generator {output // 2}: count-up/down mode is not modelled")
        load = regs.get(base + 0x10, 0)
        ab = output % 2
        action = regs.get(base + 0x20 + 4 * ab, 0)
        cmp_ = regs.get(base + 0x18 + 4 * ab, 0)
        expect = 0x0C8 if ab == 0 else 0xC08
        if action != expect:
            raise EmulatorError(f"PWM0 generator {output // 2} GEN{'AB'[ab]} = {action:#05x}: only {expect:#05x} "
                                "(low at LOAD, high at the compare counting down) is modelled")
        if load == 0:
            return 0.0
        return min(cmp_ + 1, load + 1) / (load + 1) if cmp_ < load else 1.0

    # -- inspection
    def peek(self, addr):
        """The 32-bit word at ``addr`` (memory, or a modelled register, without side effects)."""
        if _SYSCTL <= addr < _SYSCTL + 0x1000:
            off = addr - _SYSCTL
            if off in (0x050, 0x168):  # polls advance the model: report the state instead
                return (0x100 if self.mosc_running else 0) | (0x40 if self.pll_locked else 0) if off == 0x050 \
                    else int(self.pll_locked)
            return self._sysctl_read(off)
        if _SCS <= addr < _SCS + 0x1000:
            off = addr - _SCS
            return self._scs_read(off) if off in (0x018, 0xD04) else self.scs.get(off, 0)  # CSR: no clear
        if _ADC0 <= addr < _ADC0 + 0x1000:
            return self._adc_read(addr - _ADC0, consume=False)
        for base, _, read in self._blocks:
            if base <= addr < base + 0x1000:
                return read(addr - base)
        return int(np.frombuffer(bytes(self._mu.mem_read(addr, 4)), dtype="<u4")[0])

    def mem_read(self, addr, n):
        """``n`` bytes of memory at ``addr``."""
        return bytes(self._mu.mem_read(addr, n))

    def mem_write(self, addr, data):
        self._mu.mem_write(addr, bytes(data))

    def read_floats(self, name, n):
        addr, _ = self.symbols[name]
        return np.frombuffer(bytes(self._mu.mem_read(addr, 4 * n)), dtype="<f4").copy()

    def write_floats(self, name, values):
        addr, size = self.symbols[name]
        data = np.asarray(values, dtype="<f4").tobytes()
        if len(data) > size:
            raise ValueError(f"{name}: {len(data)} bytes into {size}")
        self._mu.mem_write(addr, data)

    def read_u32(self, name):
        addr, _ = self.symbols[name]
        return int(np.frombuffer(bytes(self._mu.mem_read(addr, 4)), dtype="<u4")[0])

    @property
    def watchdog(self):
        """The WDT0 model (``kicks``, ``ignore_kicks``, ``load``, ``ris``)."""
        return self._wdt


def loop_step_cycles(elf, counts: dict, *, periods: int, period_s: float) -> float | None:
    """The longest SysTick handler run, tick to exception return, over ``periods`` loop periods.

    The image boots from its reset vector and runs its loop with the ADC
    inputs held at ``counts`` (channel -> code), on the instruction clock
    that firmware in the loop runs on (the budget's cost model, its
    conservative end: every instruction, the ADC conversions the step polls
    for). That is when the image's last write of a step (its duty, with
    ``output_timing = "end_of_step"``) has happened at the latest. None when
    the loop did not start.
    """
    emu = Tm4c1294(elf)
    boot = emu.boot()
    if not boot["loop_started"] or boot["violations"]:
        return None
    emu.analog_inputs = dict(counts)
    period_cycles = period_s * float(emu.sysclk_hz)
    first = emu.systick_enabled_at + round(period_cycles)
    emu.run_until(first + round(periods * period_cycles))
    busy = [t_out - t_in for _, t_in, t_out in emu.systick_log if t_in is not None and t_out is not None]
    return float(max(busy)) if busy else None
