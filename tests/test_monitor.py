"""synth-monitor: a recorded stream to CSV, and a run's figures beside the simulated run's."""

import csv
import shutil

import numpy as np
import pytest

from codegen import telemetry
from verify.driver import monitor, pipeline

HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
pytestmark = pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found")
DESIGN = "designs/arm2_pdff.toml"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 'bench' recording: the stream the design's image sends in firmware in the loop over 0.3 s."""
    st = pipeline.prepare(DESIGN)
    spec, _ = pipeline.board_of(st)
    stream = monitor.simulated_stream(st, spec, 300, str(tmp_path_factory.mktemp("img")))
    path = tmp_path_factory.mktemp("rec") / "run.bin"
    path.write_bytes(stream)
    return st, spec, path


def test_csv_rows_are_the_frames(recorded, tmp_path):
    st, spec, path = recorded
    frames, _ = telemetry.decode(path.read_bytes())
    out = tmp_path / "run.csv"
    assert monitor.frames_to_csv(frames, out, joint_names=spec.joint_names, rate_hz=spec.rate_hz) == len(frames)
    rows = list(csv.DictReader(open(out, encoding="utf-8")))
    assert len(rows) == len(frames)
    for f, r in zip(frames, rows):
        assert int(r["seq"]) == f.seq and float(r["t_s"]) == f.seq / spec.rate_hz
        for j, name in enumerate(spec.joint_names):
            assert int(r[f"counts_{name}"]) == f.counts[j]
            assert np.float32(float(r[f"q_{name}"])) == f.q[j] and np.float32(float(r[f"u_{name}"])) == f.u[j]
        assert np.float32(float(r["margin"])) == f.margin


def test_figures_beside_the_simulated_run(recorded, tmp_path, capsys):
    """The monitor's simulated run is the image in the loop again: for a recording of that very run the two
    columns agree to the last digit; the tracking error is what q - q_d of the frames gives."""
    st, spec, path = recorded
    assert monitor.main([str(path), "--design", DESIGN, "--csv", str(tmp_path / "r.csv"),
                         "--sim-dir", str(tmp_path / "sim")]) == 0
    out = capsys.readouterr().out
    rows = [r for r in out.splitlines() if r.startswith("| rms_error")]
    assert len(rows) == spec.nq
    for r in rows:
        cells = [c.strip() for c in r.strip("|").split("|")]
        assert cells[2] == cells[3] and float(cells[2]) > 0
    frames, _ = telemetry.decode(path.read_bytes())
    fig = monitor.figures(frames, rate_hz=spec.rate_hz, reference=st.scenario.reference, nq=spec.nq)
    e = np.array([f.q - np.asarray(st.scenario.reference(f.seq / spec.rate_hz))[:spec.nq] for f in frames])
    np.testing.assert_allclose(fig["rms_error"], np.sqrt((e ** 2).mean(axis=0)), rtol=1e-12)
    assert f"{fig['rms_error'][0]:.4g}" in rows[0]
