"""Budgets of the firmware image: stack, flash, SRAM, cycles per step.

Everything is computed from the built image (``out_dir/firmware``):

* **stack** -- worst-case depth from the compiler's frame sizes
  (``-fstack-usage`` ``.su`` files beside the objects) and the call graph of
  the linked ELF (``arm-none-eabi-objdump -d``: ``bl``/``blx`` and tail-call
  ``b`` targets). Library functions have no ``.su``; their frame is read
  from their prologue (``push``/``vpush``/``stmdb``/``sub sp``). A cycle in
  the graph (recursion), an indirect call or a dynamic frame is refused.
  Exceptions nest by priority: thread (reset handler, main) + SysTick (or
  any priority-0 handler) + HardFault + NMI, each level adding its deepest
  handler and the exception frame of an FPU context (26 words + alignment
  pad = :data:`EXCEPTION_FRAME_BYTES`).
* **flash / SRAM** -- ``arm-none-eabi-size`` of the ELF: flash = text + data
  (initializers live in flash; a reference table in ``.rodata`` is in
  text), SRAM = data + bss without the linker's stack reserve, plus the
  worst-case stack. The largest objects are listed (a reference table shows
  there).
* **cycles per step** -- the loop step (``<prefix>_loop_step``, the body of
  the SysTick interrupt) runs in unicorn with the TM4C1294 System Control
  block and ADC0 modelled (:class:`codegen.emulator.Tm4c1294`) on the
  given samples; each executed instruction is priced by the one cycle
  model of :mod:`codegen.cycles` (the Cortex-M4 TRM's per-instruction
  costs, the 5 flash wait states at 120 MHz behind the prefetch buffers,
  data reads from flash waiting every time; ``make bench`` uses the same
  model), the worst sample counts (:func:`step_counts`,
  :func:`step_cycles`). ``cycles_per_step`` adds the exception entry/exit
  with lazy FP stacking and, with a board, the ADC conversions the step
  waits for; ``cycles_per_step_low`` is the model at 0 wait states with
  the plain entry/exit; ``load_pct`` is the share of the period.

  :func:`cycles` is the coarser bound of the emulator's instruction clock
  (firmware in the loop paces SysTick with it, in a C hook):

      cycles_low  = N * CPI_LOW  + B * BRANCH_LOW            (prefetch hides every wait state)
      cycles_high = N * CPI_HIGH + B * (BRANCH_HIGH + WS)    (every taken branch misses the buffer)

  with ``N`` instructions and ``B`` taken branches.

:func:`compute` returns the budget dict, :func:`misses` lists what exceeds
its limit and by how much, :func:`require` raises :class:`BudgetError`.
"""

import json
import math
import os
import re
import shutil

import numpy as np

from . import build, render
from .cycles import (BRANCH_HIGH, BRANCH_LOW, CPI_HIGH, CPI_LOW, EXCEPTION_CYCLES_HIGH,  # noqa: F401
                     EXCEPTION_CYCLES_LOW)
from .emulator import FLASH, SRAM, Tm4c1294
from .errors import BudgetError  # noqa: F401 (raised here; its home is codegen.errors)

__all__ = ["BudgetError", "EXCEPTION_FRAME_BYTES", "LOAD_LIMIT_PCT", "CPI_LOW", "CPI_HIGH",
           "BRANCH_LOW", "BRANCH_HIGH", "EXCEPTION_CYCLES_LOW", "EXCEPTION_CYCLES_HIGH",
           "Tm4c1294", "stack_usage", "memory", "step_counts", "step_cycles", "cycles", "compute",
           "misses", "require", "boot_clock"]

TARGET_OBJDUMP = "arm-none-eabi-objdump"

#: ARMv7-M exception frame with an active FP context: R0-R3, R12, LR, PC,
#: xPSR, S0-S15, FPSCR and a reserved word (26 words), plus the 4-byte
#: alignment pad the core may insert (ARMv7-M ARM, B1.5.7).
EXCEPTION_FRAME_BYTES = 26 * 4 + 4
#: Share of the period the step may take, by the conservative estimate
#: (ours: half, since the cycle figures are estimates, not measurements).
LOAD_LIMIT_PCT = 50.0
# ------------------------------------------------------------------ stack

