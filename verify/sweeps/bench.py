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
  ``<p>_law_eval`` alone (with everything it calls; for a law with a
  certificate it computes the certificate's margin too, and the floor counts
  the margin's operations: codegen.casadi_c.law_function);
- the ratio to the floor and the share of the loop period;
- host figures: wall time of each design's preparation (plant, r(t),
  design, law, scenario) and of its C generation + host and target build;
  the closed loop's wall time per sample (plant integration included) with
  the law's numpy step (Pinocchio) and with the generated C (the compiled
  loop, ``verify.loops.compiled_loop``), and against the plain Python loop a user
  would write first (RK4 over Pinocchio's ABA, the numpy step), as ratios
  measured in the same run.

Cost model
----------
The one of :mod:`codegen.cycles` (per-instruction costs from the Cortex-M4
TRM, 5 flash wait states at 120 MHz behind the prefetch buffers, data reads
from flash waiting every time), which the budget gate of ``make synth``
(:mod:`codegen.budget`) uses too; the floor's prices
(:data:`codegen.cycles.FLOOR_COST`) are stated there.

Then the scaling benchmark (:mod:`verify.sweeps.bench_scaling`): each robot law
family on robots of 2 to 12 joints, beside the robot's recursive floor.

Results go to ``build/bench.json`` (``designs`` maps each design to its
figures: at least ``floor_cycles``, ``cycles_per_step``, ``ratio_to_floor``;
``scaling`` the rows of the scaling benchmark), ``build/bench.md`` (one
summary table, then a table per design, then the scaling table),
``build/scaling.png`` (cycles against joints per family) and stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

import codegen
from codegen import casadi_c, fastmath
from codegen import spec as spec_mod
from codegen.cycles import (CLOCK_HZ, DATA_MOVE_CYCLES, FLASH_WAIT_STATES, FLOOR_COST, LINE_BYTES,
                            PREFETCH_LINES, CycleModel, data_floor_cycles, floor_cycles)

from . import bench_scaling
from ..loops.controllers import NumpyController
from ..loops.closed_loop import simulate
from ..driver.stages import prepare



#: targets the benchmark checks (ours): the step's estimated cycles use at
#: most half of the loop period (the rest is for sensors, actuators and
#: jitter), and the image fits the TM4C129's flash and SRAM.
MAX_LOOP_LOAD_PCT = 50.0
#: issue 11: the law's computation within 1.5 x its floor
TARGET_RATIO = 1.5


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
        model = CycleModel(pil.emulator, art.target_elf, "probe_law_eval")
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

    from ..loops.plant_sim import RobotSimulator, rk4_step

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
        model = CycleModel(pil.emulator, art.target_elf, f"{prefix}_law_eval")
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
             f"{PREFETCH_LINES} x {LINE_BYTES * 8}-bit prefetch buffers; cost model in codegen/cycles.py. "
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
    parser = argparse.ArgumentParser(prog="python -m verify.sweeps.bench", description=__doc__.splitlines()[0])
    parser.add_argument("designs", nargs="*", type=Path)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("build"))
    parser.add_argument("--no-scaling", action="store_true", help="skip the scaling benchmark (verify.sweeps.bench_scaling)")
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
    md = _markdown(results, sincos)
    if not args.no_scaling:
        scaling = bench_scaling.bench_scaling(args.out, max_load_pct=MAX_LOOP_LOAD_PCT)
        bench_scaling.plot(scaling, args.out / "scaling.png")
        report["scaling"] = scaling
        md += "\n".join(bench_scaling.markdown(scaling)) + "\n"
    (args.out / "bench.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "bench.md").write_text(md)
    return 0 if all(r.get("meets_targets") for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
