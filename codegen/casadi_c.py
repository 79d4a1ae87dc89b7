"""Stage 1: the law's CasADi step as float32 C, printed from its SX algorithm.

The step is rebuilt as a dense SX function named ``<prefix>_law``
(:func:`law_function`); :func:`generate` writes ``<prefix>_law.c`` and
``.h`` from that function's algorithm (its list of scalar instructions),
not with ``casadi.CodeGenerator``. The C API is the one CasADi's generator
has (``<prefix>_law(arg, res, iw, w, mem)``, ``<prefix>_law_checkout``,
``<prefix>_law_release``, ``<prefix>_law_SZ_ARG/RES/IW/W``, the
``casadi_real``/``casadi_int`` types), so the wrapper calls it unchanged.

Why our own printer rather than editing CasADi's text
-----------------------------------------------------
CasADi's C (TOOLCHAIN-FACTS.md) calls the double libm (``sin``, ``pow``,
``fmin``...) and writes double literals, so it needed a forced include
that redefines library names by macros; it tests every argument pointer
before every read (``arg[i] ? arg[i][k] : 0``) and every result pointer
before every write; it keeps divisions by constants, repeats ``sin`` of
one angle where the SX graph has two equal nodes, and leaves powers and
min/max as library calls. Fixing that text afterwards means parsing C with
patterns that break on the next CasADi release. The SX algorithm is
already the program, one operation per instruction, with an API CasADi
documents (``instruction_id/input/output/constant``); printing it
ourselves takes a few hundred lines and lets the printer do what a
post-processor cannot see:

- one node per distinct expression (hash-consing; ``a + b`` and ``b + a``
  are one node), constants folded, ``x / c`` as ``x * (1/c)``, ``a - (a - b)``
  as ``b``, negations folded into the neighbouring add or multiply;
- ``sin``/``cos``/``tan`` of one angle from one call of our fixed-cost
  ``sincos`` (:mod:`codegen.fastmath`), all calls in one block after the
  angles, reading the sincos constants once; an angle ``a +- b`` whose two
  parts have their sincos anyway from the sum formulas (4 multiplies and
  2 adds instead of a second sincos): a 3-joint chain needs one sincos per
  joint, not per link;
- ``x^n`` with an integer n known at design time as repeated squaring,
  ``x^(n/2)`` with one VSQRT, ``x^(n/3)`` with the fixed-cost cube root of
  :mod:`codegen.fastmath`, any other design-time exponent with its
  fixed-cost ``powc`` (log2, exp2, no library); min/max as compare-selects;
- plain array reads and writes: the wrapper always passes real arrays
  (never NULL, never overlapping: ``restrict``) for every argument and
  result of nonzero length, and each output is written as soon as it is
  known, so it does not hold a register to the end;
- the constants that VMOV cannot encode in one table in SRAM
  (``<prefix>_law_constants``): on the TM4C129 a literal-pool load from
  flash waits 5 cycles every time, an SRAM load none;
- float literals (``1.5f``, shortest round-trip form) and float functions
  only: the file is float32 by itself, so a user who copies ``c/`` into
  any C99 build (no forced include, no ``-fsingle-precision-constant``)
  gets the same code.

The printed body is straight-line code: no loop, no call (the helpers are
inlined), selects as IT blocks, no work vector (``SZ_W = SZ_IW = 0``).
For a law with a certificate the printed ``<prefix>_law`` also outputs the
certificate's margin (:func:`law_function`, ``with_margin``): the wrapper's
monitor then costs what the margin does not share with the step, and no
second call (the standalone ``<prefix>_cert`` stays for
``<prefix>_certificate``; both print the same SX expression and agree to
float32 rounding, bit for bit unless the fused graph takes a sincos from the
sum formulas that the margin alone computes directly).
"""

import hashlib
import math
import os
from collections import Counter

import casadi as ca
import numpy as np

from . import fastmath
from .cfloat import FLT_MAX, c_float
from .errors import CodegenError

__all__ = ["GENERATOR", "CASADI_OPTIONS", "law_function", "lower", "operation_counts", "nonfinite_reaching_inputs",
           "sx_operation_counts", "generate"]

#: Name and version of this printer (in the digest and the manifest):
#: bumped when the printed code changes meaning.
GENERATOR = "codegen.casadi_c/2"
def _printer_source_digest():
    h = hashlib.sha256()
    for mod in ("casadi_c.py", "fastmath.py", "cfloat.py"):
        with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), mod), "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()[:16]


#: What the generated file is, for the manifest and the digest (the name
#: is kept from when CasADi's CodeGenerator wrote the file): float32 reals,
#: int indices, written by GENERATOR from the SX algorithm; ``printer`` is
#: a hash of the printer's own sources, so any change of them changes the
#: digest of every generated file.
CASADI_OPTIONS = dict(generator=GENERATOR, printer=_printer_source_digest(), casadi_real="float",
                      casadi_int="int")

#: An exponent is taken as the integer / half / third it is closest to when
#: it is within this many double eps of it (1/3 in double times 3 is 1
#: within one rounding; a design-time exponent like (p - 1) with p = 3.0
#: is exact).
EXPONENT_EPS = 4.0 * np.finfo(float).eps
#: Largest |n| of an integer power written as repeated squaring (ours: 2
#: log2(64) = 12 multiplies at most; larger exponents do not occur in a law).
MAX_INTEGER_POWER = 64

