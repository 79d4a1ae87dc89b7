"""Run the host build of a generated controller through ctypes.

The library is copied to a private temporary file before ``dlopen`` and
the copy unlinked right after: glibc returns an already loaded library for
a path it has seen, so loading ``out_dir/host/lib<prefix>.so`` by name
after a rebuild in the same process would silently run the old code. The
library's embedded digest is checked against the artifacts'.
"""

import ctypes
import json
import os
import shutil
import tempfile

import numpy as np

from .spec import FAULT_REINIT_STEPS, STATUS_FLAGS

__all__ = ["HostController", "FAULT_REINIT_STEPS", "STATUS_OK", "STATUS_SATURATED",
           "STATUS_NONFINITE_INPUT", "STATUS_FAULT", "STATUS_Z_LIMITED", "STATUS_Z_INVALID",
           "STATUS_Z_REINIT", "STATUS_NULL_ARG", "STATUS_Z_REJECTED",
           "STATUS_OUTSIDE_CERTIFICATE"]

# The wrapper's status flags, from their one definition (codegen.spec.STATUS_FLAGS).
_FLAGS = {name: value for name, value, _ in STATUS_FLAGS}
STATUS_OK = _FLAGS["OK"]
STATUS_SATURATED = _FLAGS["SATURATED"]
STATUS_NONFINITE_INPUT = _FLAGS["NONFINITE_INPUT"]
STATUS_FAULT = _FLAGS["FAULT"]
STATUS_Z_LIMITED = _FLAGS["Z_LIMITED"]
STATUS_Z_INVALID = _FLAGS["Z_INVALID"]
STATUS_Z_REINIT = _FLAGS["Z_REINIT"]
STATUS_NULL_ARG = _FLAGS["NULL_ARG"]
STATUS_Z_REJECTED = _FLAGS["Z_REJECTED"]
STATUS_OUTSIDE_CERTIFICATE = _FLAGS["OUTSIDE_CERTIFICATE"]

_F32P = ctypes.POINTER(ctypes.c_float)


def as_float32(v, n, name):
    """``v`` as a contiguous little-endian float32 vector of n entries, as the target sees it.

    Values beyond the float32 range become +-Inf (which the wrapper's guard
    then reports), hence no overflow warning. A float32 array is passed as
    it is, bit for bit (NaN payloads, signalling NaNs, denormals), so tests
    can feed arbitrary bit patterns.
    """
    if isinstance(v, np.ndarray) and v.dtype == np.float32:
        a = np.ascontiguousarray(v.reshape(-1), dtype="<f4")
        if a.shape != (n,):
            raise ValueError(f"{name} must have {n} entries, got shape {a.shape}")
        return a
    with np.errstate(over="ignore"):
        a = np.ascontiguousarray(np.asarray(v, dtype=np.float64).reshape(-1), dtype="<f4")
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} entries, got shape {a.shape}")
    return a


def _load_private(path):
    fd, copy = tempfile.mkstemp(prefix="codegen-", suffix=".so")
    try:
        with os.fdopen(fd, "wb") as dst, open(path, "rb") as src:
            shutil.copyfileobj(src, dst)
        return ctypes.CDLL(copy)
    finally:
        os.unlink(copy)


