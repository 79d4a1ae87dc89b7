"""Robustness campaigns: one design in closed loop with many plants drawn within the stated uncertainty.

Each run draws, from its own seeded generator ``numpy.random.default_rng([seed, i])``,
every link's mass, centre-of-mass offset and inertia off the model by up to the
``[campaign]`` spreads (uniform, independent per link and kind), and the
sensor noise of each ADC reading; the run is the measured loop of the design's
board (12-bit ADC quantization, the velocity estimate, the board's output
latency, the PWM pins; :func:`verify.loops.compiled_loop.board_loop`)
with the scenario's disturbance, in C: the scaled plant's integrator
(``RobotSimulator(scaled_links=True)``) and the host build's ``<p>_fw_step``
in one compiled loop. A design without a board (the cart-table laws) runs
the generated C step in a Python loop against the linear plant rebuilt with
its CoM height drawn, with output noise and one sample of delay.

The runs go to Dask (``dask.distributed``): a local cluster on this machine's
cores, or any cluster by ``--scheduler ADDRESS`` (or ``scheduler`` in the
table). A worker gets everything as bytes and arrays (the host library,
the loops' library, the board's calibration, r(t)), so it needs this
package installed but no build folder. A run's figures depend only on the
seed and its index: the same seed gives the same figures on any number of
workers (tested).

The statement (the sample-size bound of probabilistic robustness analysis,
Tempo, Bai and Dabbene, Systems & Control Letters 1997, as issue 13 gives
it): with ``N >= ln(1/delta) / ln(1/(1 - epsilon))`` independent runs that
all pass, the probability that a plant drawn from the same distribution
fails is below epsilon with confidence 1 - delta. With failures the report
gives the one-sided Clopper-Pearson bound at the same confidence instead.

What a run must do to pass: stay finite and track (the error over the last
tenth of the run below ``stable_error``: "stable"), stay inside the robot's
joint ranges, velocity and torque limits at every sample ("within limits";
designs without a joint model: the wrapper never had to saturate u), and
keep the drivers on (no sensor fault). A law with a certificate has its C
monitor evaluated on what each step saw: the runs where the margin went
negative are the runs outside the proof, and exactly those have the
OUTSIDE_CERTIFICATE bit (a gated check).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..loops import progress
from .campaign_table import OPTIONS, failure_bound, failure_reasons, sample_size, validate  # noqa: F401 (re-exported)

#: the share of the run at its end over which "stable" reads the tracking error (ours)
SETTLE_FRACTION = 0.1
#: percentiles of the RMS tracking error the report gives
PERCENTILES = (50, 90, 99)
#: runs per Dask task: enough to make a task's overhead (a few ms) small against its runs, few enough
#: that the progress bar moves and the cores share the work at the end (ours)
RUNS_PER_TASK = 8

@dataclass(frozen=True, eq=False)
class CampaignJob:
    """Everything a worker needs for runs of one design (picklable: bytes, arrays, small dicts).

    Attributes
    ----------
    design : str
    kind : {"board", "state", "linear"}
    n_steps, period : int, float
    x0 : (nx,) initial state
    desired : (n_steps, ny) what the output should follow
    output_matrix : (ny, nx) the experiment's output y = output_matrix @ x
    spreads : (3,) mass, COM, inertia fractions
    noise : float
        RMS of the reading noise (counts with a board, output units without).
    seed : int
    stable_error : float
    libraries : dict
        ``name -> bytes`` of the shared libraries the runs load.
    board : dict
        Robot runs: ``nq``, ``limits`` (q_min, q_max, v_max, tau_max), ``monitor`` (the law has a
        certificate); board runs also ``spec`` (codegen.board.BoardSpec), ``prefix``, ``nx``, ``nr``, ``nz``;
        state runs ``reference`` (n_steps, nr) and ``digest``.
    linear : dict
        Linear runs: ``plant`` (robot name), ``options`` (its load options, with ``zc``), ``measure``,
        ``reference`` (n_steps, nr), ``digest`` (the host build's).
    rounding : plants.perturbation.Perturbation or None
        The rounding of the runs (the perturbation member ``rounding_ulps``: each period's end state
        moved by seeded ulps), carried to the workers with the job; None: the worker's own process's.
    premises : dict or None
        Robot runs of a law whose certificate has run premises (:mod:`verify.checks.premises`):
        ``functions`` (serialized), ``reference`` (n_steps + 1, nr), ``disturbance`` (n_steps + 1, nq) at
        every sample and at the end, ``split`` (the pins change inside the period); None: none to check.
    """

    design: str
    kind: str
    n_steps: int
    period: float
    x0: np.ndarray
    desired: np.ndarray
    output_matrix: np.ndarray
    spreads: np.ndarray
    noise: float
    seed: int
    stable_error: float
    libraries: dict
    board: dict = field(default_factory=dict)
    linear: dict = field(default_factory=dict)
    rounding: object = None
    premises: dict | None = None


def draw(job: CampaignJob, index: int, nq: int, n_noise: int):
    """Run ``index``'s link factors (3 nq: [mass, COM, inertia] per link) and its noise (n_steps, n_noise).

    One generator per run, ``default_rng([seed, index])``: the draw does not
    depend on which worker runs it or on the order.
    """
    rng = np.random.default_rng([int(job.seed), int(index)])
    factors = 1.0 + rng.uniform(-1.0, 1.0, size=(nq, 3)) * np.asarray(job.spreads, float)[None, :]
    noise = rng.standard_normal((job.n_steps, n_noise)) * job.noise if job.noise > 0 else None
    return factors.reshape(-1), noise


_LOADED: dict = {}


def _local_library(job: CampaignJob, name: str) -> str:
    """A worker's copy of one of the job's libraries (written once per content, in the temp folder)."""
    data = job.libraries[name]
    digest = hashlib.sha256(data).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "synth-campaign" / digest
    path = folder / name
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    return str(path)


def _loops(job: CampaignJob):
    import ctypes

    from ..loops import compiled_loop

    path = _local_library(job, "loops.so")
    if path not in _LOADED:
        _LOADED[path] = compiled_loop.bind(ctypes.CDLL(path))
    return _LOADED[path]


def _board(job: CampaignJob):
    from codegen.board import HostBoard

    b = job.board
    return HostBoard(_local_library(job, "host.so"), b["prefix"], b["spec"], nx=b["nx"], nr=b["nr"], nz=b["nz"])


def drawn_run(job: CampaignJob, index: int) -> dict:
    """Run ``index``'s raw arrays (the loop's record plus its draw): on a worker, and again on the client."""
    factors, noise = draw(job, index, *_draw_sizes(job))
    return simulate_plant(job, factors, noise)


def nominal_run(job: CampaignJob) -> dict:
    """The model's own plant (every factor 1) without reading noise, in the campaign's loop."""
    nq = _draw_sizes(job)[0]
    return simulate_plant(job, np.ones(3 * nq), None)


def _draw_sizes(job: CampaignJob) -> tuple[int, int]:
    """(links, noisy readings per sample) of the job's runs."""
    if job.kind == "board":
        return job.board["nq"], job.board["nq"]
    if job.kind == "state":
        return job.board["nq"], job.x0.size
    return 1, (job.desired.shape[1] if job.linear["measure"] == "output" else job.x0.size)


