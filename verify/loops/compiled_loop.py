"""The generated-C closed loop run entirely in C: plant integrator and controller step in one loop.

The Python loop of :func:`verify.loops.closed_loop.simulate` costs tens of
microseconds a sample in call overhead (a CasADi call for the plant period,
a ctypes call and float32 conversions for the step) against ~0.2 us of C
step. Here one C function runs the whole run: each sample it rounds the
state and reference to float32, calls the generated ``<prefix>_step``
through its address in the host library (the very code
:class:`codegen.host.HostController` calls), widens u back to double and
advances the plant by one period with the CasADi-generated RK4 integrator
of :class:`verify.loops.plant_sim.RobotSimulator`, compiled by gcc. The
arithmetic is the Python loop's, operation for operation, so the two loops
give the same trajectory (``tests/test_compiled_loop.py`` holds them to
:data:`verify.checks.tolerances.COMPILED_LOOP_REL`).

It applies to a :class:`codegen.host.HostController` against a
``RobotSimulator`` (the controller sees the full state), and to the measured
loop's :class:`verify.loops.controllers.FirmwareController` (the board's
``<p>_fw_step`` with the potentiometer, PWM-pin and driver models written
out in C, line for line the Python model's); every other pair runs in the
Python loop.
"""

from __future__ import annotations

import ctypes
import hashlib

import numpy as np

from codegen.host import HostController
from . import divergence
from plants import perturbation
from .plant_sim import RobotSimulator, compile_c, plant_c_source, rounding_arguments

