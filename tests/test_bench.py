"""verify.sweeps.bench: the figures it reports follow from the counts it measures, by its stated model."""

import shutil
import subprocess
from pathlib import Path

import pytest

from codegen import casadi_c, cycles
from codegen import spec as spec_mod
from verify.sweeps import bench
from verify.driver.pipeline import prepare

DESIGNS = Path(__file__).resolve().parent.parent / "designs"
HAVE_ARM = shutil.which("arm-none-eabi-gcc") is not None
#: a straight-line law: no trig, no select, so every law instruction runs once per step
STRAIGHT_LINE = DESIGNS / "cart_table_lmi.toml"


@pytest.mark.parametrize("mnemonic, operands, expected", [
    ("vmul.f32", "s0, s1, s2", ("fp", 1)),
    ("vadd.f32", "s0, s1, s2", ("fp", 1)),
    ("vfma.f32", "s0, s1, s2", ("fpmac", 3)),
    ("vdiv.f32", "s0, s1, s2", ("fpdiv", 14)),
    ("vsqrt.f32", "s0, s1", ("fpdiv", 14)),
    ("vldr", "s15, [r3, #4]", ("vldr", 2)),
    ("vstr", "s15, [r1]", ("vstr", 2)),
    ("vpush", "{d8-d9}", ("vstr", 5)),
    ("vpop", "{s16}", ("vldr", 2)),
    ("push", "{r4, r5, lr}", ("store", 4)),
    ("pop", "{r4, pc}", ("branch", 3)),
    ("ldr.w", "r3, [pc, #8]", ("load", 2)),
    ("ldrd", "r2, r4, [r0]", ("load", 3)),
    ("itte", "ne", ("it", 1)),
    ("vnegmi.f32", "s12, s12", ("fp", 1)),
    ("movs", "r0, #0", ("int", 1)),
    ("bpl.n", "2d4 <x>", ("branch", 1)),
    ("bx", "lr", ("branch", 1)),
    ("udiv", "r0, r1, r2", ("div", 12)),
    ("vmov", "r0, r1, d0", ("fp", 2)),
])
def test_instruction_classes_follow_the_stated_model(mnemonic, operands, expected):
    assert cycles.instruction_class(mnemonic, operands) == expected


def test_floor_is_the_operation_counts_at_the_stated_costs():
    counts = {"add": 10, "mul": 7, "div": 2, "sincos": 3, "minmax": 4, "rcbrt": 1, "call:expf": 1,
              "inputs": 99, "constants": 99, "outputs": 99}
    assert cycles.floor_cycles(counts) == 10 + 7 + 2 * 14 + 3 * 25 + 4 * 3 + 25 + cycles.LIBM_CALL_COST


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    return bench.bench_design(STRAIGHT_LINE, samples=10)


def test_bench_figures_of_a_small_design(straight):
    r = straight
    assert r["design"] == "cart_table_lmi" and r["period_us"] == pytest.approx(2e5)
    assert r["prepare_s"] > 0 and r["emit_and_build_s"] > 0
    st = prepare(STRAIGHT_LINE)
    fn = casadi_c.law_function(spec_mod.law_spec(st.law, r["prefix"]))
    assert r["operations"] == casadi_c.operation_counts(fn)
    assert r["floor_cycles"] == cycles.floor_cycles(r["operations"]) > 0
    if not HAVE_ARM:
        assert "skipped" in r["step_instructions"]
        return
    for key in ("floor_cycles", "cycles_per_step", "ratio_to_floor", "law_ratio_to_floor", "period_share_pct"):
        assert key in r
    assert r["ratio_to_floor"] == pytest.approx(r["cycles_per_step"] / r["floor_cycles"], abs=0.01)
    assert r["law_ratio_to_floor"] == pytest.approx(r["law_cycles"] / r["floor_cycles"], abs=0.01)
    assert r["period_share_pct"] == pytest.approx(100 * r["cycles_per_step"] / (r["period_us"] * 120), rel=1e-3)
    assert r["cycles_per_step"] >= r["cycles_per_step_0ws"] >= r["instructions_per_step"]
    assert r["law_cycles"] < r["cycles_per_step"] and r["library_math_symbols"] == []
    assert r["step_instructions"]["max"] == r["instructions_per_step"]


@pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found")
def test_law_cycles_are_the_sum_of_its_instruction_costs(straight, tmp_path):
    """Re-derive the law's 0-wait-state cycles from the disassembly alone.

    cart_table_lmi's law is straight-line code: each instruction of
    ``<p>_law_eval`` runs once per step, so its cycles are the sum of the
    per-instruction costs plus one pipeline refill for the return.
    """
    import codegen

    st = prepare(STRAIGHT_LINE)
    art = codegen.emit(st.law, tmp_path / "o", prefix=straight["prefix"])
    dump = subprocess.run(["arm-none-eabi-objdump", "-d", art.target_elf], capture_output=True, text=True,
                          check=True).stdout
    body = dump.split(f"<{straight['prefix']}_law_eval>:\n", 1)[1].split("\n\n", 1)[0]
    total = n = 0
    for line in body.splitlines():
        m = cycles._OBJDUMP_LINE.match(line)
        if m and not m.group(3).startswith("."):
            cls, cyc = cycles.instruction_class(m.group(3), m.group(4).strip())
            assert cls != "branch" or m.group(3) == "bx", line       # straight-line indeed
            total += cyc
            n += 1
    assert straight["law_instructions"] == n
    assert straight["law_cycles_0ws"] == total + cycles.BRANCH_REFILL


def test_markdown_table_has_a_row_per_design(straight):
    text = bench._markdown([straight, {"design": "broken", "error": "DesignError: x"}])
    assert "| cart_table_lmi |" in text and "| broken | DesignError: x |" in text
    assert f"{bench.FLASH_WAIT_STATES} flash wait states" in text


@pytest.mark.skipif(not HAVE_ARM, reason="arm-none-eabi-gcc not found")
def test_budget_and_bench_price_a_step_by_the_one_model(tmp_path):
    """codegen.cycles.CycleModel on the budget's emulator (codegen.emulator.Tm4c1294) and on the bench's
    (codegen.pil.PilController) gives the same cycles for the same step and inputs: one model, two runners."""
    import numpy as np

    import codegen
    from codegen import budget
    from codegen.emulator import Tm4c1294
    from codegen.pil import PilController

    st = prepare(STRAIGHT_LINE)
    art = codegen.emit(st.law, tmp_path / "o", prefix="ctb")
    rng = np.random.default_rng(3)
    x, r = rng.uniform(-0.1, 0.1, st.law.nx), rng.uniform(-0.1, 0.1, st.law.nr)
    pil = PilController(art)
    on_pil = cycles.CycleModel(pil.emulator, art.target_elf, "ctb_law_eval")
    pil.step(x, r)                      # the same state as the emulator's first step after init
    pil.reset()
    on_pil.take()
    pil.step(x, r)
    c_pil = on_pil.take()
    emu = Tm4c1294(art.target_elf)
    assert emu.boot()["loop_started"]
    on_emu = cycles.CycleModel(emu._mu, art.target_elf, "ctb_law_eval")
    state, xa, ra, ua = (emu.symbols[f"ctb_{k}"][0] for k in ("state", "x", "r", "u"))
    emu.call("ctb_init", state)
    emu.write_floats("ctb_x", x)
    emu.write_floats("ctb_r", r)
    on_emu.take()
    emu.call("ctb_step", state, xa, ra, ua)
    c_emu = on_emu.take()
    for key in ("instructions", "cycles", "cycles_0ws", "law_cycles"):
        assert c_emu[key] == c_pil[key] > 0, key
    # the budget's figure is that model's, plus the exception entry/exit (no board: no ADC wait)
    counts = budget.step_counts(art.out_dir, "ctb", [(x, r)])
    b = budget.step_cycles(counts)
    assert b["cycles_high"] == counts["cycles"] + budget.EXCEPTION_CYCLES_HIGH
    assert b["cycles_low"] == counts["cycles_0ws"] + budget.EXCEPTION_CYCLES_LOW
    assert "codegen.cycles" in b["model"]
