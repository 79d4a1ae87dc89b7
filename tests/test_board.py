"""The board layer: [board] schema, calibration, estimators, r(k) on the board, the safe state, the measured loop.

Each test runs the generated portable C (the host build of ``<p>_board.c``
through ``codegen.board.HostBoard``) against something independent: the
calibration's closed form, the estimators' transfer functions (closed
form, and ``scipy.signal.lfilter`` with the closed-form coefficients), the
Python reference r(t) at every sample, the wrapper's own step for the
torque -> duty path.
"""

import math

from pathlib import Path

import numpy as np
import pytest
from scipy import signal

import codegen
from codegen.board import ADC_FULL_SCALE, STATUS_DRIVERS_OFF, STATUS_SENSOR_FAULT, HostBoard
from codegen.host import HostController
from synth.options import OptionError
from synth.references import JointTrajectory
from synth.references.joint_space import min_jerk
from synth.references.joint_trajectory import PERIODIC_MATCH_REL, tabulate
from verify.board import table as board
from verify.driver import pipeline
from verify.checks import tolerances
from verify.loops.controllers import FirmwareController
from verify.loops.closed_loop import simulate

EPS32 = float(np.finfo(np.float32).eps)
#: counts -> rad in float32 against the double closed form: q_ref + (c - c_ref) * g is two roundings
#: of numbers up to the joint range (|q| <= pi here): 2 eps of the range, with a margin of 2
CALIBRATION_F32 = 4 * EPS32
#: the float32 recursion of an estimator against the same recursion in double: each step rounds its
#: state by eps |v|, and the filter sums those errors with gain 1 / (1 - pole) at most (closed form
#: of the geometric series); 16 eps leave a margin for the few roundings per step
ESTIMATOR_F32_EPS = 16
#: samples skipped before the steady-state comparison: the transient decays like pole^k, below 1e-12
#: after this many samples for the poles here (|pole| <= 0.75)
STEADY_AFTER = 200

DESIGN = "designs/arm2_pdff.toml"
PREFIX = "arm2pd"
DURATION = 0.3


def _emit(tmp_path_factory, st, table, reference=None, name="b"):
    sc = st.scenario
    ref = reference if reference is not None else st.reference
    spec = board.board_spec(table, st.plant, st.law, reference=ref, duration=sc.duration)
    art = codegen.emit(st.law, tmp_path_factory.mktemp(name) / "out", prefix=PREFIX, target=False, board=spec)
    return spec, art


@pytest.fixture(scope="module")
def arm2():
    return pipeline.prepare(DESIGN, duration=DURATION)


@pytest.fixture(scope="module")
def built(arm2, tmp_path_factory):
    """The arm2 design's board with the defaults: closed-form r(k), filtered difference."""
    spec, art = _emit(tmp_path_factory, arm2, {}, name="default")
    return spec, art


def _host(spec, art, law):
    return HostBoard(art.host_lib, PREFIX, spec, nx=law.nx, nr=law.nr)


# ------------------------------------------------------------------------------------------------
# calibration and quantization


def test_calibration_round_trip_and_quantization(arm2, built, tmp_path_factory):
    """counts(q) is the closed-form inverse calibration rounded; the C's rad(counts) its closed form."""
    spec, art = built
    hb = _host(spec, art, arm2.law)
    lo, hi = np.array(spec.q_at_min), np.array(spec.q_at_max)
    c_lo, c_hi = np.array(spec.counts_at_min, float), np.array(spec.counts_at_max, float)
    g = (hi - lo) / (c_hi - c_lo)
    for s in np.linspace(0.0, 1.0, 257):
        q = lo + s * (hi - lo)
        counts = spec.counts(q)
        assert np.array_equal(counts, np.rint(c_lo + (q - lo) / g).astype(np.uint16))  # ideal ADC, nearest code
        q_c, status = hb.measure(counts)
        assert status == 0
        closed = lo + (counts - c_lo) * g
        assert np.all(np.abs(q_c - closed) <= CALIBRATION_F32 * np.maximum(np.abs(lo), np.abs(hi)))
        # the round trip loses at most half a count
        assert np.all(np.abs(q_c - q) <= 0.5 * np.abs(g) + CALIBRATION_F32 * np.maximum(np.abs(lo), np.abs(hi)))
    # a reversed potentiometer (counts fall as q rises) calibrates the same way
    rev, art_r = _emit(tmp_path_factory, arm2, {"counts_at_min": 3686, "counts_at_max": 410}, name="reversed")
    hr = _host(rev, art_r, arm2.law)
    q = lo + 0.3 * (hi - lo)
    c = rev.counts(q)
    assert np.all(c > 2000) and np.all(rev.rad_per_count < np.zeros(2))
    assert np.all(np.abs(hr.measure(c)[0] - q) <= 0.5 * np.abs(g) + CALIBRATION_F32 * np.abs(hi))


