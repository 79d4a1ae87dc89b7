"""Our own fixed-cost float32 math for the generated step, and the gate that keeps libm out.

The step runs on a Cortex-M4F, whose FPU does single-precision add, mul,
div and sqrt in hardware and nothing else. newlib's ``sinf``/``cosf`` cost
~130 cycles each (more past pi/4, through ``__ieee754_rem_pio2f``),
``powf`` ~420, ``fminf``/``fmaxf`` ~55 (TOOLCHAIN-FACTS.md). The law file
written by :mod:`codegen.casadi_c` therefore calls none of them: it uses
the C functions of this module, pasted into the file as ``static inline``
helpers (so ``c/`` is self-contained), without loops or tables, and
without branches but for the sincos quadrant swap (a 3-instruction forward
branch gcc prefers to an IT block), so a step costs the same on every call
to within a few cycles.

``sincos(x)`` -- both at once, once per distinct angle of the step
    Reduction to ``r = x - k pi/2``, ``|r| <= pi/4 (1 + 2^-22)``, with
    ``k`` the nearest integer to ``x 2/pi`` taken from the low mantissa bits
    of ``x 2/pi + 1.5 2^23`` (no float-to-int conversion, so no undefined
    behaviour for any finite ``x``), and a four-part Cody-Waite split of
    pi/2 (:data:`PIO2_PARTS`: 8, 11, 11 and 24 significant bits, so
    ``k C1``, ``k C2``, ``k C3`` are exact for ``|k| < 2^13`` and the split
    misses pi/2 by 8e-20). Polynomials on ``[-pi/4, pi/4]``: the minimax
    coefficients of the Cephes library's ``sinf.c``/``cosf.c`` (S. L.
    Moshier, Cephes Math Library 2.2), degree 7 for sin, 8 for cos, in
    Horner form. The quadrant is applied by selects (``k & 1`` swaps sin
    and cos and negates the new cos, ``k & 2`` negates both). Cost: 58
    instructions, 12 of them constant loads, 28 FPU operations; 66 cycles
    for one angle in a law on the model of codegen/cycles.py (``make
    bench`` measures it). The constants are a parameter (``<fn>_k``): a law
    with several angles reads them once for all (codegen.casadi_c prints
    its sincos calls as one block), so each further angle costs the 28
    operations and the quadrant selects, not the 12 loads.
    (A trial with a 128-entry sin/cos table and degree-3/4 polynomials
    would save ~25 cycles but measured 3.8 ulp on [0, 2 pi]: the rounded
    table entries cancel against the polynomial term.) Domain of the
    accuracy statement: ``|x| <= SINCOS_DOMAIN`` (512 rad, 81 turns: every joint
    angle, desired angle and their sums); bound there
    :data:`SINCOS_MAX_ULP` (ulp of the exact value, measured on every
    float32 of the domain; tests/test_fastmath.py re-checks a subset and
    the floats next to the multiples of pi/2). Beyond the domain the error
    grows slowly with ``|x|`` (2.3 ulp at 4096 rad); past ``|x 2/pi| =
    2^22`` (6.6e6 rad, a sensor fault, not an angle) the result means
    nothing, but the code stays defined (no float-to-int conversion).

``tan(x) = sin x / cos x`` from the same sincos, one VDIV (bound
    :data:`TAN_MAX_ULP`, same domain).

``rcbrt(x) = x^(-1/3)`` for the powers with exponent k/3 (the barrier law's
    ``sigma^(+-1/p)`` with p = 3)
    Initial guess from the bit pattern (``0x54a2fa8c - bits(x)/3``, at most
    3.9 % off), then three Newton steps, the first two as ``y <- y (4/3 -
    (x/3) y^3)``, the last as ``y + y (1 - x y^3)/3`` (fewer roundings);
    multiplies only. Scaling ``x`` by 8 adds exactly ``3 2^23`` to
    its bits, halves the guess exactly and leaves every Newton step
    scaled by a power of two, so the error pattern of ``[1, 8)`` repeats in
    every binade triple: the exhaustive check of ``[1, 8)`` in the tests
    covers every normal ``x`` whose ``y^3`` does not leave the normal
    range (``x`` in ``[2^-125, 2^125]``). Bound :data:`RCBRT_MAX_ULP`.
    ``cbrt(x)``: ``c = x y^2``, then one Newton step ``c + (x - c^3) y^2/3``
    (bound :data:`CBRT_MAX_ULP`). casadi_c writes ``x^(k/3)`` from these:
    ``cbrt^k`` times integer powers of x. ``x = 0`` gives 0 for k > 0;
    ``x < 0`` gives NaN (as ``powf``), by a select.

``powc(x, c)`` -- ``x^c`` for any other exponent known at design time
    ``x = 2^e f``, ``f`` in ``[sqrt(1/2), sqrt(2))`` from the bits; ``log2 f``
    by the atanh series in ``s = (f - 1)/(f + 1)`` (one VDIV, :data:`LOG2_COEFFS`);
    ``c log2 x`` as ``c_hi e + (c_lo e + c log2 f)`` with ``c_hi e`` exact
    (:func:`pow_exponent_split`), split into ``n + r``, ``|r| <= 1/2``; ``2^r``
    by its Taylor polynomial (:data:`EXP2_COEFFS`); ``2^n`` into the exponent
    field in two steps so overflow gives inf and underflow 0. Bound
    ``POW_MAX_ULP_BASE + POW_MAX_ULP_PER_C |c|`` ulp for normal results
    (measured 1.4 ulp for c = +-1/3, 10 for c = 7.9: the rounding of
    ``c log2 f`` grows with c). About 40 FPU operations; 0 gives 0 (c > 0) or
    inf, subnormals count as 0, ``x < 0`` or NaN give NaN.

min/max are compare-selects ``(a > b) ? b : a`` written by casadi_c (the
M4 has no VMINNM/VMAXNM); a NaN in the first operand propagates (unlike
``fminf``), so the wrapper's finite test sees it.

IEEE-754 binary32 semantics are assumed (the generated-C contract):
no ``-ffast-math``/``-fassociative-math``, which would fold the
``+ 1.5 2^23`` shifter and the Cody-Waite steps. FMA contraction (gcc's
default outside ISO modes) only changes last bits; the build uses
``-ffp-contract=off`` on host and target alike.
"""

