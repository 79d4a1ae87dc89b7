"""Closed-loop runs: one interface, several implementations of the step.

Every controller has ``reset()`` and ``step(x, r) -> (u, status)``, with
the semantics of the generated C wrapper (codegen): non-finite inputs give
``u_safe`` and the NONFINITE_INPUT flag; a non-finite law output gives
``u_safe`` and FAULT; otherwise u is clipped (SATURATED when it was) and
the internal state advances. The implementations:

* :class:`NumpyController` - the law's independent numpy step, from the paper;
* :class:`CasadiController` - the CasADi step in double precision;
* ``codegen.host.HostController`` - the generated float32 C library;
* ``codegen.pil.PilController`` - the linked target ELF in an emulated
  Cortex-M4 (see :func:`processor_in_the_loop`);
* :class:`FirmwareController` - the measured loop: the host build's
  ``<p>_fw_step`` (board layer + law) fed ADC counts of the simulated
  angles, its duty and direction turned into torque at the board's output latency.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import progress

#: samples between two updates of a progress bar
PROGRESS_EVERY = 1000

# the wrapper's status flags, one definition (the generated C's)
from codegen.host import (STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_NULL_ARG, STATUS_OK,  # noqa: F401
                          STATUS_OUTSIDE_CERTIFICATE, STATUS_SATURATED, STATUS_Z_INVALID)
from codegen.board import STATUS_DRIVERS_OFF, STATUS_SENSOR_FAULT  # noqa: F401

from . import divergence


class StepRaised(ArithmeticError):
    """A controller's step raised a numpy or linear-algebra error inside the loop (the message says when)."""


class _PythonController:
    """Wrapper semantics around a numpy ``(x, r, z) -> (u_raw, z_next)``.

    Called 50,000 times a run in the seed 003 designs: the checks are the
    generated wrapper's, written with the fewest numpy calls (a method
    ``.all()`` instead of ``np.all``, the clip as ``minimum(maximum(.))``,
    which is what ``np.clip`` computes on the finite values it gets here).
    """

    def __init__(self, law, fn):
        self.law = law
        self._fn = fn
        self._u_min = np.asarray(law.u_min, dtype=float)
        self._u_max = np.asarray(law.u_max, dtype=float)
        self.reset()

    def reset(self):
        self.z = np.array(self.law.z0, dtype=float)

    def step(self, x, r):
        x = np.asarray(x, dtype=float)
        r = np.asarray(r, dtype=float)
        if not (np.isfinite(x).all() and np.isfinite(r).all()):
            return self.law.u_safe.copy(), STATUS_NONFINITE_INPUT
        u_raw, z_next = self._fn(x, r, self.z)
        u_raw = np.asarray(u_raw, dtype=float).reshape(-1)
        z_next = np.asarray(z_next, dtype=float).reshape(-1)
        if not (np.isfinite(u_raw).all() and np.isfinite(z_next).all()):
            return self.law.u_safe.copy(), STATUS_FAULT
        u = np.minimum(np.maximum(u_raw, self._u_min), self._u_max)  # law.saturate, u_raw finite
        self.z = z_next
        return u, (STATUS_SATURATED if (u != u_raw).any() else STATUS_OK)


class NumpyController(_PythonController):
    """The law's independent numpy implementation (``law.numpy_step``)."""

    def __init__(self, law):
        super().__init__(law, law.numpy_step)


class CasadiController(_PythonController):
    """The law's CasADi step evaluated in double precision."""

    def __init__(self, law):
        super().__init__(law, law.evaluate)


