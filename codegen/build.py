"""Stage 3: compile the generated C for the host and the target, and gate it.

All commands run with the build root as working directory and relative
paths, so no temporary path ends up in a flag, a binary or the manifest.
The compiler names are module attributes (``HOST_CC``, ``TARGET_CC``, ...)
resolved at call time, so a test can point them elsewhere.
"""

import functools
import os
import re
import shutil
import subprocess

from .errors import CodegenError
from .render import MATH_FUNCTIONS

__all__ = ["HOST_CC", "TARGET_CC", "TARGET_NM", "TARGET_SIZE", "TARGET_OBJCOPY", "WARN_FLAGS",
           "FP_FLAGS", "CASADI_FILE_FLAGS", "HOST_FLAGS", "TARGET_FLAGS", "TARGET_CONTROLLER_FLAGS",
           "TARGET_LDFLAGS", "TARGET_MISSING", "TARGET_LIBC_HEADERS", "TARGET_LIBC_PACKAGE", "flag_sets", "run",
           "target_toolchain_problem",
           "build_host", "build_target", "elf_symbols", "forbidden_symbols",
           "gate_symbols", "size_berkeley", "tool_version"]

HOST_CC = "gcc"
TARGET_CC = "arm-none-eabi-gcc"
TARGET_NM = "arm-none-eabi-nm"
TARGET_SIZE = "arm-none-eabi-size"
TARGET_OBJCOPY = "arm-none-eabi-objcopy"
TARGET_MISSING = ("skipped: arm-none-eabi-gcc not found; install with "
                  "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
#: the C library of the target (newlib, a package of its own on Debian): the headers of it the generated C and the
#: firmware include (stddef.h and stdint.h come with gcc itself), and the specs file the link names
#: (--specs=nano.specs)
TARGET_LIBC_PACKAGE = "libnewlib-arm-none-eabi"
TARGET_LIBC_HEADERS = ("math.h", "string.h")
TARGET_LIBC_SPECS = "nano.specs"
#: a header gcc itself ships: a compiler that cannot preprocess it is broken in another way than a missing newlib
TARGET_OWN_HEADER = "stddef.h"

#: The generated-C contract (DESIGN.md), on both compilers.
WARN_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
              "-Wdouble-promotion", "-Wfloat-conversion")
#: Float semantics, identical on host and target so the two builds agree
#: bit for bit: no FMA contraction (changes last bits), unsuffixed literals
#: are float (the CasADi file writes double literals), math functions do
#: not set errno (sqrtf becomes one instruction; errno is meaningless here).
FP_FLAGS = ("-ffp-contract=off", "-fsingle-precision-constant", "-fno-math-errno")
#: Relaxed for the CasADi-generated file only: its fixed calling
#: convention f(arg, res, iw, w, mem) leaves iw, w and mem unused in
#: straight-line SX code, and -Wextra then reports -Wunused-parameter. No
#: other warning is relaxed; -pedantic and -Wfloat-conversion pass as they
#: are once the forced include maps the double libm calls to float.
CASADI_FILE_FLAGS = ("-Wno-unused-parameter",)
HOST_FLAGS = ("-O2", "-fPIC")
#: -fstack-usage writes <object>.su beside each object (the frame of every
#: function), read by codegen.budget for the worst-case stack depth.
TARGET_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                "-mfloat-abi=hard", "-O2", "-ffunction-sections",
                "-fdata-sections", "-fstack-usage")
#: For the controller's objects (law, certificate, wrapper) only:
#: -mslow-flash-data writes constants as MOVW/MOVT instead of literal-pool
#: loads, which on the TM4C129 wait 5 cycles each (a data read from flash;
#: codegen.cycles); measured with make bench: 2059 -> 1975 cycles per step on
#: biped6_blf, one sincos 71 -> 66. Code generation only, no change of
#: arithmetic. The firmware (startup, main, board) keeps its literal pools:
#: it runs once or is not on the step's path.
TARGET_CONTROLLER_FLAGS = ("-mslow-flash-data",)
TARGET_LDFLAGS = ("-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections")


def flag_sets(prefix):
    """Every flag used, by role, for the manifest and the digest.

    Parameters
    ----------
    prefix : str

    Returns
    -------
    dict of str -> list of str
    """
    inc = ["-Ic", "-include", f"c/{prefix}_f32.h"]
    return {
        "warnings": list(WARN_FLAGS),
        "fp": list(FP_FLAGS),
        "include": inc,
        "casadi_file_only": list(CASADI_FILE_FLAGS),
        "host_cc": list(HOST_FLAGS),
        "host_ld": ["-shared", "-lm"],
        "target_cc": list(TARGET_FLAGS),
        "target_controller_only": list(TARGET_CONTROLLER_FLAGS),
        "target_ld": list(TARGET_LDFLAGS) + ["-T", f"firmware/{prefix}_tm4c129.ld",
                                             f"-Wl,-Map=firmware/{prefix}.map", "-lm"],
    }


