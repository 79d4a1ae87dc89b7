"""Build designs end to end: ``synth-build designs/*.toml`` (or ``python -m verify.driver.pipeline``).

For each design file: plant -> reference r(t) -> design -> law -> generated
C (host library and target firmware; for a robot design also the board
layer of its ``[board]`` table) -> closed loop with the law's numpy
implementation and with the host C in the loop (the ideal-state loop) ->
the measured loop (the host build's ``<p>_fw_step`` from ADC counts, with
the velocity estimate, r(k) made on the board and the board's output
latency: the loop that runs on the board; board readiness decides whether
its image ships, verify.checks.readiness) -> the compared design
and the variants the file declares -> checks -> metrics.json, plots,
report.md in ``build/<name>/``.

Verification gates the build: when any check fails (the C step against the
numpy step, the target build against the host build, the experiment's own
checks: joint range, constraints, barrier set), the design's build fails
with a message naming the check and its figures, the command exits
non-zero, and nothing is installed: the previous ``build/<name>/`` stays.
Everything is written to a temporary folder that replaces the old build
only when the whole build passed.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

import codegen
import plants
import synth
from codegen.board import STATUS_DRIVERS_OFF, STATUS_SENSOR_FAULT, HostBoard
from codegen.host import HostController
from synth import references
from codegen.printable import unprintable_operations
from synth import contract
from synth.errors import ContractError
from synth.options import OptionError

from ..board import assumptions as board_assumptions, table as board_mod, firmware_loop
from ..campaigns import campaign as campaign_mod
from . import advice, design_file
from ..loops import divergence, plant_sim, progress
from ..checks import golden, premises, readiness, tolerances
from ..loops.closed_loop import STATUS_OUTSIDE_CERTIFICATE, simulate
from ..loops.controllers import FirmwareController, NumpyController
from ..checks.per_step import (certificate_comparison, host_certificate, host_step_from_state, observer_inputs,
                               observer_per_step, per_step_comparison, processor_in_the_loop)
from ..loops.numpy_runs import load_numpy_run, numpy_run_key, process_alive, store_numpy_run
from ..checks.metrics import trajectory_agreement, tracking_metrics
from ..reporting.report import plot_campaign, plot_firmware_loop, plot_measured_loop, plot_tracking, write_report
from ..reporting.verdict import console_line, refused_line
from ..scenarios import Check, Compared, scenario_module
from .stages import (MAX_RUN_SAMPLES, Stages, VerificationFailed, _json_safe, board_margins, board_of, board_timing,  # noqa: F401
                     board_requirements, firmware_budget, prepare, prepare_config, timed_board)


#: two designs' periods are one rate when they agree to round-off of 1 / rate_hz
SAME_PERIOD_RTOL = 1e-12
#: fault injection for the kill tests: the build kills itself (SIGKILL) at the named point
KILL_AT_ENV = "SYNTH_BUILD_KILL_AT"


def _fault_point(name: str) -> None:
    if os.environ.get(KILL_AT_ENV) == name:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


#: what a stage's numbers can raise: numpy's linear algebra, overflow, a diverged loop (verify.loops.divergence),
#: a step that raised inside a loop (verify.loops.closed_loop.StepRaised); each becomes a BuildFailed
NUMERIC_ERRORS = (np.linalg.LinAlgError, ArithmeticError)


class BuildFailed(RuntimeError):
    """A stage of a build failed on its numbers: the message names the design, the stage and the cause.

    Attributes
    ----------
    design : str
    stage : str
    cause : BaseException
    """

    def __init__(self, design, stage: str, cause: BaseException):
        self.design, self.stage, self.cause = str(design), stage, cause
        # a LoopDiverged says so itself; any other cause is named by its class
        what = "" if isinstance(cause, divergence.LoopDiverged) else f"{type(cause).__name__}: "
        super().__init__(f"{design}: the build stopped in stage '{stage}': {what}{cause}; nothing installed")


#: what a build refuses with (its console line says "refused"; verify.driver.refused writes its figures): bad
#: input and design problems (ValueError: DesignFileError, OptionError, DesignError, ContractError), a failed check,
#: a stage that failed on its numbers, a build of the generated C that failed its gates; anything else is a defect
REFUSALS = (ValueError, VerificationFailed, BuildFailed, codegen.CodegenError)


NUMPY_RUNS_DIR = ".numpy_runs"


def compared_by_others(st: Stages) -> bool:
    """Whether another design file in this one's folder names it in ``compare_with`` (its numpy run is kept)."""
    for other in st.path.parent.glob("*.toml"):
        if other.stem == st.path.stem:
            continue
        try:
            names = design_file.read(other).get("compare_with")
        except (OSError, ValueError):  # a broken file fails its own build, not this one
            continue
        if st.path.stem in ([names] if isinstance(names, str) else (names or [])):
            return True
    return False


