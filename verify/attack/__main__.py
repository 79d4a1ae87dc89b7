"""``make fuzz``: every design's generated step under libFuzzer (clang), or the seeded sanitizer attack.

    python -m verify.attack [designs...] [--seconds 60] [--steps 10000000]

With clang installed, each design gets a coverage-guided libFuzzer run of
``--seconds`` (AddressSanitizer + UBSan), and the report says how many
inputs were tried; without clang, the seeded attack of ``make test`` runs
``--steps`` steps per design. Exit status 1 if any invariant broke.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import codegen

from . import build, clang, run
from ..driver.pipeline import prepare


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.attack", description=__doc__.splitlines()[0])
    ap.add_argument("designs", nargs="*", type=Path)
    ap.add_argument("--seconds", type=int, default=60, help="libFuzzer time per design (default 60)")
    ap.add_argument("--steps", type=int, default=10_000_000, help="seeded steps per design without clang")
    args = ap.parse_args(argv)
    designs = args.designs or sorted(Path("designs").glob("*.toml"))
    cc = clang()
    if cc is None:
        print("clang not found (apt-get install clang): running the seeded sanitizer attack instead of libFuzzer")
    failed = []
    for d in designs:
        st = prepare(d, duration=0.01)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "b"
            codegen.emit(st.law, out, prefix=st.cfg["codegen"]["prefix"], target=False)
            if cc is not None:
                exe = build(out, cc=cc, libfuzzer=True)
                proc = subprocess.run([str(exe), f"-max_total_time={args.seconds}", "-seed=1"],
                                      capture_output=True, text=True)
                tried = re.findall(r"#(\d+)\s+DONE", proc.stderr) or re.findall(r"#(\d+)", proc.stderr)
                line = f"{d.stem}: libFuzzer {args.seconds} s, {tried[-1] if tried else '?'} inputs tried"
            else:
                proc = run(build(out), args.steps, seed=1, timeout=None)
                line = f"{d.stem}: {proc.stdout.strip() or 'no output'}"
        ok = proc.returncode == 0
        print(line + ("" if ok else f": FAILED\n{proc.stderr[-1500:]}"), flush=True)
        if not ok:
            failed.append(d.stem)
    if failed:
        print(f"invariants broken in: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
