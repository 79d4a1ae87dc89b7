"""The one cycle model of the generated step on the TM4C129 (Cortex-M4F at 120 MHz).

Used by the budget gate (:mod:`codegen.budget`, ``make synth``) and by
``make bench`` (:mod:`verify.sweeps.bench`), so a step costs the same in both. An
estimate: no open emulator of the M4 is cycle-accurate. The instructions
are the ones unicorn executes (:class:`CycleModel` hooks a unicorn
instance: :class:`codegen.pil.PilController`'s or
:class:`codegen.emulator.Tm4c1294`'s), each priced from its class in the
disassembly of the linked ELF, plus the memory system's wait states.

Per-instruction costs
---------------------
Per instruction, from the Cortex-M4 Technical Reference Manual (processor
instruction timings; FPU instruction timings), the FPU costs as in
TOOLCHAIN-FACTS.md (:data:`CYCLES`): integer data processing and
multiplies 1, SDIV/UDIV 12 (worst case), LDR/STR 2, LDRD/STRD 3,
LDM/STM/PUSH/POP 1 + N, IT 1; VADD/VSUB/VMUL/VNEG/VABS/VCMP/VCVT/VMOV/VMRS
1, VMLA/VFMA 3, VDIV/VSQRT 14, VLDR/VSTR 2, VLDM/VSTM/VPUSH/VPOP 1 + N;
a taken branch adds a pipeline refill P = 2 (the TRM's 1..3); a
condition-failed instruction costs 1. Load/store pipelining, which can
save a cycle on back-to-back accesses, is not modelled (so the estimate
leans high).

Memory: the TM4C129 runs its flash at 120 MHz with
:data:`FLASH_WAIT_STATES` = 5 wait states (MEMTIM0 FWS for 100-120 MHz)
behind four 256-bit prefetch buffers filled least-recently-used, with
autofill of the next line (the MSP432E4/TM4C129 reference manual, "Prefetch
buffers"). Modelled: an instruction fetch from a 32-byte line that is not
in the four buffers waits 5 cycles, and entering a line autofills the next;
a data read from flash (a literal-pool or const-table load: DCODE, which
the prefetch buffers do not serve) waits 5 cycles every time (the address
of each load is computed from the registers before it executes; one wait
per load instruction, also for LDM/VLDM). SRAM is 0
wait. ``cycles_0ws`` is the same model with no wait states.

The **floor** of a law (:func:`floor_cycles`) prices the operations of its
minimal formulation (:func:`codegen.casadi_c.operation_counts`) by
:data:`FLOOR_COST`; loads, stores and calls are not counted
(:func:`data_floor_cycles` adds each input, table constant and output
moved once).

Not modelled here: the instruction clock of :class:`codegen.emulator.Tm4c1294`
(firmware in the loop, SysTick pacing) counts ``N * CPI_HIGH + B * (BRANCH_HIGH
+ wait states)`` in a C hook (:func:`codegen.budget.cycles`), a coarser and
higher bound that keeps a per-instruction Python hook out of long runs.

"""

import re
import subprocess
from collections import Counter

from .render import CPU_HZ, clock_plan

__all__ = ["CLOCK_HZ", "FLASH_WAIT_STATES", "PREFETCH_LINES", "LINE_BYTES", "BRANCH_REFILL", "CYCLES",
           "FLOOR_COST", "LIBM_CALL_COST", "DATA_MOVE_CYCLES", "instruction_class", "disassemble",
           "CycleModel", "floor_cycles", "data_floor_cycles", "CPI_LOW", "CPI_HIGH", "BRANCH_LOW",
           "BRANCH_HIGH", "EXCEPTION_CYCLES_LOW", "EXCEPTION_CYCLES_HIGH"]

#: core clock of the model (codegen.render.CPU_HZ)
CLOCK_HZ = float(CPU_HZ)