def compared_run(st: Stages, *, duration: float | None = None, run_cache: Path | None = None) -> Compared | None:
    """The design named by ``compare_with``, built from its own file and run in this scenario.

    A list of names gives the first as the Compared and the rest, each built
    and run the same way, as its ``others``. With ``run_cache``, a run the
    compared design's own build kept there under the same key
    (:func:`verify.loops.numpy_runs.numpy_run_key`: code, design file, integrator,
    x0, r(k)) is read instead of computed again.
    """
    names = st.cfg.get("compare_with")
    if names is None:
        return None
    first, *rest = [names] if isinstance(names, str) else names
    return replace(_compared_one(st, first, duration, run_cache),
                   others=tuple(_compared_one(st, other, duration, run_cache) for other in rest))


def _compared_one(st: Stages, other: str, duration: float | None, run_cache: Path | None = None) -> Compared:
    opath = st.path.parent / f"{other}.toml"
    if not opath.is_file():
        raise design_file.DesignFileError(f"{st.path}: compare_with = {other!r}: no design file {opath}")
    ost = prepare_config(design_file.load(opath), opath, duration=duration, with_scenario=False)
    same = (type(ost.plant) is type(st.plant) and getattr(ost.plant, "name", None) == getattr(st.plant, "name", None)
            and (ost.law.nx, ost.law.nr, ost.law.nu) == (st.law.nx, st.law.nr, st.law.nu))
    if not same:
        raise design_file.DesignFileError(
            f"{st.path}: compare_with = {other!r}: that design has another plant or signal layout "
            f"({getattr(ost.plant, 'name', '?')}, nx/nr/nu = {ost.law.nx}/{ost.law.nr}/{ost.law.nu}) than this one "
            f"({getattr(st.plant, 'name', '?')}, {st.law.nx}/{st.law.nr}/{st.law.nu}); compare designs of one plant")
    if not np.isclose(ost.law.period, st.law.period, rtol=SAME_PERIOD_RTOL, atol=0.0):
        raise design_file.DesignFileError(
            f"{st.path}: compare_with = {other!r} runs at {1 / ost.law.period:g} Hz, this design at "
            f"{1 / st.law.period:g} Hz; the scenario holds one rate")
    key = numpy_run_key(st.scenario, ost.law, opath.read_text(encoding="utf-8")) if run_cache else None
    traj = load_numpy_run(run_cache, other, key, st.scenario) if key else None
    if traj is None:
        traj = simulate(st.scenario, NumpyController(ost.law))
    return Compared(design_name=other, family=ost.cfg["law"]["family"], law=ost.law, design=ost.design,
                    trajectory=traj)


def variant_rows(st: Stages, *, duration: float | None = None) -> list:
    """Build and run every variant the design file declares (numpy implementation in the loop).

    A grid point whose design has no solution is recorded with its error;
    a plain variant that fails is an error of the build.
    """
    rows = []
    cfg = {k: v for k, v in st.cfg.items() if k != "board"}  # variants run the numpy step: no board
    for v in design_file.variants(cfg, st.path):
        row = {"name": v.name, "grid": v.grid, "paper": v.paper, "metrics": None, "error": None}
        try:
            vst = prepare_config(v.cfg, st.path, duration=duration, name=f"{st.name}[{v.name}]")
        except synth.DesignError as exc:
            if not v.in_grid:
                raise
            row["error"] = str(exc)
            rows.append(row)
            continue
        traj = simulate(vst.scenario, NumpyController(vst.law))
        sc = vst.scenario
        row["metrics"] = (sc.variant_metrics(traj) if sc.variant_metrics
                          else tracking_metrics(traj, sc.output_names))
        rows.append(row)
    return rows


def _codegen_checks(per_step: dict, pil) -> list:
    b = per_step["bound"]
    where = (f" (sample {b['at_sample']}, u[{b['output']}]: |du| = {b['err_at_worst']:.3g}, bound "
             f"{b['bound_at_worst']:.3g})" if b["at_sample"] is not None else "")
    unbounded = f"; no bound at {b['unbounded']} entries" if b["unbounded"] else ""
    checks = [Check("per_step", per_step["pass"],
                    f"generated C vs numpy step from identical (x, r, z) over {per_step['samples']} samples: "
                    f"max |du| = {per_step['max_rel_u']:.3g} of the input scale {per_step['u_scale']:.4g}; "
                    f"worst |du| / float32 bound = {b['max_ratio']:.3g}{where}{unbounded} "
                    f"(verify.checks.step_bound; must be <= 1)")]
    if not isinstance(pil, dict):
        checks.append(Check.not_applicable("pil", "no target build (the ELF was not built: see Generated code)"))
    else:
        checks.append(Check("pil", pil["pass"],
                            f"target ELF vs host C over {pil['samples']} samples: max |du| = "
                            f"{pil['max_eps_of_scale']:.3g} float32 eps of the input scale (tolerance "
                            f"{tolerances.PIL_MAX_EPS_OF_SCALE:g}), status mismatches {pil['status_mismatches']}"))
    return checks


