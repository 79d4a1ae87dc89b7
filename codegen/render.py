"""Stage 2: render the wrapper and target sources from Jinja2 templates.

The environment uses ``StrictUndefined``: a template that names a value
the context does not have fails the build instead of printing nothing.
"""

import hashlib
import os

import jinja2

from .cfloat import c_float
from .spec import wrapper_context

__all__ = ["TEMPLATE_DIR", "MATH_FUNCTIONS", "CPU_HZ", "XTAL_HZ", "STACK_BYTES",
           "BOARD_ATTRIBUTES", "template_digest_parts", "systick_schedule",
           "clock_plan", "io_context", "context", "firmware_sources", "render"]

TEMPLATE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "templates")

#: Double libm functions mapped to their float twins by <prefix>_f32.h,
#: (name, arity). Covers every function CasADi's C printer can emit plus the
#: other C99 <math.h> functions of one or two double arguments.
MATH_FUNCTIONS = (
    ("sin", 1), ("cos", 1), ("tan", 1), ("asin", 1), ("acos", 1),
    ("atan", 1), ("atan2", 2), ("sinh", 1), ("cosh", 1), ("tanh", 1),
    ("asinh", 1), ("acosh", 1), ("atanh", 1), ("exp", 1), ("exp2", 1),
    ("expm1", 1), ("log", 1), ("log2", 1), ("log10", 1), ("log1p", 1),
    ("pow", 2), ("sqrt", 1), ("cbrt", 1), ("hypot", 2), ("fabs", 1),
    ("fmin", 2), ("fmax", 2), ("fmod", 2), ("remainder", 2), ("floor", 1),
    ("ceil", 1), ("round", 1), ("trunc", 1), ("copysign", 2), ("erf", 1),
    ("erfc", 1), ("lgamma", 1), ("tgamma", 1), ("fdim", 2),
)

#: TM4C1294 core clock (Hz): the one place the frequency is set. The PLL
#: settings, the flash/EEPROM timing, the SysTick reload, the PWM period and
#: the watchdog timeout are all derived from it (clock_plan, systick_schedule,
#: io_context). 120 MHz is the device maximum (the MEMTIM0 table of the
#: TM4C1294NCPDT datasheet ends at 120 MHz).
CPU_HZ = 120_000_000
#: Main oscillator: the 25 MHz crystal of the EK-TM4C1294XL (board user's
#: guide SPMU365, "Clocking").
XTAL_HZ = 25_000_000
#: Number of peripheral interrupt vectors (TM4C1294NCPDT, IRQ 0..113).
N_IRQ = 114
#: Stack reserved by the linker script (bytes); our choice, see the script.
STACK_BYTES = 8192

_ENV = jinja2.Environment(
    loader=jinja2.FileSystemLoader(TEMPLATE_DIR),
    undefined=jinja2.StrictUndefined,
    keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True,
    autoescape=False)


def template_digest_parts():
    """Yield the bytes of every template, sorted by name (for the digest)."""
    for name in sorted(os.listdir(TEMPLATE_DIR)):
        if name.endswith(".j2"):
            with open(os.path.join(TEMPLATE_DIR, name), "rb") as fh:
                yield name.encode() + b"\0" + fh.read()


def _comment(text):
    """Make ``text`` safe inside a C block comment, ASCII only."""
    text = str(text).encode("ascii", "backslashreplace").decode("ascii")
    return text.replace("*/", "* /").replace("/*", "/ *")


