"""docs/WIRING.md's header positions against the cited board description and the port names the code uses.

Three listings are held against each other: the LaunchPad header map
(``codegen.launchpad.HEADER_PINS``, the source's per-position defines), the
source's analog-input list (``AIN_HEADERS``, a separate listing in the same
file) and the TM4C1294NCPDT datasheet's AINx -> pin table the code uses
(``codegen.board.AIN_PINS``); then the generated page's table against the
default pin map (``codegen.board.DEFAULT_PINS``) and the header map. Each
check is a function that returns its mismatches, and each is made to fail
on a deliberately wrong table.
"""

import re

import pytest

from codegen import board as cb
from codegen import launchpad
from verify.driver import options_doc

#: X6-09 and X6-11 are switched between PD4/PD5 and PA0/PA1 by jumpers JP4/JP5 (the source's "jumper JP4 uart")
JUMPERED = {"X6-09", "X6-11"}


def analog_mismatches(ain_pins, ain_headers, header_pins) -> list[str]:
    """AINx -> pin of the code against the source's analog list, and its position against the header map."""
    out = []
    for ch, pin in sorted(ain_pins.items()):
        src_pin, where = ain_headers[ch]
        if src_pin != pin:
            out.append(f"AIN{ch}: the code says {pin}, the source's analog list {src_pin}")
        if where is not None and where not in JUMPERED and where not in header_pins.get(pin, ()):
            out.append(f"AIN{ch} ({pin}): the analog list puts it at {where}, the header map at "
                       f"{header_pins.get(pin, ())}")
    return out


def header_map_problems(header_pins) -> list[str]:
    """Every position is well formed and holds one pin; no power or reset position holds a pin."""
    out, seen = [], {}
    for pin, positions in header_pins.items():
        try:
            cb.parse_pin(pin)
        except ValueError as exc:
            out.append(str(exc))
        for pos in positions:
            m = re.fullmatch(r"X(6|7|8|9)-(\d\d)|X11-(\d\d)", pos)
            if not m or (m.group(2) and not 1 <= int(m.group(2)) <= 20):
                out.append(f"{pin}: {pos} is not a position of X6-X9 (1-20) or X11")
            if pos in seen:
                out.append(f"{pos} holds both {seen[pos]} and {pin}")
            seen[pos] = pin
            if pos in launchpad.POWER_POSITIONS:
                out.append(f"{pos} is {launchpad.POWER_POSITIONS[pos]}, not {pin}")
    return out


def _default_signals(pins=None):
    """(joint, signal, pin) of the default map, the ADC through the datasheet's AIN table."""
    pins = cb.DEFAULT_PINS if pins is None else pins
    for i in range(len(pins["pwm_pins"])):
        yield i, "ADC", cb.AIN_PINS[pins["adc_channels"][i]]
        for key, name in (("pwm_pins", "PWM"), ("dir_pins", "INA"), ("inb_pins", "INB"),
                          ("enable_pins", "EN")):
            yield i, name, pins[key][i]


def page_mismatches(page: str, pins=None, header_pins=None) -> list[str]:
    """The page's per-joint table against the default map (ports) and the header map (positions)."""
    header_pins = launchpad.HEADER_PINS if header_pins is None else header_pins
    rows = [[c.strip() for c in r.strip().strip("|").split("|")] for r in page.splitlines()
            if re.match(r"\| \d+ \|", r)]
    by_joint = {int(r[0]): r[1:] for r in rows}
    columns = {"ADC": 0, "PWM": 1, "INA": 2, "INB": 3, "EN": 4}
    out = []
    for i, sig, pin in _default_signals(pins):
        if i not in by_joint:
            out.append(f"joint {i}: no row on the page")
            continue
        cell = by_joint[i][columns[sig]]
        m = re.search(r"\b(P[A-Q]\d) \((X\d+-\d\d)\)", cell)
        if not m:
            out.append(f"joint {i} {sig}: no 'pin (header position)' in {cell!r}")
            continue
        if m.group(1) != pin:
            out.append(f"joint {i} {sig}: the page says {m.group(1)}, the code uses {pin}")
        if m.group(2) != (header_pins.get(pin) or ("?",))[0]:
            out.append(f"joint {i} {sig} {pin}: the page says {m.group(2)}, the header map "
                       f"{header_pins.get(pin)}")
    return out


def test_the_code_and_the_sources_two_listings_agree():
    assert analog_mismatches(cb.AIN_PINS, launchpad.AIN_HEADERS, launchpad.HEADER_PINS) == []
    assert header_map_problems(launchpad.HEADER_PINS) == []
    # made to fail: a datasheet table one channel off, a header map with a pin moved onto another's position
    wrong = {**cb.AIN_PINS, 0: "PE2"}
    assert any("AIN0" in m for m in analog_mismatches(wrong, launchpad.AIN_HEADERS, launchpad.HEADER_PINS))
    moved = dict(launchpad.HEADER_PINS, PL0=("X9-15",))
    assert any("X9-15 holds both" in m for m in header_map_problems(moved))
    assert any("3.3 V" in m for m in header_map_problems(dict(launchpad.HEADER_PINS, PL0=("X8-01",))))


def test_every_default_signal_is_on_a_header_of_its_own():
    where = {}
    for i, sig, pin in _default_signals():
        positions = launchpad.header_of(pin)
        assert positions, f"joint {i} {sig}: {pin} is on no header"
        assert pin not in cb.RESERVED_PINS, (i, sig, pin)
        assert positions[0] not in where, f"{positions[0]}: joint {i} {sig} and {where[positions[0]]}"
        where[positions[0]] = f"joint {i} {sig}"
    # every default pin but PF0 (joint 7's PWM, the LED D4 pin: on the breakout row only) is on a BoosterPack
    off = [pin for _, _, pin in _default_signals() if launchpad.boosterpack_position(pin) is None]
    assert off == ["PF0"]


def test_the_wiring_page_matches_the_code_and_the_header_map():
    page = options_doc.WIRING_DOC.read_text(encoding="utf-8")
    assert page_mismatches(page) == []
    assert launchpad.SOURCE in page  # the source is cited on the page
    # made to fail: the code moving INB of joint 2, and a header map that disagrees with the page
    moved = {k: list(v) for k, v in cb.DEFAULT_PINS.items()}
    moved["inb_pins"][2] = "PQ0"
    assert any("joint 2 INB" in m for m in page_mismatches(page, pins=moved))
    shifted = dict(launchpad.HEADER_PINS, PL0=("X9-14",))
    assert any("joint 0 INA PL0" in m for m in page_mismatches(page, header_pins=shifted))


def test_the_pull_down_holds_en_low_and_lets_the_pin_drive_it_high():
    pull = launchpad.enable_pull_down()
    c = launchpad.CARRIER
    r_up = c["en_pullup_ohm"] / 2  # ENA and ENB joined
    # the divider and the pin's load in closed form, from the chosen value
    assert c["vdd_v"] * pull["ohm"] / (pull["ohm"] + r_up) < c["v_low_max"] - c["low_margin_v"]
    load = c["mcu_voh_min_v"] / pull["ohm"] - (c["vdd_v"] - c["mcu_voh_min_v"]) / r_up
    assert 0 < load <= c["mcu_drive_ma"] * 1e-3 and c["mcu_voh_min_v"] > c["v_high_min"]
    with pytest.raises(ValueError, match="no E12 pull-down"):  # a pull-up too stiff for the drive
        launchpad.enable_pull_down(dict(c, en_pullup_ohm=300.0))
