"""Processor-in-the-loop: run the target ELF's controller in unicorn.

The linked firmware ELF (the one that ships) is loaded section by section
into an emulated Cortex-M4 (``UC_MODE_THUMB | UC_MODE_MCLASS``, CPU model
set before any memory is mapped) with the TM4C129 memory map, and
``<prefix>_init`` / ``<prefix>_step`` are called directly: arguments in
r0-r3, SP at the top of SRAM, LR at a return address in unused flash where
emulation stops. Loading ``.data`` at its run address stands in for the
reset handler's copy; fresh SRAM is zero, so ``.bss`` is too.

Caveats (TOOLCHAIN-FACTS.md): unicorn's code hook skips condition-failed
instructions inside IT blocks (a few per call), so instruction counts are
a close lower bound, not exact; cycles are not modelled; CPACR is not
modelled, so a missing FPU enable is not caught here.
"""

import json

import numpy as np

from .host import as_float32

__all__ = ["PilController", "FLASH_BASE", "FLASH_SIZE", "SRAM_BASE", "SRAM_SIZE"]

FLASH_BASE, FLASH_SIZE = 0x00000000, 1024 * 1024
SRAM_BASE, SRAM_SIZE = 0x20000000, 256 * 1024
#: Return address for calls: the last halfword of flash (must be unused).
_RETURN = FLASH_BASE + FLASH_SIZE - 16
#: Scratch for the state struct and the x, r, u arrays (below the stack).
_SCRATCH = SRAM_BASE + SRAM_SIZE - 64 * 1024
_STACK_TOP = SRAM_BASE + SRAM_SIZE