def simulate_plant(job: CampaignJob, factors, noise) -> dict:
    """One run with these link factors and reading noise; its arrays, ``factors`` and ``noise``."""
    run = {"board": _run_board, "state": _run_state, "linear": _run_linear}[job.kind](job, factors, noise)
    run["factors"] = np.asarray(factors, float)
    run["noise"] = noise
    return run


def _run_board(job, factors, noise):
    from ..loops import compiled_loop

    return compiled_loop.board_loop(_loops(job), _board(job), x0=job.x0, n_steps=job.n_steps, period=job.period,
                                    factors=factors, noise=noise, monitor=bool(job.board["monitor"]),
                                    split=job.board["spec"].switch_at is not None, rounding=job.rounding)


def _host_controller(job: CampaignJob, digest: str):
    from codegen.host import HostController

    return HostController(SimpleNamespace(manifest=_local_library(job, "manifest.json"),
                                          host_lib=_local_library(job, "host.so"), digest=digest))


def _run_state(job, factors, noise):
    from ..loops import compiled_loop

    b = job.board
    return compiled_loop.state_loop(_loops(job), _host_controller(job, b["digest"]), x0=job.x0, R=b["reference"],
                                    n_steps=job.n_steps, period=job.period, factors=factors, noise=noise,
                                    delayed=True, monitor=bool(b["monitor"]), rounding=job.rounding)


class DelayedNoisyController:
    """A noisy reading and one sample of delay around a controller: ``inner`` reads x plus ``noise[k]``; its u
    is applied a sample later (zero over the first period). The state loop's Python model
    (``verify.loops.compiled_loop.state_loop(delayed=True)``) and the cart-table campaign's loop."""

    def __init__(self, inner, noise=None):
        self.inner = inner
        self.noise = None if noise is None else np.asarray(noise, float)
        self.reset()

    def reset(self):
        self.inner.reset()
        self.k = 0
        self._pending = np.zeros(self.inner.nu)

    @property
    def z(self):
        return self.inner.z

    def reading(self, x):
        """What ``inner`` reads at this sample from the measured ``x``."""
        return np.asarray(x, float) + (0.0 if self.noise is None else self.noise[self.k])

    def step(self, x, r):
        u, status = self.inner.step(self.reading(x), r)
        applied, self._pending = self._pending, np.asarray(u, float)
        self.k += 1
        return applied.copy(), status