_CA_OP = {getattr(ca, name): name[3:].lower() for name in dir(ca) if name.startswith("OP_")}
#: SX operations and the node they become (the ones with a rewrite are
#: handled in _Importer.instruction)
_DIRECT = {"add": "add", "sub": "sub", "mul": "mul", "div": "div", "neg": "neg",
           "sqrt": "sqrt", "fabs": "abs", "fmin": "min", "fmax": "max",
           "sin": "sin", "cos": "cos", "tan": "tan", "lt": "lt", "le": "le", "eq": "eq",
           "ne": "ne", "not": "not", "and": "and", "or": "or", "if_else_zero": "ifz",
           "sign": "sign", "assign": "copy"}
#: SX operations without a fixed-cost form of ours: printed as the float
#: libm call (the firmware gate of codegen.fastmath names them if linked)
_LIBM = {"exp": "expf", "log": "logf", "asin": "asinf", "acos": "acosf", "atan": "atanf",
         "sinh": "sinhf", "cosh": "coshf", "tanh": "tanhf", "asinh": "asinhf",
         "acosh": "acoshf", "atanh": "atanhf", "erf": "erff", "floor": "floorf",
         "ceil": "ceilf", "expm1": "expm1f", "log1p": "log1pf", "atan2": "atan2f",
         "fmod": "fmodf", "hypot": "hypotf", "copysign": "copysignf",
         "remainder": "remainderf"}
_COMMUTATIVE = frozenset({"add", "mul", "eq", "ne", "and", "or"})
_NUMPY = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide,
          "neg": np.negative, "sqrt": np.sqrt, "abs": np.fabs, "min": np.fmin, "max": np.fmax,
          "sin": np.sin, "cos": np.cos, "tan": np.tan, "pow": np.power,
          "lt": lambda a, b: float(a < b), "le": lambda a, b: float(a <= b),
          "eq": lambda a, b: float(a == b), "ne": lambda a, b: float(a != b),
          "not": lambda a: float(a == 0), "and": lambda a, b: float(a != 0 and b != 0),
          "or": lambda a, b: float(a != 0 or b != 0), "ifz": lambda c, x: x if c != 0 else 0.0,
          "sign": np.sign, "copy": lambda a: a}


def law_function(spec, *, with_margin=True):
    """Return the step as a dense SX ``casadi.Function`` named ``<prefix>_law``.

    Parameters
    ----------
    spec : codegen.spec.LawSpec
    with_margin : bool
        For a law with a certificate, also output its margin at (x, r, z)
        (the wrapper's certificate monitor): one function, so the printer
        shares what the margin and the step have in common (the errors
        x - r, the inputs read once) and the wrapper makes one call.

    Returns
    -------
    casadi.Function
        ``(x[nx], r[nr], z[nz]) -> (u[nu], z_next[nz])``, plus ``margin[1]``
        with a certificate and ``with_margin``. An MX step is expanded to SX
        first (straight-line code, no work vectors).
    """
    f = spec.step
    if not f.is_a("SXFunction"):
        f = f.expand()
    x = ca.SX.sym("x", spec.nx, 1)
    r = ca.SX.sym("r", spec.nr, 1)
    z = ca.SX.sym("z", spec.nz, 1)
    u, z_next = f(x, r, z)
    u = ca.densify(ca.reshape(u, spec.nu, 1))
    z_next = ca.densify(ca.reshape(z_next, spec.nz, 1))
    if with_margin and spec.certificate is not None:
        cert = certificate_function(spec)
        margin = cert(x, r, z)
        return ca.Function(f"{spec.prefix}_law", [x, r, z], [u, z_next, margin],
                           ["x", "r", "z"], ["u", "z_next", "margin"])
    return ca.Function(f"{spec.prefix}_law", [x, r, z], [u, z_next],
                       ["x", "r", "z"], ["u", "z_next"])


def certificate_function(spec):
    """Return the law's certificate as a dense SX ``casadi.Function`` named ``<prefix>_cert``, or None.

    Parameters
    ----------
    spec : codegen.spec.LawSpec

    Returns
    -------
    casadi.Function or None
        ``(x[nx], r[nr], z[nz]) -> margin[1]``, printed by :func:`generate`
        like the step (fixed cost, no libm, no branch); None for a law
        without a certificate.
    """
    f = spec.certificate
    if f is None:
        return None
    if not f.is_a("SXFunction"):
        f = f.expand()
    x = ca.SX.sym("x", spec.nx, 1)
    r = ca.SX.sym("r", spec.nr, 1)
    z = ca.SX.sym("z", spec.nz, 1)
    margin = ca.densify(ca.reshape(f(x, r, z), 1, 1))
    return ca.Function(f"{spec.prefix}_cert", [x, r, z], [margin], ["x", "r", "z"], ["margin"])


# ---------------------------------------------------------------------------
# The expression graph: one node per distinct expression
# ---------------------------------------------------------------------------