def systick_schedule(period, cpu_hz=CPU_HZ):
    """SysTick reload value and ticks per step for a loop period.

    Parameters
    ----------
    period : float
        Loop period, s.
    cpu_hz : int
        Core clock, Hz.

    Returns
    -------
    dict
        ``cycles`` (per step, rounded), ``reload`` (24-bit register value,
        cycles per tick - 1), ``ticks_per_step``, ``actual_period`` (s) and
        ``period_error`` (relative).

    Raises
    ------
    ValueError
        If the period is below 1 us.
    """
    cycles = int(round(period * cpu_hz))
    if cycles < cpu_hz // 1_000_000:
        raise ValueError(f"period {period!r} s is below 1 us at {cpu_hz} Hz")
    # Fewest SysTick interrupts per step that keep the reload in 24 bits;
    # when the cycles do not split evenly the period is rounded (recorded).
    ticks = -(-cycles // (1 << 24))
    per_tick = int(round(cycles / ticks))
    actual = per_tick * ticks / cpu_hz
    return dict(cycles=per_tick * ticks, reload=per_tick - 1, ticks_per_step=ticks,
                actual_period=actual, period_error=abs(actual - period) / period)


# --------------------------------------------------------------- clock

#: PLLFREQ0/PLLFREQ1 settings for the nominal 480 MHz VCO, per crystal:
#: crystal Hz -> (MINT, MFRAC, N divisor). TivaWare 2.1.4.178 driverlib
#: sysctl.c, g_pppui32XTALtoVCO "VCO 480 MHz" rows (repository
#: CFXS/TM4C-driverlib, driverlib/sysctl.c); only the rows with MFRAC = 0
#: are kept (an exact 120 MHz).
_PLL_480 = {
    5_000_000: (96, 0, 1), 6_000_000: (80, 0, 1), 8_000_000: (60, 0, 1),
    10_000_000: (48, 0, 1), 12_000_000: (40, 0, 1), 16_000_000: (30, 0, 1),
    18_000_000: (80, 0, 3), 20_000_000: (24, 0, 1), 24_000_000: (20, 0, 1),
    25_000_000: (96, 0, 5),
}
_VCO_HZ = 480_000_000
#: Flash and EEPROM timing versus system clock: TM4C1294NCPDT datasheet,
#: System Control chapter, table "MEMTIM0 Register Configuration versus
#: Frequency" (the same table is Table 4-22 of the MSP432E4 technical
#: reference manual SLAU723A, the same silicon; the same rows are TivaWare
#: 2.1.4's g_sXTALtoMEMTIM): (f_max Hz, BCHT, BCE, WS), one value each for
#: flash (FBCHT, FBCE, FWS) and EEPROM (EBCHT, EBCE, EWS), which "must be
#: programmed to the same values" (SLAU723A, MEMTIM0 register).
_MEMTIM0_ROWS = (
    (16_000_000, 0x0, 1, 0), (40_000_000, 0x2, 0, 1), (60_000_000, 0x3, 0, 2),
    (80_000_000, 0x4, 0, 3), (100_000_000, 0x5, 0, 4), (120_000_000, 0x6, 0, 5),
)
#: MEMTIM0 bits 4 and 20 are reserved and must be written as one (they
#: read as one after reset, 0x0030.0030; TivaWare SYSCTL_MEMTIM0_MB1).
_MEMTIM0_MB1 = (1 << 4) | (1 << 20)
#: Crystals from 10 MHz up need the high-range drive (MOSCCTL.OSCRNG = 1;
#: TivaWare SysCtlClockFreqSet: "Increase the drive strength for MOSC of
#: 10 MHz and above").
_OSCRNG_MIN_HZ = 10_000_000
#: Poll bounds for the oscillator power-up and the PLL lock, as in TivaWare
#: 2.1.4 SysCtlClockFreqSet (524288 and 32768 iterations); a timeout keeps
#: the device on its 16 MHz PIOSC and the loop does not start.
MOSC_POLLS = 524_288
PLL_POLLS = 32_768


def _memtim0(hz):
    for f_max, bcht, bce, ws in _MEMTIM0_ROWS:
        if hz <= f_max:
            half = (bcht << 6) | (bce << 5) | ws
            return (half << 16) | half | _MEMTIM0_MB1, ws, bcht
    raise ValueError(f"{hz} Hz is above the TM4C1294's 120 MHz (datasheet MEMTIM0 table)")


def clock_plan(cpu_hz=CPU_HZ, xtal_hz=XTAL_HZ):
    """Register values that take a TM4C1294 from reset to ``cpu_hz``.

    The device resets onto its 16 MHz PIOSC with the flash timing for
    16 MHz. The plan powers the main oscillator (crystal ``xtal_hz``), runs
    the PLL from it at the nominal 480 MHz VCO setting, writes the flash /
    EEPROM timing for the target frequency into MEMTIM0 *before* the
    switch, waits for PLLSTAT.LOCK and then switches with USEPLL and MEMTIMU
    in one RSCLKCFG write (TM4C1294NCPDT datasheet, System Control chapter,
    "Initialization and Configuration": the PLL steps; register layouts in
    its "Register Descriptions"; MEMTIM0 "is applied only when the MEMTIMU
    bit in the RSCLKCFG register is set", SLAU723A). The post-VCO division follows TivaWare 2.1.4's
    SysCtlClockFreqSet, the workaround of silicon erratum SYSCTL#22 (a
    PSYSDIV value other than 1 may not load into the divider): PSYSDIV = 1
    (divide by 2) always, the rest of the division in PLLFREQ1.Q.

    Parameters
    ----------
    cpu_hz : int
        Target system clock, Hz.
    xtal_hz : int
        Main oscillator crystal, Hz (a row of the TivaWare 480 MHz table).

    Returns
    -------
    dict
        Register values (``moscctl_set``, ``pllfreq0``, ``pllfreq1``,
        ``memtim0``, ``rsclkcfg_pllsrc``, ``rsclkcfg_run``), the fields they
        come from (``mint``, ``mfrac``, ``n``, ``q``, ``psysdiv``,
        ``flash_wait_states``) and ``sysclk_hz``.

    Raises
    ------
    ValueError
        If the crystal has no exact 480 MHz setting or ``cpu_hz`` is not
        480 MHz / (2 (Q + 1)) for an integer Q, or above 120 MHz.
    """
    if xtal_hz not in _PLL_480:
        raise ValueError(f"crystal {xtal_hz} Hz: no exact PLL setting; supported "
                         f"{sorted(_PLL_480)} Hz (TivaWare 480 MHz VCO table)")
    mint, mfrac, ndiv = _PLL_480[xtal_hz]
    sysdiv = -(-(_VCO_HZ // 2) // cpu_hz)  # TivaWare: ceil(240 MHz / f)
    q = sysdiv - 1
    psysdiv = 1
    sysclk = _VCO_HZ // ((q + 1) * (psysdiv + 1))
    if sysclk != cpu_hz or not 0 <= q <= 31 or (q + 1) * (psysdiv + 1) * cpu_hz != _VCO_HZ:
        raise ValueError(f"cpu_hz {cpu_hz}: not reachable exactly as 480 MHz / "
                         "(2 (Q + 1)), Q = 0..31 (e.g. 120 MHz, 60 MHz, 40 MHz)")
    memtim0, ws, bcht = _memtim0(cpu_hz)
    pllsrc_mosc = 0x3 << 24
    return dict(
        xtal_hz=xtal_hz, sysclk_hz=sysclk, vco_hz=_VCO_HZ,
        mint=mint, mfrac=mfrac, n=ndiv - 1, q=q, psysdiv=psysdiv,
        oscrng=int(xtal_hz >= _OSCRNG_MIN_HZ),
        pllfreq0=mint | (mfrac << 10) | (1 << 23),
        pllfreq1=(q << 8) | (ndiv - 1),
        memtim0=memtim0, flash_wait_states=ws, bank_clock_high=bcht,
        rsclkcfg_pllsrc=pllsrc_mosc,
        rsclkcfg_run=(1 << 31) | (1 << 28) | pllsrc_mosc | psysdiv,
        mosc_polls=MOSC_POLLS, pll_polls=PLL_POLLS)


# ------------------------------------------------------------- board I/O

#: Every attribute of the board description that the firmware templates
#: read (the rest of a BoardSpec is for the portable board C): one entry
#: per joint unless said otherwise.
BOARD_ATTRIBUTES = {
    "adc_channels": "ADC0 input AINn per joint (int 0..19), sampled by sequencer 0",
    "pwm_hz": "PWM frequency, Hz (>= 20 kHz)",
    "pwm_pins": "M0PWMn pin per joint, e.g. 'PF1' (PF0-PF3, PG0, PG1, PK4, PK5)",
    "dir_pins": "GPIO output per joint: the direction bit of the H-bridge (INA)",
    "inb_pins": "GPIO output per joint: the H-bridge's INB, NOT INA while driving",
    "safe_state": "'coast' (enable pins low on a fault) or 'brake' (INA = INB = 1, enable pins high, PWM off)",
    "enable_pins": "GPIO outputs driving the H-bridge enables: one per joint or "
                   "one shared; high = driver on, low = the safe state",
    "counts_at_min": "ADC counts at q_min per joint (QEMU smoke build only: "
                     "the stub reads mid-range)",
    "counts_at_max": "ADC counts at q_max per joint (QEMU smoke build only)",
    "output_timing": "'end_of_step' (the step's duty written as soon as it ends) or 'next_tick' (written at "
                     "the start of the next step: a period of latency)",
    "telemetry_hz": "frames per second on UART0 (None: the default rate of codegen.telemetry.plan; 0: none)",
    "telemetry_baud": "UART0 baud rate (a standard rate of codegen.telemetry.BAUD_RATES)",
    "image": "'run' (the loop) or 'calibration' (the drivers never enabled, the raw counts on the telemetry)",
}
#: The seed 003 rig drives VNH5019-class H-bridges with PWM above 20 kHz
#: (seed 003; the issue's board layer): below that the drive is audible.
PWM_MIN_HZ = 20_000
#: Fewest PWM counts per period we accept: 1 % duty resolution (ours).
PWM_MIN_COUNTS = 100
#: Watchdog timeout in loop periods (ours): three missed steps raise the
#: NMI (drivers off), three more reset the device (WDT0 with RESEN resets
#: on its second time-out; datasheet, Watchdog Timers chapter).
WATCHDOG_PERIODS = 3
#: ADC sequencer 0 has 8 steps and PWM0 8 outputs: at most 8 joints.
MAX_JOINTS = 8
#: ADC0 at 1 Msps: the 16 MHz PIOSC as ALTCLK (ADCCC.CS = 1) and ADCPC =
#: 0x7 (datasheet, ADC chapter, ADCCC and ADCPC registers; CS = 1 is
#: "PIOSC" in TI's TM4C129 register description, as generated into the
#: tm4c129x crate, adc0::cc); one conversion takes 1 us. The read waits for the conversions; the bound on the poll
#: is ours (far above 1 us per channel).
ADC_SAMPLE_S = 1e-6
ADC_POLLS_PER_CHANNEL = 1000
#: 12-bit converter.
ADC_FULL_SCALE = 4095

_PORTS = "ABCDEFGHJKLMNPQ"
#: Pins that exist on the 128-pin TM4C1294NCPDT (90 GPIOs; datasheet,
#: GPIO chapter and pin tables): port -> number of pins.
_PORT_PINS = dict(zip(_PORTS, (8, 6, 8, 8, 6, 5, 2, 4, 2, 8, 8, 8, 6, 6, 5)))
#: JTAG/SWD (PC0-PC3): never reconfigured, so the debugger keeps working.
_JTAG_PINS = frozenset({"PC0", "PC1", "PC2", "PC3"})
#: M0PWMn on the TM4C1294NCPDT, GPIOPCTL value 6 for all (datasheet,
#: "GPIO Pins and Alternate Functions" table; TivaWare pin_map.h, e.g.
#: GPIO_PK4_M0PWM6 = 0x00091006: port K, pin 4, PCTL 6).
_PWM_PINS = {"PF0": 0, "PF1": 1, "PF2": 2, "PF3": 3, "PG0": 4, "PG1": 5, "PK4": 6, "PK5": 7}
_PWM_PCTL = 6
#: AINn -> pin (datasheet, ADC chapter, "ADC Signals (128TQFP)").
_ADC_PINS = ("PE3", "PE2", "PE1", "PE0", "PD7", "PD6", "PD5", "PD4", "PE5", "PE4",
             "PB4", "PB5", "PD3", "PD2", "PD1", "PD0", "PK0", "PK1", "PK2", "PK3")


def _pin(name, role):
    text = str(name).upper()
    ok = (len(text) == 3 and text[0] == "P" and text[1] in _PORT_PINS
          and text[2].isdigit() and int(text[2]) < _PORT_PINS[text[1]])
    if not ok:
        raise ValueError(f"board {role}: {name!r} is not a TM4C1294NCPDT pin "
                         "(P<port><bit>, ports A-H, J-N, P, Q)")
    if text in _JTAG_PINS:
        raise ValueError(f"board {role}: {text} is a JTAG/SWD pin (PC0-PC3), kept "
                         "for the debugger")
    idx = _PORTS.index(text[1])
    return dict(name=text, port=text[1], bit=int(text[2]), mask=1 << int(text[2]),
                port_index=idx, base=0x40058000 + 0x1000 * idx)


def _per_joint(board, attr, nq):
    vals = tuple(getattr(board, attr))
    if len(vals) != nq:
        raise ValueError(f"board {attr}: {len(vals)} entries for {nq} joints "
                         f"(adc_channels has {nq})")
    return vals


def _pwm_timing(cpu_hz, pwm_hz):
    """Generator LOAD for ``pwm_hz`` in count-down mode, PWM clock = system
    clock (PWMCC.USEPWM = 0): the period is LOAD + 1 clocks."""
    counts = round(cpu_hz / pwm_hz)
    if counts > 65536:
        raise ValueError(f"board pwm_hz {pwm_hz}: {counts} counts per period, more "
                         "than the 16-bit PWM counter holds")
    if counts < PWM_MIN_COUNTS:
        raise ValueError(f"board pwm_hz {pwm_hz}: {counts} counts per period at "
                         f"{cpu_hz} Hz, fewer than {PWM_MIN_COUNTS} (1 % duty resolution)")
    return dict(pwm_load=counts - 1, pwm_actual_hz=cpu_hz / counts)


def _bridge_inputs(pins):
    """INA and INB pins grouped by port: ``[{"port", "mask", "names"}]`` (one masked DATA write per port)."""
    ports = {}
    for p in pins:
        e = ports.setdefault(p["port"], dict(port=p["port"], mask=0, names=[]))
        e["mask"] |= p["mask"]
        e["names"].append(p["name"])
    return [ports[k] for k in sorted(ports, key=_PORTS.index)]


def io_context(board, *, period_cycles, cpu_hz=CPU_HZ):
    """Template context of the register-level board I/O (ADC, PWM, GPIO, WDT0).

    Parameters
    ----------
    board : object or None
        Read by attribute only: the keys of :data:`BOARD_ATTRIBUTES`. None:
        no board I/O (the firmware keeps the weak sensor/actuator hooks).
    period_cycles : int
        Core clock cycles per loop period (the watchdog timeout derives from it).
    cpu_hz : int

    Returns
    -------
    dict
        ``has_board`` and, with a board, ``io`` (pins, masks, register values).

    Raises
    ------
    ValueError
        A pin that does not exist, is JTAG, is used twice or cannot do its
        job, a count that does not match the joints, more than 8 joints, or a
        PWM frequency outside [20 kHz, cpu_hz / 100].
    """
    if board is None:
        return dict(has_board=False, io=None)
    chans = tuple(int(c) for c in board.adc_channels)
    nq = len(chans)
    if not 1 <= nq <= MAX_JOINTS:
        raise ValueError(f"board adc_channels: {nq} joints; the I/O layer handles 1.."
                         f"{MAX_JOINTS} (ADC sequencer 0 has 8 steps, PWM0 8 outputs)")
    if len(set(chans)) != nq or not all(0 <= c < len(_ADC_PINS) for c in chans):
        raise ValueError(f"board adc_channels {list(chans)}: distinct AIN numbers 0..19")
    pwm_hz = float(board.pwm_hz)
    if not pwm_hz >= PWM_MIN_HZ:
        raise ValueError(f"board pwm_hz {pwm_hz}: below {PWM_MIN_HZ} Hz (seed 003: "
                         "VNH5019 drivers with PWM above 20 kHz)")
    pwm = [_pin(n, "pwm_pins") for n in _per_joint(board, "pwm_pins", nq)]
    for p in pwm:
        if p["name"] not in _PWM_PINS:
            raise ValueError(f"board pwm_pins: {p['name']} has no M0PWM output; use "
                             f"one of {sorted(_PWM_PINS)}")
        p["out"] = _PWM_PINS[p["name"]]
        p["gen"] = p["out"] // 2
        p["ab"] = "AB"[p["out"] % 2]
    dirs = [_pin(n, "dir_pins") for n in _per_joint(board, "dir_pins", nq)]
    inbs = [_pin(n, "inb_pins") for n in _per_joint(board, "inb_pins", nq)]
    if board.safe_state not in ("coast", "brake"):
        raise ValueError(f"board safe_state {board.safe_state!r}: 'coast' or 'brake'")
    if board.image not in ("run", "calibration"):
        raise ValueError(f"board image {board.image!r}: 'run' or 'calibration'")
    calibration = board.image == "calibration"
    enables = [_pin(n, "enable_pins") for n in tuple(board.enable_pins)]
    if len(enables) not in (1, nq):
        raise ValueError(f"board enable_pins: {len(enables)} entries; give one per "
                         f"joint ({nq}) or one shared enable")
    adc = [dict(_pin(_ADC_PINS[c], "adc_channels"), channel=c) for c in chans]
    lo = tuple(int(v) for v in _per_joint(board, "counts_at_min", nq))
    hi = tuple(int(v) for v in _per_joint(board, "counts_at_max", nq))
    used = {}
    for role, pins in (("adc_channels", adc), ("pwm_pins", pwm), ("dir_pins", dirs),
                       ("inb_pins", inbs), ("enable_pins", enables)):
        for p in pins:
            if p["name"] in used:
                raise ValueError(f"board {role}: {p['name']} is already used as "
                                 f"{used[p['name']]}")
            used[p["name"]] = role
    ports = {}
    for kind, pins in (("out", dirs + inbs + enables), ("pwm", pwm), ("analog", adc), ("strong", enables)):
        for p in pins:
            entry = ports.setdefault(p["port"], dict(
                port=p["port"], base=p["base"], index=p["port_index"],
                out=0, pwm=0, analog=0, strong=0, pctl_mask=0, pctl_val=0))
            entry[kind] |= p["mask"]
            if kind == "pwm":
                entry["pctl_mask"] |= 0xF << (4 * p["bit"])
                entry["pctl_val"] |= _PWM_PCTL << (4 * p["bit"])
    for e in ports.values():
        e["all"] = e["out"] | e["pwm"] | e["analog"]
    ports = [ports[k] for k in sorted(ports, key=_PORTS.index)]
    timing = _pwm_timing(cpu_hz, pwm_hz)
    gens = sorted({p["gen"] for p in pwm})
    wdt_load = WATCHDOG_PERIODS * int(period_cycles)
    if wdt_load >= 1 << 32:
        raise ValueError(f"loop period of {period_cycles} cycles: the watchdog timeout "
                         f"({WATCHDOG_PERIODS} periods) does not fit WDTLOAD (32 bits)")
    # Sequencer 0 input multiplexer: 4 bits per step (ADCSSMUX0) plus the
    # fifth channel bit per step in ADCSSEMUX0 (channels 16..19).
    ssmux = sum((c & 0xF) << (4 * i) for i, c in enumerate(chans))
    ssemux = sum(((c >> 4) & 1) << (4 * i) for i, c in enumerate(chans))
    # ADCSSCTL0: END and IE on the last step (4 bits per step: D, END, IE, TS).
    ssctl = 0x6 << (4 * (nq - 1))
    joints = [dict(i=i, adc=adc[i], pwm=pwm[i], dir=dirs[i], inb=inbs[i],
                   enable=enables[i if len(enables) == nq else 0],
                   counts_mid=(lo[i] + hi[i]) // 2) for i in range(nq)]
    rcgc_gpio = 0
    for e in ports:
        rcgc_gpio |= 1 << e["index"]
    io = dict(nq=nq, joints=joints, ports=ports, gens=gens, enables=enables,
              pwm_enable_all=sum(1 << p["out"] for p in pwm),
              rcgc_gpio=rcgc_gpio, ssmux0=ssmux, ssemux0=ssemux, ssctl0=ssctl,
              adc_polls=ADC_POLLS_PER_CHANNEL * nq, wdt_load=wdt_load,
              watchdog_periods=WATCHDOG_PERIODS, pwm_hz_repr=f"{pwm_hz:.6g}",
              pwm_actual_repr=f"{timing['pwm_actual_hz']:.6g}", output_timing=board.output_timing,
              safe_state="coast" if calibration else board.safe_state, calibration=calibration,
              bridge_inputs=_bridge_inputs(dirs + inbs), **timing)
    return dict(has_board=True, io=io)


def telemetry_context(board, *, rate_hz, has_certificate, cpu_hz=CPU_HZ):
    """Template context of the telemetry frames on UART0 (:mod:`codegen.telemetry`): ``tele`` (None: none)."""
    from . import telemetry

    if board is None:
        return dict(tele=None)
    nq = len(tuple(board.adc_channels))
    calibration = board.image == "calibration"
    has_certificate = has_certificate and not calibration  # no law runs in the calibration image
    hz = board.telemetry_hz
    if calibration and hz == 0:
        raise ValueError("board image 'calibration' sends its counts on the telemetry: telemetry_hz must not be 0")
    plan = telemetry.plan(nq=nq, has_margin=has_certificate, rate_hz=rate_hz, telemetry_hz=hz,
                          baud=int(board.telemetry_baud))
    if not plan["enabled"]:
        return dict(tele=None)
    ibrd, fbrd, actual = telemetry.uart_divisors(plan["baud"], cpu_hz)
    ring = 256
    while ring < 2 * plan["frame_bytes"]:
        ring *= 2
    table = [f"0x{c:04X}u" for c in telemetry.crc_table()]
    return dict(tele=dict(plan, version=telemetry.FRAME_VERSION, has_margin=bool(has_certificate),
                          calibration=calibration, ibrd=ibrd, fbrd=fbrd, baud_actual_repr=f"{actual:.6g}",
                          hz_repr=f"{plan['hz']:.6g}", ring_bytes=ring,
                          crc_rows=[", ".join(table[i:i + 8]) for i in range(0, 256, 8)]))


def context(spec, digest, board=None):
    """Template context for ``spec`` with source digest ``digest``.

    Parameters
    ----------
    spec : codegen.spec.LawSpec
    digest : str
    board : object, optional
        Board description read by :func:`io_context`; None keeps the weak
        sensor/actuator hooks and renders no I/O file.

    Returns
    -------
    (dict, dict)
        The context and the SysTick schedule.
    """
    p = spec.prefix
    P = p.upper()
    sched = systick_schedule(spec.period)
    zlen = max(spec.nz, 1)
    default = [c_float(0.0)]
    irq = [f"{p}_default_handler,"] * N_IRQ
    irq_rows = [" ".join(irq[i:i + 2]) + f"  /* IRQ {i}, {i + 1} */"
                for i in range(0, N_IRQ, 2)]
    src_lines = [_comment(line) for line in (spec.source or "(none)").splitlines()] or ["(none)"]
    rate = 1.0 / spec.period

    def arg(name, n, macro):
        if n > 0:
            return f"const float {name}[{P}_{macro}]"
        return f"const float *{name} /* {P}_{macro} == 0: not read, may be NULL */"

    layout = []
    for title, names in (("x (measured):", spec.x_names), ("r (reference):", spec.r_names),
                         (f"z (internal state, in {p}_state_t):", spec.z_names),
                         ("u (command, limited to [u_min, u_max]):", spec.u_names)):
        layout.append(title if names else title + " (none)")
        layout += [f"  [{i}] {_comment(n)}" for i, n in enumerate(names)]

    return dict(
        p=p, P=P, layout_lines=layout, digest=digest, law_name=_comment(spec.name),
        source_lines=src_lines,
        nx=spec.nx, nr=spec.nr, nz=spec.nz, nu=spec.nu, zlen=zlen,
        xlen=max(spec.nx, 1), rlen=max(spec.nr, 1),
        arg_x=arg("x", spec.nx, "NX"), arg_r=arg("r", spec.nr, "NR"),
        x_names=[_comment(n) for n in spec.x_names],
        r_names=[_comment(n) for n in spec.r_names],
        z_names=[_comment(n) for n in spec.z_names],
        u_names=[_comment(n) for n in spec.u_names],
        z0=[c_float(v) for v in spec.z0] or default,
        u_min=[c_float(v) for v in spec.u_min],
        u_max=[c_float(v) for v in spec.u_max],
        u_safe=[c_float(v) for v in spec.u_safe],
        period_repr=repr(spec.period), rate_repr=f"{rate:.6g}",
        period_f=c_float(spec.period),
        math_functions=MATH_FUNCTIONS,
        cpu_hz=CPU_HZ, cpu_mhz=CPU_HZ // 1_000_000,
        systick_hz_repr=f"{CPU_HZ / (sched['reload'] + 1):.6g}",
        cycles=sched["cycles"], reload=sched["reload"],
        ticks_per_step=sched["ticks_per_step"],
        n_irq=N_IRQ, irq_rows=irq_rows, stack_bytes=STACK_BYTES,
        clock=clock_plan(CPU_HZ, XTAL_HZ),
        **io_context(board, period_cycles=sched["cycles"], cpu_hz=CPU_HZ),
        **telemetry_context(board, rate_hz=rate, has_certificate=spec.certificate is not None),
        **wrapper_context(spec),  # z range, status flags, recovery (codegen.spec)
    ), sched


def firmware_sources(ctx, root):
    """Render the target sources of ``ctx`` into ``root/firmware``.

    Startup (vector table, FPU, clock), main loop and linker script always;
    with a board (``ctx["has_board"]``) also the register-level I/O
    ``<prefix>_io.{h,c}``.

    Returns
    -------
    list of (str, bool)
        The C sources, relative to ``root``, for :func:`codegen.build.build_target`
        (none is CasADi-generated).
    """
    p = ctx["p"]
    fw_dir = os.path.join(root, "firmware")
    os.makedirs(fw_dir, exist_ok=True)
    render("startup.c.j2", ctx, os.path.join(fw_dir, f"{p}_startup.c"))
    render("main.c.j2", ctx, os.path.join(fw_dir, f"{p}_main.c"))
    render("tm4c129.ld.j2", ctx, os.path.join(fw_dir, f"{p}_tm4c129.ld"))
    sources = [(f"firmware/{p}_startup.c", False), (f"firmware/{p}_main.c", False)]
    if ctx["has_board"]:
        render("tm4c129_io.h.j2", ctx, os.path.join(fw_dir, f"{p}_io.h"))
        render("tm4c129_io.c.j2", ctx, os.path.join(fw_dir, f"{p}_io.c"))
        sources.append((f"firmware/{p}_io.c", False))
    if ctx.get("tele"):
        render("telemetry.h.j2", ctx, os.path.join(fw_dir, f"{p}_telemetry.h"))
        render("telemetry.c.j2", ctx, os.path.join(fw_dir, f"{p}_telemetry.c"))
        sources.append((f"firmware/{p}_telemetry.c", False))
    return sources


def render(template, ctx, path):
    """Render ``template`` with ``ctx`` (plus ``file``) and write ``path``.

    Returns
    -------
    str
        ``path``.
    """
    text = _ENV.get_template(template).render(dict(ctx, file=os.path.basename(path)))
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write(text)
    return path


def sha256_file(path):
    """sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()
