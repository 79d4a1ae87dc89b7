"""The control law as one fixed-rate step: the value synth hands to codegen."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from synth.errors import ContractError

#: the sections of docs/WRITING_A_LAW.md that state the certificate's and the internal state's part of the contract
CERTIFICATE = "The certificate"
INTERNAL_STATE = "The internal state and its range"


@dataclass(frozen=True, eq=False)
class Law:
    """A discrete-time control law ``(x, r, z) -> (u, z_next)`` at a fixed rate.

    The controller executed at each sample is::

        u_raw, z_next = step(x, r, z)
        u = clip(u_raw, u_min, u_max)

    and the internal state advances with ``z_next`` (computed by the law
    from its own, unsaturated, signals), limited to ``[z_min, z_max]``.

    The internal-state range ``[z_min, z_max]`` is part of the law: each
    family states it from its certificate or its design (and documents
    the bound and its source in its module). The generated wrapper treats
    a z outside it on entry as a fault (re-initialising z to z0) and
    limits ``z_next`` to it before storing, so that one finite sensor
    glitch cannot store an enormous z (codegen/README.md, "Decisions").
    A law with internal state must state the range: there is no silent
    "unbounded" default. An entry may be infinite only on purpose (the
    family documents why); NaN, ``z_min > z_max`` and a ``z0`` outside
    the range are refused.

    Attributes
    ----------
    name : str
        Short identifier.
    step : casadi.Function
        SX function with inputs ``x, r, z`` and outputs ``u, z_next``.
    numpy_step : callable
        The law's independent implementation: numpy ``(x, r, z) -> (u_raw,
        z_next)`` written from the paper's equations on the independent
        path (Pinocchio), never calling ``step``.
    z0 : numpy.ndarray
        Initial internal state, shape (nz,).
    z_min, z_max : numpy.ndarray
        Range of the internal state, shape (nz,) (scalars broadcast),
        ``z_min <= z0 <= z_max``; required when nz > 0 (None is refused),
        empty when nz = 0.
    u_min, u_max : numpy.ndarray
        Saturation limits, shape (nu,).
    u_safe : numpy.ndarray
        Output when the inputs are not finite, shape (nu,).
    period : float
        Sample period (s).
    x_names, r_names, z_names, u_names : tuple of str
        Signal names, for reports and C comments.
    source : str
        Citation (seed file and equation numbers).
    certificate : casadi.Function or None
        The law's certificate as a per-sample margin: SX function with
        inputs ``x, r, z`` (the step's) and one scalar output ``margin``,
        ``>= 0`` inside the region the law's proof covers, negative outside.
        Printed into the generated C as ``<prefix>_certificate`` (a
        fixed-cost monitor); the step sets the OUTSIDE_CERTIFICATE status
        bit when it is negative (or not finite), without changing u.
        None: the family's proof gives no per-sample margin (its module
        says why).
    numpy_certificate : callable or None
        The certificate's independent numpy twin ``(x, r, z) -> float``
        (like ``numpy_step``: written from the design's matrices, never
        calling ``certificate``); required with ``certificate``.
    certificate_what : str
        One line: what the margin is and what its proof covers.
    premises : tuple of synth.premises.Premise
        What the family's proof needs (bounds, regions, model class,
        disturbance), each checked by :mod:`verify.checks.premises`; empty
        for a family that claims no certificate (or states none).
    """

    name: str
    step: ca.Function
    numpy_step: Callable
    z0: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    period: float
    u_safe: np.ndarray | None = None
    z_min: np.ndarray | None = None
    z_max: np.ndarray | None = None
    x_names: tuple = ()
    r_names: tuple = ()
    z_names: tuple = ()
    u_names: tuple = ()
    source: str = ""
    extra: dict = field(default_factory=dict)
    certificate: ca.Function | None = None
    numpy_certificate: Callable | None = None
    certificate_what: str = ""
    premises: tuple = ()

    def __post_init__(self):
        self._check_certificate()
        f = self.step
        if f.n_in() != 3 or f.n_out() != 2:
            raise ContractError(f"law {self.name!r}: step must map (x, r, z) -> (u, z_next), "
                             f"got {f.n_in()} inputs and {f.n_out()} outputs")
        for i in range(3):
            if f.size2_in(i) not in (0, 1):
                raise ContractError(f"law {self.name!r}: step input {f.name_in(i)} must be a column vector")
        nu, nz = f.size1_out(0), f.size1_in(2)
        if f.size1_out(1) != nz:
            raise ContractError(f"law {self.name!r}: z_next has {f.size1_out(1)} entries but z has {nz}")
        z0 = np.asarray(self.z0, dtype=float).reshape(-1)
        try:
            u_min = np.broadcast_to(np.asarray(self.u_min, dtype=float), (nu,)).copy()
            u_max = np.broadcast_to(np.asarray(self.u_max, dtype=float), (nu,)).copy()
        except ValueError:
            sizes = {"u": nu, "u_min": int(np.size(self.u_min)), "u_max": int(np.size(self.u_max))}
            if np.shape(self.u_min) == np.shape(self.u_max):  # the limits agree: the step's u is judged first
                raise ContractError(f"law {self.name!r}: wrong shapes: the step returns u of {nu} entries, but "
                                    f"u_min and u_max both have shape {np.shape(self.u_min)}; the limits agree with "
                                    "each other, so check the step's u first (a robot law's u = tau has one entry "
                                    "per joint)", sizes=sizes) from None
            raise ContractError(f"law {self.name!r}: wrong shapes: u_min and u_max must be scalars or have the "
                                f"step's {nu} entries of u, got shapes {np.shape(self.u_min)} and "
                                f"{np.shape(self.u_max)}", sizes=sizes) from None
        u_safe = np.zeros(nu) if self.u_safe is None else np.asarray(self.u_safe, dtype=float).reshape(-1)
        if z0.shape != (nz,):
            raise ContractError(f"law {self.name!r}: z0 has shape {z0.shape}, step expects ({nz},)",
                                section=INTERNAL_STATE)
        if np.any(u_min > u_max):
            raise ContractError(f"law {self.name!r}: u_min > u_max somewhere: {u_min} > {u_max}")
        if u_safe.shape != (nu,) or np.any(u_safe < u_min) or np.any(u_safe > u_max):
            raise ContractError(f"law {self.name!r}: u_safe must have {nu} entries inside [u_min, u_max]")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ContractError(f"law {self.name!r}: period must be a positive number of seconds")
        z_min, z_max = self._z_range(z0, nz)
        for name, a in (("z0", z0), ("u_min", u_min), ("u_max", u_max), ("u_safe", u_safe),
                        ("z_min", z_min), ("z_max", z_max)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def _check_certificate(self):
        """Refuse a certificate without its numpy twin (or the reverse) and a wrong signature."""
        c = self.certificate
        if (c is None) != (self.numpy_certificate is None):
            raise ContractError(f"law {self.name!r}: certificate and numpy_certificate go together "
                             "(the C monitor is verified against its numpy twin)", section=CERTIFICATE)
        if c is None:
            return
        if not isinstance(c, ca.Function) or c.n_in() != 3 or c.n_out() != 1:
            raise ContractError(f"law {self.name!r}: certificate must be a casadi.Function (x, r, z) -> margin",
                                section=CERTIFICATE)
        for i in range(3):
            if c.size1_in(i) != self.step.size1_in(i) or c.size2_in(i) not in (0, 1):
                raise ContractError(f"law {self.name!r}: certificate input {i} must be the step's "
                                 f"({self.step.size1_in(i)} x 1), got {c.size1_in(i)} x {c.size2_in(i)}",
                                 section=CERTIFICATE)
        if c.numel_out(0) != 1:
            raise ContractError(f"law {self.name!r}: certificate margin must be a scalar, got {c.size_out(0)}",
                                section=CERTIFICATE)
        if not self.certificate_what:
            raise ContractError(f"law {self.name!r}: certificate_what must say what the margin is", section=CERTIFICATE)

    def margin(self, x, r, z) -> float:
        """Evaluate the CasADi certificate in double precision (None without a certificate)."""
        if self.certificate is None:
            return None
        return float(self.certificate(np.asarray(x, float), np.asarray(r, float), np.asarray(z, float)))

    def _z_range(self, z0, nz):
        """The validated (z_min, z_max) as float arrays of shape (nz,)."""
        if nz == 0:
            empty = np.zeros(0)
            for name in ("z_min", "z_max"):
                given = getattr(self, name)
                if given is not None and np.asarray(given).size != 0:
                    raise ContractError(f"law {self.name!r}: {name} given for a law without internal state",
                                        section=INTERNAL_STATE)
            return empty, empty.copy()
        if self.z_min is None or self.z_max is None:
            raise ContractError(f"law {self.name!r}: z_min and z_max are required for a law with internal state "
                             f"(nz = {nz}): state the range of z from the family's certificate or design "
                             "(+-inf for an entry that is unbounded on purpose, documented in the family)",
                             section=INTERNAL_STATE)
        try:
            z_min = np.broadcast_to(np.asarray(self.z_min, dtype=float), (nz,)).copy()
            z_max = np.broadcast_to(np.asarray(self.z_max, dtype=float), (nz,)).copy()
        except ValueError:
            raise ContractError(f"law {self.name!r}: z_min and z_max must be scalars or have {nz} entries",
                                section=INTERNAL_STATE) from None
        if np.isnan(z_min).any() or np.isnan(z_max).any():
            raise ContractError(f"law {self.name!r}: z_min / z_max contain NaN: {z_min} / {z_max}",
                                section=INTERNAL_STATE)
        if np.any(z_min > z_max):
            raise ContractError(f"law {self.name!r}: z_min > z_max somewhere: {z_min} > {z_max}",
                                section=INTERNAL_STATE)
        if not np.all(np.isfinite(z0)) or np.any(z0 < z_min) or np.any(z0 > z_max):
            raise ContractError(f"law {self.name!r}: z0 = {z0} must be finite and inside [z_min, z_max] = "
                             f"[{z_min}, {z_max}]", section=INTERNAL_STATE)
        return z_min, z_max

    @property
    def nx(self) -> int:
        return self.step.size1_in(0)

    @property
    def nr(self) -> int:
        return self.step.size1_in(1)

    @property
    def nz(self) -> int:
        return self.step.size1_in(2)

    @property
    def nu(self) -> int:
        return self.step.size1_out(0)

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.period

    def saturate(self, u):
        """Clip u to [u_min, u_max]."""
        return np.clip(u, self.u_min, self.u_max)

    def limit_z(self, z):
        """Clip z to [z_min, z_max] (what the generated wrapper stores)."""
        return np.clip(z, self.z_min, self.z_max)

    def z_in_range(self, z) -> bool:
        """True if z is finite and inside [z_min, z_max] (the wrapper's entry check)."""
        z = np.asarray(z, dtype=float).reshape(-1)
        return bool(z.shape == (self.nz,) and np.all(np.isfinite(z))
                    and np.all(z >= self.z_min) and np.all(z <= self.z_max))

    def evaluate(self, x, r, z):
        """Evaluate the CasADi step in double precision: numpy (u_raw, z_next)."""
        u, zn = self.step(np.asarray(x, float), np.asarray(r, float), np.asarray(z, float))
        return np.array(u, dtype=float).reshape(-1), np.array(zn, dtype=float).reshape(-1)


def make_step(name: str, x, r, z, u, z_next) -> ca.Function:
    """Build the step function with the standard input/output names."""
    return ca.Function(name, [x, r, z], [u, z_next], ["x", "r", "z"], ["u", "z_next"])


def make_certificate(name: str, x, r, z, margin) -> ca.Function:
    """Build the certificate function ``(x, r, z) -> margin`` with the standard names."""
    return ca.Function(f"{name}_certificate", [x, r, z], [margin], ["x", "r", "z"], ["margin"])


def robot_signal_names(joint_names) -> dict:
    """Signal names of the robot-law convention ``x = [q, v]``, ``r = [q_d, v_d, a_d]``, ``u = tau``.

    Returns the ``x_names``, ``r_names`` and ``u_names`` keyword arguments of :class:`Law`.
    """
    names = tuple(joint_names)
    return {
        "x_names": tuple(f"q_{j}" for j in names) + tuple(f"v_{j}" for j in names),
        "r_names": tuple(f"{s}_{j}" for s in ("qd", "vd", "ad") for j in names),
        "u_names": tuple(f"tau_{j}" for j in names),
    }