def test_range_check_flags_counts_outside_the_widened_span(arm2, built):
    spec, art = built
    hb = _host(spec, art, arm2.law)
    mid = ((np.array(spec.counts_low) + np.array(spec.counts_high)) // 2).astype(np.uint16)
    for j in range(spec.nq):
        for value, bad in ((spec.counts_low[j], False), (spec.counts_high[j], False),
                           (spec.counts_low[j] - 1, True), (spec.counts_high[j] + 1, True), (65535, True)):
            c = mid.copy()
            c[j] = value
            assert (hb.measure(c)[1] == STATUS_SENSOR_FAULT) == bad, (j, value)
    assert spec.counts_low == tuple(a - spec.range_margin for a in spec.counts_at_min)
    assert spec.counts_high[0] <= ADC_FULL_SCALE


# ------------------------------------------------------------------------------------------------
# velocity estimators against their transfer functions


def _sinusoid_counts(spec, n, f_hz, amp_fraction=0.4):
    """Counts of q_j = mid_j + A_j sin(2 pi f t), A_j a fraction of the half range, and the angles."""
    lo, hi = np.array(spec.q_at_min), np.array(spec.q_at_max)
    t = np.arange(n) / spec.rate_hz
    q = 0.5 * (lo + hi) + amp_fraction * 0.5 * (hi - lo) * np.sin(2 * np.pi * f_hz * t)[:, None]
    return np.array([spec.counts(row) for row in q]), q


def _run_estimator(hb, counts):
    hb.reset()
    v = []
    for c in counts:
        _, _, status = hb.step(c)
        assert not status & STATUS_DRIVERS_OFF
        v.append(hb.estimate()[hb.nq:])
    return np.array(v)


def _steady_state_check(spec, v, counts, f_hz, b, a):
    """The steady-state response to the sinusoid, closed form H(e^{j w T}), within the quantization's bound.

    The quantization error of the input is at most half a count; through H it is at most half a count
    times sum |h_k| (the l1 norm of the impulse response, the worst case of a bounded input).
    """
    T = 1.0 / spec.rate_hz
    w = 2 * np.pi * f_hz
    z = np.exp(1j * w * T)
    H = np.polyval(b[::-1], 1 / z) / np.polyval(a[::-1], 1 / z)  # b, a in powers of z^-1
    h = signal.lfilter(b, a, np.r_[1.0, np.zeros(2000)])
    l1 = np.abs(h).sum()
    lo, hi = np.array(spec.q_at_min), np.array(spec.q_at_max)
    amp = 0.4 * 0.5 * (hi - lo)
    t = np.arange(len(v)) * T
    expected = amp * np.abs(H) * np.sin(w * t + np.angle(H))[:, None]
    bound = 0.5 * np.abs(np.array(spec.rad_per_count)) * l1 + ESTIMATOR_F32_EPS * EPS32 * np.abs(v).max()
    err = np.abs(v[STEADY_AFTER:] - expected[STEADY_AFTER:])
    assert np.all(err <= bound), (err.max(axis=0), bound)
    # and the bound is meaningful: a 10 % gain error would exceed it
    assert np.all(0.1 * amp * np.abs(H) > bound)


def test_filtered_difference_is_its_transfer_function(arm2, built):
    """v = (1 - a)/T (1 - z^-1) / (1 - a z^-1) q, a = exp(-2 pi f_c T): on the quantized input and in steady state."""
    spec, art = built
    hb = _host(spec, art, arm2.law)
    T, a_pole = spec.period, spec.filter_pole
    assert a_pole == pytest.approx(math.exp(-2 * math.pi * spec.cutoff_hz * T), rel=1e-15)
    counts, _ = _sinusoid_counts(spec, 600, 2.0)
    v = _run_estimator(hb, counts)
    b, a = (1 - a_pole) / T * np.array([1.0, -1.0]), np.array([1.0, -a_pole])
    q_meas = np.array([spec.joint_angle(c) for c in counts])
    # zero initial state on q - q(0): the board starts at rest on its first sample
    v_tf = signal.lfilter(b, a, q_meas - q_meas[0], axis=0)
    tol = ESTIMATOR_F32_EPS * EPS32 * np.abs(v_tf).max(axis=0) / (1 - a_pole)
    assert np.all(np.abs(v - v_tf) <= tol)
    _steady_state_check(spec, v, counts, 2.0, b, a)


def test_alpha_beta_is_its_transfer_function(arm2, tmp_path_factory):
    """v = (beta/T) (1 - z^-1) / (1 + (alpha + beta - 2) z^-1 + (1 - alpha) z^-2) q."""
    spec, art = _emit(tmp_path_factory, arm2, {"estimator": "alpha_beta", "alpha": 0.5, "beta": 0.15}, name="ab")
    hb = _host(spec, art, arm2.law)
    T, al, be = spec.period, spec.alpha, spec.beta
    counts, _ = _sinusoid_counts(spec, 600, 3.0)
    v = _run_estimator(hb, counts)
    b = be / T * np.array([1.0, -1.0, 0.0])
    a = np.array([1.0, al + be - 2.0, 1.0 - al])
    assert np.all(np.abs(np.roots(a)) < 1)  # the tracker is stable at these gains
    q_meas = np.array([spec.joint_angle(c) for c in counts])
    v_tf = signal.lfilter(b, a, q_meas - q_meas[0], axis=0)
    pole = np.abs(np.roots(a)).max()
    tol = ESTIMATOR_F32_EPS * EPS32 * np.abs(v_tf).max(axis=0) / (1 - pole)
    assert np.all(np.abs(v - v_tf) <= tol)
    _steady_state_check(spec, v, counts, 3.0, b, a)


# ------------------------------------------------------------------------------------------------
# r(k) on the board


def _periodic_trajectory(nq, head=0.25, period=0.5, duration=2.0):
    """q = rho(t) A sin(2 pi t / period): a smooth start over ``head`` s, exactly periodic afterwards."""
    amp = 0.3 * np.arange(1, nq + 1)
    w = 2 * np.pi / period

    def sample(t):
        s, ds, dds = (np.asarray(v, float) for v in min_jerk(t / head))
        ds, dds = ds / head, dds / head ** 2
        x = amp * np.sin(w * t)
        dx, ddx = amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t)
        return s * x, ds * x + s * dx, dds * x + 2 * ds * dx + s * ddx

    return JointTrajectory(name="periodic", duration=duration, sample=sample, period=period)


