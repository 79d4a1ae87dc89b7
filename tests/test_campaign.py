"""Robustness campaigns (verify.campaigns.campaign): the sample-size bound, seeded draws, Dask runs, the C loop's noise.

Expected values are closed forms (the sample-size bound, the Clopper-Pearson
bound against SciPy's binomial), the Python loop (the independent model of
the measured loop), and the same campaign on another number of workers or
on a scheduler started apart.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import binom

import codegen
from codegen.board import HostBoard
from synth.options import OptionError
from verify.campaigns import campaign
from verify.driver import full_campaign, pipeline
from verify.checks import tolerances
from verify.loops.controllers import FirmwareController
from verify.loops.closed_loop import simulate

ARM2 = "designs/arm2_pdff.toml"
CART = "designs/cart_table_lmi.toml"
#: the test campaigns' run length (s): 200 samples of arm2 at 1 kHz
SHORT_S = 0.2


@pytest.mark.parametrize("eps, delta", [(0.01, 1e-6), (0.05, 1e-3), (0.001, 1e-9), (0.2, 0.1)])
def test_sample_size_is_the_smallest_n_with_all_passing_below_delta(eps, delta):
    n = campaign.sample_size(eps, delta)
    assert (1 - eps) ** n <= delta < (1 - eps) ** (n - 1)


def test_sample_size_of_the_issue():
    assert campaign.sample_size(0.01, 1e-6) == 1375


@pytest.mark.parametrize("failures, runs", [(1, 32), (3, 32), (10, 1375), (0, 32)])
def test_failure_bound_is_the_clopper_pearson_upper_limit(failures, runs):
    delta = 1e-6
    p = campaign.failure_bound(failures, runs, delta)
    # P(at most `failures` failures | p) = delta at the one-sided upper limit
    assert binom.cdf(failures, runs, p) == pytest.approx(delta, rel=1e-6)
    if failures == 0:
        assert p == pytest.approx(1 - delta ** (1 / runs), rel=1e-12)


def test_failure_bound_at_the_sample_size_is_epsilon():
    n = campaign.sample_size(0.01, 1e-6)
    assert campaign.failure_bound(0, n, 1e-6) < 0.01 <= campaign.failure_bound(0, n - 1, 1e-6)
    assert campaign.failure_bound(5, 5, 1e-6) == 1.0


@pytest.mark.parametrize("table, has_board, key", [
    ({}, True, "stable_error"),                                           # required
    ({"stable_error": 0.1, "mass": -0.1}, True, "mass"),                  # below 0
    ({"stable_error": 0.1, "mass": 1.5}, True, "mass"),                   # above 0.9
    ({"stable_error": 0.1, "runs": 0}, True, "runs"),
    ({"stable_error": 0.1, "epsilon": 0.0}, True, "epsilon"),
    ({"stable_error": 0.1, "output_noise": 0.01}, True, "output_noise"),  # a board reads counts
    ({"stable_error": 0.1, "adc_noise": 0.5}, False, "adc_noise"),        # no board, no counts
    ({"stable_error": 0.1, "mass": 0.2}, False, "mass"),                  # the cart-table has its CoM height only
    ({"stable_error": 0.1, "scheduler": "localhost"}, True, "scheduler"),  # not an address
    ({"stable_error": 0.1, "disturbance": "yes"}, True, "disturbance"),
])
def test_bad_campaign_tables_are_refused_naming_the_key(table, has_board, key):
    with pytest.raises(OptionError) as err:
        campaign.validate(table, has_board=has_board, where="x.toml: [campaign]")
    assert key in str(err.value)


def test_unknown_campaign_key_is_refused():
    with pytest.raises(OptionError, match="sample_count"):
        campaign.validate({"stable_error": 0.1, "sample_count": 3}, has_board=True, where="x")


def _built(path, tmp_path_factory, name):
    st = pipeline.prepare(path, duration=SHORT_S)
    spec, _ = pipeline.board_of(st)
    art = codegen.emit(st.law, tmp_path_factory.mktemp(name), prefix=st.cfg["codegen"]["prefix"], target=False,
                       board=spec)
    return st, art, spec


@pytest.fixture(scope="module")
def arm2(tmp_path_factory):
    st, art, spec = _built(ARM2, tmp_path_factory, "arm2")
    opt = campaign.validate(st.cfg["campaign"], has_board=True, where=ARM2)
    return st, art, spec, opt, campaign.build_job(st, art, spec, opt, short=True)


def test_draws_depend_on_seed_and_index_only(arm2):
    *_, job = arm2
    a1, n1 = campaign.draw(job, 7, 2, 2)
    campaign.draw(job, 3, 2, 2)
    a2, n2 = campaign.draw(job, 7, 2, 2)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(n1, n2)
    b, _ = campaign.draw(job, 8, 2, 2)
    assert not np.array_equal(a1, b)
    c, _ = campaign.draw(replace(job, seed=job.seed + 1), 7, 2, 2)
    assert not np.array_equal(a1, c)


def test_draws_cover_the_stated_spreads(arm2):
    *_, job = arm2
    f = np.array([campaign.draw(job, i, 2, 2)[0] for i in range(400)]).reshape(400, 2, 3)
    dev = np.abs(f - 1.0)
    spreads = np.asarray(job.spreads)
    assert np.all(dev <= spreads + 1e-15)
    assert np.all(dev.max(axis=0) > 0.95 * spreads)  # uniform on the whole interval
    noise = np.concatenate([campaign.draw(job, i, 2, 2)[1] for i in range(50)])
    assert noise.std() == pytest.approx(job.noise, rel=0.05)


def test_one_and_two_workers_give_identical_figures(arm2):
    *_, job = arm2
    runs = []
    for workers in (1, 2):
        client = campaign.local_client(workers=workers)
        try:
            runs.append(campaign.run(job, 12, client=client))
        finally:
            campaign.close_client(client)
    in_process = campaign.run(job, 12)  # the short campaign's in-process cluster
    assert [r["index"] for r in runs[0]] == list(range(12))
    assert json.dumps(runs[0], sort_keys=True) == json.dumps(runs[1], sort_keys=True)
    assert json.dumps(runs[0], sort_keys=True) == json.dumps(in_process, sort_keys=True)


def test_campaign_on_a_scheduler_started_separately(arm2, tmp_path):
    """`dask scheduler` and `dask worker` started as their own processes; --scheduler sends the runs there."""
    *_, job = arm2
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen(dask + ["--scheduler-file", str(sched_file), "--port", "0", "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                       "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "campaigns"
        assert full_campaign.main(["--scheduler", address, "--runs", "6", "--no-plots", "--out", str(out), ARM2]) == 0
        m = json.loads((out / "arm2_pdff" / "metrics.json").read_text())
        assert m["campaign"]["runs"] == 6 and m["campaign"]["cores"] == 1
        runs = json.loads((out / "arm2_pdff" / "campaign_runs.json").read_text())
        # the same seed and index give the same plant there as here (full-length runs: compare the draws)
        for r in runs:
            np.testing.assert_array_equal(r["factors"], campaign.draw(job, r["index"], 2, 2)[0])
        assert {c["name"] for c in m["checks"]} >= {"campaign: replay", "campaign: certificate"}
        assert all(c["pass"] for c in m["checks"])
    finally:
        for p in procs[::-1]:
            p.terminate()
            p.wait(timeout=30)


def test_a_drawn_run_is_the_python_loop_on_that_plant(arm2):
    """The C loop with the drawn link factors and reading noise against the Python loop's model of it."""
    st, art, spec, opt, job = arm2
    run = campaign.drawn_run(job, 5)
    sim = st.scenario.simulator.with_scaled_links(compiled=True)
    sim.link_factors = run["factors"]
    sc = replace(st.scenario, simulator=sim, duration=job.n_steps * job.period)
    hb = HostBoard(art.host_lib, art.prefix, spec, nx=st.law.nx, nr=st.law.nr, nz=st.law.nz)
    traj = simulate(sc, FirmwareController(hb, noise=run["noise"]), loop="python")
    scale = np.maximum(np.abs(run["x"]).max(axis=0), 1.0)
    assert np.max(np.abs(traj.x - run["x"]) / scale) <= tolerances.COMPILED_LOOP_REL
    np.testing.assert_array_equal(traj.status, run["status"])
    # the noise reached the converter: some counts differ from the noiseless reading
    clean = np.array([spec.counts(x[:spec.nq]) for x in run["x"][:-1]])
    assert np.any(clean != run["counts"])