class _Graph:
    """Hash-consed scalar expression graph; node ids are in evaluation order.

    A node is ``(op, args, value)``: ``op`` a name (``"const"``, ``"in"``,
    ``"add"``, ..., ``"sin_of"``/``"cos_of"`` for the two halves of one
    sincos), ``args`` ids of earlier nodes, ``value`` the constant (const),
    ``(input, element)`` (in) or the libm name (call).
    """

    def __init__(self):
        self.nodes = []
        self._ids = {}

    def _add(self, op, args=(), value=None):
        key = (op, tuple(args), value)
        got = self._ids.get(key)
        if got is None:
            got = len(self.nodes)
            self.nodes.append(key)
            self._ids[key] = got
        return got

    def op(self, i):
        return self.nodes[i][0]

    def args(self, i):
        return self.nodes[i][1]

    def value(self, i):
        return self.nodes[i][2]

    def const(self, v):
        v = float(v)
        if not math.isfinite(v) or abs(v) > FLT_MAX:
            raise CodegenError(f"the law has the constant {v!r}, not a finite float32")
        return self._add("const", (), 0.0 if v == 0.0 else v)  # -0.0 and 0.0 are one literal

    def is_const(self, i, v=None):
        return self.op(i) == "const" and (v is None or self.value(i) == v)

    def input(self, i, k):
        return self._add("in", (), (int(i), int(k)))

    def call(self, name, *args):
        if all(self.is_const(a) for a in args):
            fn = getattr(np, name[:-1], None)  # expf -> numpy.exp
            if fn is not None:
                return self.const(fn(*(self.value(a) for a in args)))
        return self._add("call", args, name)

    def make(self, op, *args):
        """The node ``op(*args)``, simplified; returns its id."""
        g = self
        if op in _NUMPY and args and all(g.is_const(a) for a in args):
            with np.errstate(all="ignore"):
                return g.const(_NUMPY[op](*(g.value(a) for a in args)))
        if op == "copy":
            return args[0]
        if op == "add":
            a, b = args
            if g.is_const(a, 0.0):
                return b
            if g.is_const(b, 0.0):
                return a
            if g.op(b) == "neg":                                # a + (-b) = a - b
                return g.make("sub", a, g.args(b)[0])
            if g.op(a) == "neg":                                # (-a) + b = b - a
                return g.make("sub", b, g.args(a)[0])
            for x, y in ((a, b), (b, a)):                       # a + (b - a) = b
                if g.op(y) == "sub" and g.args(y)[1] == x:
                    return g.args(y)[0]
            if g.is_const(b):
                a, b = b, a
            if g.is_const(a) and g.op(b) == "add" and g.is_const(g.args(b)[0]):   # c1 + (c2 + x)
                c, rest = g.args(b)
                return g.make("add", g.const(g.value(a) + g.value(c)), rest)
        elif op == "sub":
            a, b = args
            if a == b:
                return g.const(0.0)
            if g.is_const(b, 0.0):
                return a
            if g.is_const(a, 0.0):
                return g.make("neg", b)
            if g.op(b) == "neg":                                # a - (-b) = a + b
                return g.make("add", a, g.args(b)[0])
            if g.op(b) == "sub" and g.args(b)[0] == a:          # a - (a - c) = c
                return g.args(b)[1]
            if g.op(a) == "add":                                # (b + c) - b = c
                p, q = g.args(a)
                if p == b:
                    return q
                if q == b:
                    return p
            if g.is_const(b):                                   # a - c = a + (-c)
                return g.make("add", a, g.const(-g.value(b)))
        elif op == "mul":
            a, b = args
            if g.is_const(b):
                a, b = b, a
            if g.is_const(a):
                c = g.value(a)
                if c == 0.0:
                    return a                                    # CasADi's own rule: 0 x = 0
                if c == 1.0:
                    return b
                if c == -1.0:
                    return g.make("neg", b)
                if g.op(b) == "neg":                            # c (-x) = (-c) x
                    return g.make("mul", g.const(-c), g.args(b)[0])
                if g.op(b) == "mul" and g.is_const(g.args(b)[0]):   # c1 (c2 x) = (c1 c2) x
                    return g.make("mul", g.const(c * g.value(g.args(b)[0])), g.args(b)[1])
            if g.op(a) == "neg" and g.op(b) == "neg":           # (-x)(-y) = x y
                return g.make("mul", g.args(a)[0], g.args(b)[0])
            args = (a, b)
        elif op == "div":
            a, b = args
            if g.is_const(b):                                   # x / c = x (1/c)
                return g.make("mul", g.const(1.0 / g.value(b)), a)
        elif op == "neg":
            (a,) = args
            if g.op(a) == "neg":
                return g.args(a)[0]
            if g.op(a) == "sub":                                # -(a - b) = b - a
                p, q = g.args(a)
                return g.make("sub", q, p)
        elif op == "ifz":
            c, x = args
            if g.is_const(c):
                return x if g.value(c) != 0.0 else g.const(0.0)
        if op in _COMMUTATIVE:   # one node for a + b and b + a; a constant first
            args = tuple(sorted(args, key=lambda j: (not g.is_const(j), j)))
        return g._add(op, args)

    # -- powers with an exponent known at design time ------------------------

    def integer_power(self, x, n):
        """x^n by repeated squaring (n > 0)."""
        result, base = None, x
        while n:
            if n & 1:
                result = base if result is None else self.make("mul", result, base)
            n >>= 1
            if n:
                base = self.make("mul", base, base)
        return result

    def power(self, x, e):
        """x^e for a constant e: multiplies, VSQRT or our cube root, at most one division."""
        if self.is_const(x):
            with np.errstate(all="ignore"):
                return self.const(np.power(self.value(x), e))
        for den in (1, 2, 3):
            k = round(e * den)
            if abs(e * den - k) <= EXPONENT_EPS * max(1.0, abs(e * den)) and abs(k) <= MAX_INTEGER_POWER:
                break
        else:                                  # any other exponent: our fixed-cost powc
            return self._add("powc", (x,), float(e))
        if k == 0:
            return self.const(1.0)
        n, j = divmod(abs(k), den)             # |e| = n + j / den
        whole = self.integer_power(x, n) if n else None
        if j == 0:
            root = None
        elif den == 2:
            root = self.make("sqrt", x)
        else:                                  # x^(j/3) or x^(-j/3): our cube roots, no division
            root = self.integer_power(self._add("cbrt" if k > 0 else "rcbrt", (x,)), j)
        if k > 0:
            return whole if root is None else root if whole is None else self.make("mul", whole, root)
        if den == 3:                           # x^-(n + j/3) = rcbrt^j / x^n
            return root if whole is None else self.make("div", root, whole)
        denom = whole if root is None else root if whole is None else self.make("mul", whole, root)
        return self.make("div", self.const(1.0), denom)


