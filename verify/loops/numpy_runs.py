"""The numpy runs a build keeps for the design files that compare with it (``<out>/.numpy_runs/``).

Seed 003's two designs compare with each other: the BLF build runs the PID's numpy step in its
experiment and the PID build the BLF's, the very runs each design's own build has just made (same
plant integrator, x0, r(t) and law): 4-6 s each at 50,000 samples. A design's own numpy run is kept
under a key of everything that run depends on, and a compared run with that key is read instead of
computed again. The own runs are always computed: only the compared one is read.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .closed_loop import Trajectory, _trajectory

#: the project's packages whose files (code and robot descriptions) are part of every run's key
_KEY_PACKAGES = ("synth", "plants", "verify", "codegen")
#: the libraries whose versions are part of every run's key
_KEY_LIBRARIES = ("numpy", "scipy", "casadi", "pinocchio")


@functools.lru_cache(maxsize=1)
def _code_digest() -> bytes:
    """sha256 of the packages' files (paths and bytes) and the libraries' versions: any edit changes it."""
    import importlib
    import sys

    h = hashlib.sha256(sys.version.encode())
    root = Path(__file__).resolve().parents[2]  # the repository: verify/loops/ is two below it
    for pkg in _KEY_PACKAGES:
        for f in sorted((root / pkg).rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts:
                h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
    for lib in _KEY_LIBRARIES:
        h.update(f"{lib} {importlib.import_module(lib).__version__}\0".encode())
    return h.digest()


def numpy_run_key(scenario, law, law_file_text: str) -> str | None:
    """The key of ``simulate(scenario, NumpyController(law))``, or None for a run that is not kept.

    Made of the code and libraries (:func:`_code_digest`), the design file
    the law was built from (``law_file_text``) and its CasADi step (the
    design's numbers), the law's limits and z0, and the experiment's plant
    integrator (its CasADi function: plant, disturbance, substeps, and the
    rounding its periods end with, ``RobotSimulator.rounding``), period,
    x0, length and every r(k). Runs against a
    :class:`verify.loops.plant_sim.RobotSimulator` only (the long ones).
    """
    from .plant_sim import RobotSimulator

    sim = scenario.simulator
    if not isinstance(sim, RobotSimulator):
        return None
    N = scenario.n_steps()
    h = hashlib.sha256(_code_digest())
    for text in (law_file_text, law.name, law.step.serialize(), sim.period_function.serialize(),
                 repr((float(sim.period), int(sim.substeps), bool(sim.scaled_links), int(N))),
                 sim.rounding.as_env()):
        h.update(text.encode() + b"\0")
    for a in (sim.link_factors, scenario.x0, law.z0, law.u_min, law.u_max, law.u_safe,
              scenario.references(np.arange(N) * sim.period)):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes() + b"\0")
    return h.hexdigest()


def _run_file(cache_dir: Path, name: str, key: str) -> Path:
    return Path(cache_dir) / f"{name}.{key}.npz"


def store_numpy_run(cache_dir, name: str, key: str | None, traj: Trajectory) -> None:
    """Keep a design's numpy run under its key (:func:`numpy_run_key`), replacing the design's older one.

    Written to a temporary file and renamed (a reader sees a whole file or
    none); y and r are not stored (y = x[:N] against a RobotSimulator, r is
    part of the key).
    """
    if key is None:
        return
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    final = _run_file(cache_dir, name, key)
    _remove_dead_writers(cache_dir, name)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.{os.getpid()}.", suffix=".tmp", dir=cache_dir)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, x=traj.x, u=traj.u, status=traj.status, **({} if traj.z is None else {"z": traj.z}))
        os.replace(tmp, final)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    for old in cache_dir.glob(f"{name}.*.npz"):
        if old != final and old.name.split(".")[0] == name:
            old.unlink(missing_ok=True)


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` is running (another user's counts): a left-over of a dead one may go."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_dead_writers(cache_dir: Path, name: str) -> None:
    """Remove ``.<name>.<pid>.*.tmp`` files of processes no longer running (a build killed while writing)."""
    for tmp in cache_dir.glob(f".{name}.*.tmp"):
        pid = tmp.name[len(name) + 2:].split(".")[0]
        if pid.isdigit() and not process_alive(int(pid)):
            tmp.unlink(missing_ok=True)


def load_numpy_run(cache_dir, name: str, key: str | None, scenario) -> Trajectory | None:
    """The numpy run kept under ``key`` as a :class:`Trajectory` of ``scenario``, or None (not kept, unreadable,
    or not this run's shape)."""
    if key is None:
        return None
    try:
        with np.load(_run_file(cache_dir, name, key)) as f:
            x, u, status = f["x"], f["u"], f["status"]
            z = f["z"] if "z" in f.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    N = scenario.n_steps()
    nx = np.asarray(scenario.x0).size
    if (x.shape != (N + 1, nx) or u.ndim != 2 or len(u) != N or status.shape != (N,)
            or (z is not None and (z.ndim != 2 or len(z) != N + 1))):
        return None
    run = {"x": x, "y": x[:N].copy(), "r": scenario.references(np.arange(N) * scenario.simulator.period),
           "u": u, "status": status.astype(int), "z": z}
    return _trajectory(scenario, N, run)
