"""Seed 003 experiment (verify.scenarios.seed003): wiring, Table II, the joint-range and barrier checks.

Parts are built by hand (no pipeline): the biped, a short walking
reference, the BLF and PID designs; runs use the numpy step
(NumpyController) and, standing in for the generated C, the CasADi step
(CasadiController). Independent checks: the paper's own text (the Table II
ratios it states in words), sums over the trajectories recomputed here,
and runs made to fail (a sample moved out of the joint range or the
barrier set, a frozen gain that leaves the barrier set, an adaptive gain
that overflows).
"""

import dataclasses
import math

import numpy as np
import pytest

import plants
from synth.laws import blf, pid
from synth.options import OptionError
from synth.references.walking import walking
from verify.loops.controllers import CasadiController, NumpyController
from verify.loops.closed_loop import simulate
from verify.scenarios import SCENARIOS, seed003
from verify.scenarios.base import Compared

RATE = 1000.0

#: short reference: the walk's first swing starts at 1.9 s (t_start +
#: double support), so 3 s covers standing, the first swing and part of the
#: second; ours
DURATION = 3.0

#: RK4 step of the tests (10 substeps per 1 ms period; ours, for speed: the
#: design files use the seed's 10 us)
RK4_STEP = 1e-4

#: the BLF options of designs/biped6_blf.toml (K(0) = K*/2)
BLF_OPTIONS = dict(k0=[-1200.0] * 6 + [-50.0] * 6)

#: Sec. IV states the ratios to 4-5 significant digits
PAPER_TEXT_REL = 5e-5

#: sums recomputed here in another order (dot products): round-off only
SUM_REL = 1e-12


@pytest.fixture(scope="module")
def plant():
    return plants.load("biped6")


@pytest.fixture(scope="module")
def reference(plant):
    return walking(plant, rate_hz=RATE, duration=DURATION)


@pytest.fixture(scope="module")
def blf_parts(plant):
    d = blf.design(plant, rate_hz=RATE, **BLF_OPTIONS)
    return d, blf.law(d)


@pytest.fixture(scope="module")
def pid_parts(plant):
    d = pid.design(plant, rate_hz=RATE)
    return d, pid.law(d)


@pytest.fixture(scope="module")
def scenario(plant, blf_parts, reference):
    d, law = blf_parts
    return seed003.make(plant, law, d, reference=reference, rk4_step=RK4_STEP)


@pytest.fixture(scope="module")
def runs(scenario, blf_parts):
    _, law = blf_parts
    return {"numpy": simulate(scenario, NumpyController(law)), "generated_c": simulate(scenario, CasadiController(law))}


@pytest.fixture(scope="module")
def compared(scenario, pid_parts):
    d, law = pid_parts
    return Compared("biped6_pid", "pid", law, d, simulate(scenario, NumpyController(law)))


@pytest.fixture(scope="module")
def metrics(scenario, runs, compared):
    return scenario.extra_metrics(runs, compared)


def _check(checks, name):
    (c,) = [c for c in checks if c.name == name]
    return c


# ---------------------------------------------------------------- wiring

def test_registered_kind():
    assert SCENARIOS["seed003_gait"] == "verify.scenarios.seed003"


def test_make_wires_the_reference(scenario, reference, plant):
    assert scenario.duration == reference.duration
    assert scenario.simulator.substeps == 10
    q_d, v_d, _ = reference.sample(0.0)
    assert np.array_equal(scenario.x0, np.concatenate([q_d + 0.02, v_d]))
    for t in (0.0, 1.234, 2.5):
        assert np.array_equal(scenario.reference(t), reference.r(t))
        assert np.array_equal(scenario.desired(t), reference.sample(t)[0])
    assert scenario.checks is not None and scenario.extra_metrics is not None
    assert any("walking" in n for n in scenario.notes)


@pytest.mark.parametrize("options, key, words", [
    ({"compare_with": "pid"}, None, "compare_with"),   # removed: the comparison comes from the pipeline
    ({"rk4_step": 3e-4}, "rk4_step", "divide"),
    ({"rk4_step": -1e-5}, "rk4_step", "below the range"),
    ({"duration": DURATION + 1.0}, "duration", "longer than the reference"),
    ({"q0_offset": 0.5}, "q0_offset", "outside the joint ranges"),  # hip_abd range is +-10 deg
    ({"q0_offset": 0.1}, "q0_offset", "outside the BLF barrier set"),  # r_q of hip_abd is 4 deg
    ({"compiled": "false"}, "compiled", "not true or false"),  # a string is not a bool
])
def test_bad_option_is_refused_naming_the_key(plant, blf_parts, reference, options, key, words):
    d, law = blf_parts
    options = {"rk4_step": RK4_STEP, **options}
    with pytest.raises(OptionError, match=words) as exc:
        seed003.make(plant, law, d, reference=reference, **options)
    assert exc.value.key == key