#: cost of the minimal formulation, cycles per operation of
#: codegen.casadi_c.operation_counts (issue 11: VADD/VMUL 1, VFMA 3 -- never
#: cheaper than VMUL + VADD on the M4, so the floor has none --, VDIV/VSQRT
#: 14, a fast sincos ~25 per distinct angle). Ours: VNEG/VABS 1; a
#: compare-select (VCMP, VMRS, conditional VMOV) 3; a cube root 25, the
#: allowance of a fast sincos; any other fixed-cost power (one VDIV, ~25 FPU
#: operations) 40; a libm call 100.
FLOOR_COST = {"add": 1, "mul": 1, "neg": 1, "abs": 1, "div": 14, "sqrt": 14, "sincos": 25,
              "minmax": 3, "compare": 3, "select": 2, "cbrt": 25, "rcbrt": 25, "powc": 40}
LIBM_CALL_COST = 100

#: TM4C129 flash wait states at 120 MHz (TOOLCHAIN-FACTS.md; datasheet MEMTIM0)
FLASH_WAIT_STATES = clock_plan(CPU_HZ)["flash_wait_states"]
#: prefetch buffers: four lines of 256 bits
PREFETCH_LINES, LINE_BYTES = 4, 32
FLASH_BASE, FLASH_END = 0x00000000, 0x00100000
#: pipeline refill after a taken branch (Cortex-M4 TRM: P = 1..3)
BRANCH_REFILL = 2

#: The budget's coarser instruction-clock bound (codegen.budget.cycles; the emulator's C clock
#: hook prices instructions with its conservative end). CPI_LOW: single-cycle issue.
#: CPI_HIGH: covers 2-cycle loads/stores and VLDR, 3-cycle VMLA and the
#: 14-cycle VDIV/VSQRT amortized (Cortex-M4 TRM instruction timings;
#: TOOLCHAIN-FACTS measures ~1.75 cycles per instruction for newlib sinf on
#: the M4F cost model). BRANCH_LOW/HIGH: the pipeline refill P = 1..3 of a
#: taken branch (Cortex-M4 TRM, "B: 1 + P"); the high end adds the flash
#: wait states of a fetch the prefetch buffer does not hold.
CPI_LOW = 1.0
CPI_HIGH = 2.0
BRANCH_LOW = 1
BRANCH_HIGH = 3
#: Exception entry + return: 12 + 10 cycles with no FP context to stack;
#: the high end adds lazy stacking of the 18 FP words on entry and their
#: restore on return (Cortex-M4 TRM, "Exception handling"; ARM AN298).
EXCEPTION_CYCLES_LOW = 22
EXCEPTION_CYCLES_HIGH = 22 + 2 * 18

_CONDS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")
_INT1 = set("add adc sub sbc rsb and orr eor bic orn mov mvn cmp cmn tst teq lsl lsr asr ror rrx ubfx "
            "sbfx bfi bfc clz rbit rev rev16 revsh sxtb sxth uxtb uxth adr movw movt sel nop mul "
            "umull smull umlal smlal mla mls cpsie cpsid dsb isb dmb wfi wfe bkpt svc".split())
_BRANCH = set("b bl bx blx cbz cbnz".split())
_LOAD1 = set("ldr ldrb ldrh ldrsb ldrsh ldrex".split())
_STORE1 = set("str strb strh strex".split())
_MULTI = set("ldm ldmia ldmfd ldmdb stm stmia stmea stmdb stmfd push pop".split())
_FP1 = set("vadd vsub vmul vnmul vabs vneg vcmp vcmpe vcvt vcvtr vmov vmrs vmsr".split())
_FP3 = set("vmla vmls vnmla vnmls vfma vfms vfnma vfnms".split())
_FP14 = set("vdiv vsqrt".split())
_FPMULTI = set("vldm vldmia vldmdb vstm vstmia vstmdb vpush vpop".split())
_KNOWN = _INT1 | _BRANCH | _LOAD1 | _STORE1 | _MULTI | _FP1 | _FP3 | _FP14 | _FPMULTI | \
    {"ldrd", "strd", "vldr", "vstr", "sdiv", "udiv", "tbb", "tbh"}