from __future__ import annotations

import math
import re

import numpy as np
from numpy import float32 as np_float32

from .cfloat import c_float

__all__ = ["PIO2_PARTS", "SIN_COEFFS", "COS_COEFFS", "SINCOS_DOMAIN", "SINCOS_MAX_ULP",
           "TAN_MAX_ULP", "RCBRT_MAX_ULP", "CBRT_MAX_ULP", "POW_MAX_ULP_BASE", "POW_MAX_ULP_PER_C",
           "LOG2_COEFFS", "EXP2_COEFFS", "pow_exponent_split", "HELPERS", "c_helpers",
           "LIBRARY_MATH", "library_math_symbols"]

#: pi/2 = C1 + C2 + C3 + C4 (+ 8.3e-20): C1..C3 with 8, 11, 11 significant
#: bits (k Ci exact for |k| < 2^13), C4 the float32 of the rest. Ours,
#: derived from pi/2 to 60 digits (the Cody-Waite construction).
PIO2_PARTS = (1.5703125, 4.837512969970703125e-4, 7.54953362047672271728515625e-8,
              2.5633440682570896e-12)
#: sin r = r + r z (S0 + z (S1 + z S2)), z = r^2, |r| <= pi/4: Cephes sinf.c
#: (S. L. Moshier), coefficients listed from z^1 upward.
SIN_COEFFS = (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)
#: cos r = 1 - z/2 + z^2 (C0 + z (C1 + z C2)): Cephes cosf.c, from z^2 upward.
COS_COEFFS = (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)
#: 1.5 2^23: x + SHIFTER - SHIFTER rounds x to an integer, and the low
#: mantissa bits of x + SHIFTER are that integer (for |x| < 2^22)
SHIFTER = 12582912.0
#: smallest normal and largest finite float32
FLT_MIN = float(np.finfo(np.float32).tiny)
FLT_MAX = float(np.finfo(np.float32).max)
#: |x| (rad) up to which SINCOS_MAX_ULP holds (ours: 81 turns, every joint
#: angle, desired angle and sum of them). Past it the rounding of the last
#: two reduction steps shows: 2.2 ulp at 1000 rad, 2.3 at 4096 (measured).
SINCOS_DOMAIN = 512.0
#: worst error of sin and cos on the domain, ulp of the exact value: 1.61
#: measured over every float32 in [0, 512] (sign symmetry is exact);
#: tests/test_fastmath.py re-checks it on a subset
SINCOS_MAX_ULP = 1.7
#: tan = s / c: measured 3.45 over every float32 in [0, 2 pi] (away from
#: the poles, where float32 of the exact tan is finite)
TAN_MAX_ULP = 3.5
#: worst error of rcbrt, measured over every float32 in [1, 8) (1.145),
#: which covers every normal x (see the module docstring)
RCBRT_MAX_ULP = 1.2
#: worst error of cbrt, same check (0.951)
CBRT_MAX_ULP = 1.0
#: error bound of powc, ulp: POW_MAX_ULP_BASE + POW_MAX_ULP_PER_C |c| (the
#: rounding of c log2 f grows with c); measured in tests/test_fastmath.py
POW_MAX_ULP_BASE = 1.5
POW_MAX_ULP_PER_C = 1.2