def certificate_gate(law, controller, traj_c) -> tuple[dict, list]:
    """Metrics ``certificate`` and the gated Check "certificate" of a generated-C run (issue 13 item 3).

    With a certificate: the C monitor vs its numpy twin at every sample and the
    OUTSIDE_CERTIFICATE bits vs the numpy margin's sign
    (:func:`verify.checks.per_step.certificate_comparison`). Without: the bit is
    never set in the run.
    """
    if law.certificate is None:
        bits = int(np.sum((np.asarray(traj_c.status, dtype=int) & STATUS_OUTSIDE_CERTIFICATE) != 0))
        m = {"applies": False, "reason": "the law has no certificate", "status_bit_count": bits}
        if bits:  # a law without a certificate must never raise the bit: that is a failure, not "does not apply"
            return m, [Check("certificate", False, f"no certificate, yet OUTSIDE_CERTIFICATE set in {bits} samples "
                                                   "(must be 0)")]
        return m, [Check.not_applicable("certificate", "the law has no certificate (OUTSIDE_CERTIFICATE never "
                                                       "set in the run, as it must not be)")]
    # the host build's monitor on the run's rows, rounded to float32 once (a duck-typed monitor as it is)
    monitor = host_certificate(controller) if isinstance(controller, HostController) else controller.certificate
    m = certificate_comparison(law, traj_c, monitor)
    return m, [Check("certificate", m["pass"],
                     f"C monitor vs numpy certificate over {m['samples']} samples: max |dm| / (1 + |m|) = "
                     f"{m['max_rel_diff']:.3g} (tolerance {m['tolerance']:g}); min margin {m['min_margin']:.4g} "
                     f"at t = {m['min_margin_t']:.4g} s; negative in {m['negative_samples']} samples, "
                     f"OUTSIDE_CERTIFICATE set in {m['status_bit_count']} "
                     f"({m['within_tolerance_of_zero']} within the tolerance of 0, "
                     f"{m['bit_mismatches']} mismatches)")]


def _recover(out_root: Path, name: str) -> None:
    """Undo what a killed build of ``name`` left: restore a set-aside last good build, remove temporaries.

    A build works in ``.<name>.<pid>.*`` and, while installing, sets the old
    build aside as ``.<name>.old.<pid>``; folders of a process that is no
    longer running are left-overs of a kill.
    """
    final = out_root / name
    # ours (.<name>.<pid>.*, .<name>.old.<pid>) and codegen's inside them (..<name>.<pid>.*.tmp-*)
    for d in sorted([*out_root.glob(f".{name}.*"), *out_root.glob(f"..{name}.*")]):
        parts = d.name.lstrip(".")[len(name) + 1:].split(".")
        pid = parts[1] if parts[0] == "old" and len(parts) > 1 else parts[0]
        if not pid.isdigit() or process_alive(int(pid)) and int(pid) != os.getpid():
            continue
        if parts[0] == "old" and not final.exists():
            d.rename(final)  # the kill came between the two renames: the last good build comes back
        else:
            shutil.rmtree(d, ignore_errors=True)


def _prefixed(check: Check, label: str) -> Check:
    return replace(check, name=f"{label}: {check.name}")


def measured_loop(st: Stages, art, spec, traj_c) -> tuple:
    """Run the measured loop and check it: ``(metrics, gating checks, trajectory)``.

    Checks: ``board_reference`` (r(k) of the board against the experiment's
    r(t) at every sample; gates: the board's r(k) is an implementation of
    the experiment's), and in the metrics ``measured_loop: safe_state`` (the
    nominal run never puts the drivers off) and the experiment's own checks
    on the measured run (``measured_loop: joint_range`` ...): those are board
    readiness (:mod:`verify.checks.readiness`), which gates the build unless the
    design file says ``[board] measured_loop = "report"``.
    """
    sc, law = st.scenario, st.law
    mode = st.cfg.get("board", {}).get("measured_loop", "gate")
    hb = HostBoard(art.host_lib, art.prefix, spec, nx=law.nx, nr=law.nr, nz=law.nz)
    ctrl = FirmwareController(hb)
    traj = simulate(sc, ctrl)
    n_run = len(traj.t)
    ref = board_mod.reference_agreement(spec, hb.reference, sc.reference,
                                        n_samples=min(n_run, spec.reference.n_samples), r_many=sc.references)
    checks = [Check("board_reference", ref["pass"],
                    f"r(k) made on the board ({ref['kind']}) against the experiment's r(k T) at {ref['samples']} "
                    f"samples: worst error {ref['max_error_over_tolerance']:.3g} of its tolerance "
                    f"({ref['tolerance_rule']})")]
    status = np.asarray(ctrl.log["status"], dtype=int)
    off = np.flatnonzero(status & STATUS_DRIVERS_OFF)
    first = None
    if off.size:
        k = int(off[0])
        reasons = [name for bit, name in ((STATUS_SENSOR_FAULT, "sensor fault"), (4, "law fault"),
                                          (2, "non-finite input")) if status[k] & bit]
        first = {"sample": k, "t": float(traj.t[k]), "status": int(status[k]), "reason": ", ".join(reasons),
                 "counts": np.asarray(ctrl.log["counts"][k]).tolist()}
    own = [Check("safe_state", off.size == 0,
                 "the drivers stayed on over the run" if off.size == 0 else
                 f"drivers off from sample {first['sample']} (t = {first['t']:.4g} s, {first['reason']}, counts "
                 f"{first['counts']}) to the end: {off.size} of {n_run} samples")]
    runs = {"measured_loop": traj}
    scen = {}
    if sc.checks:
        scen = sc.extra_metrics(runs, None) if sc.extra_metrics else {}
        own += list(sc.checks(runs, scen))
    own = [_prefixed(c, "measured_loop") for c in own]
    n = spec.nq
    xb = np.asarray(ctrl.log["x_board"])
    # what the law got against the state it stood for: an observer's is the state when the torque lands,
    # a lead of L into the period (the plant's state there interpolated between the samples)
    lead = 0.0 if spec.observer is None else spec.observer.extra["observer_design"].latency_s / spec.period
    x_at = traj.x[:-1] + lead * (traj.x[1:] - traj.x[:-1])
    v_err = xb[:, n:] - x_at[:, n:2 * n]
    q_err = xb[:, :n] - x_at[:, :n]
    ideal = tracking_metrics(traj_c, sc.output_names)
    measured = tracking_metrics(traj, sc.output_names)
    metrics = {
        "applies": True, "gated": mode == "gate", "mode": mode,
        "board": spec.summary(), "notes": list(spec.notes),
        "tracking": measured,
        "difference_from_ideal": trajectory_agreement(traj_c, traj),
        "rms_error_ratio_to_ideal": [m / i if i > 0 else float("nan")
                                     for m, i in zip(measured["rms_error"], ideal["rms_error"])],
        "sensor_fault_samples": int(np.count_nonzero(status & STATUS_SENSOR_FAULT)),
        "drivers_off_samples": int(off.size), "first_drivers_off": first,
        "velocity_estimate": {"rms_error": np.sqrt((v_err ** 2).mean(axis=0)).tolist(),
                              "max_abs_error": np.abs(v_err).max(axis=0).tolist()},
        "angle_measurement": {"max_abs_error": np.abs(q_err).max(axis=0).tolist(),
                              "rad_per_count": list(spec.rad_per_count)},
        "reference": ref,
        "resolution": readiness.board_resolution(spec, traj_c, v_err),
        "scenario": scen,  # the experiment's figures of the measured run (those its checks read)
        "checks": [c.as_dict() for c in checks + own],
    }
    if spec.observer is not None:  # the observer's C against its twin: generated code, gated as the law's is
        obs, obs_check = observer_gate(spec, art, hb, ctrl.log, first)
        metrics["observer"] = obs
        checks.append(obs_check)
    # the loop's own checks are board readiness (verify.checks.readiness), which decides whether they gate
    return metrics, checks, traj