def test_no_reference_is_refused(plant, blf_parts):
    d, law = blf_parts
    with pytest.raises(OptionError, match=r"\[reference\]") as exc:
        seed003.make(plant, law, d, reference=None)
    assert exc.value.key == "reference"


def test_other_robot_is_refused(blf_parts, reference):
    arm = plants.load("arm2")
    d, law = blf_parts
    with pytest.raises(ValueError, match="biped6"):
        seed003.make(arm, law, d, reference=reference)


# ---------------------------------------------------------------- Table II

def test_paper_table_ii_matches_the_ratios_in_its_text():
    t = seed003.PAPER_TABLE_II
    c = seed003.comparison("blf", {k: v[0] for k, v in t.items()}, "pid", {k: v[1] for k, v in t.items()})
    for key, stated in seed003.PAPER_RATIOS_TEXT.items():
        assert c["ratios"][key] == pytest.approx(stated, rel=PAPER_TEXT_REL)
        assert c["ratios_paper"][key] == c["ratios"][key]
    assert c["paper_ordering_reproduced_all"]  # the paper agrees with itself


def test_table_ii_of_the_runs(metrics, runs, compared, plant):
    hip, knee = plant.joint_names.index("l_hip_flex"), plant.joint_names.index("l_knee")
    for label, traj in {**runs, "compared": compared.trajectory}.items():
        got = metrics["table_ii"][label]
        e, u, T = traj.desired - traj.x[:-1, :plant.nq], traj.u, RATE ** -1
        assert got["J_e_hip"] == pytest.approx(e[:, hip] @ e[:, hip] * T, rel=SUM_REL)
        assert got["J_e_knee"] == pytest.approx(e[:, knee] @ e[:, knee] * T, rel=SUM_REL)
        assert got["J_c_hip"] == pytest.approx(u[:, hip] @ u[:, hip] * T, rel=SUM_REL)
        assert got["J_c_knee"] == pytest.approx(u[:, knee] @ u[:, knee] * T, rel=SUM_REL)
    c = metrics["comparison"]
    own, other = metrics["table_ii"]["numpy"], metrics["table_ii"]["compared"]
    assert c["ratios"]["J_e_knee_blf_over_pid"] == own["J_e_knee"] / other["J_e_knee"]
    assert c["ratios"]["J_c_hip_pid_over_blf"] == other["J_c_hip"] / own["J_c_hip"]
    assert metrics["compared"] == {"design": "biped6_pid", "family": "pid"}


def test_report_and_plots(scenario, metrics, runs, compared, tmp_path):
    lines = scenario.extra_report(metrics)
    assert lines[0] == "### Table II (seed 003) beside ours"
    assert any(line.startswith("| J_e_hip | 25892 | 9063.6 |") for line in lines)
    assert any("paper's ordering" in line for line in lines)
    files = scenario.extra_plots(runs, compared, tmp_path)
    assert "barrier_margin.png" in files and "fig8_knee_error.png" in files
    assert all((tmp_path / f).stat().st_size > 0 for f in files)


# ---------------------------------------------------------------- checks

def test_checks_pass_on_the_blf_run(scenario, runs, metrics, blf_parts):
    checks = scenario.checks(runs, metrics)
    assert {c.name for c in checks} == {f"{k} ({run})" for k in ("joint_range", "velocity_limit", "torque_limit")
                                        for run in runs} | {"barrier_set"}
    assert all(c.passed for c in checks), [c.figures for c in checks]
    b = metrics["barrier"]["numpy"]
    assert b["samples_outside"] == 0 and b["samples_clipped"] == 0 and b["adaptive_gain_finite"]
    jr = metrics["joint_range"]["numpy"]  # the closest approach to a joint bound, in degrees, negative inside
    assert jr["worst_excursion_deg"] == pytest.approx(-math.degrees(jr["position"]["closest"]["margin"]))
    assert jr["worst_excursion_deg"] < 0 and jr["inside"]
    assert 0 < b["margin_min"] < 1
    # K(t) is the state the numpy run recorded, and a replay of numpy_step along the run gives it too
    _, law = blf_parts
    run = runs["numpy"]
    assert np.array_equal(seed003.adaptive_gain(law, run), run.z)
    replayed = seed003.adaptive_gain(law, dataclasses.replace(run, z=None, y=run.y[:200], r=run.r[:200]))
    assert np.array_equal(replayed, run.z[:201])