def test_nominal_run_without_spread_or_noise_tracks_as_the_measured_loop(arm2):
    """Factors 1 and no noise: the scaled integrator is the model's plant; the figures match the build's loop."""
    st, art, spec, opt, job = arm2
    run = campaign.nominal_run(job)
    hb = HostBoard(art.host_lib, art.prefix, spec, nx=st.law.nx, nr=st.law.nr, nz=st.law.nz)
    traj = simulate(st.scenario, FirmwareController(hb), n_steps=job.n_steps)
    # one period of the scaled and of the nominal integrator differ by round-off (another expression graph);
    # over 200 samples an ADC count may flip, so compare at a count's worth of angle
    assert np.max(np.abs(traj.x[:, :2] - run["x"][:, :2])) <= 2 * max(spec.rad_per_count)


def test_certificate_monitor_in_c_flags_exactly_the_negative_margins(tmp_path_factory):
    """cart_table_lmi: with its CoM height drawn, some runs leave the invariant ellipsoid; those and only
    those have the OUTSIDE_CERTIFICATE bit."""
    st, art, spec = _built(CART, tmp_path_factory, "cart")
    opt = campaign.validate(st.cfg["campaign"], has_board=False, where=CART)
    out = campaign.stage(replace(st, cfg={**st.cfg, "campaign": {**st.cfg["campaign"], "short_runs": 32}}),
                         art, spec, short=True)
    c = out.metrics["certificate"]
    assert c["applies"] and c["same_runs"] and c["bit_mismatch_samples"] == 0
    negative = [r["index"] for r in out.results if r["min_margin"] < 0]
    assert negative, "the drawn plants should take some runs out of the nominal design's ellipsoid"
    assert negative == [r["index"] for r in out.results if r["outside_certificate_samples"] > 0]
    assert all(c.passed for c in out.checks)


