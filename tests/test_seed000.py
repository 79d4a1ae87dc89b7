"""The seed 000 experiments (verify/scenarios/seed000.py): wiring, figures and the claim.

The scenarios are built by hand as the pipeline builds them (plant from
plants.load, design and law from the family, scenario from make), run
briefly with the numpy implementation, and their hooks are called with a
Compared built here; the generic figures (rise and settling time) are
checked against closed forms.
"""

import dataclasses
import json

import numpy as np
import pytest

import plants
import synth
from synth.options import OptionError
from synth.references.walking import walking
from verify.loops.controllers import NumpyController
from verify.loops.closed_loop import simulate
from verify.scenarios import Compared, scenario_module, seed000

#: short runs: enough samples for every figure, cheap enough for the suite
SHORT_S = 0.5
#: the walking plan needs ~5.3 s to hold a whole step (synth.references.walking)
WALKING_PLAN_S = 6.0
#: steady-state window of the short Section 6 runs (the second half)
STEADY_FROM_S = 0.25
#: the scenario's default settling band (rad)
SETTLE_BAND = seed000.OPTIONS["settle_band"].default


@pytest.fixture(scope="module")
def arm3():
    return plants.load("arm3")


def _law(plant, family, **options):
    fam = synth.family(family)
    design = fam.design(plant, rate_hz=100.0, **options)
    return design, fam.law(design)


@pytest.fixture(scope="module")
def section6_runs(arm3):
    """The Section 6 designs, each in its own scenario, and the compared ones' runs in it.

    The Block Control design is compared with both comparison laws (a
    ``compare_with`` list: the first as the Compared, the second in its
    ``others``); the computed-torque design with the Block Control one.
    """
    mod = scenario_module("seed000")
    out = {}
    built = {"hinf_block": _law(arm3, "hinf_block", C=[[0.0, 0.0], [0.0, 1.0]], D=[0.0, 1.0]),
             "hinf_continuous": _law(arm3, "hinf_continuous", k_s=40.0, rho=1.0),
             "hinf_pd_gravity": _law(arm3, "hinf_pd_gravity", samples=200)}
    for mine, others in (("hinf_block", ("hinf_pd_gravity", "hinf_continuous")), ("hinf_continuous", ("hinf_block",))):
        design, law = built[mine]
        scen = mod.make(arm3, law, design, reference=None, experiment="section6", duration=SHORT_S,
                        steady_from=STEADY_FROM_S)
        compared = [Compared(design_name=f"arm3_{o}", family=o, law=built[o][1], design=built[o][0],
                             trajectory=simulate(scen, NumpyController(built[o][1]))) for o in others]
        first = dataclasses.replace(compared[0], others=tuple(compared[1:]))
        out[mine] = (scen, {"numpy": simulate(scen, NumpyController(law))}, first)
    return out


def test_section6_wiring_runs_and_reports_the_claims_from_the_block_side(section6_runs, tmp_path):
    claims = {}
    for mine, (scen, runs, compared) in section6_runs.items():
        assert scen.n_steps() == round(SHORT_S * 100)
        tr = runs["numpy"]
        # the errors are to the paper's constant reference; the law's command ramps to it from q(0) = 0
        assert np.array_equal(tr.desired[0], seed000.SECTION6_REFERENCE)
        assert np.array_equal(tr.r[0], np.zeros(9))
        # the plant felt the printed disturbance w(0) = [pi, pi, pi]
        assert np.allclose(tr.disturbance[0], np.pi)
        sm = scen.extra_metrics(runs, compared)
        json.dumps(sm)  # metrics.json material
        # the figures are those of comparison_figures on each run
        for c in (compared, *compared.others):
            for name, t in ((mine, tr), (c.law.name, c.trajectory)):
                ref = seed000.comparison_figures(t.t, t.error, band=SETTLE_BAND, steady_from=STEADY_FROM_S)
                assert sm[f"{name}_mse_final"] == ref["mse_final"]
                assert np.array_equal(sm[f"{name}_rise_time_10pct_s"], ref["rise_time_10pct_s"], equal_nan=True)
        claims[mine] = sm["section6_claims"]
        # every compared run's limits are in the table, reported (this design's own runs are the checks)
        assert set(sm["joint_limits"]) == {"numpy"} | {f"compared {c.design_name}" for c in (compared, *compared.others)}
        text = "\n".join(scen.extra_report(sm))
        assert "### The claims of seed 000 Section 6, checked against each comparison law" in text
        assert "### Joint range, velocity and torque limits over the whole run" in text
        files = scen.extra_plots(runs, compared, tmp_path)
        assert all((tmp_path / f).stat().st_size > 0 for f in files)
    # the Block Control design answers against both comparison laws ...
    assert set(claims["hinf_block"]) == {"hinf_pd_gravity", "hinf_continuous"}
    # ... and the computed-torque design's report gives the same answer for its pair of runs
    assert claims["hinf_continuous"] == {"hinf_continuous": claims["hinf_block"]["hinf_continuous"]}
    # the printed gains table only in the Block Control design's report
    block_sm = section6_runs["hinf_block"][0].extra_metrics(*section6_runs["hinf_block"][1:])
    assert block_sm["gain_lambda_printed"] == list(seed000.PAPER_LAMBDA)
    assert block_sm["gain_design_has_section5_parameters"] is True
    cont_sm = section6_runs["hinf_continuous"][0].extra_metrics(*section6_runs["hinf_continuous"][1:])
    assert "gain_lambda_printed" not in cont_sm