#: the loops in C, appended to the CasADi-generated integrator with its helpers
#: (:data:`verify.loops.plant_sim.PLANT_C`); each returns 0, k + 1 when x(k + 1) is not finite, or
#: -(k + 1) when the integrator failed at sample k (-(n_steps + 1): out of memory).
#:
#: ``cl_run``: the generated step (``<p>_step`` of the host build) on the full state.
#: ``cl_run_board``: the measured loop (:class:`verify.loops.controllers.FirmwareController`): the
#: potentiometers (calibration inverted, rounded to the nearest code, clipped to 12 bits),
#: ``<p>_fw_step`` of the host build, the duty the PWM pins carry (``BoardSpec.pin_duty``), the
#: driver's torque, one sample of delay and the safe state; each line is the Python model's
#: operation, in its order.
_LOOPS = r"""
#include <stdint.h>
#include <string.h>

typedef unsigned (*cl_step_t)(void *state, const float *x, const float *r, float *u);
typedef unsigned (*cl_fw_step_t)(void *board, const uint16_t *counts, float *duty, uint8_t *dir);
typedef void (*cl_estimate_t)(const void *board, float *x);
typedef void (*cl_reference_t)(uint32_t k, float *r);
typedef float (*cl_certificate_t)(const float *x, const float *r, const float *z);

/* the plant's period from X[k] to X[k + 1]: 0 to go on, else the loop's return value */
static long cl_advance(plant_work_t *p, double *X, long k, long nx, double period, const double *u,
                       const double *F)
{
    int ret = plant_work_period(p, X + k * nx, u, (double)k * period, F, X + (k + 1) * nx, nx);
    return ret < 0 ? -(k + 1) : (ret > 0 ? k + 1 : 0);
}

static void cl_record_z(double *Z, long row, long nz, const void *state)
{
    long i;
    for (i = 0; i < nz; ++i) Z[row * nz + i] = (double)((const float *)state)[i];
}

long cl_run(cl_step_t step, void *state, long n_steps, long nx, long nu, long nr, long nz,
            double period, const double *x0, const double *F, const double *R, const double *noise,
            long delayed, cl_certificate_t certificate, double *X, double *U, unsigned *S, double *Z, double *M,
            long rounding_ulps, unsigned long long rounding_seed)
{
    plant_work_t p;
    long k, i, rc = 0;
    int ok = plant_work_open(&p);
    p.rounding_ulps = rounding_ulps;
    p.rounding_seed = (uint64_t)rounding_seed;
    float *xf = calloc((size_t)nx + 1, sizeof *xf), *rf = calloc((size_t)nr + 1, sizeof *rf);
    float *uf = calloc((size_t)nu + 1, sizeof *uf), *zf = calloc((size_t)nz + 1, sizeof *zf);
    double *ud = calloc((size_t)nu + 1, sizeof *ud);
    if (!ok || !xf || !rf || !uf || !zf || !ud) { rc = -(n_steps + 1); goto done; }
    memcpy(X, x0, (size_t)nx * sizeof *X);
    cl_record_z(Z, 0, nz, state);
    for (k = 0; k < n_steps && rc == 0; ++k) {
        /* what the step reads: the state, plus the reading's noise (campaigns) */
        for (i = 0; i < nx; ++i) xf[i] = (float)(X[k * nx + i] + (noise ? noise[k * nx + i] : 0.0));
        for (i = 0; i < nr; ++i) rf[i] = (float)R[k * nr + i];
        if (certificate) {
            memcpy(zf, state, (size_t)nz * sizeof *zf); /* z before the step: the monitor's */
            M[k] = (double)certificate(xf, nr ? rf : NULL, zf);
        }
        S[k] = step(state, xf, nr ? rf : NULL, uf);
        /* delayed: u computed at k is applied over period k + 1 (zero over the first) */
        for (i = 0; i < nu; ++i) {
            if (!delayed) ud[i] = (double)uf[i];
            U[k * nu + i] = ud[i];
        }
        cl_record_z(Z, k + 1, nz, state);
        rc = cl_advance(&p, X, k, nx, period, ud, F);
        if (delayed)
            for (i = 0; i < nu; ++i) ud[i] = (double)uf[i];
    }
done:
    plant_work_close(&p);
    free(xf); free(rf); free(uf); free(zf); free(ud);
    return rc;
}

long cl_run_board(cl_fw_step_t fw_step, cl_estimate_t estimate, void *board, long n_steps, long nx, long nq,
                  long nz, long nr, double period, const double *x0, const double *F, const double *cmin,
                  const double *qmin, const double *rpc, const double *kact, double load, double full_scale,
                  unsigned drivers_off, long split, const double *noise, cl_reference_t reference,
                  cl_certificate_t certificate, double *X, double *U, unsigned *S, double *Z, uint16_t *C,
                  double *XB, double *TAU, double *M, long rounding_ulps, unsigned long long rounding_seed)
{
    plant_work_t p;
    long k, i, rc = 0;
    int ok = plant_work_open(&p);
    p.rounding_ulps = rounding_ulps;
    p.rounding_seed = (uint64_t)rounding_seed;
    float *duty = calloc((size_t)nq + 1, sizeof *duty), *xb = calloc((size_t)nx + 1, sizeof *xb);
    float *zb = calloc((size_t)nz + 1, sizeof *zb), *rb = calloc((size_t)nr + 1, sizeof *rb);
    uint8_t *dir = calloc((size_t)nq + 1, sizeof *dir);
    double *pending = calloc((size_t)nq + 1, sizeof *pending), *applied = calloc(2 * (size_t)nq + 1, sizeof *applied);
    if (!ok || !duty || !xb || !zb || !rb || !dir || !pending || !applied) { rc = -(n_steps + 1); goto done; }
    memcpy(X, x0, (size_t)nx * sizeof *X);
    cl_record_z(Z, 0, nz, board);
    for (k = 0; k < n_steps && rc == 0; ++k) {
        const double *x = X + k * nx;
        uint16_t *counts = C + k * nq;
        unsigned status;
        for (i = 0; i < nq; ++i) {
            /* the reading's noise in counts (campaigns) before the converter rounds it */
            double c = rint(cmin[i] + (x[i] - qmin[i]) / rpc[i] + (noise ? noise[k * nq + i] : 0.0));
            c = c < 0.0 ? 0.0 : (c > full_scale ? full_scale : c);
            counts[i] = (uint16_t)c;
        }
        if (certificate) memcpy(zb, board, (size_t)nz * sizeof *zb); /* z before the step: the monitor's */
        status = fw_step(board, counts, duty, dir);
        S[k] = status;
        estimate(board, xb);
        for (i = 0; i < nx; ++i) XB[k * nx + i] = (double)xb[i];
        if (certificate) { /* the law's monitor on what the step saw: x of the estimator, r(k), z */
            reference((uint32_t)k, rb);
            M[k] = (double)certificate(xb, rb, zb);
        }
        for (i = 0; i < nq; ++i) {
            float d = duty[i] > 1.0f ? 1.0f : duty[i];
            double n = (double)floorf(d * (float)(load + 1.0) + 0.5f);
            double pin = (d > 0.0f) ? (n < load ? n : load) / (load + 1.0) : 0.0;
            double tau = (dir[i] != 0 ? -1.0 : 1.0) * kact[i] * pin;
            TAU[k * nq + i] = tau;
            if (split) {
                /* end_of_step: the pins keep the last written torque until the step ends, then carry
                 * this one (nothing, once the drivers are off) */
                applied[i] = pending[i];
                applied[nq + i] = (status & drivers_off) ? 0.0 : tau;
                U[k * nq + i] = applied[nq + i];
                pending[i] = applied[nq + i];
            } else {
                applied[i] = (status & drivers_off) ? 0.0 : pending[i];
                U[k * nq + i] = applied[i];
                pending[i] = tau;
            }
        }
        cl_record_z(Z, k + 1, nz, board);
        rc = cl_advance(&p, X, k, nx, period, applied, F);
    }
done:
    plant_work_close(&p);
    free(duty); free(xb); free(zb); free(rb); free(dir); free(pending); free(applied);
    return rc;
}
"""

