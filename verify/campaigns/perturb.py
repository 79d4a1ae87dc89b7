"""The perturbation test: every design built as another machine would build it.

A verdict must not depend on the last digits of the machine that computes
it. Each member of :data:`PERTURBATIONS` stands for one way another machine
differs (:mod:`plants.perturbation`): Clarabel stopping earlier or later
inside its tolerance (tolerances x100 and /100), BLAS kernels rounding the
inputs of every reduction differently (every floating-point input of the
design file and the robot model moved by up to
:data:`verify.checks.tolerances.PERTURB_INPUT_ULPS` ulps), another CPU rounding
the run itself differently (the plant state after every simulated period
moved by up to :data:`verify.checks.tolerances.PERTURB_ROUNDING_ULPS` ulps, in
the Python and the compiled loops alike: a 50,000-period run is not one
double evaluation), and BLAS on one thread or several
(``OPENBLAS_NUM_THREADS``, set before NumPy loads: each member runs the
pipeline in a process of its own). No member changes this machine's BLAS
kernels: the rounding member plays them.

``python -m verify.campaigns.perturb designs/*.toml`` builds every design under every
member with the golden checks on: every gate and every golden figure must
pass, or the command fails (``make perturb``: full length; the end-to-end
test ``tests/test_perturbation.py`` runs the same on the short window).
``--record`` builds without the golden checks and writes each figure's
measured spread into its golden file (``make golden`` runs it after
writing the values); ``--table`` prints each figure's spread beside its
tolerance.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from plants.perturbation import ENV, Perturbation

from ..checks import golden, tolerances

#: the members: name -> (what it stands for, environment of its build process)
PERTURBATIONS = {
    "solver_tol_x100": ("Clarabel's tolerances loosened 100x",
                        {ENV: Perturbation(solver_tol_scale=100.0).as_env()}),
    "solver_tol_div100": ("Clarabel's tolerances tightened 100x",
                          {ENV: Perturbation(solver_tol_scale=0.01).as_env()}),
    "inputs_ulps": (f"every input moved by up to {tolerances.PERTURB_INPUT_ULPS} ulps",
                    {ENV: Perturbation(input_ulps=tolerances.PERTURB_INPUT_ULPS, seed=1).as_env()}),
    "rounding_ulps": (f"the plant state after every simulated period moved by up to "
                      f"{tolerances.PERTURB_ROUNDING_ULPS} ulps (another CPU's rounding along the run)",
                      {ENV: Perturbation(rounding_ulps=tolerances.PERTURB_ROUNDING_ULPS, seed=1).as_env()}),
    "blas_1_thread": ("BLAS on one thread", {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}),
    "blas_4_threads": ("BLAS on four threads", {"OPENBLAS_NUM_THREADS": "4", "OMP_NUM_THREADS": "4"}),
}


def environment(member: str) -> dict:
    """The process environment of one member's builds (the current one plus its settings)."""
    env = {k: v for k, v in os.environ.items() if k not in (ENV, "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    env.update(PERTURBATIONS[member][1])
    return env


def run_member(member: str, designs, out: Path, *, duration=None, check_golden=True, jobs=1):
    """Build ``designs`` under one member into ``out``; return (exit code, combined output)."""
    cmd = [sys.executable, "-m", "verify.driver.pipeline", "--jobs", str(jobs), "--out", str(out), "--no-plots"]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    if not check_golden:
        cmd.append("--no-golden")
    cmd += [str(d) for d in designs]
    proc = subprocess.run(cmd, env=environment(member), capture_output=True, text=True)
    return proc.returncode, proc.stdout + proc.stderr


def _metrics(out: Path, design: Path):
    p = out / design.stem / "metrics.json"
    return json.loads(p.read_text()) if p.is_file() else None


def record(designs, *, duration=None, jobs=1) -> int:
    """Measure every figure's spread over the members and write it into the golden files."""
    sec = golden.section(duration)
    runs = {d: [] for d in designs}
    failed = []
    with tempfile.TemporaryDirectory(prefix="perturb.") as tmp:
        for member in PERTURBATIONS:
            out = Path(tmp) / member
            code, text = run_member(member, designs, out, duration=duration, check_golden=False, jobs=jobs)
            for d in designs:
                m = _metrics(out, d)
                if m is None:
                    failed.append(f"{d.stem} under {member}")
                else:
                    runs[d].append(m)
            if code:
                print(text[-4000:], file=sys.stderr)
    if failed:
        print("a gate failed under a perturbation (nothing recorded for these designs): " + ", ".join(failed),
              file=sys.stderr)
    broken = {f.split(" under ")[0] for f in failed}
    for d in designs:
        if d.stem in broken:
            continue
        res = golden.record_spreads(d, sec, runs[d])
        print(f"{d.stem} ({sec}): {len(res['kept'])} figures pinned")
        for k, why in res["dropped"].items():
            print(f"   not pinned: {k}: {why}")
    return 1 if failed else 0


def check(designs, *, duration=None, jobs=1, members=None, table=False) -> int:
    """Build under every member with the golden checks on; non-zero if any build fails."""
    bad = []
    rows = []
    with tempfile.TemporaryDirectory(prefix="perturb.") as tmp:
        for member in members or PERTURBATIONS:
            out = Path(tmp) / member
            code, text = run_member(member, designs, out, duration=duration, check_golden=True, jobs=jobs)
            print(f"{member} ({PERTURBATIONS[member][0]}): {'pass' if code == 0 else 'FAIL'}", flush=True)
            if code:
                bad.append(member)
                print(text[-4000:], file=sys.stderr)
            if table:
                rows += [(member, d, _metrics(out, d)) for d in designs]
    if table:
        print_table(rows, golden.section(duration))
    return 1 if bad else 0


def print_table(rows, sec):
    """Each golden figure's largest deviation over the members beside its tolerance (markdown)."""
    worst = {}
    for _member, d, m in rows:
        if m is None:
            continue
        for key, e in golden.load(d, sec).items():
            if e["class"] == "at_least":
                continue
            try:
                dev = golden.deviation(golden.lookup(m, key), e["value"])
            except (KeyError, IndexError, ValueError):
                dev = None
            ratio = _ratio(dev, e["tol"])
            prev = worst.get((d.stem, key))
            if prev is None or ratio > prev[0]:
                worst[(d.stem, key)] = (ratio, dev, e)
    print("| design | figure | class | largest deviation | tolerance | deviation / tolerance |")
    print("|---|---|---|---|---|---|")
    for (stem, key), (ratio, dev, e) in sorted(worst.items()):
        print(f"| {stem} | {key} | {e['class']} | {_fmt(dev)} | {_fmt(e['tol'])} | {ratio:.3g} |")


def _ratio(dev, tol) -> float:
    if dev is None:
        return float("inf")
    if isinstance(dev, list):
        tols = tol if isinstance(tol, list) else [tol] * len(dev)
        return max((_ratio(d, t) for d, t in zip(dev, tols)), default=0.0)
    return 0.0 if dev == 0 else (dev / tol if tol > 0 else float("inf"))


def _fmt(v) -> str:
    if v is None:
        return "flip"
    if isinstance(v, list):
        return f"max {max(v):.3g}" if v else "-"
    return f"{v:.3g}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m verify.campaigns.perturb", description=__doc__.splitlines()[0])
    parser.add_argument("designs", nargs="+", type=Path, help="design TOML files")
    parser.add_argument("--duration", type=float, default=None,
                        help=f"the run length (default: each design's own; {golden.SHORT_DURATION} = the "
                             "end-to-end window)")
    parser.add_argument("--jobs", type=int, default=1, help="designs built in parallel by each member's pipeline")
    parser.add_argument("--record", action="store_true",
                        help="measure the spreads and write them into designs/golden/ (review the diff)")
    parser.add_argument("--table", action="store_true", help="print each golden figure's spread and tolerance")
    parser.add_argument("--member", action="append", choices=sorted(PERTURBATIONS),
                        help="only this member (repeatable; default: all)")
    args = parser.parse_args(argv)
    if args.record:
        return record(args.designs, duration=args.duration, jobs=args.jobs)
    return check(args.designs, duration=args.duration, jobs=args.jobs, members=args.member, table=args.table)


if __name__ == "__main__":
    sys.exit(main())
