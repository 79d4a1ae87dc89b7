"""codegen.casadi_c: the printed step against CasADi in double, its rewrites, and float-only C.

The printed ``<name>.c`` is compiled on its own (no wrapper, no forced
include) into a host library and called through ctypes with the
``arg``/``res`` arrays, so these tests see the printer alone. Tolerance per
output: ``n_ops * eps32 * scale`` with ``n_ops`` the SX instruction count
and ``scale`` the largest ``|output|`` over the samples (the first-order
error bound of float32 arithmetic, as in tests/test_codegen.py), with our
math helpers counted at their ulp bounds (a few ulp, inside that margin).
"""

import ctypes
import re
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import codegen
from codegen import build, casadi_c

EPS32 = float(np.finfo(np.float32).eps)
HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
NEED_ARM = pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found")
N_SAMPLES = 300
#: compile flags of the stand-alone checks: the generated-C warnings and float
#: semantics, without the forced include and without -fsingle-precision-constant
STRICT = list(build.WARN_FLAGS) + ["-ffp-contract=off", "-fno-math-errno", "-O2"]


def _function(name, nx, nz, body):
    x = ca.SX.sym("x", nx)
    r = ca.SX.sym("r", 2)
    z = ca.SX.sym("z", nz)
    u, zn = body(x, r, z)
    return ca.Function(name, [x, r, z], [ca.densify(ca.vertcat(*u)), ca.densify(ca.vertcat(*zn))],
                       ["x", "r", "z"], ["u", "z_next"])


def _every_op(x, r, z):
    """Trig of angles and their sums, powers, min/max, division, roots, comparisons."""
    q1, q2, v = x[0], x[1], x[2]
    c12 = ca.cos(q1 + q2)
    u = [
        ca.sin(q1) * 2.5 + ca.cos(q1) * ca.sin(q2) - 9.81 * c12 + ca.sin(q1 - q2) / 3.0,
        ca.tan(0.3 * ca.fmin(ca.fabs(v), 4.0)) ** 2 + ca.tan(0.3 * ca.fmin(ca.fabs(v), 4.0)) ** 4,
        ca.fmax(v * v, 1e-20) ** (-1.0 / 3.0) + (v * v) ** (1.0 / 3.0) + ca.sqrt(v * v + 1.0) ** 3,
        (v * v + 0.5) ** (1 / 2.7) - (v * v + 0.5) ** (-2.5) + (v * v + 2.0) ** (-1.0 / 2.0),
        ca.if_else(v > r[0], v - r[0], 0.0) + ca.fmax(r[1], -1.0) - 1.0 / (v * v + 1.0),
        1.0 - (1.0 - ca.cos(q2)) + v / 8.0 + x[3] * 0.1 ** 7,
    ]
    return u, [z[0] + 1e-3 * (r[0] - q1), 7.0]


@pytest.fixture(scope="module")
def every_op(tmp_path_factory):
    """The every-op function, printed and built stand-alone (no wrapper)."""
    fn = _function("tst_law", 4, 1, _every_op)
    d = tmp_path_factory.mktemp("casadi_c")
    c_path, h_path = casadi_c.generate(fn, str(d))
    so = d / "libtst.so"
    subprocess.run(["gcc", *STRICT, "-fPIC", "-shared", c_path, "-o", str(so)], check=True,
                   capture_output=True, text=True)
    return fn, d, ctypes.CDLL(str(so))


def _call(lib, fn, x, r, z):
    f = ctypes.POINTER(ctypes.c_float)
    ins = [np.ascontiguousarray(a, dtype=np.float32) for a in (x, r, z)]
    outs = [np.zeros(fn.nnz_out(i), dtype=np.float32) for i in range(fn.n_out())]
    arg = (f * 3)(*(a.ctypes.data_as(f) for a in ins))
    res = (f * 2)(*(a.ctypes.data_as(f) for a in outs))
    assert lib.tst_law(arg, res, None, None, 0) == 0
    return outs


def _samples(seed):
    rng = np.random.default_rng(seed)
    for _ in range(N_SAMPLES):
        yield (np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5, 5), rng.uniform(-1, 1)],
               rng.uniform(-3, 3, 2), rng.uniform(-1, 1, 1))


