"""verify.checks.step_bound: the per-sample float32 bound holds, is not loose, and catches small printed errors.

Against something independent each: the generated C of a small hand-made
law against the same formula evaluated in long double (x86-64's 64-bit
significand, 2^-64 unit roundoff: 'exact' beside float32's 2^-24); a real
design's generated C against its independent numpy step, as printed and
with one printed constant 1000 ulps off or a sincos coefficient 1 % off
(both passed the fixed 1e-4 tolerance the bound replaced); the sincos
error constant against a sweep of the C helper itself.
"""

import ctypes
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import codegen
from codegen import casadi_c, fastmath
from codegen.cfloat import c_float
from codegen.spec import law_spec
from codegen.host import HostController
from synth.law import Law
from verify.checks import tolerances
from verify.checks.per_step import host_step_from_state, per_step_comparison
from verify.loops.closed_loop import simulate
from verify.driver.pipeline import prepare
from verify.checks.step_bound import ratio_figures, step_error_bound
from tests.codegen_laws import shared_library

DESIGNS = Path(__file__).resolve().parent.parent / "designs"
#: the fixed per-step tolerance the bound replaced (fraction of the input scale)
OLD_FIXED_TOLERANCE = 1e-4
LONG = np.longdouble
EXACT_ENOUGH = np.finfo(LONG).nmant >= 63   # x86-64 long double; else float64 is the 'exact'


# ---------------------------------------------------------------------------
# A hand-made law with one of each printed operation
# ---------------------------------------------------------------------------

def _tiny(x, r, *, sin, cos, sqrt, cbrt, power, fmin, select):
    """u = f(x, r): products, sums, sin/cos (of a sum: the sum formulas), /const, /x, sqrt,
    x^3, x^(1/3), x^0.7 (powc), min and an if-else. Numbers ours, for the test."""
    x0, x1, x2, r0 = x[0], x[1], x[2], r[0]
    s = x2 * x2
    u0 = 3.7 * x0 * x1 + sin(x0 + x1) - x2 / 0.3 + r0 * cos(x0) + 2.5 * sin(x1)
    u1 = sqrt(s + 1.5) * cos(x1) + x0 * x0 * x0 - cbrt(s + 0.1) + power(s + 0.2, 0.7)
    u2 = select(x0, x1, x0 * x2, x1 - x2) + fmin(x0, x1) / (s + 0.5) - 7.25 * r0 * sin(x0)
    return u0, u1, u2


def _tiny_law():
    x, r, z = ca.SX.sym("x", 3), ca.SX.sym("r", 1), ca.SX.sym("z", 0)
    u = _tiny(x, r, sin=ca.sin, cos=ca.cos, sqrt=ca.sqrt, cbrt=lambda a: a ** (1.0 / 3.0),
              power=lambda a, c: a ** c, fmin=ca.fmin, select=lambda a, b, p, q: ca.if_else(a > b, p, q))
    step = ca.Function("tinyb", [x, r, z], [ca.vertcat(*u), ca.SX(0, 1)], ["x", "r", "z"], ["u", "z_next"])
    return Law(name="tinyb", step=step, numpy_step=None, z0=np.zeros(0), u_min=-np.full(3, 1e3),
               u_max=np.full(3, 1e3), u_safe=np.zeros(3), period=1e-3, z_min=np.zeros(0), z_max=np.zeros(0),
               x_names=("x0", "x1", "x2"), r_names=("r0",), z_names=(), u_names=("u0", "u1", "u2"),
               source="test law (no paper)")


def _tiny_exact(X, R):
    T = LONG if EXACT_ENOUGH else np.float64
    X, R = X.astype(T), R.astype(T)
    u = _tiny(X.T, R.T, sin=np.sin, cos=np.cos, sqrt=np.sqrt, cbrt=np.cbrt, power=lambda a, c: np.power(a, T(c)),
              fmin=np.minimum, select=lambda a, b, p, q: np.where(a > b, p, q))
    return np.stack(u, axis=1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    law = _tiny_law()
    art = codegen.emit(law, tmp_path_factory.mktemp("tiny") / "c", prefix="tinyb", target=False)
    rng = np.random.default_rng(190)
    n = 20_000
    X = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)])
    # a tenth of the rows with x0, x1 within float32 rounding of each other: the if-else may flip
    k = n // 10
    X[:k, 1] = X[:k, 0] * (1.0 + 1e-8 * rng.standard_normal(k))
    R = rng.uniform(-5, 5, (n, 1))
    return law, art, X, R