@pytest.mark.parametrize("robot, kind, options", [
    ("arm3", "waypoints", dict(positions=[[0.0, 0.5, -1.0], [0.6, 0.9, -0.4], [-0.3, 0.7, -1.2]],
                               times=[0.2, 1.5, 3.0], hold=0.5)),
    ("biped6", "sinusoids", dict(amplitude=[0.1, 0.3, 0.35, 0.1, 0.3, 0.35], frequency=0.5,
                                 phase=[0.0, 0.0, 1.5708, 3.1416, 3.1416, 4.7124], duration=3.0, ramp=1.0)),
])
def test_closed_forms_of_the_joint_space_kinds_are_their_numpy_samples(robot, kind, options):
    """The CasADi closed form the board prints equals the kind's numpy r(t), also before and after the motion."""
    import plants
    from synth.references import constructor

    traj = constructor(kind)(plants.load(robot), rate_hz=1000.0, **options)
    f = traj.closed_form_r()
    ts = np.linspace(-0.3, traj.duration + 0.3, 1777)
    R = np.array([traj.r(t) for t in ts])
    C = np.array(f.map(len(ts))(ts.reshape(1, -1))).T
    assert np.all(np.abs(C - R) <= tolerances.CLOSED_FORM_F64 * np.maximum(np.abs(R).max(axis=0), 1.0))