_SU_LINE = re.compile(r"^(?P<loc>.*):(?P<name>[^:\s]+)\t(?P<bytes>\d+)\t(?P<qual>\S+)\s*$")
_INSN = re.compile(r"^\s*(?P<addr>[0-9a-f]+):\s+(?P<mn>[a-z][\w.]*)\s*(?P<ops>.*)$")
_TARGET = re.compile(r"^(?P<addr>[0-9a-f]+)\s+<(?P<sym>[^>+]+)(?:\+0x(?P<off>[0-9a-f]+))?>")
_REGLIST = re.compile(r"\{([^}]*)\}")
_COND = ("eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls",
         "ge", "lt", "gt", "le", "al")


def _read_su(obj_dir):
    """Frame sizes from every ``.su`` under ``obj_dir``: name -> bytes."""
    frames = {}
    for root, _, files in os.walk(obj_dir):
        for name in sorted(files):
            if not name.endswith(".su"):
                continue
            with open(os.path.join(root, name), encoding="utf-8") as fh:
                for line in fh:
                    m = _SU_LINE.match(line)
                    if not m:
                        continue
                    qual = m.group("qual")
                    if "dynamic" in qual and "bounded" not in qual:
                        raise BudgetError(f"{m.group('name')} ({m.group('loc')}) has a "
                                          f"dynamic stack frame ({qual}): no bound")
                    fn = m.group("name")
                    frames[fn] = max(frames.get(fn, 0), int(m.group("bytes")))
    return frames


def _elf_functions(elf):
    from elftools.elf.elffile import ELFFile
    funcs = {}
    with open(elf, "rb") as fh:
        ef = ELFFile(fh)
        for sym in ef.get_section_by_name(".symtab").iter_symbols():
            if sym["st_info"]["type"] == "STT_FUNC" and sym["st_size"] > 0:
                funcs[sym.name] = (sym["st_value"] & ~1, sym["st_size"])
        vec = ef.get_section_by_name(".isr_vector")
        words = np.frombuffer(vec.data(), dtype="<u4") if vec is not None else np.zeros(0)
    return funcs, [int(w) & ~1 for w in words]


def _disassemble(elf, cwd):
    """Instructions per function: name -> [(addr, mnemonic, operands)]."""
    out = build.run([TARGET_OBJDUMP, "-d", "--no-show-raw-insn", elf], cwd)
    by_addr = []
    for line in out.splitlines():
        m = _INSN.match(line)
        if m:
            by_addr.append((int(m.group("addr"), 16), m.group("mn"), m.group("ops").strip()))
    return by_addr


def _prologue_bytes(insns):
    """Stack bytes a function without a ``.su`` entry reserves (sum of
    every push/vpush/stmdb sp!/sub sp,#imm in it: an upper bound)."""
    total = 0
    for _, mn, ops in insns:
        base = mn.split(".")[0]
        if base == "push" or (base == "stmdb" and ops.startswith("sp!")):
            regs = _REGLIST.search(ops)
            total += 4 * _count_regs(regs.group(1)) if regs else 0
        elif base == "vpush":
            regs = _REGLIST.search(ops)
            n = _count_regs(regs.group(1)) if regs else 0
            total += (8 if "d" in regs.group(1) else 4) * n
        elif base in ("sub", "subw") and re.match(r"sp,\s*(sp,\s*)?#", ops):
            total += int(re.search(r"#(\d+)", ops).group(1))
        elif base in ("sub", "subw") and re.match(r"sp,\s*(sp,\s*)?r\d", ops):
            raise BudgetError(f"dynamic stack adjustment '{mn} {ops}'")
        elif base in ("str", "strd") and ops.endswith("]!") and "[sp, #-" in ops:
            total += int(re.search(r"#-(\d+)", ops).group(1))
    return total