#: initial guess of rcbrt: bits(x^(-1/3)) ~ K - bits(x)/3 (the "magic
#: constant" construction of the fast inverse square root, for exponent
#: -1/3; this K is within 3.9 % over every x, measured in the tests)
RCBRT_MAGIC = 0x54A2FA8C
#: Newton steps of rcbrt: 3.9 % -> 4.5e-3 -> 6e-5 -> 1e-8 (quadratic), then rounding
RCBRT_NEWTON_STEPS = 3


#: the constants of one sincos, in the order of ``<fn>_k``'s ``kc`` array
SINCOS_CONSTANTS = (2.0 / math.pi, SHIFTER) + PIO2_PARTS + SIN_COEFFS + COS_COEFFS


def _sincos_c(fn, k):
    kc = ", ".join(k(v) for v in SINCOS_CONSTANTS)
    return f"""\
/* sin and cos of x together, fixed cost (no branch, no table, no libm).
 * k = nearest integer to x 2/pi, read from the low mantissa bits of
 * x 2/pi + 1.5 2^23 (exact for |x 2/pi| < 2^22); r = x - k pi/2 by a
 * four-part Cody-Waite split of pi/2; Cephes minimax polynomials on
 * [-pi/4, pi/4]; quadrant by selects. Max error {SINCOS_MAX_ULP:g} ulp for
 * |x| <= {SINCOS_DOMAIN:g} rad (codegen/fastmath.py). kc: the {len(SINCOS_CONSTANTS)} constants
 * (2/pi, 1.5 2^23, the parts of pi/2, the sin and the cos coefficients),
 * passed in so that a step with several angles reads them once. */
static inline void {fn}_k(float x, float *s, float *c, const float *kc)
{{
    const float shifter = kc[1]; /* 1.5 2^23: its ulp is 1 */
    const float kb = x * kc[0] + shifter;
    const float k = kb - shifter;
    uint32_t q;
    float r, z, sr, cr, s1, c1;
    memcpy(&q, &kb, sizeof q);
    r = x - k * kc[2];
    r = r - k * kc[3];
    r = r - k * kc[4];
    r = r - k * kc[5];
    z = r * r;
    sr = (((kc[8] * z + kc[7]) * z + kc[6]) * z) * r + r;
    cr = (((kc[11] * z + kc[10]) * z + kc[9]) * z) * z - {k(0.5)} * z + {k(1.0)};
    s1 = (q & 1u) ? cr : sr;
    c1 = (q & 1u) ? -sr : cr;
    *s = (q & 2u) ? -s1 : s1;
    *c = (q & 2u) ? -c1 : c1;
}}

/* {fn}_k with its constants */
static inline void {fn}(float x, float *s, float *c)
{{
    const float kc[{len(SINCOS_CONSTANTS)}] = {{ {kc} }};
    {fn}_k(x, s, c, kc);
}}
"""


def _rcbrt_c(fn, k):
    third, four_thirds = k(1.0 / 3.0), k(4.0 / 3.0)
    cheap = "\n".join(f"    y = y * ({four_thirds} - x3 * (y * y * y));"
                       for _ in range(RCBRT_NEWTON_STEPS - 1))
    return f"""\
/* x^(-1/3) for x = 0 or a normal x > 0 (NaN for x < 0, as powf), fixed cost:
 * a guess from the bit pattern, {RCBRT_NEWTON_STEPS - 1} Newton steps y (4 - x y^3)/3, and a
 * last one in the form y + y (1 - x y^3)/3 (multiplies only). Max error
 * {RCBRT_MAX_ULP:g} ulp (codegen/fastmath.py); x = 0 (or subnormal) gives FLT_MIN^(-1/3). */
static inline float {fn}(float x)
{{
    const float xs = (x > {k(FLT_MIN)}) ? x : {k(FLT_MIN)};  /* 0 and subnormals: FLT_MIN */
    const float x3 = xs * {third};
    uint32_t i;
    float y;
    memcpy(&i, &xs, sizeof i);
    i = 0x{RCBRT_MAGIC:08x}u - i / 3u;
    memcpy(&y, &i, sizeof y);
{cheap}
    y = y + y * (({k(1.0)} - xs * (y * y * y)) * {third});
    return (x >= {k(0.0)}) ? y : NAN;     /* x < 0 or NaN */
}}
"""