def _run_linear(job: CampaignJob, factors, noise) -> dict:
    """The generated C step against the cart-table with its CoM height scaled by ``factors[1]``.

    One sample of computation delay (u computed at k applied over period k + 1), the noise added to
    what the step reads; with a certificate, the C monitor on what each step saw.
    """
    import plants
    from plants.perturbation import current

    lin = job.linear
    rounding = current() if job.rounding is None else job.rounding
    opts = dict(lin["options"])
    opts["zc"] = float(opts["zc"]) * float(factors[1])  # the CoM height: the cart-table's one inertial parameter
    plant = plants.load(lin["plant"], **opts)
    ctrl = DelayedNoisyController(_host_controller(job, lin["digest"]), noise)
    monitor = ctrl.inner.has_certificate
    n, nx = job.n_steps, job.x0.size
    X = np.zeros((n + 1, nx))
    X[0] = job.x0
    U = np.zeros((n, plant.B.shape[1]))
    S = np.zeros(n, dtype=int)
    M = np.zeros(n)
    rc = 0
    for k in range(n):
        y = X[k] if lin["measure"] == "state" else plant.C @ X[k]
        r = lin["reference"][k]
        if monitor:
            M[k] = ctrl.inner.certificate(ctrl.reading(y), r, ctrl.z)
        U[k], S[k] = ctrl.step(y, r)
        X[k + 1] = rounding.round_state(plant.A @ X[k] + plant.B @ U[k], k * job.period)
        if not np.all(np.isfinite(X[k + 1])):
            rc = k + 1
            break
    out = {"rc": rc, "x": X, "u": U, "status": S}
    if monitor:
        out["margin"] = M
    return out


def law_ran(status) -> np.ndarray:
    """Per sample: the law ran on inputs it accepted (drivers on, no sensor fault, finite inputs, z valid),
    so the monitor's margin there is the step's own."""
    from ..loops.closed_loop import STATUS_DRIVERS_OFF, STATUS_NONFINITE_INPUT, STATUS_SENSOR_FAULT, STATUS_Z_INVALID

    skipped = STATUS_DRIVERS_OFF | STATUS_SENSOR_FAULT | STATUS_NONFINITE_INPUT | STATUS_Z_INVALID
    return (np.asarray(status, dtype=int) & skipped) == 0


def run_figures(job: CampaignJob, index: int, run: dict) -> dict:
    """The figures of one run (what a worker sends back), from its arrays."""
    from ..loops.closed_loop import (STATUS_DRIVERS_OFF, STATUS_OUTSIDE_CERTIFICATE, STATUS_SATURATED,
                                     STATUS_SENSOR_FAULT)

    n = job.n_steps
    rc = int(run["rc"])
    done = n if rc == 0 else max(0, abs(rc) - 1)  # samples whose state is finite
    X, U, S = run["x"][:done + 1], run["u"][:done], np.asarray(run["status"][:done], dtype=int)
    out = {"index": int(index), "factors": [float(f) for f in run["factors"]], "finite": rc == 0,
           "samples": int(done)}
    y = X[:done] @ job.output_matrix.T
    err = job.desired[:done] - y
    rms = np.sqrt(np.mean(err ** 2, axis=0)) if done else np.full(job.desired.shape[1], np.inf)
    tail = err[int(done * (1.0 - SETTLE_FRACTION)):] if done else err
    out["rms_error"] = float(rms.max()) if rc == 0 else float("inf")
    out["rms_error_per_output"] = [float(v) for v in rms]
    out["final_max_error"] = float(np.abs(tail).max(initial=0.0)) if rc == 0 else float("inf")
    out["stable"] = bool(rc == 0 and out["final_max_error"] < job.stable_error)
    out["saturated_samples"] = int(np.count_nonzero(S & STATUS_SATURATED))
    if job.kind in ("board", "state"):
        nq = job.board["nq"]
        lim = job.board["limits"]
        q, v = X[:, :nq], X[:, nq:2 * nq]
        out["position_inside"] = bool(np.all((q >= lim["q_min"]) & (q <= lim["q_max"])))
        out["velocity_inside"] = bool(np.all(np.abs(v) <= lim["v_max"]))
        out["velocity_peak_ratio"] = float(np.max(np.abs(v) / lim["v_max"], initial=0.0))  # max |v_i| / v_max,i
        out["torque_inside"] = bool(np.all(np.abs(U) <= lim["tau_max"]))
        out["within_limits"] = bool(rc == 0 and out["position_inside"] and out["velocity_inside"]
                                    and out["torque_inside"])
        out["drivers_off_samples"] = int(np.count_nonzero(S & STATUS_DRIVERS_OFF))
        out["sensor_fault"] = bool(np.any(S & STATUS_SENSOR_FAULT))
    else:
        out["within_limits"] = bool(rc == 0 and out["saturated_samples"] == 0)
        out["drivers_off_samples"] = 0
        out["sensor_fault"] = False
    out["passed"] = bool(out["stable"] and out["within_limits"] and out["drivers_off_samples"] == 0)
    out["outside_certificate_samples"] = int(np.count_nonzero(S & STATUS_OUTSIDE_CERTIFICATE))
    if "margin" in run:
        ran = law_ran(S)
        m = np.asarray(run["margin"][:done], float)[ran]
        out["min_margin"] = float(m.min()) if m.size else None
        out["negative_margin_samples"] = int(np.count_nonzero(m < 0.0))
        # the bit is set exactly where the monitor is negative (same C function on the same inputs)
        out["bit_mismatch_samples"] = int(np.count_nonzero((m < 0.0) != ((S[ran] & STATUS_OUTSIDE_CERTIFICATE) != 0)))
    if job.premises is not None and done > 0:
        out["premises"] = _premise_figures(job, run, done)
    return out


