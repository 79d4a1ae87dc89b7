"""The generated step against its reference, sample by sample: host C, its certificate monitor, the ARM build.

:func:`per_step_comparison` replays a run's (x, r, z) through the law's
numpy step and a C step and judges each difference against the float32
bound of :mod:`verify.checks.step_bound`; :func:`certificate_comparison`
does the same for the certificate monitor; :func:`processor_in_the_loop`
replays a host run on the target build in the emulated Cortex-M4.
"""

from __future__ import annotations

import numpy as np

from codegen.host import STATUS_NONFINITE_INPUT, STATUS_NULL_ARG, STATUS_OUTSIDE_CERTIFICATE, STATUS_Z_INVALID

from ..loops import divergence, progress
from ..loops.closed_loop import PROGRESS_EVERY, Trajectory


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
        the generated step at each sample (:func:`verify.checks.step_bound.step_error_bound`):
        the implementation under test is the law's generated C.

    Returns
    -------
    dict
        ``max_abs_u``, ``max_rel_u`` (relative to max |u| limit),
        ``max_abs_z``, ``u_scale``, ``samples``, the per-sample absolute u
        errors ``u_err`` (max over outputs); with ``bound``, also ``bound``
        (:func:`verify.checks.step_bound.ratio_figures`: ``max_ratio``, where, ...)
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



def observer_inputs(counts, tau_applied, measure) -> np.ndarray:
    """The board observer's inputs at every sample of a measured-loop run: rows [q_meas, τ_a, τ_b, first].

    Parameters
    ----------
    counts : (N, n) array
        The ADC counts the board read (``FirmwareController.log["counts"]``).
    tau_applied : (N, n) array
        The torque the pins were given at each sample (``log["tau_cmd"]``): the board's τ_b at
        sample k is the one of k - 1, its τ_a the one of k - 2 (zero before the first write).
    measure : callable
        counts -> (q, status): the board's own calibration (``HostBoard.measure``), so that q is the
        float32 angle the C observer read.
    """
    counts = np.asarray(counts)
    tau = np.asarray(tau_applied, float)
    N, n = tau.shape
    X = np.zeros((N, 3 * n + 1))
    for k in range(N):
        X[k, :n] = measure(counts[k])[0]
    X[1:, 2 * n:3 * n] = tau[:-1]
    X[2:, n:2 * n] = tau[:-2]
    X[0, 3 * n] = 1.0
    return X


def observer_per_step(observer, X, observer_c, *, period: float, max_samples: int | None = None) -> dict:
    """The board's generated observer against its numpy twin from identical inputs, sample by sample.

    :func:`per_step_comparison` on the observer's step (a :class:`synth.law.Law` of
    :mod:`synth.observer`): its x rows ``X`` (:func:`observer_inputs`), no r, its state z recomputed
    by the twin, each output difference judged against the printed observer's float32 bound.
    """
    from types import SimpleNamespace

    X = np.asarray(X, float)
    run = SimpleNamespace(t=np.arange(len(X)) * period, y=X, r=np.zeros((len(X), 0)))
    return per_step_comparison(observer, run, observer_c, max_samples=max_samples)
