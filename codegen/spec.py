"""Validate a law and a prefix into the frozen numbers that codegen renders.

Only these attributes of the law are read (duck typing, so any object with
the ``synth.law.Law`` fields works): ``name, step, z0, z_min, z_max,
u_min, u_max, u_safe, period, x_names, r_names, z_names, u_names, source``
and the properties ``nx, nr, nz, nu``.

The wrapper's own contract is defined here once, for the templates, the
manifest and ``codegen.host``: the status flags (:data:`STATUS_FLAGS`) and
the recovery after consecutive faults (:data:`FAULT_REINIT_STEPS`).
"""

import dataclasses
import hashlib
import math
import re

import numpy as np

from .cfloat import FLT_MAX, c_float

__all__ = ["LawSpec", "check_prefix", "law_spec", "PREFIX_RULE", "STATUS_FLAGS",
           "BOARD_STATUS_BITS", "FAULT_REINIT_STEPS", "certificate_manifest", "Z_REJECT_WIDTHS", "z_reject_bounds",
           "wrapper_context", "wrapper_manifest", "range_key", "range_test"]

#: Status flags of ``<prefix>_step`` (bitwise OR): (name, value, meaning).
#: The one definition: rendered into ``<prefix>_controller.h`` and the
#: manifest, imported by ``codegen.host``.
STATUS_FLAGS = (
    ("OK", 0, "the law's command, within [u_min, u_max]"),
    ("SATURATED", 1, "some u[i] was clipped to [u_min, u_max]"),
    ("NONFINITE_INPUT", 2, "NaN/Inf in x or r, or x or r NULL: u = u_safe, z kept"),
    ("FAULT", 4, "no command from the law this step: u = u_safe (if u is not NULL); the reason is "
                 "Z_INVALID or NULL_ARG if set, else the law failed or gave NaN/Inf (z kept)"),
    ("Z_LIMITED", 32, "z_next was outside [z_min, z_max] by less than the range's width: "
                      "limited to the range, then stored"),
    ("Z_INVALID", 64, "z on entry was NaN/Inf or outside [z_min, z_max]: FAULT, z re-initialised (Z_REINIT)"),
    ("Z_REINIT", 128, "z was re-initialised to z0 and the fault counter cleared in this step"),
    ("NULL_ARG", 256, "a NULL pointer: s or u (FAULT, nothing else touched) or x/r (NONFINITE_INPUT)"),
    ("Z_REJECTED", 512, "z_next was outside [z_min, z_max] by more than the range's width: "
                        "FAULT, z kept (a glitch in x or r)"),
    ("OUTSIDE_CERTIFICATE", 1024, "the law's certificate margin at this step's (x, r, z) was negative or "
                                  "not finite: outside the region its proof covers (information only: u "
                                  "unchanged); never set for a law without a certificate"),
)
#: Bits the wrapper never sets: the board layer's (FIRMWARE.md,
#: <P>_STATUS_SENSOR_FAULT = 8, <P>_STATUS_DRIVERS_OFF = 16 in <p>_board.h).
BOARD_STATUS_BITS = (8, 16)

#: z_next beyond [z_min, z_max] by more than Z_REJECT_WIDTHS times the
#: range's width is refused (FAULT | Z_REJECTED, z kept); by less, it is
#: limited to the range (Z_LIMITED). Ours: in the operation a law's range is
#: stated for, z_next stays inside; a state at its bound (an integral through
#: a long saturation) leaves it by a step's increment, a small part of the
#: width; a jump beyond the range by its whole width in one sample is no
#: motion of the state at the loop rate but a glitch in x or r, and storing
#: it, even limited, would put z at its bound (an integral at full output).
Z_REJECT_WIDTHS = 1.0

