"""docs/OPTIONS.md is what the option schemas say, and every family, kind and experiment has one."""

import importlib
import re

import synth
from synth import references
from verify.driver import options_doc
from verify.scenarios import SCENARIOS


def test_docs_page_is_generated_from_the_schemas():
    assert options_doc.DOC.read_text(encoding="utf-8") == options_doc.render(), \
        "docs/OPTIONS.md is out of date: run `make docs`"


def test_every_family_kind_and_experiment_declares_its_options():
    missing = [n for n in synth.FAMILIES if getattr(synth.family(n), "OPTIONS", None) is None]
    missing += [k for k in references.KINDS if getattr(references.constructor(k), "OPTIONS", None) is None]
    missing += [k for k, m in SCENARIOS.items() if getattr(importlib.import_module(m), "OPTIONS", None) is None]
    assert not missing, f"no OPTIONS schema: {missing}"


def test_cli_page_is_every_commands_own_help():
    assert options_doc.CLI_DOC.read_text(encoding="utf-8") == options_doc.render_cli(), \
        "docs/CLI.md is out of date: run `make docs`"


def test_every_option_a_command_declares_is_on_the_cli_page():
    # independent of the page's rendering: the options as the modules' sources declare them
    page = options_doc.CLI_DOC.read_text(encoding="utf-8")
    root = options_doc.DOCS_DIR.parent
    for typed, module, _ in options_doc.COMMANDS:
        source = (root / (module.replace(".", "/") + ".py")).read_text(encoding="utf-8")
        section = page.split(f"## `{typed}`", 1)[1].split("\n## ", 1)[0]
        declared = re.findall(r"add_argument\(\s*\"(--[\w-]+)\"", source)
        assert declared, f"{module} declares no option: is it still the command's parser?"
        missing = [o for o in declared if o not in section]
        assert not missing, f"docs/CLI.md's {typed} section lacks {missing}: run `make docs`"


def test_wiring_page_is_the_board_layers_pins():
    assert options_doc.WIRING_DOC.read_text(encoding="utf-8") == options_doc.render_wiring(), \
        "docs/WIRING.md is out of date: run `make docs`"
    from codegen import board as cb

    page = options_doc.WIRING_DOC.read_text(encoding="utf-8")
    rows = [r for r in page.splitlines() if re.match(r"\| \d+ \|", r)]
    assert len(rows) == len(cb.DEFAULT_PINS["pwm_pins"])
    for i, row in enumerate(rows):
        for key in ("pwm_pins", "dir_pins", "inb_pins", "enable_pins"):
            assert cb.DEFAULT_PINS[key][i] in row, (key, row)
        assert f"AIN{cb.DEFAULT_PINS['adc_channels'][i]} {cb.AIN_PINS[cb.DEFAULT_PINS['adc_channels'][i]]}" in row
        assert "NOT" not in row and "inverter" not in row  # INB is a pin of its own: no part off the carrier
    for net in ("| 3.3 V |", "| GND |", "| motor supply |"):
        assert net in page


def test_readme_pin_map_is_the_board_layers_defaults():
    from codegen import board as cb

    readme = (options_doc.DOCS_DIR.parent / "README.md").read_text(encoding="utf-8")
    block = readme.split("Default pin map", 1)[1].split("\n\n", 2)[1]
    rows = [[c.strip() for c in r.strip().strip("|").split("|")] for r in block.splitlines()
            if re.match(r"\| \d+ \|", r)]
    want = [[str(i), f"AIN{ch} {cb.AIN_PINS[ch]}", f"M0PWM{cb.M0PWM_PINS[pwm]} {pwm}", d, b, en]
            for i, (ch, pwm, d, b, en) in enumerate(zip(*(cb.DEFAULT_PINS[k] for k in
                                                          ("adc_channels", "pwm_pins", "dir_pins", "inb_pins",
                                                           "enable_pins"))))]
    got = [[r[0], r[1], r[2].split(" (")[0], r[3], r[4], r[5]] for r in rows]
    assert got == want, "README's pin map differs from codegen.board.DEFAULT_PINS"


def test_interfaces_lists_every_law_family():
    text = (options_doc.DOCS_DIR / "INTERFACES.md").read_text(encoding="utf-8")
    row = next(line for line in text.splitlines() if line.startswith("| law families"))
    listed = set(re.findall(r"`(\w+)`", row.split("`synth/laws/`:", 1)[1])) - {"FAMILIES"}
    assert listed == set(synth.FAMILIES), f"docs/INTERFACES.md lists {sorted(listed)}, synth.FAMILIES has " \
                                          f"{sorted(synth.FAMILIES)}"
