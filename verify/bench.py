"""Benchmarks: ``make bench`` (figures, not pass/fail tests).

For every design in ``designs/`` (or those given), on the inputs of a short
closed-loop run (the law's numpy step in the loop, then the same ``y, r``
replayed through the target build):

- operations by kind in the step: CasADi's SX instructions, and what the
  printed C computes after codegen.casadi_c's rewrites;
- the **floor**: the arithmetic of that minimal formulation at the
  Cortex-M4F's costs (:data:`FLOOR_COST`: VADD/VMUL 1, VDIV/VSQRT 14, a
  fast sincos ~25 per distinct angle; issue 11), loads, stores and calls
  not counted;
- instructions per step of the linked firmware ELF (the one that ships),
  executed in unicorn (codegen.pil), with the condition-failed
  instructions of IT blocks added back (unicorn skips them);
- **estimated cycles** per step from those instructions by the cost model
  below, for the whole ``<p>_step`` and for the law function
  ``<p>_law`` alone (with everything it calls);
- the ratio to the floor and the share of the loop period;
- host figures: wall time of each design's preparation (plant, r(t),
  design, law, scenario) and of its C generation + host and target build;
  the closed loop's wall time per sample (plant integration included) with
  the law's numpy step (Pinocchio) and with the generated C (the compiled
  loop, ``verify.compiled_loop``), and against the plain Python loop a user
  would write first (RK4 over Pinocchio's ABA, the numpy step), as ratios
  measured in the same run.

Cost model (estimates: no open emulator of the M4 is cycle-accurate)
--------------------------------------------------------------------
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

Results go to ``build/bench.json`` (``designs`` maps each design to its
figures: at least ``floor_cycles``, ``cycles_per_step``, ``ratio_to_floor``),
``build/bench.md`` (one summary table, then a table per design) and stdout.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

import codegen
from codegen import casadi_c, fastmath
from codegen import spec as spec_mod

from .closed_loop import NumpyController, simulate
from .pipeline import prepare

CLOCK_HZ = 120e6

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
FLASH_WAIT_STATES = 5
#: prefetch buffers: four lines of 256 bits
PREFETCH_LINES, LINE_BYTES = 4, 32
FLASH_BASE, FLASH_END = 0x00000000, 0x00100000
#: pipeline refill after a taken branch (Cortex-M4 TRM: P = 1..3)
BRANCH_REFILL = 2

#: targets the benchmark checks (ours): the step's estimated cycles use at
#: most half of the loop period (the rest is for sensors, actuators and
#: jitter), and the image fits the TM4C129's flash and SRAM.
MAX_LOOP_LOAD_PCT = 50.0
#: issue 11: the law's computation within 1.5 x its floor
TARGET_RATIO = 1.5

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
    """Counts one call's instructions and estimated cycles on a PilController's emulator.

    Attach with ``CycleModel(pil, elf, law_symbol)``; read :meth:`take` after each call.
    """

    def __init__(self, pil, elf, law_symbol):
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
        self.law_addr = syms[law_symbol]
        # function of each instruction address (cycles by function, exclusive)
        starts = sorted((a, n) for n, a in syms.items())
        self._function = {}
        j = 0
        for a in self._addrs:
            while j + 1 < len(starts) and starts[j + 1][0] <= a:
                j += 1
            self._function[a] = starts[j][1] if starts and starts[j][0] <= a else "?"
        self._arm = arm
        mu = pil._mu   # the emulator of codegen.pil (see the report: a public accessor is asked for)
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


def sincos_cycles(tmp):
    """Measured cycles of one call of our sincos inside a law: ``u = (sin x, cos x)`` minus ``u = (x, x)``.

    Returns
    -------
    int or None
        None without a cross compiler.
    """
    import casadi as ca

    from codegen.pil import PilController
    from synth.law import Law

    cost = []
    for trig in (True, False):
        x, r, z = ca.SX.sym("x", 1), ca.SX.sym("r", 1), ca.SX.sym("z", 0)
        u = ca.vertcat(ca.sin(x[0]), ca.cos(x[0])) if trig else ca.vertcat(x[0], x[0])
        law = Law(name="probe", step=ca.Function("probe", [x, r, z], [u, ca.SX(0, 1)]), numpy_step=None,
                  z0=np.zeros(0), u_min=-np.full(2, 2.0), u_max=np.full(2, 2.0), u_safe=np.zeros(2),
                  period=1e-3, x_names=("x",), r_names=("r",), u_names=("s", "c"))
        art = codegen.emit(law, Path(tmp) / f"probe{int(trig)}", prefix="probe")
        if not art.target_elf:
            return None
        pil = PilController(art)
        model = CycleModel(pil, art.target_elf, "probe_law")
        model.take()
        worst = 0
        for a in np.linspace(-np.pi, np.pi, 41):
            pil.step([a], [0.0])
            worst = max(worst, model.take()["law_cycles"])
        cost.append(worst)
    return int(cost[0] - cost[1])


def _gap(r, ops, sincos):
    """Where the law's cycles above its floor go (estimates): data moves, sincos beyond 25, the rest."""
    data = data_floor_cycles(ops) - floor_cycles(ops)
    trig = ops.get("sincos", 0) * (sincos - FLOOR_COST["sincos"]) if sincos is not None else 0
    return {"data_moves": data, "sincos_beyond_floor": trig,
            "other": r["law_cycles"] - r["floor_cycles"] - data - trig}