_D = ctypes.POINTER(ctypes.c_double)


def applies(scenario, controller) -> bool:
    """Whether this pair can run in the compiled loop.

    A generated-C :class:`codegen.host.HostController`, or the measured loop's
    :class:`verify.loops.controllers.FirmwareController` without injected glitches, against a
    :class:`verify.loops.plant_sim.RobotSimulator`.
    """
    from .controllers import FirmwareController

    if not isinstance(scenario.simulator, RobotSimulator):
        return False
    if isinstance(controller, FirmwareController):
        return not controller.glitches
    return isinstance(controller, HostController)


def _library(sim: RobotSimulator):
    """Both loops, built once per integrator (and cached on disk by :func:`verify.loops.plant_sim.compile_c`)."""
    return bind(ctypes.CDLL(str(library_path(sim))))


def library_path(sim: RobotSimulator):
    """The shared library of both loops around ``sim``'s integrator (built once, cached on disk)."""
    fun = sim.period_function
    source = plant_c_source(fun, _LOOPS)
    digest = hashlib.sha256(source.encode()).hexdigest()[:8]
    return compile_c(fun, sim.cache_dir, extra_source=source, tag=f"loops{digest}")


def bind(lib):
    """Declare the loops' C signatures on a loaded library (also a copy loaded by a campaign worker)."""
    L, P = ctypes.c_long, ctypes.c_void_p
    lib.cl_run.restype = lib.cl_run_board.restype = L
    Q = ctypes.c_ulonglong
    lib.cl_run.argtypes = [P, P, L, L, L, L, L, ctypes.c_double,
                           _D, _D, _D, _D, L, P, _D, _D, ctypes.POINTER(ctypes.c_uint), _D, _D, L, Q]
    lib.cl_run_board.argtypes = [P, P, P, L, L, L, L, L, ctypes.c_double,
                                 _D, _D, _D, _D, _D, _D, ctypes.c_double, ctypes.c_double, ctypes.c_uint, L,
                                 _D, P, P,
                                 _D, _D, ctypes.POINTER(ctypes.c_uint), _D, ctypes.POINTER(ctypes.c_uint16), _D, _D,
                                 _D, L, Q]
    return lib


class _Pointers:
    """``ptr(a, shape)``: a double pointer to ``a`` checked against ``shape`` (None: NULL), the arrays kept
    alive for as long as this object (the call's)."""

    def __init__(self):
        self._keep = []

    def __call__(self, a, shape):
        if a is None:
            return None
        a = np.ascontiguousarray(a, dtype=float)
        if a.shape != shape:
            raise ValueError(f"expected an array of shape {shape}, got {a.shape}")
        self._keep.append(a)
        return a.ctypes.data_as(_D)


