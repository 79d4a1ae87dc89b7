"""Foreign robots on default options: every robot law family on four robots of example-robot-data.

``python -m verify.sweeps.foreign_sweep --out build/foreign`` (``make foreign``)
writes one design file per case (a 0.1 rad sinusoid at 0.5 Hz on every
joint about the middle of its range, 40 % of the half range where that is
shorter; 1 kHz, 100 Hz for the seed-000 families; the generic
``joint_tracking`` experiment; no ``[law.options]``, no ``[board]``),
builds each with ``python -m verify.driver.pipeline --duration 2 --no-golden
--no-plots`` in a subprocess with a time limit, and writes
``table.md`` and ``table.json``: per case, built or not, the seconds,
the message's first failure (the limit it names) and, for a refused case,
its ``refused.md`` (the options in force, the gains, the binding figure). ``--actuator
ROBOT=N`` states ``[board] actuator_constant = N`` for one robot (the
option a refusal names when the URDF's effort limit is a placeholder).

Needs the ``example-robot-data`` package (the test extra).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: the robots (example-robot-data paths) and the families of the sweep
ROBOTS = {"panda": "panda_description/urdf/panda.urdf",
          "talos": "talos_data/robots/talos_left_arm.urdf",
          "so101": "so_arm_description/urdf/so101.urdf",
          "finger": "finger_edu_description/robots/finger_edu.urdf"}
FAMILIES = ("pd_feedforward", "hinf_block", "hinf_continuous", "hinf_pd_gravity", "blf", "pid")
#: the seed-000 families run at the paper's 100 Hz; the others at 1 kHz
RATE_HZ = {"hinf_block": 100.0, "hinf_pd_gravity": 100.0}
#: amplitude (rad or m): 0.1, or this share of a shorter half range (the Panda's 4 cm fingers)
AMPLITUDE, SHORT_RANGE_SHARE = 0.1, 0.4
#: a case that has not finished after this long is reported as a time-out (s; the issue's two minutes)
TIME_LIMIT_S = 120.0
#: with --tune: the search's budget in each case's design file ([tune]) and the case's time limit (the issue's
#: three minutes on a 2-core machine: the search stops starting whole builds after TUNE_MINUTES)
TUNE_TABLE = "[tune]\nlinear_candidates = 16\nbuilds = 2\nminutes = 1.5\n"
TUNE_TIME_LIMIT_S = 180.0

DESIGN = """title = "{robot} {family} (default options)"
[plant]
urdf = "{urdf}"
[reference]
kind = "sinusoids"
amplitude = {amplitude}
frequency = 0.5
duration = 2.0
[law]
family = "{family}"
rate_hz = {rate}
[scenario]
kind = "joint_tracking"
[codegen]
prefix = "{prefix}"
{board}"""


def erd_path(rel: str) -> Path:
    """A file of the installed example-robot-data package; SystemExit naming the package when it is absent."""
    spec = importlib.util.find_spec("cmeel")
    if spec is not None:
        path = Path(spec.submodule_search_locations[0]).parent / "cmeel.prefix/share/example-robot-data/robots" / rel
        if path.is_file():
            return path
    raise SystemExit(f"example-robot-data URDF {rel} not found: pip install example-robot-data")


def design_text(robot: str, family: str, actuator: float | None = None, *, tune: bool = False) -> str:
    """The design file of one case (with ``tune``, its [tune] budget :data:`TUNE_TABLE`)."""
    import plants

    urdf = erd_path(ROBOTS[robot])
    plant = plants.load_urdf(str(urdf))
    half = 0.5 * (np.asarray(plant.q_max, float) - np.asarray(plant.q_min, float))
    amplitude = [round(float(min(AMPLITUDE, SHORT_RANGE_SHARE * h)), 6) for h in half]
    board = "" if actuator is None else f"[board]\nactuator_constant = {actuator!r}\n"
    return DESIGN.format(robot=robot, family=family, urdf=urdf, amplitude=amplitude,
                         rate=RATE_HZ.get(family, 1000.0), prefix=robot[:3] + family.replace("_", "")[:5],
                         board=board) + (TUNE_TABLE if tune else "")


def first_failure(text: str) -> str:
    """The build's failure, from its console line "refused: <file>: <error>: <message>" (or "failed (...): ..." for
    an internal error): the named limit when it states one."""
    m = re.search(r"^(?:refused|failed \([^)]*\)): \S+: (\w+): (.*)", text, flags=re.MULTILINE)
    if not m:
        return ""
    kind, msg = m.groups()
    limit = re.search(r"[Tt]he limit: (.{0,160})", msg)
    return f"{kind}: " + (limit.group(1) if limit else msg[:200])


def run_case(out: Path, robot: str, family: str, actuator: float | None, *, tune: bool = False) -> dict:
    """Write and build one case (with ``tune``: ``synth-build --tune``); its row."""
    name = f"{robot}_{family}"
    path = out / "designs" / f"{name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(design_text(robot, family, actuator, tune=tune), encoding="utf-8")
    t0 = time.monotonic()
    try:
        p = subprocess.run([sys.executable, "-m", "verify.driver.pipeline", "--out", str(out / "build"), "--duration", "2",
                            "--no-golden", "--no-plots"] + (["--tune"] if tune else []) + [str(path)],
                           capture_output=True, text=True, timeout=TUNE_TIME_LIMIT_S if tune else TIME_LIMIT_S,
                           env=dict(os.environ))
        text, rc = p.stdout + p.stderr, p.returncode
    except subprocess.TimeoutExpired:
        text, rc = "", None
    seconds = time.monotonic() - t0
    (out / f"{name}.log").write_text(text, encoding="utf-8")
    internal = bool(re.search(r"Traceback|LinAlgError|RuntimeWarning", text))
    row = {"case": name, "built": rc == 0, "rc": rc, "seconds": round(seconds, 1), "timeout": rc is None,
           "internal_error": internal, "failure": first_failure(text)}
    tuning = out / "build" / name / "tuning.json"
    if tune and tuning.is_file():  # the search's verdict: the binding gate of the best candidate it built
        res = json.loads(tuning.read_text())
        built = [c for c in res["candidates"] if c["built"]]
        row["tuned"] = res["chosen"]
        if not row["built"] and built:
            row["failure"] = "tuned: " + "; ".join(f"#{c['index']} {c['bound_by']}" for c in built)[:300]
    elif tune and not row["built"] and (out / "build" / f"{name}.tuning.md").is_file():
        row["failure"] = "tuned, none ready: " + row["failure"]
    record = out / "build" / name / "refused.md"  # a refused case's options, gains and binding figure
    row["refused_md"] = str(record.relative_to(out)) if rc != 0 and record.is_file() else None
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.sweeps.foreign_sweep", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="build/foreign", help="folder of the design files, builds, logs and table")
    ap.add_argument("--robots", nargs="*", choices=sorted(ROBOTS), default=list(ROBOTS))
    ap.add_argument("--families", nargs="*", choices=FAMILIES, default=list(FAMILIES))
    ap.add_argument("--tune", action="store_true", help="each case with synth-build --tune (its [tune] budget: "
                    "TUNE_TABLE; three minutes a case)")
    ap.add_argument("--actuator", action="append", default=[], metavar="ROBOT=N",
                    help="state [board] actuator_constant = N (N m at full duty) for ROBOT")
    args = ap.parse_args(argv)
    actuator = {}
    for item in args.actuator:
        robot, _, value = item.partition("=")
        if robot not in ROBOTS or not value:
            ap.error(f"--actuator {item!r}: give ROBOT=N with ROBOT one of {sorted(ROBOTS)}")
        actuator[robot] = float(value)
    out = Path(args.out)
    rows = []
    for robot in args.robots:
        for family in args.families:
            rows.append(run_case(out, robot, family, actuator.get(robot), tune=args.tune))
            r = rows[-1]
            print(f"{r['case']}: {'built' if r['built'] else 'not built'} in {r['seconds']} s"
                  + ("" if r["built"] else f" - {r['failure'][:150]}"), flush=True)
    (out / "table.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    lines = ["| case | built | seconds | first failure (the limit it names) | its figures |", "|---|---|---|---|---|"]
    lines += [f"| {r['case']} | {'yes' if r['built'] else 'timeout' if r['timeout'] else 'no'} | {r['seconds']} | "
              f"{r['failure'].replace('|', '/')} | "
              + (f"[refused.md]({r['refused_md']})" if r["refused_md"] else "-") + " |" for r in rows]
    lines += ["", f"{sum(r['built'] for r in rows)} of {len(rows)} built; slowest "
              f"{max(r['seconds'] for r in rows):g} s; internal errors: {sum(r['internal_error'] for r in rows)}"]
    (out / "table.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(lines[-1])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