def test_tabulate_stores_a_repeated_stretch_once():
    traj = _periodic_trajectory(2)
    rate = 1000.0
    tab = traj.table(rate)
    P = 500
    assert any(length == P and count >= 3 * P for _, _, length, count in tab.segments), tab.segments
    assert tab.stored_rows < 0.5 * tab.n_samples
    k = np.arange(tab.n_samples)
    R = np.array([traj.r(kk / rate) for kk in k])
    scale = np.abs(R).max(axis=0)
    assert np.all(np.abs(tab.rows[tab.index(k)] - R) <= PERIODIC_MATCH_REL * scale)
    # a constant reference is one row
    const = tabulate(lambda t: np.array([1.0, -2.0]), 3.0, rate)
    assert const.stored_rows == 1 and const.index(np.array([0, 2999, 10 ** 6])).tolist() == [0, 0, 0]


@pytest.mark.parametrize("storage", ["float32", "int16"])
def test_tabulated_reference_on_the_board_matches_python(arm2, tmp_path_factory, storage):
    """A periodic table (head, one period repeated, tail) read back by the C at every sample."""
    traj = _periodic_trajectory(arm2.plant.nq, duration=2.0)
    spec = board.board_spec({"reference_storage": storage}, arm2.plant, arm2.law, reference=traj, duration=1.6)
    assert spec.reference.kind == "table" and len(spec.reference.segments) >= 2
    art = codegen.emit(arm2.law, tmp_path_factory.mktemp(f"tab_{storage}") / "out", prefix=PREFIX, target=False,
                       board=spec)
    hb = _host(spec, art, arm2.law)
    agree = board.reference_agreement(spec, hb.reference, traj.r)
    assert agree["pass"] and agree["samples"] == 1601, agree
    # held past the end
    assert np.array_equal(hb.reference(5000), hb.reference(1600))
    # the check can fail: against r one sample late it does
    late = board.reference_agreement(spec, hb.reference, lambda t: traj.r(t + spec.period))
    assert not late["pass"]


def test_closed_form_reference_on_the_board_matches_python(arm2, built):
    """The circle (seed 002) as CasADi float32 C, at every sample of the run and held after it."""
    spec, art = built
    assert spec.reference.kind == "closed_form"
    hb = _host(spec, art, arm2.law)
    agree = board.reference_agreement(spec, hb.reference, arm2.scenario.reference)
    assert agree["pass"], agree
    assert agree["max_error_over_tolerance"] > 0  # float32 is not double: the comparison sees it
    # r at every time at once (the pipeline's call) gives the same comparison
    many = board.reference_agreement(spec, hb.reference, None, r_many=arm2.scenario.references)
    assert many["max_abs_error"] == pytest.approx(agree["max_abs_error"], rel=1e-9, abs=1e-12)
    assert np.array_equal(hb.reference(10 ** 6), hb.reference(spec.reference.n_samples - 1))
    late = board.reference_agreement(spec, hb.reference, lambda t: arm2.scenario.reference(t + spec.period))
    assert not late["pass"]


# ------------------------------------------------------------------------------------------------
# torque -> duty, the safe state


def test_duty_and_direction_give_the_wrappers_torque(arm2, built):
    """tau(duty, dir) is the law's clipped u, to half a PWM count of the actuator constant."""
    spec, art = built
    hb = _host(spec, art, arm2.law)
    ctrl = HostController(art)
    counts, _ = _sinusoid_counts(spec, 50, 1.0, amp_fraction=0.1)
    hb.reset()
    ctrl.reset()
    for k, c in enumerate(counts):
        duty, direction, status = hb.step(c)
        u, _ = ctrl.step(hb.estimate(), hb.reference(k))  # the same x and r, through the wrapper alone
        k_act = np.array(spec.actuator_constant)
        expected = np.clip(u, -k_act, k_act)
        assert np.all(np.abs(spec.torque(duty, direction) - expected) <= 0.5 * k_act / spec.pwm_period_counts
                      + 4 * EPS32 * k_act)
        assert np.all((duty >= 0) & (duty <= 1))
        assert np.allclose(duty * spec.pwm_period_counts, np.rint(duty * spec.pwm_period_counts), atol=1e-3)
        assert not status & STATUS_DRIVERS_OFF


