"""The stages of a design before and around its build: from a design file to what its board runs.

:func:`prepare` reads a design file into its plant, reference r(t), design,
law and scenario (:class:`Stages`; nothing written); :func:`board_of` gives
its board; :func:`board_timing` the board's output latency from the image's
cycle count and :func:`board_margins` the margins of the loop it runs. The
pipeline (:mod:`verify.driver.pipeline`), the campaigns (:mod:`verify.campaigns.campaign`) and
firmware in the loop (:mod:`verify.board.firmware_loop`) take them from here, and
this module imports none of them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

import plants
import synth
from codegen.host import HostController
from codegen.printable import unprintable_operations
from synth import contract, references
from synth.errors import ContractError
from synth.options import OptionError

from ..board import table as board_mod
from ..campaigns import campaign_table
from . import design_file
from ..loops.closed_loop import simulate
from ..scenarios import Check, scenario_module


#: longest run (loop samples) a design may ask for: 10^7 samples is 2.8 h at 1 kHz; longer runs would
#: build time grids and trajectories of gigabytes in memory before anything is checked
MAX_RUN_SAMPLES = 10_000_000


class VerificationFailed(RuntimeError):
    """A design built but a check failed: nothing was installed.

    Attributes
    ----------
    design : str
    failed : list of Check
    """

    def __init__(self, design: str, failed: list):
        self.design = design
        self.failed = list(failed)
        lines = "; ".join(f"{c.name}: {c.figures}" for c in failed)
        super().__init__(f"{design}: verification failed ({len(failed)} check(s)), nothing installed: {lines}")


@dataclass(frozen=True, eq=False)
class Stages:
    """Everything decided before code generation, for one design configuration."""

    name: str
    path: Path
    cfg: dict
    plant: object
    reference: object
    design: object
    law: object
    scenario: object
    #: the scenario's length as the design file sets it (``scenario.duration`` unless ``duration`` shortened it)
    own_duration: float | None = None


def _in(path: Path, table: str, exc: Exception) -> ValueError:
    """An option error re-raised with the design file and the table it came from."""
    return OptionError(f"{path}: [{table}] {exc}", getattr(exc, "key", None))


def _load_plant(cfg: dict, path: Path):
    pc = cfg["plant"]
    if "urdf" in pc:
        urdf = Path(pc["urdf"])
        if pc.get("options"):
            raise design_file.DesignFileError(f"{path}: [plant.options] apply to built-in robots, not to a URDF")
        return plants.load_urdf(urdf if urdf.is_absolute() else path.parent / urdf)
    try:
        return plants.load(pc["robot"], **pc.get("options", {}))
    except (TypeError, ValueError) as exc:
        raise design_file.DesignFileError(f"{path}: [plant] {exc}") from None


def _reference(cfg: dict, path: Path, plant, rate_hz: float):
    if "reference" not in cfg:
        return None
    opts = dict(cfg["reference"])
    kind = opts.pop("kind")
    try:
        ctor = references.constructor(kind)
    except ValueError as exc:
        raise design_file.DesignFileError(f"{path}: [reference] {exc}") from None
    dur = opts.get("duration")
    if isinstance(dur, (int, float)) and not isinstance(dur, bool) and dur * rate_hz > MAX_RUN_SAMPLES:
        raise design_file.DesignFileError(
            f"{path}: [reference] duration = {dur:g} s at rate_hz = {rate_hz:g} is {dur * rate_hz:.3g} samples, "
            f"more than {MAX_RUN_SAMPLES:.0e}; shorten it or lower the rate")
    for key in ("file", "path"):  # file references are relative to the design file
        if isinstance(opts.get(key), str) and not Path(opts[key]).is_absolute():
            opts[key] = str(path.parent / opts[key])
    try:
        return ctor(plant, rate_hz=rate_hz, **opts)
    except (OptionError, TypeError) as exc:
        raise _in(path, "reference", exc) from None


def _checked_law(family, design, fam_name: str, path: Path, plant):
    """``family.law(design)`` held to the family contract, and every operation of its SX printable in float32.

    Raises
    ------
    synth.errors.ContractError
        Naming the design file, the family and the breach (synth.contract, codegen.printable).
    """
    how = f"file {(path.parent / fam_name).resolve()}" if fam_name.endswith(".py") else ""
    try:
        law = contract.checked_law(family, design, fam_name, how, plant)
    except ContractError as exc:
        raise ContractError(f"{path}: [law] {exc}", exc.family) from None
    for what, fn in (("step", law.step), ("certificate", law.certificate)):
        bad = [] if fn is None else unprintable_operations(fn)
        if bad:
            raise ContractError(f"{path}: [law] law family {fam_name!r}: its {what} uses what the float32 printer "
                                f"(codegen.casadi_c) cannot print: {'; '.join(bad)}; write it with +, -, *, /, "
                                "sqrt, fabs, fmin, fmax, sin, cos, tan, comparisons, if_else, sign or powers with "
                                "design-time exponents (docs/WRITING_A_LAW.md, section \"The contract\")", fam_name)
    return law


def prepare_config(cfg: dict, path, *, duration: float | None = None, with_scenario: bool = True,
                   name: str | None = None) -> Stages:
    """Plant, reference, design, law and scenario of a validated configuration (no files written).

    Parameters
    ----------
    cfg : dict
        A design file's content (validated by :func:`verify.driver.design_file.validate`).
    path : path
        The design file (relative paths in it are resolved against its folder).
    duration : float, optional
        Shorten the scenario to this many seconds (r(t) is built whole: a
        design that depends on it stays the same design).
    with_scenario : bool
        Also build the scenario (False for a compared design: only its law runs).
    """
    path = Path(path)
    plant = _load_plant(cfg, path)
    rate_hz = float(cfg["law"]["rate_hz"])
    fam_name = cfg["law"]["family"]
    try:
        family = synth.family(fam_name, base_dir=path.parent)
    except ContractError as exc:  # the family's module breaks the contract: say which design file names it
        raise ContractError(f"{path}: [law] {exc}", exc.family) from None
    except ValueError as exc:
        raise design_file.DesignFileError(f"{path}: [law] {exc}") from None
    needs_ref = "reference" in family.OPTIONS.names
    reference = _reference(cfg, path, plant, rate_hz) if (with_scenario or needs_ref) else None
    options = dict(cfg["law"].get("options", {}))
    if needs_ref:
        if reference is None:
            raise design_file.DesignFileError(
                f"{path}: law family {cfg['law']['family']!r} designs against r(t): add a [reference] table")
        options["reference"] = reference
    try:
        design = family.design(plant, rate_hz=rate_hz, **options)
    except (OptionError, TypeError) as exc:
        raise _in(path, "law.options", exc) from None
    except synth.DesignError as exc:  # the design problem has no acceptable solution: say which file
        raise synth.DesignError(f"{path}: [law] {exc}", figures=getattr(exc, "figures", None),
                                binding=getattr(exc, "binding", None)) from None
    law = _checked_law(family, design, fam_name, path, plant)
    scenario, own_duration = None, None
    if with_scenario:
        opts = dict(cfg["scenario"])
        kind = opts.pop("kind")
        try:
            make = scenario_module(kind).make
        except ValueError as exc:
            raise design_file.DesignFileError(f"{path}: [scenario] {exc}") from None
        if duration is not None:
            opts["duration"] = float(duration)
        opts["reference"] = reference  # an experiment without r(t) of its own refuses one
        if isinstance(opts.get("duration"), (int, float)) and opts["duration"] * rate_hz > MAX_RUN_SAMPLES:
            raise design_file.DesignFileError(
                f"{path}: [scenario] duration = {opts['duration']:g} s at rate_hz = {rate_hz:g} is more than "
                f"{MAX_RUN_SAMPLES:.0e} samples; shorten it or lower the rate")
        try:
            scenario = make(plant, law, design, **opts)
        except (OptionError, TypeError) as exc:
            raise _in(path, "scenario", exc) from None
        own_duration = scenario.duration
        if duration is not None:  # the design's own length, for the report's "short run" (the scenario decides it)
            own_opts = {k: v for k, v in opts.items() if k != "duration"}
            if "duration" in cfg["scenario"]:
                own_opts["duration"] = cfg["scenario"]["duration"]
            own_duration = make(plant, law, design, **own_opts).duration
    if with_scenario and "campaign" in cfg:  # refused here, before any code is generated or run
        campaign_table.validate(cfg["campaign"], has_board=board_mod.applies(plant, law) is None,
                              where=f"{path}: [campaign]")
    return Stages(name=name or path.stem, path=path, cfg=cfg, plant=plant, reference=reference, design=design,
                  law=law, scenario=scenario, own_duration=own_duration if with_scenario else None)


def prepare(design_path, *, duration: float | None = None) -> Stages:
    """:func:`prepare_config` of a design file."""
    path = Path(design_path)
    return prepare_config(design_file.load(path), path, duration=duration)


def _json_safe(obj):
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else str(float(obj))
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


#: where a build keeps its numpy run for the design files that compare with it (under the output root)


def _disturbance_rms(scenario, duration: float) -> np.ndarray | None:
    """RMS per joint of the experiment's disturbance torque over ``duration`` (None without one)."""
    sim = scenario.simulator
    if not hasattr(sim, "disturbance_samples"):
        return None
    t = np.arange(int(round(duration / sim.period))) * sim.period  # as Scenario.n_steps
    w = np.asarray(sim.disturbance_samples(t), float)
    if w.size == 0 or not np.any(w):
        return None
    return np.sqrt(np.mean(w.reshape(len(t), -1) ** 2, axis=0))


