"""A per-sample bound on the rounding error of the generated float32 step (issue 19 item 5).

The per-step check (:func:`verify.checks.per_step.per_step_comparison`) feeds
identical (x, r, z) to the generated C step and to the law's independent
double-precision numpy step. They may differ by what the two roundings
allow and no more; :func:`step_error_bound` says how much that is at each
sample, for each output u_i, from the step's own expression graph:

    |u_C - u_exact| + |u_numpy - u_exact| <= bound[k, i]

with u_exact the step in exact arithmetic on the law's (double) constants
and the sample's (double) inputs.

The float32 part
----------------
A running error analysis (N. J. Higham, *Accuracy and Stability of
Numerical Algorithms*, 2nd ed., SIAM 2002, section 3.3, running error
bounds) of the graph the C printer prints: :func:`codegen.casadi_c.law_function`
(the same function :func:`codegen.emit` prints, with the certificate margin
fused when the law has one, so the same angles take their sincos from the
sum formulas) lowered by :func:`codegen.casadi_c.lower`: ``x / c`` is
``x * (1/c)`` with ``1/c`` a constant, integer powers repeated squaring,
sin/cos of one angle one call of :mod:`codegen.fastmath`'s sincos and of a
sum ``a +- b`` the products and sums of the sum formulas, powers ``x^(k/3)``
the fixed-cost cube roots, other design-time exponents ``powc``, min/max
compare-selects. Every node carries, over all samples at once (numpy,
double), its value v computed in double along the same graph, a bound d on
``|v - exact|`` (below) and a bound e on ``|v_32 - exact|``, v_32 being the
float32 value the C computes. With ``M = |v| + d >= |exact|``:

- an input: ``e = |fl32(x) - x|`` (the C reads float32; computed exactly);
- a constant c: ``e = |fl32(c) - c| + d_c`` (the printed literal; exact);
- ``+``, ``-``: propagated ``p = e_a + e_b``; ``*``: ``p = e_a M_b + M_a e_b +
  e_a e_b``; ``/``: ``p = (e_a + M_a e_b / L_b) / (L_b - e_b)`` with
  ``L_b = |v_b| - d_b`` (inf where ``L_b <= e_b``: the denominator may be 0);
  each then rounds: ``e = p + u (M + p) + eta`` (``|fl(t) - t| <= u |t|``,
  Higham Thm 2.2, and ``|t| <= M + p``; ``eta`` for results below the normal
  range, :data:`~verify.checks.tolerances.UNDERFLOW_ABS_F32`);
- negation, ``fabsf``: ``e = e_a`` (exact);
- ``sqrtf`` (correctly rounded): ``p = min(sqrt(e_a), e_a / (sqrt(lo) +
  sqrt(lo - e_a)))`` with ``lo = v_a - d_a`` (the mean value theorem on the
  interval of the exact and the float32 argument; the first is sqrt's
  Hoelder bound), then rounded as above;
- cube root, ``x^(-1/3)``, ``powc``: ``p = e_a`` times the largest |f'| over
  the interval the exact and float32 arguments lie in (Hoelder bounds
  ``e_a^(1/3)``, ``e_a^c`` for 0 < c < 1 where the interval reaches 0), plus
  the helper's own bound in ulp (:data:`codegen.fastmath.CBRT_MAX_ULP`,
  ``RCBRT_MAX_ULP``, ``POW_MAX_ULP_BASE + POW_MAX_ULP_PER_C |c|``, measured
  against the exact power of the float32 argument) times ``2^-23 (M + p)``
  (:data:`~verify.checks.tolerances.ULP_REL_F32`);
- sin, cos: ``min(e_a, 2) + SINCOS_ABS_F32`` (sin and cos are 1-Lipschitz and
  within [-1, 1]; :data:`~verify.checks.tolerances.SINCOS_ABS_F32` is our sincos's
  measured absolute error on its domain, ``|x| <= SINCOS_DOMAIN``; beyond it
  no bound is claimed: inf);
- min, max: ``max(e_a, e_b)`` (both are 1-Lipschitz in the max norm, so a
  flipped comparison costs nothing more: if the C takes a_32 where the exact
  takes b, then ``b < a`` and ``a_32 <= b_32``, so ``|a_32 - b| <= max(e_a, e_b)``);
- comparisons, not, and, or: 0/1 values; e = 1 where the result may flip,
  i.e. where the operands are within their error bounds of each other
  (``|v_a - v_b| <= e_a + e_b + d_a + d_b``) or an operand's zero-ness is
  not decided; ``sign`` the same with 2;
- ``cond ? x : 0`` (CasADi's if_else_zero): ``e_x`` on the taken branch;
  where the condition may flip ``M_x + e_x``; a select ``c ? x : y``
  (``ifz(c, x) + ifz(!c, y)``) ``max(e_x, e_y)``, and where c may flip
  ``max(e_x, e_y) + |v_x - v_y| + d_x + d_y``.

The wrapper then clips u to the limits it holds in float32; clipping is
1-Lipschitz, and the two limits differ from the numpy step's double ones by
``|fl32(lim) - lim|`` (added).

The double part (a stand-in)
----------------------------
The numpy step is an independent implementation (Pinocchio's M, C, g, the
paper's equations), whose own operation order we do not walk. Its error
against u_exact is stood in for by the same running analysis in double on
the same graph, d above: ``u = 2^-53`` with ``|fl(t) - t| <= u |fl(t)|``
(Higham (2.5)) on the double value v we computed, double libm sin/cos/cbrt/
pow within :data:`~verify.checks.tolerances.LIBM_ULP_F64` ulp, folded constants
within :data:`~verify.checks.tolerances.CONST_FOLD_ROUNDINGS_F64` double roundings
of the law's constants. It is ~1e-9 of the float32 part: a stand-in, not a
proof about the numpy code.

Cost: a few numpy operations per node over chunks of
:data:`CHUNK_SAMPLES` samples, node arrays freed after their last use.
"""