def test_torque_scale_commands_that_share_of_the_wrappers_torque(arm2, built, tmp_path_factory):
    """[board] torque_scale s: the duty carries s x the wrapper's (clipped) torque, to half a PWM count; the C of
    s = 1 is the default's; the report's notes say so."""
    s = 0.4
    spec, art = _emit(tmp_path_factory, arm2, {"torque_scale": s}, name="scaled")
    assert spec.torque_scale == s and any("torque scale 0.4" in n for n in spec.notes)
    hb = _host(spec, art, arm2.law)
    ctrl = HostController(art)
    counts, _ = _sinusoid_counts(spec, 50, 1.0, amp_fraction=0.1)
    k_act = np.array(spec.actuator_constant)
    for k, c in enumerate(counts):
        duty, direction, status = hb.step(c)
        u, _ = ctrl.step(hb.estimate(), hb.reference(k))
        expected = np.clip(s * u, -k_act, k_act)
        assert np.all(np.abs(spec.torque(duty, direction) - expected) <= 0.5 * k_act / spec.pwm_period_counts
                      + 4 * EPS32 * k_act)
        assert not status & STATUS_DRIVERS_OFF
    one, one_art = _emit(tmp_path_factory, arm2, {"torque_scale": 1.0}, name="scale1")
    default_c = (Path(built[1].out_dir) / "c" / f"{PREFIX}_board.c").read_text()
    assert (Path(one_art.out_dir) / "c" / f"{PREFIX}_board.c").read_text() == default_c


def _steady_counts(spec, arm2):
    return spec.counts(arm2.scenario.x0[:spec.nq])


def test_sensor_fault_puts_the_drivers_off_until_init(arm2, built):
    """A reading outside its range: SENSOR_FAULT | DRIVERS_OFF, duty 0, latched; init clears it."""
    spec, art = built
    hb = _host(spec, art, arm2.law)
    c = _steady_counts(spec, arm2)
    for _ in range(5):
        duty, _, status = hb.step(c)
        assert not status & STATUS_DRIVERS_OFF
    assert np.any(duty > 0)  # the drivers were working
    bad = c.copy()
    bad[1] = spec.counts_high[1] + 1
    duty, direction, status = hb.step(bad)
    assert status == STATUS_DRIVERS_OFF | STATUS_SENSOR_FAULT
    assert np.all(duty == 0) and np.all(direction == 0)
    for _ in range(3):  # good readings again: still off, still saying why
        duty, _, status = hb.step(c)
        assert status == STATUS_DRIVERS_OFF | STATUS_SENSOR_FAULT and np.all(duty == 0)
    hb.reset()
    assert not hb.step(c)[2] & STATUS_DRIVERS_OFF
    # a reason of the I/O layer (e.g. an overrun bit) latches the same way
    assert hb.latch(64) == STATUS_DRIVERS_OFF | 64
    assert hb.step(c)[2] == STATUS_DRIVERS_OFF | 64


def test_glitch_puts_the_drivers_off_in_the_closed_loop(arm2, built):
    """One absurd but in-range reading in the measured loop: drivers off from that sample on, zero torque."""
    spec, art = built
    sc = arm2.scenario
    k_glitch = 40
    c = spec.counts(sc.x0[:spec.nq]).astype(int)
    jump = c.copy()
    jump[0] = c[0] + 40 * spec.max_step_counts[0] if c[0] < 2048 else c[0] - 40 * spec.max_step_counts[0]
    assert spec.counts_low[0] <= jump[0] <= spec.counts_high[0]  # inside the range: only the jump gives it away
    ctrl = FirmwareController(_host(spec, art, arm2.law), glitches={k_glitch: jump})
    traj = simulate(sc, ctrl, n_steps=80)
    status = traj.status
    assert not np.any(status[:k_glitch] & STATUS_DRIVERS_OFF)
    assert np.all(status[k_glitch:] == STATUS_DRIVERS_OFF | STATUS_SENSOR_FAULT)
    assert np.all(traj.u[k_glitch:] == 0) and np.any(traj.u[:k_glitch] != 0)


