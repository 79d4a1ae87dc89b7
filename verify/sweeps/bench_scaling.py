"""The scaling benchmark of ``make bench``: each robot law's step against the number of joints.

For every robot law family (:data:`FAMILIES`) on robots of 2 to 12 joints
(:data:`ROBOTS`: ours and example-robot-data's), the law is designed with
the family's defaults, generated, built for the target and run in unicorn
(:class:`codegen.pil.PilController`) on :data:`SAMPLES` seeded random
states; the figures are the worst sample's, by the one cycle model of the
project (:class:`codegen.cycles.CycleModel`, as the budget gate uses):

- ``step_cycles``: the whole ``<p>_step`` (wrapper guards, saturation and
  the law); ``law_cycles``: ``<p>_law_eval`` alone;
- ``floor``: the **recursive floor** of the robot, the operations of a
  computed-torque step ``tau = RNEA(q, v, a_d + Kp (q_d - q) + Kd (v_d - v))``
  (:func:`recursive_floor`, on :func:`plants.rbd.rnea`) as
  :func:`codegen.casadi_c.operation_counts` prints it, priced by
  :data:`codegen.cycles.FLOOR_COST` (1 cycle per add or multiply, 25 per
  sin/cos pair; loads, stores and calls free);
- ``ratio``: ``step_cycles / floor`` (the whole step, so the wrapper counts
  against the law) and ``law_ratio``: ``law_cycles / floor``;
- ``max_rate_hz``: the highest loop rate at which the whole step uses at
  most :data:`verify.sweeps.bench.MAX_LOOP_LOAD_PCT` of the period;
- ``law_flash_bytes``: text + data of the controller's objects (the law and
  its wrapper, without the firmware around them); ``sx_instructions``: the
  step's CasADi graph size.

Builds are cached by the digest of what they depend on (the law's SX
function and the code generator's sources) under ``<out>/scaling-cache``,
so a second ``make bench`` only builds what changed.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import codegen
import plants
import synth
from codegen import casadi_c
from codegen import spec as spec_mod
from codegen.cycles import CLOCK_HZ, CycleModel, floor_cycles
from synth import references

#: robot law families (x = [q, v], r = [q_d, v_d, a_d], u = tau)
FAMILIES = ("hinf_continuous", "blf", "pd_feedforward", "hinf_block", "hinf_pd_gravity", "pid")
#: (label, source): a robot of ours by name, or a URDF of example-robot-data by its path in the package
ROBOTS = (
    ("arm2", "arm2"),
    ("arm3", "arm3"),
    ("biped6", "biped6"),
    ("ur5", "erd:ur_description/urdf/ur5_robot.urdf"),
    ("so101", "erd:so_arm_description/urdf/so101.urdf"),
    ("talos_left_arm", "erd:talos_data/robots/talos_left_arm.urdf"),
    ("panda", "erd:panda_description/urdf/panda.urdf"),
    ("solo12", "erd:solo_description/robots/solo12.urdf"),
)
#: loop rate of each family's design: seed 000's 100 Hz for the Block Control law, 1 kHz for the others (ours)
RATE_HZ = {"hinf_block": 100.0}
DEFAULT_RATE_HZ = 1000.0
#: random states a build is run on; the steps are straight-line code but for the wrapper's
#: saturation and blf's clipped barrier, so a few samples find the worst (ours)
SAMPLES = 8
#: frequency of pd_feedforward's reference (ours)
SINE_HZ = 0.5
#: gains of the floor's computed-torque step (numbers that are not 0 or 1, so no product folds away)
FLOOR_KP, FLOOR_KD = 100.0, 20.0


def erd_robots_dir() -> Path | None:
    """The robots folder of the example-robot-data package, or None when it is not installed."""
    spec = importlib.util.find_spec("cmeel")
    if spec is None:
        return None
    d = Path(spec.submodule_search_locations[0]).parent / "cmeel.prefix/share/example-robot-data/robots"
    return d if d.is_dir() else None


def load_robot(source: str):
    """The plant of a :data:`ROBOTS` source, or None for an example-robot-data URDF that is not installed."""
    if not source.startswith("erd:"):
        return plants.load(source)
    root = erd_robots_dir()
    path = None if root is None else root / source[4:]
    return plants.load_urdf(path) if path is not None and path.is_file() else None


def recursive_floor(plant) -> int:
    """Floor cycles of a computed-torque step by RNEA on ``plant`` (module docstring)."""
    n = plant.nq
    x, r = ca.SX.sym("x", 2 * n), ca.SX.sym("r", 3 * n)
    q, v = x[:n], x[n:]
    qd, vd, ad = r[:n], r[n:2 * n], r[2 * n:]
    tau = plant.inverse_dynamics(q, v, ad + FLOOR_KP * (qd - q) + FLOOR_KD * (vd - v))
    return floor_cycles(casadi_c.operation_counts(ca.Function("ct", [x, r], [tau])))


def design_law(family: str, plant):
    """The family's law on ``plant`` with its defaults (pd_feedforward: a sinusoid reference, see below)."""
    rate = RATE_HZ.get(family, DEFAULT_RATE_HZ)
    options = {}
    if family == "pd_feedforward":
        # ours: the family designs against r(t); sinusoids at 0.5 Hz around the middle of each joint's
        # range, 10 % of the range or less so that the speed stays within half the velocity limit;
        # without the sampled-data check (the step's cost does not depend on the gains)
        span = np.asarray(plant.q_max, float) - np.asarray(plant.q_min, float)
        amplitude = np.minimum(0.1 * span, 0.5 * np.asarray(plant.v_max, float) / (2 * np.pi * SINE_HZ))
        options = {"reference": references.constructor("sinusoids")(
            plant, rate_hz=rate, amplitude=list(amplitude), frequency=SINE_HZ, duration=2.0),
            "check_sampled": False}
    if family == "pid":
        # ours: the family's former default bandwidth; its robot-derived default refuses the long chains (the
        # gravity sag of a light end joint at the omega the coupling of M allows); the step's cost does not
        # depend on it
        options = {"omega": 20.0}
    if family == "hinf_pd_gravity":
        # ours: a tenth of the default random states of the HJI check (its design time grows with them,
        # 2 min on the Panda at the default); the step's cost does not depend on them
        options = {"samples": 200}
    mod = synth.family(family)
    return mod.law(mod.design(plant, rate_hz=rate, **options))


