"""The premises of a law's proof (synth.premises, verify.checks.premises; issue 29 item 1).

Every family whose report claims a proof lists the premises of that proof
with their figures, and a report never says the proof covers a run when
one failed. The figures are compared with what is computed here
independently: Pinocchio's forward dynamics and the families' numpy steps
(not the CasADi model the premises are written in), a continuous-time
integration with no hold, the hand-computed largest excess over a limit,
and the blf design solved again at and around the edge of its
attraction-inside-barrier premise. Short runs only (20-30 samples).
"""

import math
import re
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plants.reference import PinocchioDynamics
from synth.laws import blf
from synth.premises import EXACT_TORQUE_REL, KINDS, Premise, run_figure
from verify.checks import premises
from verify.driver import design_file, stages
from verify.loops.closed_loop import STATUS_SATURATED, simulate
from verify.loops.controllers import NumpyController
from verify.reporting.premises import premises_lines

DESIGNS = Path(__file__).resolve().parent.parent / "designs"
SEEDS = sorted(DESIGNS.glob("*.toml"))

#: families whose report makes no guarantee claim (tuned, not proved): no certificate, so no premises
NO_PROOF = {"pid"}

#: samples of the short runs (the figures are per sample; a few dozen show a hold, a clip, a failed bound)
N_STEPS = 20

#: the same figure through CasADi's model (the premises') and Pinocchio (here): both in double, of sums of
#: O(1e2)-O(1e4) terms; 1e-9 relative is far above their round-off and far below any wrong term
FIGURE_REL = 1e-9


def _prepare(name: str, *, duration: float | None = 0.05, with_scenario: bool = True, **changes):
    """A design file's stages, with ``changes`` edits of its tables (``law__options__u_max=0.05``)."""
    path = DESIGNS / f"{name}.toml"
    cfg = design_file.load(path)
    for dotted, value in changes.items():
        *tables, key = dotted.split("__")
        t = cfg
        for part in tables:
            t = t.setdefault(part, {})
        t[key] = value
    return stages.prepare_config(cfg, path, duration=duration if with_scenario else None,
                                 with_scenario=with_scenario)


def _run(st, n: int = N_STEPS):
    return simulate(st.scenario, NumpyController(st.law), n_steps=n)


def _ends(st, tr):
    """The run's references and disturbances at the N + 1 instants t_0..t_N (both ends of every period)."""
    N = len(tr.t)
    t_all = np.append(tr.t, N * tr.period)
    R = np.vstack([tr.r, st.scenario.references(t_all[-1:])])
    D = st.scenario.simulator.disturbance_samples(t_all)
    return R, (D if D.size else np.zeros((N + 1, tr.u.shape[1])))


def _premise(law, key: str):
    return next(p for p in law.premises if p.key == key)


# ---------------------------------------------------------------- every family


@pytest.mark.parametrize("path", SEEDS, ids=[p.stem for p in SEEDS])
def test_every_family_with_a_proof_lists_its_premises_with_their_figures(path):
    st = _prepare(path.stem, with_scenario=False)
    law = st.law
    family = st.cfg["law"]["family"]
    if family in NO_PROOF:
        assert law.certificate is None and law.premises == ()
        return
    assert law.premises, f"{path.stem}: the family {family!r} claims a proof and lists no premise"
    keys = [p.key for p in law.premises]
    assert len(set(keys)) == len(keys)
    for p in law.premises:
        assert isinstance(p, Premise) and p.kind in KINDS
        assert p.key and p.name and p.statement, p.key
        if p.kind == "design":
            # the design's figure is given and its verdict agrees with it: value <= bound is "held"
            assert p.value is not None and math.isfinite(p.value), p.key
            assert p.design_verdict() is (p.value <= p.bound), (p.key, p.value, p.bound, p.held)
            assert p.design_verdict(), f"{path.stem}: the seed design breaks its own premise {p.key!r}"
        elif p.kind in ("run", "initial"):
            assert p.unit and p.figure.n_in() == 5 and p.figure.numel_out(0) == 1, p.key
            assert p.figure.numel_in(0) == law.nx and p.figure.numel_in(1) == law.nr, p.key
            assert p.figure.numel_in(2) == law.nz and p.figure.numel_in(3) == law.nu, p.key
        elif p.kind == "unchecked":
            assert p.why, p.key
        if p.kind != "design":
            # what a run shows instead when the premise fails (or, unchecked, why it cannot be checked)
            assert p.then or p.why, p.key
    if law.certificate is not None:  # the certificate's own region is one of its proof's premises
        assert any(p.kind == "certificate" for p in law.premises), path.stem