def observer_gate(spec, art, hb, log, first_off) -> tuple[dict, Check]:
    """``observer_per_step``: the board's observer C vs its numpy twin over the measured loop's samples."""
    n_on = len(log["counts"]) if first_off is None else first_off["sample"]
    X = observer_inputs(np.asarray(log["counts"])[:n_on], np.asarray(log["tau_cmd"])[:n_on], hb.measure)
    m = observer_per_step(spec.observer, X, host_step_from_state(HostController(art, part="observer")),
                          period=spec.period)
    m.pop("u_err")
    b = m["bound"]
    m["design"] = spec.observer.extra["observer"]
    return m, Check("observer_per_step", bool(m["pass"]),
                    f"the board's observer (C) vs its numpy twin (Pinocchio's ABA) from identical inputs over "
                    f"{m['samples']} samples of the measured loop: max |dx| = {m['max_abs_u']:.3g} (worst "
                    f"{b['max_ratio']:.3g} of its float32 bound, verify.checks.step_bound; must be <= 1)")


def build_scope(st: Stages, campaign: dict, command: str, firmware_loop=None) -> dict:
    """metrics ``scope``: this build's run, campaign and firmware in the loop against the design's own run and
    the statement's N."""
    from ..reporting.report import verification_scope

    table = st.cfg.get("campaign") or {}
    return verification_scope(command=command, run_s=st.scenario.duration, design_run_s=st.own_duration,
                              campaign=campaign, full_campaign_run_s=table.get("duration") or st.own_duration,
                              firmware_loop=firmware_loop)


def _call_text(design_path, out_root, duration) -> str:
    """A direct call of :func:`build`, as its report names it."""
    args = [repr(str(design_path)), repr(str(out_root))] + ([f"duration={duration:g}"] if duration is not None else [])
    return f"verify.driver.pipeline.build({', '.join(args)})"


def _golden_not_checked(design_path: Path, duration) -> str:
    """Why :func:`verify.checks.golden.compare` had nothing to compare (the "golden" check does not apply)."""
    sec = golden.section(duration)
    if sec is None:
        return (f"no golden figures for a {duration:g} s run (designs/golden/ pins the design's own run length "
                f"and the {golden.SHORT_DURATION:g} s window of the end-to-end test)")
    return f"{golden.golden_path(design_path).name} has no {sec!r} figures (`make golden` writes them)"