#: Recovery (ours): after this many consecutive steps that end in FAULT with
#: a valid z (the law failed, gave NaN/Inf, or its z_next was refused), z is
#: re-initialised to z0.
#: One or two failed samples may come from the inputs, and keep the state
#: (an integral, an adaptive gain) that is still good; a fault that
#: persists is taken to come from the state. An invalid z on entry is
#: re-initialised at once (waiting cannot mend it). 3 samples of u_safe
#: are 3 ms at 1 kHz.
FAULT_REINIT_STEPS = 3

PREFIX_RULE = ("prefix must be a C identifier, lowercase, <= 24 chars "
               "(regex [a-z_][a-z0-9_]*), e.g. 'arm2pd'")
_PREFIX_RE = re.compile(r"[a-z_][a-z0-9_]*\Z")
# C keywords (C99) and names that would clash with what the prefix builds.
_C_KEYWORDS = frozenset("""auto break case char const continue default do double
else enum extern float for goto if inline int long register restrict return
short signed sizeof static struct switch typedef union unsigned void volatile
while casadi""".split())


def check_prefix(prefix):
    """Return ``prefix`` if it is a valid symbol prefix, else raise.

    Parameters
    ----------
    prefix : str
        Prefix of every exported C symbol.

    Raises
    ------
    ValueError
        Naming the rule ``PREFIX_RULE`` and the offending value.
    """
    if not isinstance(prefix, str) or not _PREFIX_RE.match(prefix) \
            or len(prefix) > 24 or prefix in _C_KEYWORDS \
            or prefix.startswith("__"):
        raise ValueError(f"invalid prefix {prefix!r}: {PREFIX_RULE}; "
                         "no C keyword, no leading '__'")
    return prefix


@dataclasses.dataclass(frozen=True)
class LawSpec:
    """Everything the generated sources depend on, already validated.

    Attributes
    ----------
    prefix : str
    name, source : str
    step : casadi.Function
        The law's step, unchanged.
    nx, nr, nz, nu : int
    z0, u_min, u_max, u_safe : numpy.ndarray
        float32 arrays; infinite limits replaced by +-FLT_MAX.
    z_min, z_max : numpy.ndarray
        float32 range of z, shape (nz,); infinite entries replaced by
        +-FLT_MAX; ``z_min <= z0 <= z_max``.
    period : float
        Loop period in seconds (double, as given).
    x_names, r_names, z_names, u_names : tuple of str
    notes : tuple of str
        What validation changed (e.g. infinite limits), for the manifest.
    certificate : casadi.Function or None
        The law's certificate ``(x, r, z) -> margin``, unchanged (None: no
        monitor, the OUTSIDE_CERTIFICATE bit is never set).
    certificate_what : str
    """

    prefix: str
    name: str
    source: str
    step: object
    nx: int
    nr: int
    nz: int
    nu: int
    z0: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    u_safe: np.ndarray
    z_min: np.ndarray
    z_max: np.ndarray
    period: float
    x_names: tuple
    r_names: tuple
    z_names: tuple
    u_names: tuple
    notes: tuple
    certificate: object = None
    certificate_what: str = ""

    def digest_parts(self):
        """Yield ``bytes`` chunks that identify the law for the digest."""
        yield self.prefix.encode()
        yield self.name.encode()
        yield self.source.encode()
        yield self.step.serialize().encode()
        if self.certificate is not None:
            yield self.certificate.serialize().encode()
            yield self.certificate_what.encode()
        for a in (self.z0, self.u_min, self.u_max, self.u_safe, self.z_min, self.z_max):
            yield a.astype("<f4").tobytes()
        yield repr((STATUS_FLAGS, FAULT_REINIT_STEPS, Z_REJECT_WIDTHS)).encode()
        yield float(self.period).hex().encode()
        for names in (self.x_names, self.r_names, self.z_names, self.u_names):
            yield "\x1f".join(names).encode()