def _cbrt_c(fn, k):
    third = k(1.0 / 3.0)
    rcbrt = fn[: -len("cbrt")] + "rcbrt"
    return f"""\
/* x^(1/3) for x = 0 or a normal x > 0 (NaN for x < 0), fixed cost: c = x y^2
 * from y = x^(-1/3), then one Newton step c + (x - c^3) y^2 / 3 (1/c^2 ~ y^2).
 * Max error {CBRT_MAX_ULP:g} ulp (codegen/fastmath.py). */
static inline float {fn}(float x)
{{
    const float y = {rcbrt}(x);
    const float y2 = y * y;
    const float c = x * y2;
    return c + ((x - c * c * c) * y2) * {third};
}}
"""

#: log2(f) = 2/ln 2 atanh(s) = L1 s + L3 s^3 + ..., s = (f - 1)/(f + 1), |s| <= 0.1716
#: for f in [sqrt(1/2), sqrt(2)): the series coefficients 2/(k ln 2), k odd
#: (the s^11 term, 2e-9 s, is below float32 resolution and dropped)
LOG2_COEFFS = tuple(2.0 / (k * math.log(2.0)) for k in (1, 3, 5, 7, 9))
#: 2^r = 1 + E1 r + ... + E7 r^7, |r| <= 1/2: Taylor coefficients ln(2)^k / k!
#: (truncation 5e-9 relative)
EXP2_COEFFS = tuple(math.log(2.0) ** k / math.factorial(k) for k in range(1, 8))
#: significant bits of the high part of the exponent c (c_hi e is exact for |e| <= 2^8)
POW_C_HI_BITS = 15


def pow_exponent_split(c):
    """(c_hi, c_lo): c_hi = c rounded to POW_C_HI_BITS bits, c_lo = float32(c - c_hi)."""
    c32 = float(np_float32(c))
    if c32 == 0.0:
        return 0.0, 0.0
    e = math.floor(math.log2(abs(c32))) + 1 - POW_C_HI_BITS
    hi = round(c32 / 2.0 ** e) * 2.0 ** e
    return hi, float(np_float32(c - hi))


def _powc_c(fn, k):
    l1, l3, l5, l7, l9 = (k(v) for v in LOG2_COEFFS)
    e1, e2, e3, e4, e5, e6, e7 = (k(v) for v in EXP2_COEFFS)
    return f"""\
/* x^c for an exponent c known when the law was designed (c_hi + c_lo = c,
 * c_hi with {POW_C_HI_BITS} bits), x = 0 or a normal x > 0 (a subnormal counts as 0,
 * x < 0 gives NaN, as powf), fixed cost: x = 2^e f with f in [sqrt(1/2), sqrt(2)),
 * log2 f by the atanh series (one VDIV), c log2 x split into n + r with
 * |r| <= 1/2 keeping c_hi e exact, 2^r by its Taylor polynomial, 2^n put in
 * the exponent bits. Max error {POW_MAX_ULP_BASE:g} + {POW_MAX_ULP_PER_C:g} |c| ulp for
 * normal results (codegen/fastmath.py); overflow gives inf, underflow 0. */
static inline float {fn}(float x, float c, float c_hi, float c_lo)
{{
    uint32_t i, fb, big;
    int32_t e, n, nc;
    float f, t, s, s2, lf, ef, a, b, y, nf, r, p, q;
    memcpy(&i, &x, sizeof i);
    fb = i & 0x7fffffu;
    big = fb > 0x3504f3u;            /* f > sqrt(2): take f / 2 */
    e = (int32_t)((i >> 23) & 0xffu) - 127 + (int32_t)big;
    fb |= big ? 0x3f000000u : 0x3f800000u;
    memcpy(&f, &fb, sizeof f);
    t = f - {k(1.0)};
    s = t / (t + {k(2.0)});
    s2 = s * s;
    lf = s * ({l1} + s2 * ({l3} + s2 * ({l5} + s2 * ({l7} + s2 * {l9}))));
    ef = (float)e;
    a = c_hi * ef;                   /* exact */
    b = c_lo * ef + c * lf;
    y = a + b;
    y = (y < {k(160.0)}) ? y : {k(160.0)};      /* NaN ends at -160: no undefined */
    y = (y > {k(-160.0)}) ? y : {k(-160.0)};    /* float-to-int conversion below */
    nf = (y + {k(SHIFTER)}) - {k(SHIFTER)};
    r = (a - nf) + b;
    r = (r < {k(1.0)}) ? r : {k(1.0)};          /* |r| <= 1/2 unless y was clamped */
    r = (r > {k(-1.0)}) ? r : {k(-1.0)};
    p = {k(1.0)} + r * ({e1} + r * ({e2} + r * ({e3} + r * ({e4} + r * ({e5} + r * ({e6} + r * {e7}))))));
    n = (int32_t)nf;
    nc = (n < 127) ? n : 127;        /* p 2^n = (p 2^nc) 2^(n - nc): the first stays */
    nc = (nc > -125) ? nc : -125;    /* normal, the second overflows or underflows */
    memcpy(&i, &p, sizeof i);        /* as 2^n would */
    i = (uint32_t)((int32_t)i + nc * 8388608);
    memcpy(&p, &i, sizeof p);
    i = (uint32_t)(n - nc + 127) << 23;
    memcpy(&q, &i, sizeof q);
    p = p * q;
    p = (x < {k(FLT_MIN)}) ? (c > {k(0.0)} ? {k(0.0)} : INFINITY) : p;
    p = (x > {k(FLT_MAX)}) ? (c > {k(0.0)} ? INFINITY : {k(0.0)}) : p;
    return (x >= {k(0.0)}) ? p : NAN;      /* x < 0 or NaN */
}}
"""


