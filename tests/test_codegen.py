"""Tests of codegen: the generated C against CasADi in double precision,
the wrapper contract (non-finite guard, fault path, saturation), the build
gates (strict flags, no double on the target, atomic out_dir) and the ARM
build in unicorn against the host build.

Tolerance of the float32 C against the double CasADi evaluation, per step
and per output i: ``|u_c - u_ref| <= n_ops * eps32 * scale_i``, where
``n_ops`` is the number of CasADi instructions of the step and ``scale_i``
the largest ``|u_ref_i|`` over the test inputs (the output scale). This is
the first-order forward error bound of ``n_ops`` float32 operations
(gamma_n ~ n eps) with the output scale standing in for the sum of the
magnitudes of the terms; for the test law it is 73 eps. The inputs are
rounded to float32 before the double evaluation, so input rounding is not
counted: the test measures the arithmetic of the generated code only.
Measured here: about 1.2 eps * scale.
"""

import glob
import json
import os
import re
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

import codegen
from codegen import build, cfloat, fastmath, spec
from codegen.host import (STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_OK,
                          STATUS_SATURATED, HostController)

from synth.law import Law
from verify.checks import tolerances
from tests.codegen_laws import arm_law

EPS32 = float(np.finfo(np.float32).eps)
HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
NEED_ARM = pytest.mark.skipif(
    not HAVE_ARM, reason="arm-none-eabi-gcc not found: install with "
    "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
N_SAMPLES = 200
WIDE = (1e4, 1e4)  # limits that never clip: compares the raw arithmetic


def _samples(seed, n=N_SAMPLES):
    """Seeded random (x, r) for the 2-link arm: angles in [-pi, pi] rad,
    velocities in [-3, 3] rad/s, accelerations in [-10, 10] rad/s^2."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)]
        r = np.r_[rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2),
                  rng.uniform(-10, 10, 2)]
        yield x, r


def _f32(a):
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def _ref(law, x, r, z):
    u, zn = law.step(_f32(x), _f32(r), z)
    return np.array(u, dtype=float).reshape(-1), np.array(zn, dtype=float).reshape(-1)


def _n_ops(law):
    return codegen.casadi_c.law_function(spec.law_spec(law, "t")).n_instructions()


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """Emitted builds, one per (integral, limits) variant, built once."""
    root = tmp_path_factory.mktemp("codegen")
    out = {}
    for key, integral, lim, prefix in (("wide1", True, WIDE, "arm2ct"),
                                       ("wide0", False, WIDE, "arm2ct0"),
                                       ("sat1", True, (150.0, 50.0), "arm2sat")):
        law = arm_law(integral=integral, u_lim=lim)
        out[key] = (law, codegen.emit(law, root / key, prefix=prefix))
    return out


# --------------------------------------------------------------- accuracy

@pytest.mark.parametrize("key", ["wide1", "wide0"])
def test_host_step_matches_casadi_double(builds, key):
    law, art = builds[key]
    ctl = HostController(art)
    rows = []
    for x, r in _samples(seed=1):
        z = ctl.z
        u_ref, z_ref = _ref(law, x, r, z)
        u, status = ctl.step(x, r)
        assert status == STATUS_OK
        rows.append((u, u_ref, ctl.z, z_ref))
    u, u_ref, zc, z_ref = (np.array(c) for c in zip(*rows))
    scale = np.abs(u_ref).max(axis=0)
    tol = _n_ops(law) * EPS32 * scale
    err = np.abs(u - u_ref).max(axis=0)
    assert np.all(err <= tol), (err / (EPS32 * scale), _n_ops(law))
    if law.nz:
        zscale = np.abs(z_ref).max(axis=0)
        assert np.all(np.abs(zc - z_ref).max(axis=0) <= _n_ops(law) * EPS32 * zscale)
    # The state really moved (the test exercised z, not a constant).
    if law.nz:
        assert np.ptp(zc) > 0


def test_saturation_clips_and_flags(builds):
    law, art = builds["sat1"]
    ctl = HostController(art)
    lo, hi = law.u_min.astype(np.float32), law.u_max.astype(np.float32)
    n_sat = n_free = 0
    tol = _n_ops(law) * EPS32 * 600.0  # output scale of this law ~520 N m
    for x, r in _samples(seed=2):
        z = ctl.z
        u_raw, z_ref = _ref(law, x, r, z)
        u, status = ctl.step(x, r)
        assert np.all(u >= lo) and np.all(u <= hi)
        np.testing.assert_allclose(u, np.clip(u_raw, law.u_min, law.u_max), rtol=0, atol=tol)
        # z advances with the unsaturated law's z_next.
        np.testing.assert_allclose(ctl.z, z_ref, rtol=0, atol=tolerances.STATE_ABS_F32)
        outside = (u_raw < law.u_min - tol) | (u_raw > law.u_max + tol)
        inside = (u_raw > law.u_min + tol) & (u_raw < law.u_max - tol)
        if outside.any():
            assert status == STATUS_SATURATED
            n_sat += 1
            # Saturated components sit exactly on the float32 limit.
            assert np.all((u[outside] == lo[outside]) | (u[outside] == hi[outside]))
        elif inside.all():
            assert status == STATUS_OK
            n_free += 1
    assert n_sat > 20 and n_free > 20, (n_sat, n_free)
    print("saturated", n_sat, "free", n_free)


# ------------------------------------------------------- non-finite / fault

@pytest.mark.parametrize("key", ["wide1", "wide0"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_input_gives_u_safe_and_keeps_state(builds, key, bad):
    law, art = builds[key]
    ctl = HostController(art)
    x0, r0 = next(_samples(seed=3))
    ctl.step(x0, r0)  # move z away from z0 first
    for which, n in (("x", law.nx), ("r", law.nr)):
        for i in range(n):
            x, r = x0.copy(), r0.copy()
            (x if which == "x" else r)[i] = bad
            z_before = ctl._state.raw
            u, status = ctl.step(x, r)
            assert status == STATUS_NONFINITE_INPUT, (which, i)
            np.testing.assert_array_equal(u, law.u_safe)
            assert ctl._state.raw == z_before  # byte for byte
    # A finite sample afterwards runs normally from the kept state.
    u_ref, _ = _ref(law, x0, r0, ctl.z)
    u, status = ctl.step(x0, r0)
    assert status == STATUS_OK
    np.testing.assert_allclose(u, u_ref, rtol=tolerances.HOST_STEP_REL_F32)


def _fault_law():
    # u = 1 / x0 (Inf at x0 = 0, our choice to provoke the fault path),
    # z_next = z + x0 within [-10, 10]; u_safe nonzero to tell it from a
    # zeroed output.
    x = ca.SX.sym("x", 1)
    r = ca.SX.sym("r", 1)
    z = ca.SX.sym("z", 1)
    step = ca.Function("fault", [x, r, z], [ca.vertcat(1 / x[0], r[0]), z + x[0]],
                       ["x", "r", "z"], ["u", "z_next"])
    return Law(name="fault", step=step, numpy_step=None, z0=np.array([2.0]), z_min=-10.0, z_max=10.0,
                   u_min=np.array([-5.0, -5.0]), u_max=np.array([5.0, 5.0]),
                   u_safe=np.array([0.5, -0.25]), period=0.01,
                   x_names=("a",), r_names=("b",), z_names=("c",), u_names=("d", "e"),
                   source="codegen test law (no paper)")


def test_nonfinite_law_output_is_fault(tmp_path):
    law = _fault_law()
    ctl = HostController(codegen.emit(law, tmp_path / "f", prefix="flt", target=False))
    u, status = ctl.step([0.5], [1.0])
    assert status == STATUS_OK
    np.testing.assert_allclose(u, [2.0, 1.0])
    np.testing.assert_allclose(ctl.z, [2.5])
    u, status = ctl.step([0.0], [1.0])  # 1/0 = Inf
    assert status == STATUS_FAULT
    np.testing.assert_array_equal(u, [0.5, -0.25])
    np.testing.assert_allclose(ctl.z, [2.5])
    u, status = ctl.step([0.1], [9.0])  # 10 > 5 and 9 > 5: both clipped
    assert status == STATUS_SATURATED
    np.testing.assert_array_equal(u, [5.0, 5.0])
    ctl.reset()
    np.testing.assert_array_equal(ctl.z, [2.0])


# ------------------------------------------------------ determinism, files

def _sources(out_dir):
    files = sorted(glob.glob(os.path.join(out_dir, "c", "*")) +
                   glob.glob(os.path.join(out_dir, "firmware", "*.c")) +
                   glob.glob(os.path.join(out_dir, "firmware", "*.ld")))
    return {os.path.relpath(f, out_dir): open(f, "rb").read() for f in files}


def test_regeneration_is_byte_identical(tmp_path):
    # A fresh law object (new CasADi function) with the same content.
    a = codegen.emit(arm_law(), tmp_path / "a", prefix="arm2ct", target=False)
    b = codegen.emit(arm_law(), tmp_path / "b", prefix="arm2ct", target=False)
    sa, sb = _sources(a.out_dir), _sources(b.out_dir)
    assert len(sa) == 8 and sa == sb
    assert a.digest == b.digest
    # Re-emitting into the same directory also reproduces it.
    c = codegen.emit(arm_law(), tmp_path / "a", prefix="arm2ct", target=False)
    assert _sources(c.out_dir) == sa
    # No date or time anywhere; the digest is in every rendered file.
    for name, text in sa.items():
        assert not re.search(rb"\b(19|20)\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", text), name
        if "_law." not in name:
            assert a.digest.encode() in text, name
    # A different number gives a different digest (the digest can fail).
    d = codegen.emit(arm_law(u_lim=(41.0, 20.0)), tmp_path / "d", prefix="arm2ct",
                     target=False)
    assert d.digest != a.digest


def test_float_literals_shortest_round_trip(builds):
    _, art = builds["sat1"]
    text = open(os.path.join(art.c_dir, "arm2sat_controller.c")).read()
    assert "{ 0.1f }" in text and "{ -150.0f, -50.0f }" in text
    assert not re.search(r"\d\.\d{10,}", text)  # no '%.16f'-style digits
    rng = np.random.default_rng(4)
    vals = np.concatenate([rng.standard_normal(2000) * 10.0 ** rng.integers(-30, 30, 2000),
                           [0.0, -0.0, 1e-45, 3.4028235e38, 0.1, 1 / 3]]).astype(np.float32)
    for v in vals:
        lit = cfloat.c_float(v)
        assert lit.endswith("f") and ("." in lit or "e" in lit)
        assert np.float32(float(lit[:-1])).tobytes() == v.tobytes(), lit
        # Shortest: float32 needs at most 9 significant digits.
        assert len(re.sub(r"[^0-9]", "", lit.split("e")[0]).lstrip("0")) <= 9, lit


def test_manifest(builds):
    law, art = builds["wide1"]
    man = json.load(open(art.manifest))
    assert man["prefix"] == "arm2ct" and man["digest"] == art.digest
    assert (man["nx"], man["nr"], man["nz"], man["nu"]) == (4, 6, 1, 2)
    assert man["period"] == law.period
    assert man["systick"]["reload"] == 120_000 - 1 and man["systick"]["ticks_per_step"] == 1
    for flag in ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
                 "-Wdouble-promotion", "-Wfloat-conversion"):
        assert flag in man["flags"]["warnings"]
    assert "-ffp-contract=off" in man["flags"]["fp"]
    for rel, digest in man["files"].items():
        path = os.path.join(art.out_dir, rel)
        assert codegen.render.sha256_file(path) == digest, rel
    assert "c/arm2ct_law.c" in man["files"] and "host/libarm2ct.so" in man["files"]
    w = man["wrapper"]  # the hardening, stated (tests/test_hardening.py runs it)
    assert w["fault_reinit_steps"] == spec.FAULT_REINIT_STEPS and w["z_reject_widths"] == spec.Z_REJECT_WIDTHS
    assert w["status_flags"] == {name: value for name, value, _ in spec.STATUS_FLAGS}
    assert np.float32(w["z_min"]).tolist() == law.z_min.astype(np.float32).tolist()
    if HAVE_ARM:
        assert man["target"] == "built"
        elf = man["sizes"]["elf"]
        assert elf["text"] > 0 and man["sizes"]["footprint"]["fits"]
        assert man["sizes"]["footprint"]["flash_bytes"] == elf["text"] + elf["data"]
        assert man["sizes"]["controller_objects"]["total"]["text"] > 0
        assert art.sizes == man["sizes"]


def test_exported_symbols_carry_the_prefix(builds):
    _, art = builds["wide1"]
    out = subprocess.run(["nm", "-D", "--defined-only", art.host_lib],
                         capture_output=True, text=True, check=True).stdout
    names = {ln.split()[-1] for ln in out.splitlines()
             if ln.split() and ln.split()[-2] in "TDBR"}
    assert names and all(n.startswith("arm2ct_") for n in names), sorted(names)
    if HAVE_ARM:
        for obj in glob.glob(os.path.join(art.out_dir, "firmware", "obj", "*.o")):
            out = subprocess.run(["arm-none-eabi-nm", "-g", "--defined-only", obj],
                                 capture_output=True, text=True, check=True).stdout
            names = [ln.split()[-1] for ln in out.splitlines() if ln.strip()]
            assert names and all(n.startswith("arm2ct_") for n in names), (obj, names)


# ------------------------------------------------------------- build gates

_DOUBLE_RE = re.compile(
    r"^(__aeabi_d\w+|__aeabi_\w+2d|__\w+df[23]|__extendsfdf2|__truncdfsf2|"
    r"sin|cos|tan|atan|atan2|sqrt|exp|log|pow|fabs|fmin|fmax|floor|ceil|fmod|tanh|"
    r"__ieee754_(sin|cos|sqrt|rem_pio2|exp|log|pow|atan2)|__kernel_(sin|cos|tan|rem_pio2))$")


def _nm_names(elf):
    out = subprocess.run(["arm-none-eabi-nm", elf], capture_output=True, text=True,
                         check=True).stdout
    return {ln.split()[-1] for ln in out.splitlines() if ln.strip()}


@NEED_ARM
@pytest.mark.parametrize("key", ["wide1", "wide0"])
def test_target_elf_has_no_double_symbols(builds, key):
    _, art = builds[key]
    names = _nm_names(art.target_elf)
    # the law's trig is its own (codegen.fastmath): neither libm's float nor its double functions
    assert not fastmath.library_math_symbols(names)
    assert not [n for n in names if _DOUBLE_RE.match(n)]
    assert not names & {"malloc", "free", "_sbrk", "_sbrk_r"}


@NEED_ARM
def test_double_gate_catches_the_leak(builds, tmp_path):
    """An extra file calling double sin() links the double libm: the gate raises and names it."""
    _, art = builds["wide1"]
    root = tmp_path / "leak"
    shutil.copytree(art.out_dir, root)
    p = "arm2ct"
    fl = build.flag_sets(p)
    (root / "c" / "leak.c").write_text("#include <math.h>\ndouble arm2ct_leak(double v);\n"
                                       "double arm2ct_leak(double v) { return sin(v); }\n")
    objs = []
    for src in (f"c/{p}_law.c", f"c/{p}_controller.c", f"firmware/{p}_startup.c", f"firmware/{p}_main.c",
                "c/leak.c"):
        obj = f"{src}.leak.o"
        build.run(["arm-none-eabi-gcc", "-std=c99", "-Ic", "-ffp-contract=off"]
                  + fl["target_cc"] + ["-c", src, "-o", obj], str(root))
        objs.append(obj)
    build.run(["arm-none-eabi-gcc"] + fl["target_cc"] + ["-Wl,-u,arm2ct_leak", "-o", "leak.elf"] + objs
              + fl["target_ld"], str(root))
    with pytest.raises(codegen.CodegenError, match=r"__aeabi_\w*d|sin"):
        build.gate_symbols("leak.elf", str(root))
    assert "sin" in _nm_names(str(root / "leak.elf"))


def test_forbidden_symbol_classifier():
    double, heap = build.forbidden_symbols(
        ["sinf", "cosf", "sqrtf", "__ieee754_rem_pio2f", "__kernel_sinf", "__aeabi_fmul",
         "__aeabi_f2iz", "sin", "__aeabi_dmul", "__aeabi_f2d", "__aeabi_i2d", "__muldf3",
         "__extendsfdf2", "__ieee754_sqrt", "__kernel_rem_pio2", "malloc", "arm2ct_step"])
    assert double == sorted(["sin", "__aeabi_dmul", "__aeabi_f2d", "__aeabi_i2d",
                             "__muldf3", "__extendsfdf2", "__ieee754_sqrt",
                             "__kernel_rem_pio2"])
    assert heap == ["malloc"]


# ------------------------------------------------------------ input errors

@pytest.mark.parametrize("bad", ["Arm2", "2arm", "arm-2", "a" * 25, "", "int",
                                 "__x", "arm 2", None, 7])
def test_invalid_prefix_raises(tmp_path, bad):
    with pytest.raises(ValueError, match="C identifier, lowercase, <= 24 chars"):
        codegen.emit(arm_law(), tmp_path / "p", prefix=bad)
    assert not os.path.exists(tmp_path / "p")


def test_prefix_is_keyword_only_and_valid_edge(tmp_path):
    with pytest.raises(TypeError):
        codegen.emit(arm_law(), tmp_path / "p", "arm2")  # positional prefix: refused
    assert spec.check_prefix("a" * 24) == "a" * 24
    assert spec.check_prefix("_a1") == "_a1"


def test_invalid_law_numbers_raise(tmp_path):
    base = arm_law()
    import dataclasses
    for change, msg in ((dict(u_safe=np.array([99.0, 0.0])), "u_safe"),
                        (dict(u_min=np.array([1.0, 0.0]), u_max=np.array([0.0, 1.0])), "u_min"),
                        (dict(z0=np.array([np.nan])), "z0"),
                        (dict(period=0.0), "period")):
        with pytest.raises(ValueError, match=msg):
            codegen.emit(dataclasses.replace(base, **change), tmp_path / "p", prefix="x")
    assert not os.path.exists(tmp_path / "p")


class _DuckLaw:
    """A law read by attribute (codegen.spec's duck typing) with some attributes replaced."""

    def __init__(self, law, **replaced):
        self._law, self._replaced = law, replaced

    def __getattr__(self, name):
        return self._replaced[name] if name in self._replaced else getattr(self._law, name)


def test_spec_checks_the_z_range():
    """codegen validates the range itself (a duck-typed law skips synth.law.Law's checks)."""
    base = arm_law()
    for change, msg in ((dict(z_min=None), "z_min is not given"),
                        (dict(z_max=None), "z_max is not given"),
                        (dict(z_min=np.array([np.nan])), "z_min contains NaN"),
                        (dict(z_min=np.array([1.0]), z_max=np.array([-1.0])), "z_min > law.z_max"),
                        (dict(z0=np.array([5.0])), "z0 .* within"),
                        (dict(z_min=np.zeros(2)), "shape")):
        with pytest.raises(ValueError, match=msg):
            spec.law_spec(_DuckLaw(base, **change), "x")
    nostate = spec.law_spec(_DuckLaw(arm_law(integral=False), z_min=None, z_max=None), "x")
    assert nostate.z_min.shape == (0,) and nostate.z_max.shape == (0,)


def test_infinite_z_range_becomes_flt_max(tmp_path):
    """An unbounded z entry is held at +-FLT_MAX and never refused: the wrapper only keeps it finite."""
    import dataclasses
    law = dataclasses.replace(arm_law(), z_min=-np.inf, z_max=np.inf)
    s = spec.law_spec(law, "infz")
    assert s.z_min.tolist() == [-cfloat.FLT_MAX] and any("z_min: infinite" in n for n in s.notes)
    lo, hi = spec.z_reject_bounds(s)
    assert lo.tolist() == [-cfloat.FLT_MAX] and hi.tolist() == [cfloat.FLT_MAX]
    ctl = HostController(codegen.emit(law, tmp_path / "o", prefix="infz", target=False))
    ctl.set_z([1e30])
    u, status = ctl.step(np.zeros(4), np.zeros(6))
    assert status == STATUS_SATURATED and ctl.z[0] == np.float32(1e30)


# ----------------------------------------------------- atomic out_dir

def _leftovers(parent):
    return [n for n in os.listdir(parent) if n.startswith(".")]


def test_failed_build_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(build, "HOST_CC", "false")
    with pytest.raises(codegen.CodegenError, match="command failed"):
        codegen.emit(arm_law(), tmp_path / "out", prefix="arm2ct")
    assert not os.path.exists(tmp_path / "out")
    assert _leftovers(tmp_path) == []


@NEED_ARM
def test_failed_rebuild_keeps_previous_build(tmp_path, monkeypatch):
    art = codegen.emit(arm_law(), tmp_path / "out", prefix="arm2ct")
    with open(tmp_path / "out" / "report.md", "w") as fh:
        fh.write("not codegen's\n")
    before = open(art.manifest, "rb").read()
    monkeypatch.setattr(build, "TARGET_CC", "false")  # host builds, target fails
    with pytest.raises(codegen.CodegenError):
        codegen.emit(arm_law(u_lim=(1.0, 1.0)), tmp_path / "out", prefix="arm2ct")
    assert open(art.manifest, "rb").read() == before
    assert os.path.isfile(art.target_elf)
    assert _leftovers(tmp_path) == []
    monkeypatch.undo()
    # A successful rebuild replaces codegen's entries and keeps the others.
    art2 = codegen.emit(arm_law(u_lim=(1.0, 1.0)), tmp_path / "out", prefix="arm2ct")
    assert art2.digest != art.digest
    assert open(tmp_path / "out" / "report.md").read() == "not codegen's\n"
    assert _leftovers(tmp_path) == []


def test_missing_cross_compiler_is_loud(tmp_path, monkeypatch):
    monkeypatch.setattr(build, "TARGET_CC", "arm-none-eabi-gcc-does-not-exist")
    with pytest.warns(RuntimeWarning, match="arm-none-eabi-gcc not found"):
        art = codegen.emit(arm_law(), tmp_path / "out", prefix="arm2ct")
    assert art.target_elf is None and art.sizes == {}
    man = json.load(open(art.manifest))
    assert man["target"].startswith("skipped: arm-none-eabi-gcc not found; install with "
                                    "apt-get install gcc-arm-none-eabi")
    assert not os.path.exists(tmp_path / "out" / "firmware" / "arm2ct.elf")
    HostController(art).step(np.zeros(4), np.zeros(6))  # the host side still works


@NEED_ARM
def test_a_cross_compiler_without_newlib_is_told_before_compiling(tmp_path, monkeypatch):
    """gcc-arm-none-eabi without libnewlib-arm-none-eabi (issue 29): the package is named before anything compiles.

    The machine is played by a wrapper of the real compiler that sees gcc's own headers only; without the
    check it fails as such a machine does, on gcc's ``fatal error: math.h``.
    """
    import warnings

    from verify.driver.refusals import Row, machine_compiler

    cc = machine_compiler(Row("", "", "", "", "", "", machine="no newlib"), tmp_path)
    src = tmp_path / "m.c"
    src.write_text("#include <math.h>\nfloat f(float x) { return sqrtf(x); }\n")
    raw = subprocess.run([str(cc), "-mcpu=cortex-m4", "-mthumb", "-c", str(src), "-o", str(tmp_path / "m.o")],
                         capture_output=True, text=True)
    assert raw.returncode != 0 and "fatal error: math.h: No such file or directory" in raw.stderr
    monkeypatch.setattr(build, "TARGET_CC", str(cc))
    order = []
    host, target = build.build_host, build.build_target
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        monkeypatch.setattr(build, "build_host", lambda *a, **k: (order.append(f"host after {len(seen)} warning"),
                                                                  host(*a, **k))[1])
        monkeypatch.setattr(build, "build_target", lambda *a, **k: (order.append("target"), target(*a, **k))[1])
        art = codegen.emit(arm_law(), tmp_path / "out", prefix="arm2ct")
    text = "; ".join(str(w.message) for w in seen if issubclass(w.category, RuntimeWarning))
    assert "install newlib with apt-get install libnewlib-arm-none-eabi" in text, text
    assert "math.h" in text and "string.h" in text and "nano.specs" in text
    assert order == ["host after 1 warning"]  # told before the first compile; the target was never compiled
    assert art.target_elf is None and json.load(open(art.manifest))["target"] == text
    assert not glob.glob(str(tmp_path / "out" / "firmware" / "**" / "*.o"), recursive=True)
    HostController(art).step(np.zeros(4), np.zeros(6))  # the host side still works
    monkeypatch.setattr(build, "TARGET_CC", "arm-none-eabi-gcc")
    assert build.target_toolchain_problem() is None  # this machine's own compiler has its C library


def test_host_controller_loads_the_current_build(tmp_path):
    """Rebuilding into the same directory and loading again runs the new
    code (no stale dlopen cache)."""
    a = codegen.emit(arm_law(u_lim=(1.0, 1.0)), tmp_path / "o", prefix="arm2ct", target=False)
    ca_ = HostController(a)
    b = codegen.emit(arm_law(u_lim=(2.0, 2.0)), tmp_path / "o", prefix="arm2ct", target=False)
    cb = HostController(b)
    x, r = np.array([0.0, 0, 0, 0]), np.array([3.0, 3, 0, 0, 0, 0])
    assert ca_.step(x, r)[0].tolist() == [1.0, 1.0]
    assert cb.step(x, r)[0].tolist() == [2.0, 2.0]
    with pytest.raises(ValueError, match="4 entries"):
        cb.step([0.0], r)


# ----------------------------------------------------- processor in the loop

@NEED_ARM
@pytest.mark.parametrize("key", ["wide1", "wide0", "sat1"])
def test_pil_matches_host_float32(builds, key):
    pytest.importorskip("unicorn")
    from codegen.pil import PilController
    law, art = builds[key]
    host, pil = HostController(art), PilController(art)
    us, ut, counts = [], [], []
    for x, r in _samples(seed=6):
        u_h, s_h = host.step(x, r)
        u_t, s_t = pil.step(x, r)
        assert s_h == s_t
        us.append(u_h)
        ut.append(u_t)
        counts.append(pil.last_instructions)
        np.testing.assert_allclose(pil.z, host.z, rtol=tolerances.PIL_STATE_REL_F32, atol=0)
    us, ut = np.array(us), np.array(ut)
    scale = np.abs(us).max(axis=0)
    # Arithmetic is bit-identical (same flags, no FMA contraction); newlib
    # sinf/cosf differ from glibc by ~1 ulp, scaled by the law's gains.
    assert np.all(np.abs(us - ut).max(axis=0) <= 4 * EPS32 * scale)
    assert np.mean(np.all(us == ut, axis=1)) > 0.8
    # A double leak costs ~13x; the float step is a few hundred.
    assert max(counts) < 1500, max(counts)
    # Non-finite input on the target takes the same path.
    u_t, s_t = pil.step([np.nan, 0, 0, 0], np.zeros(6))
    assert s_t == STATUS_NONFINITE_INPUT and u_t.tolist() == law.u_safe.tolist()


# ------------------------------------------------------------- QEMU boot

HAVE_QEMU = shutil.which("qemu-system-arm") is not None


#: the image without the FPU enable "hangs" when it is still running after this many times the
#: good image's whole QEMU run (boot, 20 steps, exit; build included), and at least HANG_MIN_S
HANG_FACTOR = 4.0
HANG_MIN_S = 1.0


@NEED_ARM
@pytest.mark.skipif(not HAVE_QEMU, reason="qemu-system-arm not found: apt-get install "
                    "qemu-system-arm")
def test_firmware_boots_in_qemu_and_needs_the_fpu_enable(builds, tmp_path):
    """The firmware's own startup runs the SysTick loop for 20 steps in
    QEMU; with the CPACR write removed the first float instruction faults
    and the run hangs in the default handler (the test can fail)."""
    import dataclasses

    from codegen import qemu
    import time

    _, art = builds["wide1"]
    t0 = time.perf_counter()
    res = qemu.smoke(art, steps=20, timeout=60)
    booted_s = time.perf_counter() - t0
    assert res["returncode"] == 0, res
    broken = tmp_path / "nofpu"
    shutil.copytree(art.out_dir, broken)
    path = broken / "firmware" / "arm2ct_startup.c"
    text = path.read_text()
    assert "ARM2CT_SCB_CPACR |= 0xFu << 20;" in text
    path.write_text(text.replace("ARM2CT_SCB_CPACR |= 0xFu << 20;", ""))
    # still running at several times the good image's whole run: it hangs (HANG_FACTOR)
    res = qemu.smoke(dataclasses.replace(art, out_dir=str(broken)), steps=20,
                     timeout=max(HANG_MIN_S, HANG_FACTOR * booted_s))
    assert res["returncode"] is None, res


def test_systick_schedule():
    from codegen.render import systick_schedule
    s = systick_schedule(1e-3)  # 120 MHz * 1 ms
    assert (s["reload"], s["ticks_per_step"], s["period_error"]) == (119_999, 1, 0.0)
    s = systick_schedule(0.2)  # 24e6 cycles > 2**24: two ticks per step
    assert (s["reload"], s["ticks_per_step"]) == (11_999_999, 2)
    s = systick_schedule(1 / 7)
    # the period is off by at most one 120 MHz cycle per SysTick tick
    assert s["reload"] < 2 ** 24 and s["period_error"] <= s["ticks_per_step"] / (120e6 / 7)
    with pytest.raises(ValueError, match="below 1 us"):
        systick_schedule(1e-7)


def test_infinite_limits_become_flt_max(tmp_path):
    import dataclasses
    law = dataclasses.replace(arm_law(integral=False), u_min=np.array([-np.inf, -1.0]),
                              u_max=np.array([np.inf, 1.0]))
    art = codegen.emit(law, tmp_path / "o", prefix="inf", target=False)
    text = open(os.path.join(art.c_dir, "inf_controller.c")).read()
    assert "{ -3.4028235e+38f, -1.0f }" in text and "{ 3.4028235e+38f, 1.0f }" in text
    assert any("FLT_MAX" in n for n in json.load(open(art.manifest))["notes"])
    u, status = HostController(art).step(np.zeros(4), np.array([3.0, 3, 0, 0, 0, 0]))
    assert status == STATUS_SATURATED and u[1] == 1.0 and abs(u[0]) > 1.0
