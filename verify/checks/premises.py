"""A certificate's premises checked where they can be: the nominal runs, the campaign's plants, the measured loop.

A family lists what its proof needs in ``Law.premises`` (:mod:`synth.premises`).
This module judges each one with a figure and says where it held and where
it did not (issue 29):

* design premises: the design's own figure against its bound;
* run premises (``figure(x, r, z, tau, a) <= bound``): at both ends of
  every period of every run the build makes, with ``a`` the true
  acceleration of the run's plant under the torque on its pins (and the
  experiment's disturbance) from its forward dynamics: the nominal model
  for the numpy and generated-C runs and the measured loop, each drawn plant
  for the campaign (:func:`evaluate_arrays`, on the campaign's workers);
  and each of the premise's readings (another torque for the same figure,
  e.g. a feedforward the option adds) at the same states;
* the law's certificate margin (``certificate``) from the runs' monitors;
* ``model``: held on the nominal plant, failed on a drawn one by its
  largest link factor; ``noise``: held where the law reads the exact state;
* ``unchecked``: listed, never held.

"The proof covers this run" only when every premise held everywhere it was
checked; otherwise the report names the first premise that failed, where,
its figure against its bound, and what was then shown only by simulation.
A run premise that failed is tightened: its least bound over the nominal
run and the campaign's plants is handed to the family's ``tighten``, which
solves the certificate again with it (seed 003: the least zeta0 of (4) and
LMI (13) solved with it).

Nothing here gates a build: the figures describe what the proof covers.
"""

from __future__ import annotations

import numpy as np

#: where a premise is checked, in the report's order
NOMINAL_NUMPY = "nominal run (numpy step)"
NOMINAL_C = "nominal run (generated C)"
MEASURED = "measured loop (board)"
CAMPAIGN = "campaign's drawn plants"


def run_premises(law) -> list:
    """The law's premises checked pointwise along a run (kinds ``run`` and ``initial``)."""
    return [p for p in getattr(law, "premises", ()) if p.kind in ("run", "initial")]


def point_functions(plant, law):
    """The run premises' figures at one instant, as CasADi functions of the run's arrays (None: none to check).

    ``actual(x, r, z, tau, d, f)`` gives every run premise's figure with the
    true acceleration ``a = FD(q, v, tau + d)`` of the plant with link factors
    f (``RigidBodyPlant.forward_dynamics_scaled``; ones: the nominal model);
    ``readings(x, r, z, d, f)`` every reading's figure with its own torque.

    A plant without forward dynamics (the cart-table: ``x+ = A x + B u``) has no acceleration: ``a`` is NaN
    there, so a figure that needs it fails rather than passes, while a figure of the law's own signals (its
    unclipped output against its limit) is judged as on a robot. Its runs give the true state as the law's
    x only when the law reads the whole state (``law.nx`` = the plant's); otherwise none is checked (None).
    """
    import casadi as ca

    premises = run_premises(law)
    if not premises:
        return None
    robot = hasattr(plant, "forward_dynamics_scaled")
    if robot:
        n = plant.nq
        nx, nr = 2 * n, 3 * n
    else:
        A = getattr(plant, "A", None)
        if A is None or np.asarray(A).shape[0] != law.nx:
            return None
        n, nx, nr = law.nu, law.nx, law.nr
    x, r, z = ca.SX.sym("x", nx), ca.SX.sym("r", nr), ca.SX.sym("z", law.nz)
    tau, d, f = ca.SX.sym("tau", n), ca.SX.sym("d", n), ca.SX.sym("f", 3 * n)

    def acc(t, p):
        if robot:
            return plant.forward_dynamics_scaled(x[:n], x[n:], t + d, f)
        return ca.DM(np.full(p.figure.numel_in(4), np.nan))

    actual = ca.Function("premises_actual", [x, r, z, tau, d, f],
                         [ca.vertcat(*[p.figure(x, r, z, tau, acc(tau, p)) for p in premises])])
    columns, outs = [], []
    for p in premises:
        for name, g in p.readings.items():
            tj = g(x, r, z)
            outs.append(p.figure(x, r, z, tj, acc(tj, p)))
            columns.append((p.key, name))
    readings = ca.Function("premises_readings", [x, r, z, d, f], [ca.vertcat(*outs) if outs else ca.DM(0, 1)])
    return {"actual": actual, "readings": readings, "keys": [p.key for p in premises],
            "kinds": [p.kind for p in premises], "reading_columns": columns}


def serialized(funcs) -> dict | None:
    """:func:`point_functions` as bytes and lists (for a campaign's workers)."""
    if funcs is None:
        return None
    return {"actual": funcs["actual"].serialize(), "readings": funcs["readings"].serialize(),
            "keys": list(funcs["keys"]), "kinds": list(funcs["kinds"]),
            "reading_columns": [list(c) for c in funcs["reading_columns"]]}