class _Importer:
    """Read a SX function's algorithm into a :class:`_Graph`."""

    def __init__(self, fn):
        if not fn.is_a("SXFunction"):
            raise CodegenError(f"{fn.name()}: expected an SX function")
        self.fn = fn
        self.g = _Graph()
        self.work = {}
        self.outputs = {}   # (output, element) -> node

    def run(self):
        fn, g, w = self.fn, self.g, self.work
        for k in range(fn.n_instructions()):
            name = _CA_OP.get(fn.instruction_id(k), f"#{fn.instruction_id(k)}")
            ins, outs = fn.instruction_input(k), fn.instruction_output(k)
            if name == "const":
                w[outs[0]] = g.const(fn.instruction_constant(k))
            elif name == "input":
                w[outs[0]] = g.input(ins[0], ins[1])
            elif name == "output":
                self.outputs[(outs[0], outs[1])] = w[ins[0]]
            else:
                w[outs[0]] = self.instruction(name, [w[i] for i in ins])
        return self

    def instruction(self, name, a):
        g = self.g
        if name in _DIRECT:
            return g.make(_DIRECT[name], *a)
        if name == "sq":
            return g.make("mul", a[0], a[0])
        if name == "twice":
            return g.make("add", a[0], a[0])
        if name == "inv":
            return g.make("div", g.const(1.0), a[0])
        if name in ("constpow", "pow"):
            if not g.is_const(a[1]):
                raise CodegenError(f"x^y with a y computed in the step: no fixed-cost form "
                                   f"({self.fn.name()}); write the exponent as a design-time number")
            return g.power(a[0], g.value(a[1]))
        if name in _LIBM:
            return g.call(_LIBM[name], *a)
        raise CodegenError(f"{self.fn.name()}: SX operation {name!r} has no C form in codegen.casadi_c")


# ---------------------------------------------------------------------------
# Lowering: trig to sincos, dead code removed
# ---------------------------------------------------------------------------

class Lowered:
    """The step as the C printer sees it.

    Attributes
    ----------
    graph : _Graph
    outputs : dict
        ``(output, element) -> node``.
    live : list of int
        Nodes the outputs need, in evaluation order.
    angles : list of int
        Nodes whose sincos is one call of our sincos (one per distinct angle).
    """

    def __init__(self, graph, outputs, live, angles):
        self.graph, self.outputs, self.live, self.angles = graph, outputs, live, angles


def _live(g, roots):
    seen = set()
    stack = list(roots)
    while stack:
        i = stack.pop()
        if i in seen:
            continue
        seen.add(i)
        stack.extend(g.args(i))
    return sorted(seen)


def lower(fn):
    """Import ``fn`` and lower its trig to one sincos per distinct angle.

    Parameters
    ----------
    fn : casadi.Function
        SX function (e.g. from :func:`law_function`).

    Returns
    -------
    Lowered
    """
    imp = _Importer(fn).run()
    g0, outs0 = imp.g, imp.outputs
    live0 = _live(g0, outs0.values())
    # angles the step takes sin/cos/tan of, and whether each is a sum of two others
    angles = sorted({g0.args(i)[0] for i in live0 if g0.op(i) in ("sin", "cos", "tan")})
    have = set()
    derived = {}
    for a in angles:
        op, args = g0.op(a), g0.args(a)
        if op in ("add", "sub") and args[0] in have and args[1] in have:
            derived[a] = (op, args)
        elif op == "neg" and args[0] in have:
            derived[a] = (op, args)
        have.add(a)
    # rebuild in order with the trig replaced
    g = _Graph()
    m = {}
    sc = {}   # old angle -> (sin node, cos node) in the new graph

    def sincos_of(a):
        if a not in sc:
            if a in derived:
                op, parts = derived[a]
                sp, cp = sincos_of(parts[0])
                if op == "neg":
                    sc[a] = (g.make("neg", sp), cp)
                else:
                    sq, cq = sincos_of(parts[1])
                    s1, s2 = g.make("mul", sp, cq), g.make("mul", cp, sq)
                    c1, c2 = g.make("mul", cp, cq), g.make("mul", sp, sq)
                    if op == "add":
                        sc[a] = (g.make("add", s1, s2), g.make("sub", c1, c2))
                    else:
                        sc[a] = (g.make("sub", s1, s2), g.make("add", c1, c2))
            else:
                x = m[a]
                sc[a] = (g._add("sin_of", (x,)), g._add("cos_of", (x,)))
        return sc[a]

    for i in live0:
        op, args, value = g0.nodes[i]
        if op == "const":
            m[i] = g.const(value)
        elif op == "in":
            m[i] = g.input(*value)
        elif op == "call":
            m[i] = g.call(value, *(m[a] for a in args))
        elif op in ("sin", "cos", "tan"):
            s, c = sincos_of(args[0])
            m[i] = s if op == "sin" else c if op == "cos" else g.make("div", s, c)
        elif op in ("cbrt", "rcbrt", "powc"):
            m[i] = g._add(op, (m[args[0]],), value)
        else:
            m[i] = g.make(op, *(m[a] for a in args))
    outputs = {k: m[v] for k, v in outs0.items()}
    live = _live(g, outputs.values())
    angles = sorted({g.args(i)[0] for i in live if g.op(i) in ("sin_of", "cos_of")})
    return Lowered(g, outputs, live, angles)