class FirmwareController:
    """The measured loop: the plant driven by the host build's ``<p>_fw_step``, as the firmware runs it.

    At each sample k (the scenario's reference is ignored: the board makes
    its own r(k)):

    1. the simulated angles q(k) become ADC counts (``BoardSpec.counts``: the
       calibration inverted, rounded to a whole code, clipped to 12 bits);
    2. ``<p>_fw_step`` runs: counts -> rad, range and glitch checks, the
       velocity estimate, r(k), the law, torque -> duty and direction;
    3. with ``output_timing = "next_tick"``, the torque applied over period k is the one computed at k - 1 (one
       sample of computation delay; zero at k = 0, drivers at rest), from the
       duty and direction through the actuator constant (``BoardSpec.torque``);
       when the step reports DRIVERS_OFF the drivers are off at once (zero
       torque over period k: the I/O layer disables them in the same
       interrupt, microseconds after writing the previous duty, which is
       neglected); with ``"end_of_step"`` the step returns ``[u_before,
       u_after]``: the torque on the pins until the step's write (the
       latency, the simulator's ``switch_at``) and the one computed at k
       after it (zero once the drivers are off).

    Parameters
    ----------
    host_board : codegen.board.HostBoard
    glitches : dict, optional
        ``{k: counts}``: the ADC reading of sample k replaced by these counts
        (fault-injection scenarios).
    noise : (N, nq) array, optional
        Added to the reading of sample k, in ADC counts, before it is rounded
        (a campaign's sensor noise; ``BoardSpec.counts`` with ``noise``).

    Attributes
    ----------
    log : dict of lists
        Per sample: ``counts``, ``x_board`` (the [q, v] the law got),
        ``tau_cmd`` (torque computed at k, applied at k + 1), ``status``.
    """

    def __init__(self, host_board, *, glitches: dict | None = None, noise=None):
        self.board = host_board
        self.spec = host_board.spec
        self.glitches = dict(glitches or {})
        self.noise = None if noise is None else np.asarray(noise, dtype=float)
        self.reset()

    def reset(self):
        self.board.reset()
        self.k = 0
        self._pending = np.zeros(self.spec.nq)
        self.log = {"counts": [], "x_board": [], "tau_cmd": [], "status": []}

    @property
    def z(self) -> np.ndarray:
        """The law's internal state inside the board (float32 values as float64)."""
        return self.board.z

    @property
    def switch_at(self) -> float | None:
        """When the torque changes inside a period (``BoardSpec.switch_at``): :func:`simulate` then
        splits the plant's period there."""
        return self.spec.switch_at

    def step(self, x, r):
        """One sample: the applied torque over this period and the board's status."""
        n = self.spec.nq
        counts = self.spec.counts(np.asarray(x, float)[:n],
                                  noise=None if self.noise is None else self.noise[self.k])
        if self.k in self.glitches:
            counts = np.asarray(self.glitches[self.k], dtype=np.uint16).reshape(n)
        duty, direction, status = self.board.step(counts)
        tau = self.spec.torque(self.spec.pin_duty(duty), direction)  # what the PWM pins carry
        if self.switch_at is not None:
            # the pins keep the last written torque until the step ends, then carry this one (nothing,
            # once the drivers are off): [u_before, u_after] for a RobotSimulator(switch_at=latency)
            after = np.zeros(n) if status & STATUS_DRIVERS_OFF else tau
            applied = np.concatenate([self._pending, after])
            self._pending = after
        else:
            applied = np.zeros(n) if status & STATUS_DRIVERS_OFF else self._pending
            self._pending = tau
        self.log["counts"].append(counts)
        self.log["x_board"].append(self.board.estimate())
        self.log["tau_cmd"].append(tau)
        self.log["status"].append(status)
        self.k += 1
        return applied.copy(), status