class HostController:
    """The generated C controller, compiled for the host, as a Python object.

    Parameters
    ----------
    artifacts : codegen.Artifacts
        From :func:`codegen.emit`.
    part : {"law", "observer"}
        The law's wrapper (``<prefix>_step``), or the board's observer's
        (``<prefix>_obs_step``, :mod:`synth.observer`) in the same library.

    Attributes
    ----------
    nx, nr, nz, nu : int
    prefix : str

    Notes
    -----
    Inputs are rounded to float32 (as the target sees them) and the float32
    outputs are returned as float64. One state struct is allocated in
    Python, sized by ``<prefix>_state_size()``.
    """

    def __init__(self, artifacts, *, part: str = "law"):
        with open(artifacts.manifest, encoding="utf-8") as fh:
            man = json.load(fh)
        if part == "observer":  # the board's observer: another wrapper in the same library (codegen.board)
            obs = (man.get("board") or {}).get("observer_wrapper")
            if obs is None:
                raise ValueError(f"{artifacts.manifest}: the build has no observer (its board's estimator is not "
                                 "'observer')")
            man = dict(man, **obs, certificate=None)
        elif part != "law":
            raise ValueError(f"part must be 'law' or 'observer', got {part!r}")
        self.prefix = p = man["prefix"]
        self.nx, self.nr, self.nz, self.nu = (int(man[k]) for k in ("nx", "nr", "nz", "nu"))
        self._lib = lib = _load_private(artifacts.host_lib)
        digest_fn = lib[f"{p}_digest"]  # lib[name] makes a new object each time
        digest_fn.restype = ctypes.c_char_p
        digest_fn.argtypes = []
        got = digest_fn().decode()
        if got != man["digest"] or got != artifacts.digest:
            raise RuntimeError(f"{artifacts.host_lib}: digest {got} does not match "
                               f"the artifacts' {artifacts.digest}")
        size_fn = lib[f"{p}_state_size"]
        size_fn.restype = ctypes.c_size_t
        size_fn.argtypes = []
        self._state = ctypes.create_string_buffer(size_fn())
        self._init = lib[f"{p}_init"]
        self._init.restype = None
        self._init.argtypes = [ctypes.c_void_p]
        self._step = lib[f"{p}_step"]
        self._step.restype = ctypes.c_uint
        self._step.argtypes = [ctypes.c_void_p, _F32P, _F32P, _F32P]
        self._fault_count = lib[f"{p}_fault_count"]
        self._fault_count.restype = ctypes.c_uint
        self._fault_count.argtypes = [ctypes.c_void_p]
        self._u = np.zeros(self.nu, dtype=np.float32)
        #: True if the law carries a certificate (``<prefix>_certificate`` is exported)
        self.has_certificate = man.get("certificate") is not None
        if self.has_certificate:
            self._certificate = lib[f"{p}_certificate"]
            self._certificate.restype = ctypes.c_float
            self._certificate.argtypes = [_F32P, _F32P, _F32P]
        self.reset()

    def reset(self):
        """Set the internal state to z0 (``<prefix>_init``)."""
        self._init(self._state)

    def init_null(self):
        """Call ``<prefix>_init(NULL)`` (must return without touching anything)."""
        self._init(None)

    @property
    def fault_count(self):
        """Consecutive FAULT steps so far (``<prefix>_fault_count``)."""
        return int(self._fault_count(self._state))

    @property
    def z(self):
        """Copy of the internal state z as float64, shape (nz,)."""
        raw = np.frombuffer(self._state.raw, dtype=np.float32, count=self.nz)
        return raw.astype(np.float64)

    def _vec(self, v, n, name):
        return as_float32(v, n, name)

    def step(self, x, r):
        """One controller sample.

        Parameters
        ----------
        x : array_like, shape (nx,)
        r : array_like, shape (nr,)

        Returns
        -------
        u : numpy.ndarray, float64, shape (nu,)
            Limited command (float32 values).
        status : int
            OR of the ``STATUS_*`` flags (``codegen.spec.STATUS_FLAGS``);
            0 is OK.
        """
        x32 = self._vec(x, self.nx, "x")
        r32 = self._vec(r, self.nr, "r")
        status = self._step(self._state, x32.ctypes.data_as(_F32P),
                            r32.ctypes.data_as(_F32P) if self.nr else None,
                            self._u.ctypes.data_as(_F32P))
        return self._u.astype(np.float64), int(status)

    def certificate(self, x, r, z):
        """The C certificate margin ``<prefix>_certificate(x, r, z)`` (float32 inputs), as a float.

        Raises
        ------
        AttributeError
            The law has no certificate (no monitor was generated).
        """
        if not self.has_certificate:
            raise AttributeError(f"{self.prefix}: the law has no certificate, no {self.prefix}_certificate")
        x32 = self._vec(x, self.nx, "x")
        r32 = self._vec(r, self.nr, "r")
        z32 = self._vec(z, self.nz, "z")
        ptr = [a.ctypes.data_as(_F32P) if a.size else None for a in (x32, r32, z32)]
        return float(self._certificate(*ptr))

    def step_pointers(self, x, r, *, state=True, u=True):
        """One sample where any pointer may be NULL (for the wrapper's NULL paths).

        Parameters
        ----------
        x, r : array_like or None
            None passes a NULL pointer.
        state : bool
            False passes a NULL state pointer.
        u : bool
            False passes a NULL output pointer.

        Returns
        -------
        u : numpy.ndarray or None
            What the wrapper wrote into u (None for a NULL u); u is preset to
            NaN, so an entry the wrapper did not write shows as NaN.
        status : int
        """
        x32 = None if x is None else self._vec(x, self.nx, "x")
        r32 = None if r is None else self._vec(r, self.nr, "r")
        self._u[:] = np.nan
        status = self._step(self._state if state else None,
                            None if x32 is None else x32.ctypes.data_as(_F32P),
                            None if r32 is None else r32.ctypes.data_as(_F32P),
                            self._u.ctypes.data_as(_F32P) if u else None)
        return (self._u.astype(np.float64) if u else None), int(status)

    def c_entry(self) -> tuple[int, int]:
        """Addresses of ``<prefix>_step`` and of this controller's state struct.

        For a loop written in C that calls the step itself
        (``verify.loops.compiled_loop``); the state stays owned by this object.
        """
        return ctypes.cast(self._step, ctypes.c_void_p).value, ctypes.addressof(self._state)

    def certificate_entry(self) -> int | None:
        """Address of ``<prefix>_certificate`` (None without a certificate), for a loop written in C."""
        return ctypes.cast(self._certificate, ctypes.c_void_p).value if self.has_certificate else None

    def set_z(self, z):
        """Overwrite the internal state z (z is the struct's first member).

        For per-step comparisons that feed the C code the same (x, r, z)
        as the reference, and for tests that corrupt z (a float32 array is
        written bit for bit). The fault counter is left as it is.
        """
        z32 = self._vec(z, self.nz, "z")
        ctypes.memmove(self._state, z32.ctypes.data, 4 * self.nz)
