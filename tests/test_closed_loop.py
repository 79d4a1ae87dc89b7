"""verify.loops.closed_loop: the numpy wrapper, the per-step comparison, the C replays on all rows at once, kept runs.

The batched C paths (``host_step_from_state(...).many``,
``host_certificate(...).many``) must give, bit for bit, what one call per
sample gives (they only round the inputs to float32 once for the whole run);
the per-step comparison must give the same figures through either path and
still fail on a wrong C step; the numpy wrapper keeps the generated
wrapper's semantics (non-finite input or output -> u_safe and the flag,
saturation flagged, z advanced only on a good step); a kept numpy run reads
back bit for bit, under a key that is the same wherever the closed loop is
the same and changes with what it depends on, and the compared run is read
from it instead of computed.
"""

import dataclasses

import numpy as np
import pytest

import codegen
from codegen.host import HostController
from verify.loops.closed_loop import (STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_OK, STATUS_SATURATED, Trajectory,
                                      simulate)
from verify.loops.controllers import NumpyController
from verify.checks.per_step import certificate_comparison, host_certificate, host_step_from_state, per_step_comparison
from verify.loops.numpy_runs import load_numpy_run, numpy_run_key, store_numpy_run
from verify.driver.pipeline import prepare

#: the designs tested: a law with internal state and a certificate (BLF) and one without a certificate (PID)
DESIGNS = ("biped6_blf", "biped6_pid")
#: rows replayed (seeded random states around the run's start)
N_ROWS = 300


@pytest.fixture(scope="module", params=DESIGNS)
def built(request, tmp_path_factory):
    """(stages, HostController) of one design, host build only."""
    st = prepare(f"designs/{request.param}.toml", duration=0.05)
    art = codegen.emit(st.law, tmp_path_factory.mktemp(request.param), prefix=st.cfg["codegen"]["prefix"],
                       target=False)
    return st, HostController(art)


def _rows(st, rng, n=N_ROWS):
    """Seeded (X, R, Z): states around x0, the scenario's references, z around z0 inside its range."""
    law = st.law
    X = st.scenario.x0 + 0.05 * rng.standard_normal((n, law.nx))
    R = st.scenario.references(np.arange(n) * law.period)
    width = np.where(np.isfinite(law.z_max - law.z_min), law.z_max - law.z_min, 1.0)
    Z = np.clip(law.z0 + 0.01 * width * rng.standard_normal((n, law.nz)), law.z_min, law.z_max)
    return X, R, Z


def _trajectory(law, X, R, Z, status=None):
    n = len(X)
    nan = np.full((n, 1), np.nan)
    return Trajectory(t=np.arange(n) * law.period, x=np.vstack([X, X[-1:]]), y=X, r=R, u=np.zeros((n, law.nu)),
                      status=np.zeros(n, int) if status is None else status, desired=nan, output=nan,
                      disturbance=nan, period=law.period, z=np.vstack([Z, Z[-1:]]))


def test_step_replay_on_all_rows_is_the_per_call_replay(built):
    """``many`` gives u and z_next of one ``__call__`` per row, bit for bit."""
    st, host = built
    X, R, Z = _rows(st, np.random.default_rng(3))
    f = host_step_from_state(host)
    U, Zn = f.many(X, R, Z)
    for k in range(len(X)):
        u, z = f(X[k], R[k], Z[k])
        assert np.array_equal(U[k], u) and np.array_equal(Zn[k], z)
    assert U.dtype == Zn.dtype == np.float64


def test_step_replay_refuses_rows_of_the_wrong_width(built):
    """Rows that are not nx (nr, nz) wide are refused, as a single call refuses them."""
    st, host = built
    X, R, Z = _rows(st, np.random.default_rng(4), n=3)
    with pytest.raises(ValueError, match="x rows must have"):
        host_step_from_state(host).many(X[:, :-1], R, Z)