def _count_regs(text):
    n = 0
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            n += int(re.sub(r"\D", "", b)) - int(re.sub(r"\D", "", a)) + 1
        elif part:
            n += 1
    return n


def _call_graph(funcs, insns):
    """Direct calls and tail calls between functions; indirect calls."""
    starts = sorted((a, n) for n, (a, _) in funcs.items())
    bounds = {n: (a, a + s) for n, (a, s) in funcs.items()}
    body = {n: [] for n in funcs}
    idx = 0
    for addr, mn, ops in insns:
        while idx + 1 < len(starts) and starts[idx + 1][0] <= addr:
            idx += 1
        if not starts or addr < starts[idx][0]:
            continue
        name = starts[idx][1]
        lo, hi = bounds[name]
        if lo <= addr < hi:
            body[name].append((addr, mn, ops))
    by_start = {a: n for a, n in starts}
    edges, indirect = {n: set() for n in funcs}, {n: [] for n in funcs}
    for name, code in body.items():
        lo, hi = bounds[name]
        for addr, mn, ops in code:
            base = mn.split(".")[0]
            if base in ("bl", "blx") or (base == "b" or (base.startswith("b") and base[1:] in _COND)):
                m = _TARGET.match(ops)
                if m:
                    tgt = int(m.group("addr"), 16)
                    if base in ("bl", "blx") and tgt == lo:
                        edges[name].add(name)  # calls itself: recursion
                        continue
                    if lo <= tgt < hi:
                        continue  # a branch inside the function
                    if tgt in by_start:
                        edges[name].add(by_start[tgt])
                    else:
                        raise BudgetError(f"{name} branches to {ops} (not a function entry)")
                elif base == "blx":
                    indirect[name].append(f"{mn} {ops}")
            elif base == "bx" and ops != "lr":
                indirect[name].append(f"{mn} {ops}")
            elif base in ("mov", "ldr") and re.match(r"pc\b", ops) \
                    and not re.match(r"pc,\s*\[sp\]", ops):  # ldr pc, [sp], #4 = return
                indirect[name].append(f"{mn} {ops}")
    return body, edges, indirect


def stack_usage(out_dir, prefix):
    """Worst-case stack depth of the firmware image.

    Parameters
    ----------
    out_dir : str
        An ``emit`` output with ``firmware/<prefix>.elf`` and the ``.su``
        files in ``firmware/obj``.
    prefix : str

    Returns
    -------
    dict
        ``stack_bytes`` (thread + nested exception levels), ``levels``
        (name -> {"root", "bytes", "path"}), ``frames_from_disassembly``
        (functions without a ``.su`` entry and the bytes read from their
        prologue).

    Raises
    ------
    BudgetError
        Recursion (names the cycle), an indirect call or a dynamic frame in
        a function reachable from a vector.
    """
    fw = os.path.join(out_dir, "firmware")
    elf = f"{prefix}.elf"
    frames = _read_su(os.path.join(fw, "obj"))
    funcs, vectors = _elf_functions(os.path.join(fw, elf))
    insns = _disassemble(elf, fw)
    body, edges, indirect = _call_graph(funcs, insns)
    by_start = {a: n for n, (a, _) in funcs.items()}
    estimated = {}

    def frame(name):
        if name in frames:
            return frames[name]
        base = name.split(".")[0]
        if base in frames and base != name:
            return frames[base]
        if name not in estimated:
            estimated[name] = _prologue_bytes(body[name])
        return estimated[name]

    memo = {}

    def depth(name, path):
        if name in path:
            cycle = path[path.index(name):] + [name]
            raise BudgetError("recursion in the call graph: " + " -> ".join(cycle))
        if indirect[name]:
            raise BudgetError(f"{name} makes an indirect call ({indirect[name][0]}): "
                              "the stack cannot be bounded")
        if name in memo:
            return memo[name]
        best, best_path = 0, []
        for callee in sorted(edges[name]):
            d, p = depth(callee, path + [name])
            if d > best:
                best, best_path = d, p
        memo[name] = (frame(name) + best, [name] + best_path)
        return memo[name]

    def root(index, what):
        if index >= len(vectors) or vectors[index] == 0 or vectors[index] not in by_start:
            return dict(root=None, bytes=0, path=[])
        name = by_start[vectors[index]]
        d, p = depth(name, [])
        return dict(root=name, bytes=d, path=p, what=what)

    thread = root(1, "reset handler and main")
    # Priority 0 (SysTick and the other configurable exceptions, which
    # cannot preempt each other at equal priority): the deepest of them.
    prio0 = max((root(i, "priority 0") for i in (11, 12, 14, 15)), key=lambda r: r["bytes"])
    hard = root(3, "HardFault")
    nmi = root(2, "NMI")
    levels = dict(thread=thread, priority0=prio0, hardfault=hard, nmi=nmi)
    total = thread["bytes"] + sum(
        lv["bytes"] + EXCEPTION_FRAME_BYTES for lv in (prio0, hard, nmi) if lv["root"])
    return dict(stack_bytes=int(total), levels=levels,
                exception_frame_bytes=EXCEPTION_FRAME_BYTES,
                frames_from_disassembly=dict(sorted(estimated.items())))