from __future__ import annotations

import numpy as np

from codegen import casadi_c, fastmath
from codegen import spec as spec_mod
from . import tolerances as tol

__all__ = ["step_error_bound", "ratio_figures"]

#: samples per pass of the graph walk (ours: 4096 keeps a node's four arrays
#: in ~100 KB and the Python cost per node small against the arithmetic)
CHUNK_SAMPLES = 4096
#: prefix handed to codegen.spec.law_spec (the printed names do not change the graph)
_PREFIX = "stepbound"


def _libm64():
    """Relative error of a double libm result: LIBM_ULP_F64 ulp, 1 ulp of a double y <= 2^-52 |y|."""
    return tol.LIBM_ULP_F64 * 2.0 * tol.UNIT_ROUNDOFF_F64


def _f32_rounding(v):
    """|fl32(v) - v|, exactly (Sterbenz: the two doubles are within a factor 2)."""
    with np.errstate(over="ignore"):
        w = np.asarray(v, dtype=np.float64)
        return np.abs(w.astype(np.float32).astype(np.float64) - w)


class _Node:
    """Value v (double), bounds d (double vs exact) and e (float32 vs exact), m = |v| + d >= |exact|."""

    __slots__ = ("v", "d", "e", "m")

    def __init__(self, v, d, e, m=None):
        self.v, self.d, self.e = v, d, e
        self.m = np.abs(v) + d if m is None else m


def _rounded(v, pd, p32):
    """The node of a rounded operation: double value v, propagated bounds pd (double) and p32 (float32).

    ``d = pd + u64 |v| + eta64`` (``|fl(t) - t| <= u |fl(t)|``, v being the
    double result), ``e = p32 + u32 (m + p32) + eta32`` (``|t| <= |exact| +
    p32 <= m + p32`` for the float32 operation's exact result t).
    """
    av = np.abs(v)
    t = av * tol.UNIT_ROUNDOFF_F64
    t += tol.UNDERFLOW_ABS_F64
    d = pd + t
    m = av
    m += d
    t = m + p32
    t *= tol.UNIT_ROUNDOFF_F32
    t += tol.UNDERFLOW_ABS_F32
    e = p32 + t
    return _Node(v, d, e, m)


def _truth_flip(n):
    """(flip_d, flip_e): where the zero-ness of n may differ, double vs exact and float32 vs exact."""
    av = np.abs(n.v)
    fd = (n.d > 0) & (av <= 2.0 * n.d)
    fe = (n.e > 0) & (av <= n.d + n.e)
    return fd, fe


