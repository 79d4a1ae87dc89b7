"""The calibration image and synth-calibrate: drivers off in the emulator, stops found in a recorded stream of the
emulated image, the design file written valid, and spans the design cannot use refused."""

import shutil

import numpy as np
import pytest

from codegen import telemetry
from verify.board import calibration as cal
from verify.board import table as board_table
from verify.driver import calibrate, design_file, pipeline

HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
pytestmark = pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found")
DESIGN = "designs/arm2_pdff.toml"
#: the stops the scripted person reaches: joint 1's potentiometer is reversed (more counts at q_min)
LOWS, HIGHS = (530, 3390), (3605, 472)


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    st = pipeline.prepare(DESIGN, duration=0.1)
    spec, _ = pipeline.board_of(st)
    art, cspec = cal.build_image(st, spec, str(tmp_path_factory.mktemp("cal")))
    return st, spec, art, cspec


@pytest.fixture(scope="module")
def session(image):
    """A recorded stream of the emulated calibration image: each joint to LOWS[j], then HIGHS[j], held 0.6 s."""
    _, _, art, cspec = image
    return cal.emulated_recording(art, cspec, hold_s=0.6, move_s=0.3, lows=LOWS, highs=HIGHS, noise=1.0, seed=3)


def test_the_calibration_image_keeps_every_driver_off(image, session):
    _, spec, art, cspec = image
    stream, run = session
    assert run["enable_low_every_period"] and run["pwm_off_every_period"]  # EN low, PWM off, every period
    assert not run["io_write_linked"]  # the only code that drives an enable pin high is not in the image
    assert run["fw_fault"] == 0 and run["frames"] > 0
    frames, info = telemetry.decode(stream)
    assert all(f.calibration and f.margin is None for f in frames) and not info["bad_crc"]
    assert all(f.status & 16 for f in frames)  # DRIVERS_OFF in every frame's status
    # q is the design's calibration of the counts (the run image's board_measure, in float32)
    f = frames[len(frames) // 3]
    q = np.float32(spec.q_at_min) + (f.counts.astype(np.int32) - np.int32(spec.counts_at_min)).astype(np.float32) \
        * np.float32(spec.rad_per_count)
    np.testing.assert_allclose(f.q, q, rtol=0, atol=4 * np.finfo(np.float32).eps * np.pi)
    assert np.all(f.v == 0) and np.all(f.u == 0)


def test_stops_from_the_recorded_stream_are_the_ones_held(image, session):
    st, spec, _, _ = image
    frames, _ = telemetry.decode(session[0])
    plan = telemetry.plan(nq=spec.nq, has_margin=False, rate_hz=spec.rate_hz, telemetry_hz=spec.telemetry_hz,
                          baud=spec.telemetry_baud)
    found = cal.stops(frames, nq=spec.nq, rate_hz=spec.rate_hz, decimation=plan["decimation"], hold_s=0.5)
    # the scripted stops to the ADC noise (1 count RMS, the median of the held window); the reversed pot's order
    assert np.all(np.abs(np.array(found["counts_at_min"]) - LOWS) <= 1), found
    assert np.all(np.abs(np.array(found["counts_at_max"]) - HIGHS) <= 1), found
    assert cal.check_span(spec, found["counts_at_min"], found["counts_at_max"]) == []


def test_synth_calibrate_writes_a_valid_design_file_from_the_recording(image, session, tmp_path):
    st, spec, _, _ = image
    rec = tmp_path / "session.bin"
    rec.write_bytes(session[0])
    out = tmp_path / "calibrated.toml"
    assert calibrate.main([DESIGN, "--recording", str(rec), "--write", str(out)]) == 0
    cfg = design_file.load(str(out))  # the validator accepts it
    lo, hi = cfg["board"]["counts_at_min"], cfg["board"]["counts_at_max"]
    assert np.all(np.abs(np.array(lo) - LOWS) <= 1) and np.all(np.abs(np.array(hi) - HIGHS) <= 1)
    new = board_table.board_spec(cfg["board"], st.plant, st.law, reference=st.reference, duration=0.1)
    assert new.counts_at_min == tuple(lo) and new.rad_per_count[1] < 0  # the reversed pot: a negative slope
    # every other line of the design file is kept, comments included
    old = open(DESIGN, encoding="utf-8").read().splitlines()
    kept = [ln for ln in out.read_text(encoding="utf-8").splitlines() if "synth-calibrate" not in ln]
    assert kept == [ln for ln in old if not ln.lstrip().startswith(("counts_at_min", "counts_at_max"))]


def test_spans_the_design_cannot_use_are_refused(image, tmp_path):
    _, spec, _, _ = image
    small = cal.check_span(spec, [1800, 1800], [2500, 2500])  # 700 counts for 6.28 rad: 4.7x the verified
    assert len(small) == 2 and "rad per count" in small[0] and "at least" in small[0]
    end = cal.check_span(spec, [30, 410], [3686, 3686])  # a stop within range_margin of the ADC's 0
    assert len(end) == 1 and "end" in end[0] and "'shoulder'" in end[0]
    # the command refuses and writes nothing
    out = tmp_path / "refused.toml"
    assert calibrate.write_design(DESIGN, str(out), [410, 410], [3686, 3686], source="t")
    out.unlink()
    stream, _ = cal.emulated_recording(image[2], image[3], hold_s=0.6, move_s=0.3, lows=(1800, 1800),
                                       highs=(2500, 2500), noise=0.0)
    rec = tmp_path / "small.bin"
    rec.write_bytes(stream)
    assert calibrate.main([DESIGN, "--recording", str(rec), "--write", str(out)]) == 2
    assert not out.exists()