def board_of(st: Stages):
    """``(BoardSpec, None)`` of a robot design from its ``[board]`` table, or ``(None, why not)``.

    r(k) on the board is what the experiment feeds the law: the design
    file's reference when the scenario's r(t) is that reference's (its
    closed form if it has one), the scenario's r(t) tabulated otherwise.
    """
    table = dict(st.cfg.get("board", {}))
    table.pop("requirements", None)  # the gates' (board_requirements), not the board layer's
    why = board_mod.applies(st.plant, st.law)
    if why is not None:
        if table:
            raise design_file.DesignFileError(f"{st.path}: [board] given, but the design has no board: {why}")
        return None, why
    sc = st.scenario
    ref = st.reference
    source = ref if (ref is not None and sc.reference == ref.r) else sc.reference
    try:
        # designed over the design's own experiment, verified over this build's run: a --duration build
        # checks the image the full one ships
        own = st.own_duration or sc.duration
        return board_mod.board_spec(table, st.plant, st.law, reference=source, duration=sc.duration,
                                    disturbance_rms=_disturbance_rms(sc, own), design_duration=own), None
    except OptionError as exc:
        raise _in(st.path, "board", exc) from None


#: loop samples the budget's cycle count runs in the emulated TM4C1294 (spread over the run; the step is
#: branch-free but for the wrapper's checks, so its cost varies by a few cycles: the
#: worst one counts)
BUDGET_SAMPLES = 25