def _premise_figures(job: CampaignJob, run: dict, done: int) -> dict:
    """The run premises of the law's certificate along this run, with this drawn plant's dynamics
    (:func:`verify.checks.premises.evaluate_arrays`): key -> largest figure, when, and its readings'."""
    from ..checks import premises

    p = job.premises
    funcs = premises.deserialized(p["functions"])
    tau_start, tau_end = premises.pins(np.asarray(run["u"], float)[:done], split=p["split"])
    R, D = p["reference"], p["disturbance"]
    z = run.get("z")
    res = premises.evaluate_arrays(funcs, t=np.arange(done) * job.period, x=np.asarray(run["x"], float)[:done + 1],
                                   r=R[:done], r_end=R[done], z=None if z is None else np.asarray(z, float)[:done + 1],
                                   tau_start=tau_start, tau_end=tau_end, d=D[:done], d_end=D[done],
                                   factors=run["factors"])
    return {key: {**fig, "readings": res["readings"].get(key, {})} for key, fig in res["figures"].items()}


def _premises_summary(results: list) -> dict:
    """The largest figure of every run premise over the runs (which run, when) and of its readings."""
    out = {}
    for r in results:
        for key, fig in (r.get("premises") or {}).items():
            cur = out.get(key)
            if cur is None or not fig["max"] <= cur["max"]:
                out[key] = {"max": fig["max"], "t": fig["t"], "at": fig["at"], "run": r["index"],
                            "readings": cur["readings"] if cur else {}}
            for name, rd in fig.get("readings", {}).items():
                best = out[key]["readings"].get(name)
                if best is None or not rd["max"] <= best["max"]:
                    out[key]["readings"][name] = {"max": rd["max"], "t": rd["t"], "run": r["index"]}
    return out


def run_batch(job: CampaignJob, indices) -> list:
    """The figures of runs ``indices`` (a Dask task)."""
    out = []
    for i in indices:
        out.append(run_figures(job, i, drawn_run(job, i)))
    return out


# --------------------------------------------------------------------------------------------------------
# the client side


