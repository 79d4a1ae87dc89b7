"""Plant simulators the closed loop runs against.

The continuous-time robot is integrated with fixed-step RK4 substeps while
the controller's output is held over one period (zero-order hold), as the
seed papers do. One call of :meth:`RobotSimulator.step` advances one
controller period. The integrator over a period is a CasADi function
(``mapaccum`` over the substeps) that can be compiled to C on the host, so
that seed 003's 10 us steps over 50 s stay affordable.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from plants import perturbation


#: environment variable naming the folder of compiled integrators (``synth-build --cache-dir`` sets it)
CACHE_ENV = "SYNTH_CACHE_DIR"


def default_cache_dir() -> Path:
    """Where compiled integrators are kept unless a simulator is given its own folder.

    ``$SYNTH_CACHE_DIR`` if set, else the user cache folder
    (``$XDG_CACHE_HOME/synth-toolchain``, ``~/.cache/synth-toolchain``): never
    the current folder, so a build writes only under its ``--out`` and there
    (issue 23). The libraries are named by a digest of what they compute, so
    builds of any checkout can share the folder.
    """
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = str(Path.home() / ".cache")
        except RuntimeError:  # no home folder to be found (a bare container user): the system's temporary folder
            base = tempfile.gettempdir()
    return Path(base) / "synth-toolchain"


def rk4_step(f, x, u, t, h):
    """One classical RK4 step of ``x' = f(x, u, t)`` with u held (CasADi or numpy values alike)."""
    k1 = f(x, u, t)
    k2 = f(x + 0.5 * h * k1, u, t + 0.5 * h)
    k3 = f(x + 0.5 * h * k2, u, t + 0.5 * h)
    k4 = f(x + h * k3, u, t + h)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def compile_c(fun: ca.Function, cache_dir: Path, *, extra_source: str = "", tag: str = "") -> Path:
    """Generate C for ``fun`` (plus ``extra_source`` appended), build a shared library with gcc -O2.

    The library is cached by a digest of the function's serialization and
    the extra source, so repeated runs with the same plant do not
    recompile. Returns the library's path.
    """
    digest = hashlib.sha256((fun.serialize() + extra_source).encode()).hexdigest()[:16]
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    lib = cache_dir / f"{fun.name()}{'_' + tag if tag else ''}_{digest}.so"
    if not lib.exists():
        with tempfile.TemporaryDirectory(dir=cache_dir) as tmp:
            src = Path(tmp) / f"{fun.name()}.c"
            cg = ca.CodeGenerator(src.name, {"with_header": False})
            cg.add(fun)
            cg.generate(str(Path(tmp)) + os.sep)
            if extra_source:
                with open(src, "a", encoding="utf-8") as fh:
                    fh.write(extra_source)
            tmp_lib = Path(tmp) / lib.name
            proc = subprocess.run(["gcc", "-O2", "-fPIC", "-shared", "-o", str(tmp_lib), str(src), "-lm"],
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"could not compile {src} with gcc (exit {proc.returncode}): "
                                   f"{proc.stderr.strip()[-2000:]}")
            os.replace(tmp_lib, lib)
    return lib


#: C helpers around the CasADi-generated integrator ``{fn}``, in every library built from it: its work
#: arrays, and one period from x with u held (f: the scaled plant's link factors, or NULL), returning 0,
#: -1 when the integrator failed, 1 when x_next is not finite. With ``rounding_ulps`` > 0 (the
#: perturbation member that plays another CPU's rounding, :mod:`plants.perturbation`) x_next is moved
#: after the period by ``Perturbation.round_state``'s seeded ulps, computed here the same way (the
#: splitmix64 hash of the seed, the bits of t and the entry; one ``nextafter`` per ulp).
PLANT_C = r"""
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
    long rounding_ulps;
    uint64_t rounding_seed;
} plant_work_t;

static int plant_work_open(plant_work_t *p)
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    {fn}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    p->arg = calloc((size_t)sz_arg + 4, sizeof *p->arg);
    p->res = calloc((size_t)sz_res + 1, sizeof *p->res);
    p->iw = calloc((size_t)sz_iw + 1, sizeof *p->iw);
    p->w = calloc((size_t)sz_w + 1, sizeof *p->w);
    p->rounding_ulps = 0;
    p->rounding_seed = 0;
    return p->arg && p->res && p->iw && p->w;
}

static void plant_work_close(plant_work_t *p)
{
    free(p->arg); free(p->res); free(p->iw); free(p->w);
}

/* splitmix64's finalizer: plants.perturbation._splitmix64 */
static uint64_t plant_mix(uint64_t z)
{
    z += 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* Perturbation.round_state: each finite, non-zero entry moved by its seeded count of ulps */
static void plant_round_state(const plant_work_t *p, double t, double *x, long nx)
{
    uint64_t bits, key, span;
    long i, j, k;
    if (p->rounding_ulps <= 0) return;
    memcpy(&bits, &t, sizeof bits);
    key = plant_mix(plant_mix(p->rounding_seed) ^ plant_mix(bits));
    span = 2u * (uint64_t)p->rounding_ulps + 1u;
    for (i = 0; i < nx; ++i) {
        k = (long)(plant_mix(key + (uint64_t)i) % span) - p->rounding_ulps;
        if (x[i] == 0.0 || !isfinite(x[i])) continue;
        for (j = 0; j < labs(k); ++j) x[i] = nextafter(x[i], k > 0 ? INFINITY : -INFINITY);
    }
}

static int plant_work_period(plant_work_t *p, const double *x, const double *u, double t, const double *f,
                             double *x_next, long nx)
{
    long i;
    p->arg[0] = x; p->arg[1] = u; p->arg[2] = &t; p->arg[3] = f; p->res[0] = x_next;
    if ({fn}(p->arg, p->res, p->iw, p->w, 0)) return -1;
    plant_round_state(p, t, x_next, nx);
    for (i = 0; i < nx; ++i)
        if (!isfinite(x_next[i])) return 1;
    return 0;
}
"""