def test_per_step_comparison_is_the_same_through_either_c_path(built):
    """The figures of the comparison (on a generated-C run) do not depend on whether the C step is replayed
    row by row or at once, and pass."""
    st, host = built
    law = st.law
    traj = simulate(st.scenario, host)
    f = host_step_from_state(host)
    batched = per_step_comparison(law, traj, f)
    per_call = per_step_comparison(law, traj, lambda x, r, z: f(x, r, z))
    assert np.array_equal(batched.pop("u_err"), per_call.pop("u_err")) and batched == per_call
    assert batched["samples"] == len(traj.t) > 0 and batched["max_rel_u"] > 0.0
    assert batched["pass"] and 0.0 < batched["bound"]["max_ratio"] <= 1.0


def test_per_step_comparison_fails_a_wrong_c_step(built):
    """A C step 1 % off in u (a wrong gain) is seen through the batched path."""
    st, host = built
    law = st.law
    f = host_step_from_state(host)

    class Off:
        def __call__(self, x, r, z):
            u, zn = f(x, r, z)
            return 1.01 * u, zn

        def many(self, X, R, Z):
            U, Zn = f.many(X, R, Z)
            return 1.01 * U, Zn

    m = per_step_comparison(law, simulate(st.scenario, host), Off())
    assert not m["pass"] and m["bound"]["max_ratio"] > 1.0


def test_certificate_replay_on_all_rows_is_the_per_call_replay(built):
    """``host_certificate(...).many`` gives the per-call margins bit for bit, and the comparison's figures."""
    st, host = built
    law = st.law
    if law.certificate is None:
        pytest.skip(f"{law.name} has no certificate")
    X, R, Z = _rows(st, np.random.default_rng(7))
    mon = host_certificate(host)
    m = mon.many(X, R, Z)
    assert np.array_equal(m, [host.certificate(X[k], R[k], Z[k]) for k in range(len(X))])
    traj = _trajectory(law, X, R, Z)
    assert certificate_comparison(law, traj, mon, status=False) == certificate_comparison(
        law, traj, host.certificate, status=False)


def test_numpy_wrapper_semantics(built):
    """Non-finite input -> u_safe and NONFINITE_INPUT; non-finite law output -> u_safe and FAULT (z held);
    saturation flagged and u clipped to the limits."""
    st, _ = built
    law = st.law
    X, R, _ = _rows(st, np.random.default_rng(8), n=2)
    c = NumpyController(law)
    z0 = c.z.copy()
    bad = X[0].copy()
    bad[0] = np.nan
    u, s = c.step(bad, R[0])
    assert s == STATUS_NONFINITE_INPUT and np.array_equal(u, law.u_safe) and np.array_equal(c.z, z0)
    u, s = c.step(X[0], R[0])
    u_raw, z_next = law.numpy_step(X[0], R[0], z0)
    assert np.array_equal(u, law.saturate(u_raw)) and np.array_equal(c.z, z_next)
    assert s == (STATUS_SATURATED if np.any(u != u_raw) else STATUS_OK)
    big = X[1].copy()
    big[:law.nu] += 50.0  # far from the reference: the law asks for more than the limits
    c.reset()
    u, s = c.step(big, R[1])
    assert s == STATUS_SATURATED and np.all(u <= law.u_max) and np.all(u >= law.u_min)
    assert np.array_equal(u, law.saturate(law.numpy_step(big, R[1], z0)[0]))
    faulty = NumpyController(dataclasses.replace(law, numpy_step=lambda x, r, z: (np.full(law.nu, np.inf), z + 1)))
    u, s = faulty.step(X[0], R[0])
    assert s == STATUS_FAULT and np.array_equal(u, law.u_safe) and np.array_equal(faulty.z, z0)


# ---------------------------------------------------------------------------
# numpy runs kept for the designs that compare with a design
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def seed003_pair():
    """{stem: stages} of the two seed 003 designs, which compare with each other (short runs)."""
    return {stem: prepare(f"designs/{stem}.toml", duration=0.05) for stem in DESIGNS}


def _same_trajectory(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in
               ("t", "x", "y", "r", "u", "status", "desired", "output", "disturbance", "z")) and a.period == b.period


