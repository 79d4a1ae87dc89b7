"""The generated wrapper under attack: glitches, a corrupted z, NULL pointers, hostile inputs.

The laws are real ones, built by their synth families (blf, pid and
hinf_block on robots, lmi_output_feedback and preview on the cart-table),
emitted for the host (``codegen.emit(..., target=False)``) and run through
``codegen.host.HostController``. What is checked is the wrapper's contract
in ``<prefix>_controller.h`` (codegen/README.md, "Decisions"):

* a finite sensor glitch (one sample of x = +-1e10 or +-1e35) stores no z
  outside the law's range (its z_next is refused: FAULT | Z_REJECTED, z
  kept, or not finite: FAULT) and does not latch FAULT: the next samples
  are normal (well within the ``FAULT_REINIT_STEPS`` the header states),
  the loop tracks again as the unglitched loop does and z returns to the
  unglitched run's;
* a z_next just outside the range is limited to it (Z_LIMITED);
* a z that is NaN/Inf or outside [z_min, z_max] on entry gives FAULT |
  Z_INVALID | Z_REINIT with u = u_safe and z = z0, and the next sample is
  the fresh controller's;
* FAULT_REINIT_STEPS consecutive law faults re-initialise z;
* NULL pointers and ``init(NULL)`` do not crash (in a subprocess, so a
  crash fails the test instead of killing pytest);
* random bit patterns, NaN, +-Inf, denormals and huge values in x and r
  never give a non-finite or out-of-limit u, nor a z outside its range.

The closed loops here are the tests' own small plant models (semi-implicit
Euler on Pinocchio's forward dynamics for the robots, the plant matrices
for the cart-table), not the verified loop of ``verify``: they only give
the wrapper "normal inputs" that respond to what it commands.
"""

import json
import os
import shutil
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest

import codegen
import plants
import synth
from codegen import spec
from codegen.host import (FAULT_REINIT_STEPS, STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_NULL_ARG,
                          STATUS_OK, STATUS_Z_INVALID, STATUS_Z_LIMITED, STATUS_Z_REINIT,
                          STATUS_OUTSIDE_CERTIFICATE, STATUS_Z_REJECTED, HostController)
from plants.reference import PinocchioDynamics
from synth.law import Law

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: every bit the wrapper may set (its flags), and the board layer's, which it must not set
KNOWN_BITS = sum(value for _, value, _ in spec.STATUS_FLAGS)
BOARD_BITS = sum(spec.BOARD_STATUS_BITS)

#: Law designs of the tests: (name, family, plant, rate_hz, options). Options
#: as the design files where one exists (biped6_blf's K(0) = K*/2, so that the
#: adaptation works), otherwise the family defaults.
LAWS = {
    "blf": ("blf", ("biped6", {}), 1000.0, {"k0": [-1200.0] * 6 + [-50.0] * 6}),
    "pid": ("pid", ("biped6", {}), 1000.0, {"gain_shape": "joint"}),  # per joint: the z range of the closed form
    "hinf_block": ("hinf_block", ("arm3", {}), 100.0, {}),
    "lmi": ("lmi_output_feedback", ("cart_table", {"dt": 0.2, "zc": 0.48}), 5.0, {"step": 0.09}),
    "preview": ("preview", ("cart_table", {"dt": 0.2, "zc": 0.48}), 5.0, {"n_preview": 10}),
}
ROBOT_LAWS = ("blf", "pid", "hinf_block")


class Built:
    """A law, its plant and its host build."""

    def __init__(self, key, tmp):
        family, (robot, popts), rate, opts = LAWS[key]
        self.key = key
        self.plant = plants.load(robot, **popts)
        fam = synth.family(family)
        self.law = fam.law(fam.design(self.plant, rate_hz=rate, **opts))
        self.art = codegen.emit(self.law, tmp / key, prefix=f"hd{key}", target=False)
        # the numbers as the wrapper holds them (float32)
        self.z_min = self.law.z_min.astype(np.float32).astype(float)
        self.z_max = self.law.z_max.astype(np.float32).astype(float)
        self.z0 = self.law.z0.astype(np.float32).astype(float)
        self.u_min = self.law.u_min.astype(np.float32).astype(float)
        self.u_max = self.law.u_max.astype(np.float32).astype(float)
        self.u_safe = self.law.u_safe.astype(np.float32).astype(float)

    def controller(self):
        return HostController(self.art)

    def z_ok(self, z):
        return bool(np.all(np.isfinite(z)) and np.all(z >= self.z_min) and np.all(z <= self.z_max))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hardening")
    cache = {}

    def get(key):
        if key not in cache:
            cache[key] = Built(key, tmp)
        return cache[key]

    return get


