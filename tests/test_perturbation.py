"""The perturbation test on the end-to-end window: every design built as another machine would build it.

Each member of :data:`verify.campaigns.perturb.PERTURBATIONS` (solver tolerances
x100 and /100, every input moved by a few ulps, BLAS on one thread) builds
each design in a process of its own, with every gate and the golden
figures of the short window on: the build must install. The nominal build
(BLAS on this machine's cores) is the end-to-end test itself
(tests/test_designs.py); ``make perturb`` runs every member full length.
"""

from pathlib import Path

import pytest

from plants.perturbation import ENV, Perturbation, current
from verify.checks import golden
from verify.campaigns import perturb

DESIGNS = sorted((Path(__file__).resolve().parent.parent / "designs").glob("*.toml"))
#: the members run here; blas_4_threads runs in `make perturb` (the nominal run already has several)
MEMBERS = ("solver_tol_x100", "solver_tol_div100", "inputs_ulps", "blas_1_thread")


@pytest.mark.parametrize("member", MEMBERS)
@pytest.mark.parametrize("design", DESIGNS, ids=[d.stem for d in DESIGNS])
def test_every_gate_and_golden_holds_on_another_machine(member, design, tmp_path):
    code, text = perturb.run_member(member, [design], tmp_path, duration=golden.SHORT_DURATION)
    assert code == 0, f"{design.stem} under {member} ({perturb.PERTURBATIONS[member][0]}):\n{text[-3000:]}"
    assert (tmp_path / design.stem / "metrics.json").is_file()


def test_perturbation_moves_inputs_by_at_most_its_ulps_and_is_seeded():
    p = Perturbation(input_ulps=4, seed=3)
    moved = [p.move(0.1, "d", i) for i in range(200)]
    ulp = abs(float(__import__("numpy").spacing(0.1)))
    assert max(abs(m - 0.1) for m in moved) <= 4 * ulp * (1 + 1e-12)
    assert len(set(moved)) > 1 and moved == [p.move(0.1, "d", i) for i in range(200)]
    assert Perturbation().move(0.1, "d") == 0.1


def test_environment_carries_the_member_and_refuses_unknown_keys(monkeypatch):
    monkeypatch.setenv(ENV, perturb.PERTURBATIONS["solver_tol_x100"][1][ENV])
    assert current().solver_tol_scale == 100.0
    from synth.solvers import lmi

    assert lmi.solver_options()["tol_feas"] == pytest.approx(100 * lmi.SOLVER_TOL)
    monkeypatch.setenv(ENV, '{"solver_scale": 2}')
    with pytest.raises(ValueError, match="unknown keys.*solver_scale"):
        current()
    monkeypatch.delenv(ENV)
    assert current().is_identity