def build_job(st, art, spec, opt: dict, *, short: bool) -> CampaignJob:
    """The campaign job of a built design (``st``: verify.driver.stages.Stages; ``art``: its codegen.Artifacts)."""
    from ..loops.plant_sim import RobotSimulator

    sc, law = st.scenario, st.law
    period = sc.simulator.period
    full = sc.duration
    duration = min(opt["short_duration"], full) if short else (opt["duration"] or full)
    n = max(1, int(round(duration / period)))
    t = np.arange(n) * period
    spreads = np.array([opt["mass"], opt["com"], opt["inertia"]], dtype=float)
    if spec is None:
        spreads[[0, 2]] = 0.0  # the cart-table: its CoM height only (validate refuses the others)
    host = Path(art.host_lib).read_bytes()
    common = dict(design=st.name, n_steps=n, period=period, x0=np.asarray(sc.x0, float).copy(),
                  desired=np.asarray(sc.desireds(t), float), output_matrix=output_matrix(sc), spreads=spreads,
                  seed=int(opt["seed"]), stable_error=float(opt["stable_error"]),
                  rounding=getattr(sc.simulator, "rounding", None))
    if spec is not None:
        sim = sc.simulator
        if not isinstance(sim, RobotSimulator):
            raise ValueError(f"{st.name}: a board design's campaign needs a robot simulator")
        # the drawn plants see the torque when the board writes it (BoardSpec.switch_at)
        scaled = sim.with_scaled_links(disturbance=opt["disturbance"]).with_switch_at(spec.switch_at)
        from ..loops import compiled_loop

        loops = Path(compiled_loop.library_path(scaled)).read_bytes()
        plant = st.plant
        robot = {"nq": plant.nq, "monitor": law.certificate is not None,
                 "limits": {"q_min": np.asarray(plant.q_min, float), "q_max": np.asarray(plant.q_max, float),
                            "v_max": np.asarray(plant.v_max, float), "tau_max": np.asarray(plant.tau_max, float)}}
        common["premises"] = _premises_payload(scaled, law, sc, n, period, disturbance=opt["disturbance"],
                                               split=opt["loop"] != "state" and spec.switch_at is not None)
        if opt["loop"] == "state":
            return CampaignJob(kind="state", noise=float(opt["state_noise"]),
                               libraries={"host.so": host, "loops.so": loops,
                                          "manifest.json": Path(art.manifest).read_bytes()},
                               board={**robot, "reference": np.asarray(sc.references(t), float),
                                      "digest": art.digest, "reason": opt["loop_reason"]}, **common)
        return CampaignJob(kind="board", noise=float(opt["adc_noise"]), libraries={"host.so": host, "loops.so": loops},
                           board={**robot, "spec": spec, "prefix": art.prefix, "nx": law.nx, "nr": law.nr,
                                  "nz": law.nz}, **common)
    plant = st.plant
    if getattr(plant, "name", None) != "cart_table":
        raise ValueError(f"{st.name}: a campaign without a board runs the cart-table only (its CoM height drawn); "
                         f"this plant is {getattr(plant, 'name', type(plant).__name__)}")
    measure = getattr(sc.simulator, "_measure", "state")
    manifest = Path(art.manifest).read_bytes()
    return CampaignJob(kind="linear", noise=float(opt["output_noise"]),
                       libraries={"host.so": host, "manifest.json": manifest},
                       linear={"plant": plant.name, "options": {"dt": plant.params["dt"], "zc": plant.params["zc"]},
                               "measure": measure, "reference": np.asarray(sc.references(t)),
                               "digest": art.digest}, **common)


def _premises_payload(sim, law, sc, n: int, period: float, *, disturbance: bool, split: bool) -> dict | None:
    """The job's ``premises`` (CampaignJob): the run premises' functions and the arrays the workers need."""
    from ..checks import premises

    funcs = premises.serialized(premises.point_functions(sim.plant, law))
    if funcs is None:
        return None
    t = np.arange(n + 1) * period
    d = (sim.disturbance_samples(t) if disturbance else np.zeros((n + 1, sim.plant.nq)))
    return {"functions": funcs, "reference": np.asarray(sc.references(t), float),
            "disturbance": np.asarray(d, float).reshape(n + 1, sim.plant.nq), "split": bool(split)}


#: how far the experiment's output may be from linear in the state (relative) for the campaign's matrix form
OUTPUT_LINEAR_REL = 1e-12


def output_matrix(sc) -> np.ndarray:
    """The experiment's output as a matrix (y = C x): every output here is linear in the state (joint
    angles, the cart-table's ZMP or CoM x); a worker then needs no Python callable. Checked on a seeded state."""
    nx = np.asarray(sc.x0).size
    C = np.array([np.asarray(sc.output(e), float).reshape(-1) for e in np.eye(nx)]).T
    x = np.random.default_rng(0).standard_normal(nx)
    y = np.asarray(sc.output(x), float).reshape(-1)
    if not np.allclose(C @ x, y, rtol=OUTPUT_LINEAR_REL, atol=OUTPUT_LINEAR_REL * (1.0 + np.abs(y).max())):
        raise ValueError(f"{sc.name}: the campaign needs an output linear in the state (y = C x); this "
                         "experiment's is not")
    return C


def _chunks(runs: int):
    return [list(range(i, min(i + RUNS_PER_TASK, runs))) for i in range(0, runs, RUNS_PER_TASK)]


def run(job: CampaignJob, runs: int, *, client=None, label: str = "campaign") -> list:
    """Every run's figures, in run order, on a Dask client (an in-process one with one thread when None)."""
    from distributed import as_completed

    own = client is None
    if own:
        client = local_client(processes=False, workers=1)
    try:
        shared = client.scatter(job, broadcast=True)
        futures = [client.submit(run_batch, shared, idx, pure=False) for idx in _chunks(runs)]
        bar = progress.bar(runs, label)
        for fut in as_completed(futures):
            bar.update(len(fut.result()))
        bar.close()
        results = [r for fut in futures for r in fut.result()]
    finally:
        if own:
            close_client(client)
    return sorted(results, key=lambda r: r["index"])