# --------------------------------------------------------------- the loops

#: Euler substeps per controller period of the tests' robot model (ours: 1 ms
#: or finer at the laws' 100 Hz - 1 kHz, far below the loops' time constants)
SUBSTEPS = 10
#: reference of the robot loops (ours): q_d = q_mid + A sin(2 pi f t) on every joint
REF_AMPLITUDE = 0.1   # rad
REF_FREQUENCY = 0.5   # Hz
#: cart-table loops: a ZMP step of the LMI design's height (m)
ZMP_STEP = 0.09


def _robot_reference(plant, t):
    w = 2 * np.pi * REF_FREQUENCY
    n = plant.nq
    q_mid = 0.5 * (np.asarray(plant.q_min, float) + np.asarray(plant.q_max, float))
    one = np.ones(n)
    return np.r_[q_mid + REF_AMPLITUDE * np.sin(w * t) * one, REF_AMPLITUDE * w * np.cos(w * t) * one,
                 -REF_AMPLITUDE * w ** 2 * np.sin(w * t) * one]


def closed_loop(b, n_steps, glitch_at=None, glitch=0.0):
    """Run the host build of ``b`` in the tests' plant model.

    At sample ``glitch_at`` the controller sees x = ``glitch`` in every entry
    (the plant is not touched). Returns per-sample status, tracking error
    (max over the tracked outputs) and z.
    """
    ctl = b.controller()
    law = b.law
    status, err, zs = [], [], []
    if b.key in ROBOT_LAWS:
        dyn = PinocchioDynamics(b.plant)
        n = b.plant.nq
        q = _robot_reference(b.plant, 0.0)[:n].copy()
        v = np.zeros(n)
        h = law.period / SUBSTEPS
    else:
        ct = b.plant
        x = np.zeros(ct.A.shape[0])
    for k in range(n_steps):
        if b.key in ROBOT_LAWS:
            r = _robot_reference(b.plant, k * law.period)
            y = np.r_[q, v]
            e = np.max(np.abs(q - r[:n]))
        else:
            r = np.full(law.nr, ZMP_STEP)
            y = ct.C @ x if law.nx == ct.C.shape[0] else x
            e = float(np.max(np.abs(ct.C @ x - ZMP_STEP)))
        if k == glitch_at:
            y = np.full(law.nx, glitch)
        u, s = ctl.step(y, r)
        status.append(s)
        err.append(e)
        zs.append(ctl.z)
        if b.key in ROBOT_LAWS:
            for _ in range(SUBSTEPS):
                v = v + h * dyn.aba(q, v, u)
                q = q + h * v
        else:
            x = ct.A @ x + ct.B @ u
    return np.array(status), np.array(err), np.array(zs)


# ------------------------------------------------------------------ glitch

#: samples of each glitch run: the glitch at GLITCH_AT, then normal inputs;
#: the last RECOVERY_WINDOW samples are compared with the unglitched run
GLITCH_RUN = {"blf": 3000, "pid": 3000, "hinf_block": 600, "lmi": 300, "preview": 300}
GLITCH_AT = {"blf": 1000, "pid": 1000, "hinf_block": 200, "lmi": 50, "preview": 50}
RECOVERY_WINDOW = {"blf": 1000, "pid": 1000, "hinf_block": 200, "lmi": 50, "preview": 50}
#: recovered: over the window, the tracking error is within this factor of the
#: unglitched run's plus RECOVERED_ABS, and at the end z is within RECOVERED_Z of
#: the half-width of its range from the unglitched z (ours: the glitch's effect
#: has decayed to a small part of what the loop does anyway)
RECOVERED_FACTOR = 1.1
RECOVERED_ABS = 1e-3  # rad or m
RECOVERED_Z = 1e-3


@pytest.fixture(scope="module")
def unglitched(built):
    cache = {}

    def get(key):
        if key not in cache:
            cache[key] = closed_loop(built(key), GLITCH_RUN[key])
        return cache[key]

    return get