def _generator_digest() -> str:
    """Digest of the code generator's sources (a cached build is stale when they change)."""
    h = hashlib.sha256()
    root = Path(codegen.__file__).parent
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix in (".py", ".j2", ".c", ".h", ".ld", ".s", ".S"):
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _random_inputs(plant, law, rng):
    """One sample of (x, r): q, q_d in the joint box, v, v_d within a tenth of the velocity limits, a_d ~ 1."""
    q, v = plant.random_state(rng, v_scale=0.1)
    qd, vd = plant.random_state(rng, v_scale=0.1)
    ad = rng.uniform(-1.0, 1.0, plant.nq)
    return np.concatenate([q, v]), np.concatenate([qd, vd, ad])


def measure(law, plant, prefix: str, work: Path) -> dict:
    """Build ``law`` for the target and run it on :data:`SAMPLES` random states; worst-sample figures."""
    from codegen.pil import PilController

    t0 = time.perf_counter()
    art = codegen.emit(law, work / prefix, prefix=prefix)
    build_s = time.perf_counter() - t0
    if not art.target_elf:
        return {"error": "target build skipped (no arm-none-eabi-gcc)"}
    pil = PilController(art)
    model = CycleModel(pil.emulator, art.target_elf, f"{prefix}_law_eval")
    model.take()                                 # the reset call
    rng = np.random.default_rng(0)
    step, law_c = 0, 0
    for _ in range(SAMPLES):
        pil.step(*_random_inputs(plant, law, rng))
        c = model.take()
        step, law_c = max(step, c["cycles"]), max(law_c, c["law_cycles"])
    total = art.sizes["controller_objects"]["total"]
    return {"step_cycles": int(step), "law_cycles": int(law_c),
            "law_flash_bytes": int(total["text"] + total["data"]),
            "image_flash_bytes": int(art.sizes["footprint"]["flash_bytes"]), "emit_and_build_s": round(build_s, 2)}