def test_a_law_without_a_proof_is_reported_without_premises():
    st = _prepare("biped6_pid", duration=0.01)
    res = premises.assess(st.law, st.scenario, runs={"numpy": _run(st, 5)})
    assert res == {"applies": False, "reason": "the law states no certificate"}
    assert "No premises to check: the law states no certificate." in premises_lines(res)


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="proof"), "kind must be one of"),
    (dict(kind="run"), "needs figure"),
    (dict(kind="design"), "needs its value or its verdict"),
    (dict(kind="unchecked"), "say why"),
])
def test_a_premise_without_what_judges_it_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Premise("k", "name", "statement", **kwargs)


# ---------------------------------------------------------------- pd_feedforward: the proof's closed loop


@pytest.fixture(scope="module")
def arm2_pdff():
    return _prepare("arm2_pdff")


def test_the_closed_loop_premise_holds_without_a_hold_and_fails_by_the_hold(arm2_pdff):
    st, law = arm2_pdff, arm2_pdff.law
    n, T = st.plant.nq, st.scenario.simulator.period
    dyn = PinocchioDynamics(st.plant)
    funcs = premises.point_functions(st.plant, law)
    t = np.arange(N_STEPS + 1) * T
    R = st.scenario.references(t)
    assert np.all(st.scenario.simulator.disturbance_samples(t) == 0.0)  # seed 002's experiment has none

    def tau(x, r):
        return law.numpy_step(x, r, np.zeros(0))[0]

    # the continuous-time law on the plant, integrated to 1e-11 with no hold (Pinocchio's dynamics)
    def f(s, x):
        return np.concatenate([x[n:], dyn.aba(x[:n], x[n:], tau(x, st.scenario.references(np.array([s]))[0]))])

    sol = solve_ivp(f, (0.0, t[-1]), np.asarray(st.scenario.x0, float), t_eval=t, rtol=1e-11, atol=1e-11)
    X = sol.y.T
    U = np.array([tau(X[k], R[k]) for k in range(N_STEPS + 1)])
    zero = np.zeros((N_STEPS, n))
    common = dict(t=t[:-1], x=X, r=R[:-1], r_end=R[-1], z=None, d=zero, d_end=np.zeros(n))
    exact = premises.evaluate_arrays(funcs, tau_start=U[:-1], tau_end=U[1:], **common)
    assert exact["figures"]["closed_loop"]["max"] <= EXACT_TORQUE_REL * 1e-3
    # the same states with the torque held over each period: the hold alone breaks it, at the period's end
    held = premises.evaluate_arrays(funcs, tau_start=U[:-1], tau_end=U[:-1], **common)
    assert held["figures"]["closed_loop"]["max"] > 1e3 * EXACT_TORQUE_REL
    assert held["figures"]["closed_loop"]["at"] == "end of a period"

    # a sampled run of the experiment: on the model's plant, M a + C v + g is the held torque u[k] itself at
    # the end of period k, so the figure there is |u[k] - tau(x[k+1], r[k+1])| / (1 + |tau(x[k+1], r[k+1])|)
    tr = _run(st)
    res = premises.assess(law, st.scenario, runs={"numpy": tr})
    e = next(p for p in res["premises"] if p["key"] == "closed_loop")
    ends = [np.linalg.norm(tr.u[k] - tau(tr.x[k + 1], R[k + 1])) / (1.0 + np.linalg.norm(tau(tr.x[k + 1], R[k + 1])))
            for k in range(N_STEPS)]
    assert e["evaluations"][0]["value"] == pytest.approx(max(ends), rel=FIGURE_REL)
    assert e["held"] is False and res["covers"] is False
    assert "the proof does not cover this run" in res["verdict"]


# ---------------------------------------------------------------- the law's output unclipped


@pytest.mark.parametrize("name, changes", [
    ("arm3_hinf_continuous", {"scenario__reference_ramp": 0.0}),   # the bare step saturates (README)
    ("arm3_hinf_block", {"scenario__reference_ramp": 0.0}),        # a law with an internal state z
    ("cart_table_preview", {"law__options__u_max": 0.05}),         # a linear plant (no acceleration)
])
def test_the_unclipped_premise_is_the_largest_excess_over_the_limit(name, changes):
    st = _prepare(name, **changes)
    law, tr = st.law, _run(st)
    R, _ = _ends(st, tr)
    N = len(tr.t)
    zs = tr.z if tr.z is not None else np.zeros((N + 1, 0))
    # the law's own (unclipped) output by its numpy step at every instant the premise is evaluated at
    excess = max(float(np.max(np.abs(law.numpy_step(tr.x[k], R[k], zs[k])[0]) - law.u_max))
                 for k in range(N + 1))
    assert excess > 0.0, "the run was meant to saturate"
    assert np.any(tr.status & STATUS_SATURATED)  # and the wrapper says it did
    res = premises.assess(law, st.scenario, runs={"numpy": tr})
    e = next(p for p in res["premises"] if p["key"] == "unclipped")
    assert e["evaluations"][0]["value"] == pytest.approx(excess, rel=FIGURE_REL, abs=FIGURE_REL)
    assert e["held"] is False and res["covers"] is False
    # and unsaturated, the same premise holds by the same figure
    st_ok = _prepare(name)
    ok = premises.assess(st_ok.law, st_ok.scenario, runs={"numpy": _run(st_ok)})
    e_ok = next(p for p in ok["premises"] if p["key"] == "unclipped")
    assert e_ok["held"] is True and e_ok["evaluations"][0]["value"] < 0.0