def test_the_printed_graph_has_every_operation_the_tiny_law_means_to_test(tiny):
    law = tiny[0]
    counts = casadi_c.operation_counts(casadi_c.law_function(law_spec(law, "tinyb")))
    for kind in ("add", "mul", "div", "sqrt", "minmax", "compare", "select", "sincos", "cbrt", "powc"):
        assert counts.get(kind, 0) > 0, (kind, counts)
    assert counts["sincos"] == 2      # sin(x0 + x1) from the sum formulas


def test_the_bound_holds_on_the_tiny_law_against_an_exact_evaluation(tiny):
    law, art, X, R = tiny
    Z = np.zeros((len(X), 0))
    u_c, _ = host_step_from_state(HostController(art)).many(X, R, Z)
    err = np.abs((u_c.astype(LONG) - _tiny_exact(X, R))).astype(np.float64)
    bound = step_error_bound(law, X, R, Z)
    assert np.all(np.isfinite(bound)) and np.all(err <= bound), ratio_figures(err, bound)
    # and it is not absurdly loose: within a factor 1e4 of the measured error (median over samples)
    ratio = err / bound
    for i in range(law.nu):
        assert np.median(ratio[:, i]) > 1e-4, (i, np.median(ratio[:, i]))
    assert ratio.max() > 0.05     # somewhere it is nearly reached


def test_a_flipped_branch_is_in_the_bound_and_a_decided_one_is_not(tiny):
    """Where the float32 comparison of x0 and x1 differs from the exact one the if-else takes the other
    branch: the bound holds its |branch difference|; where x0 and x1 are far apart it does not."""
    law, _, X, R = tiny
    bound = step_error_bound(law, X, R, np.zeros((len(X), 0)))
    x32 = X.astype(np.float32)
    flipped = (x32[:, 0] > x32[:, 1]) != (X[:, 0] > X[:, 1])
    gap = np.abs(X[:, 0] * X[:, 2] - (X[:, 1] - X[:, 2]))
    assert flipped.sum() > 100 and np.all(bound[flipped, 2] >= gap[flipped])
    far = np.abs(X[:, 0] - X[:, 1]) > 1e-3
    assert np.all(bound[far, 2] < 1e-4 * (1.0 + gap[far]))


def test_no_bound_is_claimed_past_the_sincos_domain(tiny):
    law = tiny[0]
    X = np.array([[1.0, 0.5, 0.2], [fastmath.SINCOS_DOMAIN + 10.0, 0.5, 0.2]])
    b = step_error_bound(law, X, np.zeros((2, 1)), np.zeros((2, 0)))
    assert np.all(np.isfinite(b[0])) and np.isinf(b[1, 0])
    assert ratio_figures(np.zeros((2, 3)), b)["pass"] is False


# ---------------------------------------------------------------------------
# A real design: holds as printed, fails on a small printed error
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def arm2(tmp_path_factory):
    st = prepare(DESIGNS / "arm2_pdff.toml", duration=0.5)
    art = codegen.emit(st.law, tmp_path_factory.mktemp("arm2") / "c", prefix="arm2pd", target=False)
    traj = simulate(st.scenario, HostController(art))
    return st, traj, tmp_path_factory


def _emit_and_compare(arm2, tag):
    st, traj, factory = arm2
    art = codegen.emit(st.law, factory.mktemp(tag) / "c", prefix="arm2pd", target=False)
    return per_step_comparison(st.law, traj, host_step_from_state(HostController(art))), art


def test_the_bound_holds_on_the_real_step(arm2):
    m, _ = _emit_and_compare(arm2, "asis")
    b = m["bound"]
    assert m["pass"] and m["samples"] == 500 and b["unbounded"] == 0
    assert 0.01 < b["max_ratio"] <= 1.0, b


