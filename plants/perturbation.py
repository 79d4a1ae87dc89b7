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
    seed : int
        Seed of the moves.
    """

    solver_tol_scale: float = 1.0
    input_ulps: int = 0
    seed: int = 0

    def __post_init__(self):
        if not (isinstance(self.solver_tol_scale, (int, float)) and self.solver_tol_scale > 0):
            raise ValueError(f"{ENV}: solver_tol_scale must be a number > 0, got {self.solver_tol_scale!r}")
        if not (isinstance(self.input_ulps, int) and self.input_ulps >= 0):
            raise ValueError(f"{ENV}: input_ulps must be an integer >= 0, got {self.input_ulps!r}")
        if not isinstance(self.seed, int):
            raise ValueError(f"{ENV}: seed must be an integer, got {self.seed!r}")

    @property
    def is_identity(self) -> bool:
        return self.solver_tol_scale == 1.0 and self.input_ulps == 0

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

    def move_tree(self, obj, *where):
        """Every float of a nested dict/list (a design file's content) moved by :meth:`move`."""
        if isinstance(obj, dict):
            return {k: self.move_tree(v, *where, k) for k, v in obj.items()}
        if isinstance(obj, list):
            return [self.move_tree(v, *where, i) for i, v in enumerate(obj)]
        if isinstance(obj, float):
            return self.move(obj, *where)
        return obj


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