# ----------------------------------------------------------------- memory

def memory(out_dir, prefix, stack_bytes):
    """Flash and SRAM of the image (see the module docstring).

    Returns
    -------
    dict
        ``flash_bytes``, ``sram_bytes`` (static + ``stack_bytes``),
        ``sram_static_bytes``, ``stack_reserve_bytes``, ``largest_objects``.
    """
    from elftools.elf.elffile import ELFFile
    fw = os.path.join(out_dir, "firmware")
    elf = f"{prefix}.elf"
    size = build.size_berkeley([elf], fw)[elf]
    reserve, objects = 0, []
    with open(os.path.join(fw, elf), "rb") as fh:
        ef = ELFFile(fh)
        sec = ef.get_section_by_name(".stack_reserve")
        reserve = int(sec["sh_size"]) if sec is not None else 0
        names = [s.name for s in ef.iter_sections()]
        for sym in ef.get_section_by_name(".symtab").iter_symbols():
            if sym["st_info"]["type"] == "STT_OBJECT" and sym["st_size"] > 0:
                shndx = sym["st_shndx"]
                where = names[shndx] if isinstance(shndx, int) and shndx < len(names) else "?"
                objects.append(dict(name=sym.name, bytes=int(sym["st_size"]), section=where))
    objects.sort(key=lambda o: (-o["bytes"], o["name"]))
    static = size["data"] + size["bss"] - reserve
    return dict(flash_bytes=size["text"] + size["data"], sram_static_bytes=static,
                sram_bytes=static + int(stack_bytes), stack_reserve_bytes=reserve,
                largest_objects=objects[:5])


# ------------------------------------------------------------- emulation

# The emulated TM4C1294 lives in codegen.emulator (firmware in the loop runs the same model).
_FLASH = FLASH
_SRAM = SRAM


def boot_clock(elf):
    """Boot ``elf`` in :class:`Tm4c1294` and report the clock it reached.

    Returns
    -------
    dict
        :meth:`Tm4c1294.boot`'s result plus ``ok`` (the loop started, no
        timing violation, ``sysclk_hz == render.CPU_HZ``, the written and
        the effective MEMTIM0 both the plan's) and ``plan``
        (:func:`codegen.render.clock_plan`).
    """
    emu = Tm4c1294(elf)
    res = emu.boot()
    plan = render.clock_plan()
    res["plan"] = plan
    res["ok"] = bool(res["loop_started"] and not res["violations"]
                     and res["sysclk_hz"] == render.CPU_HZ
                     and res["memtim_effective"] == plan["memtim0"])
    return res


# ----------------------------------------------------------------- cycles