def _install(tmp: Path, final: Path) -> None:
    """Replace ``final`` by ``tmp`` by two renames; a kill at any point leaves a complete build.

    Between the renames the last good build is ``.<name>.old.<pid>``, which
    the next build of the design puts back (:func:`_recover`) if no new one
    was installed.
    """
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old.{os.getpid()}")
        final.rename(old)
    _fault_point("between_renames")
    tmp.rename(final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def build(design_path, out_root="build", *, duration: float | None = None, update_golden: bool = False,
          with_plots: bool = True, check_golden: bool = True, command: str | None = None,
          cfg: dict | None = None, name: str | None = None, advise: bool = True) -> Path:
    """Build one design into ``out_root/<name>/`` and return that folder.

    Parameters
    ----------
    design_path : path
        The design TOML file; ``<name>`` is its stem.
    out_root : path
        Parent of the build folders.
    duration : float, optional
        Shorten every run to this many seconds (tests, quick checks).
    update_golden : bool
        Rewrite the design's golden figures from this build instead of
        checking them (``make golden``; review the diff).
    with_plots : bool
        Draw the plots of report.md (False: the report says none were drawn;
        the end-to-end test's short builds, where matplotlib is half the time).
    check_golden : bool
        Hold the figures to the golden file (False: the perturbation
        recorder's builds, whose figures are what it measures).
    command : str, optional
        The command that asked for this build, named at the top of its
        report (default: this call, ``verify.driver.pipeline.build(...)``).
    cfg : dict, optional
        Build this configuration instead of the file's (a tuning candidate:
        :mod:`verify.driver.tune`); relative paths still resolve against
        ``design_path``'s folder.
    name : str, optional
        With ``cfg``: the build folder's name (default: the file's stem).
    advise : bool
        When the margins gate fails, measure the knobs one step away (:mod:`verify.driver.advice`) and the law's
        own exact-state loop (False: a tuning candidate, whose advice is the search's table).

    Raises
    ------
    VerificationFailed
        A check failed; nothing was installed.
    BuildFailed
        A stage failed on its numbers (a diverged loop, a numpy or linear-algebra error): names the
        design, the stage and the cause; nothing was installed.
    synth.DesignError, synth.errors.ContractError, ValueError, ...
        The design could not be built (nothing was installed).
    """
    stage = ["prepare: plant, reference, design, law, scenario"]  # what the build is doing, for BuildFailed
    seen = {}  # what the build reached (its stages, board, metrics): a refusal shows it (verify.driver.refused)
    try:
        return _build(design_path, out_root, stage, seen, duration=duration, update_golden=update_golden,
                      with_plots=with_plots, check_golden=check_golden, command=command, cfg=cfg, name=name,
                      advise=advise)
    except NUMERIC_ERRORS as exc:  # numbers a stage could not handle: name the design, the stage and the cause
        failure = BuildFailed(design_path, stage[0], exc)
        _record_refusal(failure, design_path, out_root, seen, command or _call_text(design_path, out_root, duration))
        raise failure from exc
    except REFUSALS as exc:
        _record_refusal(exc, design_path, out_root, seen, command or _call_text(design_path, out_root, duration))
        raise


def _record_refusal(exc: BaseException, design_path, out_root, seen: dict, command: str) -> None:
    """``<out>/<design>/refused.md`` of a refusal (:func:`verify.driver.refused.record`), named on ``exc``."""
    from . import refused

    try:
        exc.refusal_record = refused.record(design_path, out_root, exc, command=command, st=seen.get("st"),
                                            metrics=seen.get("metrics"), has_board=seen.get("has_board"))
    except Exception as err:  # the page is the refusal's evidence, not the refusal: never hide the refusal behind it
        exc.refusal_record = None
        exc.add_note(f"(its refused.md could not be written: {type(err).__name__}: {err})")


def _build(design_path, out_root, stage: list, seen: dict, *, duration, update_golden, with_plots, check_golden,
           command, cfg=None, name=None, advise=True) -> Path:
    """:func:`build`'s stages; ``stage[0]`` says which one runs, ``seen`` keeps what a refusal shows."""
    st = seen["st"] = (prepare(design_path, duration=duration) if cfg is None else
                       prepare_config(design_file.validate(cfg, design_path), design_path, duration=duration,
                                      name=name))
    cfg, name, design, law, scenario = st.cfg, st.name, st.design, st.law, st.scenario
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    _recover(out_root, name)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.{os.getpid()}.", dir=out_root))
    try:
        stage[0] = "code generation"
        spec, no_board = board_of(st)
        seen["has_board"] = spec is not None
        art = codegen.emit(law, tmp, prefix=cfg["codegen"]["prefix"], target=cfg["codegen"].get("target", True),
                           board=spec)
        _fault_point("after_codegen")
        stage[0] = "closed loop: the numpy step"
        traj_np = simulate(scenario, NumpyController(law))
        divergence.check_run(traj_np, st.plant, "numpy step", law.z_names)
        run_cache = out_root / NUMPY_RUNS_DIR
        if compared_by_others(st):  # a design that compares with this one reads it instead of running it again
            store_numpy_run(run_cache, name, numpy_run_key(scenario, law, st.path.read_text(encoding="utf-8")),
                            traj_np)
        stage[0] = "closed loop: the generated C"
        traj_c = simulate(scenario, HostController(art))
        divergence.check_run(traj_c, st.plant, "generated C", law.z_names)
        stage[0] = "per-step comparison (C step vs numpy step)"
        per_step = per_step_comparison(law, traj_c, host_step_from_state(HostController(art)))
        per_step.pop("u_err")    # judged at every sample against its own bound (verify.checks.step_bound)
        runs = {"numpy": traj_np, "generated_c": traj_c}
        pil = None
        stage[0] = "processor in the loop"
        if art.target_elf:
            from codegen.pil import PilController

            pil = processor_in_the_loop(PilController(art), traj_c, u_scale=per_step["u_scale"])
            pil["tolerance_eps_of_scale"] = tolerances.PIL_MAX_EPS_OF_SCALE
            pil["pass"] = bool(pil["max_eps_of_scale"] <= tolerances.PIL_MAX_EPS_OF_SCALE
                               and pil["status_mismatches"] == 0)
        stage[0] = "compared design"
        compared = compared_run(st, duration=duration, run_cache=run_cache)
        stage[0] = "the experiment's checks"
        scen_metrics = scenario.extra_metrics(runs, compared) if scenario.extra_metrics else {}
        checks = _codegen_checks(per_step, pil)
        certificate, cert_checks = certificate_gate(law, HostController(art), traj_c)
        checks += cert_checks
        if scenario.checks:
            checks += list(scenario.checks(runs, scen_metrics))
        stage[0] = "measured loop"
        if spec is not None:
            # the loops of the board see the torque when the board writes it (output latency)
            art, spec, latency, budget, budget_checks = timed_board(
                st, art, spec, traj_c, emit=lambda s: codegen.emit(law, tmp, prefix=cfg["codegen"]["prefix"],
                                                                   target=cfg["codegen"].get("target", True),
                                                                   board=s))
            measured, measured_checks, traj_m = measured_loop(st, art, spec, traj_c)
            measured["output_latency"] = latency
            assumed = board_assumptions.assess(st.cfg.get("board", {}), spec, measured.get("resolution"))
            checks += measured_checks
            margins = board_margins(st, spec, latency, with_exact=advise)
            if advise and not margins.get("gate", {}).get("pass", True) and "score" in margins:
                # what to change: the knobs one step away that were measured to help (verify.driver.advice)
                margins["gate"]["text"] += "; " + advice.margin_advice(st, spec, base_score=margins["score"],
                                                                        exact_score=margins["exact_state"]["score"])
        else:
            latency, margins, assumed = None, {"applies": False, "reason": no_board}, None
            budget, budget_checks = firmware_budget(art, None, traj_c)
            measured, traj_m = {"applies": False, "reason": no_board}, None
            checks.append(Check.not_applicable("measured_loop", f"no board layer: {no_board}"))
        checks += budget_checks
        # firmware in the loop: the whole image against the plant (verify.board.firmware_loop)
        stage[0] = "firmware in the loop"
        fil, fil_checks, fil_run = (firmware_loop.gate(st, art, spec, measured=traj_m) if spec is not None
                                    else ({"applies": False, "reason": no_board},
                                          [Check.not_applicable("firmware_in_the_loop", f"no board layer: {no_board}")],
                                          None))
        checks += fil_checks
        # the short robustness campaign (verify.campaigns.campaign): drawn plants, noise, the measured loop
        stage[0] = "campaign"
        camp = campaign_mod.stage(st, art, spec, short=True)
        checks += camp.checks
        # what the certificate's proof needs, judged on the runs above (verify.checks.premises; issue 29)
        stage[0] = "certificate premises"
        cert_premises = premises.assess(law, scenario, runs=runs, measured_metrics=measured, campaign=camp.metrics,
                                        measured=None if traj_m is None else (traj_m, spec.switch_at is not None))
        # board readiness: the image ships only when the loop that runs on the board passes
        ready = readiness.assess(measured=measured, fil=fil, campaign=camp.metrics, latency=latency,
                                 margins=margins.get("gate"),
                                 requirements=board_requirements(st) if spec is not None else None,
                                 torque_scale=spec.torque_scale if spec is not None else 1.0)
        if ready["applies"]:
            ready_check = Check("board readiness", ready["ready"],
                                "ready to flash" if ready["ready"] else "not ready to flash: " + "; ".join(
                                    ready["reasons"]))
            if st.cfg.get("board", {}).get("measured_loop", "gate") == "gate":
                checks.append(ready_check)
            elif not ready["ready"]:  # "report": the design file says why, beside it
                ready["design_file_reason"] = readiness.design_file_reason(st.path)
        stage[0] = "variants"
        rows = variant_rows(st, duration=duration)
        vsummary, vlines = (scenario.variants_summary(rows) if (rows and scenario.variants_summary) else ({}, []))
        stage[0] = "metrics and report"
        manifest = json.loads(Path(art.manifest).read_text())
        tracking = {"numpy": tracking_metrics(traj_np, scenario.output_names),
                    "generated_c": tracking_metrics(traj_c, scenario.output_names)}
        if compared is not None:
            tracking[f"compared:{compared.design_name}"] = tracking_metrics(compared.trajectory, scenario.output_names)
        metrics = _json_safe({
            "design": name,
            "title": cfg.get("title", name),
            "duration_s": scenario.duration,
            "law": {"family": cfg["law"]["family"], "source": law.source, "period_s": law.period,
                    "nx": law.nx, "nr": law.nr, "nz": law.nz, "nu": law.nu},
            "design_summary": design.summary(),
            "tracking": tracking,
            "per_step": per_step,
            "certificate": certificate,
            "certificate_premises": cert_premises,
            "agreement": trajectory_agreement(traj_np, traj_c),
            "pil": pil if pil is not None else "skipped: no target build",
            "compared_with": compared.design_name if compared is not None else None,
            "scenario": scen_metrics,
            "measured_loop": measured,
            "board_readiness": ready,
            "board_assumptions": assumed,
            "loop_margins": margins,
            "budget": budget,
            "firmware_in_the_loop": fil,
            "campaign": camp.metrics,
            "variants": rows,
            "variants_summary": vsummary,
            "scope": build_scope(st, camp.metrics, command or _call_text(design_path, out_root, duration), fil),
            "codegen": {"prefix": art.prefix, "digest": art.digest,
                        "target": "built" if art.target_elf else manifest.get("target", "skipped"),
                        "sizes": art.sizes},
        })
        if not update_golden and check_golden:
            res = golden.compare(st.path, metrics, duration)
            checks.append(Check("golden", res[0], res[1]) if res is not None else
                          Check.not_applicable("golden", _golden_not_checked(st.path, duration)))
        else:
            checks.append(Check.not_applicable("golden", "not checked in this build (" + (
                "--update-golden: this build rewrote them)" if update_golden else "--no-golden)")))
        metrics["checks"] = [c.as_dict() for c in checks]
        metrics["verification"] = "pass" if all(c.passed for c in checks) else "fail"
        failed = [c for c in checks if not c.passed]
        if failed:
            seen["metrics"] = metrics
            raise VerificationFailed(name, failed)
        if update_golden:
            golden.update(st.path, metrics, duration)
        plot_runs = dict(runs)
        if compared is not None:
            plot_runs[f"{compared.design_name} (numpy)"] = compared.trajectory
        plots = []
        if with_plots:
            plots = plot_tracking(plot_runs, tmp, output_names=scenario.output_names, u_names=law.u_names,
                                  u_max=law.u_max, title=name)
        if with_plots and scenario.extra_plots:
            plots += scenario.extra_plots(runs, compared, tmp)
        if with_plots and traj_m is not None:
            plots += plot_measured_loop({"ideal state (generated C)": traj_c, "measured loop (fw_step)": traj_m},
                                        tmp, output_names=scenario.output_names, u_names=law.u_names,
                                        u_max=law.u_max, title=name)
        if with_plots and fil_run is not None and fil_run.trajectory is not None:
            plots += plot_firmware_loop(fil_run, tmp, output_names=scenario.output_names, u_names=law.u_names,
                                        u_max=law.u_max, title=name)
        if with_plots and camp.results:
            plots += plot_campaign(camp.results, camp.worst, traj_m, tmp, output_names=scenario.output_names,
                                   title=name, stable_error=camp.metrics.get("stable_error"))
        if camp.results:
            (tmp / "campaign_runs.json").write_text(json.dumps(_json_safe(camp.results), indent=1) + "\n")
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
        write_report(tmp, name=name, title=cfg.get("title", name), design=design, law=law,
                     scenario=scenario, metrics=metrics, plots=plots, variant_lines=vlines)
        if ready["applies"] and not ready["ready"]:  # "report": the host C and the report, no image
            readiness.withhold_image(tmp / "firmware", ready)
        _fault_point("before_install")
        _install(tmp, out_root / name)
        return out_root / name
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _prog() -> str:
    """How this process was started, as a user would type it."""
    return "synth-build" if Path(sys.argv[0]).name == "synth-build" else "python -m verify.driver.pipeline"


def write_summary(out_root: Path, failures: dict | None = None, *, command: str | None = None) -> Path:
    """``out_root/summary.md``: one row per built design, from its metrics.json, and the failures.

    Each row says what the build verified (its run length against the design's own, its campaign's runs
    against the statement's N, "short run" where either is shorter: :func:`verify.reporting.report.summary_text`);
    the page names ``command`` as the one that wrote it (default: this process's command line).
    """
    from ..reporting.report import summary_text

    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    metrics = [json.loads(f.read_text()) for f in sorted(out_root.glob("*/metrics.json"))]
    command = command or " ".join([_prog(), shlex.join(sys.argv[1:])])
    path = out_root / "summary.md"
    path.write_text(summary_text(metrics, failures or {}, command=command), encoding="utf-8")
    return path


def _build_one(design: Path, out_root: Path, duration, update_golden: bool = False, with_plots: bool = True,
               check_golden: bool = True, command: str | None = None):
    """Build one design and return ``(design, ok, one-line result)`` (runs in a worker process)."""
    t0 = time.perf_counter()
    try:
        out = build(design, out_root, duration=duration, update_golden=update_golden, with_plots=with_plots,
                    check_golden=check_golden, command=command)
    except Exception as exc:  # report every design, then fail
        return design, False, refused_line(design, exc, refusal=isinstance(exc, REFUSALS),
                                           record=getattr(exc, "refusal_record", None))
    m = json.loads((out / "metrics.json").read_text())
    return design, True, console_line(m, report=out / "report.md", seconds=time.perf_counter() - t0)


def _expected_work(design: Path) -> float:
    """A rough cost of a design's build: plant integration steps of one run (duration x rate x substeps).

    Only orders the parallel build (longest first, so the two 50 s biped
    runs do not start last); a file that cannot be read sorts first and
    fails there, as it would anyway.
    """
    try:
        cfg = design_file.read(design)
        rate = float(cfg["law"]["rate_hz"])
        scen = cfg.get("scenario", {}).get("options", cfg.get("scenario", {}))
        ref = cfg.get("reference", {}).get("options", cfg.get("reference", {}))
        duration = float(scen.get("duration", ref.get("duration", 1.0)))
        substeps = float(scen["substeps"]) if "substeps" in scen else (
            1.0 / (rate * float(scen["rk4_step"])) if "rk4_step" in scen else 1.0)
        return duration * rate * substeps
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
        return float("inf")


def _worker_init(lines) -> None:
    """Each worker process of the parallel build draws its progress bars on its own terminal line."""
    with lines.get_lock():
        progress.set_line(lines.value)
        lines.value += 1


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="synth-build", description=__doc__.splitlines()[0])
    parser.add_argument("designs", nargs="+", type=Path, help="design TOML files")
    parser.add_argument("--out", type=Path, default=Path("build"), help="output root (default: build)")
    parser.add_argument("--duration", type=float, default=None,
                        help="shorten every run to this many seconds (quick checks; each report states it)")
    parser.add_argument("--jobs", type=int, default=1, help="designs built in parallel, one process each (default 1)")
    parser.add_argument("--update-golden", action="store_true",
                        help="rewrite designs/golden/<design>.json from these builds (review the diff)")
    parser.add_argument("--no-plots", dest="plots", action="store_false",
                        help="draw no plots (quick checks; report.md says none were drawn)")
    parser.add_argument("--no-golden", dest="check_golden", action="store_false",
                        help="do not hold the figures to designs/golden/ (the perturbation recorder, "
                             "python -m verify.campaigns.perturb --record)")
    parser.add_argument("--command", default=None,
                        help="the command named in summary.md and each report as the one that wrote them "
                             "(default: this command line; `make synth` passes its own name)")
    parser.add_argument("--tune", action="store_true",
                        help="search the options the design is free to choose against the board's gates (its [tune] "
                             "table; verify.driver.tune), build the chosen candidate and write tuned.toml beside it")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help=f"where compiled plant integrators are kept (default: ${plant_sim.CACHE_ENV}, else "
                             "the user cache folder: $XDG_CACHE_HOME/synth-toolchain or ~/.cache/synth-toolchain)")
    args = parser.parse_args(argv)
    argv = sys.argv[1:] if argv is None else list(argv)
    command = args.command or " ".join([_prog(), shlex.join(map(str, argv))])
    if args.cache_dir is not None:  # the workers (spawned, they inherit the environment) and this process
        os.environ[plant_sim.CACHE_ENV] = str(args.cache_dir.resolve())
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration must be a positive number of seconds, got {args.duration}")
    failures = {}

    def report(design, ok, line):
        print(f"== {design}", flush=True)
        print(line, file=sys.stdout if ok else sys.stderr, flush=True)
        if not ok:
            failures[str(design)] = line

    if args.tune:
        from . import tune

        for d in args.designs:
            print(f"tuning {d} ...", flush=True)
            try:
                res = tune.run(d, args.out, build=build, command=command, with_plots=args.plots,
                               duration=args.duration)
            except Exception as exc:  # report every design, then fail
                report(d, False, f"FAILED {d}: {type(exc).__name__}: {exc}")
                continue
            failed = str(res["build"]).startswith("failed")
            if res.get("no_board") is not None:
                report(d, not failed, f"   -> {res['build']}: no board, nothing to tune ({res['no_board']}); "
                                      f"{res['seconds']:.0f} s")
                continue
            ok = res["chosen"] is not None and not failed
            n_ready = sum(1 for c in res["candidates"] if c["ready"])
            report(d, ok, f"   -> {res['build']}: " + (f"ready with {res['chosen'] or 'the design as it stands'} "
                                                        f"({res['tuned_toml']})" if ok else
                                                        "no candidate ready to flash")
                   + f"; {len(res['candidates'])} candidates, {sum(c['built'] for c in res['candidates'])} built, "
                     f"{n_ready} ready, {res['seconds']:.0f} s")
    elif args.jobs == 1 or len(args.designs) == 1:
        for d in args.designs:
            print(f"building {d} ...", flush=True)
            report(*_build_one(d, args.out, args.duration, args.update_golden, args.plots, args.check_golden,
                               command))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn: each worker imports casadi/pinocchio afresh instead of forking their state
        ctx = multiprocessing.get_context("spawn")
        lines = ctx.Value("i", 0)
        with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx, initializer=_worker_init,
                                 initargs=(lines,)) as pool:
            # submitted longest first (the pool then packs the short ones around them), reported in order
            order = sorted(range(len(args.designs)), key=lambda i: _expected_work(args.designs[i]), reverse=True)
            futures = [None] * len(args.designs)
            for i in order:
                futures[i] = pool.submit(_build_one, args.designs[i], args.out, args.duration, args.update_golden,
                                         args.plots, args.check_golden, command)
            for f in futures:  # in the order given, whatever order they finish in
                report(*f.result())
    print(f"summary: {write_summary(args.out, failures, command=command)}")
    if failures:
        print(f"{len(failures)} design(s) failed: {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