def plain_pinocchio_loop_s(st, n: int) -> float | None:
    """Wall time per sample of the loop a user would write first: numpy step + RK4 over Pinocchio's ABA in Python.

    Same law (its numpy step), same plant, same RK4 substeps and r(t) as the
    scenario; the disturbance held over each period (sampled once per
    period). None for plants that are not rigid bodies.
    """
    from plants.reference import PinocchioDynamics

    from .plant_sim import RobotSimulator, rk4_step

    sc = st.scenario
    sim = sc.simulator
    if not isinstance(sim, RobotSimulator):
        return None
    dyn, law, nq, h = PinocchioDynamics(sim.plant), st.law, sim.plant.nq, sim.dt
    ts = np.arange(n) * sim.period
    R, D = sc.references(ts), sim.disturbance_samples(ts)

    def f(x, tau, _t):
        return np.concatenate([x[nq:], dyn.aba(x[:nq], x[nq:], tau)])

    t0 = time.perf_counter()
    x, z = np.array(sc.x0, float), np.array(law.z0, float)
    for k in range(n):
        u, z = law.numpy_step(x, R[k], z)
        tau = np.clip(u, law.u_min, law.u_max) + D[k]
        for _ in range(sim.substeps):
            x = rk4_step(f, x, tau, 0.0, h)
    return (time.perf_counter() - t0) / n