def firmware_budget(art, spec, traj) -> tuple[dict | str, list]:
    """The image's budgets (codegen.budget: stack, flash, SRAM, cycles, load) and the check that gates them.

    The cycle count runs the image's own loop step in the emulated TM4C1294
    on inputs of this design's ideal-state run ``traj`` (or, without one,
    the scenario's start repeated): the ADC counts of its angles when the
    design has a board, its (x, r) otherwise. It runs before the measured
    loop, whose output latency it bounds (:func:`board_stages`).
    """
    from codegen import budget as budget_mod

    if not art.target_elf:
        return "skipped: no target build", [Check.not_applicable("budget", "no target build (the image's budgets "
                                                                         "need the ELF)")]
    idx = np.unique(np.linspace(0, len(traj.t) - 1, min(BUDGET_SAMPLES, len(traj.t))).astype(int))
    if spec is not None:
        samples = [spec.counts(traj.x[k, :spec.nq]) for k in idx]
    else:
        samples = [(traj.y[k], traj.r[k]) for k in idx]
    b = budget_mod.compute(art.out_dir, art.prefix, samples=samples)
    missed = budget_mod.misses(b)
    figures = (f"stack {b['stack_bytes']} B, flash {b['flash_bytes']} B, SRAM {b['sram_bytes']} B, "
               f"{b['cycles_per_step']:.0f} cycles per step (codegen.cycles) = {b['load_pct']:.3g} % of the period"
               + ("; MISSED: " + "; ".join(missed) if missed else "; every budget met"))
    return b, [Check("budget", not missed, figures)]


#: samples of the ideal-state run that price the step when a command has no run of its own (make fil,
#: make campaign): the step is branch-free but for the wrapper's checks, so its cycles hardly depend
#: on the state (the latency's margin covers the rest, verify.board.table.LATENCY_MARGIN)
TIMING_SAMPLES = 200
#: seconds of the image's loop the latency's emulated step time is read over (the robot held at its
#: start, r(k) running): the window firmware in the loop checks every step of in every build
#: (verify.board.firmware_loop.SYNTH_WINDOW_S), so the bound has seen the reference's own costly paths
EMULATED_WINDOW_S = 0.5