def _vec(law, field, n):
    value = getattr(law, field, None)
    if value is None and field == "u_safe":
        value = np.zeros(n)  # Law's documented default
    if value is None and field in ("z_min", "z_max"):
        if n > 0:
            raise ValueError(f"law.{field} is not given: a law with internal state (nz = {n}) must "
                             "state the range of z (synth.law.Law)")
        value = np.zeros(0)
    raw = np.asarray(value, dtype=np.float64).reshape(-1)
    if raw.shape != (n,):
        raise ValueError(f"law.{field} has shape {raw.shape}, expected ({n},)")
    if np.isnan(raw).any():
        raise ValueError(f"law.{field} contains NaN: {raw.tolist()}")
    return raw


def _names(law, field, n, notes):
    names = tuple(str(s) for s in (getattr(law, field) or ()))
    if not names and n > 0:
        # Names are documentation only; an unnamed signal gets "x[i]".
        notes.append(f"{field}: not given, using {field[0]}[i]")
        return tuple(f"{field[0]}[{i}]" for i in range(n))
    if len(names) != n:
        raise ValueError(f"law.{field} has {len(names)} names, expected {n}")
    return names


def law_spec(law, prefix):
    """Check ``law`` and ``prefix`` and return a :class:`LawSpec`.

    Parameters
    ----------
    law : synth.law.Law or duck-typed equivalent
    prefix : str

    Returns
    -------
    LawSpec

    Raises
    ------
    ValueError
        Invalid prefix; step signature not ``(x, r, z) -> (u, z_next)``
        with dense column vectors of the law's sizes; ``nu == 0``; non-finite
        ``z0`` / ``u_safe``; NaN limits; ``u_min > u_max``; ``u_safe``
        outside the limits; period not finite and positive.
    """
    check_prefix(prefix)
    step = law.step
    nx, nr, nz, nu = int(law.nx), int(law.nr), int(law.nz), int(law.nu)
    if nu < 1:
        raise ValueError("law.nu must be >= 1: a controller without outputs")
    if step.n_in() != 3 or step.n_out() != 2:
        raise ValueError(f"law.step must be (x, r, z) -> (u, z_next); got "
                         f"{step.n_in()} inputs, {step.n_out()} outputs")
    for i, n in enumerate((nx, nr, nz)):
        sp = step.sparsity_in(i)
        if sp.numel() != n or not (sp.is_dense() and (sp.is_column() or n == 0)):
            raise ValueError(f"law.step input {step.name_in(i)!r} is {sp.dim()}, "
                             f"expected a dense {n}x1 column")
    for i, n in enumerate((nu, nz)):
        sp = step.sparsity_out(i)
        if sp.numel() != n or not (sp.is_column() or n == 0):
            raise ValueError(f"law.step output {step.name_out(i)!r} is "
                             f"{sp.dim()}, expected {n}x1")
    notes = []
    z0 = _vec(law, "z0", nz)
    u_safe = _vec(law, "u_safe", nu)
    u_min = _vec(law, "u_min", nu)
    u_max = _vec(law, "u_max", nu)
    z_min = _vec(law, "z_min", nz)
    z_max = _vec(law, "z_max", nz)
    f32 = {}
    for field, raw in (("z0", z0), ("u_safe", u_safe),
                       ("u_min", u_min), ("u_max", u_max),
                       ("z_min", z_min), ("z_max", z_max)):
        with np.errstate(over="ignore"):
            v = raw.astype(np.float32)
        if field in ("z0", "u_safe") and not np.isfinite(v).all():
            raise ValueError(f"law.{field} must be finite in float32: {raw.tolist()}")
        if field not in ("z0", "u_safe") and not np.isfinite(v).all():
            # An unbounded input (or state entry) is limited at the largest
            # finite float, so the controller still always writes a finite
            # u and stores a finite z.
            notes.append(f"{field}: infinite entries replaced by +-FLT_MAX")
            v = np.clip(v, -FLT_MAX, FLT_MAX).astype(np.float32)
        f32[field] = v
    if (f32["u_min"] > f32["u_max"]).any():
        raise ValueError(f"law.u_min > law.u_max: {u_min.tolist()} > {u_max.tolist()}")
    # float32 rounding is monotonic, so z_min <= z0 <= z_max in double stays
    # true in float32; a violation here is one of the law's own.
    if (f32["z_min"] > f32["z_max"]).any():
        raise ValueError(f"law.z_min > law.z_max: {z_min.tolist()} > {z_max.tolist()}")
    if ((f32["z0"] < f32["z_min"]) | (f32["z0"] > f32["z_max"])).any():
        raise ValueError(f"law.z0 {z0.tolist()} must lie within [z_min, z_max] = "
                         f"[{z_min.tolist()}, {z_max.tolist()}]")
    if ((f32["u_safe"] < f32["u_min"]) | (f32["u_safe"] > f32["u_max"])).any():
        raise ValueError(f"law.u_safe {u_safe.tolist()} must lie within "
                         f"[u_min, u_max] = [{u_min.tolist()}, {u_max.tolist()}]")
    period = float(law.period)
    if not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"law.period must be finite and > 0 s, got {period!r}")
    for a in f32.values():
        a.setflags(write=False)
    names = {f: _names(law, f"{f}_names", n, notes)
             for f, n in (("x", nx), ("r", nr), ("z", nz), ("u", nu))}
    cert = getattr(law, "certificate", None)
    if cert is not None:
        if cert.n_in() != 3 or cert.n_out() != 1 or cert.numel_out(0) != 1:
            raise ValueError("law.certificate must be (x, r, z) -> scalar margin")
        for i, n in enumerate((nx, nr, nz)):
            if cert.numel_in(i) != n:
                raise ValueError(f"law.certificate input {i} has {cert.numel_in(i)} entries, expected {n}")
    return LawSpec(
        prefix=prefix, name=str(law.name), source=str(law.source), step=step,
        nx=nx, nr=nr, nz=nz, nu=nu, z0=f32["z0"], u_min=f32["u_min"],
        u_max=f32["u_max"], u_safe=f32["u_safe"], z_min=f32["z_min"], z_max=f32["z_max"],
        period=period,
        x_names=names["x"], r_names=names["r"], z_names=names["z"], u_names=names["u"],
        notes=tuple(notes), certificate=cert,
        certificate_what=str(getattr(law, "certificate_what", "") or ""))


