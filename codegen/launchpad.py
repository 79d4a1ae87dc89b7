"""Where each TM4C1294NCPDT pin comes out on the EK-TM4C1294XL LaunchPad, and the driver carrier's electrical side.

The header positions are transcribed from a public board description of
this LaunchPad: Energia's ``launchpad_129`` variant (the EK-TM4C1294XL),
file ``hardware/lm4f/variants/launchpad_129/pins_energia.h`` (Robert
Wessels, Rei Vilo; LGPL 2.1), as stored in the repository
``arduino/Arduino`` at commit 24f4122d834bb26eff1a6ff9065226f6c08faf5a
(:data:`SOURCE`). That file lists the pins three times: per Energia pin
number with the header position in a comment, per header position
(``#define X9_13 PL_0``), and per analog input (``#define A0 PE_3 /*
X8_12 */``). :data:`HEADER_PINS` is the per-position list (BoosterPack 1 =
X8/X9, BoosterPack 2 = X6/X7, the breakout rows = X11);
:data:`AIN_HEADERS` is the analog list, kept separately so that
``tests/test_wiring.py`` can hold the two listings, the datasheet's AINx
-> pin table (:data:`codegen.board.AIN_PINS`) and the default pin map
against each other.

X6-09 and X6-11 carry PD4/PD5 or PA0/PA1 (UART0) depending on jumpers JP4
and JP5 (the source: "jumper JP4 uart"); PA0/PA1 are reserved for the
debugger's virtual COM port (:data:`codegen.board.RESERVED_PINS`) and
PD4/PD5 are not in the default map, so those two positions are listed for
neither.

The driver side (:data:`CARRIER`) is the VNH5019A-E datasheet (ST, doc
15701) and Pololu's VNH5019 carrier (item 1451) documentation: logic
inputs low below 0.9 V and high above 2.1 V; DIAG/EN an open-drain
input/output that "must be externally pulled high" and disables its half
bridge when pulled low; the carrier powers pull-ups on ENA and ENB from
its VDD pin and pulls PWM low on the board, INA and INB float.
"""

from __future__ import annotations

__all__ = ["SOURCE", "HEADER_PINS", "AIN_HEADERS", "POWER_POSITIONS", "header_of", "boosterpack_position",
           "CARRIER", "enable_pull_down"]

#: the public source of the header positions below (module docstring)
SOURCE = ("Energia's EK-TM4C1294XL variant, hardware/lm4f/variants/launchpad_129/pins_energia.h "
          "(repository arduino/Arduino, commit 24f4122d834bb26eff1a6ff9065226f6c08faf5a)")

