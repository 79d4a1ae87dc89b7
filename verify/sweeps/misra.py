"""``make misra``: cppcheck with its MISRA C:2012 addon over every design's generated C and firmware.

    python -m verify.sweeps.misra [designs...]

Writes ``build/misra.md``: findings per rule and per file (the CasADi law
file, our wrapper, our firmware templates as rendered). Exit status 1 when
cppcheck reports an *error*-severity finding in a file rendered from our
templates (the wrapper and the firmware); MISRA rule findings are
reported per rule, for review, not gated (the addon ships without the rule
texts, which are licensed; pass ``--rule-texts`` to cppcheck for them).
"""

from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import codegen

from ..driver.stages import prepare

#: our templates, as rendered (the law file is CasADi's)
OURS = ("_controller.c", "_controller.h", "_main.c", "_startup.c", "_board.c", "_board.h", "_io.c")


def findings(out_dir: Path) -> list[tuple[str, int, str, str]]:
    """cppcheck + MISRA addon on one emit folder: ``(file, line, severity, id)`` per finding."""
    sources = sorted(str(p) for p in [*(out_dir / "c").glob("*.c"), *(out_dir / "firmware").glob("*.c")])
    cmd = ["cppcheck", "--addon=misra", "--std=c99", "--enable=warning,style,portability", "-q",
           f"-I{out_dir / 'c'}", "--suppress=missingIncludeSystem",
           "--template={file}|{line}|{severity}|{id}", *sources]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    out = []
    for line in proc.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 4 and parts[1].isdigit():
            out.append((Path(parts[0]).name, int(parts[1]), parts[2], parts[3]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.sweeps.misra", description=__doc__.splitlines()[0])
    ap.add_argument("designs", nargs="*", type=Path)
    args = ap.parse_args(argv)
    if shutil.which("cppcheck") is None:
        print("cppcheck not found: apt-get install cppcheck (make misra installs it as root)", file=sys.stderr)
        return 2
    designs = args.designs or sorted(Path("designs").glob("*.toml"))
    rows, errors = [], []
    for d in designs:
        st = prepare(d, duration=0.01)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "b"
            codegen.emit(st.law, out, prefix=st.cfg["codegen"]["prefix"], target=shutil.which("arm-none-eabi-gcc")
                         is not None)
            fs = findings(out)
        per_rule = collections.Counter((f, sev, rid) for f, _, sev, rid in fs)
        rows += [(d.stem, f, sev, rid, n) for (f, sev, rid), n in sorted(per_rule.items())]
        errors += [f"{d.stem}: {f}:{line} {rid}" for f, line, sev, rid in fs
                   if sev == "error" and f.endswith(OURS)]
    lines = ["# cppcheck + MISRA C:2012 addon", "", f"`make misra` over {len(designs)} designs; "
             f"error-severity findings in our templates: {len(errors)}.", "",
             "| design | file | severity | rule / check | findings |", "|---|---|---|---|---|"]
    lines += [f"| {d} | {f} | {sev} | {rid} | {n} |" for d, f, sev, rid, n in rows]
    Path("build").mkdir(exist_ok=True)
    Path("build/misra.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote build/misra.md ({len(rows)} rule/file rows)")
    for e in errors:
        print(f"ERROR-level finding in our templates: {e}", file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