#: how each lowered node kind is counted (for the floor and the reports)
_KIND = {"add": "add", "sub": "add", "mul": "mul", "div": "div", "neg": "neg", "abs": "abs",
         "sqrt": "sqrt", "min": "minmax", "max": "minmax", "lt": "compare", "le": "compare",
         "eq": "compare", "ne": "compare", "not": "compare", "and": "compare", "or": "compare",
         "ifz": "select", "sign": "select", "cbrt": "cbrt", "rcbrt": "rcbrt", "powc": "powc"}


def operation_counts(fn):
    """Operations by kind of the C that :func:`generate` prints for ``fn``.

    Parameters
    ----------
    fn : casadi.Function

    Returns
    -------
    dict of str -> int
        ``add`` (adds and subtracts), ``mul``, ``div``, ``sqrt``, ``neg``,
        ``abs``, ``minmax`` (compare-selects), ``compare``, ``select``,
        ``sincos`` (calls: distinct angles), ``cbrt``, ``rcbrt``,
        ``call:<libm name>``, and ``inputs``, ``constants`` (read from the
        constant table), ``immediates`` (VMOV-encodable), ``outputs``.
    """
    low = lower(fn)
    g = low.graph
    c = Counter()
    for i in low.live:
        op = g.op(i)
        if op in _KIND:
            c[_KIND[op]] += 1
        elif op == "call":
            c[f"call:{g.value(i)}"] += 1
        elif op == "in":
            c["inputs"] += 1
        elif op == "const":
            c["immediates" if _vfp_immediate(g.value(i)) else "constants"] += 1
    c["sincos"] = len(low.angles)
    c["outputs"] = len(low.outputs)
    return {k: int(v) for k, v in sorted(c.items()) if v}


#: operand positions of a printed node through which a NaN or an Inf always
#: reaches its result in IEEE-754 arithmetic: a sum, difference or product
#: with a NaN or Inf operand is NaN or Inf (Inf - Inf and Inf x 0 are NaN),
#: so is a quotient with one in the numerator (not the denominator: x / Inf
#: = 0), a negation, |x|, sqrt; and our sincos gives NaN for both (the
#: reduction computes Inf - Inf). Selects, comparisons, min/max, the cube
#: roots and powc may drop one.
_NONFINITE_KEPT = {"add": (0, 1), "sub": (0, 1), "mul": (0, 1), "div": (0,), "neg": (0,), "abs": (0,),
                   "sqrt": (0,), "sin_of": (0,), "cos_of": (0,)}


def nonfinite_reaching_inputs(fn, outputs=(0, 1)):
    """The input elements a NaN or Inf in which always makes one of ``outputs`` NaN or Inf.

    Read on the printed graph (:func:`lower`): an input element is in the set
    when some path from it to an element of one of ``outputs`` passes only
    through the operand positions of :data:`_NONFINITE_KEPT`. The wrapper need
    not test such an element before the law: the law's output test sees it
    (and the out-of-line checks then report NONFINITE_INPUT, as before).

    Parameters
    ----------
    fn : casadi.Function
    outputs : tuple of int
        Output indices the caller tests for NaN/Inf (the step's u and z_next).

    Returns
    -------
    set of (int, int)
        ``(input index, element)``.
    """
    low = lower(fn)
    g = low.graph
    kept = {node for (k, _), node in low.outputs.items() if k in outputs}
    stack = list(kept)
    while stack:
        n = stack.pop()
        for pos in _NONFINITE_KEPT.get(g.op(n), ()):
            a = g.args(n)[pos]
            if a not in kept:
                kept.add(a)
                stack.append(a)
    return {tuple(g.value(n)) for n in kept if g.op(n) == "in"}


def sx_operation_counts(fn):
    """Instructions by CasADi operation name in ``fn``'s SX algorithm (before our rewrites)."""
    c = Counter(_CA_OP.get(fn.instruction_id(k), "?") for k in range(fn.n_instructions()))
    return dict(sorted(c.items()))


# ---------------------------------------------------------------------------
# Printing
# ---------------------------------------------------------------------------

#: C names of the law function's argument arrays (x, r, z); the results are named by
#: the function's outputs (u, z_next of the step; margin of the certificate)
_ARGUMENTS = ("x", "r", "z")
_BINARY_C = {"add": "+", "sub": "-", "mul": "*", "div": "/"}
_COMPARE_C = {"lt": "<", "le": "<=", "eq": "==", "ne": "!="}


def _vfp_immediate(v):
    """True if VMOV.F32 can encode v: +-(1 + f/16) 2^r, f = 0..15, r = -3..4 (no memory read)."""
    a = abs(float(v))
    return any(a == (16 + f) / 16.0 * 2.0 ** r for r in range(-3, 5) for f in range(16))


class _Constants:
    """The step's float constants: VMOV immediates as literals, the rest in one table.

    The table is a static array in SRAM (``.data``, copied from flash by the
    startup code): on the TM4C129 a data read from flash waits 5 cycles
    (DCODE reads are not served by the prefetch buffers), a literal-pool
    VLDR costs 7 cycles, an SRAM one 2 (verify/bench.py, cost model). It is
    not ``const`` for that reason only; nothing writes it.
    """

    def __init__(self, name):
        self.name = name
        self.values = []
        self._index = {}

    def __call__(self, v):
        v = float(np.float32(v))
        if _vfp_immediate(v):
            return c_float(v)
        key = np.float32(v).tobytes()
        if key not in self._index:
            self._index[key] = len(self.values)
            self.values.append(v)
        return f"{self.name}_constants[{self._index[key]}]"

    def table(self):
        if not self.values:
            return []
        rows = [", ".join(c_float(v) for v in self.values[i:i + 6]) for i in range(0, len(self.values), 6)]
        return [f"/* The step's constants (float32), in SRAM: see {self.name}.h. */",
                f"float {self.name}_constants[{self.name}_N_CONSTANTS] = {{"] + \
            [f"    {r}," for r in rows[:-1]] + [f"    {rows[-1]}", "};", ""]