#: header position -> pin, as the source's ``#define Xh_nn P?_?`` lines give them (BoosterPack 2: X6, X7;
#: BoosterPack 1: X8, X9; the breakout rows: X11)
_BY_POSITION = {
    # BoosterPack 2, X6 and X7 (X6-09, X6-11: jumpers JP4/JP5, see the module docstring)
    "X6-03": "PD2", "X6-05": "PP0", "X6-06": "PB4", "X6-07": "PP1", "X6-08": "PB5", "X6-10": "PK0",
    "X6-12": "PK1", "X6-13": "PQ0", "X6-14": "PK2", "X6-15": "PP4", "X6-16": "PK3", "X6-17": "PN5",
    "X6-18": "PA4", "X6-19": "PN4", "X6-20": "PA5",
    "X7-01": "PG1", "X7-03": "PK4", "X7-04": "PM7", "X7-05": "PK5", "X7-06": "PP5", "X7-07": "PM0",
    "X7-08": "PA7", "X7-09": "PM1", "X7-11": "PM2", "X7-12": "PQ2", "X7-13": "PH0", "X7-14": "PQ3",
    "X7-15": "PH1", "X7-16": "PP3", "X7-17": "PK6", "X7-18": "PQ1", "X7-19": "PK7", "X7-20": "PM6",
    # BoosterPack 1, X8 and X9
    "X8-03": "PE4", "X8-05": "PC4", "X8-06": "PE0", "X8-07": "PC5", "X8-08": "PE1", "X8-09": "PC6",
    "X8-10": "PE2", "X8-11": "PE5", "X8-12": "PE3", "X8-13": "PD3", "X8-14": "PD7", "X8-15": "PC7",
    "X8-16": "PA6", "X8-17": "PB2", "X8-18": "PM4", "X8-19": "PB3", "X8-20": "PM5",
    "X9-01": "PF1", "X9-03": "PF2", "X9-04": "PM3", "X9-05": "PF3", "X9-06": "PH2", "X9-07": "PG0",
    "X9-08": "PH3", "X9-09": "PL4", "X9-11": "PL5", "X9-12": "PD1", "X9-13": "PL0", "X9-14": "PD0",
    "X9-15": "PL1", "X9-16": "PN2", "X9-17": "PL2", "X9-18": "PN3", "X9-19": "PL3", "X9-20": "PP2",
    # the breakout rows, X11 (every pin that is on a BoosterPack header is here too)
    "X11-05": "PB4", "X11-06": "PA2", "X11-07": "PB5", "X11-08": "PA3", "X11-09": "PH0", "X11-10": "PA4",
    "X11-11": "PH1", "X11-12": "PA5", "X11-13": "PH2", "X11-14": "PE0", "X11-15": "PH3", "X11-16": "PE1",
    "X11-17": "PC7", "X11-18": "PE2", "X11-19": "PC6", "X11-20": "PE3", "X11-21": "PC5", "X11-22": "PE4",
    "X11-23": "PC4", "X11-24": "PE5", "X11-25": "PA6", "X11-26": "PK0", "X11-27": "PA7", "X11-28": "PK1",
    "X11-29": "PG1", "X11-30": "PK2", "X11-31": "PG0", "X11-32": "PK3", "X11-33": "PM3", "X11-37": "PM2",
    "X11-38": "PD5", "X11-39": "PM1", "X11-40": "PD4", "X11-41": "PM0", "X11-42": "PD7", "X11-43": "PL0",
    "X11-44": "PD6", "X11-45": "PL1", "X11-46": "PD3", "X11-47": "PL2", "X11-48": "PD1", "X11-49": "PL3",
    "X11-50": "PD0", "X11-51": "PQ0", "X11-52": "PD2", "X11-53": "PQ1", "X11-54": "PP0", "X11-55": "PQ2",
    "X11-56": "PP1", "X11-57": "PQ3", "X11-58": "PB0", "X11-59": "PK7", "X11-63": "PK6", "X11-64": "PF4",
    "X11-65": "PL4", "X11-66": "PF0", "X11-67": "PB2", "X11-68": "PF1", "X11-69": "PB3", "X11-70": "PF2",
    "X11-71": "PP2", "X11-72": "PF3", "X11-73": "PP3", "X11-74": "PA0", "X11-75": "PK5", "X11-76": "PA1",
    "X11-77": "PK4", "X11-78": "PP4", "X11-79": "PL5", "X11-80": "PP5", "X11-81": "PN4", "X11-82": "PJ0",
    "X11-83": "PN5", "X11-84": "PJ1", "X11-85": "PN0", "X11-86": "PM7", "X11-87": "PN1", "X11-88": "PM6",
    "X11-89": "PN2", "X11-90": "PM5", "X11-91": "PN3", "X11-92": "PM4", "X11-93": "PQ4",
}

#: pin -> its header positions, BoosterPack first (from :data:`_BY_POSITION`)
HEADER_PINS: dict[str, tuple[str, ...]] = {}
for _pos in sorted(_BY_POSITION, key=lambda p: (p.startswith("X11"), p)):
    HEADER_PINS[_BY_POSITION[_pos]] = HEADER_PINS.get(_BY_POSITION[_pos], ()) + (_pos,)
del _pos

#: AINx -> (pin, header position) as the source's ``#define Ax P?_? /* Xh_nn */`` lines give them
#: (AIN5 on PD6 is on no BoosterPack header: the source says "AIN5", the breakout row has it)
AIN_HEADERS = {
    0: ("PE3", "X8-12"), 1: ("PE2", "X8-10"), 2: ("PE1", "X8-08"), 3: ("PE0", "X8-06"), 4: ("PD7", "X8-14"),
    5: ("PD6", None), 6: ("PD5", "X6-11"), 7: ("PD4", "X6-09"), 8: ("PE5", "X8-11"), 9: ("PE4", "X8-03"),
    10: ("PB4", "X6-06"), 11: ("PB5", "X6-08"), 12: ("PD3", "X8-13"), 13: ("PD2", "X6-03"),
    14: ("PD1", "X9-12"), 15: ("PD0", "X9-14"), 16: ("PK0", "X6-10"), 17: ("PK1", "X6-12"),
    18: ("PK2", "X6-14"), 19: ("PK3", "X6-16"),
}

#: BoosterPack positions that carry power, ground or reset, not a port (the source's comments)
POWER_POSITIONS = {"X6-01": "3.3 V", "X6-02": "5 V", "X6-04": "GND", "X7-02": "GND", "X7-10": "RESET",
                   "X8-01": "3.3 V", "X8-02": "5 V", "X8-04": "GND", "X9-02": "GND", "X9-10": "RESET"}


def header_of(pin: str) -> tuple[str, ...]:
    """Every header position of ``pin`` (BoosterPack first, then the breakout row); () when not routed."""
    return HEADER_PINS.get(pin, ())


