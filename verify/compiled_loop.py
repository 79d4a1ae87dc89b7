"""The generated-C closed loop run entirely in C: plant integrator and controller step in one loop.

The Python loop of :func:`verify.closed_loop.simulate` costs tens of
microseconds a sample in call overhead (a CasADi call for the plant period,
a ctypes call and float32 conversions for the step) against ~0.2 us of C
step. Here one C function runs the whole run: each sample it rounds the
state and reference to float32, calls the generated ``<prefix>_step``
through its address in the host library (the very code
:class:`codegen.host.HostController` calls), widens u back to double and
advances the plant by one period with the CasADi-generated RK4 integrator
of :class:`verify.plant_sim.RobotSimulator`, compiled by gcc. The
arithmetic is the Python loop's, operation for operation, so the two loops
give the same trajectory (``tests/test_compiled_loop.py`` holds them to
:data:`verify.tolerances.COMPILED_LOOP_REL`).

It applies to a :class:`codegen.host.HostController` against a
``RobotSimulator`` (the controller sees the full state); every other pair
runs in the Python loop.
"""

from __future__ import annotations

import ctypes
import hashlib

import numpy as np

from codegen.host import HostController
from .plant_sim import RobotSimulator, compile_c

#: the C driver appended to the CasADi-generated integrator ``{fn}``;
#: ``cl_run`` returns 0, k + 1 when x(k + 1) is not finite, or -(k + 1)
#: when the integrator failed at sample k
_DRIVER = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef unsigned (*cl_step_t)(void *state, const float *x, const float *r, float *u);

long cl_run(cl_step_t step, void *state, long n_steps, long nx, long nu, long nr, long nz,
            double period, const double *x0, const double *R, double *X, double *U,
            unsigned *S, double *Z)
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    long k, i, rc = 0;
    {fn}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const casadi_real **arg = calloc((size_t)sz_arg + 3, sizeof *arg);
    casadi_real **res = calloc((size_t)sz_res + 1, sizeof *res);
    casadi_int *iw = calloc((size_t)sz_iw + 1, sizeof *iw);
    casadi_real *w = calloc((size_t)sz_w + 1, sizeof *w);
    float *xf = calloc((size_t)nx + 1, sizeof *xf), *rf = calloc((size_t)nr + 1, sizeof *rf);
    float *uf = calloc((size_t)nu + 1, sizeof *uf);
    double *ud = calloc((size_t)nu + 1, sizeof *ud);
    double t;
    if (!arg || !res || !iw || !w || !xf || !rf || !uf || !ud) { rc = -(n_steps + 1); goto done; }
    memcpy(X, x0, (size_t)nx * sizeof *X);
    for (i = 0; i < nz; ++i) Z[i] = (double)((const float *)state)[i];
    for (k = 0; k < n_steps; ++k) {
        const double *x = X + k * nx;
        double *x_next = X + (k + 1) * nx;
        for (i = 0; i < nx; ++i) xf[i] = (float)x[i];
        for (i = 0; i < nr; ++i) rf[i] = (float)R[k * nr + i];
        S[k] = step(state, xf, nr ? rf : NULL, uf);
        for (i = 0; i < nu; ++i) U[k * nu + i] = ud[i] = (double)uf[i];
        for (i = 0; i < nz; ++i) Z[(k + 1) * nz + i] = (double)((const float *)state)[i];
        t = (double)k * period;
        arg[0] = x; arg[1] = ud; arg[2] = &t; res[0] = x_next;
        if ({fn}(arg, res, iw, w, 0)) { rc = -(k + 1); break; }
        for (i = 0; i < nx; ++i)
            if (!isfinite(x_next[i])) { rc = k + 1; break; }
        if (rc) break;
    }
done:
    free(arg); free(res); free(iw); free(w); free(xf); free(rf); free(uf); free(ud);
    return rc;
}
"""

_D = ctypes.POINTER(ctypes.c_double)


def applies(scenario, controller) -> bool:
    """Whether this pair can run in the compiled loop."""
    return isinstance(controller, HostController) and isinstance(scenario.simulator, RobotSimulator)


def _library(sim: RobotSimulator):
    fun = sim.period_function
    driver = _DRIVER.replace("{fn}", fun.name())
    digest = hashlib.sha256(driver.encode()).hexdigest()[:8]
    lib = ctypes.CDLL(str(compile_c(fun, sim.cache_dir, extra_source=driver, tag=f"loop{digest}")))
    run = lib.cl_run
    run.restype = ctypes.c_long
    run.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_long, ctypes.c_long,
                    ctypes.c_long, ctypes.c_double, _D, _D, _D, _D, ctypes.POINTER(ctypes.c_uint), _D]
    return run


def run(scenario, controller: HostController, n_steps: int) -> dict:
    """Run the closed loop in C; the arrays of a :class:`verify.closed_loop.Trajectory`'s run part.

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
    t = np.arange(n) * sim.period
    R = scenario.references(t)
    if R.shape != (n, controller.nr):
        raise ValueError(f"the reference gives {R.shape[1]} values a sample, the controller takes {controller.nr}")
    x0 = np.ascontiguousarray(scenario.x0, dtype=float)
    nx, nu, nz = x0.size, controller.nu, controller.nz
    if nx != controller.nx:
        raise ValueError(f"the controller takes {controller.nx} states, the plant has {nx}")
    X = np.zeros((n + 1, nx))
    U = np.zeros((n, nu))
    S = np.zeros(n, dtype=np.uint32)
    Z = np.zeros((n + 1, nz))
    R = np.ascontiguousarray(R)
    controller.reset()
    step_fn, state = controller.c_entry()
    rc = _library(sim)(step_fn, state, n, nx, nu, controller.nr, nz, sim.period,
                       x0.ctypes.data_as(_D), R.ctypes.data_as(_D), X.ctypes.data_as(_D), U.ctypes.data_as(_D),
                       S.ctypes.data_as(ctypes.POINTER(ctypes.c_uint)), Z.ctypes.data_as(_D))
    if rc > 0:
        raise FloatingPointError(f"plant state became non-finite at t = {(rc - 1) * sim.period + sim.period:.4f} s; "
                                 "the closed loop is unstable or the integrator step too large")
    if rc < 0:
        raise RuntimeError(f"the compiled plant integrator failed at sample {-rc - 1}")
    return {"x": X, "y": X[:n].copy(), "r": R, "u": U, "status": S.astype(int), "z": Z}