@pytest.mark.parametrize("glitch", [1e10, -1e10, 1e35, -1e35])
@pytest.mark.parametrize("key", ["blf", "pid", "hinf_block", "lmi", "preview"])
def test_glitch_does_not_latch_fault(built, unglitched, key, glitch):
    """One sample of x = glitch: that sample is refused, z stays in range, the next ones are normal, the loop
    tracks again and z returns to the unglitched run's."""
    b = built(key)
    n, k = GLITCH_RUN[key], GLITCH_AT[key]
    st0, err0, z0 = unglitched(key)
    assert not np.any(st0 & STATUS_FAULT)  # the unglitched loop is a normal one
    st, err, zs = closed_loop(b, n, glitch_at=k, glitch=glitch)
    assert all(b.z_ok(z) for z in zs), "a z outside [z_min, z_max] was stored"
    # refused (z_next far outside the range, or not finite): FAULT, u_safe, z kept; then normal at once,
    # well within the FAULT_REINIT_STEPS the header states
    assert st[k] & STATUS_FAULT and np.array_equal(zs[k], zs[k - 1]), st[k]
    assert not np.any(st[k + 1:] & STATUS_FAULT), f"FAULT latched: {st[k:k + 10]}"
    assert not np.any(st & (STATUS_Z_INVALID | STATUS_Z_REINIT))
    w = RECOVERY_WINDOW[key]
    assert err[-w:].max() <= RECOVERED_FACTOR * err0[-w:].max() + RECOVERED_ABS, \
        (err[-w:].max(), err0[-w:].max())
    half = 0.5 * (b.z_max - b.z_min)
    assert np.all(np.abs(zs[-1] - z0[-1]) <= RECOVERED_Z * half), (zs[-1], z0[-1])


def test_glitch_is_refused_not_stored(built):
    """The biped BLF glitch of issue 9 (x = 1e10): the step is refused, z kept, the next sample normal."""
    b = built("blf")
    ctl = b.controller()
    r = _robot_reference(b.plant, 0.0)
    n = b.plant.nq
    x = np.r_[r[:n], r[n:2 * n]]
    ctl.step(x, r)
    z = ctl.z
    u, s = ctl.step(np.full(2 * n, 1e10), r)
    # refused either as a z_next far outside its range (Z_REJECTED) or, where the law's own sincos of an
    # angle of 1e10 rad (a sensor fault, far past codegen.fastmath's domain) gives a non-finite u, as a FAULT
    # x = 1e10 is far outside the BLF barrier: the certificate bit (information, tests/test_certificate.py) is set too
    assert s == s | STATUS_OUTSIDE_CERTIFICATE
    s &= ~STATUS_OUTSIDE_CERTIFICATE
    assert s in (STATUS_FAULT | STATUS_Z_REJECTED, STATUS_FAULT) and ctl.fault_count == 1
    np.testing.assert_array_equal(u, b.u_safe)
    np.testing.assert_array_equal(ctl.z, z)
    u, s = ctl.step(x, r)  # back on the reference
    assert s == STATUS_OK and ctl.fault_count == 0 and np.all(np.isfinite(u))


# -------------------------------------------------------------- corrupt z

#: a corrupted z just outside its range: this fraction of the width beyond a bound (ours)
CORRUPT_BEYOND = 1e-3


def _bad_z(b, which, rng):
    z = b.z0.copy()
    i = int(rng.integers(b.law.nz))
    width = b.z_max[i] - b.z_min[i]
    z[i] = {"huge": 1e30, "nan": np.nan, "inf": -np.inf,
            "above": b.z_max[i] + CORRUPT_BEYOND * width, "below": b.z_min[i] - CORRUPT_BEYOND * width}[which]
    return z


@pytest.mark.parametrize("which", ["huge", "nan", "inf", "above", "below"])
@pytest.mark.parametrize("key", ["blf", "pid", "hinf_block", "lmi", "preview"])
def test_corrupted_z_is_detected_and_recovered(built, key, which):
    """set_z(bad): FAULT | Z_INVALID | Z_REINIT, u = u_safe, z = z0; the next sample is a fresh controller's."""
    b = built(key)
    rng = np.random.default_rng(len(key) * 10 + len(which))
    ctl, fresh = b.controller(), b.controller()
    x, r = _normal_inputs(b)
    ctl.step(x, r)
    ctl.set_z(_bad_z(b, which, rng))
    u, s = ctl.step(x, r)
    assert s == STATUS_FAULT | STATUS_Z_INVALID | STATUS_Z_REINIT
    np.testing.assert_array_equal(u, b.u_safe)
    np.testing.assert_array_equal(ctl.z, b.z0)
    assert ctl.fault_count == 0
    u1, s1 = ctl.step(x, r)
    u2, s2 = fresh.step(x, r)
    assert s1 == s2 and not s1 & STATUS_FAULT
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_array_equal(ctl.z, fresh.z)


@pytest.mark.parametrize("key", ["pid", "lmi"])
def test_z_on_the_bound_is_valid(built, key):
    """The range is closed: z = z_min or z_max exactly is accepted on entry."""
    b = built(key)
    x, r = _normal_inputs(b)
    for edge in (b.z_min, b.z_max):
        ctl = b.controller()
        ctl.set_z(edge)
        _, s = ctl.step(x, r)
        assert not s & (STATUS_FAULT | STATUS_Z_INVALID)


