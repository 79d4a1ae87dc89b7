"""The generated C attacked: a seeded harness under AddressSanitizer and UBSan, and a libFuzzer target.

:func:`build` compiles ``step_attack.c`` against one design's generated
``c/`` (its controller and law sources, with the manifest's own include
and floating-point flags) and the law's limits; :func:`run` feeds it N
seeded inputs (random bit patterns, NaN, +-Inf, denormals, huge finite
values, glitches inside plausible sequences) and checks, at every step,
that u is finite and inside its limits, that only documented status bits
are set, and that a refused (non-finite) input leaves the state untouched.
``make fuzz`` builds the same harness with clang's libFuzzer.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

HARNESS = Path(__file__).with_name("step_attack.c")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")


def _floats(values) -> str:
    # exact float32 values as hex-float literals (C99), so the harness compares with the wrapper's own limits
    import numpy as np

    return "{" + ", ".join(float(np.float32(v)).hex() + "f" for v in values) + "}"


def build(out_dir, *, cc: str = "gcc", libfuzzer: bool = False, dest=None) -> Path:
    """Compile the attack harness for the build in ``out_dir`` (a codegen.emit folder).

    The limits it holds u and z to are the wrapper's own, from the build's
    manifest (key ``wrapper``).

    Returns
    -------
    pathlib.Path
        The executable.
    """
    out_dir = Path(out_dir)
    man = json.loads((out_dir / "manifest.json").read_text())
    p, P = man["prefix"], man["prefix"].upper()
    header = (out_dir / "c" / f"{p}_controller.h").read_text()
    bits = [int(v) for v in re.findall(rf"#define {P}_STATUS_\w+ (\d+)u", header)]
    mask = 0
    for b in bits:
        mask |= b
    nonfinite = int(re.search(rf"#define {P}_STATUS_NONFINITE_INPUT (\d+)u", header).group(1))
    big = 3.4028234663852886e38  # FLT_MAX: infinite limits are held there by the wrapper
    w = man["wrapper"]
    limits_min = [max(v, -big) for v in w["u_min"]]
    limits_max = [min(v, big) for v in w["u_max"]]
    nz = int(man["nz"])
    z_min = [max(v, -big) for v in w["z_min"]] or [0.0]
    z_max = [min(v, big) for v in w["z_max"]] or [0.0]
    defines = [f'-DATK_HEADER="{p}_controller.h"', f"-DATK_INIT={p}_init", f"-DATK_STEP={p}_step",
               f"-DATK_STATE={p}_state_t", f"-DATK_NX={man['nx']}", f"-DATK_NR={man['nr']}",
               f"-DATK_NU={man['nu']}", f"-DATK_U_MIN={_floats(limits_min)}", f"-DATK_U_MAX={_floats(limits_max)}",
               f"-DATK_NZ={nz}", f"-DATK_Z_MIN={_floats(z_min)}", f"-DATK_Z_MAX={_floats(z_max)}",
               f"-DATK_STATUS_MASK={mask}u", f"-DATK_NONFINITE={nonfinite}u"]
    flags = man["flags"]
    gen = [str(out_dir / "c" / f) for f in (f"{p}_controller.c", f"{p}_law.c", f"{p}_cert.c")
           if f != f"{p}_cert.c" or (out_dir / "c" / f).exists()]   # the certificate monitor, when the law has one
    exe = Path(dest) if dest else out_dir / ("attack_fuzz" if libfuzzer else "attack")
    san = ["-fsanitize=fuzzer,address,undefined", "-DATK_LIBFUZZER"] if libfuzzer else list(SANITIZE)
    include = [f if not f.startswith("c/") else str(out_dir / f) for f in flags["include"]]
    include = [f"-I{out_dir / 'c'}" if f == "-Ic" else f for f in include]
    cmd = [cc, "-std=c99", "-O1", "-g", *flags["fp"], *include, *san, *defines, str(HARNESS), *gen,
           "-o", str(exe), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"attack harness build failed: {' '.join(cmd)}\n{proc.stderr}")
    return exe


def run(exe, n: int, seed: int = 1, *, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run the seeded attack (N steps); returns the process (returncode 0 when every invariant held)."""
    return subprocess.run([str(exe), str(int(n)), str(int(seed))], capture_output=True, text=True, timeout=timeout)


def clang() -> str | None:
    """A clang with libFuzzer, if installed (Debian: apt-get install clang)."""
    for name in ("clang", "clang-16", "clang-15", "clang-14"):
        if shutil.which(name):
            return name
    return None