#: base cycles per instruction class (see the module docstring)
CYCLES = {"int": 1, "div": 12, "load": 2, "store": 2, "loadd": 3, "stored": 3,
          "fp": 1, "fpmac": 3, "fpdiv": 14, "vldr": 2, "vstr": 2, "branch": 1, "it": 1}


def _stem(mnemonic):
    """Instruction name without width/type suffixes, condition and flag-setting s."""
    m = mnemonic.split(".")[0]
    if m.startswith("it") and set(m[1:]) <= {"t", "e"}:
        return "it", False
    if m in _KNOWN:
        return m, False
    for c in _CONDS:
        if m.endswith(c) and m[:-2] in _KNOWN:
            return m[:-2], True
        if m.endswith(c) and m[:-2].endswith("s") and m[:-3] in _KNOWN:
            return m[:-3], True
    if m.endswith("s") and m[:-1] in _KNOWN:
        return m[:-1], False
    return m, False


def _list_words(operands):
    """32-bit words moved by a register list ``{r4, r5, lr}`` / ``{d8-d9}`` / ``{s16-s31}``."""
    inner = operands[operands.find("{") + 1: operands.find("}")]
    words = 0
    for part in filter(None, (p.strip() for p in inner.split(","))):
        lo, _, hi = part.partition("-")
        size = 2 if lo.startswith("d") else 1
        n = int(hi[1:]) - int(lo[1:]) + 1 if hi else 1
        words += n * size
    return words


def instruction_class(mnemonic, operands):
    """(class name, base cycles) of one instruction under :data:`CYCLES`.

    Parameters
    ----------
    mnemonic : str
        As objdump prints it (``vmul.f32``, ``ldr.w``, ``vnegmi.f32``, ``itte``).
    operands : str

    Returns
    -------
    (str, int)
        The class is one of ``int div load store fp fpmac fpdiv vldr vstr
        branch it`` or ``unknown`` (costed 1).
    """
    s, _ = _stem(mnemonic)
    if s == "it":
        return "it", CYCLES["it"]
    if s in _BRANCH or s in ("tbb", "tbh"):
        return "branch", CYCLES["branch"]
    if s in ("sdiv", "udiv"):
        return "div", CYCLES["div"]
    if s in _LOAD1:
        return ("branch" if operands.startswith("pc") else "load"), CYCLES["load"]
    if s in _STORE1:
        return "store", CYCLES["store"]
    if s == "ldrd":
        return "load", CYCLES["loadd"]
    if s == "strd":
        return "store", CYCLES["stored"]
    if s in _MULTI:
        kind = "load" if s.startswith(("ldm", "pop")) else "store"
        if kind == "load" and "pc" in operands:
            kind = "branch"
        return kind, 1 + _list_words(operands)
    if s in _FP14:
        return "fpdiv", CYCLES["fpdiv"]
    if s in _FP3:
        return "fpmac", CYCLES["fpmac"]
    if s == "vmov" and sum(t.strip().startswith(("r", "ip", "lr")) for t in operands.split(",")) == 2:
        # two core registers <-> two S registers or one D register
        return "fp", 2
    if s in _FP1:
        return "fp", CYCLES["fp"]
    if s == "vldr":
        return "vldr", CYCLES["vldr"]
    if s == "vstr":
        return "vstr", CYCLES["vstr"]
    if s in _FPMULTI:
        return ("vldr" if s.startswith(("vldm", "vpop")) else "vstr"), 1 + _list_words(operands)
    if s in _INT1:
        return "int", CYCLES["int"]
    return "unknown", 1


_OBJDUMP_LINE = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{4}\s?){1,2})\s+(\S+)\s*([^;@]*)")
_MEM_OPERAND = re.compile(r"\[(\w+)(?:,\s*#(-?\d+)|,\s*(\w+)(?:,\s*lsl #(\d+))?)?\]")
_LIST_LOADS = ("ldm", "pop", "vldm", "vpop")