def _normal_inputs(b):
    """A sample of the loop at rest on its reference."""
    law = b.law
    if b.key in ROBOT_LAWS:
        r = _robot_reference(b.plant, 0.0)
        n = b.plant.nq
        return np.r_[r[:n], r[n:2 * n]], r
    x = np.zeros(law.nx)
    x[0] = ZMP_STEP
    return x, np.full(law.nr, ZMP_STEP)


# --------------------------------------------- N consecutive law faults

def _fault_law():
    # u = 1 / x0 (Inf at x0 = 0: a law fault on demand), z_next = z + x0,
    # z in [-10, 10]; numbers ours
    x, r, z = ca.SX.sym("x", 1), ca.SX.sym("r", 1), ca.SX.sym("z", 1)
    step = ca.Function("fault", [x, r, z], [ca.vertcat(1 / x[0], r[0]), z + x[0]],
                       ["x", "r", "z"], ["u", "z_next"])
    return Law(name="fault", step=step, numpy_step=None, z0=np.array([2.0]), z_min=-10.0, z_max=10.0,
               u_min=np.array([-5.0, -5.0]), u_max=np.array([5.0, 5.0]), u_safe=np.array([0.5, -0.25]),
               period=0.01, x_names=("a",), r_names=("b",), z_names=("c",), u_names=("d", "e"),
               source="hardening test law (no paper)")


@pytest.fixture(scope="module")
def fault_ctl(tmp_path_factory):
    return HostController(codegen.emit(_fault_law(), tmp_path_factory.mktemp("flt") / "f",
                                       prefix="hdflt", target=False))


def test_consecutive_law_faults_reinitialise(fault_ctl):
    """N - 1 law faults keep z (counted); the N-th re-initialises; NONFINITE_INPUT does not count."""
    ctl = fault_ctl
    ctl.reset()
    ctl.step([0.5], [1.0])  # z = 2.5
    for i in range(1, FAULT_REINIT_STEPS):
        u, s = ctl.step([0.0], [1.0])
        assert s == STATUS_FAULT and ctl.fault_count == i
        np.testing.assert_array_equal(u, [0.5, -0.25])
        np.testing.assert_allclose(ctl.z, [2.5])
        _, s = ctl.step([np.nan], [1.0])  # neither a fault nor a command: the counter stays
        assert s == STATUS_NONFINITE_INPUT and ctl.fault_count == i
    u, s = ctl.step([0.0], [1.0])
    assert s == STATUS_FAULT | STATUS_Z_REINIT and ctl.fault_count == 0
    np.testing.assert_array_equal(ctl.z, [2.0])
    # a sample with a command clears the counter
    ctl.step([0.0], [1.0])
    assert ctl.fault_count == 1
    _, s = ctl.step([0.25], [1.0])
    assert s == STATUS_OK and ctl.fault_count == 0


def test_z_next_is_limited_near_and_refused_far(fault_ctl):
    """Just outside the range z_next is stored at the bound (Z_LIMITED); a width beyond it, refused."""
    ctl = fault_ctl
    ctl.reset()
    u, s = ctl.step([9.0], [1.0])  # z_next = 11: 1 beyond z_max = 10, the width is 20
    assert s == STATUS_Z_LIMITED
    np.testing.assert_array_equal(u, np.float32([1 / 9.0, 1.0]))  # 1.0f / 9.0f, correctly rounded
    np.testing.assert_array_equal(ctl.z, [10.0])
    u, s = ctl.step([-40.5], [1.0])  # z_next = -30.5: beyond z_min - width = -30
    assert s == STATUS_FAULT | STATUS_Z_REJECTED
    np.testing.assert_array_equal(u, [0.5, -0.25])
    np.testing.assert_array_equal(ctl.z, [10.0])
    u, s = ctl.step([-40.0], [1.0])  # z_next = -30: on the refusal bound, still limited
    assert s == STATUS_Z_LIMITED
    np.testing.assert_array_equal(ctl.z, [-10.0])


# ------------------------------------------------------------ NULL pointers