class PilController:
    """The target build of a controller, executed instruction by instruction.

    Parameters
    ----------
    artifacts : codegen.Artifacts
        With a ``target_elf`` (raises ``ValueError`` without one).
    max_instructions : int
        Abort a call that runs longer (a runaway step).

    Attributes
    ----------
    nx, nr, nz, nu : int
    last_instructions : int or None
        Instructions executed by the latest call while ``count_instructions``
        is on (see module caveats); None while it is off.
    count_instructions : bool
        Count each call's instructions (a Python hook per instruction: about
        ten times slower). Off, a runaway step is still stopped after
        ``max_instructions`` (unicorn's own instruction limit).
    """

    def __init__(self, artifacts, *, max_instructions=1_000_000):
        import unicorn as uc
        import unicorn.arm_const as arm
        from elftools.elf.elffile import ELFFile

        if artifacts.target_elf is None:
            raise ValueError("PIL needs a target ELF; the target build was skipped "
                             "(see manifest.json 'target')")
        with open(artifacts.manifest, encoding="utf-8") as fh:
            man = json.load(fh)
        p = man["prefix"]
        self.nx, self.nr, self.nz, self.nu = (int(man[k]) for k in ("nx", "nr", "nz", "nu"))
        self._uc_mod, self._arm = uc, arm
        self._max = int(max_instructions)
        self.last_instructions = 0

        mu = uc.Uc(uc.UC_ARCH_ARM, uc.UC_MODE_THUMB | uc.UC_MODE_MCLASS)
        mu.ctl_set_cpu_model(arm.UC_CPU_ARM_CORTEX_M4)
        mu.mem_map(FLASH_BASE, FLASH_SIZE, uc.UC_PROT_READ | uc.UC_PROT_EXEC)
        mu.mem_map(SRAM_BASE, SRAM_SIZE, uc.UC_PROT_ALL)
        syms = {}
        top = SRAM_BASE
        with open(artifacts.target_elf, "rb") as fh:
            elf = ELFFile(fh)
            for sec in elf.iter_sections():
                if not sec["sh_flags"] & 0x2 or sec["sh_size"] == 0:  # SHF_ALLOC
                    continue
                addr = sec["sh_addr"]
                if SRAM_BASE <= addr < SRAM_BASE + SRAM_SIZE and \
                        sec.name != ".stack_reserve":
                    top = max(top, addr + sec["sh_size"])
                if sec["sh_type"] != "SHT_NOBITS":
                    mu.mem_write(addr, sec.data())
            for sym in elf.get_section_by_name(".symtab").iter_symbols():
                if sym["st_info"]["type"] == "STT_FUNC":
                    syms[sym.name] = sym["st_value"] & ~1
        if top > _SCRATCH:
            raise ValueError(f"data + bss end at {top:#x}, above the PIL scratch "
                             f"area at {_SCRATCH:#x}")
        for name in (f"{p}_init", f"{p}_step"):
            if name not in syms:
                raise ValueError(f"{artifacts.target_elf} has no function {name}")
        mu.mem_write(_RETURN, b"\x00\xbe" * 8)  # bkpt: never reached
        self._mu = mu
        self._init_addr = syms[f"{p}_init"]
        self._step_addr = syms[f"{p}_step"]
        self._count = 0
        self._hook = None
        self.count_instructions = True
        self._s = _SCRATCH
        self._x = self._s + 256
        self._r = self._x + 4 * max(self.nx, 1)
        self._u = self._r + 4 * max(self.nr, 1)
        self.reset()

    @property
    def emulator(self):
        """The ``unicorn.Uc`` that runs the image (e.g. for :class:`codegen.cycles.CycleModel`)."""
        return self._mu

    @property
    def count_instructions(self) -> bool:
        return self._hook is not None

    @count_instructions.setter
    def count_instructions(self, on: bool) -> None:
        if on and self._hook is None:
            self._hook = self._mu.hook_add(self._uc_mod.UC_HOOK_CODE, self._on_code)
        elif not on and self._hook is not None:
            self._mu.hook_del(self._hook)
            self._hook = None

    def _on_code(self, mu, address, size, user):
        self._count += 1
        if self._count > self._max:
            mu.emu_stop()

    def _call(self, addr, *args):
        arm = self._arm
        mu = self._mu
        for reg, val in zip((arm.UC_ARM_REG_R0, arm.UC_ARM_REG_R1,
                             arm.UC_ARM_REG_R2, arm.UC_ARM_REG_R3), args):
            mu.reg_write(reg, val)
        mu.reg_write(arm.UC_ARM_REG_SP, _STACK_TOP)
        mu.reg_write(arm.UC_ARM_REG_LR, _RETURN | 1)
        self._count = 0
        counting = self._hook is not None
        # without the hook, unicorn's own limit stops a runaway step
        mu.emu_start(addr | 1, _RETURN, count=0 if counting else self._max)
        if mu.reg_read(arm.UC_ARM_REG_PC) & ~1 != _RETURN:
            ran = f"{self._count} instructions" if counting else f"over {self._max} instructions"
            raise RuntimeError(f"PIL call at {addr:#x} did not return ({ran})")
        self.last_instructions = self._count if counting else None
        return mu.reg_read(arm.UC_ARM_REG_R0)

    def reset(self):
        """Set the internal state to z0 (``<prefix>_init`` on the target)."""
        self._call(self._init_addr, self._s)

    @property
    def z(self):
        """Copy of the internal state z as float64, shape (nz,)."""
        raw = self._mu.mem_read(self._s, 4 * self.nz)
        return np.frombuffer(bytes(raw), dtype="<f4").astype(np.float64)

    def _put(self, addr, v, n, name):
        a = as_float32(v, n, name)
        if n:
            self._mu.mem_write(addr, a.tobytes())

    def step(self, x, r):
        """One controller sample on the emulated target.

        Parameters
        ----------
        x : array_like, shape (nx,)
        r : array_like, shape (nr,)

        Returns
        -------
        u : numpy.ndarray, float64, shape (nu,)
        status : int
            As for :meth:`codegen.host.HostController.step`.
        """
        self._put(self._x, x, self.nx, "x")
        self._put(self._r, r, self.nr, "r")
        status = self._call(self._step_addr, self._s, self._x, self._r, self._u)
        raw = self._mu.mem_read(self._u, 4 * self.nu)
        return np.frombuffer(bytes(raw), dtype="<f4").astype(np.float64), int(status)
