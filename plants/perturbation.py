"""The machine a build stands for: what the perturbation test changes to play another one.

Two machines that run the same commit from the same lock file still differ
in the last bits: NumPy and OpenBLAS pick their kernels by CPU, so the data
an interior-point solver sees, and the point where it stops inside its
tolerance, differ (TOOLCHAIN-FACTS.md). ``verify.campaigns.perturb`` builds every
design under perturbations that stand for such a machine, each one given
to the build processes by the environment variable :data:`ENV` (a JSON
object), so that the pipeline's worker processes see it too:

``solver_tol_scale``
    Clarabel's tolerances times this factor (100 and 1/100 in the test).
``input_ulps``
    Every floating-point input of a design moved by up to this many ulps:
    the numbers of its design file and the inertial parameters and joint
    placements of its robot model.
``rounding_ulps``
    The rounding of the run itself: each state of every simulated step moved
    by a seeded number of ulps in [-rounding_ulps, rounding_ulps] per entry
    (:meth:`Perturbation.round_state`), as another CPU's libm, another
    BLAS or LAPACK kernel or another order of a sum would round that step's
    arithmetic differently: the plant state after every period (every
    :class:`verify.loops.plant_sim.RobotSimulator` and ``LinearSimulator``
    step, in the Python loops and in the compiled C loops alike), and the
    output and internal state of a law's double-precision step (its numpy
    twin and its CasADi function, :mod:`verify.loops.controllers`; the
    generated float32 C computes the same on every CPU and is not moved);
    and the data of every Riccati solve (:func:`synth.solvers.dare.solve`)
    moved normwise by as many unit roundoffs of its norm
    (:meth:`Perturbation.move_normwise`), the backward error of another
    LAPACK kernel: seed 003's walking reference reaches the joints through
    its preview DARE, whose answer another kernel moves by ~1e-14 relative
    and the joint angles then by ~1e-13 rad (issue 29).
    The moves depend only on the seed, the step's time, which state it is
    and the entry, so the Python and the C loop of the same run move it
    alike (``tests/test_perturbation.py``).
``seed``
    Seed of the ulp perturbations (signs and sizes), per design and number.

BLAS threads are set with the usual ``OPENBLAS_NUM_THREADS`` /
``OMP_NUM_THREADS`` variables, which must be set before NumPy loads.
Without :data:`ENV` nothing is perturbed (:func:`current` is the identity).
"""

from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass, fields

import numpy as np

#: the environment variable that carries the perturbation to every build process
ENV = "SYNTH_PERTURBATION"


@dataclass(frozen=True)
class Perturbation:
    """One stand-in for another machine (module docstring).

    Attributes
    ----------
    solver_tol_scale : float
        Factor on Clarabel's tolerances (> 0; 1 = its defaults).
    input_ulps : int
        Largest move of every floating-point input, in ulps (>= 0).
    rounding_ulps : int
        Largest move of each entry of the plant state after every simulated period, in ulps (>= 0).
    seed : int
        Seed of the moves.
    """

    solver_tol_scale: float = 1.0
    input_ulps: int = 0
    seed: int = 0
    rounding_ulps: int = 0

    def __post_init__(self):
        if not (isinstance(self.solver_tol_scale, (int, float)) and self.solver_tol_scale > 0):
            raise ValueError(f"{ENV}: solver_tol_scale must be a number > 0, got {self.solver_tol_scale!r}")
        if not (isinstance(self.input_ulps, int) and self.input_ulps >= 0):
            raise ValueError(f"{ENV}: input_ulps must be an integer >= 0, got {self.input_ulps!r}")
        if not (isinstance(self.rounding_ulps, int) and 0 <= self.rounding_ulps <= MAX_ROUNDING_ULPS):
            raise ValueError(f"{ENV}: rounding_ulps must be an integer in [0, {MAX_ROUNDING_ULPS}], "
                             f"got {self.rounding_ulps!r}")
        if not isinstance(self.seed, int):
            raise ValueError(f"{ENV}: seed must be an integer, got {self.seed!r}")

    @property
    def is_identity(self) -> bool:
        return self.solver_tol_scale == 1.0 and self.input_ulps == 0 and self.rounding_ulps == 0

    def as_env(self) -> str:
        return json.dumps({f.name: getattr(self, f.name) for f in fields(self)}, sort_keys=True)

    def move(self, value: float, *where) -> float:
        """``value`` moved by a seeded number of ulps in [-input_ulps, input_ulps] (``where`` names it)."""
        if self.input_ulps == 0 or value == 0.0 or not np.isfinite(value):
            return value
        key = zlib.crc32("/".join(map(str, where)).encode())
        k = int(np.random.default_rng([self.seed, key]).integers(-self.input_ulps, self.input_ulps + 1))
        v = np.float64(value)
        for _ in range(abs(k)):
            v = np.nextafter(v, np.inf if k > 0 else -np.inf)
        return float(v)

    def state_moves(self, t: float, n: int, stream: int = 0) -> np.ndarray:
        """The signed ulp counts (n,) that :meth:`round_state` moves a state of the step at ``t`` by.

        Counter-based (no generator state): entry i's count is the
        splitmix64 hash of (seed, the bits of t, stream, i) taken modulo
        2 rounding_ulps + 1, minus rounding_ulps. Stream 0 is the plant
        state after the period from t, which ``PLANT_C`` in
        :mod:`verify.loops.plant_sim` moves the same way in C; other streams
        are other states of the same step (a law's output and internal state,
        :mod:`verify.loops.controllers`).
        """
        if self.rounding_ulps == 0:
            return np.zeros(n, dtype=np.int64)
        key = _splitmix64(_splitmix64(self.seed & _MASK64) ^ _splitmix64(_double_bits(t)))
        if stream:
            key = _splitmix64(key ^ _splitmix64(int(stream) & _MASK64))
        h = _splitmix64_array(np.uint64(key) + np.arange(n, dtype=np.uint64))
        return (h % np.uint64(2 * self.rounding_ulps + 1)).astype(np.int64) - self.rounding_ulps

    def round_state(self, x, t: float, stream: int = 0) -> np.ndarray:
        """``x`` (a state of the step at ``t``) with each entry moved by :meth:`state_moves` ulps.

        Zeros and non-finite entries stay as they are (as :meth:`move` does);
        the identity (a copy) when ``rounding_ulps`` is 0.
        """
        x = np.array(x, dtype=float).reshape(-1)
        if self.rounding_ulps == 0:
            return x
        k = self.state_moves(t, x.size, stream)
        movable = (x != 0.0) & np.isfinite(x)
        toward = np.where(k > 0, np.inf, -np.inf)
        for j in range(self.rounding_ulps):  # one ulp at a time, as the C loop does
            go = movable & (np.abs(k) > j)
            x[go] = np.nextafter(x[go], toward[go])
        return x

    def move_normwise(self, M, *where, symmetric: bool = False) -> np.ndarray:
        """The matrix ``M`` plus a seeded E with entries in +-rounding_ulps x 2^-53 x ||M||_F.

        The backward error of a dense solve on another machine: a
        backward-stable LAPACK routine returns the exact answer of a problem
        a few unit roundoffs of the data's norm away, and another kernel
        lands elsewhere in that ball; zeros of M move too. ``symmetric``
        symmetrizes E (for a weight). The identity when ``rounding_ulps`` is 0;
        ``where`` names the matrix for the seed.
        """
        M = np.array(M, dtype=float)
        if self.rounding_ulps == 0 or M.size == 0:
            return M
        key = zlib.crc32("/".join(map(str, where)).encode())
        E = np.random.default_rng([self.seed, key, 29]).uniform(-1.0, 1.0, M.shape)
        if symmetric and M.ndim == 2 and M.shape[0] == M.shape[1]:
            E = 0.5 * (E + E.T)
        return M + self.rounding_ulps * 2.0 ** -53 * float(np.linalg.norm(M)) * E

    def move_tree(self, obj, *where):
        """Every float of a nested dict/list (a design file's content) moved by :meth:`move`."""
        if isinstance(obj, dict):
            return {k: self.move_tree(v, *where, k) for k, v in obj.items()}
        if isinstance(obj, list):
            return [self.move_tree(v, *where, i) for i, v in enumerate(obj)]
        if isinstance(obj, float):
            return self.move(obj, *where)
        return obj