def test_a_kept_run_reads_back_as_the_run(seed003_pair, tmp_path):
    """store then load gives the simulated Trajectory bit for bit; one file per design (the older replaced)."""
    st = seed003_pair["biped6_pid"]
    traj = simulate(st.scenario, NumpyController(st.law))
    key = numpy_run_key(st.scenario, st.law, st.path.read_text())
    store_numpy_run(tmp_path, "biped6_pid", "0" * 64, traj)
    store_numpy_run(tmp_path, "biped6_pid", key, traj)
    assert [p.name for p in tmp_path.iterdir()] == [f"biped6_pid.{key}.npz"]
    assert _same_trajectory(load_numpy_run(tmp_path, "biped6_pid", key, st.scenario), traj)


def test_the_key_is_the_same_in_the_comparing_design_and_changes_with_what_the_run_depends_on(seed003_pair):
    """The PID law has one key in its own experiment and in the BLF design's (the same closed loop), another
    with another design file text, another length or another start."""
    blf, pid = seed003_pair["biped6_blf"], seed003_pair["biped6_pid"]
    text = pid.path.read_text()
    own = numpy_run_key(pid.scenario, pid.law, text)
    assert numpy_run_key(blf.scenario, pid.law, text) == own
    assert numpy_run_key(pid.scenario, pid.law, text + "# edited\n") != own
    assert numpy_run_key(pid.scenario, blf.law, text) != own
    shorter = dataclasses.replace(pid.scenario, duration=pid.scenario.duration / 2)
    moved = dataclasses.replace(pid.scenario, x0=pid.scenario.x0 + 1e-12)
    assert own not in (numpy_run_key(shorter, pid.law, text), numpy_run_key(moved, pid.law, text))


def test_a_missing_broken_or_foreign_file_is_not_read(seed003_pair, tmp_path):
    """No file, a file that is not an npz, a run of another length: None (the run is computed)."""
    st = seed003_pair["biped6_pid"]
    traj = simulate(st.scenario, NumpyController(st.law))
    key = numpy_run_key(st.scenario, st.law, st.path.read_text())
    assert load_numpy_run(tmp_path, "biped6_pid", key, st.scenario) is None
    (tmp_path / f"biped6_pid.{key}.npz").write_bytes(b"not a zip file")
    assert load_numpy_run(tmp_path, "biped6_pid", key, st.scenario) is None
    store_numpy_run(tmp_path, "biped6_pid", key, dataclasses.replace(traj, x=traj.x[:-1]))
    assert load_numpy_run(tmp_path, "biped6_pid", key, st.scenario) is None


def test_the_compared_run_is_read_from_the_kept_one(seed003_pair, tmp_path, monkeypatch):
    """compared_run with the PID design's kept run gives the run it computes, without running the loop."""
    from verify.driver import pipeline

    blf, pid = seed003_pair["biped6_blf"], seed003_pair["biped6_pid"]
    assert pipeline.compared_by_others(pid) and pipeline.compared_by_others(blf)
    computed = pipeline.compared_run(blf, duration=0.05)
    store_numpy_run(tmp_path, "biped6_pid", numpy_run_key(pid.scenario, pid.law, pid.path.read_text()),
                    simulate(pid.scenario, NumpyController(pid.law)))

    def no_loop(*args, **kwargs):
        raise AssertionError("the compared run was computed, not read")

    monkeypatch.setattr(pipeline, "simulate", no_loop)
    read = pipeline.compared_run(blf, duration=0.05, run_cache=tmp_path)
    assert read.design_name == "biped6_pid" and _same_trajectory(read.trajectory, computed.trajectory)


def test_a_killed_writer_leaves_nothing_behind(seed003_pair, tmp_path):
    """The temporary file of a build killed while keeping its run is removed by the next one that keeps it."""
    import subprocess

    st = seed003_pair["biped6_pid"]
    dead = subprocess.Popen(["true"])  # a process that has ended: its pid is free
    dead.wait()
    (tmp_path / f".biped6_pid.{dead.pid}.abc.tmp").write_bytes(b"half a run")
    traj = simulate(st.scenario, NumpyController(st.law))
    store_numpy_run(tmp_path, "biped6_pid", numpy_run_key(st.scenario, st.law, st.path.read_text()), traj)
    assert not list(tmp_path.glob("*.tmp")) and len(list(tmp_path.glob("biped6_pid.*.npz"))) == 1
