"""The law certificates carried into the generated C (issue 13 item 3).

For every family with a certificate: the generated ``<prefix>_certificate``
(float32, printed by codegen.casadi_c) against the law's numpy twin on
seeded random states; the OUTSIDE_CERTIFICATE bit of the step against the
sign of the margin (BLF states built inside and outside the barrier); u
unchanged by the monitor (bit-identical to the same law built without
it); a law without a certificate exports no monitor and never sets the bit;
and the pipeline's gate "certificate" fails when the C monitor, the numpy
twin or the status bits are wrong.
"""

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

import codegen
from codegen.host import STATUS_NONFINITE_INPUT, STATUS_OUTSIDE_CERTIFICATE, HostController
from codegen.spec import BOARD_STATUS_BITS, STATUS_FLAGS
from synth.law import Law, make_certificate
from synth.laws import blf
from verify.checks.per_step import CERTIFICATE_REL_F32, certificate_comparison
from verify.loops.closed_loop import Trajectory
from verify.driver.pipeline import certificate_gate, prepare

#: the families with a certificate and the design file each is tested on (the smallest one)
CERTIFIED = {"blf": "biped6_blf", "pd_feedforward": "arm2_pdff", "lmi_output_feedback": "cart_table_lmi",
             "hinf_pd_gravity": "arm3_hinf_pd_gravity"}
#: random states per family (seeded)
N_RANDOM = 200
#: double CasADi certificate vs the numpy twin: the same few operations in another order
TWIN_REL_F64 = 1e-9
#: margin of the BLF states built on either side of the barrier (well beyond float32 rounding)
BLF_TEST_MARGINS = (0.5, -0.5, -3.0)


@pytest.fixture(scope="module")
def stages():
    """{family: the prepared design file's stages} (module scope: the designs take ~2.5 s together)."""
    return {family: prepare(f"designs/{design}.toml", duration=0.05) for family, design in CERTIFIED.items()}


@pytest.fixture(scope="module")
def built(stages, tmp_path_factory):
    """{family: (law, HostController, Artifacts)} for every certified family, host build only (~1 s each)."""
    out = {}
    for family, st in stages.items():
        art = codegen.emit(st.law, tmp_path_factory.mktemp(family), prefix=st.cfg["codegen"]["prefix"],
                           target=False)
        out[family] = (st.law, HostController(art), art)
    return out


def _random_inputs(law, rng):
    """x, r around 0 at the scale of the robots' joint ranges; z in the law's range near z0."""
    x = rng.normal(scale=0.5, size=law.nx)
    r = rng.normal(scale=0.5, size=law.nr)
    width = np.where(np.isfinite(law.z_max - law.z_min), law.z_max - law.z_min, 1.0)
    z = np.clip(law.z0 + 0.05 * width * rng.standard_normal(law.nz), law.z_min, law.z_max)
    return x, r, z


@pytest.mark.parametrize("family", sorted(CERTIFIED))
def test_c_margin_matches_numpy_on_random_states(built, family):
    """The C monitor and the CasADi certificate agree with the numpy twin at seeded random (x, r, z)."""
    law, host, art = built[family]
    rng = np.random.default_rng(13)
    for _ in range(N_RANDOM):
        x, r, z = _random_inputs(law, rng)
        ref = law.numpy_certificate(x, r, z)
        assert abs(law.margin(x, r, z) - ref) <= TWIN_REL_F64 * (1.0 + abs(ref))
        assert abs(host.certificate(x, r, z) - ref) <= CERTIFICATE_REL_F32 * (1.0 + abs(ref))
    man = json.loads(open(art.manifest).read())["certificate"]
    assert man["function"] == f"{art.prefix}_certificate" and man["status_bit"] == STATUS_OUTSIDE_CERTIFICATE
    assert f"float {art.prefix}_certificate(" in open(art.header).read()