def z_reject_bounds(spec):
    """float32 (lo, hi) beyond which z_next is refused: the range widened by Z_REJECT_WIDTHS widths.

    Computed in double and rounded outward-safe to float32 within
    +-FLT_MAX, so an unbounded entry (+-FLT_MAX) is never refused.
    """
    lo = spec.z_min.astype(np.float64)
    hi = spec.z_max.astype(np.float64)
    width = Z_REJECT_WIDTHS * (hi - lo)
    with np.errstate(over="ignore"):
        rlo = np.clip(lo - width, -FLT_MAX, FLT_MAX).astype(np.float32)
        rhi = np.clip(hi + width, -FLT_MAX, FLT_MAX).astype(np.float32)
    return rlo, rhi


def _bits(v):
    return int(np.frombuffer(np.float32(v).tobytes(), dtype="<u4")[0])


def range_key(v):
    """The order-preserving integer key of the float32 ``v`` that the wrapper's range tests use.

    ``key(bits) = bits ^ (0x7FFFFFFF if the sign bit is set else 0)``, read
    as a signed 32-bit integer (returned here as its uint32 pattern): for
    any two floats that are not NaN, ``a < b`` exactly when ``key(a) <
    key(b)``, except that -0 (key -1) sorts just below +0 (key 0); NaNs sort
    beyond +-Inf. The C side is ``<prefix>_key`` in the controller.
    """
    b = _bits(v)
    return b ^ 0x7FFFFFFF if b & 0x80000000 else b