def test_section6_without_comparison_has_no_claim(section6_runs):
    scen, runs, _ = section6_runs["hinf_block"]
    sm = scen.extra_metrics(runs, None)
    assert "section6_claims" not in sm and "hinf_block_mse_final" in sm
    assert "Section 6, checked" not in "\n".join(scen.extra_report(sm))


def test_section6_claim_rows_follow_the_numbers(section6_runs):
    """The report's yes/no answers are computed from the figures, from the Block Control side, per law."""
    scen = section6_runs["hinf_block"][0]
    figs = {"hinf_block": {"rise_time_10pct_s": 0.5, "steady_rms_error_rad": [0.1, 0.3, 0.2], "mse_final": 0.2},
            "hinf_continuous": {"rise_time_10pct_s": 0.9, "steady_rms_error_rad": [0.25, 0.1, 0.1],
                                "mse_final": 0.1},
            "hinf_pd_gravity": {"rise_time_10pct_s": 0.4, "steady_rms_error_rad": [0.5, 0.5, 0.5],
                                "mse_final": 0.3}}
    sm = {f"{n}_{k}": v for n, f in figs.items() for k, v in f.items()} | seed000.section6_claims(figs)
    lines = "\n".join(scen.extra_report(sm))
    # faster yes (0.5 < 0.9), better rejection no (max 0.3 > 0.25), lower MSE no (0.2 > 0.1)
    assert "| hinf_continuous | hinf_continuous | 0.9 s | 0.25 | 0.1 | yes | **no** | **no** |" in lines
    assert "| hinf_pd_gravity | hinf_pd_gravity | 0.4 s | 0.5 | 0.3 | **no** | yes | yes |" in lines
    figs["hinf_block"]["rise_time_10pct_s"] = float("nan")  # never reached: not faster
    assert seed000.section6_claim(figs["hinf_block"], figs["hinf_continuous"])["faster"] is False
    assert seed000.section6_claims({"hinf_continuous": figs["hinf_continuous"]}) == {}


def test_ramped_command_is_the_rest_to_rest_quintic():
    q0, qd, T = np.zeros(3), seed000.SECTION6_REFERENCE, 1.0
    for t, s, ds, dds in ((0.0, 0.0, 0.0, 0.0), (0.5, 0.5, 1.875, 0.0), (1.0, 1.0, 0.0, 0.0), (3.0, 1.0, 0.0, 0.0)):
        r = seed000.ramped_command(q0, qd, T, t)
        assert np.allclose(r, np.concatenate([s * qd, ds * qd, dds * qd]))
    # ramp 0: the bare constant reference from t = 0 (the step)
    assert np.array_equal(seed000.ramped_command(q0, qd, 0.0, 0.0), np.concatenate([qd, np.zeros(6)]))


def test_section6_variant_figures_show_the_step_leaving_the_range(arm3):
    """The step command saturates tau and leaves the range; the ramped one does not (the variants table)."""
    design, law = _law(arm3, "hinf_block", C=[[0.0, 0.0], [0.0, 1.0]], D=[0.0, 1.0])
    rows = []
    for ramp in (0.0, 1.0):
        scen = seed000.make(arm3, law, design, reference=None, experiment="section6", duration=SHORT_S,
                            reference_ramp=ramp, steady_from=STEADY_FROM_S)
        run = simulate(scen, NumpyController(law))
        m = scen.variant_metrics(run)
        assert m["peak_abs_q_rad"] == pytest.approx(np.abs(run.x[:, :3]).max(axis=0).tolist())
        # z replayed along the run is the controller's own state
        ctl = NumpyController(law)
        simulate(scen, ctl)
        assert max(m["z_peak_of_range"]) >= np.max(np.abs(ctl.z) / law.z_max)
        rows.append({"name": f"ramp {ramp:g}", "grid": {}, "paper": {}, "metrics": m, "error": None})
    step, ramped = rows[0]["metrics"], rows[1]["metrics"]
    assert step["saturated_samples"] > 0 and step["samples_outside_range"] > 0
    assert ramped["saturated_samples"] == 0 and ramped["samples_outside_range"] == 0
    summary, lines = scen.variants_summary(rows)
    assert summary["ramp 0"]["samples_outside_range"] == step["samples_outside_range"]
    assert any(line.startswith("| ramp 1 |") for line in lines)


