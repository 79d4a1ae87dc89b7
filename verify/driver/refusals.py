"""Every bad input the tools refuse, and the error it gets: the catalogue behind docs/REFUSED_INPUTS.md.

Each row edits a shipped design file (or its robot's URDF) the way a user
might get it wrong and states what the refusal must say. The rows run
through :func:`verify.driver.pipeline.prepare`, i.e. before any code is
generated or any closed loop is run: bad input is refused before the
expensive work. A row about the machine instead of the input (``machine``:
a cross compiler without its C library) runs the design through
:func:`codegen.emit` on that machine, played by a compiler wrapper: the
target is skipped with a warning naming the package, before anything is
compiled. ``tests/test_refusals.py`` runs every row;
``python -m verify.driver.refusals`` (``make docs``) writes the docs table with
the message each row really gets.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "REFUSED_INPUTS.md"


@dataclass(frozen=True)
class Row:
    """One refused input.

    Attributes
    ----------
    what : str
        The input in words.
    design : str
        The shipped design file it edits (stem).
    old, new : str
        The edit of the design file's text (``old`` must occur in it).
    error : str
        Name of the exception class raised.
    says : str
        A fragment the message must contain (names the key/link/problem).
    urdf_old, urdf_new : str
        An edit of the design's robot URDF instead (the design then points at the edited copy).
    family_old, family_new : str
        An edit of the outside law family beside the design (``design`` is then a path from the
        repository's root, e.g. ``examples/slotine_li/arm2_slotine_li``; its folder's ``*.py`` files
        are copied next to the edited design, the family file edited).
    machine : str
        A machine the design is built on instead of an edit (a key of :data:`MACHINES`).
    """

    what: str
    design: str
    old: str
    new: str
    error: str
    says: str
    urdf_old: str = ""
    urdf_new: str = ""
    family_old: str = ""
    family_new: str = ""
    machine: str = ""


ARM2_INERTIA = '<inertia ixx="0.0116" ixy="0" ixz="0" iyy="0.0116" iyz="0" izz="0.0116"/>'
ARM2_MASS = '<mass value="2.0458"/>'
ARM2_ELBOW = '<joint name="elbow" type="revolute">'
ARM2_ELBOW_BLOCK = (ARM2_ELBOW + '\n    <parent link="link1"/>\n    <child link="link2"/>\n    <origin xyz="0.26 0 0" '
                    'rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>\n    <limit lower="-2.8" upper="2.8" effort="15" velocity="10"/>')

#: the example of an outside law family (docs/WRITING_A_LAW.md) and the file its design names
SL = "examples/slotine_li/arm2_slotine_li"
SL_FILE = "slotine_li.py"
SL_LAM = '''Option("lam", 10.0, "1/s", "Lambda = lam I of the sliding variable s = dq~ + Lambda q~ (S1)",
           low=0.0, low_open=True)'''
SL_X = 'x, r, z = ca.SX.sym("x", 2 * n), ca.SX.sym("r", 3 * n), ca.SX.sym("z", n)\n    q, v = x[:n], x[n:]'
SL_U = "u = ca.mtimes(Y, z) - ca.DM(kd) * s "
SL_U_NP = "return Yv @ zv - kd * sv,"

ROWS = (
    # the design file's structure
    Row("malformed TOML", "arm2_pdff", "[law]", "[law", "DesignFileError", "malformed TOML"),
    Row("unknown top-level table", "arm2_pdff", "[law]", "[plotting]\ndpi = 3\n[law]", "DesignFileError",
        "unknown key(s) ['plotting'] in the top level"),
    Row("unknown law family", "arm2_pdff", 'family = "pd_feedforward"', 'family = "pd_feed_forward"',
        "DesignFileError", "unknown law family 'pd_feed_forward'"),
    Row("unknown experiment", "arm2_pdff", 'kind = "circle"            #', 'kind = "circel"            #',
        "DesignFileError", "unknown scenario kind 'circel'"),
    Row("unknown reference kind", "arm2_pdff", 'kind = "circle"\ncenter', 'kind = "spiral"\ncenter',
        "DesignFileError", "unknown reference kind 'spiral'"),
    Row("both robot and urdf", "arm2_pdff", 'robot = "arm2"', 'robot = "arm2"\nurdf = "x.urdf"',
        "DesignFileError", "exactly one of robot"),
    Row("unknown robot", "arm2_pdff", 'robot = "arm2"', 'robot = "arm9"', "DesignFileError", "arm9"),
    Row("bad C prefix", "arm2_pdff", 'prefix = "arm2pd"', 'prefix = "2bad prefix"', "DesignFileError",
        "must be a C identifier"),
    Row("target as a string", "arm2_pdff", 'prefix = "arm2pd"', 'prefix = "arm2pd"\ntarget = "false"',
        "DesignFileError", "must be true or false (not a string)"),
    # the loop rate
    Row("rate_hz = 1e9", "arm2_pdff", "rate_hz = 1000.0", "rate_hz = 1e9", "DesignFileError",
        "option 'rate_hz' = 1000000000.0: above the range"),
    Row('rate_hz = "abc"', "arm2_pdff", "rate_hz = 1000.0", 'rate_hz = "abc"', "DesignFileError",
        "option 'rate_hz' = 'abc': 'abc' is not a number"),
    Row("rate_hz = inf", "arm2_pdff", "rate_hz = 1000.0", "rate_hz = inf", "DesignFileError",
        "option 'rate_hz' = inf: not finite"),
    Row("rate_hz = true", "arm2_pdff", "rate_hz = 1000.0", "rate_hz = true", "DesignFileError",
        "option 'rate_hz' = True: True is not a number"),
    # option values, checked by the schema of the family, reference kind or experiment
    Row("unknown law option", "arm2_pdff", "bandwidth = 30.0", "bandwith = 30.0", "OptionError",
        "[law.options] law family 'pd_feedforward': unknown option(s) ['bandwith']"),
    Row("bandwidth = -30", "arm2_pdff", "bandwidth = 30.0", "bandwidth = -30.0", "OptionError",
        "option 'bandwidth' = -30.0: below the range"),
    Row("bandwidth = nan", "arm2_pdff", "bandwidth = 30.0", "bandwidth = nan", "OptionError",
        "option 'bandwidth' = nan: not finite"),
    Row("Q = nan (preview)", "cart_table_preview", "Q = 0.01       #", "Q = nan       #", "OptionError",
        "option 'Q' = nan: not finite"),
    Row("Q = nan (LMI)", "cart_table_lmi", "Q = 0.01", "Q = nan", "OptionError", "option 'Q' = nan: not finite"),
    Row("a bool given as a string", "biped6_pid", "anti_windup = true", 'anti_windup = "false"', "OptionError",
        "option 'anti_windup' = 'false': not true or false"),
    Row("scenario duration = 0", "arm2_pdff", "substeps = 10 ", "substeps = 10\nduration = 0.0 ", "OptionError",
        "[scenario] option 'duration' = 0.0: below the range"),
    Row("scenario duration = -1", "arm2_pdff", "substeps = 10 ", "substeps = 10\nduration = -1.0 ", "OptionError",
        "[scenario] option 'duration' = -1.0: below the range"),
    Row("reference duration = -2", "arm2_pdff", "duration = 2.0 ", "duration = -2.0 ", "OptionError",
        "[reference] option 'duration' = -2.0: below the range"),
    Row("a reference of 1e8 s", "biped6_blf", "duration = 50.0", "duration = 1e8", "DesignFileError",
        "samples, more than 1e+07"),
    Row("positive poles (BLF)", "biped6_blf", "poles = [-40.0, -60.0]", "poles = [40.0, -60.0]", "OptionError",
        "option 'poles'"),
    Row("a plant option of the wrong type", "cart_table_lmi", "dt = 0.2 ", 'dt = "abc" ', "DesignFileError",
        "dt must be a positive number"),
    # the robustness campaign
    Row("a misspelt campaign key", "arm2_pdff", "stable_error = 0.05 ", "stable_err = 0.05 ",
        "OptionError", "[campaign]: unknown option(s) ['stable_err']"),
    Row("campaign spread of 150 %", "arm2_pdff", "mass = 0.2 ", "mass = 1.5 ", "OptionError",
        "option 'mass' = 1.5: above the range"),
    Row("ADC noise on a design without a board", "cart_table_lmi", "output_noise = 0.001", "adc_noise = 0.5",
        "OptionError", "adc_noise applies to designs with a board"),
    Row("a link mass spread on the cart-table", "cart_table_lmi", "com = 0.2 ", "com = 0.2\nmass = 0.2 ",
        "OptionError", "give com only"),
    Row("campaign scheduler not an address", "arm2_pdff", "mass = 0.2 ", 'mass = 0.2\nscheduler = "localhost" ',
        "OptionError", "must be a Dask scheduler address"),
    # the design problem itself
    Row("gains below the Kelly bound", "arm2_pdff", "kv = [21.7, 4.0]", "kp = 10.0\nkv = 5.0", "DesignError",
        "uniqueness bound"),
    Row("gamma below gamma*", "arm3_hinf_block", "gamma = 3.2 ", "gamma = 0.5 ", "DesignError", "gamma"),
    Row("infeasible LMI (p_max too small)", "cart_table_lmi", "p_max = 0.1 ", "p_max = 0.001 ", "DesignError",
        "has no solution"),
    Row("a loop rate the plant was not sampled at", "cart_table_preview", "rate_hz = 5.0", "rate_hz = 10.0",
        "ValueError", "rate_hz = 10 but the plant was discretized at dt = 0.2 s"),
    Row("compared design missing", "arm2_pdff", "[plant]", 'compare_with = "nope"\n[plant]', "DesignFileError",
        "compare_with = 'nope'"),
    # the robot description
    Row("URDF: malformed XML", "arm2_pdff", "", "", "ValueError", "is not well-formed XML",
        urdf_old="</robot>", urdf_new="</robt>"),
    Row("URDF: a continuous joint without effort and velocity limits", "arm2_pdff", "", "", "ValueError",
        "joint 'elbow' needs a positive velocity limit", urdf_old=ARM2_ELBOW_BLOCK,
        urdf_new=ARM2_ELBOW_BLOCK.replace('type="revolute"', 'type="continuous"').replace(
            '\n    <limit lower="-2.8" upper="2.8" effort="15" velocity="10"/>', "")),
    Row("URDF: a floating base", "arm2_pdff", "", "", "ValueError", "use a fixed base",
        urdf_old='<joint name="shoulder" type="revolute">', urdf_new='<joint name="shoulder" type="floating">'),
    Row("URDF: a joint without limits", "arm2_pdff", "", "", "ValueError", "has no <limit>",
        urdf_old='<limit lower', urdf_new='<limitx lower'),
    Row("URDF: a link with zero mass and inertia", "arm2_pdff", "", "", "ValueError",
        "joint 'elbow' moves (almost) no mass", urdf_old=ARM2_MASS + "\n      " + ARM2_INERTIA,
        urdf_new='<mass value="0"/>\n      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'),
    Row("URDF: an inertia breaking the triangle inequality", "arm2_pdff", "", "", "ValueError",
        "breaks the triangle inequality", urdf_old=ARM2_INERTIA,
        urdf_new='<inertia ixx="0.0116" ixy="0" ixz="0" iyy="0.0116" iyz="0" izz="0.05"/>'),
    Row("URDF: a negative mass", "arm2_pdff", "", "", "ValueError", "< 0; a mass is >= 0",
        urdf_old=ARM2_MASS, urdf_new='<mass value="-2.0"/>'),
    # a law family from outside the package, held to the family contract (synth.contract)
    Row("outside family: no such file", SL, 'family = "slotine_li.py"', 'family = "slotin_li.py"',
        "DesignFileError", "no Python file"),
    Row("outside family: no such module", SL, 'family = "slotine_li.py"', 'family = "no_such_pkg.slotine_li"',
        "DesignFileError", "no module 'no_such_pkg'"),
    Row("outside family: fails to import", SL, "", "", "ContractError", "could not be imported: ImportError",
        family_old="from synth.law import Law,", family_new="from synth.laws import Law,"),
    Row("outside family: no OPTIONS", SL, "", "", "ContractError", "no OPTIONS", family_old="OPTIONS = Schema(",
        family_new="OPTS = Schema("),
    Row("outside family: no law()", SL, "", "", "ContractError", "no law() function", family_old="def law(design",
        family_new="def make_law(design"),
    Row("outside family: an option without a unit", SL, "", "", "ContractError", "option 'lam' has no unit",
        family_old='Option("lam", 10.0, "1/s",', family_new='Option("lam", 10.0, "",'),
    Row("outside family: an option without bounds", SL, "", "", "ContractError",
        "option 'lam' (float, 1/s) has no bounds", family_old=SL_LAM,
        family_new=SL_LAM.replace(",\n           low=0.0, low_open=True", "")),
    Row("outside family: no numpy twin", SL, "", "", "ContractError", "no numpy twin",
        family_old="numpy_step=numpy_step", family_new="numpy_step=None"),
    Row("outside family: a Law built without its numpy twin", SL, "", "", "ContractError",
        "section \"The two implementations, and why they must be independent\"): no numpy twin: law() builds its "
        "synth.law.Law at line ", family_old="numpy_step=numpy_step, ",
        family_new=""),
    Row("outside family: a step whose u has the wrong length", SL, "", "", "ContractError",
        "the step returns u of 1 entry; a robot law on arm2 (2 joints) returns u = tau of 2, one per joint, as u_min "
        "and u_max have (2 and 2 entries): the step's u is what is wrong", family_old=SL_U,
        family_new="u = (ca.mtimes(Y, z) - ca.DM(kd) * s)[:1] "),
    Row("outside family: the step's signals of the wrong shapes", SL, "", "", "ContractError",
        "wrong shapes: the step has x, r, u of 5, 6, 2 entries", family_old=SL_X,
        family_new=SL_X.replace('"x", 2 * n)', '"x", 2 * n + 1)').replace("x[n:]", "x[n:2 * n]")),
    Row("outside family: the numpy twin's u of the wrong shape", SL, "", "", "ContractError",
        "wrong shapes: the numpy twin's u has shape (1,)", family_old=SL_U_NP,
        family_new="return (Yv @ zv - kd * sv)[:1],"),
    Row("outside family: a numpy twin that is not finite", SL, "", "", "ContractError",
        "the numpy twin's u is not finite at the probe point", family_old=SL_U_NP,
        family_new="return (Yv @ zv - kd * sv) * np.nan,"),
    Row("outside family: z0 not finite", SL, "", "", "ContractError", "must be finite and inside [z_min, z_max]",
        family_old="z0=d.theta0,", family_new="z0=np.full(n, np.nan),"),
    Row("outside family: z0 outside the stated z range", SL, "", "", "ContractError",
        "z0 = [10.7 10.7] must be finite and inside", family_old="z0=d.theta0,", family_new="z0=d.theta0 + 10.0,"),
    Row("outside family: a certificate without its twin", SL, "", "", "ContractError",
        "certificate and numpy_certificate go together", family_old="source=SOURCE)",
        family_new='source=SOURCE, certificate=ca.Function("c", [x, r, z], [-ca.sumsqr(s)]),\n'
                   '               certificate_what="the sliding variable")'),
    Row("outside family: an operation the float32 printer cannot print", SL, "", "", "ContractError",
        "SX operation 'erfinv'", family_old=SL_U,
        family_new="u = ca.mtimes(Y, z) - ca.DM(kd) * ca.erfinv(0.5 * ca.tanh(s)) "),
    # the machine
    Row("a cross compiler without its C library (newlib)", "arm2_pdff", "", "", "RuntimeWarning",
        "has no C library for the target (math.h, string.h, nano.specs not found); install newlib with apt-get install "
        "libnewlib-arm-none-eabi", machine="no newlib"),
)

#: a gcc-arm-none-eabi without libnewlib-arm-none-eabi, played by a wrapper of the real one: gcc's own headers
#: only (stddef.h, stdint.h), no newlib headers (math.h, string.h), and no nano.specs (-print-file-name= echoes
#: a name it does not find, as gcc does)
NO_NEWLIB = """#!/bin/sh
for a in "$@"; do case "$a" in -print-file-name=*) echo "${a#-print-file-name=}"; exit 0;; esac; done
exec arm-none-eabi-gcc -nostdinc -isystem "$(arm-none-eabi-gcc -print-file-name=include)" "$@"
"""
MACHINES = {"no newlib": NO_NEWLIB}


def machine_compiler(row: Row, folder: Path) -> Path:
    """The compiler wrapper that plays the row's machine, written into ``folder``."""
    cc = folder / "arm-none-eabi-gcc"
    cc.write_text(MACHINES[row.machine], encoding="utf-8")
    cc.chmod(0o755)
    return cc