def step_counts(out_dir, prefix, samples):
    """Instructions, taken branches and model cycles (:mod:`codegen.cycles`) of the worst loop step.

    With a board layer (the image has ``<prefix>_fw_step``) each sample is
    a vector of raw ADC counts, one per joint, fed through the modelled
    ADC0 to ``<prefix>_loop_step``. Without one each sample is ``(x, r)``:
    ``<prefix>_step`` runs on it and the loop's own cost (hooks, overrun
    check) is ``<prefix>_loop_step`` minus ``<prefix>_step`` at x = r = 0.

    Parameters
    ----------
    out_dir, prefix : str
    samples : iterable
        At least one sample.

    Returns
    -------
    dict
        Of the worst sample by :class:`codegen.cycles.CycleModel`:
        ``instructions``, ``branches`` (taken, from the emulator's clock),
        ``cycles`` (with the flash wait states) and ``cycles_0ws``; and
        ``samples``.
    """
    from .cycles import CycleModel

    elf = os.path.join(out_dir, "firmware", f"{prefix}.elf")
    emu = Tm4c1294(elf)
    boot = emu.boot()
    if not boot["loop_started"]:
        raise BudgetError(f"{prefix}.elf: the loop did not start in emulation "
                          f"({boot['violations']})")
    samples = list(samples)
    if not samples:
        raise ValueError("step_counts needs at least one sample")
    # the emulator's unicorn instance (codegen.emulator keeps it private; same package)
    model = CycleModel(emu._mu, elf)

    def run(name, *args):
        _, n, b = emu.call(name, *args)
        c = model.take()
        return np.array([n, b, c.get("cycles", 0), c.get("cycles_0ws", 0)], dtype=np.int64)

    loop = f"{prefix}_loop_step"
    worst = None
    if f"{prefix}_fw_step" in emu.symbols:
        for counts in samples:
            emu.adc_counts = [int(c) for c in counts]
            worst = _worse(worst, run(loop))
    else:
        step = f"{prefix}_step"
        state, x, r, u = (emu.symbols[f"{prefix}_{k}"][0] for k in ("state", "x", "r", "u"))
        overhead = run(loop) - run(step, state, x, r, u)
        for xs, rs in samples:
            if len(xs):
                emu.write_floats(f"{prefix}_x", xs)
            if len(rs):
                emu.write_floats(f"{prefix}_r", rs)
            worst = _worse(worst, np.maximum(run(step, state, x, r, u) + overhead, 0))
    return dict(instructions=int(worst[0]), branches=int(worst[1]), cycles=int(worst[2]),
                cycles_0ws=int(worst[3]), samples=len(samples))


def telemetry_counts(out_dir, prefix, sample):
    """Cycles of the telemetry thread's worst wake-up (:mod:`codegen.telemetry`): a frame built and the FIFO fed.

    The image boots, runs one loop step on ``sample`` (a frame's step: the
    handler's snapshot is part of ``cycles_per_step``), then its thread's
    ``<prefix>_telemetry_poll`` once, which builds the frame (certificate
    margin, CRC) into the ring and writes the first 16 bytes into UART0's FIFO.
    None when the image sends no telemetry.

    Returns
    -------
    dict or None
        ``cycles`` (with the flash wait states), ``cycles_0ws``, ``instructions``.
    """
    from .cycles import CycleModel

    elf = os.path.join(out_dir, "firmware", f"{prefix}.elf")
    emu = Tm4c1294(elf)
    if f"{prefix}_telemetry_poll" not in emu.symbols:
        return None
    if not emu.boot()["loop_started"]:
        raise BudgetError(f"{prefix}.elf: the loop did not start in emulation")
    model = CycleModel(emu._mu, elf)
    emu.adc_counts = [int(c) for c in sample]
    emu.call(f"{prefix}_loop_step")
    model.take()
    _, n, _ = emu.call(f"{prefix}_telemetry_poll")
    c = model.take()
    return dict(cycles=int(c.get("cycles", 0)), cycles_0ws=int(c.get("cycles_0ws", 0)), instructions=int(n),
                bytes_to_uart=len(emu.uart0.sent))


def _worse(a, b):
    """The costlier of two (instructions, branches, cycles, cycles_0ws) by the model's cycles."""
    if a is None or b[2] > a[2]:
        return b
    return a


