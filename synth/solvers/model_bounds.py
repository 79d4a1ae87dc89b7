"""Bounding constants of a robot model over its joint range.

Seed 002 (Kelly & Salgado 1994), Property 2: positive constants k_M, k_C1,
k_C2, k_g with

1. ``||M(x) z - M(y) z|| <= k_M ||x - y|| ||z||``
2. ``||C(x, z) w - C(y, v) w|| <= k_C1 ||z - v|| ||w|| + k_C2 ||z|| ||x - y|| ||w||``
3. ``||C(x, y) z|| <= k_C1 ||y|| ||z||``
4. ``||g(x) - g(y)|| <= k_g ||x - y||``

The printed formulas are garbled in the seed; we use the standard ones
(Kelly, Santibanez & Loria, *Control of Robot Manipulators in Joint
Space*, Springer 2005, Properties 4.1-4.3), which the seed's surviving
text matches ("maxima of |dM_ij/dq_k|, of the Christoffel symbols and
their derivatives, of |dg_i/dq_j|, scaled by powers of n"):

* ``k_M  = n^2 max_{i,j,k,q} |dM_ij/dq_k|``
* ``k_C1 = n^2 max_{i,j,k,q} |c_ijk(q)|``, Christoffel symbols
  ``c_ijk = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k)``
* ``k_C2 = n^3 max_{i,j,k,l,q} |dc_ijk/dq_l|``
* ``k_g  = n max_{i,j,q} |dg_i/dq_j|``

Method: every entry is an explicit CasADi expression of q (derivatives by
automatic differentiation of the symbolic CRBA/RNEA).

*Certified* (the constants the designs use): an interval evaluator over the
CasADi SX graph (:class:`IntervalProgram`: +, -, x, /, neg, sq, twice,
sqrt, fabs, sin, cos, each result rounded outward by one ulp, two for sin,
cos and sqrt, whose libm results are within one ulp) bounds every entry on a
sub-box of the joint box; a branch and bound (:func:`certified_sup_abs`)
splits the sub-boxes whose bound exceeds the best value seen at a point
(sample) by more than :data:`CERT_TIGHT_REL`, within a budget, and returns
the largest bound of all sub-boxes: an upper bound of the supremum over the
whole box, whatever the budget (a small budget only makes it looser). The
eigenvalue range of M the same way, per sub-box by Weyl's inequality on the
interval matrix ``[M_c - R, M_c + R]``: ``lambda(M) in lambda(M_c) +- ||R||_2``
(:func:`certified_eig_range`).

*Sampled* (kept as the tightness check, ``ModelBounds.sampled``): the
maximum of the same entries over (a) a grid (full tensor grid for n <= 3,
seeded random samples beyond), then (b) local maximization (SciPy L-BFGS-B
with the CasADi gradient) from the best grid points; a lower estimate of
the supremum. ``certified >= sampled`` always; their ratio is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from plants.model import configuration_box


BOUND_NAMES = ("k_M", "k_C1", "k_C2", "k_g", "m_min", "m_max")


@dataclass(frozen=True)
class ModelBounds:
    """Property-2 constants of a plant and the mass-matrix eigenvalue range.

    The fields are the certified bounds (upper bounds of k_M, k_C1, k_C2,
    k_g, m_max over the joint box, a lower bound of m_min); ``sampled``
    holds the same figures as sampled maxima (minimum for m_min), the
    tightness check. ``eig_certified`` is False when the interval bound of
    lambda_min(M) found no positive value within the budget (6-joint arms
    with full-turn joints): m_min is then the sampled minimum (not a
    certificate), m_max the larger of the sampled and the interval one.
    """

    k_M: float
    k_C1: float
    k_C2: float
    k_g: float
    m_min: float  # <= min over q of lambda_min(M(q))
    m_max: float  # >= max over q of lambda_max(M(q))
    sampled: dict = field(default_factory=dict)
    boxes: dict = field(default_factory=dict)
    eig_certified: bool = True

    def summary(self) -> dict:
        out = {k: float(getattr(self, k)) for k in BOUND_NAMES}
        if self.sampled:
            out["sampled"] = {k: float(v) for k, v in self.sampled.items()}
            out["certified_over_sampled"] = {k: (float(getattr(self, k)) / v if v else float("nan"))
                                             for k, v in self.sampled.items()}
            out["boxes"] = dict(self.boxes)
            out["eig_certified"] = bool(self.eig_certified)
        return out


def _sup_abs(expr: ca.SX, q: ca.SX, lo, hi, *, grid: int, samples: int, rng) -> float:
    """max over q in [lo, hi] of max_i |expr_i(q)|."""
    n = q.shape[0]
    flat = ca.vec(expr)
    f = ca.Function("f", [q], [flat])
    if n <= 3:
        axes = [np.linspace(lo[i], hi[i], grid) for i in range(n)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
    else:
        pts = rng.uniform(lo, hi, size=(samples, n))
    vals = np.abs(np.array(f.map(pts.shape[0])(pts.T)))  # (m, npts)
    if vals.size == 0:
        return 0.0
    best = float(vals.max())
    # local refinement of the largest entries from their best grid points
    entry_max = vals.max(axis=1)
    for e in np.argsort(entry_max)[::-1][:4]:
        if entry_max[e] <= 0.0:
            continue
        x0 = pts[int(np.argmax(vals[e]))]
        fe = flat[int(e)]
        obj = ca.Function("o", [q], [-(fe * fe), ca.gradient(-(fe * fe), q)])
        res = minimize(lambda x: tuple(np.array(v, dtype=float).reshape(-1) if i else float(v)
                                       for i, v in enumerate(obj(x))),
                       x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                       options={"ftol": 1e-15, "gtol": 1e-12})
        best = max(best, float(np.sqrt(max(-res.fun, 0.0))))
    return best


#: sample points each eigenvalue extreme is refined from (ours: the 3 best; the extremes of the
#: trigonometric entries of M are few and wide)
EIG_STARTS = 3


def _eig_extreme(fM, fdM, starts, lo, hi, *, sign: float, start: float) -> float:
    """min (sign = +1) or max (sign = -1) over the box of the extreme eigenvalue of M(q).

    Local minimization of ``sign * lambda(q)`` from each start, with the
    gradient of a simple eigenvalue ``d lambda / dq_k = u' (dM/dq_k) u``
    (u its unit eigenvector); returns the best of the starting value and
    the refined ones.
    """
    n = len(lo)

    def objective(x):
        w, U = np.linalg.eigh(np.array(fM(x), dtype=float))
        i = 0 if sign > 0 else n - 1
        u = U[:, i]
        dM = np.array(fdM(x), dtype=float)  # (n*n, n), rows vec(M) column-major
        grad = dM.T @ np.outer(u, u).reshape(-1, order="F")
        return sign * w[i], sign * grad

    best = sign * start
    for x0 in starts:
        res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)),
                       options={"ftol": 1e-15, "gtol": 1e-12})
        best = min(best, float(res.fun))
    return float(sign * best)


# ----------------------------------------------------------------------------
# certified bounds: an interval evaluator over the CasADi SX graph

#: the branch and bound stops refining a bound once it is within this fraction
#: of the best value seen at a point (ours: the 2-link closed forms are then
#: matched to MODEL_REL_F64 = 1e-9 of verify.checks.tolerances)
CERT_TIGHT_REL = 1e-10
#: largest number of sub-boxes evaluated at once (memory: one array per graph node; ours)
CERT_MAX_BOXES = 20000
#: sub-boxes evaluated in all by one branch and bound (ours: enough to reach CERT_TIGHT_REL
#: on 2-3 joints; beyond, the bound is looser and still certified) ...
CERT_BOX_BUDGET = 60000
#: ... and at most this many (sub-box x graph instruction) evaluations, so that a large graph
#: (a 6-joint arm's Christoffel derivatives: ~2e4 instructions) stays well below a second (ours)
CERT_WORK_BUDGET = 2e7
#: the Frobenius bounds (model_bounds(norms="tight")) stop within this fraction of the best sum of squares
#: seen at a point, with this share of the budget: a looser bound is still certified, and each is
#: compared with the entrywise one (ours: the sum's interval shrinks only like the boxes' width, and the
#: 9-joint Panda's four branch and bounds took 94 s on the whole budget)
CERT_FRO_TIGHT_REL = 1e-2
CERT_FRO_BUDGET_SHARE = 0.25
#: the mean-value form (with the Jacobian's graph) is used up to this many joints in a group;
#: beyond, the boxes the budget allows are too wide for its O(width^2) to pay (ours)
CERT_MVF_MAX_DIMS = 3
#: the eigenvalue bounds stop refining within this fraction of the sampled extremes: Weyl's
#: radius term shrinks only linearly with the box, so a tighter target costs many boxes (ours)
CERT_EIG_TIGHT_REL = 1e-3
#: sub-boxes per joint of the first partition, by number of joints (ours: ~4000 sub-boxes at most)
CERT_FIRST_SPLIT = {1: 64, 2: 64, 3: 16, 4: 8, 5: 5, 6: 4}


def _down(x, ulps=1):
    for _ in range(ulps):
        x = np.nextafter(x, -np.inf)
    return x


def _up(x, ulps=1):
    for _ in range(ulps):
        x = np.nextafter(x, np.inf)
    return x


def _up_sum_squares(x, terms: int):
    """An upper bound of a float sum of ``terms`` squares of non-negative bounds: each square and each
    addition rounds by at most half an ulp of the (growing, non-negative) partial sum, so the computed sum is
    within ``terms`` ulps of the exact one (Higham 2002, sec. 4.2); one more rounded up."""
    return _up(x * (1.0 + (terms + 1) * np.finfo(float).eps))


def _imul(alo, ahi, blo, bhi):
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    return (_down(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))),
            _up(np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))))


def _isin(lo, hi):
    """sin over [lo, hi] (elementwise): the endpoint values, and +-1 where a peak lies inside."""
    slo, shi = np.sin(lo), np.sin(hi)
    out_lo, out_hi = np.minimum(slo, shi), np.maximum(slo, shi)
    two_pi = 2 * np.pi
    peak = np.pi / 2 + two_pi * np.ceil((lo - np.pi / 2) / two_pi)
    trough = -np.pi / 2 + two_pi * np.ceil((lo + np.pi / 2) / two_pi)
    out_hi = np.where(peak <= hi, 1.0, _up(out_hi, 2))
    out_lo = np.where(trough <= hi, -1.0, _down(out_lo, 2))
    return np.clip(out_lo, -1.0, 1.0), np.clip(out_hi, -1.0, 1.0)


def _icos(lo, hi):
    """cos over [lo, hi]: peaks at 2 k pi, troughs at pi + 2 k pi."""
    clo, chi = np.cos(lo), np.cos(hi)
    out_lo, out_hi = np.minimum(clo, chi), np.maximum(clo, chi)
    two_pi = 2 * np.pi
    peak = two_pi * np.ceil(lo / two_pi)
    trough = np.pi + two_pi * np.ceil((lo - np.pi) / two_pi)
    out_hi = np.where(peak <= hi, 1.0, _up(out_hi, 2))
    out_lo = np.where(trough <= hi, -1.0, _down(out_lo, 2))
    return np.clip(out_lo, -1.0, 1.0), np.clip(out_hi, -1.0, 1.0)


def _idiv(alo, ahi, blo, bhi):
    if np.any((blo <= 0) & (bhi >= 0)):
        raise ValueError("interval division by an interval that contains 0 (the expression has a pole in the "
                         "joint box)")
    return _imul(alo, ahi, *(_down(1.0 / bhi), _up(1.0 / blo)))


class IntervalProgram:
    """Interval evaluation of a one-input CasADi SX function, vectorized over boxes.

    Parameters
    ----------
    f : casadi.Function
        SX function of one input (q); every output is evaluated.

    Calling it with ``lo, hi`` of shape (n, B) (B boxes) returns, per output,
    ``(lo, hi)`` arrays of shape (nnz, B) that enclose the output's nonzeros
    on every box. Each operation's result is rounded outward (module
    docstring); an operation the evaluator does not know raises ValueError.
    """

    _UNARY = {ca.OP_NEG: "neg", ca.OP_SQ: "sq", ca.OP_TWICE: "twice", ca.OP_SQRT: "sqrt", ca.OP_FABS: "fabs",
              ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_ASSIGN: "assign", ca.OP_INV: "inv"}
    _BINARY = {ca.OP_ADD: "add", ca.OP_SUB: "sub", ca.OP_MUL: "mul", ca.OP_DIV: "div"}

    def __init__(self, f: ca.Function):
        if f.n_in() != 1:
            raise ValueError("IntervalProgram: one input (q) expected")
        self.f = f
        self.code = []
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            if op not in (ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT) and op not in self._UNARY and op not in self._BINARY:
                raise ValueError(f"IntervalProgram: CasADi operation {op} is not supported by the interval "
                                 "evaluator (add it to synth.solvers.model_bounds)")
            const = f.instruction_constant(k) if op == ca.OP_CONST else None
            self.code.append((op, tuple(f.instruction_input(k)), tuple(f.instruction_output(k)), const))
        self.nnz = [f.sparsity_out(i).nnz() for i in range(f.n_out())]

    def periodic_inputs(self) -> tuple:
        """Entries of the input used only as arguments of sin and cos: the outputs are 2 pi-periodic in them.

        A linear scan of the instructions: a work slot holds input entry i
        from its OP_INPUT until it is written again; any other use of it
        marks i as not periodic.
        """
        n = self.f.sparsity_in(0).nnz()
        holds = {}  # work slot -> input entry it holds
        periodic = [True] * n
        for op, ins, outs, _ in self.code:
            if op == ca.OP_INPUT:
                holds[outs[0]] = ins[1]
                continue
            reads = ins[:1] if op in self._UNARY or op == ca.OP_OUTPUT else (ins if op in self._BINARY else ())
            for w in reads:
                if w in holds and op not in (ca.OP_SIN, ca.OP_COS):
                    periodic[holds[w]] = False
            if op != ca.OP_OUTPUT:
                holds.pop(outs[0], None)
        return tuple(i for i in range(n) if periodic[i])

    def __call__(self, lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        B = lo.shape[1]
        wl, wh = [None] * self.f.sz_w(), [None] * self.f.sz_w()
        outs = [(np.zeros((m, B)), np.zeros((m, B))) for m in self.nnz]
        for op, ins, outs_idx, const in self.code:
            if op == ca.OP_CONST:
                c = np.full(B, const)
                wl[outs_idx[0]], wh[outs_idx[0]] = c, c
            elif op == ca.OP_INPUT:
                wl[outs_idx[0]], wh[outs_idx[0]] = lo[ins[1]], hi[ins[1]]
            elif op == ca.OP_OUTPUT:
                outs[outs_idx[0]][0][outs_idx[1]] = wl[ins[0]]
                outs[outs_idx[0]][1][outs_idx[1]] = wh[ins[0]]
            elif op in self._BINARY:
                al, ah, bl, bh = wl[ins[0]], wh[ins[0]], wl[ins[1]], wh[ins[1]]
                name = self._BINARY[op]
                if name == "add":
                    r = _down(al + bl), _up(ah + bh)
                elif name == "sub":
                    r = _down(al - bh), _up(ah - bl)
                elif name == "mul":
                    r = _imul(al, ah, bl, bh)
                else:
                    r = _idiv(al, ah, bl, bh)
                wl[outs_idx[0]], wh[outs_idx[0]] = r
            else:
                al, ah = wl[ins[0]], wh[ins[0]]
                name = self._UNARY[op]
                if name == "neg":
                    r = -ah, -al
                elif name == "assign":
                    r = al, ah
                elif name == "twice":
                    r = 2 * al, 2 * ah  # exact in binary floating point
                elif name == "sq":
                    m = np.where((al <= 0) & (ah >= 0), 0.0, np.minimum(al * al, ah * ah))
                    r = _down(m), _up(np.maximum(al * al, ah * ah))
                elif name == "fabs":
                    r = np.where((al <= 0) & (ah >= 0), 0.0, np.minimum(np.abs(al), np.abs(ah))), \
                        np.maximum(np.abs(al), np.abs(ah))
                elif name == "sqrt":
                    if np.any(al < 0):
                        raise ValueError("interval sqrt of an interval reaching below 0")
                    r = np.maximum(_down(np.sqrt(al), 2), 0.0), _up(np.sqrt(ah), 2)
                elif name == "inv":
                    r = _idiv(np.ones_like(al), np.ones_like(ah), al, ah)
                elif name == "sin":
                    r = _isin(al, ah)
                else:
                    r = _icos(al, ah)
                wl[outs_idx[0]], wh[outs_idx[0]] = r
        return outs


def _first_partition(lo, hi, max_boxes=None):
    """Uniform sub-boxes of the joint box: (n, B) lower and upper corners (at most ``max_boxes``)."""
    n = len(lo)
    k = CERT_FIRST_SPLIT.get(n, 3)
    if max_boxes is not None:
        k = max(1, min(k, int(np.floor(max(max_boxes, 1) ** (1.0 / n)))))
    edges = [np.linspace(lo[i], hi[i], k + 1) for i in range(n)]
    idx = np.stack(np.meshgrid(*[np.arange(k)] * n, indexing="ij"), -1).reshape(-1, n)
    blo = np.array([edges[i][idx[:, i]] for i in range(n)])
    bhi = np.array([edges[i][idx[:, i] + 1] for i in range(n)])
    return blo, bhi


def _split(blo, bhi):
    """Halve each box along its widest side: twice as many boxes."""
    w = bhi - blo
    j = np.argmax(w, axis=0)
    B = blo.shape[1]
    mid = blo[j, np.arange(B)] + 0.5 * w[j, np.arange(B)]
    lo1, hi1, lo2, hi2 = blo.copy(), bhi.copy(), blo.copy(), bhi.copy()
    hi1[j, np.arange(B)] = mid
    lo2[j, np.arange(B)] = mid
    return np.hstack([lo1, lo2]), np.hstack([hi1, hi2])


def _dependencies(flat: ca.SX, q: ca.SX) -> list:
    """For each entry of a column expression, the (sorted) indices of the joints it depends on.

    From one structural Jacobian: ``depends_on`` per entry and joint is
    quadratic in the graph's size (104 of the 158 s of a Talos arm's bounds).
    """
    sp = ca.jacobian_sparsity(flat, q)
    deps = [[] for _ in range(flat.shape[0])]
    for r, c in zip(sp.row(), sp.get_col()):
        deps[r].append(c)
    return [tuple(sorted(d)) for d in deps]


def _sub_box(lo, hi, dims):
    """The joint box restricted to ``dims`` (the other joints do not enter the expression)."""
    return np.asarray(lo, float)[list(dims)], np.asarray(hi, float)[list(dims)]


class MeanValueForm:
    """Enclosure of a vector expression on boxes: natural interval extension intersected with the mean-value form.

    ``F(X) subset f(c) + J(X) (X - c)`` (c the box's midpoint, J the
    Jacobian's interval extension) overestimates by O(width^2) where the
    natural extension overestimates by O(width): near a maximum, where the
    branch and bound needs tight boxes, it keeps their number small.
    """

    def __init__(self, flat: ca.SX, qs: ca.SX, *, mean_value: bool = True):
        self.f = IntervalProgram(ca.Function("f", [qs], [flat]))
        self.J = IntervalProgram(ca.Function("J", [qs], [ca.densify(ca.jacobian(flat, qs))])) if mean_value else None
        self.m, self.d = flat.shape[0], qs.shape[0]
        self.work = len(self.f.code) * (2 if mean_value else 1) + (len(self.J.code) if mean_value else 0)

    def __call__(self, blo, bhi):
        """``(lo, hi, clo, chi)``: the enclosure on each box, and that of f at each box's midpoint."""
        (nlo, nhi), = self.f(blo, bhi)
        c = 0.5 * (blo + bhi)
        (clo, chi), = self.f(c, c)  # f(c), enclosed with outward rounding
        if self.J is None:
            return nlo, nhi, clo, chi
        (jlo, jhi), = self.J(blo, bhi)  # (m*d, B), column-major: entry (i, k) at k*m + i
        lo, hi = clo, chi
        for k in range(self.d):
            dlo, dhi = _down(blo[k] - c[k]), _up(bhi[k] - c[k])
            tlo, thi = _imul(jlo[k * self.m:(k + 1) * self.m], jhi[k * self.m:(k + 1) * self.m], dlo, dhi)
            lo, hi = _down(lo + tlo), _up(hi + thi)
        return np.maximum(lo, nlo), np.minimum(hi, nhi), clo, chi


def _one_period(prog, lo, hi):
    """The box with every side longer than 2 pi, in which the program is periodic, cut to [-pi, pi]."""
    lo, hi = np.array(lo, float), np.array(hi, float)
    for i in prog.periodic_inputs():
        if hi[i] - lo[i] >= 2 * np.pi:
            lo[i], hi[i] = -np.pi, np.pi
    return lo, hi


def _bnb_sup_abs(flat: ca.SX, qs: ca.SX, lo, hi, lower: float, *, sum_squares: bool = False) -> tuple:
    """Branch and bound of max |flat_i| over the box of the symbols ``qs`` (all of which flat depends on).

    ``sum_squares``: of the sum of flat_i^2 instead (each box bounded by the
    sum of its entries' squared bounds).

    Stops when every box's bound is within CERT_TIGHT_REL of the best value
    found at a point, or when the budget (CERT_MAX_BOXES at once,
    CERT_BOX_BUDGET in all) is spent; the result is the largest bound of
    all boxes either way (certified, looser when the budget ran out).
    """
    enclose = MeanValueForm(flat, qs, mean_value=qs.shape[0] <= CERT_MVF_MAX_DIMS)
    lo, hi = _one_period(enclose.f, lo, hi)
    budget = min(CERT_BOX_BUDGET, int(CERT_WORK_BUDGET // enclose.work))
    tight = CERT_TIGHT_REL
    if sum_squares:
        budget, tight = max(int(CERT_FRO_BUDGET_SHARE * budget), 8), CERT_FRO_TIGHT_REL
    blo, bhi = _first_partition(lo, hi, max_boxes=budget // 4)
    best_point = float(lower)
    settled, evaluated = 0.0, 0
    while True:
        elo, ehi, clo, chi = enclose(blo, bhi)
        evaluated += blo.shape[1]
        ub = np.maximum(np.abs(elo), np.abs(ehi))
        ub = _up_sum_squares((ub * ub).sum(axis=0), ub.shape[0]) if sum_squares else ub.max(axis=0)  # per box
        # a value the supremum certainly reaches: |f| at a midpoint is at least the enclosure's distance from 0
        at = np.maximum(np.maximum(clo, -chi), 0.0)
        best_point = max(best_point, float((at * at).sum(axis=0).max() if sum_squares else at.max()))
        open_ = ub > best_point * (1 + tight)
        if np.any(~open_):
            settled = max(settled, float(ub[~open_].max()))
        n_open = int(open_.sum())
        if n_open == 0:
            return settled, evaluated
        if 2 * n_open > CERT_MAX_BOXES or evaluated + 2 * n_open > budget:
            return max(settled, float(ub[open_].max())), evaluated
        blo, bhi = _split(blo[:, open_], bhi[:, open_])


def certified_sup_abs(expr: ca.SX, q: ca.SX, lo, hi, *, lower: float = 0.0, frobenius: bool = False) -> tuple:
    """An upper bound of max over q in [lo, hi] of max_i |expr_i(q)| (branch and bound on intervals).

    ``frobenius``: of ``sqrt(sum_i expr_i(q)^2)`` instead (the square root of
    the sum over the groups below of each group's bound: a group's supremum
    is over its own joints, so the sum bounds the supremum of the total).

    The entries are grouped by the joints they depend on, and each group is
    bounded over the box of those joints only (an entry that does not
    depend on a joint is constant along it: splitting there only costs).

    Parameters
    ----------
    expr, q : casadi.SX
    lo, hi : array_like
        The joint box.
    lower : float
        A value the supremum is known to reach (e.g. a sampled maximum): boxes
        whose bound is within CERT_TIGHT_REL of the best known value are not
        refined further.

    Returns
    -------
    (float, int)
        The certified upper bound and the number of sub-boxes evaluated.
    """
    flat = ca.vec(ca.SX(expr))
    groups = {}
    for i, dims in enumerate(_dependencies(flat, q)):
        e = flat[i]
        if e.is_zero():
            continue
        groups.setdefault(dims, []).append(e)
    best, evaluated = 0.0, 0
    for dims, entries in groups.items():
        if not dims:  # constants
            c = np.abs(np.array(ca.evalf(ca.vertcat(*entries)), dtype=float))
            best = _up_sum_squares(best + float((c * c).sum()), c.size + 1) if frobenius else max(best, float(c.max()))
            continue
        qs = ca.vertcat(*[q[i] for i in dims])  # elements of a symbolic vector are symbols themselves
        sub = ca.vertcat(*entries)
        blo, bhi = _sub_box(lo, hi, dims)
        ub, nb = _bnb_sup_abs(sub, qs, blo, bhi, 0.0 if frobenius else lower, sum_squares=frobenius)
        best, evaluated = (_up(best + ub) if frobenius else max(best, ub)), evaluated + nb
    return (_up(float(np.sqrt(best)), 2) if frobenius else best), evaluated


#: relative slack for the floating-point eigenvalues of the midpoint matrices and the
#: spectral norms of the radius matrices (LAPACK's backward error is a small multiple of
#: n eps ||M||; ours: 64 n eps, far above it)
EIG_SLACK_EPS = 64


def _blocks(M: ca.SX) -> list:
    """Index sets of the diagonal blocks of M (connected components of its structural nonzeros)."""
    n = M.shape[0]
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if not ca.SX(M[i, j]).is_zero() or not ca.SX(M[j, i]).is_zero():
                parent[root(i)] = root(j)
    comps = {}
    for i in range(n):
        comps.setdefault(root(i), []).append(i)
    return list(comps.values())


def _eig_box_bounds(prog, blo, bhi, m):
    """Per box: lower bound of lambda_min and upper bound of lambda_max of the m x m interval matrix (Weyl)."""
    eps = np.finfo(float).eps
    (elo, ehi), = prog(blo, bhi)
    mid = 0.5 * (elo + ehi)  # (m*m, B), column-major entries
    rad = _up(np.maximum(ehi - mid, mid - elo))
    Mc = mid.T.reshape(-1, m, m).transpose(0, 2, 1)
    R = rad.T.reshape(-1, m, m).transpose(0, 2, 1)
    Mc = 0.5 * (Mc + Mc.transpose(0, 2, 1))
    w = np.linalg.eigvalsh(Mc)
    r = np.linalg.norm(R, 2, axis=(1, 2))
    slack = EIG_SLACK_EPS * m * eps * (np.abs(w).max(axis=1) + r)
    return w[:, 0] - r - slack, w[:, -1] + r + slack


def _bnb_eig(prog, lo, hi, m, *, sign, known) -> tuple:
    """Certified min (sign = +1) of lambda_min, or max (sign = -1) of lambda_max, over the box."""
    budget = min(CERT_BOX_BUDGET, int(CERT_WORK_BUDGET // len(prog.code)))
    blo, bhi = _first_partition(lo, hi, max_boxes=budget // 4)
    settled, evaluated = np.inf, 0
    target = known * (1 - CERT_EIG_TIGHT_REL) if sign > 0 else -known * (1 + CERT_EIG_TIGHT_REL)
    while True:
        bmin, bmax = _eig_box_bounds(prog, blo, bhi, m)
        evaluated += blo.shape[1]
        val = bmin if sign > 0 else -bmax  # minimised
        open_ = val < target
        if np.any(~open_):
            settled = min(settled, float(val[~open_].min()))
        n_open = int(open_.sum())
        if n_open == 0 or 2 * n_open > CERT_MAX_BOXES or evaluated + 2 * n_open > budget:
            break
        blo, bhi = _split(blo[:, open_], bhi[:, open_])
    worst = min(settled, float(val[open_].min()) if np.any(open_) else np.inf)
    return sign * worst, evaluated


def certified_eig_range(M: ca.SX, q: ca.SX, lo, hi, *, lower_min: float, upper_max: float) -> tuple:
    """A lower bound of min_q lambda_min(M(q)) and an upper bound of max_q lambda_max(M(q)) over the box.

    M is split into its diagonal blocks (structural zeros; the eigenvalues of
    M are those of its blocks) and each block is bounded over the joints it
    depends on. Per sub-box, with the interval matrix ``[M_c - R, M_c + R]``
    of the entries, Weyl's inequality gives ``lambda_i(M) in lambda_i(M_c)
    +- ||R||_2`` (``|M - M_c| <= R`` entrywise, so ``||M - M_c||_2 <=
    ||R||_2``). Boxes whose bound is not within CERT_TIGHT_REL of the
    sampled extremes (``lower_min``, ``upper_max``) are halved, within the
    budget.

    Returns
    -------
    (float, float, int)
        m_min (certified lower), m_max (certified upper), sub-boxes evaluated.
    """
    M = ca.SX(M)
    m_min, m_max, evaluated = np.inf, -np.inf, 0
    for idx in _blocks(M):
        Mb = M[idx, idx]
        m = len(idx)
        dims = tuple(sorted({d for deps in _dependencies(ca.vec(Mb), q) for d in deps}))
        if not dims:
            w = np.linalg.eigvalsh(np.array(ca.evalf(Mb), float))
            m_min, m_max = min(m_min, float(w[0])), max(m_max, float(w[-1]))
            continue
        qs = ca.vertcat(*[q[i] for i in dims])
        prog = IntervalProgram(ca.Function("M", [qs], [ca.densify(ca.vec(Mb))]))
        blo, bhi = _one_period(prog, *_sub_box(lo, hi, dims))
        lo_b, e1 = _bnb_eig(prog, blo, bhi, m, sign=+1, known=lower_min)
        hi_b, e2 = _bnb_eig(prog, blo, bhi, m, sign=-1, known=upper_max)
        m_min, m_max, evaluated = min(m_min, lo_b), max(m_max, hi_b), evaluated + e1 + e2
    return m_min, m_max, evaluated


#: bounds already computed in this process, by a digest of what they depend on (the model's tree, gravity,
#: joint box and the sampling options): the same robot is bounded once, however many designs use it
_COMPUTED: dict = {}


def _digest(plant, *args) -> str:
    import hashlib
    import pickle

    data = (plant.tree, np.asarray(plant.gravity, float), np.asarray(plant.q_min, float),
            np.asarray(plant.q_max, float), args)
    return hashlib.sha256(pickle.dumps(data, protocol=4)).hexdigest()


def model_bounds(plant, *, grid: int = 21, samples: int = 4000, seed: int = 0, box=None,
                 scale=None, norms: str = "entrywise") -> ModelBounds:
    """Certified k_M, k_C1, k_C2, k_g and range of eig(M) over a box of q, with the sampled ones.

    A pure function of the model, its joint box and the options; computed
    once per process for each distinct input (see ``_COMPUTED``).

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    grid : int
        Points per joint of the sampled estimate's tensor grid (n <= 3; ours:
        21, the local ascent from the best points finds the maxima).
    samples : int
        Random samples of the sampled estimate for n > 3 (seeded by ``seed``).
    box : (array_like, array_like), optional
        ``(lo, hi)``, the box of q (rad or m, per joint) the constants are
        certified over, inside the joint box (e.g. the box a reference
        visits, :func:`reference_box`); default: the whole joint box
        (``plants.model.configuration_box``).
    scale : array_like, optional
        S (n, n), symmetric positive definite: the constants of the model in
        the coordinates ``q = S q~``: ``M~ = S M S``, ``C~ = S C S``,
        ``g~ = S g``, an Euler-Lagrange model with Properties 1-2 (``d/dq~ =
        (d/dq) S``). The box stays in q. Default: I (q itself).
    norms : {"entrywise", "tight"}
        "entrywise": the constants of the module docstring, n^p times the
        largest entry. "tight": each the smaller of that and the supremum of
        the Frobenius norm of the same tensor (dM, the Christoffel symbols,
        their derivatives, dg), which bounds the norm of the multilinear map
        of each Property-2 inequality and is at most n^p max|entry| (its
        sampled estimate beside it the same way).

    Returns
    -------
    ModelBounds
        The certified bounds (module docstring), ``sampled`` beside them.

    Raises
    ------
    ValueError
        M is not positive definite at a sampled point, or the model uses an
        operation the interval evaluator does not know.
    """
    if box is not None:
        box = tuple(np.asarray(b, dtype=float).reshape(-1) for b in box)
        full_lo, full_hi = configuration_box(plant)
        if (len(box) != 2 or box[0].shape != (plant.nq,) or box[1].shape != (plant.nq,)
                or not np.all(box[0] <= box[1]) or np.any(box[0] < full_lo) or np.any(box[1] > full_hi)):
            raise ValueError(f"model_bounds: box must be (lo, hi) of {plant.nq} joints, lo <= hi, inside the joint "
                             f"box [{full_lo.tolist()}, {full_hi.tolist()}]")
    if scale is not None:
        scale = np.asarray(scale, dtype=float)
        if (scale.shape != (plant.nq, plant.nq) or not np.all(np.isfinite(scale))
                or not np.allclose(scale, scale.T, rtol=0, atol=1e-12 * np.abs(scale).max())
                or np.linalg.eigvalsh(0.5 * (scale + scale.T)).min() <= 0):
            raise ValueError(f"model_bounds: scale must be a symmetric positive definite {plant.nq} x {plant.nq} "
                             "matrix (the S of q = S q~)")
    if norms not in ("entrywise", "tight"):
        raise ValueError(f"model_bounds: norms must be 'entrywise' or 'tight', got {norms!r}")
    key = _digest(plant, grid, samples, seed, None if box is None else tuple(b.tolist() for b in box),
                  None if scale is None else scale.tolist(), norms)
    if key not in _COMPUTED:
        _COMPUTED[key] = _model_bounds(plant, grid=grid, samples=samples, seed=seed, box=box, scale=scale,
                                       norms=norms)
    return _COMPUTED[key]


def reference_box(plant, reference, rate_hz: float, margin: float) -> tuple:
    """The box of q a reference visits at the loop rate, widened by ``margin`` and cut to the joint box.

    Parameters
    ----------
    plant : plants.RigidBodyPlant
    reference : synth.references.JointTrajectory
    rate_hz : float
        Loop rate (Hz): q_d is taken at every sample r(k).
    margin : float
        Widening of each side (rad, or m for a prismatic joint) for the
        tracking error and the start offset the loop may add.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``(lo, hi)``: ``max(min_k q_d(k) - margin, q_min)``,
        ``min(max_k q_d(k) + margin, q_max)`` per joint (one turn [-pi, pi]
        for a continuous joint whose widened range spans a turn).
    """
    from synth.references.joint_trajectory import loop_times

    Q = np.asarray(reference.samples(loop_times(reference.duration, rate_hz))[0], dtype=float)
    Q = Q.reshape(-1, plant.nq)
    full_lo, full_hi = configuration_box(plant)
    lo, hi = Q.min(axis=0) - margin, Q.max(axis=0) + margin
    turn = np.asarray(plant.continuous, dtype=bool) if len(plant.continuous) else np.zeros(plant.nq, bool)
    wide = turn & ((hi - lo >= 2 * np.pi) | (lo < full_lo) | (hi > full_hi))  # a turn, or wrapped: the whole turn
    lo[wide], hi[wide] = full_lo[wide], full_hi[wide]
    return np.maximum(lo, full_lo), np.minimum(hi, full_hi)


def _model_bounds(plant, *, grid: int, samples: int, seed: int, box=None, scale=None,
                  norms: str = "entrywise") -> ModelBounds:
    n = plant.nq
    rng = np.random.default_rng(seed)
    q = ca.SX.sym("q", n)
    S = ca.DM(np.eye(n) if scale is None else scale)
    # q = S q~: M~(q~) = S M S, g~ = S g, and d/dq~ = (d/dq) S (model_bounds, scale)
    M = ca.mtimes([S, plant.mass_matrix(q), S])
    g = ca.mtimes(S, plant.gravity_torque(q))
    dMq = ca.jacobian(ca.vec(M), q)  # (n*n, n): the gradient in q, for the eigenvalue ascent
    dM = ca.mtimes(dMq, S)
    # Christoffel symbols c[i][j][k] = 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k)
    def dMij_dqk(i, j, k):
        return dM[i + j * n, k]
    chris = ca.vertcat(*[0.5 * (dMij_dqk(k, j, i) + dMij_dqk(k, i, j) - dMij_dqk(i, j, k))
                         for i in range(n) for j in range(n) for k in range(n)])
    dchris = ca.mtimes(ca.jacobian(chris, q), S)
    dg = ca.mtimes(ca.jacobian(g, q), S)
    # one turn of a continuous joint: the model is 2 pi-periodic in it
    lo, hi = configuration_box(plant) if box is None else box
    kw = dict(grid=grid, samples=samples, rng=rng)
    # sampled (lower estimates): the tightness check
    sampled = {"k_M": n ** 2 * _sup_abs(dM, q, lo, hi, **kw), "k_C1": n ** 2 * _sup_abs(chris, q, lo, hi, **kw),
               "k_C2": n ** 3 * _sup_abs(dchris, q, lo, hi, **kw), "k_g": n * _sup_abs(dg, q, lo, hi, **kw)}
    # eigenvalue range of M: sampled (M > 0 is checked there), then refined like the maxima above
    fM = ca.Function("M", [q], [M])
    fdM = ca.Function("dM", [q], [dMq])
    if n <= 3:
        axes = [np.linspace(lo[i], hi[i], min(grid, 21)) for i in range(n)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
    else:
        pts = rng.uniform(lo, hi, size=(min(samples, 2000), n))
    eigs = np.array([np.linalg.eigvalsh(np.array(fM(p))) for p in pts])
    if eigs.min() <= 0:
        raise ValueError(f"{plant.name}: the mass matrix is not positive definite somewhere in the joint range "
                         "(check the URDF inertias: every moving link needs mass and inertia)")
    sampled["m_min"] = _eig_extreme(fM, fdM, pts[np.argsort(eigs[:, 0])[:EIG_STARTS]], lo, hi, sign=1.0,
                                    start=eigs[:, 0].min())
    sampled["m_max"] = _eig_extreme(fM, fdM, pts[np.argsort(eigs[:, -1])[::-1][:EIG_STARTS]], lo, hi, sign=-1.0,
                                    start=eigs[:, -1].max())
    # certified: interval branch and bound over the same expressions
    power = {"k_M": n ** 2, "k_C1": n ** 2, "k_C2": n ** 3, "k_g": n}  # the n^p of each constant
    certified, boxes = {}, {}
    for key, expr in (("k_M", dM), ("k_C1", chris), ("k_C2", dchris), ("k_g", dg)):
        fro = np.inf
        if norms == "tight":
            # the multilinear map's norm is at most its tensor's Frobenius norm, itself at most n^p max|entry|
            fro, boxes[key + "_frobenius"] = certified_sup_abs(expr, q, lo, hi, frobenius=True)
        if fro <= sampled[key]:  # below what n^p max|entry| certainly reaches: the entrywise bound cannot win
            certified[key], boxes[key] = fro, 0
        else:
            ub, nb = certified_sup_abs(expr, q, lo, hi, lower=sampled[key] / power[key])
            certified[key], boxes[key] = min(power[key] * ub, fro), nb
        if norms == "tight":
            fro_sampled = float(np.sqrt(_sup_abs(ca.sumsqr(ca.vec(ca.SX(expr))), q, lo, hi, **kw)))
            sampled[key] = min(sampled[key], fro_sampled)
    m_min, m_max, boxes["eig"] = certified_eig_range(M, q, lo, hi, lower_min=sampled["m_min"],
                                                     upper_max=sampled["m_max"])
    eig_certified = bool(m_min > 0)
    if not eig_certified:  # the budget's sub-boxes are too wide for Weyl's bound: report the sampled range
        boxes["eig_interval_bound"] = [float(m_min), float(m_max)]
        m_min, m_max = sampled["m_min"], max(sampled["m_max"], m_max)
    return ModelBounds(m_min=m_min, m_max=m_max, sampled=sampled, boxes=boxes, eig_certified=eig_certified,
                       **certified)