def local_client(*, processes: bool = True, workers: int | None = None):
    """A Dask client on a local cluster: ``workers`` single-threaded workers (default: the cores)."""
    import logging

    from distributed import Client, LocalCluster

    n = workers or os.cpu_count() or 1
    # a local cluster's start and close are not news: its INFO lines would fill every build's log
    logging.getLogger("distributed").setLevel(logging.ERROR)
    # a free port for its HTTP endpoints (8787, the default, may be taken: a warning in every build)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster)


def close_client(client) -> None:
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


def summarize(job: CampaignJob, results: list, opt: dict, *, wall_s: float, cores: int) -> dict:
    """The campaign's figures (metrics.json ``campaign``) from every run's."""
    runs = len(results)
    eps, delta = float(opt["epsilon"]), float(opt["delta"])
    passed = [r for r in results if r["passed"]]
    failures = runs - len(passed)
    rms = np.array([r["rms_error"] for r in results], dtype=float)
    finite_rms = rms[np.isfinite(rms)]
    worst = max(results, key=lambda r: (r["rms_error"] if np.isfinite(r["rms_error"]) else np.inf, -r["index"]))
    need = sample_size(eps, delta)
    bound = failure_bound(failures, runs, delta)
    if failures == 0 and runs >= need:
        statement = (f"all {runs} runs passed: with confidence 1 - {delta:g}, the probability that a plant drawn "
                     f"within the stated uncertainty fails is below {eps:g}")
    elif failures == 0:
        statement = (f"all {runs} runs passed, fewer than the {need} the statement at epsilon = {eps:g}, "
                     f"delta = {delta:g} needs: with confidence 1 - {delta:g} the failure probability is below "
                     f"{bound:.3g}")
    else:
        statement = (f"{failures} of {runs} runs failed: the statement at epsilon = {eps:g} does not hold; with "
                     f"confidence 1 - {delta:g} the failure probability is below {bound:.3g} (Clopper-Pearson)")
    out = {
        "runs": runs, "required_runs": need, "epsilon": eps, "delta": delta, "seed": int(opt["seed"]),
        "duration_s": job.n_steps * job.period, "samples_per_run": job.n_steps,
        "stable_fraction": float(np.mean([r["stable"] for r in results])),
        "within_limits_fraction": float(np.mean([r["within_limits"] for r in results])),
        "passed_fraction": len(passed) / runs, "failures": failures,
        "failure_probability_bound": bound, "statement": statement,
        "drivers_off_runs": int(sum(r["drivers_off_samples"] > 0 for r in results)),
        "failure_reasons": failure_reasons(results),
        "outside_runs": ({kind: int(sum(not r[f"{kind}_inside"] for r in results))
                          for kind in ("position", "velocity", "torque")} if job.kind == "board" else
                         {"saturated": int(sum(r["saturated_samples"] > 0 for r in results))}),
        "worst_rms_error": float(rms.max()) if runs else None,
        "rms_error_percentiles": {str(p): float(np.percentile(finite_rms, p)) if finite_rms.size else None
                                  for p in PERCENTILES},
        "worst_run": {"index": worst["index"], "rms_error": worst["rms_error"], "factors": worst["factors"],
                      "passed": worst["passed"]},
        "failed_runs": [r["index"] for r in results if not r["passed"]][:50],
        "spreads": {"mass": float(job.spreads[0]), "com": float(job.spreads[1]), "inertia": float(job.spreads[2])},
        "noise": job.noise,
        "noise_unit": {"board": "ADC counts (RMS)", "state": "rad, rad/s on the state (RMS)",
                       "linear": "in the output's unit (RMS)"}[job.kind],
        "stable_error": job.stable_error,
        "loop": {"board": "the measured loop in C: 12-bit ADC, velocity estimate, the board's output latency, PWM pins; "
                          "scaled plant integrator",
                 "state": ("the generated step on the plant state in C, one sample of delay, scaled plant integrator "
                           f"(not the board's measured loop: {job.board.get('reason')})"),
                 "linear": "the generated C step in a Python loop against the cart-table with its CoM height drawn, "
                           "one sample of delay"}[job.kind],
        "wall_s": wall_s, "cores": cores,
        "runs_per_second_per_core": runs / wall_s / cores if wall_s > 0 else None,
    }
    # the certificate's premises over the drawn plants (verify.checks.premises) and how far they are from the model
    if any("premises" in r for r in results):
        out["premises"] = _premises_summary(results)
    if results:
        out["largest_link_factor_deviation"] = float(max(np.max(np.abs(np.asarray(r["factors"], float) - 1.0),
                                                                initial=0.0) for r in results))
    if any("min_margin" in r for r in results):
        margins = np.array([r["min_margin"] if r["min_margin"] is not None else np.nan for r in results])
        outside = [r["index"] for r in results if r["outside_certificate_samples"] > 0]
        negative = [r["index"] for r in results if r["negative_margin_samples"] > 0]
        ok = np.isfinite(margins)
        out["certificate"] = {
            "applies": True,
            "min_margin": float(np.nanmin(margins)) if ok.any() else None,
            "min_margin_percentiles": {str(p): float(np.percentile(margins[ok], p)) if ok.any() else None
                                       for p in (1, 10, 50)},
            "runs_outside": len(outside), "runs_negative_margin": len(negative),
            "outside_runs": outside[:50],
            "bit_mismatch_samples": int(sum(r["bit_mismatch_samples"] for r in results)),
            "same_runs": outside == negative,
        }
    else:
        out["certificate"] = {"applies": False,
                              "runs_outside": int(sum(r["outside_certificate_samples"] > 0 for r in results))}
    return out