def board_loop(lib, board, *, x0, n_steps: int, period: float, factors=None, noise=None,
               monitor: bool = False, split: bool = False, rounding=None) -> dict:
    """The measured loop of ``board`` (a :class:`codegen.board.HostBoard`) in C, from arrays only.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loops' library (:func:`library_path`, :func:`bind`).
    board : codegen.board.HostBoard
        Reset here; its state is the loop's.
    x0 : (nx,) initial plant state.
    factors : (3 nq,) or None
        The scaled plant's link factors (the library's integrator must take them), None: nominal.
    noise : (n_steps, nq) or None
        Added to each reading in ADC counts before it is rounded (sensor noise), None: none.
    monitor : bool
        Also evaluate the law's certificate ``<p>_certificate`` on what the step saw at each sample.
    split : bool
        The board writes the duty as soon as its step ends (``output_timing = "end_of_step"``): the
        library's integrator takes ``[u_before, u_after]`` (a ``RobotSimulator(switch_at=...)``), the
        torque on the pins until the write and the new one after it. Otherwise the torque computed at
        k is applied over period k + 1.
    rounding : plants.perturbation.Perturbation or None
        The rounding member's moves of each period's end state (``rounding_ulps``; None: the
        process's, :func:`plants.perturbation.current`).

    Returns
    -------
    dict
        ``rc`` (0, or the loop's failure code: see :func:`raise_for`), ``x`` (N+1, nx), ``u`` (N, nq: the
        applied torque; with ``split``, the one after the write), ``status`` (N,), ``z`` (N+1, nz), ``counts``, ``x_board``, ``tau_cmd`` and,
        with ``monitor``, ``margin`` (N,).
    """
    from codegen.board import ADC_FULL_SCALE, STATUS_DRIVERS_OFF

    spec = board.spec
    n = int(n_steps)
    x0 = np.ascontiguousarray(x0, dtype=float)
    nx, nq, nz, nr = x0.size, spec.nq, board.nz, board.nr
    X, U, S, Z = np.zeros((n + 1, nx)), np.zeros((n, nq)), np.zeros(n, dtype=np.uint32), np.zeros((n + 1, nz))
    C, XB, TAU, M = (np.zeros((n, nq), dtype=np.uint16), np.zeros((n, board.nx)), np.zeros((n, nq)),
                     np.zeros(max(n, 1)))
    per_joint = [np.ascontiguousarray(v, dtype=float) for v in
                 (spec.counts_at_min, spec.q_at_min, spec.rad_per_count, spec.actuator_constant)]
    ptr = _Pointers()

    reference, certificate = board.monitor_entry() if monitor else (None, None)
    if monitor and certificate is None:
        raise ValueError(f"{board.prefix}: the law has no certificate to monitor")
    board.reset()
    fw_step, estimate, state = board.c_entry()
    rc = lib.cl_run_board(fw_step, estimate, state, n, nx, nq, nz, nr, period, x0.ctypes.data_as(_D),
                          ptr(factors, (3 * nq,)), *(a.ctypes.data_as(_D) for a in per_joint),
                          float(spec.pwm_load), float(ADC_FULL_SCALE), STATUS_DRIVERS_OFF, int(bool(split)),
                          ptr(noise, (n, nq)), reference, certificate,
                          X.ctypes.data_as(_D), U.ctypes.data_as(_D), S.ctypes.data_as(ctypes.POINTER(ctypes.c_uint)),
                          Z.ctypes.data_as(_D), C.ctypes.data_as(ctypes.POINTER(ctypes.c_uint16)),
                          XB.ctypes.data_as(_D), TAU.ctypes.data_as(_D), M.ctypes.data_as(_D),
                          *_rounding(rounding))
    out = {"rc": int(rc), "x": X, "u": U, "status": S.astype(int), "z": Z, "counts": C, "x_board": XB,
           "tau_cmd": TAU}
    if monitor:
        out["margin"] = M[:n]
    return out


def _rounding(rounding) -> tuple[int, int]:
    """The C loops' last two arguments: the rounding member's ulps and seed (None: the process's)."""
    return rounding_arguments(perturbation.current() if rounding is None else rounding)


def _run_board(scenario, controller, n: int) -> dict:
    sim = scenario.simulator
    R = scenario.references(np.arange(n) * sim.period)
    noise = None if controller.noise is None else controller.noise[:n]
    run = board_loop(_library(sim), controller.board, x0=scenario.x0, n_steps=n, period=sim.period,
                     factors=sim.link_factors if sim.scaled_links else None, noise=noise,
                     split=controller.switch_at is not None, rounding=sim.rounding)
    raise_for(run["rc"], sim.period, run["x"], divergence.state_names(sim, run["x"].shape[1]))
    # the controller's own record, as its Python step keeps it
    controller.k = n
    controller.log = {"counts": list(run["counts"]), "x_board": list(run["x_board"]),
                      "tau_cmd": list(run["tau_cmd"]), "status": [int(v) for v in run["status"]]}
    X = run["x"]
    return {"x": X, "y": X[:n].copy(), "r": R, "u": run["u"], "status": run["status"], "z": run["z"]}


def raise_for(rc: int, period: float, X=None, names=None) -> None:
    """The loops' failure code as the Python loop's exception (0: nothing).

    With the run's states ``X`` (rows 0..rc: row rc is the first non-finite one) and their
    ``names``, the :class:`verify.loops.divergence.LoopDiverged` names the state entry and the last
    finite state, as the Python loop's does.
    """
    if rc > 0:
        if X is None:
            raise FloatingPointError(f"plant state became non-finite at t = {(rc - 1) * period + period:.4f} s; "
                                     "the closed loop is unstable or the integrator step too large")
        raise divergence.non_finite((rc - 1) * period + period, X[rc - 1], X[rc], names)
    if rc < 0:
        raise RuntimeError(f"the compiled plant integrator failed at sample {-rc - 1}")