def test_a_continuous_time_law_held_over_the_period_fails_its_premise_by_the_hold():
    st = _prepare("arm3_hinf_continuous")
    law = st.law
    tr = _run(st)
    R, _ = _ends(st, tr)
    res = premises.assess(law, st.scenario, runs={"numpy": tr})
    e = next(p for p in res["premises"] if p["key"] == "continuous_time")

    def gap(k_state, k_torque):
        t = law.numpy_step(tr.x[k_state], R[k_state], np.zeros(0))[0]
        return np.linalg.norm(tr.u[k_torque] - t) / (1.0 + np.linalg.norm(t))

    # unclipped (the ramp): the start of a period has the law's torque, its end the torque of the start
    assert max(gap(k, k) for k in range(N_STEPS)) <= EXACT_TORQUE_REL
    hand = max(gap(k + 1, k) for k in range(N_STEPS))
    assert e["evaluations"][0]["value"] == pytest.approx(hand, rel=FIGURE_REL)
    assert e["evaluations"][0]["at"] == "end of a period" and e["held"] is False
    assert res["verdict"].startswith("the proof does not cover this run: premise 'a continuous-time law' failed")


# ---------------------------------------------------------------- certificates on what the law reads


def test_the_output_feedback_certificate_premise_is_judged_on_the_measured_output():
    st = _prepare("cart_table_lmi", duration=None)
    law = st.law
    tr = _run(st)
    C = np.asarray(st.plant.C, float)
    # the CasADi monitor (the premise reads the numpy twin) on p = C x, the output the controller reads
    hand = min(law.margin(C @ tr.x[k], tr.r[k], tr.z[k]) for k in range(len(tr.t)))
    res = premises.assess(law, st.scenario, runs={"numpy": tr})
    e = next(p for p in res["premises"] if p["key"] == "ellipsoid_run")
    assert e["evaluations"][0]["value"] == pytest.approx(hand, rel=1e-12, abs=1e-12)
    assert e["held"] is (hand >= 0.0)


# ---------------------------------------------------------------- blf (seed 003): bound (4) and its least zeta0


@pytest.fixture(scope="module")
def biped6_blf():
    st = _prepare("biped6_blf")
    tr = _run(st, 30)
    return st, tr, premises.assess(st.law, st.scenario, runs={"numpy": tr})


def _least_zeta0(st, tr) -> float:
    """max of ||w||^2 - zeta1 ||Delta||^2 over both ends of every period, w = a - a_d - K Delta with a from
    Pinocchio's forward dynamics under the torque on the pins (held over the period)."""
    d, n = st.design, st.design.n
    dyn = PinocchioDynamics(st.plant)
    R, D = _ends(st, tr)
    vals = []
    for k in range(len(tr.t)):
        for j in (k, k + 1):
            x, r, z = tr.x[j], R[j], tr.z[j]
            delta = x - r[:2 * n]
            w = dyn.aba(x[:n], x[n:], tr.u[k] + D[j]) - r[2 * n:] - (z[:n] * delta[:n] + z[n:] * delta[n:])
            vals.append(w @ w - d.zeta1 * delta @ delta)
    return max(vals)