#: helper name -> (C writer, what it computes); casadi_c pastes the ones a law uses
HELPERS = {
    "sincos": (_sincos_c, "sin and cos of one angle"),
    "rcbrt": (_rcbrt_c, "x^(-1/3), for the powers x^(k/3)"),
    "cbrt": (_cbrt_c, "x^(1/3), for the powers x^(k/3)"),
    "powc": (_powc_c, "x^c for any other design-time exponent c"),
}
#: helpers that call another one (pasted after it)
_NEEDS = {"cbrt": ("rcbrt",)}


def c_helpers(prefix, names, constant=c_float):
    """C source of the helpers ``names`` (keys of :data:`HELPERS`), static inline.

    Parameters
    ----------
    prefix : str
        Function name prefix, e.g. ``"arm2pd_law"`` gives ``arm2pd_law_sincos``.
    names : iterable of str
    constant : callable
        ``float -> str``, the C expression of a float constant: a literal
        (default) or an entry of the caller's constant table.

    Returns
    -------
    str
        C text; needs ``<math.h>`` (for ``NAN``), ``<stdint.h>`` and
        ``<string.h>`` included before it.
    """
    wanted = set(names)
    for name in list(wanted):
        wanted.update(_NEEDS.get(name, ()))
    out = []
    for name in sorted(wanted, key=lambda n: (n in _NEEDS, n)):
        if name not in HELPERS:
            raise KeyError(f"no fixed-cost helper {name!r}; have {sorted(HELPERS)}")
        out.append(HELPERS[name][0](f"{prefix}_{name}", constant))
    return "\n".join(out)


# ---------------------------------------------------------------------------
# The gate: no library math in the firmware
# ---------------------------------------------------------------------------

#: float libm entry points the step must not call (each has a fixed-cost
#: form above, or is one instruction: sqrtf is VSQRT, fabsf VABS)
LIBRARY_MATH = frozenset(
    "sinf cosf tanf sincosf powf cbrtf fminf fmaxf sqrtf fabsf expf exp2f logf "
    "log2f atan2f atanf asinf acosf tanhf sinhf coshf hypotf fmodf".split())
#: newlib's internals of the float functions: range reduction, kernels, errno helpers
_LIBRARY_INTERNALS = re.compile(r"(?:__ieee754_|__kernel_|__math_)\w+|\w*rem_pio2\w*|__sincosf_\w+|__inv_pio4")


def library_math_symbols(names):
    """The float math library symbols among ``names``.

    Parameters
    ----------
    names : iterable of str
        Symbol names of an object or ELF (``codegen.build.elf_symbols``).

    Returns
    -------
    list of str
        Sorted: float libm functions (:data:`LIBRARY_MATH`) and newlib's
        internals behind them (``__ieee754_rem_pio2f``, ``__kernel_sinf``,
        ``__math_invalidf``, ...).
    """
    return sorted(n for n in set(names) if n in LIBRARY_MATH or _LIBRARY_INTERNALS.fullmatch(n))