def test_summary_states_the_bound_only_when_every_run_passed(arm2):
    *_, opt, job = arm2
    ok = {"passed": True, "stable": True, "within_limits": True, "drivers_off_samples": 0, "rms_error": 0.01,
          "factors": [1.0] * 6, "index": 0, "outside_certificate_samples": 0, "position_inside": True,
          "velocity_inside": True, "torque_inside": True, "saturated_samples": 0, "finite": True}
    n = campaign.sample_size(opt["epsilon"], opt["delta"])
    all_pass = [{**ok, "index": i} for i in range(n)]
    m = campaign.summarize(job, all_pass, opt, wall_s=1.0, cores=1)
    assert m["statement"].startswith(f"all {n} runs passed: with confidence 1 - 1e-06")
    assert m["failure_probability_bound"] < opt["epsilon"]
    one_fails = all_pass[:-1] + [{**ok, "index": n - 1, "passed": False, "stable": False, "rms_error": math.inf}]
    m = campaign.summarize(job, one_fails, opt, wall_s=1.0, cores=1)
    assert "does not hold" in m["statement"] and m["failures"] == 1
    assert m["worst_run"]["index"] == n - 1 and m["stable_fraction"] == pytest.approx((n - 1) / n)
    # the failed runs by their first reason: counted once each, only the reasons that occur
    assert m["failure_reasons"] == {"not settled (final error >= stable_error)": 1}
    diverged = one_fails[:-2] + [{**ok, "index": n - 2, "passed": False, "finite": False, "stable": False},
                                 {**ok, "index": n - 1, "passed": False, "velocity_inside": False}]
    assert campaign.summarize(job, diverged, opt, wall_s=1.0, cores=1)["failure_reasons"] == {
        "diverged (state not finite)": 1, "velocity limit": 1}