def test_blf_report_says_the_proof_does_not_cover_its_run_and_gives_the_least_zeta0(biped6_blf):
    st, tr, res = biped6_blf
    d = st.design
    least = _least_zeta0(st, tr)
    assert least > d.zeta0  # seed 003's law (11) leaves the whole drift in w: far above zeta0 = 1
    e = next(p for p in res["premises"] if p["key"] == "perturbation_bound_4")
    assert e["held"] is False
    assert e["evaluations"][0]["value"] == pytest.approx(least, rel=FIGURE_REL)
    assert res["covers"] is False and "premise 'perturbation bound (4)' failed" in res["verdict"]
    t = res["tightened"]["perturbation_bound_4"]
    assert t["least_bound"] == pytest.approx(least, rel=FIGURE_REL) and t["zeta0"] == t["least_bound"]
    # LMI (13) does not contain zeta0: solved again it gives the same P, which passes it (Sigma(P) < 0 here)
    A_K = d.A + d.B @ d.K_star
    sigma = blf.sigma_matrix(d.P, A_K, d.gamma, d.zeta1, d.Q_x, d.Q_zeta, d.B)
    s_max = float(np.max(np.linalg.eigvalsh(0.5 * (sigma + sigma.T))))
    assert t["P_unchanged"] and t["lmi_holds"] and s_max < 0.0
    assert t["lmi_sigma_max_eig"] == pytest.approx(s_max, rel=1e-9)
    # but the attraction level (varrho + zeta0/2) / gamma it gives is far outside the barrier 2 x+
    assert t["attraction_level_P"] == pytest.approx((d.varrho + least / 2.0) / d.gamma, rel=1e-12)
    assert t["barrier_level_P"] == pytest.approx(2.0 * d.x_plus, rel=1e-12)
    assert t["holds"] is (t["attraction_level_P"] < t["barrier_level_P"]) is False
    text = "\n".join(premises_lines(res))
    assert "**The proof does not cover this run**" in text
    assert f"is {least:.4g} rad^2/s^4" in text and "**it does not hold**" in text
    # the statements' |w|, ||Delta||^2 are escaped: every row of a table has its header's cells
    for table in text.split("\n\n"):
        rows = [r for r in table.splitlines() if r.startswith("|")]
        widths = {len(re.split(r"(?<!\\)\|", r)) for r in rows}
        assert len(widths) <= 1, table


def test_blf_tightened_certificate_holds_exactly_below_its_edge(biped6_blf):
    st, _, _ = biped6_blf
    d = st.design
    tighten = _premise(st.law, "perturbation_bound_4").tighten
    # the largest zeta0 whose attraction level is inside the barrier: (varrho + zeta0/2) / gamma = 2 x+
    edge = 2.0 * (d.gamma * 2.0 * d.x_plus - d.varrho)
    below, above = tighten(0.99 * edge), tighten(1.01 * edge)
    assert below["holds"] and below["attraction_over_barrier"] < 1.0
    assert not above["holds"] and above["attraction_over_barrier"] > 1.0
    assert below["lmi_holds"] and above["lmi_holds"]


def test_blf_with_the_model_fed_forward_is_covered_on_the_nominal_run():
    # option feedforward = "model" cancels the model's drift in u: on its own plant w is the hold's alone,
    # so (4) holds with zeta0 = 1 and every premise with it (the check is not one that always fails)
    st = _prepare("biped6_blf", law__options__feedforward="model")
    tr = _run(st, 30)
    res = premises.assess(st.law, st.scenario, runs={"numpy": tr})
    assert _least_zeta0(st, tr) <= st.design.zeta0
    assert res["covers"] is True and res["tightened"] == {}
    assert res["verdict"] == "the proof covers this run: every premise held wherever it was checked"


def test_a_run_premise_on_a_drawn_plant_sees_that_plant(arm2_pdff):
    # the figure's acceleration comes from the run's plant: the campaign's link factors f reach it. At one
    # instant with the law's own torque on the pins, the model's plant meets the proof's closed loop to
    # round-off and a 20 % heavier one does not
    st, law = arm2_pdff, arm2_pdff.law
    n = st.plant.nq
    funcs = premises.point_functions(st.plant, law)
    x0 = np.asarray(st.scenario.x0, float)
    r0 = st.scenario.references(np.zeros(1))
    u0 = law.numpy_step(x0, r0[0], np.zeros(0))[0][None, :]
    args = dict(t=np.zeros(1), x=np.vstack([x0, x0]), r=r0, r_end=r0[0], z=None, tau_start=u0, tau_end=u0,
                d=np.zeros((1, n)), d_end=np.zeros(n))
    nominal = premises.evaluate_arrays(funcs, **args)["figures"]["closed_loop"]["max"]
    drawn = premises.evaluate_arrays(funcs, factors=np.full(3 * n, 1.2), **args)["figures"]["closed_loop"]["max"]
    assert nominal <= EXACT_TORQUE_REL * 1e-3
    assert drawn > 1e3 * EXACT_TORQUE_REL


def test_a_figure_that_needs_the_acceleration_fails_on_a_plant_without_one():
    st = _prepare("cart_table_preview")
    # the cart-table has no acceleration to give: a premise whose figure needs one is failed, never passed
    x, r, z = ca.SX.sym("x", st.law.nx), ca.SX.sym("r", st.law.nr), ca.SX.sym("z", st.law.nz)
    tau, a = ca.SX.sym("tau", 1), ca.SX.sym("a", 1)
    needs_a = Premise("needs_a", "needs a", "|a| <= 1", "run", bound=1.0, unit="-",
                      figure=run_figure("needs_a", x, r, z, tau, a, a[0] * a[0]))
    law = replace(st.law, premises=(needs_a,))
    res = premises.assess(law, st.scenario, runs={"numpy": _run(st, 5)})
    e = res["premises"][0]
    assert e["held"] is False and e["evaluations"][0]["value"] == float("inf")