def cycles(instructions, branches, *, adc_channels=0, cpu_hz=render.CPU_HZ):
    """The emulator's instruction-clock bound of a step of ``instructions`` and ``branches`` (module docstring).

    Returns
    -------
    dict
        ``cycles_low``, ``cycles_high``, ``adc_wait_cycles``,
        ``flash_wait_states`` and the model constants.
    """
    ws = render.clock_plan(cpu_hz)["flash_wait_states"]
    adc = round(adc_channels * render.ADC_SAMPLE_S * cpu_hz)
    low = instructions * CPI_LOW + branches * BRANCH_LOW + EXCEPTION_CYCLES_LOW + adc
    high = instructions * CPI_HIGH + branches * (BRANCH_HIGH + ws) + EXCEPTION_CYCLES_HIGH + adc
    return dict(cycles_low=math.ceil(low), cycles_high=math.ceil(high),
                adc_wait_cycles=adc, flash_wait_states=ws,
                model=(f"low = N*{CPI_LOW} + B*{BRANCH_LOW}; high = N*{CPI_HIGH} + "
                       f"B*({BRANCH_HIGH}+{ws} wait states); + exception entry/exit "
                       f"({EXCEPTION_CYCLES_LOW}..{EXCEPTION_CYCLES_HIGH}) + ADC "
                       f"conversions ({adc_channels} x {render.ADC_SAMPLE_S * 1e6:g} us); "
                       f"N instructions, B taken branches (unicorn)"))


def step_cycles(counts, *, adc_channels=0, cpu_hz=render.CPU_HZ):
    """Cycles of one loop step by the one model (:mod:`codegen.cycles`), as the budget states them.

    Parameters
    ----------
    counts : dict
        :func:`step_counts`' result (``cycles``, ``cycles_0ws``).
    adc_channels : int
        Conversions the step waits for (0 without a board).

    Returns
    -------
    dict
        ``cycles_high``: the model's cycles with the flash wait states, plus
        the exception entry and return with lazy FP stacking
        (EXCEPTION_CYCLES_HIGH) and the ADC conversions; ``cycles_low``: the
        model at 0 wait states with the plain entry and return
        (EXCEPTION_CYCLES_LOW); ``adc_wait_cycles``, ``flash_wait_states``,
        ``model`` (the statement).
    """
    ws = render.clock_plan(cpu_hz)["flash_wait_states"]
    adc = round(adc_channels * render.ADC_SAMPLE_S * cpu_hz)
    high = counts["cycles"] + EXCEPTION_CYCLES_HIGH + adc
    low = counts["cycles_0ws"] + EXCEPTION_CYCLES_LOW + adc
    return dict(cycles_low=int(low), cycles_high=int(high), adc_wait_cycles=adc, flash_wait_states=ws,
                model=(f"codegen.cycles (per-instruction costs of the Cortex-M4 TRM, {ws} flash wait "
                       f"states behind the prefetch buffers at {cpu_hz / 1e6:g} MHz; the one model of "
                       f"make bench) on the worst sample, + exception entry/exit "
                       f"({EXCEPTION_CYCLES_LOW}..{EXCEPTION_CYCLES_HIGH}) + ADC conversions "
                       f"({adc_channels} x {render.ADC_SAMPLE_S * 1e6:g} us); low: 0 wait states"))


# ----------------------------------------------------------------- budget