def _schedule(low):
    """Emission order: depth first from the outputs, the operand that needs more registers first.

    A value is printed just before its first use, so few values are alive at
    once and gcc spills less (the M4F has 32 S registers; a dense 12 x 12
    product in CasADi's order keeps dozens alive). The register need of a
    node is its Sethi-Ullman number on the expression tree (shared nodes
    counted once per use, an estimate). Measured with verify/bench.py: 5-7 %
    fewer cycles than CasADi's order on the biped laws; writing each output
    as soon as it is known (see _body) saves more (15 % on biped6_hinf_block).
    """
    g = low.graph
    need = {}
    for i in low.live:                      # ids are topological: operands first
        args = [a for a in g.args(i) if g.op(a) != "const"]
        if not args:
            need[i] = 1
        elif len(args) == 1:
            need[i] = need[args[0]]
        else:
            n = sorted((need[a] for a in args), reverse=True)
            need[i] = n[0] if n[0] > n[1] else n[0] + 1
    order, seen = [], set()
    for root in (low.outputs[k] for k in sorted(low.outputs)):
        stack = [(root, False)]
        while stack:
            i, expanded = stack.pop()
            if i in seen:
                continue
            if expanded:
                seen.add(i)
                order.append(i)
                continue
            stack.append((i, True))
            # pushed last = visited first: the operand with the larger need
            for a in sorted(g.args(i), key=lambda a: need.get(a, 0)):
                if a not in seen:
                    stack.append((a, False))
    return order


def _max_live(low, order):
    """Most values alive at once when the nodes are printed in ``order`` (inputs and constants not counted)."""
    g = low.graph
    pos = {i: k for k, i in enumerate(order)}
    outputs = set(low.outputs.values())
    last = {}
    for i in order:
        for a in g.args(i):
            last[a] = max(last.get(a, -1), pos[i])
    events = [0] * (len(order) + 1)
    for i in order:
        if g.op(i) in ("const", "in"):
            continue
        end = last.get(i, pos[i] if i in outputs else pos[i])
        events[pos[i]] += 1
        events[end + 1] -= 1
    live = best = 0
    for e in events:
        live += e
        best = max(best, live)
    return best


def _schedule_greedy(low):
    """Emission order by list scheduling: the ready node that ends the most live values first.

    Ready: every operand printed. Inputs and constants are not scheduled (a
    load or literal where used). Among the ready nodes the one whose
    printing frees the most values (operands at their last use), then the
    one that uses the value printed last (a chain stays in registers), then
    the oldest. Measured against :func:`_schedule` by :func:`_max_live`;
    :func:`_body` prints the order with fewer values alive at once.
    """
    g = low.graph
    live = set(low.live)
    free = {i for i in low.live if g.op(i) in ("const", "in")}
    users = {i: [] for i in low.live}
    for i in low.live:
        for a in set(g.args(i)):
            users[a].append(i)
    remaining_uses = {i: len(users[i]) for i in low.live}
    waiting = {i: sum(1 for a in set(g.args(i)) if a not in free) for i in low.live if i not in free}
    ready = {i for i, n in waiting.items() if n == 0}
    order, prev = [], None
    printed = set()
    while ready:
        def score(i):
            ends = sum(1 for a in set(g.args(i)) if a not in free and remaining_uses[a] == 1)
            chain = 1 if prev is not None and prev in g.args(i) else 0
            return (ends, chain, -i)
        i = max(ready, key=score)
        ready.discard(i)
        for a in set(g.args(i)):
            if a in free and a not in printed:
                order.append(a)
                printed.add(a)
            remaining_uses[a] -= 1
        order.append(i)
        printed.add(i)
        prev = i
        for u in users[i]:
            waiting[u] -= 1
            if waiting[u] == 0:
                ready.add(u)
    for i in sorted(live - printed):      # outputs that are inputs or constants
        order.append(i)
    return order