def bench_scaling(out: Path, *, families=FAMILIES, robots=ROBOTS, max_load_pct: float = 50.0,
                  log=print) -> dict:
    """Figures of every (family, robot) pair (module docstring); ``{"rows": [...], "robots": {...}}``.

    A pair whose design refuses the robot (a family's own check) or whose
    build fails is a row with ``error``: a benchmark reports, it does not stop.
    """
    cache = out / "scaling-cache"
    cache.mkdir(parents=True, exist_ok=True)
    generator = _generator_digest()
    rows, robot_info = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, source in robots:
            plant = load_robot(source)
            if plant is None:
                log(f"scaling: {label} skipped (example-robot-data not installed)")
                continue
            floor = recursive_floor(plant)
            robot_info[label] = {"joints": plant.nq, "floor_cycles": floor, "source": source}
            for family in families:
                row = {"family": family, "robot": label, "joints": plant.nq, "floor_cycles": floor}
                try:
                    t0 = time.perf_counter()
                    law = design_law(family, plant)
                    row["design_and_law_s"] = round(time.perf_counter() - t0, 2)
                    fn = casadi_c.law_function(spec_mod.law_spec(law, "scl"))
                    row["sx_instructions"] = int(law.step.n_instructions())
                    key = hashlib.sha256((generator + fn.serialize()).encode()).hexdigest()[:24]
                    hit = cache / f"{key}.json"
                    if hit.is_file():
                        figures = json.loads(hit.read_text())
                    else:
                        figures = measure(law, plant, "scl", Path(tmp) / f"{family}_{label}")
                        if "error" not in figures:
                            hit.write_text(json.dumps(figures))
                    row.update(figures)
                except Exception as exc:  # noqa: BLE001 -- reported in the row, as the design benchmark does
                    row["error"] = f"{type(exc).__name__}: {str(exc)[:200]}"
                if "step_cycles" in row:
                    row["ratio"] = round(row["step_cycles"] / floor, 2)
                    row["law_ratio"] = round(row["law_cycles"] / floor, 2)
                    row["max_rate_hz"] = int(max_load_pct / 100.0 * CLOCK_HZ / row["step_cycles"])
                    row["share_of_1khz_pct"] = round(100.0 * row["step_cycles"] / (CLOCK_HZ / 1000.0), 2)
                rows.append(row)
                log(_line(row))
    met = targets(rows)
    for what, t in met.items():
        log(f"scaling target: {what}: {'met' if t['met'] else 'missed by ' + ', '.join(t['misses'])}")
    return {"rows": rows, "robots": robot_info, "targets": met}


#: issue 21's targets (benchmarks, not tests)
TARGET_LAW_RATIO, TARGET_RATIO_FROM_JOINTS = 2.5, 6
TARGET_PANDA_HINF_CONTINUOUS_CYCLES = 4000
TARGET_7_JOINT_SHARE_OF_1KHZ_PCT = 5.0
TARGET_9_JOINT_FLASH_BYTES = 24 * 1024