def boosterpack_position(pin: str) -> str | None:
    """The X6-X9 position of ``pin``, or None when it is only on the breakout rows (or nowhere)."""
    return next((p for p in header_of(pin) if not p.startswith("X11")), None)


#: The driver carrier's electrical side (module docstring); ``en_pullup_ohm`` is the pull-up of each DIAG/EN
#: line in the VNH5019A-E datasheet's application circuit (Fig. 4: 3.3 kOhm to the logic supply), which
#: Pololu's carrier follows ("pull-up and current-limiting resistors" of that circuit): measure your
#: carrier's and the pull-down below follows from it
CARRIER = {
    "vdd_v": 3.3,                # the carrier's VDD from the LaunchPad's 3.3 V: the EN pull-ups' supply
    "v_low_max": 0.9,            # VNH5019 logic input: low below 0.9 V
    "v_high_min": 2.1,           # high above 2.1 V
    "en_pullup_ohm": 3300.0,     # per DIAG/EN line (ENA, ENB), to VDD
    "en_lines_joined": True,     # ENA/DIAGA and ENB/DIAGB wired together: one enable pin per carrier
    "mcu_drive_ma": 8.0,         # the enable pins at 8 mA drive (GPIODR8R, set by the I/O layer)
    "mcu_voh_min_v": 2.4,        # TM4C1294 V_OH at the rated drive current
    "low_margin_v": 0.2,         # the floating EN at least this far below the low threshold (ours)
}

#: E12 resistor values, one decade (ohm)
_E12 = (1.0, 1.2, 1.5, 1.8, 2.2, 2.7, 3.3, 3.9, 4.7, 5.6, 6.8, 8.2)


def enable_pull_down(carrier: dict = CARRIER) -> dict:
    """The pull-down of each carrier's joined EN/DIAG net to GND: its value and why.

    While the TM4C1294 pin is an input (reset, boot, a debugger halt before the
    I/O layer runs, a watchdog reset) nothing drives EN: the carrier's
    pull-ups would enable the half bridges. The pull-down holds the net below
    the low threshold with margin against the pull-ups (ENA and ENB joined:
    in parallel), and is still light enough for the pin to drive the net above
    the high threshold at its drive strength.

    Returns
    -------
    dict
        ``ohm`` (the E12 value chosen: the largest in range), ``max_ohm``,
        ``min_ohm``, ``floating_v`` (EN with the pin an input), ``drive_ma``
        (what the pin sources holding EN at its V_OH), ``pullup_ohm`` (the
        joined pull-ups) and ``why``.

    Raises
    ------
    ValueError
        No E12 value satisfies both bounds (a stiffer pull-up needs a stronger drive).
    """
    c = dict(carrier)
    r_up = c["en_pullup_ohm"] / (2.0 if c["en_lines_joined"] else 1.0)
    v_float = c["v_low_max"] - c["low_margin_v"]
    r_max = r_up * v_float / (c["vdd_v"] - v_float)
    # the pin at V_OH sources V_OH / R minus what the pull-ups supply
    i_max = c["mcu_drive_ma"] * 1e-3
    r_min = c["mcu_voh_min_v"] / (i_max + (c["vdd_v"] - c["mcu_voh_min_v"]) / r_up)
    values = sorted(m * 10 ** d for d in range(1, 6) for m in _E12)
    fit = [round(v, 6) for v in values if r_min <= v <= r_max]
    if not fit:
        raise ValueError(f"no E12 pull-down between {r_min:.0f} and {r_max:.0f} ohm for a {r_up:.0f} ohm pull-up "
                         f"at {c['mcu_drive_ma']:g} mA drive")
    r = fit[-1]
    v_fl = c["vdd_v"] * r / (r + r_up)
    drive = c["mcu_voh_min_v"] / r - (c["vdd_v"] - c["mcu_voh_min_v"]) / r_up
    why = (f"holds EN at {v_fl:.2f} V (below the VNH5019's {c['v_low_max']:g} V low threshold by "
           f"{c['v_low_max'] - v_fl:.2f} V) against the carrier's pull-ups ({c['en_pullup_ohm']:.0f} ohm per "
           f"line, {'ENA and ENB joined: ' if c['en_lines_joined'] else ''}{r_up:.0f} ohm) while the "
           f"TM4C1294 pin is an input (reset, boot, watchdog reset); the pin at its {c['mcu_drive_ma']:g} mA "
           f"drive then sources {1e3 * drive:.1f} mA to hold EN at {c['mcu_voh_min_v']:g} V, above the "
           f"{c['v_high_min']:g} V high threshold; range {r_min:.0f}-{r_max:.0f} ohm, the largest E12 value")
    return {"ohm": r, "max_ohm": r_max, "min_ohm": r_min, "floating_v": v_fl, "drive_ma": 1e3 * drive,
            "pullup_ohm": r_up, "why": why}