def _load_address_form(stem, operands):
    """How a load finds its address: (base register, offset, index register, shift) or None."""
    if stem in ("pop", "vpop"):
        return ("sp", 0, None, 0)
    if stem.startswith(("ldm", "vldm")):
        return (operands.split(",")[0].rstrip("!").strip(), 0, None, 0)
    m = _MEM_OPERAND.search(operands)
    if not m:
        return None
    return (m.group(1), int(m.group(2) or 0), m.group(3), int(m.group(4) or 0))


def disassemble(elf):
    """Decoded instructions of an ELF: address -> (size, mnemonic, operands, class, base cycles)."""
    out = subprocess.run(["arm-none-eabi-objdump", "-d", str(elf)],
                         capture_output=True, text=True, check=True).stdout
    table = {}
    for line in out.splitlines():
        m = _OBJDUMP_LINE.match(line)
        if not m or m.group(3).startswith("."):
            continue
        addr = int(m.group(1), 16)
        size = 2 * len(m.group(2).split())
        mn, ops = m.group(3), m.group(4).strip()
        cls, cyc = instruction_class(mn, ops)
        it_len = len(mn.split(".")[0]) - 1 if cls == "it" else 0   # itte: 3 instructions
        stem = _stem(mn)[0]
        loads = stem in _LOAD1 or stem in ("ldrd", "vldr") or stem.startswith(_LIST_LOADS)
        mem = _load_address_form(stem, ops) if loads else None
        table[addr] = (size, mn, ops, cls, cyc, it_len, mem)
    return table