def targets(rows) -> dict:
    """Each of issue 21's targets: met or not, and the rows that miss it (family/robot and the figure)."""
    ok = [r for r in rows if "step_cycles" in r]
    checks = {
        f"law_cycles <= {TARGET_LAW_RATIO} x floor, {TARGET_RATIO_FROM_JOINTS}+ joints":
            [(r, r["law_ratio"]) for r in ok if r["joints"] >= TARGET_RATIO_FROM_JOINTS
             and r["law_ratio"] > TARGET_LAW_RATIO],
        f"panda hinf_continuous step <= {TARGET_PANDA_HINF_CONTINUOUS_CYCLES} cycles":
            [(r, r["step_cycles"]) for r in ok if r["robot"] == "panda" and r["family"] == "hinf_continuous"
             and r["step_cycles"] > TARGET_PANDA_HINF_CONTINUOUS_CYCLES],
        f"7-joint arm's whole step < {TARGET_7_JOINT_SHARE_OF_1KHZ_PCT} % of 1 kHz":
            [(r, r["share_of_1khz_pct"]) for r in ok if r["joints"] == 7
             and r["share_of_1khz_pct"] >= TARGET_7_JOINT_SHARE_OF_1KHZ_PCT],
        f"9-joint law flash <= {TARGET_9_JOINT_FLASH_BYTES // 1024} KB":
            [(r, r["law_flash_bytes"]) for r in ok if r["joints"] == 9
             and r["law_flash_bytes"] > TARGET_9_JOINT_FLASH_BYTES],
    }
    return {what: {"met": not misses, "misses": [f"{r['family']}/{r['robot']}: {v}" for r, v in misses]}
            for what, misses in checks.items()}


def _line(row) -> str:
    head = f"scaling: {row['family']:16s} {row['robot']:15s} n={row['joints']:2d}"
    if "step_cycles" not in row:
        return f"{head} {row.get('error', '?')}"
    return (f"{head} step {row['step_cycles']:6d} cyc, law {row['law_cycles']:6d}, floor {row['floor_cycles']:5d} "
            f"({row['ratio']:.2f}x, law {row['law_ratio']:.2f}x), {row['max_rate_hz']} Hz max, "
            f"flash {row['law_flash_bytes'] / 1024:.1f} KB, SX {row['sx_instructions']}")


def markdown(scaling: dict) -> list[str]:
    """The scaling table of ``bench.md``."""
    lines = ["", "## Scaling: each robot law against the number of joints", "",
             "Worst of the seeded random states; floor = a computed-torque step by RNEA "
             "(1 cycle per add/mul, 25 per sin/cos pair); ratio = whole step / floor; max rate: the step "
             "within 50 % of the period; flash: the controller's objects (law + wrapper).", "",
             "| family | robot | joints | step cycles | law cycles | floor | step / floor | law / floor | "
             "% of 1 kHz | max rate Hz | flash KB | SX instr. |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in scaling["rows"]:
        if "step_cycles" not in r:
            lines.append(f"| {r['family']} | {r['robot']} | {r['joints']} | {r.get('error', '?')} ||||||||")
            continue
        lines.append(f"| {r['family']} | {r['robot']} | {r['joints']} | {r['step_cycles']} | {r['law_cycles']} | "
                     f"{r['floor_cycles']} | {r['ratio']:.2f} | {r['law_ratio']:.2f} | {r['share_of_1khz_pct']:.2f} | "
                     f"{r['max_rate_hz']} | {r['law_flash_bytes'] / 1024:.1f} | {r['sx_instructions']} |")
    lines += ["", "| target (issue 21) | met | misses |", "|---|---|---|"]
    lines += [f"| {what} | {'yes' if t['met'] else 'no'} | {', '.join(t['misses'])} |"
              for what, t in scaling.get("targets", {}).items()]
    return lines


def plot(scaling: dict, path: Path) -> None:
    """Cycles per step against joints, one line per family, with the recursive floor (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for family in FAMILIES:
        pts = sorted((r["joints"], r["step_cycles"]) for r in scaling["rows"]
                     if r["family"] == family and "step_cycles" in r)
        if pts:
            ax.plot(*zip(*pts), marker="o", label=family)
    floor = sorted((v["joints"], v["floor_cycles"]) for v in scaling["robots"].values())
    if floor:
        ax.plot(*zip(*floor), "k--", label="recursive floor (RNEA computed torque)")
    ax.set_yscale("log")
    ax.set_xlabel("joints")
    ax.set_ylabel("cycles per step (TM4C129 cost model)")
    ax.set_title("Robot laws on the Cortex-M4F against the number of joints")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


__all__ = ["FAMILIES", "ROBOTS", "bench_scaling", "design_law", "load_robot", "markdown", "measure", "plot",
           "recursive_floor", "targets"]