def test_status_bit_is_a_new_power_of_two():
    """OUTSIDE_CERTIFICATE is one bit, used by no other wrapper flag and by none of the board layer."""
    values = [v for _, v, _ in STATUS_FLAGS]
    assert STATUS_OUTSIDE_CERTIFICATE & (STATUS_OUTSIDE_CERTIFICATE - 1) == 0
    assert values.count(STATUS_OUTSIDE_CERTIFICATE) == 1
    assert STATUS_OUTSIDE_CERTIFICATE not in BOARD_STATUS_BITS
    assert STATUS_OUTSIDE_CERTIFICATE > max(v for v in values if v != STATUS_OUTSIDE_CERTIFICATE)


def _blf_state(law, design, rng, margin):
    """(x, r) whose tracking error Delta has the barrier margin ``margin`` (1 - ||Delta||_P^2 / (2 x+))."""
    n = design.n
    d = rng.standard_normal(2 * n)
    d *= np.sqrt((1.0 - margin) * 2.0 * design.x_plus / (d @ design.P @ d))
    r = np.concatenate([rng.uniform(-0.2, 0.2, 2 * n), np.zeros(n)])
    return np.concatenate([r[:2 * n] + d]), r


@pytest.fixture(scope="module")
def blf_without_monitor(built, tmp_path_factory):
    """The biped BLF law rebuilt without its certificate (same step), and its host build."""
    law = built["blf"][0]
    bare = dataclasses.replace(law, certificate=None, numpy_certificate=None, certificate_what="")
    art = codegen.emit(bare, tmp_path_factory.mktemp("blf_bare"), prefix="blfbare", target=False)
    return bare, HostController(art), art


def test_bit_set_exactly_outside_and_u_unchanged(stages, built, blf_without_monitor):
    """BLF: the bit is set exactly where the margin is negative, and u is bit-identical to the step without it."""
    law, host, _ = built["blf"]
    _, bare, _ = blf_without_monitor
    st = stages["blf"]
    rng = np.random.default_rng(3)
    for margin in BLF_TEST_MARGINS:
        for _ in range(5):
            x, r = _blf_state(law, st.design, rng, margin)
            assert law.numpy_certificate(x, r, law.z0) == pytest.approx(margin, rel=1e-9, abs=1e-9)
            host.reset()
            bare.reset()
            u, status = host.step(x, r)
            u_bare, status_bare = bare.step(x, r)
            assert bool(status & STATUS_OUTSIDE_CERTIFICATE) == (margin < 0)
            assert status & ~STATUS_OUTSIDE_CERTIFICATE == status_bare
            np.testing.assert_array_equal(u, u_bare)       # information only: the command is the same
            np.testing.assert_array_equal(host.z, bare.z)
    # a non-finite input never reaches the monitor: NONFINITE_INPUT alone
    x, r = _blf_state(law, st.design, rng, -1.0)
    x[0] = np.nan
    assert host.step(x, r)[1] == STATUS_NONFINITE_INPUT


def test_law_without_certificate_exports_nothing_and_never_sets_the_bit(stages, built, blf_without_monitor):
    """No monitor symbol, HAS_CERTIFICATE 0, and no bit at states inside or far outside the barrier."""
    bare_law, bare, art = blf_without_monitor
    assert not bare.has_certificate and json.loads(open(art.manifest).read())["certificate"] is None
    header = open(art.header).read()
    assert "BLFBARE_HAS_CERTIFICATE 0" in header and "blfbare_certificate(" not in header
    with pytest.raises(AttributeError):
        bare._lib["blfbare_certificate"]
    st = stages["blf"]
    rng = np.random.default_rng(4)
    for margin in (0.9, -0.5, -100.0):
        x, r = _blf_state(bare_law, st.design, rng, margin)
        bare.reset()
        assert not bare.step(x, r)[1] & STATUS_OUTSIDE_CERTIFICATE


def test_law_refuses_half_a_certificate(stages):
    """A certificate without its numpy twin (or with a wrong shape) is refused when the Law is built."""
    law = stages["lmi_output_feedback"].law
    with pytest.raises(ValueError, match="go together"):
        dataclasses.replace(law, numpy_certificate=None)
    x, r, z = (ca.SX.sym(s, n) for s, n in (("x", law.nx), ("r", law.nr), ("z", law.nz)))
    with pytest.raises(ValueError, match="scalar"):
        dataclasses.replace(law, certificate=make_certificate("bad", x, r, z, ca.vertcat(x, x)))
    with pytest.raises(ValueError, match="certificate_what"):
        dataclasses.replace(law, certificate_what="")
    assert isinstance(law, Law)