_NULL_SCRIPT = textwrap.dedent("""
    import ctypes, json, sys, types
    import numpy as np
    from codegen.host import HostController
    man, lib, digest = sys.argv[1:4]
    ctl = HostController(types.SimpleNamespace(manifest=man, host_lib=lib, digest=digest))
    x, r = json.loads(sys.argv[4]), json.loads(sys.argv[5])
    out = {}
    ctl.init_null()
    out["z_after_init_null"] = ctl.z.tolist()
    cases = {"s": dict(x=x, r=r, state=False), "u": dict(x=x, r=r, u=False),
             "s_u": dict(x=x, r=r, state=False, u=False), "x": dict(x=None, r=r),
             "r": dict(x=x, r=None), "all": dict(x=None, r=None, state=False, u=False)}
    for name, kw in cases.items():
        ctl.reset()
        u, s = ctl.step_pointers(**kw)
        out[name] = dict(u=None if u is None else u.tolist(), status=s, z=ctl.z.tolist(),
                         fault_count=ctl.fault_count)
    with open(man, encoding="utf-8") as fh:
        prefix = json.load(fh)["prefix"]
    fc = ctypes.CDLL(lib)[prefix + "_fault_count"]
    fc.restype, fc.argtypes = ctypes.c_uint, [ctypes.c_void_p]
    out["fault_count_null"] = fc(None)
    print(json.dumps(out))
""")