def test_pid_design_gets_only_the_joint_range_check(plant, pid_parts, blf_parts, reference, runs, compared):
    # the PID design compared with the BLF one: the BLF's barrier figures are
    # reported, but only the PID's own joint range is a check of this design
    d, law = pid_parts
    scen = seed003.make(plant, law, d, reference=reference, rk4_step=RK4_STEP)
    own = {"numpy": compared.trajectory}  # the PID's numpy run in the same experiment
    d_blf, law_blf = blf_parts
    sm = scen.extra_metrics(own, Compared("biped6_blf", "blf", law_blf, d_blf, runs["numpy"]))
    checks = scen.checks(own, sm)
    assert [c.name for c in checks] == ["joint_range (numpy)", "velocity_limit (numpy)", "torque_limit (numpy)"]
    assert all(c.passed for c in checks)
    assert sm["barrier"] == {} and sm["barrier_compared"]["samples_outside"] == 0
    assert sm["comparison"]["ratios"]["J_e_hip_blf_over_pid"] == (
        sm["table_ii"]["compared"]["J_e_hip"] / sm["table_ii"]["numpy"]["J_e_hip"])
    assert any(line.startswith("- Barrier set (compared design)") for line in scen.extra_report(sm))


def test_joint_range_check_fails_on_a_sample_outside(scenario, runs, compared, plant):
    bad = runs["numpy"]
    x = bad.x.copy()
    j = plant.joint_names.index("l_knee")
    x[1500, j] = plant.q_max[j] + math.radians(0.5)
    bad_runs = {"numpy": dataclasses.replace(bad, x=x)}
    c = _check(scenario.checks(bad_runs, scenario.extra_metrics(bad_runs, compared)), "joint_range (numpy)")
    assert not c.passed
    worst = plant.q_max[j] + math.radians(0.5)
    assert "1 of" in c.figures and f"joint 'l_knee' position peaks at {worst:.6g} at t = 1.5 s" in c.figures


def test_barrier_check_fails_on_a_sample_outside(scenario, runs, blf_parts):
    d, _ = blf_parts
    bad = runs["numpy"]
    y = bad.y.copy()
    # move one sample's error onto the far side of the ellipsoid ||Delta||_P^2 = 2 x+
    k = 2000
    delta = y[k] - bad.r[k, :12]
    direction = delta / math.sqrt(delta @ d.P @ delta)
    y[k] = bad.r[k, :12] + 1.01 * math.sqrt(2 * d.x_plus) * direction
    bad_runs = {"numpy": dataclasses.replace(bad, y=y)}
    sm = scenario.extra_metrics(bad_runs, None)
    c = _check(scenario.checks(bad_runs, sm), "barrier_set")
    assert not c.passed
    assert sm["barrier"]["numpy"]["samples_outside"] == 1
    assert "at t = 2.000 s" in c.figures


def test_barrier_check_fails_on_a_non_finite_gain(runs, plant, reference):
    # K(0) = -1e200: the c2 term of (12) overflows on the first step
    d = blf.design(plant, rate_hz=RATE, k0=[-1e200] * 12)
    scen = seed003.make(plant, blf.law(d), d, reference=reference, rk4_step=RK4_STEP)
    some_run = {"numpy": runs["numpy"]}
    sm = scen.extra_metrics(some_run, None)
    assert not sm["barrier"]["numpy"]["adaptive_gain_finite"]
    c = _check(scen.checks(some_run, sm), "barrier_set")
    assert not c.passed and "NOT finite" in c.figures


def test_frozen_gain_leaves_the_barrier_set_where_the_adaptive_law_stays(plant, reference):
    # A softer K* (poles -25, -35; ours) and a tighter box: with K frozen at
    # K* the gravity load and the gait push Delta out of the barrier set;
    # the adaptation (12) keeps it inside, with K(t) visibly adapted.
    d = blf.design(plant, rate_hz=RATE, poles=(-25.0, -35.0), range_fraction=0.3, lam=0.1)
    law = blf.law(d)
    scen = seed003.make(plant, law, d, reference=reference, rk4_step=RK4_STEP)

    class FrozenGain(NumpyController):
        def step(self, x, r):
            u, status = super().step(x, r)
            self.z = np.array(self.law.z0)
            return u, status

    adaptive = {"numpy": simulate(scen, NumpyController(law))}
    sm = scen.extra_metrics(adaptive, None)
    assert _check(scen.checks(adaptive, sm), "barrier_set").passed
    assert sm["barrier"]["numpy"]["adaptive_gain_max_abs"] > 1.5 * np.abs(law.z0).max(), "(12) did not adapt"
    frozen = {"numpy": simulate(scen, FrozenGain(law))}
    c = _check(scen.checks(frozen, scen.extra_metrics(frozen, None)), "barrier_set")
    assert not c.passed, c.figures