@dataclass
class Trajectory:
    """A closed-loop run sampled at the controller rate.

    Attributes
    ----------
    t : (N,) sample times; x : (N+1, nx) plant states (x[k] at t[k], last
    one after the run); y : (N, nx_law) what the controller saw;
    r : (N, nr) its reference input; u : (N, nu) its output;
    status : (N,) status flags; desired, output : (N, ny) the tracked
    signal and the plant's output at each sample; disturbance : (N, nd);
    z : (N+1, nz) the controller's internal state (z[k] before sample k,
    the last one after the run), or None for a controller without one.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u: np.ndarray
    status: np.ndarray
    desired: np.ndarray
    output: np.ndarray
    disturbance: np.ndarray
    period: float
    z: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """Tracking error desired - output at each sample."""
        return self.desired - self.output


def simulate(scenario, controller, *, n_steps: int | None = None, loop: str = "auto") -> Trajectory:
    """Run ``controller`` against the scenario's plant simulator.

    Parameters
    ----------
    scenario : verify.scenarios.Scenario
    controller : object with ``reset()`` and ``step(x, r) -> (u, status)``
        (and optionally a ``z`` property, recorded each sample).
    n_steps : int, optional
        Number of samples (default: the scenario's duration).
    loop : {"auto", "python", "compiled"}
        ``"compiled"`` runs plant and generated-C step in one C loop
        (:mod:`verify.compiled_loop`; a host C controller against a robot
        plant only), ``"python"`` the loop below, ``"auto"`` the compiled
        one wherever it applies. Both give the same run.
    """
    from . import compiled_loop

    if loop not in ("auto", "python", "compiled"):
        raise ValueError(f"loop must be 'auto', 'python' or 'compiled', got {loop!r}")
    switch_at = getattr(controller, "switch_at", None)
    if switch_at is not None:  # a board that writes its duty inside the period: the plant sees it there
        scenario = replace(scenario, simulator=scenario.simulator.with_switch_at(switch_at))
    sim = scenario.simulator
    N = scenario.n_steps() if n_steps is None else int(n_steps)
    if loop == "compiled" and not compiled_loop.applies(scenario, controller):
        raise ValueError(f"the compiled loop runs a generated-C HostController or a FirmwareController (no "
                         f"glitches) against a RobotSimulator, not {type(controller).__name__} against "
                         f"{type(sim).__name__}")
    if loop != "python" and compiled_loop.applies(scenario, controller):
        run = compiled_loop.run(scenario, controller, N)
    else:
        run = _python_loop(scenario, controller, N)
    return _trajectory(scenario, N, run)


def _trajectory(scenario, N: int, run: dict) -> Trajectory:
    """The :class:`Trajectory` of a run's arrays: the tracked signal, output and disturbance from the scenario."""
    sim = scenario.simulator
    t = np.arange(N) * sim.period
    x = run["x"]
    return Trajectory(
        t=t, x=x, y=run["y"], r=run["r"], u=run["u"], status=run["status"],
        desired=scenario.desireds(t),
        output=scenario.outputs(x[:N]),
        disturbance=sim.disturbance_samples(t), period=sim.period, z=run["z"])


# a step whose numbers overflow returns non-finite values, which the wrapper semantics turn into
# STATUS_FAULT (as the generated C does); numpy's warnings about them would only be noise
@np.errstate(over="ignore", invalid="ignore", divide="ignore")
def _python_loop(scenario, controller, N: int) -> dict:
    sim = scenario.simulator
    controller.reset()
    x = np.asarray(scenario.x0, dtype=float).copy()
    has_z = hasattr(controller, "z")
    xs, ys, us, st = [x], [], [], []
    zs = [np.array(controller.z, dtype=float)] if has_z else None
    R = scenario.references(np.arange(N) * sim.period)
    split = getattr(sim, "switch_at", None) is not None
    shown = progress.bar(N, f"{type(controller).__name__} loop")
    state_names = divergence.state_names(sim, x.size)
    names = divergence.state_names(sim, len(sim.measure(x)))
    for k in range(N):
        if k % PROGRESS_EVERY == 0:
            shown.update(min(PROGRESS_EVERY, N - k))
        t = k * sim.period
        y = sim.measure(x)
        r = R[k]
        try:
            u, status = controller.step(y, r)
        except (np.linalg.LinAlgError, ArithmeticError) as exc:  # the step's own numerics: say when and where
            raise StepRaised(f"{type(controller).__name__} raised {type(exc).__name__} at t = {t:.4f} s ({exc}); "
                             f"the state it read: {divergence._state_text(names, y)}") from exc
        ys.append(y)
        # a split period's input is [u_before, u_after]: the run records the torque after the switch
        us.append(np.asarray(u, dtype=float)[len(u) // 2:] if split else np.asarray(u, dtype=float))
        st.append(status)
        if has_z:
            zs.append(np.array(controller.z, dtype=float))
        x = sim.step(x, u, t)
        if not np.isfinite(x).all():
            raise divergence.non_finite(t + sim.period, xs[-1], x, state_names)
        xs.append(x)
    shown.close()
    n_y = len(sim.measure(np.asarray(scenario.x0, dtype=float)))
    return {"x": np.array(xs), "y": np.array(ys).reshape(N, n_y), "r": R,
            "u": np.array(us).reshape(N, -1), "status": np.array(st, dtype=int),
            "z": np.array(zs) if has_z else None}


def per_step_comparison(law, traj: Trajectory, law_step_c, *, max_samples: int | None = None,
                        bound: bool = True):
    """Feed the same (x, r, z) to the reference and to a C law step.

    The internal state z along the run is recomputed with the reference
    (so both implementations see identical inputs at every sample).

    Parameters
    ----------
    law : synth.law.Law
    traj : Trajectory
        Run whose measured states and references are replayed.
    law_step_c : callable
        ``(x, r, z) -> (u, z_next)`` of the implementation under test, u
        after saturation (e.g. :func:`host_step_from_state`); with a
        ``many(X, R, Z) -> (U, Z_next)`` method (rows are samples, each
        started from its own z) the implementation is run on all samples
        at once. The reference's u is saturated the same way before comparing.
    bound : bool
        Judge the differences against the float32 rounding-error bound of
        the generated step at each sample (:func:`verify.step_bound.step_error_bound`):
        the implementation under test is the law's generated C.

    Returns
    -------
    dict
        ``max_abs_u``, ``max_rel_u`` (relative to max |u| limit),
        ``max_abs_z``, ``u_scale``, ``samples``, the per-sample absolute u
        errors ``u_err`` (max over outputs); with ``bound``, also ``bound``
        (:func:`verify.step_bound.ratio_figures`: ``max_ratio``, where, ...)
        and ``pass`` (every difference within its bound).
    """
    scale = float(np.max(np.maximum(np.abs(law.u_min), np.abs(law.u_max))))
    n = len(traj.t) if max_samples is None else min(max_samples, len(traj.t))
    Y, R = np.asarray(traj.y[:n], dtype=float), np.asarray(traj.r[:n], dtype=float)
    # the reference first: it alone decides the z path both implementations start each sample from
    u_ref, z_in, z_ref = np.zeros((n, law.nu)), np.zeros((n, law.nz)), np.zeros((n, law.nz))
    u_lo, u_hi = np.asarray(law.u_min, dtype=float), np.asarray(law.u_max, dtype=float)
    z = np.array(law.z0, dtype=float)
    step = law.numpy_step
    shown = progress.bar(n, "per-step comparison")
    # a run-away internal state (an adaptive gain past float range) is the law's divergence, said as such:
    # numpy's overflow warnings and the LinAlgError of a non-finite matrix are not the user's business
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in range(n):
            if k % PROGRESS_EVERY == 0:
                shown.update(min(PROGRESS_EVERY, n - k))
            try:
                u_k, z_next = step(Y[k], R[k], z)
            except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
                raise divergence.law_state_diverged(float(traj.t[k]), z, None, law.z_names,
                                                    label="per-step comparison, numpy step",
                                                    cause=f"{type(exc).__name__}: {exc}") from exc
            z_next = np.asarray(z_next, dtype=float).reshape(-1)
            if not np.all(np.isfinite(z_next)):
                raise divergence.law_state_diverged(float(traj.t[k]), z, z_next, law.z_names,
                                                    label="per-step comparison, numpy step")
            z_in[k] = z
            u_ref[k] = u_k
            z = z_next
            z_ref[k] = z
    shown.close()
    u_ref = np.minimum(np.maximum(u_ref, u_lo), u_hi)  # law.saturate of every row (np.clip's arithmetic)
    if hasattr(law_step_c, "many"):
        u_c, z_c = law_step_c.many(Y, R, z_in)
    else:
        u_c, z_c = np.zeros((n, law.nu)), np.zeros((n, law.nz))
        for k in range(n):
            u_c[k], z_c[k] = law_step_c(Y[k], R[k], z_in[k])
    u_each = np.abs(np.asarray(u_c, dtype=float).reshape(n, law.nu) - u_ref)
    u_err = u_each.max(axis=1) if (law.nu and n) else np.zeros(n)
    z_err = np.abs(np.asarray(z_c) - z_ref).max(axis=1) if (law.nz and n) else np.zeros(n)
    out = {"max_abs_u": float(u_err.max(initial=0.0)), "max_rel_u": float(u_err.max(initial=0.0) / scale),
           "max_abs_z": float(z_err.max(initial=0.0)), "u_scale": scale, "samples": n, "u_err": u_err}
    if bound:
        from .step_bound import ratio_figures, step_error_bound

        figures = ratio_figures(u_each, step_error_bound(law, Y, R, z_in))
        out["pass"] = figures.pop("pass")
        out["bound"] = figures
    return out


#: generated float32 certificate margin vs its double numpy twin, per sample, as a
#: fraction of (1 + |margin|) (margins are dimensionless, 1 or O(1) at the
#: centre of the certified region, 0 on its boundary). A margin is a quadratic
#: form or a few of them (O(n^2) float32 products and sums, n <= 24 here) on
#: O(1) normalised terms: ~1e-6 measured; 1e-4 leaves a factor ~100 and still
#: flags a wrong matrix, sign or level (> 1e-2). Ours.
CERTIFICATE_REL_F32 = 1e-4


def certificate_comparison(law, traj: Trajectory, certificate_c, *, status=True) -> dict:
    """The C certificate margin vs its numpy twin at every sample of a generated-C run.

    Both are evaluated at the (x, r, z) the C step saw (``traj.y``, ``traj.r``
    and ``traj.z[k]``, the state before sample k), so the OUTSIDE_CERTIFICATE
    bits of ``traj.status`` can be counted against the numpy margin's sign.

    Parameters
    ----------
    law : synth.law.Law
        With ``certificate`` and ``numpy_certificate``.
    traj : Trajectory
        The generated-C run.
    certificate_c : callable
        ``(x, r, z) -> margin`` of the implementation under test
        (``HostController.certificate``, or :func:`host_certificate`, whose
        ``many(X, R, Z)`` gives the margins of all rows at once).
    status : bool
        Count the status bits (False for a run of another controller).

    Returns
    -------
    dict
        ``max_abs_diff``, ``max_rel_diff`` (of 1 + |margin|), ``tolerance``
        (:data:`CERTIFICATE_REL_F32`), ``samples``, ``negative_samples`` (numpy
        margin < 0), ``min_margin`` and ``min_margin_t`` (s), ``status_bit_count``,
        ``within_tolerance_of_zero`` (samples whose sign is not decided at the
        tolerance: not counted either way), ``bit_mismatches`` (samples where
        the bit disagrees with a decided sign), ``checked_samples`` (samples
        where the step reached the monitor: inputs finite, z valid) and ``pass``.
    """
    n = len(traj.t)
    nz = law.nz
    Z = np.asarray(traj.z[:n], dtype=float) if (nz and traj.z is not None) else np.zeros((n, nz))
    m_np = np.zeros(n)
    twin = law.numpy_certificate
    for k in range(n):
        m_np[k] = float(twin(traj.y[k], traj.r[k], Z[k]))
    if hasattr(certificate_c, "many"):
        m_c = np.asarray(certificate_c.many(traj.y[:n], traj.r[:n], Z), dtype=float)
    else:
        m_c = np.array([float(certificate_c(traj.y[k], traj.r[k], Z[k])) for k in range(n)])
    with np.errstate(invalid="ignore", over="ignore"):
        diff = np.abs(m_c - m_np)
        rel = diff / (1.0 + np.abs(m_np))
    rel = np.where(np.isfinite(rel), rel, np.inf)
    band = CERTIFICATE_REL_F32 * (1.0 + np.abs(m_np))
    decided_out = m_np < -band
    decided_in = m_np > band
    reached = np.ones(n, bool)
    bits = np.zeros(n, bool)
    if status:
        st = np.asarray(traj.status, dtype=int)[:n]
        reached = (st & (STATUS_NONFINITE_INPUT | STATUS_Z_INVALID | STATUS_NULL_ARG)) == 0
        bits = (st & STATUS_OUTSIDE_CERTIFICATE) != 0
    mismatch = reached & ((decided_out & ~bits) | (decided_in & bits)) if status else np.zeros(n, bool)
    k_min = int(np.argmin(m_np)) if n else 0
    max_rel = float(rel.max(initial=0.0))
    out = {
        "what": law.certificate_what,
        "samples": n, "checked_samples": int(reached.sum()),
        "max_abs_diff": float(diff.max(initial=0.0)) if np.all(np.isfinite(diff)) else float("inf"),
        "max_rel_diff": max_rel, "tolerance": CERTIFICATE_REL_F32,
        "negative_samples": int(np.sum(m_np < 0.0)),
        "min_margin": float(m_np[k_min]) if n else None,
        "min_margin_t": float(traj.t[k_min]) if n else None,
        "status_bit_count": int(bits.sum()),
        "within_tolerance_of_zero": int(np.sum(~decided_out & ~decided_in)),
        "bit_mismatches": int(mismatch.sum()),
    }
    out["pass"] = bool(max_rel <= CERTIFICATE_REL_F32 and out["bit_mismatches"] == 0)
    return out


class _HostStepFromState:
    """``(x, r, z) -> (u, z_next)`` of a generated-C controller started from z (:func:`host_step_from_state`)."""

    def __init__(self, controller):
        self.controller = controller

    def __call__(self, x, r, z):
        c = self.controller
        c.set_z(z)
        u, _ = c.step(x, r)
        return u, c.z

    def many(self, X, R, Z) -> tuple[np.ndarray, np.ndarray]:
        """Row k: ``self(X[k], R[k], Z[k])`` for every k, u and z_next as float64 arrays (n, nu), (n, nz).

        The very calls of :meth:`__call__` (``set_z``, the generated
        ``<prefix>_step`` through its C entry, z read back), on inputs rounded
        to float32 once for the whole run (``as_float32``'s rounding) rather
        than at each call: ~3 us a sample instead of ~35.
        """
        import ctypes

        c = self.controller
        n = len(X)
        with np.errstate(over="ignore"):  # as codegen.host.as_float32: beyond float32 is +-Inf
            X32, R32, Z32 = (np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(n, -1), dtype="<f4")
                             for a in (X, R, Z))
        for a, m, what in ((X32, c.nx, "x"), (R32, c.nr, "r"), (Z32, c.nz, "z")):
            if a.shape != (n, m):
                raise ValueError(f"{what} rows must have {m} entries, got shape {a.shape}")
        U32 = np.zeros((n, c.nu), dtype="<f4")
        Zn = np.zeros((n, c.nz))
        step_addr, state = c.c_entry()
        call = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                ctypes.c_void_p)(step_addr)
        xa, ra, ua = X32.ctypes.data, R32.ctypes.data, U32.ctypes.data
        sx, sr, su = 4 * c.nx, 4 * c.nr, 4 * c.nu
        for k in range(n):
            c.set_z(Z32[k])
            call(state, xa + k * sx, (ra + k * sr) if c.nr else None, ua + k * su)
            Zn[k] = c.z
        return U32.astype(np.float64), Zn


class _HostCertificate:
    """``(x, r, z) -> margin`` of a generated-C controller's monitor (:func:`host_certificate`)."""

    def __init__(self, controller):
        self.controller = controller

    def __call__(self, x, r, z):
        return self.controller.certificate(x, r, z)

    def many(self, X, R, Z) -> np.ndarray:
        """Row k: ``self(X[k], R[k], Z[k])``, on rows rounded to float32 once (``as_float32``'s rounding,
        which the call then passes bit for bit) and passed to the monitor by address."""
        n = len(X)
        with np.errstate(over="ignore"):  # as codegen.host.as_float32: beyond float32 is +-Inf
            X32, R32, Z32 = (np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(n, -1), dtype="<f4")
                             for a in (X, R, Z))
        import ctypes

        # the monitor called at its address on row addresses: no array conversion per call (~1 us a row)
        vp = ctypes.c_void_p
        cert = ctypes.CFUNCTYPE(ctypes.c_float, vp, vp, vp)(self.controller.certificate_entry())
        rows = [(a.ctypes.data, a.strides[0] if a.shape[1] else 0) for a in (X32, R32, Z32)]
        return np.array([cert(*(base + k * stride for base, stride in rows)) for k in range(n)], dtype=float)