def compute(out_dir, prefix, *, samples):
    """Every budget of a built image, with its limits.

    Parameters
    ----------
    out_dir : str
        ``emit`` output (``manifest.json``, ``firmware/<prefix>.elf``,
        ``firmware/obj/*.su``).
    prefix : str
    samples : iterable
        Step inputs for the cycle count (see :func:`step_counts`).

    Returns
    -------
    dict
        ``stack_bytes``, ``flash_bytes``, ``sram_bytes``, ``cycles_per_step``,
        ``load_pct`` and ``limits`` (the same keys), plus the details:
        ``cycles_per_step_low``, ``instructions_per_step``,
        ``branches_per_step``, ``period_cycles``, ``cycle_model``, ``stack``
        (levels, paths), ``memory`` (static SRAM, largest objects).
    """
    if shutil.which(TARGET_OBJDUMP) is None:
        raise FileNotFoundError(f"{TARGET_OBJDUMP} is needed for the stack budget")
    with open(os.path.join(out_dir, "manifest.json"), encoding="utf-8") as fh:
        man = json.load(fh)
    period_cycles = int(man["systick"]["cycles"])
    stack = stack_usage(out_dir, prefix)
    mem = memory(out_dir, prefix, stack["stack_bytes"])
    samples = list(samples)
    counts = step_counts(out_dir, prefix, samples)
    tele = telemetry_counts(out_dir, prefix, samples[0])
    nq_adc = _adc_channels(out_dir, prefix)
    cyc = step_cycles(counts, adc_channels=nq_adc)
    limits = dict(stack_bytes=render.STACK_BYTES,
                  flash_bytes=_FLASH[1], sram_bytes=_SRAM[1], load_pct=LOAD_LIMIT_PCT,
                  cycles_per_step=int(period_cycles * LOAD_LIMIT_PCT / 100.0))
    extra = {}
    if tele is not None:
        # the thread's wake-up runs after the handler returns, in the same period: both fit in it
        busy = cyc["cycles_high"] + tele["cycles"] + EXCEPTION_CYCLES_HIGH
        extra["telemetry"] = dict(
            tele, handler="the snapshot of a frame's step is in cycles_per_step (the handler, after the outputs)",
            thread="a wake-up that builds a frame and feeds the FIFO; it never delays the step (the handler "
                   "preempts it)",
            period_load_pct=round(100.0 * busy / period_cycles, 3))
        extra["telemetry_load_pct"] = extra["telemetry"]["period_load_pct"]
        limits["telemetry_load_pct"] = 100.0
    return dict(**extra,
        stack_bytes=stack["stack_bytes"], flash_bytes=mem["flash_bytes"],
        sram_bytes=mem["sram_bytes"], cycles_per_step=cyc["cycles_high"],
        load_pct=round(100.0 * cyc["cycles_high"] / period_cycles, 3),
        limits=limits,
        cycles_per_step_low=cyc["cycles_low"],
        load_pct_low=round(100.0 * cyc["cycles_low"] / period_cycles, 3),
        instructions_per_step=counts["instructions"], branches_per_step=counts["branches"],
        period_cycles=period_cycles, cpu_hz=render.CPU_HZ,
        flash_wait_states=cyc["flash_wait_states"], cycle_model=cyc["model"],
        stack=stack, memory=mem)


def _adc_channels(out_dir, prefix):
    """Joints the I/O layer converts each step (0 without a board layer)."""
    path = os.path.join(out_dir, "firmware", f"{prefix}_io.h")
    if not os.path.exists(path):
        return 0
    with open(path, encoding="ascii") as fh:
        m = re.search(rf"#define {prefix.upper()}_IO_NQ (\d+)", fh.read())
    return int(m.group(1)) if m else 0


def misses(budget):
    """Budgets above their limit, each with the excess.

    Returns
    -------
    list of str
        e.g. ``"stack_bytes 9000 > 8192 (by 808 bytes, 9.9 %)"``; empty if
        every budget is met.
    """
    units = dict(stack_bytes="bytes", flash_bytes="bytes", sram_bytes="bytes",
                 cycles_per_step="cycles", load_pct="% of the period",
                 telemetry_load_pct="% of the period (step, then the telemetry thread's frame)")
    out = []
    for key, unit in units.items():
        if key not in budget:
            continue
        val, lim = budget[key], budget["limits"][key]
        if val > lim:
            share = f", {100.0 * (val - lim) / lim:.1f} %" if lim > 0 else ""
            out.append(f"{key} {val:g} > {lim:g} (by {val - lim:g} {unit}{share})")
    return out


def require(budget, what="firmware"):
    """Raise :class:`BudgetError` naming every missed budget and by how much."""
    missed = misses(budget)
    if missed:
        raise BudgetError(f"{what} misses its budget: " + "; ".join(missed))
    return budget