def test_a_printed_constant_1000_ulps_off_fails_the_bound(arm2, monkeypatch):
    """g = 9.81 of the gravity torque printed 1000 float32 ulps high (1.0e-4 relative)."""
    target = np.float32(9.81)
    moved = (target.view(np.int32) + 1000).view(np.float32)
    real = casadi_c._Constants.__call__

    def shifted(self, v):
        return real(self, moved if np.float32(v) == target else v)

    monkeypatch.setattr(casadi_c._Constants, "__call__", shifted)
    m, art = _emit_and_compare(arm2, "const")
    law_c = (Path(art.c_dir) / "arm2pd_law.c").read_text()
    assert c_float(float(moved)) in law_c and c_float(float(target)) not in law_c   # the printed file has it
    assert not m["pass"] and m["bound"]["max_ratio"] > 1.0, m["bound"]
    assert m["max_rel_u"] < OLD_FIXED_TOLERANCE                 # the fixed tolerance passed it


def test_a_sincos_coefficient_1_percent_off_fails_the_bound(arm2, monkeypatch):
    """The first sin coefficient of the shared sincos polynomial 1 % off (issue 19)."""
    k = list(fastmath.SINCOS_CONSTANTS)
    i = k.index(fastmath.SIN_COEFFS[0])
    k[i] *= 1.01
    monkeypatch.setattr(fastmath, "SINCOS_CONSTANTS", tuple(k))
    m, _ = _emit_and_compare(arm2, "sincos")
    assert not m["pass"] and m["bound"]["max_ratio"] > 1.0, m["bound"]
    assert m["max_rel_u"] < OLD_FIXED_TOLERANCE


# ---------------------------------------------------------------------------
# The sincos constant against the C helper
# ---------------------------------------------------------------------------

_SWEEP = r"""
#include <math.h>
#include <stdint.h>
#include <string.h>
%(helpers)s

/* largest |sincos - sin|, |sincos - cos| over the floats lo, lo + stride, ... <= hi, and over xs[0..n) */
double t_abs_sweep(float lo, float hi, unsigned stride, const float *xs, int n)
{
    uint32_t a, b, i;
    double worst = 0.0;
    int j;
    memcpy(&a, &lo, sizeof a);
    memcpy(&b, &hi, sizeof b);
    for (i = a; i <= b; i += stride) {
        float x, s, c;
        memcpy(&x, &i, sizeof x);
        t_sincos(x, &s, &c);
        worst = fmax(worst, fmax(fabs((double)s - sin((double)x)), fabs((double)c - cos((double)x))));
        if (b - i < stride) {
            break;
        }
    }
    for (j = 0; j < n; ++j) {
        float s, c;
        t_sincos(xs[j], &s, &c);
        worst = fmax(worst, fmax(fabs((double)s - sin((double)xs[j])), fabs((double)c - cos((double)xs[j]))));
    }
    return worst;
}
"""


def test_the_sincos_constant_bounds_the_helper_and_is_not_loose(tmp_path):
    """Every 13th float32 of [0, 512] and the floats within 64 ulp of each k pi/2 there (the hardest to
    reduce): the absolute error stays within SINCOS_ABS_F32 and reaches 90 % of the stride-1 maximum."""
    lib = shared_library(_SWEEP % {"helpers": fastmath.c_helpers("t", ["sincos"])}, tmp_path, "sweep")
    lib.t_abs_sweep.restype = ctypes.c_double
    lib.t_abs_sweep.argtypes = [ctypes.c_float, ctypes.c_float, ctypes.c_uint, ctypes.c_void_p, ctypes.c_int]
    k = np.arange(1, int(fastmath.SINCOS_DOMAIN / (np.pi / 2)) + 1)
    centre = (k * np.pi / 2).astype(np.float32).view(np.int32)
    xs = np.ascontiguousarray((centre[:, None] + np.arange(-64, 65)[None, :]).ravel().astype(np.int32)
                              .view(np.float32))
    worst = lib.t_abs_sweep(0.0, fastmath.SINCOS_DOMAIN, 13, xs.ctypes.data, xs.size)
    assert worst <= tolerances.SINCOS_ABS_F32, worst
    assert worst >= 0.9 * tolerances.SINCOS_ABS_MEASURED_F32, worst
    assert tolerances.SINCOS_ABS_F32 <= fastmath.SINCOS_MAX_ULP * 2.0 ** -24   # the ulp bound implies it