def test_state_loop_campaign_with_delay_is_its_python_model(arm2):
    """loop = "state": the generated step on the noisy plant state, u applied a sample late; replayed exactly."""
    st, art, spec, opt, job = arm2
    table = {**st.cfg["campaign"], "loop": "state", "loop_reason": "the law without the board's estimator",
             "state_noise": 1e-3, "short_runs": 4}
    table.pop("adc_noise")
    out = campaign.stage(replace(st, cfg={**st.cfg, "campaign": table}), art, spec, short=True)
    assert [c.name for c in out.checks] == ["campaign: replay", "campaign: certificate"]
    assert all(c.passed for c in out.checks), [c.figures for c in out.checks]
    assert "the law without the board's estimator" in out.metrics["loop"]
    state_job = campaign.build_job(st, art, spec, campaign.validate(table, has_board=True, where="x"), short=True)
    run = campaign.drawn_run(state_job, 0)
    assert np.all(run["u"][0] == 0.0)  # the first period carries no torque: one sample of delay
    assert np.any(run["u"][1] != 0.0)


def test_state_loop_needs_its_reason_and_its_own_noise():
    base = {"stable_error": 0.1, "loop": "state"}
    with pytest.raises(OptionError, match="loop_reason"):
        campaign.validate(base, has_board=True, where="x")
    with pytest.raises(OptionError, match="state_noise instead"):
        campaign.validate({**base, "loop_reason": "why", "adc_noise": 0.5}, has_board=True, where="x")
    with pytest.raises(OptionError, match="adc_noise instead"):
        campaign.validate({"stable_error": 0.1, "state_noise": 1e-3}, has_board=True, where="x")
    with pytest.raises(OptionError, match="no board"):
        campaign.validate({"stable_error": 0.1, "loop": "measured"}, has_board=False, where="x")


@pytest.mark.parametrize("design, without_delay, with_delay", [
    ("arm3_hinf_block", True, False),
    ("biped6_hinf_block", True, False),
    ("arm3_pdff_waypoints", True, True),
])
def test_what_the_design_files_say_of_their_failing_campaigns(tmp_path, design, without_delay, with_delay):
    """The comments above these designs' [campaign] tables: on the model's own plant, the generated step on
    the plant state passes or fails with and without one sample of delay, as they say."""
    from verify.loops import compiled_loop

    path = f"designs/{design}.toml"
    st = pipeline.prepare(path)
    spec, _ = pipeline.board_of(st)
    art = codegen.emit(st.law, tmp_path, prefix=st.cfg["codegen"]["prefix"], target=False, board=spec)
    table = {k: v for k, v in st.cfg["campaign"].items() if k != "adc_noise"}
    opt = campaign.validate({**table, "loop": "state", "loop_reason": "the test"}, has_board=True, where=path)
    job = campaign.build_job(st, art, spec, opt, short=False)
    passed = []
    for delayed in (False, True):
        run = compiled_loop.state_loop(campaign._loops(job), campaign._host_controller(job, art.digest), x0=job.x0,
                                       R=job.board["reference"], n_steps=job.n_steps, period=job.period,
                                       factors=np.ones(3 * st.plant.nq), delayed=delayed)
        nominal = {**run, "factors": np.ones(3 * st.plant.nq), "noise": None}
        passed.append(campaign.run_figures(job, 0, nominal)["passed"])
    assert passed == [without_delay, with_delay]