# --------------------------------------------------------------------------------------------------------
# a design's campaign: runs, figures and the checks that tie them to the verified loop


@dataclass(eq=False)
class Outcome:
    """A design's campaign: ``metrics`` (metrics.json ``campaign``), the gated ``checks``, every run's
    figures (``results``) and the worst run replayed on the client (``worst``, a Trajectory, or None)."""

    metrics: dict
    checks: list
    results: list
    worst: object = None


def stage(st, art, spec, *, short: bool, client=None, runs: int | None = None) -> Outcome:
    """Run the campaign of a built design and check it.

    Parameters
    ----------
    st : verify.driver.stages.Stages
    art : codegen.Artifacts
        The design's build (its host library runs in every run).
    spec : codegen.board.BoardSpec or None
    short : bool
        The short campaign of ``make synth`` (``short_runs`` of ``short_duration``) or the full one.
    client : distributed.Client, optional
        Where the runs go (default: an in-process Dask cluster of one thread: in ``make synth`` the
        cores already build designs side by side).
    runs : int, optional
        Override the table's number of runs.

    Checks (they gate the build): ``campaign: replay`` (the worst run again on the client in the
    Python loop, the independent implementation of the measured loop, gives the worker's states and
    figures) and, for a law with a certificate, ``campaign: certificate`` (in every run the
    OUTSIDE_CERTIFICATE bit is set exactly where the C monitor is negative, and on the worst run the C
    margins agree with the numpy certificate).
    """
    from ..scenarios import Check

    table = st.cfg.get("campaign")
    if table is None:
        why = "the design file has no [campaign] table"
        return Outcome({"applies": False, "reason": why}, [Check.not_applicable("campaign", why)], [])
    opt = validate(table, has_board=spec is not None, where=f"{st.path}: [campaign]")
    n_runs = int(runs or (opt["short_runs"] if short else (opt["runs"] or sample_size(opt["epsilon"],
                                                                                        opt["delta"]))))
    job = build_job(st, art, spec, opt, short=short)
    cores = 1 if client is None else max(1, sum(client.nthreads().values()))
    t0 = time.perf_counter()
    results = run(job, n_runs, client=client, label=f"{st.name} campaign")
    wall = time.perf_counter() - t0
    m = summarize(job, results, opt, wall_s=wall, cores=cores)
    m.update({"applies": True, "short": short})
    nominal = run_figures(job, -1, nominal_run(job))
    m["nominal"] = {k: nominal[k] for k in ("passed", "stable", "within_limits", "drivers_off_samples",
                                             "rms_error", "final_max_error") if k in nominal}
    worst_index = m["worst_run"]["index"]
    checks, worst, replay_cert = [], None, None
    if job.kind in ("board", "state"):
        replay = _replay_robot(st, art, spec, job, opt, worst_index, results[worst_index])
        m["replay"] = replay["figures"]
        checks.append(Check("campaign: replay", replay["figures"]["pass"], replay["figures"]["text"]))
        worst = replay["trajectory"]
        replay_cert = replay["certificate"] if job.board["monitor"] else None
    else:
        m["replay"] = {"applies": False, "reason": "the linear campaign's runs are a Python loop already"}
        checks.append(Check.not_applicable("campaign: replay", m["replay"]["reason"]))
    c = m["certificate"]
    if c["applies"]:
        ok = c["bit_mismatch_samples"] == 0 and c["same_runs"] and (replay_cert is None or replay_cert["pass"])
        text = (f"OUTSIDE_CERTIFICATE set exactly where the C monitor is negative in every run "
                f"({c['bit_mismatch_samples']} samples differ; runs outside {c['runs_outside']}, with a negative "
                f"margin {c['runs_negative_margin']})")
        if replay_cert is not None:
            text += (f"; worst run: C margin vs numpy certificate max |dm| / (1 + |m|) = "
                     f"{replay_cert['max_rel_diff']:.3g} over {replay_cert['samples']} samples (tolerance "
                     f"{replay_cert['tolerance']:g})")
        checks.append(Check("campaign: certificate", ok, text))
    else:
        checks.append(Check.not_applicable("campaign: certificate", "the law has no certificate"))
    return Outcome(m, checks, results, worst)