def _on_machine(row: Row, folder: Path, st):
    """Emit the prepared design on the row's machine: the warning it gets (None: built without one)."""
    import shutil
    import warnings

    import codegen
    from codegen import build

    if shutil.which(build.TARGET_CC) is None:  # this machine has no cross compiler to play another with
        return RuntimeWarning(build.TARGET_MISSING)
    old = build.TARGET_CC
    build.TARGET_CC = str(machine_compiler(row, folder))
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            codegen.emit(st.law, folder / "build", prefix=st.cfg["codegen"]["prefix"])
    finally:
        build.TARGET_CC = old
    return next((w.message for w in seen if issubclass(w.category, RuntimeWarning)), None)


def apply(row: Row, folder: Path) -> Path:
    """Write the edited design file (and URDF, or outside family) into ``folder``; returns the design file's path."""
    source = ROOT / (f"{row.design}.toml" if "/" in row.design else f"designs/{row.design}.toml")
    text = source.read_text(encoding="utf-8")
    for py in sorted(source.parent.glob("*.py")) if "/" in row.design else ():
        code = py.read_text(encoding="utf-8")
        if row.family_old and py.name == SL_FILE:
            if row.family_old not in code:
                raise AssertionError(f"row {row.what!r}: {row.family_old!r} not in {py}")
            code = code.replace(row.family_old, row.family_new, 1)
        (folder / py.name).write_text(code, encoding="utf-8")
    if row.urdf_old:
        import plants

        m = re.search(r'robot = "(\w+)"', text)
        urdf = (plants.ROBOTS_DIR / f"{m.group(1)}.urdf").read_text(encoding="utf-8")
        if row.urdf_old not in urdf:
            raise AssertionError(f"row {row.what!r}: {row.urdf_old!r} not in the URDF")
        (folder / "robot.urdf").write_text(urdf.replace(row.urdf_old, row.urdf_new, 1), encoding="utf-8")
        text = text.replace(m.group(0), 'urdf = "robot.urdf"', 1)
    elif row.old not in text and not row.family_old and not row.machine:
        raise AssertionError(f"row {row.what!r}: {row.old!r} not in {source}")
    elif row.old:
        text = text.replace(row.old, row.new, 1)
    path = folder / f"{Path(row.design).name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def refusal(row: Row) -> BaseException | None:
    """Run the row up to the design's scenario (no code generated); the exception, or None if accepted."""
    from .pipeline import compared_run, prepare

    with tempfile.TemporaryDirectory() as tmp:
        try:
            st = prepare(apply(row, Path(tmp)))
            if st.cfg.get("compare_with"):
                compared_run(st)
            if row.machine:
                return _on_machine(row, Path(tmp), st)
        except Exception as exc:  # every refusal is an exception; which one is part of the row
            return exc
    return None