# ------------------------------------------------------------------------------------------------
# the measured loop in the pipeline


def test_measured_loop_runs_for_a_robot_design(arm2, built):
    """The pipeline's measured loop: the board's output timing, its checks, its figures beside the ideal run's."""
    from dataclasses import replace

    spec, art = built
    traj_c = simulate(arm2.scenario, HostController(art))
    T = spec.period
    # next_tick: nothing at k = 0, then the torque the board computed at k - 1 (a period of latency)
    late = replace(spec, output_timing="next_tick")
    metrics, checks, traj = pipeline.measured_loop(arm2, art, late, traj_c)
    assert [c.name for c in checks] == ["board_reference"] and checks[0].passed
    own = [c["name"] for c in metrics["checks"]]
    assert own[1] == "measured_loop: safe_state" and all(c["pass"] for c in metrics["checks"])
    assert any(n.startswith("measured_loop: joint_range") for n in own)
    assert metrics["applies"] and metrics["gated"] and metrics["drivers_off_samples"] == 0
    assert len(metrics["tracking"]["rms_error"]) == spec.nq

    def commanded(s, traj, n=5):
        hb = _host(s, art, arm2.law)
        out = []
        for x in traj.x[:n]:
            duty, direction, _ = hb.step(s.counts(x[:s.nq]))
            out.append(s.torque(s.pin_duty(duty), direction))
        return np.array(out)

    assert np.all(traj.u[0] == 0)
    assert np.array_equal(traj.u[1:5], commanded(late, traj)[:4])
    # the quantization is visible: the measured run is not the ideal one
    assert metrics["difference_from_ideal"]["max_u_diff"] > 0
    # end_of_step: the torque of sample k reaches the plant at its latency (here 0.2 T) inside period k
    soon = replace(spec, output_timing="end_of_step", latency_s=0.2 * T)
    _, _, traj_s = pipeline.measured_loop(arm2, art, soon, traj_c)
    assert np.array_equal(traj_s.u[:5], commanded(soon, traj_s))
    # and the plant saw the switch there: the first period from rest is 0.2 T of zero torque, then u[0]
    sim = arm2.scenario.simulator.with_switch_at(0.2 * T)
    x1 = sim.step(arm2.scenario.x0, np.concatenate([np.zeros(spec.nq), traj_s.u[0]]), 0.0)
    np.testing.assert_allclose(traj_s.x[1], x1, rtol=1e-12, atol=1e-12)
    # its tracking is closer to the ideal-state loop's than a period late
    later = np.abs(traj.x[:, :spec.nq] - traj_c.x[:, :spec.nq]).max()
    sooner = np.abs(traj_s.x[:, :spec.nq] - traj_c.x[:, :spec.nq]).max()
    assert sooner < later


def test_split_period_is_the_period_when_the_input_does_not_change(arm2):
    """RobotSimulator(switch_at): the same input before and after the switch is the held input, to RK4's order."""
    sim = arm2.scenario.simulator
    x0 = np.asarray(arm2.scenario.x0, float) + 0.1
    u = np.array([1.5, -0.7])
    whole = sim.step(x0, u, 0.0)
    split = sim.with_switch_at(0.37 * sim.period).step(x0, np.concatenate([u, u]), 0.0)
    # different RK4 step sizes over the same period: both within RK4's error of the exact flow
    np.testing.assert_allclose(split, whole, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="switch_at"):
        sim.with_switch_at(1.5 * sim.period)


def test_linear_designs_have_no_board():
    st = pipeline.prepare("designs/cart_table_lmi.toml", duration=1.0)
    spec, why = pipeline.board_of(st)
    assert spec is None and "cart-table" in why


# ------------------------------------------------------------------------------------------------
# refusals