def bench_design(path: Path, *, samples: int = 200, sincos: int | None = None) -> dict:
    """Figures of one design file (see the module docstring); ``samples`` steps of the loop."""
    t0 = time.perf_counter()
    st = prepare(path, duration=None)
    t_design = time.perf_counter() - t0  # plant, reference, design, law and scenario
    law = st.law
    prefix = st.cfg["codegen"]["prefix"]
    fn = casadi_c.law_function(spec_mod.law_spec(law, prefix))
    ops = casadi_c.operation_counts(fn)
    floor = floor_cycles(ops)
    n = min(samples, st.scenario.n_steps())
    t2 = time.perf_counter()
    traj = simulate(st.scenario, NumpyController(law), n_steps=n)
    t_numpy = (time.perf_counter() - t2) / n
    period_cycles = law.period * CLOCK_HZ
    with tempfile.TemporaryDirectory() as tmp:
        t1 = time.perf_counter()
        art = codegen.emit(law, Path(tmp) / "out", prefix=prefix)
        t_emit = time.perf_counter() - t1
        from codegen.host import HostController

        host = HostController(art)
        simulate(st.scenario, host, n_steps=1)  # compiles (or loads) the loop library: not timed
        t3 = time.perf_counter()
        simulate(st.scenario, host, n_steps=n)
        t_c = (time.perf_counter() - t3) / n
        host_loop = {"numpy_step_s": float(f"{t_numpy:.3g}"), "generated_c_step_s": float(f"{t_c:.3g}"),
                     "speedup": round(t_numpy / t_c, 2)}
        t_pin = plain_pinocchio_loop_s(st, n)
        if t_pin is not None:
            host_loop.update(plain_pinocchio_loop_s=float(f"{t_pin:.3g}"), speedup_over_plain=round(t_pin / t_c, 1))
        result = {"design": st.name, "prefix": prefix, "prepare_s": round(t_design, 3), "host_loop": host_loop,
                  "emit_and_build_s": round(t_emit, 3), "period_us": law.period * 1e6,
                  "sizes": art.sizes, "sx_operations": casadi_c.sx_operation_counts(fn),
                  "operations": ops, "floor_cycles": floor, "data_floor_cycles": data_floor_cycles(ops)}
        if not art.target_elf:
            result["step_instructions"] = "target build skipped (no arm-none-eabi-gcc)"
            return result
        from codegen.build import elf_symbols
        from codegen.pil import PilController

        pil = PilController(art)
        model = CycleModel(pil, art.target_elf, f"{prefix}_law")
        model.take()                                 # the reset call
        per = []
        kinds, law_kinds, functions = Counter(), Counter(), Counter()
        for k in range(n):
            pil.step(traj.y[k], traj.r[k])
            c = model.take()
            per.append([c.get(key, 0) for key in ("instructions", "cycles", "cycles_0ws",
                                                  "law_instructions", "law_cycles", "law_cycles_0ws")])
            kinds.update({key[4:]: v for key, v in c.items() if key.startswith("cyc:")})
            law_kinds.update({key[7:]: v for key, v in c.items() if key.startswith("lawcyc:")})
            functions.update({key[3:]: v for key, v in c.items() if key.startswith("fn:")})
        per = np.array(per, dtype=float)
        worst = per.max(axis=0)
        mean = per.mean(axis=0)
        result.update({
            "samples": int(n),
            "step_instructions": {"mean": float(mean[0]), "max": int(worst[0]), "samples": int(n)},
            "instructions_per_step": int(worst[0]),
            "cycles_per_step": int(worst[1]),
            "cycles_per_step_0ws": int(worst[2]),
            "cycles_per_step_mean": float(mean[1]),
            "law_instructions": int(worst[3]),
            "law_cycles": int(worst[4]),
            "law_cycles_0ws": int(worst[5]),
            "wrapper_cycles": int(worst[1] - worst[4]),
            "cycle_breakdown_mean": {k: round(v / n, 1) for k, v in sorted(kinds.items())},
            "law_cycle_breakdown_mean": {k: round(v / n, 1) for k, v in sorted(law_kinds.items())},
            "cycles_by_function_mean": {k: round(v / n, 1) for k, v in functions.most_common()},
            "ratio_to_floor": round(worst[1] / floor, 2) if floor else None,
            "law_ratio_to_floor": round(worst[4] / floor, 2) if floor else None,
            "law_ratio_to_data_floor": round(worst[4] / data_floor_cycles(ops), 2),
            "period_share_pct": float(f"{100.0 * worst[1] / period_cycles:.4g}"),
            "step_time_us": round(worst[1] / CLOCK_HZ * 1e6, 2),
            "library_math_symbols": fastmath.library_math_symbols(
                elf_symbols(art.target_elf, tmp)),
        })
        result["law_cycles_above_floor"] = _gap(result, ops, sincos)
        result["meets_loop_load_target"] = bool(result["period_share_pct"] <= MAX_LOOP_LOAD_PCT)
        result["meets_floor_target"] = bool(floor and result["law_ratio_to_floor"] <= TARGET_RATIO)
    return result