def _is_select(g, a, b):
    """(c, x, y) if a + b is ``ifz(c, x) + ifz(not c, y)`` (CasADi's if_else), else None."""
    if g.op(a) != "ifz" or g.op(b) != "ifz":
        return None
    ca_, x = g.args(a)
    cb, y = g.args(b)
    if g.op(cb) == "not" and g.args(cb)[0] == ca_:
        return ca_, x, y
    if g.op(ca_) == "not" and g.args(ca_)[0] == cb:
        return cb, y, x
    return None


def _power_prop(err, lo, hi, c):
    """Bound on |f(t1) - f(t2)| for f(t) = t^c, t1, t2 in [lo, hi], |t1 - t2| <= err (lo >= 0)."""
    with np.errstate(all="ignore"):
        if c >= 1.0:
            return err * c * np.power(hi, c - 1.0)
        slope = np.where(lo > 0, err * abs(c) * np.power(np.where(lo > 0, lo, 1.0), c - 1.0), np.inf)
        if 0.0 < c < 1.0:
            return np.minimum(slope, np.power(err, c))   # Hoelder: |t1^c - t2^c| <= |t1 - t2|^c
        return slope


def _helper(op, value):
    """(exponent c, own error in ulp of the exact value) of a fixed-cost power helper."""
    if op == "cbrt":
        return 1.0 / 3.0, fastmath.CBRT_MAX_ULP
    if op == "rcbrt":
        return -1.0 / 3.0, fastmath.RCBRT_MAX_ULP
    return float(value), fastmath.POW_MAX_ULP_BASE + fastmath.POW_MAX_ULP_PER_C * abs(float(value))