@pytest.mark.parametrize("table, key, words", [
    ({"pwm_frequency": 20e3}, None, "unknown option"),
    ({"pwm_hz": 10e3}, "pwm_hz", "below the range"),
    ({"pwm_pins": ["PF1", "PF1"]}, "pwm_pins", "used twice"),
    ({"dir_pins": ["PL0", "PM1"]}, "enable_pins", "used twice"),
    ({"pwm_pins": ["PF1", "PL3"]}, "pwm_pins", "no PWM output"),
    ({"dir_pins": ["PA0", "PL1"]}, "dir_pins", "virtual COM"),
    ({"enable_pins": ["PM0", "PZ9"]}, "enable_pins", "not a pin"),
    ({"inb_pins": ["PL0", "PN2"]}, "inb_pins", "used twice"),
    ({"inb_pins": ["PH2", "PJ0"]}, "inb_pins", "user switch SW1"),
    ({"inb_pins": ["PH2"]}, "inb_pins", "one per joint"),
    ({"inb_pins": ["PH2", "PE2"]}, "inb_pins", "used twice"),
    ({"safe_state": "float"}, "safe_state", "not an allowed value"),
    ({"torque_scale": 1.5}, "torque_scale", "above the range.*at most 1: it can only reduce"),
    ({"torque_scale": 0.0}, "torque_scale", "below the range"),
    ({"adc_channels": [0, 4]}, "adc_channels", "NMI"),
    ({"adc_channels": [0, 0]}, "adc_channels", "used twice"),
    ({"cutoff_hz": 600.0}, "cutoff_hz", "half the loop rate"),
    ({"alpha": 0.5}, "alpha", "estimator 'alpha_beta'"),
    ({"estimator": "alpha_beta", "alpha": 0.9, "beta": 2.5}, "beta", "unstable"),
    ({"counts_at_min": 100, "counts_at_max": 100}, "counts_at_max", "same count"),
    ({"actuator_constant": [1.0, 2.0, 3.0]}, "actuator_constant", "one per joint"),
    ({"estimator": "kalman"}, "estimator", "not an allowed value"),
])
def test_board_table_refusals_name_the_key(arm2, table, key, words):
    with pytest.raises(OptionError, match=words) as info:
        board.board_spec(table, arm2.plant, arm2.law, reference=arm2.reference, duration=0.1)
    assert info.value.key == key
    if key is not None:
        assert repr(key) in str(info.value)


def test_board_table_of_a_design_file_is_named_in_its_errors(tmp_path):
    """A bad [board] value: the message names the design file, the table and the key."""
    p = tmp_path / "arm2.toml"
    text = open(DESIGN, encoding="utf-8").read()
    assert "\n[board]" in text  # the design's own board table gets the bad value
    p.write_text(text.replace("\n[board]", "\n[board]\npwm_hz = 5000.0", 1))
    st = pipeline.prepare(p, duration=0.1)
    assert st.cfg["board"]["pwm_hz"] == 5000.0
    with pytest.raises(OptionError, match=r"arm2\.toml: \[board\] .*'pwm_hz'") as info:
        pipeline.board_of(st)
    assert info.value.key == "pwm_hz"
    # a [board] on a design without a board is refused, not ignored
    lin = tmp_path / "ct.toml"
    lin.write_text(open("designs/cart_table_lmi.toml", encoding="utf-8").read()
                   .replace("[codegen]", "[board]\npwm_hz = 25000.0\n\n[codegen]"))
    with pytest.raises(ValueError, match=r"ct\.toml: \[board\] given, but the design has no board: linear"):
        pipeline.board_of(pipeline.prepare(lin, duration=1.0))


def test_without_a_board_emit_writes_no_board_files(arm2, tmp_path):
    """board=None keeps emit as it was: no board sources, no fw_step in the host library."""
    art = codegen.emit(arm2.law, tmp_path / "out", prefix=PREFIX, target=False)
    assert not (tmp_path / "out" / "c" / f"{PREFIX}_board.c").exists()
    import json

    assert json.loads(open(art.manifest, encoding="utf-8").read())["board"] is None
    from codegen.host import _load_private

    lib = _load_private(art.host_lib)
    assert hasattr(lib, f"{PREFIX}_step") and not hasattr(lib, f"{PREFIX}_fw_step")