#: the largest rounding_ulps a member may ask for (the C loop moves one ulp at a time; a few stand for a CPU)
MAX_ROUNDING_ULPS = 64

_MASK64 = (1 << 64) - 1


def _splitmix64(z: int) -> int:
    """splitmix64's finalizer (Steele, Lea & Flood 2014) of a 64-bit integer: the C loop's ``plant_mix``."""
    z = (z + 0x9E3779B97F4A7C15) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def _splitmix64_array(z: np.ndarray) -> np.ndarray:
    """:func:`_splitmix64` of every element of a uint64 array (numpy's uint64 arithmetic wraps modulo 2^64)."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _double_bits(t: float) -> int:
    """The IEEE-754 bits of the double ``t`` as an unsigned integer (the C loop's memcpy)."""
    return int(np.array(float(t), dtype=np.float64).view(np.uint64))


def current() -> Perturbation:
    """The perturbation this process runs under (from :data:`ENV`; none when it is unset)."""
    text = os.environ.get(ENV, "")
    if not text:
        return Perturbation()
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{ENV} is not a JSON object ({exc}): e.g. '{Perturbation(100.0).as_env()}'") from None
    allowed = {f.name for f in fields(Perturbation)}
    if not isinstance(data, dict) or set(data) - allowed:
        raise ValueError(f"{ENV}: unknown keys {sorted(set(data) - allowed) if isinstance(data, dict) else data!r}; "
                         f"allowed: {sorted(allowed)}")
    return Perturbation(**data)


def perturb_model(model, source: str = ""):
    """A Pinocchio model's inertias and joint placements moved by :attr:`Perturbation.input_ulps` (in place).

    The identity when no perturbation is active. Each number moves by a few
    ulps, so a physically valid model stays valid.
    """
    p = current()
    if p.input_ulps == 0:
        return model
    import pinocchio as pin

    for j in range(1, model.njoints):
        I = model.inertias[j]
        mass = p.move(float(I.mass), source, j, "mass")
        lever = np.array([p.move(float(c), source, j, "lever", i) for i, c in enumerate(I.lever)])
        Ic = np.array(I.inertia, float)
        for a in range(3):
            for b in range(a, 3):
                Ic[a, b] = Ic[b, a] = p.move(float(Ic[a, b]), source, j, "inertia", a, b)
        model.inertias[j] = pin.Inertia(mass, lever, Ic)
        M = model.jointPlacements[j]
        t = np.array([p.move(float(c), source, j, "placement", i) for i, c in enumerate(M.translation)])
        model.jointPlacements[j] = pin.SE3(np.array(M.rotation), t)
    return model