def _body(low, name, konst, offsets):
    g = low.graph
    angles = set(low.angles)
    helpers = set()
    lines = []

    def ref(i):
        op = g.op(i)
        if op == "const":
            return konst(g.value(i))
        if op in ("sin_of", "cos_of"):
            return f"{'s' if op == 'sin_of' else 'c'}{g.args(i)[0]}"
        return f"v{i}"

    stores = {}
    for (k, e), node in sorted(low.outputs.items()):
        stores.setdefault(node, []).append((k, e))
    order = min((_schedule(low), _schedule_greedy(low)), key=lambda o: _max_live(low, o))
    # The angles (and what they need) first, then their sincos calls in one
    # block that reads the sincos constants once (fastmath: <name>_sincos_k):
    # with several angles gcc otherwise reloads the 12 constants for each one.
    # An angle computed from another's sincos (acos of a law of cosines) waits
    # for the block before it: blocks by dependency level.
    blocks = {}                    # node printed just before a block (-1: before all) -> its angles
    if angles:
        helpers.add("sincos")
        placed, head, remaining, key = set(), [], list(low.angles), -1
        while remaining:
            level = [a for a in remaining
                     if not any(g.op(j) in ("sin_of", "cos_of") and g.args(j)[0] in remaining
                                for j in _live(g, [a]))]
            need = set(_live(g, level)) - placed
            first = [i for i in order if i in need]
            head += first
            placed |= need
            printed = [i for i in first if g.op(i) not in ("const", "sin_of", "cos_of")]
            key = printed[-1] if printed else key
            blocks.setdefault(key, []).extend(level)
            remaining = [a for a in remaining if a not in level]
        order = head + [i for i in order if i not in placed]

    def sincos_block(level):
        kc = ", ".join(konst(v) for v in fastmath.SINCOS_CONSTANTS)
        out = [f"    const float sincos_k{level[0]}[{len(fastmath.SINCOS_CONSTANTS)}] = {{ {kc} }};"]
        for a in level:
            out.append(f"    float s{a}, c{a};")
            out.append(f"    {name}_sincos_k({ref(a)}, &s{a}, &c{a}, sincos_k{level[0]});")
        return out

    lines += sincos_block(blocks[-1]) if -1 in blocks else []
    for i in order:
        op, args, value = g.nodes[i]
        a = [ref(j) for j in args]
        if op == "const" or op in ("sin_of", "cos_of"):
            continue
        if op == "in":
            expr = f"{_ARGUMENTS[value[0]]}[{value[1]}]"
        elif op == "add" and g.is_const(args[0]) and g.value(args[0]) < 0.0:
            expr = f"{a[1]} - {konst(-g.value(args[0]))}"   # x + (-c) is x - c, exactly
        elif op in _BINARY_C:
            expr = f"{a[0]} {_BINARY_C[op]} {a[1]}"
        elif op == "neg":
            expr = f"-{a[0]}"
        elif op == "abs":
            expr = f"fabsf({a[0]})"
        elif op == "sqrt":
            expr = f"sqrtf({a[0]})"
        elif op == "min":
            expr = f"({a[0]} > {a[1]}) ? {a[1]} : {a[0]}"
        elif op == "max":
            expr = f"({a[0]} < {a[1]}) ? {a[1]} : {a[0]}"
        elif op in _COMPARE_C:
            expr = f"({a[0]} {_COMPARE_C[op]} {a[1]}) ? 1.0f : 0.0f"
        elif op == "not":
            expr = f"({a[0]} == 0.0f) ? 1.0f : 0.0f"
        elif op == "and":
            expr = f"(({a[0]} != 0.0f) & ({a[1]} != 0.0f)) ? 1.0f : 0.0f"
        elif op == "or":
            expr = f"(({a[0]} != 0.0f) | ({a[1]} != 0.0f)) ? 1.0f : 0.0f"
        elif op == "ifz":
            expr = f"({a[0]} != 0.0f) ? {a[1]} : 0.0f"
        elif op == "sign":
            expr = f"({a[0]} > 0.0f) ? 1.0f : (({a[0]} < 0.0f) ? -1.0f : {a[0]})"
        elif op in ("cbrt", "rcbrt"):
            helpers.add(op)
            expr = f"{name}_{op}({a[0]})"
        elif op == "powc":
            helpers.add(op)
            c_hi, c_lo = fastmath.pow_exponent_split(value)
            expr = f"{name}_powc({a[0]}, {konst(value)}, {konst(c_hi)}, {konst(c_lo)})"
        elif op == "call":
            expr = f"{value}({', '.join(a)})"
        else:  # pragma: no cover - every op made by _Graph is handled above
            raise CodegenError(f"no C form for node {op!r}")
        lines.append(f"    const float v{i} = {expr};")
        for k, e in stores.pop(i, ()):      # an output is stored as soon as it is known:
            lines.append(f"    out[{offsets[k] + e}] = v{i};")   # it need not stay in a register
        if i in blocks and i != -1:
            lines += sincos_block(blocks[i])
    for node, slots in sorted(stores.items()):   # outputs that are constants or a sin/cos
        for k, e in slots:
            lines.append(f"    out[{offsets[k] + e}] = {ref(node)};")
    return lines, helpers


def _banner(fn, low):
    counts = operation_counts(fn)
    sx = sx_operation_counts(fn)
    shown = ", ".join(f"{k} {v}" for k, v in counts.items())
    raw = ", ".join(f"{k} {v}" for k, v in sx.items())
    return [
        f"/* {fn.name()}: the control law's "
        f"{ {1: 'certificate margin', 2: 'step'}.get(fn.n_out(), 'step and its certificate margin')}, float32 C.",
        " *",
        f" * Written by {GENERATOR} (the toolchain's printer of CasADi SX",
        " * algorithms; see codegen/casadi_c.py) from its SX function.",
        f" * Operations here: {shown}.",
        f" * CasADi SX instructions: {raw}.",
        " *",
        " * float32 by itself: float literals, float functions, no libm call for",
        " * sin/cos/tan/pow/min/max (fixed-cost helpers below, compare-selects),",
        " * no branch. Needs IEEE-754 binary32 semantics (no -ffast-math).",
        " * Every argument and result of nonzero length must be a real array",
        " * (never NULL), and no two of them may overlap (restrict: an output",
        " * is written as soon as it is known); iw, w and mem are unused. */",
    ]