def range_test(lo, hi, var):
    """C test lines that say whether every ``var(i)`` is inside ``[lo[i], hi[i]]``.

    Exactly the float comparisons ``lo <= v && v <= hi`` (NaN outside), done
    on the bit patterns with no FPU compare (each VCMP needs a VMRS and an IT
    block on the M4: ~5 cycles a comparison): a symmetric range ``[-m, m]``
    is ``|bits| <= bits(m)`` (``outside_neg |= bits(m) - (bits & 0x7FFFFFFF)``,
    whose bit 31 is set when v is outside, both operands below 2^31); a range
    with ``lo < 0 < hi`` is the same test against ``bits(|lo|)`` or ``bits(hi)``
    as v's sign bit s picks, ``bits(hi) + s (bits(|lo|) - bits(hi) + 2^31) - bits``
    mod 2^32 (the 2^31 cancels the sign bit of bits); any other is the unsigned test ``key(v) - key(lo) <= key(hi) - key(lo)`` on
    :func:`range_key` keys, with ``lo = 0`` taken as -0 and ``hi = 0`` as +0
    so that both zeros are inside, as they compare.

    Parameters
    ----------
    lo, hi : sequence of float
        float32 bounds, finite, ``lo <= hi``.
    var : callable
        ``i -> C expression`` of the float32 bits (uint32_t) of element i.

    Returns
    -------
    list of str
        C statements that OR into ``outside`` (0/1) and ``outside_neg``
        (bit 31), both uint32_t declared by the caller. The bounds are
        immediates in the code, not a table: a bound that several entries
        share is one MOVW/MOVT kept in a register (a table read is 2 cycles
        an entry).
    """
    lines = []
    for i, (a, b) in enumerate(zip(lo, hi)):
        a32, b32 = np.float32(a), np.float32(b)
        if not (np.isfinite(a32) and np.isfinite(b32) and a32 <= b32):
            raise ValueError(f"range_test: bounds [{a!r}, {b!r}] are not finite float32 with lo <= hi")
        if a32 == -b32:
            m = _bits(abs(b32))
            lines.append(f"outside_neg |= 0x{m:08X}u - ({var(i)} & 0x7FFFFFFFu);")
        elif a32 < 0 < b32:
            # lo < 0 < hi: |v| against the bound of v's sign, |lo| or hi, picked by the sign bit s with one
            # multiply-accumulate; the sign bit itself is cancelled in the same step (bits(|lo|) + 2^31 - bits
            # = bits(|lo|) - |bits| for s = 1): LSR, MLA, SUB, ORR, no key
            blo, bhi = _bits(abs(a32)), _bits(b32)
            d = (blo - bhi + 0x80000000) & 0xFFFFFFFF
            lines.append(f"outside_neg |= (0x{bhi:08X}u + ({var(i)} >> 31) * 0x{d:08X}u) - {var(i)};")
        else:
            klo = range_key(np.float32(-0.0) if a32 == 0 else a32)
            khi = range_key(np.float32(0.0) if b32 == 0 else b32)
            kw = (khi - klo) & 0xFFFFFFFF
            lines.append(f"outside |= (uint32_t)(({{key}}({var(i)}) - 0x{klo:08X}u) > 0x{kw:08X}u);")
    return lines