_DESERIALIZED: dict = {}


def deserialized(data: dict) -> dict:
    """The inverse of :func:`serialized` (kept per process: a worker deserializes once)."""
    import casadi as ca

    key = (data["actual"], data["readings"])
    if key not in _DESERIALIZED:
        _DESERIALIZED[key] = {"actual": ca.Function.deserialize(data["actual"]),
                              "readings": ca.Function.deserialize(data["readings"]),
                              "keys": data["keys"], "kinds": data["kinds"],
                              "reading_columns": [tuple(c) for c in data["reading_columns"]]}
    return _DESERIALIZED[key]


def pins(u, *, split: bool) -> tuple[np.ndarray, np.ndarray]:
    """The torque on the pins at the start and at the end of every period of a run (N, nq) each.

    ``u`` is the run's recorded torque (:class:`verify.loops.closed_loop.Trajectory`): held over the
    whole period in the ideal loops and with ``output_timing = "next_tick"``; with ``split`` (the
    board writes the duty as its step ends) the pins carry the previous torque (none before the first)
    until the write and u[k] after it.
    """
    u = np.asarray(u, float)
    if not split:
        return u, u
    start = np.vstack([np.zeros((1, u.shape[1])), u[:-1]]) if len(u) else u
    return start, u


def evaluate_arrays(funcs, *, t, x, r, r_end, z, tau_start, tau_end, d, d_end, factors=None) -> dict:
    """Every run premise's figure along one run (module docstring), and its readings'.

    Parameters
    ----------
    funcs : dict
        :func:`point_functions` (or :func:`deserialized`).
    t : (N,) sample times; x : (N + 1, nx) the true states; r : (N, nr) the reference at each sample and
    r_end : (nr,) at t_N; z : (N + 1, nz) the law's state (z[k] before sample k); tau_start, tau_end :
    (N, nq) the torque on the pins at the start and the end of every period (:func:`pins`); d, d_end :
    (N, nq), (nq,) the disturbance torque at each sample and at t_N; factors : (3 nq,) or None (nominal).

    Returns
    -------
    dict
        ``figures``: key -> ``{"max", "t", "at"}`` (the largest figure, when, at which end of its period);
        ``readings``: key -> reading -> ``{"max", "t"}`` (at the samples, each reading's own torque).
    """
    n_samples = len(t)
    nq = tau_start.shape[1]
    if n_samples == 0:
        return {"figures": {}, "readings": {}}
    f = np.ones(3 * nq) if factors is None else np.asarray(factors, float)
    F = np.tile(f[:, None], (1, n_samples))
    z = np.zeros((n_samples + 1, 0)) if z is None else np.asarray(z, float)
    r_all = np.vstack([np.asarray(r, float), np.asarray(r_end, float)[None, :]])
    d_all = np.vstack([np.asarray(d, float), np.asarray(d_end, float)[None, :]])
    ends_t = np.append(np.asarray(t, float)[1:], t[-1] + (t[1] - t[0] if n_samples > 1 else 0.0))

    def run(fun, *cols):
        out = fun.map(n_samples)(*[np.ascontiguousarray(c.T) for c in cols])
        return np.array(out, dtype=float).reshape(-1, n_samples)

    start = run(funcs["actual"], x[:n_samples], r_all[:n_samples], z[:n_samples], tau_start, d_all[:n_samples],
                F.T)
    end = run(funcs["actual"], x[1:], r_all[1:], z[1:], tau_end, d_all[1:], F.T)
    figures = {}
    for i, (key, kind) in enumerate(zip(funcs["keys"], funcs["kinds"])):
        if kind == "initial":
            figures[key] = {"max": float(start[i, 0]), "t": float(t[0]), "at": "first sample"}
            continue
        ks, ke = _argmax(start[i]), _argmax(end[i])
        if _value(start[i], ks) >= _value(end[i], ke):
            figures[key] = {"max": _value(start[i], ks), "t": float(t[ks]), "at": "start of a period"}
        else:
            figures[key] = {"max": _value(end[i], ke), "t": float(ends_t[ke]), "at": "end of a period"}
    readings = {}
    if funcs["reading_columns"]:
        rd = run(funcs["readings"], x[:n_samples], r_all[:n_samples], z[:n_samples], d_all[:n_samples], F.T)
        for i, (key, name) in enumerate(funcs["reading_columns"]):
            k = _argmax(rd[i])
            readings.setdefault(key, {})[name] = {"max": _value(rd[i], k), "t": float(t[k])}
    return {"figures": figures, "readings": readings}


def _argmax(v) -> int:
    """Index of the largest entry; a non-finite entry counts as the largest (a premise then fails there)."""
    bad = ~np.isfinite(v)
    return int(np.flatnonzero(bad)[0]) if bad.any() else int(np.argmax(v))


