"""The controllers of a closed-loop run: one interface, several implementations of the step.

Every controller has ``reset()`` and ``step(x, r) -> (u, status)``, with
the semantics of the generated C wrapper (codegen): non-finite inputs give
``u_safe`` and the NONFINITE_INPUT flag; a non-finite law output gives
``u_safe`` and FAULT; otherwise u is clipped (SATURATED when it was) and
the internal state advances. Here:

* :class:`NumpyController` - the law's independent numpy step, from the paper;
* :class:`CasadiController` - the CasADi step in double precision;
* :class:`FirmwareController` - the measured loop: the host build's
  ``<p>_fw_step`` (board layer + law) fed ADC counts of the simulated
  angles, its duty and direction turned into torque at the board's output latency.

Elsewhere: ``codegen.host.HostController`` (the generated float32 C library)
and ``codegen.pil.PilController`` (the linked target ELF in an emulated
Cortex-M4). :func:`verify.loops.closed_loop.simulate` runs any of them.
"""

from __future__ import annotations

import numpy as np

from plants import perturbation

#: the streams of the rounding member (:meth:`plants.perturbation.Perturbation.round_state`) that move a
#: double step's output and internal state (stream 0 is the plant state, moved by the simulators)
ROUNDING_STREAM_U = 1
ROUNDING_STREAM_Z = 2

# the wrapper's status flags, one definition (the generated C's)
from codegen.board import STATUS_DRIVERS_OFF
from codegen.host import STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_OK, STATUS_SATURATED


class _PythonController:
    """Wrapper semantics around a numpy ``(x, r, z) -> (u_raw, z_next)``.

    Called 50,000 times a run in the seed 003 designs: the checks are the
    generated wrapper's, written with the fewest numpy calls (a method
    ``.all()`` instead of ``np.all``, the clip as ``minimum(maximum(.))``,
    which is what ``np.clip`` computes on the finite values it gets here).

    A double-precision step computes its products and factorizations with
    BLAS and LAPACK, whose kernels (picked by CPU) round them differently
    on another machine; under the perturbation member ``rounding_ulps``
    (:mod:`plants.perturbation`, ``rounding``: None takes the process's)
    u_raw and z_next of every step are moved by its seeded ulps (streams
    :data:`ROUNDING_STREAM_U` and :data:`ROUNDING_STREAM_Z` of the step's
    time k T), as such a machine would give them.
    """

    def __init__(self, law, fn, *, rounding=None):
        self.law = law
        self._fn = fn
        self._u_min = np.asarray(law.u_min, dtype=float)
        self._u_max = np.asarray(law.u_max, dtype=float)
        self.rounding = perturbation.current() if rounding is None else rounding
        self._moved = self.rounding.rounding_ulps > 0
        self.reset()

    def reset(self):
        self.z = np.array(self.law.z0, dtype=float)
        self.k = 0

    def step(self, x, r):
        t = self.k * float(self.law.period)  # this step's time, for the rounding member's moves
        self.k += 1
        x = np.asarray(x, dtype=float)
        r = np.asarray(r, dtype=float)
        if not (np.isfinite(x).all() and np.isfinite(r).all()):
            return self.law.u_safe.copy(), STATUS_NONFINITE_INPUT
        u_raw, z_next = self._fn(x, r, self.z)
        u_raw = np.asarray(u_raw, dtype=float).reshape(-1)
        z_next = np.asarray(z_next, dtype=float).reshape(-1)
        if self._moved:  # another machine's rounding of this step (class docstring)
            u_raw = self.rounding.round_state(u_raw, t, ROUNDING_STREAM_U)
            z_next = self.rounding.round_state(z_next, t, ROUNDING_STREAM_Z)
        if not (np.isfinite(u_raw).all() and np.isfinite(z_next).all()):
            return self.law.u_safe.copy(), STATUS_FAULT
        u = np.minimum(np.maximum(u_raw, self._u_min), self._u_max)  # law.saturate, u_raw finite
        self.z = z_next
        return u, (STATUS_SATURATED if (u != u_raw).any() else STATUS_OK)


class NumpyController(_PythonController):
    """The law's independent numpy implementation (``law.numpy_step``)."""

    def __init__(self, law, *, rounding=None):
        super().__init__(law, law.numpy_step, rounding=rounding)


class CasadiController(_PythonController):
    """The law's CasADi step evaluated in double precision."""

    def __init__(self, law, *, rounding=None):
        super().__init__(law, law.evaluate, rounding=rounding)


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