def _markdown(results, sincos=None):
    lines = ["# `make bench`: cost of one controller step on the TM4C129 (estimates)", "",
             f"Cortex-M4F at {CLOCK_HZ / 1e6:.0f} MHz, {FLASH_WAIT_STATES} flash wait states behind "
             f"{PREFETCH_LINES} x {LINE_BYTES * 8}-bit prefetch buffers; cost model in verify/bench.py. "
             "Cycles are the worst step over the samples; the floor is the arithmetic of the printed "
             "formulation (loads, stores and calls not counted); floor + data adds "
             f"{DATA_MOVE_CYCLES} cycles per input read, table constant read and output written once. "
             f"One sincos of ours measures {sincos} cycles in a law (the floor counts "
             f"{FLOOR_COST['sincos']}).", "",
             "| design | floor | floor + data | law cycles | law / floor | law / (floor + data) | step instr. | "
             "step cycles (0 ws) | step / floor | % of period | prepare s | emit+build s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "error" in r or "cycles_per_step" not in r:
            lines.append(f"| {r['design']} | {r.get('error', r.get('step_instructions'))} |||||||||||")
            continue
        lines.append(f"| {r['design']} | {r['floor_cycles']} | {r['data_floor_cycles']} | {r['law_cycles']} | "
                     f"{r['law_ratio_to_floor']} | {r['law_ratio_to_data_floor']} | "
                     f"{r['instructions_per_step']} | {r['cycles_per_step']} ({r['cycles_per_step_0ws']}) | "
                     f"{r['ratio_to_floor']} | {r['period_share_pct']:.2f} | {r['prepare_s']:.2f} | "
                     f"{r['emit_and_build_s']:.2f} |")
    for r in results:
        if "cycles_per_step" not in r:
            continue
        lines += ["", f"## {r['design']}", "",
                  "| figure | value |", "|---|---|",
                  "| SX instructions | " + ", ".join(f"{k} {v}" for k, v in r["sx_operations"].items()) + " |",
                  "| printed operations | " + ", ".join(f"{k} {v}" for k, v in r["operations"].items()) + " |",
                  f"| floor cycles | {r['floor_cycles']} |",
                  f"| instructions per step (mean / max) | {r['step_instructions']['mean']:.0f} / "
                  f"{r['instructions_per_step']} |",
                  f"| cycles per step (with wait states / 0 ws) | {r['cycles_per_step']} / "
                  f"{r['cycles_per_step_0ws']} |",
                  f"| law function: instructions, cycles | {r['law_instructions']}, {r['law_cycles']} |",
                  f"| wrapper cycles | {r['wrapper_cycles']} |",
                  "| law cycles above the floor | " + ", ".join(
                      f"{k} {v}" for k, v in r["law_cycles_above_floor"].items()) + " |",
                  f"| law / floor, step / floor | {r['law_ratio_to_floor']}, {r['ratio_to_floor']} |",
                  f"| share of the {r['period_us']:.0f} us period | {r['period_share_pct']:.2f} % |",
                  "| mean cycles by instruction class, step | " + ", ".join(
                      f"{k} {v:g}" for k, v in r["cycle_breakdown_mean"].items()) + " |",
                  "| mean cycles by function (own instructions; branch refills and skipped IT not included) | "
                  + ", ".join(f"{k} {v:g}" for k, v in r["cycles_by_function_mean"].items()) + " |",
                  "| mean cycles by instruction class, law | " + ", ".join(
                      f"{k} {v:g}" for k, v in r["law_cycle_breakdown_mean"].items()) + " |",
                  "| float libm symbols in the ELF | " + (", ".join(r["library_math_symbols"]) or "none") + " |",
                  f"| host closed loop, s per sample: numpy step / generated C (ratio) | "
                  f"{r['host_loop']['numpy_step_s']:.3g} / {r['host_loop']['generated_c_step_s']:.3g} "
                  f"({r['host_loop']['speedup']:g}) |"]
        if "plain_pinocchio_loop_s" in r["host_loop"]:
            lines += [f"| host closed loop, s per sample: plain Python RK4 over Pinocchio's ABA with the numpy step / "
                      f"generated C loop (ratio) | {r['host_loop']['plain_pinocchio_loop_s']:.3g} / "
                      f"{r['host_loop']['generated_c_step_s']:.3g} ({r['host_loop']['speedup_over_plain']:g}) |"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m verify.bench", description=__doc__.splitlines()[0])
    parser.add_argument("designs", nargs="*", type=Path)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("build"))
    args = parser.parse_args(argv)
    designs = args.designs or sorted(Path("designs").glob("*.toml"))
    with tempfile.TemporaryDirectory() as tmp:
        sincos = sincos_cycles(tmp)
    print(f"one sincos of ours in a law: {sincos} cycles (the floor counts {FLOOR_COST['sincos']})")
    results = []
    for d in designs:
        try:
            r = bench_design(d, samples=args.samples, sincos=sincos)
        except Exception as exc:  # a benchmark reports, it does not stop at the first failure
            r = {"design": d.stem, "error": f"{type(exc).__name__}: {exc}"}
        results.append(r)
        if "error" in r:
            print(f"{r['design']:34s} ERROR {r['error']}")
            continue
        fp = r["sizes"].get("footprint", {})
        if "cycles_per_step" in r:
            cost = (f"floor {r['floor_cycles']}, law {r['law_cycles']} cyc ({r['law_ratio_to_floor']}x), "
                    f"step {r['instructions_per_step']} instr / {r['cycles_per_step']} cyc "
                    f"({r['ratio_to_floor']}x floor, {r['period_share_pct']:.2f} % of period)")
            ok = fp.get("fits", False) and r["meets_loop_load_target"]
        else:
            cost, ok = r["step_instructions"], False
        r["meets_targets"] = bool(ok)
        print(f"{r['design']:34s} {cost}; prepare {r['prepare_s']:.2f} s, emit+build "
              f"{r['emit_and_build_s']:.2f} s")
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"clock_hz": CLOCK_HZ, "flash_wait_states": FLASH_WAIT_STATES, "sincos_cycles": sincos,
              "floor_cost": FLOOR_COST, "designs": {r["design"]: r for r in results}}
    (args.out / "bench.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "bench.md").write_text(_markdown(results, sincos))
    return 0 if all(r.get("meets_targets") for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