def _eval(g, i, nodes, inputs):
    op, args, value = g.nodes[i]
    if op == "const":
        v = np.float64(value)
        d = tol.CONST_FOLD_ROUNDINGS_F64 * tol.UNIT_ROUNDOFF_F64 * abs(v)
        return _Node(v, d, _f32_rounding(v) + d)
    if op == "in":
        v = inputs[value[0]][:, value[1]]
        return _Node(v, 0.0, _f32_rounding(v))
    a = [nodes[j] for j in args]
    if op in ("add", "sub"):
        sel = _is_select(g, *args) if op == "add" else None
        if sel is not None:
            c, x, y = (nodes[j] for j in sel)
            fd, fe = _truth_flip(c)
            v = np.where(c.v != 0, x.v, y.v)
            gap = np.abs(x.v - y.v) + x.d + y.d
            d = np.where(fd, np.maximum(x.d, y.d) + gap, np.where(c.v != 0, x.d, y.d))
            e = np.where(fe, np.maximum(x.e, y.e) + gap,
                         np.where(fd, np.maximum(x.e, y.e), np.where(c.v != 0, x.e, y.e)))
            return _Node(v, d, e)
        v = a[0].v + a[1].v if op == "add" else a[0].v - a[1].v
        return _rounded(v, a[0].d + a[1].d, a[0].e + a[1].e)
    if op == "mul":                                      # |x^ y^ - x y| <= e_x (m_y + e_y) + m_x e_y
        x, y = a
        pe = x.e * (y.m + y.e)
        pe += x.m * y.e
        pd = x.d * (y.m + y.d)
        pd += x.m * y.d
        return _rounded(x.v * y.v, pd, pe)
    if op == "div":
        x, y = a
        mx = x.m
        ay = np.abs(y.v)
        low = ay - y.d                                   # <= |exact denominator|
        with np.errstate(all="ignore"):
            v = x.v / y.v
            pd = np.where(low > 0, x.d / ay + mx * y.d / (low * ay), np.inf)
            den = low - y.e                              # <= |float32 denominator|
            pe = np.where((low > 0) & (den > 0), (x.e + mx * y.e / low) / den, np.inf)
        return _rounded(v, pd, pe)
    if op in ("neg", "abs"):
        (x,) = a
        return _Node(-x.v if op == "neg" else np.abs(x.v), x.d, x.e)
    if op == "sqrt":
        (x,) = a
        with np.errstate(all="ignore"):
            v = np.sqrt(x.v)
            lo = np.maximum(x.v - x.d, 0.0)
            pd = np.minimum(np.sqrt(x.d), x.d / (np.sqrt(lo) + np.sqrt(np.maximum(x.v, 0.0))))
            pe = np.minimum(np.sqrt(x.e), x.e / (np.sqrt(lo) + np.sqrt(np.maximum(lo - x.e, 0.0))))
        pd = np.where(x.d > 0, pd, 0.0)
        pe = np.where(x.e > 0, pe, 0.0)
        return _rounded(v, pd, pe)
    if op in ("cbrt", "rcbrt", "powc"):
        (x,) = a
        c, ulps = _helper(op, value)
        with np.errstate(all="ignore"):
            v = np.cbrt(x.v) if op == "cbrt" else 1.0 / np.cbrt(x.v) if op == "rcbrt" else np.power(x.v, c)
            lo_d, hi_d = np.maximum(x.v - x.d, 0.0), x.v + x.d
            lo_e, hi_e = np.maximum(x.v - x.d - x.e, 0.0), x.v + x.d + x.e
            pd = np.where(x.d > 0, _power_prop(x.d, lo_d, hi_d, c), 0.0)
            pe = np.where(x.e > 0, _power_prop(x.e, lo_e, hi_e, c), 0.0)
            av = np.abs(v)
            d = pd + _libm64() * av + tol.UNDERFLOW_ABS_F64
            e = pe + ulps * tol.ULP_REL_F32 * (av + d + pe) + tol.UNDERFLOW_ABS_F32
        return _Node(v, d, e)
    if op in ("sin_of", "cos_of"):
        (x,) = a
        v = np.sin(x.v) if op == "sin_of" else np.cos(x.v)
        d = np.minimum(x.d, 2.0) + _libm64() * np.abs(v) + tol.UNDERFLOW_ABS_F64
        inside = np.abs(x.v) + x.d + x.e <= fastmath.SINCOS_DOMAIN
        e = np.minimum(x.e, 2.0) + np.where(inside, tol.SINCOS_ABS_F32, np.inf)
        return _Node(v, d, e)
    if op in ("min", "max"):
        x, y = a
        v = np.minimum(x.v, y.v) if op == "min" else np.maximum(x.v, y.v)
        return _Node(v, np.maximum(x.d, y.d), np.maximum(x.e, y.e))
    if op in ("lt", "le", "eq", "ne"):
        x, y = a
        v = {"lt": np.less, "le": np.less_equal, "eq": np.equal, "ne": np.not_equal}[op](x.v, y.v)
        gap = np.abs(x.v - y.v)
        fd = (x.d + y.d > 0) & (gap <= 2.0 * (x.d + y.d))
        fe = (x.e + y.e > 0) & (gap <= x.e + y.e + x.d + y.d)
        return _Node(v.astype(np.float64), fd.astype(np.float64), fe.astype(np.float64))
    if op in ("not", "and", "or"):
        flips = [_truth_flip(n) for n in a]
        fd = np.logical_or.reduce([f[0] for f in flips]) if len(a) > 1 else flips[0][0]
        fe = np.logical_or.reduce([f[1] for f in flips]) if len(a) > 1 else flips[0][1]
        t = [n.v != 0 for n in a]
        v = ~t[0] if op == "not" else (t[0] & t[1]) if op == "and" else (t[0] | t[1])
        return _Node(v.astype(np.float64), fd.astype(np.float64), fe.astype(np.float64))
    if op == "ifz":
        c, x = a
        fd, fe = _truth_flip(c)
        taken = c.v != 0
        mx = x.m
        v = np.where(taken, x.v, 0.0)
        d = np.where(fd, mx + x.d, np.where(taken, x.d, 0.0))
        e = np.where(fe, mx + x.e, np.where(fd | taken, x.e, 0.0))
        return _Node(v, d, e)
    if op == "sign":
        (x,) = a
        fd, fe = _truth_flip(x)
        return _Node(np.sign(x.v), 2.0 * fd, 2.0 * fe)
    raise ValueError(f"verify.checks.step_bound: no error model for the printed node {op!r}"
                     + (f" ({value})" if op == "call" else "") + ": the per-step bound cannot be formed")