def host_certificate(controller):
    """``(x, r, z) -> margin`` of a generated-C controller's certificate monitor, with ``many(X, R, Z)``
    for :func:`certificate_comparison`."""
    return _HostCertificate(controller)


def host_step_from_state(controller):
    """``(x, r, z) -> (u, z_next)`` of a generated-C controller started from z.

    Sets the C state's z (``HostController.set_z``), runs one wrapper step
    and reads z back: the per-step comparison feeds identical inputs to the
    C code and to the reference. Its ``many(X, R, Z)`` does the same on
    every row at once (:func:`per_step_comparison` uses it).
    """
    return _HostStepFromState(controller)


def float32_ulp_distance(a, b) -> np.ndarray:
    """Distance in float32 units in the last place between arrays of float32 values."""
    def ordered(v):
        i = np.asarray(v, dtype=np.float32).view(np.int32).astype(np.int64)
        return np.where(i < 0, np.int64(-(2 ** 31)) - i, i)

    return np.abs(ordered(a) - ordered(b))


# Instructions per step are counted on the first samples only: the count
# needs a Python hook per instruction (ten times the emulation cost), and a
# step's path length barely varies (the budget measures the worst case).
PIL_COUNTED_SAMPLES = 50


def processor_in_the_loop(target, traj: Trajectory, *, u_scale: float, max_samples: int = 2000) -> dict:
    """Replay a generated-C run's inputs on the target build and compare.

    The target controller (``codegen.pil.PilController``, the linked ARM
    ELF in an emulated Cortex-M4) gets the same measured states and
    references as the host C controller had in ``traj``, starting from z0,
    so both follow the same internal-state path. Arithmetic is IEEE
    float32 on both, so the outputs agree to the bit except where libm
    differs (newlib vs glibc sinf/cosf, ~1 ulp).

    An ulp of u itself is the wrong yardstick when u is a small difference
    of large terms (a 1-ulp change of a 10 N m term is many ulps of a
    0.01 N m result), so the difference is also given in float32 eps of
    ``u_scale`` (the largest input limit).

    Returns
    -------
    dict
        ``samples``, ``max_ulp`` and ``mean_ulp`` of u (target vs host),
        ``max_abs_u_diff``, ``max_eps_of_scale`` (= max |du| / (eps32 u_scale)),
        ``bit_identical_fraction``, ``status_mismatches``, and the
        instruction counts per step over the first ``PIL_COUNTED_SAMPLES``
        (``instructions_mean``, ``_max``, ``instructions_counted_samples``).
    """
    n = min(max_samples, len(traj.t))
    target.reset()
    ulps, diffs, counts, mismatches = [], [], [], 0
    for k in range(n):
        target.count_instructions = k < PIL_COUNTED_SAMPLES
        u, status = target.step(traj.y[k], traj.r[k])
        ulps.append(float32_ulp_distance(u, traj.u[k]).max(initial=0))
        diffs.append(float(np.abs(u - traj.u[k]).max(initial=0.0)))
        if target.last_instructions is not None:
            counts.append(target.last_instructions)
        mismatches += int(status != traj.status[k])
    ulps = np.array(ulps)
    eps32 = float(np.finfo(np.float32).eps)
    max_diff = max(diffs, default=0.0)
    return {"samples": n, "max_ulp": int(ulps.max(initial=0)), "mean_ulp": float(ulps.mean()) if n else 0.0,
            "max_abs_u_diff": max_diff, "max_eps_of_scale": max_diff / (eps32 * u_scale),
            "bit_identical_fraction": float(np.mean(ulps == 0)) if n else 1.0,
            "status_mismatches": mismatches,
            "instructions_mean": float(np.mean(counts)) if n else 0.0,
            "instructions_max": int(max(counts, default=0)), "instructions_counted_samples": len(counts)}