def plant_c_source(fun: ca.Function, extra: str) -> str:
    """:data:`PLANT_C` and ``extra`` (C that uses it) for the integrator ``fun``, ``{fn}`` filled in."""
    return (PLANT_C + extra).replace("{fn}", fun.name())


#: a plain C entry point to the integrator: called through ctypes it costs a few microseconds, where a
#: CasADi external call with its DM conversions costs tens; 0, or -1 when the integrator failed
_PERIOD_ENTRY = r"""
int plant_period(const double *x, const double *u, double t, const double *f, double *x_next, long nx,
                 long rounding_ulps, unsigned long long rounding_seed)
{
    static plant_work_t work;
    static int opened = 0;
    if (!opened) {
        if (!plant_work_open(&work)) return -1;
        opened = 1;
    }
    work.rounding_ulps = rounding_ulps;
    work.rounding_seed = (uint64_t)rounding_seed;
    return plant_work_period(&work, x, u, t, f, x_next, nx) < 0 ? -1 : 0;
}
"""


def _compiled_period(fun: ca.Function, cache_dir: Path, nx: int, rounding):
    """``(x, u, t) -> x_next`` through the gcc build of ``fun`` (a plain C entry point, ctypes).

    ``rounding`` (a :class:`plants.perturbation.Perturbation`) moves x_next by its
    ``rounding_ulps`` in C, as :meth:`~plants.perturbation.Perturbation.round_state` does.
    """
    import ctypes

    lib = ctypes.CDLL(str(compile_c(fun, cache_dir, extra_source=plant_c_source(fun, _PERIOD_ENTRY), tag="step")))
    vp = ctypes.c_void_p  # plain addresses: a data_as cast per argument costs more than the call
    call = lib.plant_period
    call.restype = ctypes.c_int
    call.argtypes = [vp, vp, ctypes.c_double, vp, vp, ctypes.c_long, ctypes.c_long, ctypes.c_ulonglong]
    ulps, seed = rounding_arguments(rounding)

    def step(x, u, t, f=None):
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        f = None if f is None else np.ascontiguousarray(f, dtype=float)
        out = np.empty(nx)
        if call(x.ctypes.data, u.ctypes.data, float(t), None if f is None else f.ctypes.data, out.ctypes.data, nx,
                ulps, seed):
            raise RuntimeError(f"the compiled plant integrator {fun.name()} failed at t = {t}")
        return out

    return step


def rounding_arguments(rounding) -> tuple[int, int]:
    """``(rounding_ulps, seed as an unsigned 64-bit integer)`` of a perturbation, for the C loops."""
    return int(rounding.rounding_ulps), int(rounding.seed) & ((1 << 64) - 1)