def _value(v, k) -> float:
    return float(v[k]) if np.isfinite(v[k]) else float("inf")


def evaluate_run(funcs, traj, scenario, *, split: bool = False, factors=None) -> dict:
    """:func:`evaluate_arrays` of a :class:`verify.loops.closed_loop.Trajectory` of ``scenario``."""
    n = len(traj.t)
    sim = scenario.simulator
    t_end = n * sim.period
    tau_start, tau_end = pins(traj.u, split=split)
    nq = tau_start.shape[1]
    d_all = sim.disturbance_samples(np.append(traj.t, t_end))
    if d_all.size != (n + 1) * nq:  # a plant with no disturbance input (LinearSimulator's are (N + 1, 0))
        d_all = np.zeros((n + 1, nq))
    return evaluate_arrays(funcs, t=traj.t, x=traj.x, r=traj.r, r_end=scenario.references(np.array([t_end]))[0],
                           z=traj.z, tau_start=tau_start, tau_end=tau_end, d=d_all[:n].reshape(n, nq),
                           d_end=d_all[n].reshape(nq), factors=factors)


def assess(law, scenario, *, runs: dict, measured=None, measured_metrics=None, campaign=None) -> dict:
    """Every premise of the law's certificate judged where the build can judge it (metrics ``certificate_premises``).

    Parameters
    ----------
    law : synth.law.Law
    scenario : verify.scenarios.Scenario
    runs : dict
        ``{"numpy": Trajectory, "generated_c": Trajectory}``: the nominal runs.
    measured : tuple or None
        ``(Trajectory, split)`` of the measured loop (the board's), None without a board.
    measured_metrics : dict or None
        Metrics ``measured_loop`` (its estimator's errors, for the ``noise`` premises).
    campaign : dict or None
        Metrics ``campaign`` (its ``premises`` figures and drawn factors), None without one.
    """
    premises = tuple(getattr(law, "premises", ()))
    if not premises:
        why = ("the law states no certificate" if law.certificate is None else
               "the family lists no premises for its certificate")
        return {"applies": False, "reason": why}
    plant = scenario.simulator.plant
    funcs = point_functions(plant, law)
    along = {}
    if funcs is not None:
        labels = {"numpy": NOMINAL_NUMPY, "generated_c": NOMINAL_C}
        for key, traj in runs.items():
            along[labels.get(key, key)] = evaluate_run(funcs, traj, scenario)
        if measured is not None:
            along[MEASURED] = evaluate_run(funcs, measured[0], scenario, split=measured[1])
    camp = campaign if isinstance(campaign, dict) and campaign.get("applies") else None
    out = []
    for p in premises:
        out.append(_judge(p, law, runs, along, measured, measured_metrics, camp))
    covers = all(e["held"] is True for e in out)
    first = next((e for e in out if e["held"] is not True), None)
    tightened = {}
    for p, e in zip(premises, out):
        if p.kind == "run" and p.tighten is not None and e["held"] is False:
            tightened[p.key] = _tighten(p, e)
    return {"applies": True, "covers": covers, "premises": out, "tightened": tightened,
            "verdict": _verdict(covers, first, out), "campaign_runs": (camp or {}).get("runs")}


def _where(where: str, value, bound, held, **extra) -> dict:
    return {"where": where, "value": value, "bound": bound, "held": held, **extra}