def _write_c(fn, path, low):
    name = fn.name()
    konst = _Constants(name)
    offsets = tuple(int(sum(fn.nnz_out(j) for j in range(i))) for i in range(fn.n_out()))
    body, helpers = _body(low, name, konst, offsets)
    helper_text = fastmath.c_helpers(name, helpers, konst).rstrip("\n").split("\n") if helpers else []
    out = _banner(fn, low) + ["", f'#include "{name}.h"', ""]
    out += ["#include <math.h>", "#include <stdint.h>", "#include <string.h>", ""] if helpers else \
        ["#include <math.h>", ""]
    out += konst.table()
    if helpers:
        out += helper_text + [""]
    nin = [fn.nnz_in(i) for i in range(fn.n_in())]
    used = {i for i, _ in _inputs_used(low)}
    out += [_eval_signature(fn), "{"]
    out += [f"    (void){_ARGUMENTS[i]};" for i in range(fn.n_in()) if nin[i] == 0 or i not in used]
    n_out = int(sum(fn.nnz_out(i) for i in range(fn.n_out())))
    if n_out == 0:
        out += ["    (void)out;"]
    out += body
    copy = []
    for i in range(fn.n_out()):
        for e in range(fn.nnz_out(i)):
            copy.append(f"    res[{i}][{e}] = out[{offsets[i] + e}];")
    out += ["    return 0;", "}", "",
            "/* CasADi's calling convention: arg[i], res[i] as above; iw, w, mem unused */",
            f"int {name}(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem)",
            "{",
            f"    float out[{max(n_out, 1)}];",
            "    int flag;",
            "    (void)iw;", "    (void)w;", "    (void)mem;",
            f"    flag = {name}_eval(" + ", ".join([f"arg[{i}]" for i in range(fn.n_in())] + ["out"]) + ");"]
    out += copy + ["    return flag;", "}", "",
            f"int {name}_checkout(void)", "{", "    return 0;", "}", "",
            f"void {name}_release(int mem)", "{", "    (void)mem;", "}", ""]
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write("\n".join(out))
    return len(konst.values)


def _eval_signature(fn):
    """``int <name>_eval(const float *restrict x, ..., float *restrict out)``: the arrays directly.

    ``out`` holds the outputs one after the other (``u`` then ``z_next``,
    then ``margin``): one pointer register in the step, not one per output.
    """
    ins = [f"const float *restrict {_ARGUMENTS[i]}" for i in range(fn.n_in())]
    return f"int {fn.name()}_eval({', '.join(ins + ['float *restrict out'])})"


def _inputs_used(low):
    return {low.graph.value(i) for i in low.live if low.graph.op(i) == "in"}


def _write_h(fn, path, n_constants):
    name = fn.name()
    guard = f"{name.upper()}_H"
    sizes = dict(ARG=fn.sz_arg(), RES=fn.sz_res(), IW=0, W=0)
    ins = ", ".join(f"{fn.name_in(i)}[{fn.nnz_in(i)}]" for i in range(fn.n_in()))
    outs = ", ".join(f"{fn.name_out(i)}[{fn.nnz_out(i)}]" for i in range(fn.n_out()))
    lines = [
        f"/* {name}: ({ins}) -> ({outs}), float32. Written by {GENERATOR}. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        "#ifndef casadi_real",
        "#define casadi_real float",
        "#endif",
        "#ifndef casadi_int",
        "#define casadi_int int",
        "#endif",
        "",
        "/* arg[i] / res[i]: the inputs and outputs above, in order; iw and w unused */",
    ]
    lines += [f"#define {name}_SZ_{k} {v}" for k, v in sizes.items()]
    if n_constants:
        lines += [
            "",
            "/* The step's float constants. In SRAM (initialised from flash at reset), not",
            " * const, because on the TM4C129 every data read from flash waits 5 cycles",
            " * and an SRAM read none (verify/bench.py); nothing in the controller writes it. */",
            f"#define {name}_N_CONSTANTS {n_constants}",
            f"extern float {name}_constants[{name}_N_CONSTANTS];",
        ]
    lines += [
        "",
        f"int {name}(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);",
        "/* the same with the arrays passed directly (no arg/res vectors; what the wrapper calls):",
        " * the outputs one after the other in out; an input of length 0 may be NULL, no two",
        " * arrays may overlap */",
        _eval_signature(fn) + ";",
        f"int {name}_checkout(void);",
        f"void {name}_release(int mem);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {guard} */",
        "",
    ]
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write("\n".join(lines))


def generate(fn, c_dir):
    """Write ``<fn.name()>.c`` and ``.h`` into ``c_dir``.

    Parameters
    ----------
    fn : casadi.Function
        SX function with inputs ``x, r, z`` (dense vectors) and dense
        outputs, as from :func:`law_function`.
    c_dir : str
        Existing directory.

    Returns
    -------
    tuple of str
        Paths of the generated ``.c`` and ``.h``.

    Raises
    ------
    codegen.CodegenError
        The step uses an operation with no fixed-cost C form here (a power
        with an exponent computed in the step or not an integer, half or
        third; an unknown SX operation), or a constant outside float32.
    """
    if fn.n_in() > 3:
        raise CodegenError(f"{fn.name()}: at most 3 inputs (x, r, z), got {fn.n_in()}")
    for i in range(fn.n_in()):
        if not fn.sparsity_in(i).is_dense():
            raise CodegenError(f"{fn.name()}: input {i} is not dense")
    for i in range(fn.n_out()):
        if not fn.sparsity_out(i).is_dense():
            raise CodegenError(f"{fn.name()}: output {i} is not dense (use law_function)")
    low = lower(fn)
    name = fn.name()
    c_path = os.path.join(c_dir, f"{name}.c")
    h_path = os.path.join(c_dir, f"{name}.h")
    n_constants = _write_c(fn, c_path, low)
    _write_h(fn, h_path, n_constants)
    return c_path, h_path