class CycleModel:
    """Counts the instructions and estimated cycles of calls run on a unicorn instance.

    Attach with ``CycleModel(mu, elf, law_symbol)`` (``mu``: the ``unicorn.Uc``
    running ``elf``; ``law_symbol``: the function whose cycles, with
    everything it calls, are also counted apart as ``law_*``, or None); read
    :meth:`take` after each call.
    """

    def __init__(self, mu, elf, law_symbol=None):
        import unicorn as uc
        import unicorn.arm_const as arm
        from elftools.elf.elffile import ELFFile

        self.table = disassemble(elf)
        self._addrs = sorted(self.table)
        self._next = {a: b for a, b in zip(self._addrs, self._addrs[1:])}
        with open(elf, "rb") as fh:
            syms = {s.name: s["st_value"] & ~1
                    for s in ELFFile(fh).get_section_by_name(".symtab").iter_symbols()
                    if s["st_info"]["type"] == "STT_FUNC"}
        self.law_addr = syms[law_symbol] if law_symbol is not None else None
        # function of each instruction address (cycles by function, exclusive)
        starts = sorted((a, n) for n, a in syms.items())
        self._function = {}
        j = 0
        for a in self._addrs:
            while j + 1 < len(starts) and starts[j + 1][0] <= a:
                j += 1
            self._function[a] = starts[j][1] if starts and starts[j][0] <= a else "?"
        self._arm = arm
        self._mu = mu
        mu.hook_add(uc.UC_HOOK_CODE, self._on_code)
        # the data address of a load is computed from the registers in the code hook:
        # a UC_HOOK_MEM_READ, even an empty one, derails unicorn 2.1.4 on newlib's sinf
        self._regs = {f"r{i}": getattr(arm, f"UC_ARM_REG_R{i}") for i in range(13)}
        self._regs.update(sp=arm.UC_ARM_REG_SP, lr=arm.UC_ARM_REG_LR, ip=arm.UC_ARM_REG_R12,
                          fp=arm.UC_ARM_REG_R11, sl=arm.UC_ARM_REG_R10, sb=arm.UC_ARM_REG_R9)
        self._reset()

    def _reset(self):
        self.c = Counter()
        self._prev = None
        self._pending_it = []
        self._lines = []
        self._law_exit = None

    def _fetch(self, line):
        if line in self._lines:
            self._lines.remove(line)
            self._lines.append(line)
            return 0
        self._lines.append(line)
        if len(self._lines) > PREFETCH_LINES:
            self._lines.pop(0)
        return FLASH_WAIT_STATES

    def _charge(self, key, instructions, cycles, ws=0):
        self.c["instructions"] += instructions
        self.c["cycles_0ws"] += cycles
        self.c["wait_states"] += ws
        if self._law_exit is not None:
            self.c["law_instructions"] += instructions
            self.c["law_cycles_0ws"] += cycles
            self.c["law_wait_states"] += ws
            self.c[f"lawcyc:{key}"] += cycles + ws
        self.c[f"cyc:{key}"] += cycles + ws

    def _on_code(self, mu, address, size, user):
        entry = self.table.get(address)
        if address == self.law_addr and self._law_exit is None:
            self._law_exit = mu.reg_read(self._arm.UC_ARM_REG_LR) & ~1
        elif self._law_exit is not None and address == self._law_exit:
            self._law_exit = None
        # condition-failed instructions of the current IT block (unicorn skips them)
        while self._pending_it and self._pending_it[0] != address:
            self._pending_it.pop(0)
            self._charge("it_skipped", 1, 1)
        if self._pending_it:
            self._pending_it.pop(0)
        prev = self._prev
        if prev is not None and prev[3] == "branch" and address != prev[0] + prev[1]:
            self._charge("branch", 0, BRANCH_REFILL)
        if entry is None:      # the return stub of the harness
            self._prev = None
            return
        size, mn, ops, cls, cyc, it_len, mem = entry
        ws = 0
        if mem is not None and self._reads_flash(mu, address, mem):
            self.c["flash_reads"] += 1
            self._charge("flash_data_wait", 0, 0, FLASH_WAIT_STATES)
        for line in {address // LINE_BYTES, (address + size - 1) // LINE_BYTES}:
            ws += self._fetch(line)
        nxt = (address + size - 1) // LINE_BYTES + 1
        if nxt not in self._lines:   # autofill of the next line, no wait
            self._fetch(nxt)
        self._charge(cls, 1, cyc, ws)
        self.c[f"fn:{self._function.get(address, '?')}"] += cyc + ws
        if it_len:
            a, block = address, []
            for _ in range(it_len):
                a = self._next.get(a)
                if a is None:
                    break
                block.append(a)
            self._pending_it = block
        self._prev = (address, size, mn, cls)

    def _reads_flash(self, mu, address, mem):
        base, offset, index, shift = mem
        if base == "pc":
            target = ((address + 4) & ~3) + offset
        else:
            reg = self._regs.get(base)
            if reg is None:
                return False
            target = mu.reg_read(reg) + offset
            if index in self._regs:
                target += mu.reg_read(self._regs[index]) << shift
        return FLASH_BASE <= (target & 0xFFFFFFFF) < FLASH_END

    def take(self):
        """Counts of the call since the last take: instructions, cycles, cycles_0ws, law_*."""
        while self._pending_it:                      # an IT block at the very end
            self._pending_it.pop(0)
            self._charge("it_skipped", 1, 1)
        c = dict(self.c)
        c["cycles"] = c.get("cycles_0ws", 0) + c.get("wait_states", 0)
        c["law_cycles"] = c.get("law_cycles_0ws", 0) + c.get("law_wait_states", 0)
        self._reset()
        return c


def floor_cycles(counts):
    """Cycles of the minimal formulation: ``counts`` (casadi_c.operation_counts) priced by FLOOR_COST."""
    total = 0
    for kind, n in counts.items():
        if kind in FLOOR_COST:
            total += FLOOR_COST[kind] * n
        elif kind.startswith("call:"):
            total += LIBM_CALL_COST * n
    return int(total)


#: cycles of one unavoidable data move of the step: an input read (VLDR), a
#: constant read from the SRAM table (VLDR), an output written (VSTR)
DATA_MOVE_CYCLES = 2


def data_floor_cycles(counts):
    """:func:`floor_cycles` plus each input, table constant and output moved once (DATA_MOVE_CYCLES)."""
    moves = sum(counts.get(k, 0) for k in ("inputs", "constants", "outputs"))
    return floor_cycles(counts) + DATA_MOVE_CYCLES * moves

