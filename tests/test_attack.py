"""The attack harness can fail: a broken wrapper is caught.

Every design's own generated step is attacked in tests/test_designs.py, on
the build the end-to-end test has already made (one build per design).
"""

import re
from pathlib import Path


import codegen
from verify import attack
from verify.driver.pipeline import prepare

DESIGNS = sorted((Path(__file__).resolve().parent.parent / "designs").glob("*.toml"))
#: steps of the attack on the broken wrapper (it fails within the first few)
STEPS = 5_000


def test_the_harness_catches_a_broken_wrapper(tmp_path):
    """A wrapper that lets u out of its limits is caught (the attack can fail)."""
    st = prepare(DESIGNS[0], duration=0.01)
    out = tmp_path / "b"
    art = codegen.emit(st.law, out, prefix=st.cfg["codegen"]["prefix"], target=False)
    ctl = out / "c" / f"{art.prefix}_controller.c"
    text = ctl.read_text()
    # the clip to the upper limit now overshoots it by 2x (a plausible slip in a hand edit)
    broken, n = re.subn(rf"\? ({art.prefix}_u_max\[\d+\]) :", r"? 2.0f * \1 :", text)
    assert n >= 1, "the wrapper's clipping line changed; update this mutation"
    ctl.write_text(broken)
    proc = attack.run(attack.build(out), STEPS, seed=7)
    assert proc.returncode != 0 and "u outside its limits" in proc.stderr