def run(cmd, cwd):
    """Run ``cmd`` in ``cwd``; raise :class:`CodegenError` on failure.

    Returns
    -------
    str
        The command's stdout.
    """
    try:
        proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    except OSError as exc:
        raise CodegenError(f"cannot run {cmd[0]!r}: {exc}") from exc
    if proc.returncode != 0:
        raise CodegenError(f"command failed (exit {proc.returncode}): "
                           f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    return proc.stdout


def target_toolchain_problem():
    """Why this machine cannot build the target image, before anything is compiled: the skip's message, or None.

    The cross compiler must be there (:data:`TARGET_MISSING`), and so must its C library: a gcc-arm-none-eabi
    without newlib compiles nothing of ours (``fatal error: math.h: No such file or directory``), so the headers
    the generated C includes are preprocessed with the target's flags and the link's specs file is looked up
    first; either missing names the package that has them.
    """
    path = shutil.which(TARGET_CC)
    if path is None:
        return TARGET_MISSING
    return _libc_problem(path, os.stat(path).st_mtime_ns)


@functools.lru_cache(maxsize=8)
def _libc_problem(path, _mtime):
    """:func:`target_toolchain_problem` for the compiler at ``path`` (cached by its path and modification time)."""
    arch = [f for f in TARGET_FLAGS if f.startswith("-m")]
    name = TARGET_CC if path == TARGET_CC else f"{TARGET_CC} ({path})"

    def has(header):
        return subprocess.run([path, *arch, "-E", "-x", "c", "-", "-o", os.devnull], input=f"#include <{header}>\n",
                              capture_output=True, text=True).returncode == 0

    try:
        if not has(TARGET_OWN_HEADER):  # not a compiler missing its C library: its own error says what it is
            return None
        absent = [h for h in TARGET_LIBC_HEADERS if not has(h)]  # one at a time: cpp stops at the first it misses
        spec = subprocess.run([path, *arch, f"-print-file-name={TARGET_LIBC_SPECS}"], capture_output=True, text=True)
    except OSError:  # it cannot run: building says so with the command
        return None
    where = spec.stdout.strip()
    if spec.returncode != 0 or not (os.path.isabs(where) and os.path.isfile(where)):
        absent.append(TARGET_LIBC_SPECS)
    if not absent:
        return None
    return (f"skipped: {name} has no C library for the target ({', '.join(absent)} not found); install newlib with "
            f"apt-get install {TARGET_LIBC_PACKAGE}")


def tool_version(tool):
    """First line of ``tool --version``, or None if it cannot run."""
    path = shutil.which(tool)
    if path is None:
        return None
    proc = subprocess.run([path, "--version"], capture_output=True, text=True)
    return proc.stdout.splitlines()[0] if proc.stdout else None


def _compile(cc, flags, src, obj, casadi_file, root):
    cmd = [cc] + flags + (list(CASADI_FILE_FLAGS) if casadi_file else []) \
        + ["-c", src, "-o", obj]
    run(cmd, root)


def build_host(root, prefix, sources):
    """Compile ``sources`` with gcc into ``host/lib<prefix>.so``.

    Parameters
    ----------
    root : str
        Build root (contains ``c/``).
    prefix : str
    sources : list of (str, bool)
        Paths relative to ``root`` and whether each is the CasADi file.

    Returns
    -------
    str
        Relative path of the shared library.
    """
    fl = flag_sets(prefix)
    cflags = fl["warnings"] + fl["fp"] + fl["include"] + fl["host_cc"]
    os.makedirs(os.path.join(root, "host", "obj"), exist_ok=True)
    objs = []
    for src, is_casadi in sources:
        obj = f"host/obj/{os.path.splitext(os.path.basename(src))[0]}.o"
        _compile(HOST_CC, cflags, src, obj, is_casadi, root)
        objs.append(obj)
    lib = f"host/lib{prefix}.so"
    run([HOST_CC] + fl["host_cc"] + ["-shared", "-o", lib] + objs + ["-lm"], root)
    return lib


def build_target(root, prefix, controller_sources, firmware_sources, *,
                 defines=(), name=None):
    """Compile and link the target ELF with arm-none-eabi-gcc.

    Parameters
    ----------
    root : str
    prefix : str
    controller_sources, firmware_sources : list of (str, bool)
        As for :func:`build_host`; the controller objects are sized apart.
    defines : sequence of str
        Extra ``-D`` flags (test variants only, e.g. the QEMU smoke build).
    name : str, optional
        ELF base name, default ``prefix``.

    Returns
    -------
    dict
        ``elf`` and ``bin`` (the raw flash image from address 0), relative
        paths; ``controller_objects`` (relative paths). Every object has its
        ``.su`` (``-fstack-usage``) beside it.
    """
    fl = flag_sets(prefix)
    cflags = fl["warnings"] + fl["fp"] + fl["include"] + fl["target_cc"] + list(defines)
    name = name or prefix
    objdir = "obj" if name == prefix else f"obj-{name}"
    os.makedirs(os.path.join(root, "firmware", objdir), exist_ok=True)
    ctrl_objs, objs = [], []
    for group, sources in (("ctrl", controller_sources), ("fw", firmware_sources)):
        for src, is_casadi in sources:
            obj = f"firmware/{objdir}/{os.path.splitext(os.path.basename(src))[0]}.o"
            extra = list(fl["target_controller_only"]) if group == "ctrl" else []
            _compile(TARGET_CC, cflags + extra, src, obj, is_casadi, root)
            objs.append(obj)
            if group == "ctrl":
                ctrl_objs.append(obj)
    elf = f"firmware/{name}.elf"
    ld = [f if not f.startswith("-Wl,-Map=") else f"-Wl,-Map=firmware/{name}.map"
          for f in fl["target_ld"]]
    run([TARGET_CC] + fl["target_cc"] + ["-o", elf] + objs + ld, root)
    # The raw image from address 0 for flashers that take a binary
    # (lm4flash); loadable sections only, so .bss and the stack are not in it.
    image = f"firmware/{name}.bin"
    run([TARGET_OBJCOPY, "-O", "binary", elf, image], root)
    return dict(elf=elf, bin=image, controller_objects=ctrl_objs)


def elf_symbols(path, cwd=None):
    """Names of all symbols (defined and undefined) in an object or ELF."""
    out = run([TARGET_NM, path], cwd or os.getcwd())
    names = set()
    for line in out.splitlines():
        parts = line.split()
        if parts and not line.endswith(":"):
            names.add(parts[-1])
    return names


_DOUBLE_LIBM = frozenset(n for n, _ in MATH_FUNCTIONS) | frozenset(
    "sincos ldexp frexp modf scalbn scalbln nearbyint rint lrint llrint "
    "lround llround ilogb logb nextafter nexttoward remquo fma nan".split())
_LIBGCC_DOUBLE = re.compile(
    r"__(?:(?:add|sub|mul|div|neg|eq|ne|lt|le|gt|ge|unord|cmp)df[23]"
    r"|extendsfdf2|truncdfsf2|fix(?:uns)?df[sdt]i|float(?:un)?[sdt]idf)\Z")
_IMPL_PREFIX = re.compile(r"(__ieee754_|__kernel_|__math_)(\w+)\Z")
_HEAP = frozenset("malloc free calloc realloc _malloc_r _free_r _calloc_r "
                  "_realloc_r _sbrk _sbrk_r".split())


def forbidden_symbols(names):
    """Split symbol names into double-precision and heap offenders.

    Parameters
    ----------
    names : iterable of str

    Returns
    -------
    (list of str, list of str)
        Sorted double-precision symbols (``__aeabi_d*``, ``__aeabi_*2d``,
        libgcc ``*df*`` helpers, double libm and its ``__ieee754_`` /
        ``__kernel_`` / ``__math_`` internals) and heap symbols.
    """
    double, heap = [], []
    for n in names:
        m = _IMPL_PREFIX.match(n)
        if (n.startswith("__aeabi_d") or re.fullmatch(r"__aeabi_\w+2d", n)
                or _LIBGCC_DOUBLE.match(n) or n in _DOUBLE_LIBM
                or (m and not m.group(2).endswith("f"))):
            double.append(n)
        if n in _HEAP:
            heap.append(n)
    return sorted(double), sorted(heap)


#: float libm functions the law step must never call (it has its own in codegen.fastmath)
STEP_LIBM = frozenset("sinf cosf tanf sincosf powf cbrtf fminf fmaxf".split())


def gate_symbols(elf, cwd):
    """Raise :class:`CodegenError` if the ELF has double, heap or float math library symbols.

    The law's C carries its own sincos, powers and roots (:mod:`codegen.fastmath`): a libm call
    in the image means a slow, variable-time library routine crept back into the step.
    """
    from .fastmath import library_math_symbols

    names = elf_symbols(elf, cwd)
    double, heap = forbidden_symbols(names)
    # the step's functions (trig, powers, min/max) and libm's range reduction; the board's closed-form
    # r(k) of a circle may still call acosf/atan2f once per sample (not the law step)
    libm = [n for n in library_math_symbols(names) if n in STEP_LIBM or "rem_pio2" in n or n.startswith("__kernel_")]
    problems = []
    if libm:
        problems.append("float math library symbols " + ", ".join(libm)
                        + " (the step must use codegen.fastmath, not libm)")
    if double:
        problems.append("double-precision symbols " + ", ".join(double)
                        + " (a double libm call or a double literal escaped into the float32 code)")
    if heap:
        problems.append("heap symbols " + ", ".join(heap) + " (no malloc allowed)")
    if problems:
        raise CodegenError(f"{elf}: " + "; ".join(problems))


def size_berkeley(paths, cwd):
    """``arm-none-eabi-size`` (Berkeley format) of each path.

    Returns
    -------
    dict of str -> dict
        path -> {"text", "data", "bss"} in bytes.
    """
    out = run([TARGET_SIZE, "-B"] + list(paths), cwd)
    sizes = {}
    for line in out.splitlines()[1:]:
        parts = line.split()
        if len(parts) >= 6:
            sizes[parts[5]] = dict(text=int(parts[0]), data=int(parts[1]),
                                   bss=int(parts[2]))
    return sizes