def wrapper_context(spec):
    """Template values of the wrapper's hardening (``controller.{h,c}.j2``).

    Returns
    -------
    dict
        ``z_min``, ``z_max``, ``z_reject_lo``, ``z_reject_hi`` (C float
        literals, one per z entry, or one unused 0 when nz = 0),
        ``z_reject_widths``, ``z_range_lines`` (header comment lines),
        ``z_entry_tests``, ``z_next_tests``, ``u_range_tests`` (C lines of
        :func:`range_test` on ``z``, ``z_next``, ``u_raw``), ``uses_range_key``,
        ``status_flags`` ((NAME, value, meaning) rows), ``board_status_bits``,
        ``fault_reinit_steps``, ``has_certificate``, ``certificate_what`` and
        ``arg_z`` (the certificate monitor's z parameter).
    """
    zero = [c_float(0.0)]
    p = spec.prefix
    rlo, rhi = z_reject_bounds(spec)

    def tests(lo, hi, arr):
        lines = range_test(lo, hi, lambda i: f"{p}_bits({arr}[{i}])")
        return [line.replace("{key}", f"{p}_key") for line in lines]

    z_entry = tests(spec.z_min, spec.z_max, "z")
    z_next = tests(spec.z_min, spec.z_max, "z_next")
    u_tests = tests(spec.u_min, spec.u_max, "u_raw")
    lines = [f"  [{i}] {name}: [{c_float(lo)[:-1]}, {c_float(hi)[:-1]}]"
             for i, (name, lo, hi) in enumerate(zip(spec.z_names, spec.z_min, spec.z_max))]
    return dict(
        z_min=[c_float(v) for v in spec.z_min] or zero,
        z_max=[c_float(v) for v in spec.z_max] or zero,
        z_reject_lo=[c_float(v) for v in rlo] or zero,
        z_reject_hi=[c_float(v) for v in rhi] or zero,
        z_reject_widths=f"{Z_REJECT_WIDTHS:g}",
        z_entry_tests=z_entry, z_next_tests=z_next, u_range_tests=u_tests,
        uses_range_key=any(f"{p}_key(" in line for line in z_entry + u_tests),
        z_range_lines=[_comment_safe(line) for line in lines] or ["  (no internal state)"],
        status_flags=STATUS_FLAGS, board_status_bits=BOARD_STATUS_BITS,
        fault_reinit_steps=FAULT_REINIT_STEPS,
        has_certificate=spec.certificate is not None,
        certificate_what=_comment_safe(spec.certificate_what),
        arg_z=(f"const float z[{spec.prefix.upper()}_NZ]" if spec.nz > 0 else
               f"const float *z /* {spec.prefix.upper()}_NZ == 0: not read, may be NULL */"))


def certificate_manifest(spec):
    """The certificate monitor as stated in ``manifest.json`` (key ``certificate``), or None."""
    if spec.certificate is None:
        return None
    bit = dict((name, value) for name, value, _ in STATUS_FLAGS)["OUTSIDE_CERTIFICATE"]
    return dict(function=f"{spec.prefix}_certificate", signature=f"float {spec.prefix}_certificate(x, r, z)",
                what=spec.certificate_what, status_bit=bit,
                rule="the step evaluates the margin at its own (x, r, z) after the input checks and sets "
                     "OUTSIDE_CERTIFICATE when it is negative or not finite; u is not changed")


def wrapper_manifest(spec):
    """The wrapper's hardening as stated in ``manifest.json`` (key ``wrapper``)."""
    return dict(
        status_flags={name: value for name, value, _ in STATUS_FLAGS},
        board_status_bits=list(BOARD_STATUS_BITS),
        fault_reinit_steps=FAULT_REINIT_STEPS, z_reject_widths=Z_REJECT_WIDTHS,
        z_min=[float(v) for v in spec.z_min], z_max=[float(v) for v in spec.z_max],
        u_min=[float(v) for v in spec.u_min], u_max=[float(v) for v in spec.u_max],
        recovery=(f"z outside [z_min, z_max] or NaN/Inf on entry: FAULT | Z_INVALID | Z_REINIT, u = u_safe, "
                  f"z = z0 at once; z_next beyond the range by more than {Z_REJECT_WIDTHS:g} x its width: "
                  "FAULT | Z_REJECTED, z kept; by less: limited to the range and stored (Z_LIMITED); "
                  f"{FAULT_REINIT_STEPS} consecutive FAULT steps: z = z0 (Z_REINIT)"))


def _comment_safe(text):
    return str(text).encode("ascii", "backslashreplace").decode("ascii").replace("*/", "* /").replace("/*", "/ *")


def digest(spec, extra):
    """sha256 hex digest of the spec and of the generator configuration.

    Parameters
    ----------
    spec : LawSpec
    extra : iterable of bytes
        Generator configuration: CasADi version and options, template
        texts, compiler flags. Everything that changes a generated byte.
    """
    h = hashlib.sha256()
    for part in list(spec.digest_parts()) + list(extra):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()