class RobotSimulator:
    """Continuous-time rigid-body plant, RK4 substeps, ZOH input.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    period : float
        Controller period (s); one :meth:`step` advances this much.
    substeps : int
        RK4 steps per period (the integration step is period / substeps).
    disturbance : callable or None
        ``disturbance(t) -> (nq,)`` joint torque added to the input, built
        from CasADi operations (it is evaluated inside the integrator at
        the RK4 stage times, not held).
    compiled : bool
        Compile the integrator to C with gcc (recommended for many substeps).
    cache_dir : path or None
        Where compiled integrators are kept (default ``build/.cache``).
    switch_at : float or None
        Output latency (s, 0 < switch_at <= period): the input is then
        ``[u_before, u_after]`` (2 nq), u_before held from the sample to
        ``t_k + switch_at`` (the torque of the previous step, still on the
        pins) and u_after to the next sample (the board writes the duty as
        soon as its step ends, :mod:`verify.board.table`). The period is split
        exactly there: ``ceil(substeps * switch_at / period)`` RK4 steps
        before the switch and ``substeps`` after, none longer than
        ``period / substeps``.
    rounding : plants.perturbation.Perturbation or None
        The machine this run stands for: with ``rounding_ulps`` > 0 every
        period's end state is moved by its seeded ulps
        (:meth:`plants.perturbation.Perturbation.round_state`), here and in
        the compiled loops; None: the process's (:func:`plants.perturbation.current`,
        the identity unless a perturbation build set it).
    """

    def __init__(self, plant, *, period: float, substeps: int = 10, disturbance=None,
                 compiled: bool = False, cache_dir: str | Path | None = None, scaled_links: bool = False,
                 switch_at: float | None = None, rounding=None):
        if substeps < 1 or int(substeps) != substeps:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        if not (period > 0):
            raise ValueError(f"period must be positive, got {period!r}")
        if switch_at is not None and not (0.0 < switch_at <= period):
            raise ValueError(f"switch_at must be in the period (0, {period}], got {switch_at!r}")
        self.switch_at = None if switch_at is None else float(switch_at)
        #: the rounding of the run this simulator stands for (class docstring)
        self.rounding = perturbation.current() if rounding is None else rounding
        self.plant = plant
        self.period = float(period)
        self.substeps = int(substeps)
        self.dt = self.period / self.substeps
        self._disturbance = disturbance
        self._compiled = bool(compiled)
        n = plant.nq
        x = ca.SX.sym("x", 2 * n)
        u = ca.SX.sym("u", n)
        t = ca.SX.sym("t")
        f = ca.SX.sym("f", 3 * n)
        #: with ``scaled_links`` the integrator takes each link's [mass, COM, inertia] factors as an
        #: input (``RigidBodyPlant.forward_dynamics_scaled``): one compiled integrator for every drawn plant
        self.scaled_links = bool(scaled_links)
        self._link_factors = np.ones(3 * n)

        def rhs(xx, uu, tt):
            d = disturbance(tt) if disturbance is not None else 0
            if self.scaled_links:
                return ca.vertcat(xx[n:], plant.forward_dynamics_scaled(xx[:n], xx[n:], uu + d, f))
            return ca.vertcat(xx[n:], plant.forward_dynamics(xx[:n], xx[n:], uu + d))

        xt = ca.vertcat(x, t)

        def accumulate(h, count, name):
            x_next = rk4_step(rhs, x, u, t, h)
            sub = ca.Function(f"rk4_substep_{name}", [xt, u, f] if self.scaled_links else [xt, u],
                              [ca.vertcat(x_next, t + h)])
            return sub.mapaccum(f"rk4_{name}_acc", count)

        X0 = ca.MX.sym("x", 2 * n)
        T0 = ca.MX.sym("t")
        F = ca.MX.sym("f", 3 * n)

        def run(acc, start, uu, count):
            args = [start, ca.repmat(uu, 1, count)] + ([ca.repmat(F, 1, count)] if self.scaled_links else [])
            return acc(*args)[:, -1]

        if self.switch_at is None:
            U = ca.MX.sym("u", n)
            end = run(accumulate(self.dt, self.substeps, "period"), ca.vertcat(X0, T0), U, self.substeps)
        else:  # [u_before, u_after], the period split at switch_at (class docstring)
            U = ca.MX.sym("u", 2 * n)
            before = max(1, int(np.ceil(self.substeps * self.switch_at / self.period - 1e-9)))
            mid = run(accumulate(self.switch_at / before, before, "before"), ca.vertcat(X0, T0), U[:n], before)
            # at switch_at = period (a latency bounded by the period) u_after never acts
            end = mid if self.switch_at >= self.period else run(
                accumulate((self.period - self.switch_at) / self.substeps, self.substeps, "after"), mid, U[n:],
                self.substeps)
        tag = "" if self.switch_at is None else "_split"
        if self.scaled_links:
            period_fun = ca.Function(f"{plant.name}_rk4_period_scaled{tag}", [X0, U, T0, F], [end[:2 * n]],
                                     ["x", "u", "t", "f"], ["x_next"])
        else:
            period_fun = ca.Function(f"{plant.name}_rk4_period{tag}", [X0, U, T0], [end[:2 * n]],
                                     ["x", "u", "t"], ["x_next"])
        #: the integrator over one period as a CasADi function (uncompiled), for the compiled loop
        self.period_function = period_fun
        #: where compiled integrators are kept
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self._period_fun = period_fun
        self._compiled_step = (_compiled_period(period_fun, self.cache_dir, 2 * n, self.rounding)
                               if compiled else None)
        tt = ca.SX.sym("t")
        self._disturbance_fun = (None if disturbance is None else
                                 ca.Function("disturbance", [tt], [ca.vec(disturbance(tt))]))

    def with_scaled_links(self, *, disturbance: bool = True, compiled: bool | None = None) -> "RobotSimulator":
        """This simulator (period, substeps, cache) with the link factors as an input: the campaigns' plant.

        ``disturbance=False`` leaves this simulator's disturbance out; ``compiled`` (default: as this
        one) builds its Python-loop step with gcc.
        """
        return RobotSimulator(self.plant, period=self.period, substeps=self.substeps,
                              disturbance=self._disturbance if disturbance else None,
                              compiled=self._compiled if compiled is None else compiled,
                              cache_dir=self.cache_dir, scaled_links=True, switch_at=self.switch_at,
                              rounding=self.rounding)

    def with_switch_at(self, switch_at: float | None) -> "RobotSimulator":
        """This simulator with the input switched ``switch_at`` after each sample (None: held the whole period)."""
        if switch_at == self.switch_at:
            return self
        other = RobotSimulator(self.plant, period=self.period, substeps=self.substeps, disturbance=self._disturbance,
                               compiled=self._compiled, cache_dir=self.cache_dir, scaled_links=self.scaled_links,
                               switch_at=switch_at, rounding=self.rounding)
        other._link_factors = self._link_factors.copy()  # the same drawn plant
        return other

    @property
    def link_factors(self) -> np.ndarray:
        """Each link's [mass, COM, inertia] factors (3 nq,), ones = the nominal plant (``scaled_links`` only)."""
        return self._link_factors.copy()

    @link_factors.setter
    def link_factors(self, f) -> None:
        f = np.asarray(f, dtype=float).reshape(-1)
        if not self.scaled_links:
            raise ValueError("this simulator integrates the nominal plant; build it with scaled_links=True "
                             "to draw link factors")
        if f.shape != self._link_factors.shape or not np.all(np.isfinite(f)) or not np.all(f > 0):
            raise ValueError(f"link factors must be {self._link_factors.size} positive finite numbers "
                             f"([mass, COM, inertia] per link), got {f.tolist()}")
        self._link_factors = f

    def step(self, x, u, t):
        """State after one controller period from ``x`` with ``u`` held."""
        if self._compiled_step is not None:  # moved by the rounding member in C
            return self._compiled_step(x, u, t, self._link_factors if self.scaled_links else None)
        if self.scaled_links:
            x_next = np.array(self._period_fun(x, u, t, self._link_factors), dtype=float).reshape(-1)
        else:
            x_next = np.array(self._period_fun(x, u, t), dtype=float).reshape(-1)
        return self.rounding.round_state(x_next, t)

    def measure(self, x):
        """What the controller sees: the full state [q, v]."""
        return np.asarray(x, dtype=float)

    def disturbance(self, t):
        """The disturbance torque at time t, numpy (zeros when there is none)."""
        return self.disturbance_samples(np.array([float(t)]))[0]

    def disturbance_samples(self, t) -> np.ndarray:
        """The disturbance torque at each time of ``t`` (one CasADi call), shape (len(t), nq)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if self._disturbance_fun is None or t.size == 0:
            return np.zeros((t.size, self.plant.nq))
        return np.array(self._disturbance_fun.map(t.size)(t.reshape(1, -1)), dtype=float).T.reshape(t.size, -1)


class LinearSimulator:
    """Discrete-time linear plant ``x+ = A x + B u`` sampled at its own dt.

    Parameters
    ----------
    plant : plants.LinearPlant
    measure : str
        ``"state"`` (the controller sees x) or ``"output"`` (it sees y = C x).
    rounding : plants.perturbation.Perturbation or None
        As :class:`RobotSimulator`'s: each step's state moved by its seeded ulps (None: the process's).
    """

    def __init__(self, plant, *, measure: str = "state", rounding=None):
        if measure not in ("state", "output"):
            raise ValueError(f"measure must be 'state' or 'output', got {measure!r}")
        self.plant = plant
        self.period = plant.dt
        self._measure = measure
        self.rounding = perturbation.current() if rounding is None else rounding

    def step(self, x, u, t):
        x_next = self.plant.A @ np.asarray(x, float) + self.plant.B @ np.atleast_1d(np.asarray(u, float))
        return self.rounding.round_state(x_next, t)

    def measure(self, x):
        x = np.asarray(x, float)
        return x if self._measure == "state" else self.plant.C @ x

    def disturbance(self, t):
        return np.zeros(0)

    def disturbance_samples(self, t) -> np.ndarray:
        return np.zeros((np.asarray(t).size, 0))