def _judge(p, law, runs, along, measured, measured_metrics, camp) -> dict:
    e = {"key": p.key, "name": p.name, "statement": p.statement, "kind": p.kind, "bound": p.bound, "unit": p.unit,
         "then": p.then, "why": p.why, "evaluations": []}
    ev = e["evaluations"]
    if p.kind == "design":
        ev.append(_where("design", p.value, p.bound, p.design_verdict()))
    elif p.kind == "unchecked":
        ev.append(_where("no run can check it", None, p.bound, None))
    elif p.kind in ("run", "initial"):
        for where, res in along.items():
            fig = res["figures"].get(p.key)
            if fig is not None:
                ev.append(_where(where, fig["max"], p.bound, bool(fig["max"] <= p.bound), t=fig["t"], at=fig["at"],
                                 readings=res["readings"].get(p.key, {})))
        cp = ((camp or {}).get("premises") or {}).get(p.key)
        if cp is not None:
            ev.append(_where(f"{CAMPAIGN} ({camp['runs']} runs)", cp["max"], p.bound, bool(cp["max"] <= p.bound),
                             t=cp["t"], at=cp["at"], run=cp["run"], readings=cp.get("readings", {})))
        if not ev:
            ev.append(_where("no run gives the law's inputs and the plant's state to check it on", None, p.bound,
                             None))
    elif p.kind == "certificate":
        for key, where in (("numpy", NOMINAL_NUMPY), ("generated_c", NOMINAL_C)):
            if key in runs and law.numpy_certificate is not None:
                tr = runs[key]
                m = _margins(law, tr)
                k = _argmax(-m)
                ev.append(_where(where, -_value(-m, k), 0.0, bool(np.isfinite(m[k]) and m[k] >= 0.0),
                                 t=float(tr.t[k]), at="a sample", figure="smallest certificate margin"))
        if measured is not None and law.numpy_certificate is not None:
            tr = measured[0]
            m = _margins(law, tr)
            k = _argmax(-m)
            ev.append(_where(MEASURED, -_value(-m, k), 0.0, bool(np.isfinite(m[k]) and m[k] >= 0.0),
                             t=float(tr.t[k]), at="a sample", figure="smallest certificate margin"))
        cc = (camp or {}).get("certificate") or {}
        if cc.get("applies"):
            ev.append(_where(f"{CAMPAIGN} ({camp['runs']} runs)", cc["min_margin"], 0.0,
                             bool(cc["min_margin"] is not None and cc["min_margin"] >= 0.0),
                             runs_outside=cc["runs_outside"], figure="smallest certificate margin"))
    elif p.kind == "model":
        ev.append(_where("nominal runs and measured loop (the model's own plant)", 0.0, p.bound, True))
        if camp is not None:
            spread = camp.get("largest_link_factor_deviation")
            if spread is not None:
                ev.append(_where(f"{CAMPAIGN} ({camp['runs']} runs)", spread, p.bound,
                                 bool(spread <= p.bound), figure="largest |link factor - 1|"))
    elif p.kind == "noise":
        ev.append(_where("nominal runs (the exact state, rounded to the step's precision)", 0.0, p.bound, True))
        mm = measured_metrics if isinstance(measured_metrics, dict) and measured_metrics.get("applies") else None
        if mm is not None:
            err = _estimate_error(mm)
            ev.append(_where(MEASURED, err, p.bound, bool(err <= p.bound), figure="largest |estimate - state|"))
        if camp is not None and camp.get("noise"):
            ev.append(_where(f"{CAMPAIGN} ({camp['runs']} runs)", float(camp["noise"]), p.bound, False,
                             figure=f"reading noise, {camp.get('noise_unit', '')}"))
    held = [x["held"] for x in ev]
    e["held"] = (False if any(h is False for h in held) else (None if any(h is None for h in held) else True))
    failed = next((x for x in ev if x["held"] is False), None)
    e["failed_at"] = failed
    return e


def _margins(law, tr) -> np.ndarray:
    """The law's numpy certificate at every sample of a run.

    On the plant's true state where the law reads the state (a robot law: the proof's region is one of q, not
    of the board's estimate of it), else on what the step read (an output-feedback law's measured output,
    exact in the nominal runs).
    """
    N = len(tr.t)
    xs = tr.x[:N] if np.shape(tr.x)[1] == law.nx else tr.y
    zs = tr.z if tr.z is not None else np.zeros((N + 1, 0))
    return np.array([law.numpy_certificate(xs[k], tr.r[k], zs[k]) for k in range(N)])


def _estimate_error(mm: dict) -> float:
    """The measured loop's largest estimator error over angles and velocities (its metrics)."""
    vals = []
    for key in ("angle_measurement", "velocity_estimate"):
        v = (mm.get(key) or {}).get("max_abs_error")
        if v is not None:
            vals += list(np.atleast_1d(v))
    return float(max(vals)) if vals else float("nan")


def _tighten(p, e) -> dict:
    """The least bound for which a run premise held over the nominal run and the campaign's plants, and the
    certificate solved again with it (the family's ``tighten``)."""
    over = [x for x in e["evaluations"] if x["where"] == NOMINAL_NUMPY or x["where"].startswith(CAMPAIGN)]
    least = max(float(x["value"]) for x in over) if over else None
    if least is None or not np.isfinite(least):
        return {"least_bound": least, "over": [x["where"] for x in over], "holds": False,
                "why": "no finite figure to tighten with"}
    res = dict(p.tighten(max(least, 0.0)))
    return {"least_bound": least, "over": [x["where"] for x in over], **res}


def _verdict(covers: bool, first, out) -> str:
    """One sentence: the proof covers this run, or the first premise that did not hold, where and by how much."""
    if covers:
        return "the proof covers this run: every premise held wherever it was checked"
    if first["held"] is None:
        return (f"the proof does not cover this run: premise '{first['name']}' could not be checked "
                f"({first['why'] or 'no figure'})")
    f = first["failed_at"]
    return (f"the proof does not cover this run: premise '{first['name']}' failed on the {f['where']}"
            + (f" at t = {f['t']:.4g} s ({f.get('at')})" if f.get("t") is not None else "")
            + f": {_num(f['value'])} against its bound {_num(f['bound'])} {first['unit']}".rstrip())


def _num(v) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