def test_internal_state_peak_reads_the_numpy_run_as_the_replay_computes_it(arm3):
    """The z windup from a numpy run's own z record equals the replay's, to the bit; a record that is not the
    numpy path (a C-like float32 z, a run with a held z) is replayed instead."""
    from verify.loops.closed_loop import STATUS_FAULT

    design, law = _law(arm3, "hinf_block", C=[[0.0, 0.0], [0.0, 1.0]], D=[0.0, 1.0])
    scen = seed000.make(arm3, law, design, reference=None, experiment="section6", duration=SHORT_S,
                        steady_from=STEADY_FROM_S)
    run = simulate(scen, NumpyController(law))
    replayed = seed000.internal_state_peak(law, dataclasses.replace(run, z=None))
    assert seed000._numpy_z_path(law, run) is run.z
    assert seed000.internal_state_peak(law, run) == replayed
    rounded = dataclasses.replace(run, z=run.z.astype(np.float32).astype(float))
    assert seed000._numpy_z_path(law, rounded) is None
    held = dataclasses.replace(run, status=np.where(np.arange(len(run.t)) == 3, STATUS_FAULT, run.status))
    assert seed000._numpy_z_path(law, held) is None and seed000.internal_state_peak(law, held) == replayed


def test_section5_takes_the_walking_reference_of_the_design_file():
    biped = plants.load("biped6")
    design, law = _law(biped, "hinf_block", C=[[0.0, 0.0], [0.0, 1.0]], D=[0.0, 1.0])
    ref = walking(biped, rate_hz=100.0, duration=WALKING_PLAN_S)
    scen = seed000.make(biped, law, design, reference=ref, experiment="section5", duration=SHORT_S)
    runs = {"numpy": simulate(scen, NumpyController(law))}
    tr = runs["numpy"]
    assert np.array_equal(tr.desired[0], ref.sample(0.0)[0])
    assert np.allclose(tr.disturbance[0], seed000.SECTION5_DISTURBANCE)  # the push is on at t = 0
    sm = scen.extra_metrics(runs, None)
    assert set(k for k in sm if k.startswith("rms_error")) == {"rms_error_push1_0_5s_rad"}
    assert sm["gain_design_has_section5_parameters"] is True
    assert "printed (seed 000 Section 5) | -1.4916 | -0.6203" in "\n".join(scen.extra_report(sm))
    # without a duration option the run is the reference's
    assert seed000.make(biped, law, design, reference=ref, experiment="section5").duration == WALKING_PLAN_S


def test_section5_disturbance_is_the_printed_profile():
    f = [np.array(seed000.section5_disturbance(t), float).reshape(-1) for t in (0.0, 4.99, 5.0, 9.99, 10.0, 15.0)]
    on, off = seed000.SECTION5_DISTURBANCE, np.zeros(6)
    for got, want in zip(f, (on, on, off, off, on, off)):
        assert np.array_equal(got, want)


@pytest.mark.parametrize("options,key", [({"experiment": "section7"}, "experiment"),
                                         ({"experiment": "section6", "substeps": 0}, "substeps"),
                                         ({"experiment": "section6", "duration": -1.0}, "duration"),
                                         ({"experiment": "section6", "reference_ramp": -1.0}, "reference_ramp"),
                                         ({"experiment": "section6", "joint_range": "report"}, "joint_range_reason"),
                                         ({"experiment": "section6", "compare_with": "hinf_continuous"}, None),
                                         ({}, "experiment")])
def test_bad_options_are_refused(arm3, section6_runs, options, key):
    design, law = section6_runs["hinf_block"][2].design, section6_runs["hinf_block"][2].law
    with pytest.raises(OptionError) as err:
        seed000.make(arm3, law, design, reference=None, **options)
    assert err.value.key == key
    if key is None:
        assert "compare_with" in str(err.value)


def test_experiments_refuse_the_wrong_plant_or_reference(arm3, section6_runs):
    _, law = _law(arm3, "hinf_continuous")
    with pytest.raises(ValueError, match="section5.*6-DOF"):
        seed000.make(arm3, law, None, reference=None, experiment="section5")
    with pytest.raises(ValueError, match="constant reference"):
        seed000.make(arm3, law, None, reference=object(), experiment="section6")
    biped = plants.load("biped6")
    _, blaw = _law(biped, "hinf_continuous")
    with pytest.raises(ValueError, match="walking"):
        seed000.make(biped, blaw, None, reference=None, experiment="section5")
    with pytest.raises(OptionError, match="section6"):
        seed000.make(biped, blaw, None, reference=None, experiment="section5", settle_band=0.1)