def render() -> str:
    """The docs table, from running every row."""
    lines = ["# Inputs the toolchain refuses", "",
             "Generated by `make docs` (`python -m verify.driver.refusals`) from the catalogue in `verify/driver/refusals.py`, "
             "each row run through `verify.driver.pipeline.prepare` (before any code is generated); "
             "`tests/test_refusals.py` runs every row. Messages are shortened here to their first 300 characters; "
             "the folder of the edited file is shown as `<dir>`, the repository as `<repo>`.", "",
             "| input | edit | error | message |", "|---|---|---|---|"]
    for row in ROWS:
        exc = refusal(row)
        msg = "ACCEPTED (a defect)" if exc is None else re.sub(r"/tmp/[\w/.-]+?/(?=[\w.-]+\.(toml|urdf|py)|arm-none-eabi-gcc)", "<dir>/",
                                                               str(exc)).replace(str(ROOT), "<repo>")
        edit = (f"`{row.urdf_old}` → `{row.urdf_new}` in the URDF" if row.urdf_old else
                f"`{row.family_old}` → `{row.family_new}` in {SL_FILE}" if row.family_old else
                f"built on a machine: {row.machine}" if row.machine else
                f"`{row.old}` → `{row.new}`")
        cells = [row.what, f"{row.design}: {edit}", type(exc).__name__ if exc else "-", msg[:300]]
        lines.append("| " + " | ".join(c.replace("|", "\\|").replace("\n", "\\n") for c in cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argparse.ArgumentParser(prog="python -m verify.driver.refusals", description=__doc__.splitlines()[0]).parse_args(argv)
    DOC.write_text(render(), encoding="utf-8")
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