def board_timing(art, spec, traj_c=None, *, st: Stages | None = None):
    """The board as it writes its duty: ``(spec with its latency, latency, budget, budget checks)``.

    The budget's cycle count (:func:`firmware_budget` on the ideal-state run
    ``traj_c``, or the first :data:`TIMING_SAMPLES` of one run here on
    ``st``'s scenario) bounds the output latency
    (:func:`verify.board.table.output_latency`); the spec carries it
    (``BoardSpec.latency_s``), so that every loop run with it (the measured
    loop, firmware in the loop, the campaigns) sees the torque switch there
    inside each period.
    """
    if traj_c is None:
        traj_c = simulate(st.scenario, HostController(art), n_steps=min(st.scenario.n_steps(), TIMING_SAMPLES))
    budget, checks = firmware_budget(art, spec, traj_c)
    emulated = None
    if art.target_elf:  # the handler on the clock firmware in the loop checks it against, at the run's start
        from codegen.emulator import loop_step_cycles

        counts = spec.counts(np.asarray(traj_c.x[0], float)[:spec.nq])
        emulated = loop_step_cycles(art.target_elf, dict(zip(spec.adc_channels, (int(c) for c in counts))),
                                    periods=max(1, int(round(EMULATED_WINDOW_S / spec.period))),
                                    period_s=spec.period)
    latency = board_mod.output_latency(spec, budget, emulated)
    if latency["latency_cycles"] is None:  # no cycle count: the loops run with the duty a full period late
        return replace(spec, output_timing="next_tick", latency_s=None), latency, budget, checks
    return replace(spec, latency_s=latency["latency_s"]), latency, budget, checks


def timed_board(st: Stages, art, spec, traj_c=None, *, emit):
    """:func:`board_timing`, with a board's observer re-designed at the latency the image has.

    The observer predicts to the instant the torque lands (:mod:`synth.observer`): for
    ``end_of_step`` that is the image's own latency, known only from its cycle count. When it differs
    from the one the observer was printed with, the observer is re-designed at it
    (:func:`verify.board.table.retimed_observer`) and the image emitted again (``emit(spec) ->
    Artifacts``: the same law and board code, other constants in the observer), whose timing is then
    read anew. A board whose loops run with the duty a full period late (``next_tick``, or no cycle
    count) gets an observer that predicts a full period.

    Returns
    -------
    (Artifacts, BoardSpec, dict, dict, list)
        The image, its spec with the latency, the latency, the budget and the budget's checks.
    """
    timed, latency, budget, checks = board_timing(art, spec, traj_c, st=st)
    if timed.observer is None:
        return art, timed, latency, budget, checks
    want = timed.period if timed.output_timing == "next_tick" else latency["latency_s"]
    have = timed.observer.extra["observer_design"].latency_s
    if abs(want - have) <= OBSERVER_LATENCY_RTOL * timed.period:
        return art, timed, latency, budget, checks
    spec = board_mod.retimed_observer(replace(spec, output_timing=timed.output_timing), st.plant, st.law, want)
    art = emit(spec)
    timed, latency, budget, checks = board_timing(art, spec, traj_c, st=st)
    latency = dict(latency, observer_latency_s=want)
    return art, timed, latency, budget, checks


#: the observer's prediction horizon and the image's latency agree when within this fraction of the
#: period (ours: a millionth of T is ~10 ns at 100 Hz, a twelfth of a cycle)
OBSERVER_LATENCY_RTOL = 1e-6


def board_requirements(st: Stages):
    """The design file's ``[board.requirements]`` (:func:`verify.checks.requirements.requirements`)."""
    from ..checks.requirements import requirements

    try:
        return requirements(st.cfg.get("board", {}).get("requirements"))
    except OptionError as exc:
        raise _in(st.path, "board.requirements", exc) from None


def board_margins(st: Stages, spec, latency: dict, *, with_exact: bool = True) -> dict:
    """Disk and delay margins of the board's sampled-data loop at build time, and their gate.

    The loop as it runs (:func:`verify.checks.loop_margins.design_margins`): the
    plant linearized along r(t), the zero-order hold with the output latency,
    the board's velocity estimator, the law's Jacobians; gated against
    :func:`verify.checks.loop_margins.gate`'s stated minimums. A loop that cannot be
    linearized fails the gate with the reason.
    """
    from ..checks import loop_margins

    try:
        m = loop_margins.design_margins(st, spec, latency_s=latency["latency_s"])
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        return {"applies": True, "gate": {"pass": False, "text": f"the loop could not be linearized: {exc}"}}
    req = board_requirements(st)
    ok, text = loop_margins.gate(m, min_gain_db=req.gain_margin_db, min_phase_deg=req.phase_margin_deg,
                                 delay_over_latency=req.delay_over_latency, multiloop=req.multiloop, fix=None)
    if not ok and with_exact:  # the figures the advice is judged from (verify.driver.advice, in the pipeline)
        from ..checks.requirements import margin_slack as score

        exact = loop_margins.design_margins(st, spec, latency_s=0.0,
                                            estimator=loop_margins.VelocityEstimator("exact"))
        m["score"] = score(m, req)
        m["exact_state"] = {"multiloop": exact["multiloop"], "stable": exact["stable"], "score": score(exact, req)}
    m["applies"] = True
    m["gate"] = {"pass": bool(ok), "text": text}
    return m