def state_loop(lib, controller, *, x0, R, n_steps: int, period: float, factors=None, noise=None,
               delayed: bool = False, monitor: bool = False, rounding=None) -> dict:
    """The generated step on the plant state (a :class:`codegen.host.HostController`) in C, from arrays only.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loops' library (:func:`library_path`, :func:`bind`).
    controller : codegen.host.HostController
        Reset here; its state is the loop's.
    x0 : (nx,) initial plant state; R : (n_steps, nr) the reference at each sample.
    factors : (3 nq,) or None
        The scaled plant's link factors (the library's integrator must take them), None: nominal.
    noise : (n_steps, nx) or None
        Added to the state the step reads (a campaign's reading noise), None: none.
    delayed : bool
        Apply u computed at sample k over period k + 1 (one sample of computation delay; zero
        torque over the first period), instead of over period k.
    monitor : bool
        Also evaluate ``<p>_certificate`` on what each step read.
    rounding : plants.perturbation.Perturbation or None
        As :func:`board_loop`'s.

    Returns
    -------
    dict
        ``rc`` (see :func:`raise_for`), ``x`` (N+1, nx), ``u`` (N, nu: as applied), ``status``,
        ``z`` (N+1, nz) and, with ``monitor``, ``margin`` (N,).
    """
    n = int(n_steps)
    x0 = np.ascontiguousarray(x0, dtype=float)
    nx, nu, nz, nr = x0.size, controller.nu, controller.nz, controller.nr
    R = np.ascontiguousarray(R, dtype=float)
    if R.shape != (n, nr):
        raise ValueError(f"the reference gives {R.shape}, the controller takes ({n}, {nr})")
    if nx != controller.nx:
        raise ValueError(f"the controller takes {controller.nx} states, the plant has {nx}")
    X, U, S, Z, M = (np.zeros((n + 1, nx)), np.zeros((n, nu)), np.zeros(n, dtype=np.uint32),
                     np.zeros((n + 1, nz)), np.zeros(max(n, 1)))
    ptr = _Pointers()

    certificate = controller.certificate_entry() if monitor else None
    if monitor and certificate is None:
        raise ValueError(f"{controller.prefix}: the law has no certificate to monitor")
    controller.reset()
    step_fn, state = controller.c_entry()
    rc = lib.cl_run(step_fn, state, n, nx, nu, nr, nz, period, x0.ctypes.data_as(_D),
                    ptr(factors, (3 * (nx // 2),)), R.ctypes.data_as(_D),
                    ptr(noise, (n, nx)), int(bool(delayed)), certificate, X.ctypes.data_as(_D),
                    U.ctypes.data_as(_D), S.ctypes.data_as(ctypes.POINTER(ctypes.c_uint)), Z.ctypes.data_as(_D),
                    M.ctypes.data_as(_D), *_rounding(rounding))
    out = {"rc": int(rc), "x": X, "u": U, "status": S.astype(int), "z": Z}
    if monitor:
        out["margin"] = M[:n]
    return out


def run(scenario, controller, n_steps: int) -> dict:
    """Run the closed loop in C; the arrays of a :class:`verify.loops.closed_loop.Trajectory`'s run part.

    Returns
    -------
    dict
        ``x`` (N+1, nx), ``y`` (N, nx), ``r`` (N, nr), ``u`` (N, nu),
        ``status`` (N,), ``z`` (N+1, nz): as the Python loop records them.

    Raises
    ------
    FloatingPointError
        The plant state became non-finite (as the Python loop does).
    """
    sim = scenario.simulator
    n = int(n_steps)
    if not isinstance(controller, HostController):
        return _run_board(scenario, controller, n)
    R = scenario.references(np.arange(n) * sim.period)
    if R.shape != (n, controller.nr):
        raise ValueError(f"the reference gives {R.shape[1]} values a sample, the controller takes {controller.nr}")
    run = state_loop(_library(sim), controller, x0=scenario.x0, R=R, n_steps=n, period=sim.period,
                     factors=sim.link_factors if sim.scaled_links else None, rounding=sim.rounding)
    raise_for(run["rc"], sim.period, run["x"], divergence.state_names(sim, run["x"].shape[1]))
    X = run["x"]
    return {"x": X, "y": X[:n].copy(), "r": R, "u": run["u"], "status": run["status"], "z": run["z"]}