def test_printed_step_matches_casadi_in_double(every_op):
    fn, _, lib = every_op
    got, ref = [], []
    for x, r, z in _samples(1):
        f32 = [np.float32(a).astype(float) for a in (x, r, z)]
        u, zn = _call(lib, fn, x, r, z)
        u_ref, zn_ref = (np.array(v, dtype=float).ravel() for v in fn(*f32))
        got.append(np.r_[u, zn])
        ref.append(np.r_[u_ref, zn_ref])
    got, ref = np.array(got), np.array(ref)
    scale = np.abs(ref).max(axis=0)
    err = np.abs(got - ref).max(axis=0)
    assert np.all(err <= fn.n_instructions() * EPS32 * scale), (err / scale, fn.n_instructions())
    assert got[:, -1].tolist() == [7.0] * N_SAMPLES   # a constant output is written too


def test_rewrites_show_in_the_operation_counts():
    def body(x, r, z):
        a, b = x[0], x[1]
        t = ca.tan(r[0])
        return [ca.sin(a) * ca.cos(a) + ca.sin(b) + ca.cos(a + b) + ca.sin(a - b),   # 2 sincos, sums derived
                t ** 2 + t ** 4,                                                    # tz^2 shared: 2 mul, 1 add
                x[2] / 4.0 + x[3] / 3.0,                                            # divisions by constants
                1.0 - (1.0 - ca.cos(b))], []
    counts = casadi_c.operation_counts(_function("ops_law", 4, 0, body))
    # angles a, b and r[0]; a + b and a - b from the sum formulas (4 mul, 2 add each, both halves)
    assert counts["sincos"] == 3
    assert counts.get("div", 0) == 1          # tan = s / c only; x / 4 and x / 3 became multiplies
    # sin a cos a: 1; the sum formulas: sa cb, ca sb, ca cb, sa sb, shared by a + b and a - b and only
    # the halves used (cos(a + b), sin(a - b)): 4; t^2 and (t^2)^2: 2; x / 4, x / 3: 2
    assert counts["mul"] == 1 + 4 + 2 + 2
    assert "call:powf" not in counts and "minmax" not in counts


def test_rewrites_count_exactly_on_a_small_case():
    def body(x, r, z):
        return [x[0] ** 4 + x[0] ** 2, x[1] / 5.0, ca.fmin(x[2], 2.0), ca.constpow(x[3], 1.0 / 3.0)], []
    counts = casadi_c.operation_counts(_function("small_law", 4, 0, body))
    # 1/5 is read from the constant table, 2.0 is a VMOV immediate
    assert counts == {"add": 1, "cbrt": 1, "constants": 1, "immediates": 1, "inputs": 4, "minmax": 1, "mul": 3,
                      "outputs": 4}


def test_the_file_is_float32_by_itself(every_op):
    """No double literal, no double libm call, no NULL test, no library min/max/pow/trig."""
    fn, d, _ = every_op
    text = (d / "tst_law.c").read_text()
    body = text[text.index("int tst_law_eval("):]
    for banned in (r"arg\[\d\] \?", r"res\[\d\] ?!= ?0", r"\bsinf?\(", r"\bcosf?\(", r"\btanf?\(",
                   r"\bpowf?\(", r"\bfminf?\(", r"\bfmaxf?\(", r"#define", r"\bdouble\b"):
        assert not re.search(banned, body), banned
    # every literal is a float literal
    literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)(f?)", body)
    assert literals and all(suffix == "f" for _, suffix in literals), literals[:5]


def test_strict_flags_pass_without_the_forced_include(every_op, tmp_path):
    fn, d, _ = every_op
    cmd = ["gcc", *STRICT, "-c", str(d / "tst_law.c"), "-o", str(tmp_path / "a.o")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@NEED_ARM
def test_target_object_is_the_same_with_or_without_the_build_helpers(every_op, tmp_path):
    """-fsingle-precision-constant and the forced include change nothing: a copied c/ builds the same."""
    fn, d, _ = every_op
    (d / "tst_f32.h").write_text("#include <math.h>\n")
    dumps = []
    for extra, name in (([], "plain"), (["-fsingle-precision-constant", "-include", str(d / "tst_f32.h")], "build")):
        obj = tmp_path / f"{name}.o"
        subprocess.run([build.TARGET_CC, *build.TARGET_FLAGS, *STRICT, *extra, "-c", str(d / "tst_law.c"),
                        "-o", str(obj)], check=True, capture_output=True, text=True)
        dumps.append(subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], capture_output=True,
                                    text=True, check=True).stdout.split("\n", 3)[-1])
    assert dumps[0] == dumps[1]
    body = dumps[0].split("<tst_law_eval>:\n", 1)[1].split("\n\n", 1)[0]
    assert "bl\t" not in body   # straight-line: no call at all (helpers inlined, no libm)
    # the CasADi-convention entry only forwards to it
    assert dumps[0].split("<tst_law>:\n", 1)[1].split("\n\n", 1)[0].count("bl\t") == 1