def _blf_run(law, host, design, n=40):
    """A trajectory of the C step at BLF states alternating inside and outside the barrier (status recorded)."""
    rng = np.random.default_rng(5)
    margins = np.where(np.arange(n) % 2 == 0, 0.4, -0.4)
    ys, rs, st, zs = [], [], [], []
    for m in margins:
        x, r = _blf_state(law, design, rng, m)
        host.reset()
        zs.append(host.z)
        st.append(host.step(x, r)[1])
        ys.append(x)
        rs.append(r)
    zs.append(host.z)
    y = np.array(ys)
    nan = np.full((n, 1), np.nan)
    return Trajectory(t=np.arange(n) * law.period, x=np.vstack([y, y[-1:]]), y=y, r=np.array(rs),
                      u=np.zeros((n, law.nu)), status=np.array(st), desired=nan, output=nan, disturbance=nan,
                      period=law.period, z=np.array(zs))


def test_gate_passes_on_the_c_monitor_and_fails_when_anything_is_wrong(stages, built):
    """certificate_gate: passes for the generated C; fails for a corrupted monitor, twin or status bits."""
    law, host, _ = built["blf"]
    st = stages["blf"]
    traj = _blf_run(law, host, st.design)
    m, (check,) = certificate_gate(law, host, traj)
    assert check.passed and check.name == "certificate"
    assert m["negative_samples"] == m["status_bit_count"] == 20 and m["bit_mismatches"] == 0
    assert m["min_margin"] == pytest.approx(-0.4, abs=1e-9)

    class OffsetMonitor:                       # a C monitor 1e-3 off: a wrong constant in the printed code
        certificate = staticmethod(lambda x, r, z: host.certificate(x, r, z) + 1e-3)

    assert not certificate_gate(law, OffsetMonitor(), traj)[1][0].passed
    twin = law.numpy_certificate
    wrong_twin = dataclasses.replace(law, numpy_certificate=lambda x, r, z: 1.001 * twin(x, r, z))
    assert not certificate_gate(wrong_twin, host, traj)[1][0].passed
    no_bits = dataclasses.replace(traj, status=traj.status & ~STATUS_OUTSIDE_CERTIFICATE)
    m, (check,) = certificate_gate(law, host, no_bits)
    assert not check.passed and m["bit_mismatches"] == 20


def test_gate_without_certificate_counts_the_bit(stages, built, blf_without_monitor):
    """A law without a certificate: the gate passes while the bit is never set, fails if a run shows it."""
    law, host, _ = built["blf"]
    bare_law, bare, _ = blf_without_monitor
    traj = _blf_run(bare_law, bare, stages["blf"].design)
    m, (check,) = certificate_gate(bare_law, bare, traj)
    assert check.passed and not m["applies"] and m["status_bit_count"] == 0
    marked = dataclasses.replace(traj, status=traj.status | STATUS_OUTSIDE_CERTIFICATE)
    assert not certificate_gate(bare_law, bare, marked)[1][0].passed


def test_comparison_counts_margins_within_tolerance_of_zero_apart(stages, built):
    """A sample on the boundary (margin 0 to float32 rounding) is counted neither way."""
    law, host, _ = built["blf"]
    st = stages["blf"]
    traj = _blf_run(law, host, st.design, n=2)
    x, r = _blf_state(law, st.design, np.random.default_rng(6), 0.0)
    traj = dataclasses.replace(traj, y=np.vstack([traj.y, x]), r=np.vstack([traj.r, r]),
                               t=np.arange(3) * law.period, status=np.append(traj.status, 0),
                               z=np.vstack([traj.z, traj.z[-1:]]))
    m = certificate_comparison(law, traj, host.certificate)
    assert m["within_tolerance_of_zero"] == 1 and m["bit_mismatches"] == 0 and m["pass"]
    assert abs(blf.barrier_margin(st.design, x - r[:len(x)])[0]) < CERTIFICATE_REL_F32