def _replay_robot(st, art, spec, job: CampaignJob, opt: dict, index: int, reported: dict) -> dict:
    """Run ``index`` again on the client: in C (as a worker) and in the Python loop; compare."""
    from dataclasses import replace

    from codegen.board import HostBoard

    from ..checks import tolerances
    from ..checks.per_step import CERTIFICATE_REL_F32
    from ..loops.controllers import FirmwareController
    from ..loops.closed_loop import simulate

    run_c = drawn_run(job, index)
    again = run_figures(job, index, run_c)
    sim = st.scenario.simulator.with_scaled_links(disturbance=opt["disturbance"], compiled=True)
    sim.link_factors = run_c["factors"]
    sc = replace(st.scenario, simulator=sim, duration=job.n_steps * job.period)
    law = st.law
    if job.kind == "board":
        hb = HostBoard(art.host_lib, art.prefix, spec, nx=law.nx, nr=law.nr, nz=law.nz)
        ctrl = FirmwareController(hb, noise=run_c["noise"])
    else:
        from codegen.host import HostController

        ctrl = DelayedNoisyController(HostController(art), run_c["noise"])
    # a run that diverged is replayed up to its last finite state (the Python loop raises past it)
    finite = job.n_steps if run_c["rc"] == 0 else max(0, abs(int(run_c["rc"])) - 1)
    traj = simulate(replace(sc, duration=finite * job.period), ctrl, n_steps=finite, loop="python")
    k = finite + 1
    scale = np.maximum(np.abs(run_c["x"][:k]).max(axis=0), 1.0)
    x_diff = float((np.abs(traj.x[:k] - run_c["x"][:k]) / scale).max())
    same_figures = _same(again, reported)
    ok = bool(x_diff <= tolerances.COMPILED_LOOP_REL and same_figures)
    figures = {"index": index, "max_state_diff_rel": x_diff, "tolerance": tolerances.COMPILED_LOOP_REL,
               "worker_figures_reproduced": same_figures, "pass": ok,
               "text": (f"run {index} (the worst) again on the client: the Python loop's states differ from the "
                        f"campaign's C loop by at most {x_diff:.3g} of each state's scale (tolerance "
                        f"{tolerances.COMPILED_LOOP_REL:g}); the worker's figures "
                        f"{'reproduced exactly' if same_figures else 'NOT reproduced'}")}
    cert = {"pass": True, "max_rel_diff": 0.0, "samples": 0, "tolerance": CERTIFICATE_REL_F32}
    if job.board["monitor"]:
        n = len(run_c["margin"]) if run_c["rc"] == 0 else max(0, abs(run_c["rc"]) - 1)
        ran = np.flatnonzero(law_ran(run_c["status"][:n]))
        if job.kind == "board":  # what the step saw: the estimator's x, the board's r(k), z before the step
            seen = [(run_c["x_board"][i], hb.reference(i)) for i in ran]
        else:  # the state and its noise as float32, r(k)
            noisy = run_c["x"][:n] + (0.0 if run_c["noise"] is None else run_c["noise"][:n])
            seen = [(noisy[i].astype(np.float32).astype(float), job.board["reference"][i]) for i in ran]
        m_np = np.array([float(law.numpy_certificate(x, r, run_c["z"][i])) for i, (x, r) in zip(ran, seen)])
        m_c = np.asarray(run_c["margin"], float)[ran]
        rel = np.abs(m_c - m_np) / (1.0 + np.abs(m_np)) if ran.size else np.zeros(0)
        worst_rel = float(rel.max(initial=0.0)) if np.all(np.isfinite(rel)) else float("inf")
        cert = {"pass": worst_rel <= CERTIFICATE_REL_F32, "max_rel_diff": worst_rel, "samples": int(ran.size),
                "tolerance": CERTIFICATE_REL_F32}
    return {"figures": figures, "certificate": cert, "trajectory": traj}


def _same(a: dict, b: dict) -> bool:
    """Two runs' figures equal (NaN equal to NaN)."""
    if a.keys() != b.keys():
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, float) and isinstance(y, float):
            if not (x == y or (math.isnan(x) and math.isnan(y))):
                return False
        elif x != y:
            return False
    return True