@pytest.mark.parametrize("key", ["blf", "lmi"])
def test_null_pointers_do_not_crash(built, key):
    """NULL s, u, x, r and init(NULL), in a subprocess: no crash, a status bit, u_safe where u exists."""
    b = built(key)
    x, r = _normal_inputs(b)
    proc = subprocess.run(
        [sys.executable, "-c", _NULL_SCRIPT, b.art.manifest, b.art.host_lib, b.art.digest,
         json.dumps(x.tolist()), json.dumps(r.tolist())],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"the NULL calls crashed (exit {proc.returncode}): {proc.stderr[-2000:]}"
    out = json.loads(proc.stdout)
    z0 = b.z0.tolist()
    assert out["fault_count_null"] == 0
    for name in ("s", "u", "s_u", "all"):
        assert out[name]["status"] == STATUS_FAULT | STATUS_NULL_ARG, name
        assert out[name]["z"] == z0 and out[name]["fault_count"] == 0, name  # nothing else touched
    assert out["s"]["u"] == b.u_safe.tolist()
    assert out["u"]["u"] is None and out["all"]["u"] is None
    for name in ("x", "r"):
        assert out[name]["status"] == STATUS_NONFINITE_INPUT | STATUS_NULL_ARG, name
        assert out[name]["u"] == b.u_safe.tolist() and out[name]["z"] == z0, name


# ------------------------------------------------------------- hostile x, r

#: samples per law of the hostile-input run (ours; the ASan attack in tests/test_attack.py covers every design too)
FUZZ_SAMPLES = 2000
FLT_MAX = float(np.finfo(np.float32).max)
_NANS = np.array([0x7FC00000, 0xFFC00000, 0x7F800001, 0xFF800001, 0x7FBFFFFF, 0x7FC12345],
                 dtype=np.uint32).view(np.float32)
_HUGE = np.array([FLT_MAX, -FLT_MAX, 1e38, -1e38, 1e35, -1e35, 1e30, -1e30, 1e10, -1e10], dtype=np.float32)


#: relative spread of the "plain" entries around the loop's normal inputs (ours:
#: small enough that the barrier law stays inside its barrier)
PLAIN_SPREAD = 1e-2


def _entries(rng, kind, base):
    """float32 values of one hostile kind, one per entry of ``base`` (the normal inputs)."""
    n = len(base)
    if kind == "bits":
        return rng.integers(0, 2 ** 32, n, dtype=np.uint64).astype(np.uint32).view(np.float32)
    if kind == "nan":
        return rng.choice(_NANS, n)
    if kind == "inf":
        return rng.choice(np.array([np.inf, -np.inf], dtype=np.float32), n)
    if kind == "denormal":
        bits = rng.integers(1, 0x00800000, n, dtype=np.uint64).astype(np.uint32)
        return (bits | (rng.integers(0, 2, n).astype(np.uint32) << 31)).view(np.float32)
    if kind == "huge":
        return rng.choice(_HUGE, n)
    if kind == "zero":
        return rng.choice(np.array([0.0, -0.0], dtype=np.float32), n)
    return (base + PLAIN_SPREAD * (1.0 + np.abs(base)) * rng.standard_normal(n)).astype(np.float32)  # "plain"


_KINDS = ("bits", "nan", "inf", "denormal", "huge", "zero", "plain")
_FINITE_KINDS = ("denormal", "huge", "zero", "plain")


def _hostile(rng, base):
    """One input vector: plain (near ``base``), plain with one bad entry, all finite kinds mixed, or any mix."""
    n = len(base)
    mode = rng.integers(4)
    v = _entries(rng, "plain", base)
    if mode == 1 and n:
        v[rng.integers(n)] = _entries(rng, rng.choice(_KINDS), base)[0]
    elif mode >= 2:
        kinds = _FINITE_KINDS if mode == 2 else _KINDS
        table = np.stack([_entries(rng, k, base) for k in kinds])
        v = table[rng.integers(len(kinds), size=n), np.arange(n)]
    return v


@pytest.mark.parametrize("key", ["blf", "pid", "hinf_block", "lmi", "preview"])
def test_hostile_inputs_give_finite_limited_u(built, key):
    """Random bits, NaN, +-Inf, denormals and huge x, r: u finite in [u_min, u_max], z in range, known bits."""
    b = built(key)
    rng = np.random.default_rng(sum(map(ord, key)))
    ctl = b.controller()
    x0, r0 = _normal_inputs(b)
    counts = dict(law=0, guarded=0)
    for _ in range(FUZZ_SAMPLES):
        x = _hostile(rng, x0)
        r = _hostile(rng, r0)
        u, s = ctl.step(x, r)
        assert np.all(np.isfinite(u)) and np.all(u >= b.u_min) and np.all(u <= b.u_max), (x, r, u, s)
        assert s & ~KNOWN_BITS == 0 and s & BOARD_BITS == 0, s
        assert b.z_ok(ctl.z), (x, r, ctl.z)
        if s & (STATUS_NONFINITE_INPUT | STATUS_FAULT):
            np.testing.assert_array_equal(u, b.u_safe)
            counts["guarded"] += 1
        else:
            counts["law"] += 1
    # both paths were exercised (the mix of kinds is meant to)
    assert counts["law"] > FUZZ_SAMPLES // 10 and counts["guarded"] > FUZZ_SAMPLES // 10, counts


# -------------------------------------------------- stated in header, manifest

def test_header_and_manifest_state_the_recovery(built):
    """N, the flags and the z range are in the header and the manifest, equal to codegen.spec's."""
    b = built("pid")
    P = "HDPID"
    with open(b.art.header, encoding="ascii") as fh:
        header = fh.read()
    assert f"#define {P}_FAULT_REINIT_STEPS {FAULT_REINIT_STEPS}u" in header
    for name, value, _ in spec.STATUS_FLAGS:
        assert f"#define {P}_STATUS_{name} {value}u" in header
        assert value & BOARD_BITS == 0
    with open(b.art.manifest, encoding="utf-8") as fh:
        wrapper = json.load(fh)["wrapper"]
    assert wrapper["fault_reinit_steps"] == FAULT_REINIT_STEPS
    assert wrapper["status_flags"] == {name: value for name, value, _ in spec.STATUS_FLAGS}
    np.testing.assert_array_equal(np.float32(wrapper["z_min"]), b.law.z_min.astype(np.float32))
    np.testing.assert_array_equal(np.float32(wrapper["z_max"]), b.law.z_max.astype(np.float32))


# ------------------------------------------- the families' stated ranges hold

#: random runs of the certified loops below (ours)
RANGE_RUNS = 100


def test_hinf_block_range_holds_on_its_loop(built):
    """Random in-range references and initial errors on the unit-inertia loop never leave the l1 range."""
    from synth.laws.hinf_block import sampled_loop

    b = built("hinf_block")
    fam = synth.family("hinf_block")
    d = fam.design(b.plant, rate_hz=LAWS["hinf_block"][2])
    n = d.n
    rng = np.random.default_rng(7)
    q_lo, q_hi = np.asarray(b.plant.q_min, float), np.asarray(b.plant.q_max, float)
    v_max = np.asarray(b.plant.v_max, float)
    worst = np.zeros(2 * n)
    for hold in ("euler", "zoh"):
        A = sampled_loop(n, d.delta, d.L, d.step1.F, d.step2.F, hold=hold)
        for _ in range(RANGE_RUNS):
            qd = rng.uniform(q_lo, q_hi, size=(400, n))  # a jumpy reference inside the joint range
            xi = np.r_[rng.uniform(q_lo, q_hi) - qd[0], rng.uniform(-v_max, v_max), np.zeros(2 * n)]
            for k in range(len(qd) - 1):
                xi = A @ xi
                xi[:n] -= qd[k + 1] - qd[k]
                worst = np.maximum(worst, np.abs(xi[2 * n:]))
    assert np.all(worst <= b.law.z_max), (worst, b.law.z_max)


def test_lmi_range_holds_in_the_ellipsoid(built):
    """From points on the invariant ellipsoid (level 1), the linear loop keeps x_c inside the range."""
    from synth.laws.lmi_output_feedback import BOUND_RTOL

    b = built("lmi")
    fam = synth.family("lmi_output_feedback")
    d = fam.design(b.plant, rate_hz=LAWS["lmi"][2], **LAWS["lmi"][3])
    Acl, _, _, Ku = d.closed_loop()
    n = d.A.shape[0]
    Winv = np.block([[d.X, np.eye(n)], [np.eye(n), -np.linalg.solve(np.eye(n) - d.Y @ d.X, d.Y)]])
    L = np.linalg.cholesky(0.5 * (Winv + Winv.T))
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(RANGE_RUNS):
        w = rng.standard_normal(2 * n)
        xe = L @ (w / np.linalg.norm(w))  # x_e' W x_e = 1
        for _ in range(100):
            assert abs((Ku @ xe)[0]) <= d.u_max * (1 + BOUND_RTOL)  # inside: no saturation (the certificate)
            worst = max(worst, float(np.max(np.abs(xe[n:]) / b.law.z_max)))
            xe = Acl @ xe
    assert worst <= 1.0


#: PID: samples of a constant error held at saturation (ours: many Tt = sqrt(3) / omega)
PID_HOLD = 5000


def test_pid_integral_settles_inside_its_range(built):
    """The largest held error (q at one end of its range, q_d at the other) saturates u; the integral settles
    inside the stated range, and outside the naive |Ki z| <= u_max (module docstring of synth.laws.pid).
    """
    b = built("pid")
    law = b.law
    n = b.plant.nq
    q_lo, q_hi = np.asarray(b.plant.q_min, float), np.asarray(b.plant.q_max, float)
    naive_out = False
    for q, qd in ((q_lo, q_hi), (q_hi, q_lo)):
        x, r = np.r_[q, np.zeros(n)], np.r_[qd, np.zeros(2 * n)]
        z = law.z0.copy()
        for _ in range(PID_HOLD):
            u, z = law.numpy_step(x, r, z)
        assert np.all(np.abs(law.saturate(u)) == law.u_max)  # saturated
        assert law.z_in_range(z), (z, law.z_min, law.z_max)
        naive_out |= bool(np.any(np.abs(z) > law.u_max / _pid_ki(b)))
    assert naive_out  # the wider range is needed: the test can tell the two apart


def _pid_ki(b):
    fam = synth.family("pid")
    return np.diag(fam.design(b.plant, rate_hz=LAWS["pid"][2], **LAWS["pid"][3]).Ki)


# ------------------------------------------------------- the target build

@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
def test_target_build_takes_the_same_paths(tmp_path):
    """The linked ELF (unicorn) gives the host's status, u and z on glitches and hostile inputs.

    The LMI controller is linear (no libm call), so the two builds agree bit
    for bit on every path, refusals and re-initialisations included.
    """
    pytest.importorskip("unicorn")
    from codegen.pil import PilController

    family, (robot, popts), rate, opts = LAWS["lmi"]
    fam = synth.family(family)
    law = fam.law(fam.design(plants.load(robot, **popts), rate_hz=rate, **opts))
    art = codegen.emit(law, tmp_path / "t", prefix="hdtgt", target=True)
    host, pil = HostController(art), PilController(art)
    base = np.array([ZMP_STEP])
    rng = np.random.default_rng(5)
    seen = 0
    for k in range(400):
        x = np.full(1, [1e10, -1e35][k % 2], dtype=np.float32) if k % 50 == 7 else _hostile(rng, base)
        r = _hostile(rng, base)
        u_h, s_h = host.step(x, r)
        u_t, s_t = pil.step(x, r)
        assert s_h == s_t and u_h.tolist() == u_t.tolist(), (k, s_h, s_t)
        assert host.z.tolist() == pil.z.tolist(), k
        seen |= s_h
    assert seen & STATUS_Z_REJECTED and seen & STATUS_NONFINITE_INPUT  # the hardening paths ran


# ------------------------------- the bit-pattern range tests are the float comparisons

#: ranges of the probe law's four z entries and two u entries (ours): a zero lower bound, a zero
#: upper bound, a symmetric range, a range of one sign; u one symmetric and one not
RANGE_Z_MIN = np.array([0.0, -5.0, -2.0, 1.0, -5385.456])   # the last: mixed sign, as the BLF gains' ranges
RANGE_Z_MAX = np.array([5.0, 0.0, 2.0, 3.0, 585.4562])
RANGE_U_MIN = np.array([-4.0, -1.0])
RANGE_U_MAX = np.array([4.0, 7.0])


def _range_probe_law():
    # z_next = z (so a z on entry is also the z_next tested by the fast path), u = x; numbers ours
    x, r, z = ca.SX.sym("x", 2), ca.SX.sym("r", 1), ca.SX.sym("z", 5)
    step = ca.Function("rng", [x, r, z], [x, z], ["x", "r", "z"], ["u", "z_next"])
    return Law(name="range probe", step=step, numpy_step=None, z0=np.array([1.0, -1.0, 0.0, 2.0, -100.0]),
               z_min=RANGE_Z_MIN, z_max=RANGE_Z_MAX, u_min=RANGE_U_MIN, u_max=RANGE_U_MAX,
               u_safe=np.zeros(2), period=0.01, x_names=("a", "b"), r_names=("c",),
               z_names=("z0", "z1", "z2", "z3", "z4"), u_names=("u0", "u1"),
               source="hardening test law (no paper)")


def _probes(lo, hi):
    """float32 values at and around a range: its bounds and their neighbours, +-0, +-Inf, NaNs, subnormals."""
    f = np.float32
    vals = [lo, hi, np.nextafter(f(lo), f(-np.inf)), np.nextafter(f(lo), f(np.inf)),
            np.nextafter(f(hi), f(-np.inf)), np.nextafter(f(hi), f(np.inf)), 0.0, -0.0, np.inf, -np.inf,
            np.nan, -np.nan, 1e-45, -1e-45, 3.4028235e38, -3.4028235e38, 0.5 * (lo + hi)]
    out = np.array(vals, dtype=np.float32)
    return np.concatenate([out, np.frombuffer(np.uint32(0xFFC00001).tobytes(), dtype=np.float32)])


@pytest.fixture(scope="module")
def range_ctl(tmp_path_factory):
    return HostController(codegen.emit(_range_probe_law(), tmp_path_factory.mktemp("rng") / "r",
                                       prefix="hdrng", target=False))


def test_z_entry_range_test_is_the_float_comparison(range_ctl):
    """Z_INVALID exactly when lo <= z <= hi is false in float32 (NaN and -0 included), per entry."""
    ctl = range_ctl
    for i, (lo, hi) in enumerate(zip(RANGE_Z_MIN, RANGE_Z_MAX)):
        for v in _probes(lo, hi):
            ctl.reset()
            z = ctl.z.copy()
            z[i] = v
            ctl.set_z(z)
            _, s = ctl.step([0.0, 0.0], [0.0])
            inside = bool(np.float32(lo) <= v <= np.float32(hi))
            assert bool(s & STATUS_Z_INVALID) == (not inside), (i, v, s)


def test_fast_path_and_saturation_agree_with_the_float_comparison(range_ctl):
    """u = x clipped to [u_min, u_max] with SATURATED exactly when clipped; NaN x is NONFINITE_INPUT."""
    ctl = range_ctl
    for i, (lo, hi) in enumerate(zip(RANGE_U_MIN, RANGE_U_MAX)):
        for v in _probes(lo, hi):
            ctl.reset()
            x = np.zeros(2, dtype=np.float32)
            x[i] = v
            u, s = ctl.step(x, [0.0])
            if not np.isfinite(v):
                assert s & STATUS_NONFINITE_INPUT, (i, v, s)
                continue
            assert u[i] == np.clip(v, np.float32(lo), np.float32(hi)), (i, v, u)
            assert bool(s & 1) == bool(v < np.float32(lo) or v > np.float32(hi)), (i, v, s)   # SATURATED = 1
            assert not s & (STATUS_FAULT | STATUS_Z_LIMITED), (i, v, s)


@pytest.mark.parametrize("key", ["blf", "pid", "hinf_block", "lmi", "preview"])
def test_any_nonfinite_input_element_is_nonfinite_input(built, key):
    """NaN or +-Inf in any one element of x or r: exactly NONFINITE_INPUT, u = u_safe, z and the fault
    count kept -- whether the wrapper tests that element before the law or sees it in the law's output
    (codegen.casadi_c.nonfinite_reaching_inputs) and reports it from the out-of-line checks."""
    b = built(key)
    ctl = b.controller()
    x0, r0 = _normal_inputs(b)
    ctl.step(x0, r0)
    for which, base in (("x", x0), ("r", r0)):
        for i in range(len(base)):
            for bad in (np.nan, np.inf, -np.inf):
                z_before, count_before = ctl.z.copy(), ctl.fault_count
                v = np.array(base, dtype=float)
                v[i] = bad
                u, s = ctl.step(v, r0) if which == "x" else ctl.step(x0, v)
                assert s == STATUS_NONFINITE_INPUT, (which, i, bad, s)
                np.testing.assert_array_equal(u, b.u_safe)
                np.testing.assert_array_equal(ctl.z, z_before)
                assert ctl.fault_count == count_before