def step_error_bound(law, X, R, Z):
    """Per-sample, per-output bound on ``|u_C - u_exact| + |u_numpy - u_exact|``.

    Parameters
    ----------
    law : synth.law.Law
        The law whose generated C and numpy step are compared (its CasADi
        step, limits and certificate: the graph :func:`codegen.emit` prints).
    X, R, Z : array_like
        The samples, one row each, ``(n, nx)``, ``(n, nr)``, ``(n, nz)``, in
        double: the (x, r, z) fed to both steps (the C reads them rounded to
        float32, which the bound includes).

    Returns
    -------
    numpy.ndarray
        ``(n, nu)``: the float32 running error bound of the printed graph
        (module docstring), plus the double stand-in for the numpy step's
        own error, plus the rounding of the saturation limits to float32.
        inf where no bound is claimed (a denominator within its error of
        zero, an angle beyond the sincos domain, a non-finite input).

    Raises
    ------
    ValueError
        The printed step has a node with no error model here (a libm call).
    """
    spec = spec_mod.law_spec(law, _PREFIX)
    low = casadi_c.lower(casadi_c.law_function(spec))
    g = low.graph
    nu = spec.nu
    X, R, Z = (np.asarray(a, dtype=np.float64).reshape(len(a), -1) if len(a) else
               np.zeros((0, m)) for a, m in ((X, spec.nx), (R, spec.nr), (Z, spec.nz)))
    n = len(X)
    roots = [low.outputs[(0, k)] for k in range(nu)]
    order = casadi_c._live(g, roots)            # ids are topological: operands first
    uses = {i: set(g.args(i)) | set(_is_select(g, *g.args(i)) or ()) if g.op(i) == "add" else set(g.args(i))
            for i in order}                       # a select reads its condition and branches too
    last = {}
    for pos, i in enumerate(order):
        for j in uses[i]:
            last[j] = pos
    keep = set(roots)
    lim = np.maximum(_f32_rounding(np.asarray(law.u_min, dtype=float).reshape(nu)),
                     _f32_rounding(np.asarray(law.u_max, dtype=float).reshape(nu)))
    lim = np.where(np.isfinite(lim), lim, 0.0)   # an infinite limit is FLT_MAX in C: never reached
    out = np.empty((n, nu))
    with np.errstate(all="ignore"):
        for s in range(0, n, CHUNK_SAMPLES):
            inputs = (X[s:s + CHUNK_SAMPLES], R[s:s + CHUNK_SAMPLES], Z[s:s + CHUNK_SAMPLES])
            m = len(inputs[0])
            nodes = {}
            for pos, i in enumerate(order):
                nodes[i] = _eval(g, i, nodes, inputs)
                for j in uses[i]:
                    if last[j] == pos and j not in keep:
                        del nodes[j]
            for k, r in enumerate(roots):
                b = np.broadcast_to(nodes[r].e + nodes[r].d, (m,))
                out[s:s + m, k] = b + lim[k]
    return np.where(np.isnan(out), np.inf, out)     # inf x 0 past a missing bound: still none


def ratio_figures(err, bound):
    """The per-step check's figures from measured errors and their bounds.

    Parameters
    ----------
    err : array_like
        ``(n, nu)`` measured ``|u_C - u_numpy|``.
    bound : array_like
        ``(n, nu)`` from :func:`step_error_bound`.

    Returns
    -------
    dict
        ``max_ratio`` (worst err / bound over samples and outputs),
        ``at_sample``, ``output`` (where), ``err_at_worst``, ``bound_at_worst``,
        ``median_bound``, ``max_bound``, ``unbounded`` (entries whose bound is
        not finite) and ``pass``: err <= bound at every entry and every bound
        finite.
    """
    err, bound = np.asarray(err, dtype=float), np.asarray(bound, dtype=float)
    if err.size == 0:
        return {"max_ratio": 0.0, "at_sample": None, "output": None, "err_at_worst": 0.0,
                "bound_at_worst": None, "median_bound": None, "max_bound": None, "unbounded": 0, "pass": True}
    with np.errstate(all="ignore"):
        ratio = np.where(err == 0, 0.0, err / bound)
    ratio = np.where(np.isnan(ratio), np.inf, ratio)
    k, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    finite = np.isfinite(bound)
    return {"max_ratio": float(ratio[k, i]), "at_sample": int(k), "output": int(i),
            "err_at_worst": float(err[k, i]), "bound_at_worst": float(bound[k, i]),
            "median_bound": float(np.median(bound)), "max_bound": float(bound.max()),
            "unbounded": int((~finite).sum()),
            "pass": bool(np.all(err <= bound) and finite.all())}