def test_regeneration_is_byte_identical(tmp_path):
    texts = []
    for k in range(2):
        fn = _function("tst_law", 4, 1, _every_op)
        out = tmp_path / str(k)
        out.mkdir()
        casadi_c.generate(fn, str(out))
        texts.append(((out / "tst_law.c").read_bytes(), (out / "tst_law.h").read_bytes()))
    assert texts[0] == texts[1]


def test_a_computed_exponent_is_refused(tmp_path):
    fn = _function("bad_law", 4, 0, lambda x, r, z: ([x[0] ** x[1]], []))
    with pytest.raises(codegen.CodegenError, match="exponent"):
        casadi_c.generate(fn, str(tmp_path))


def test_header_carries_the_calling_contract(every_op):
    fn, d, _ = every_op
    h = (d / "tst_law.h").read_text()
    for macro, value in (("SZ_ARG", 3), ("SZ_RES", 2), ("SZ_IW", 0), ("SZ_W", 0)):
        assert f"#define tst_law_{macro} {value}" in h
    assert "int tst_law_checkout(void);" in h and "extern float tst_law_constants[" in h


def test_an_angle_from_another_angles_sincos_is_printed_after_it(tmp_path):
    """sin(0.5 cos q1 + q2) needs cos q1 first: the sincos blocks follow the angles' dependencies."""
    def body(x, r, z):
        return [ca.sin(0.5 * ca.cos(x[0]) + x[1]) * ca.sin(x[0]), ca.cos(ca.acos(0.3 * ca.sin(x[1])))], [z[0]]

    fn = _function("tst_law", 2, 1, body)
    c_path, _ = casadi_c.generate(fn, str(tmp_path))
    so = tmp_path / "libdep.so"
    subprocess.run(["gcc", *STRICT, "-fPIC", "-shared", c_path, "-o", str(so), "-lm"], check=True,
                   capture_output=True, text=True)
    lib = ctypes.CDLL(str(so))
    assert casadi_c.operation_counts(fn)["sincos"] == 4
    for x, r, z in _samples(5):
        x, z = x[:2], z
        f32 = [np.float32(a).astype(float) for a in (x, r, z)]
        u, _ = _call(lib, fn, x, r, z)
        u_ref = np.array(fn(*f32)[0], dtype=float).ravel()
        np.testing.assert_allclose(u, u_ref, rtol=0, atol=fn.n_instructions() * EPS32)


def test_nonfinite_reaching_inputs_follow_the_ieee_rules():
    """Through +, -, x, a numerator, sqrt, |.|, sin/cos a NaN or Inf always arrives; through a denominator,
    a min/max or a select it may not, and an unused or multiplied-by-0 input never does."""
    def body(x, r, z):
        return [x[0] * x[1] - ca.sqrt(ca.fabs(x[2])), ca.sin(r[0]) + 1.0 / x[3], ca.fmin(x[4], 2.0) + 0.0 * x[5]], [z[0]]

    fn = _function("nf_law", 7, 1, body)
    got = casadi_c.nonfinite_reaching_inputs(fn)
    assert got == {(0, 0), (0, 1), (0, 2), (1, 0), (2, 0)}
    # and the printed law does what the set says, in float32
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        c_path, _ = casadi_c.generate(fn, tmp)
        so = f"{tmp}/libnf.so"
        subprocess.run(["gcc", *STRICT, "-fPIC", "-shared", c_path, "-o", so, "-lm"], check=True,
                       capture_output=True, text=True)
        lib = ctypes.CDLL(so)
        base = [np.array([0.5, -1.5, 2.0, 4.0, 1.0, 3.0, 0.25]), np.array([0.3, 0.0]), np.array([0.1])]
        for arg, n in ((0, 7), (1, 2), (2, 1)):
            for e in range(n):
                for bad in (np.nan, np.inf, -np.inf):
                    ins = [a.copy() for a in base]
                    ins[arg][e] = bad
                    f = ctypes.POINTER(ctypes.c_float)
                    a32 = [np.ascontiguousarray(a, dtype=np.float32) for a in ins]
                    outs = [np.zeros(fn.nnz_out(i), dtype=np.float32) for i in range(fn.n_out())]
                    lib.nf_law((f * 3)(*(a.ctypes.data_as(f) for a in a32)),
                               (f * 2)(*(o.ctypes.data_as(f) for o in outs)), None, None, 0)
                    if (arg, e) in got:
                        assert not np.all(np.isfinite(np.r_[outs[0], outs[1]])), (arg, e, bad, outs)
