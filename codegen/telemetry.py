"""Telemetry over UART0 (the EK-TM4C1294XL's debugger virtual COM port): the frame, its C context, its decoder.

The image sends one frame every ``decimation``-th loop step. The SysTick
handler only takes a snapshot of the step (a few dozen words copied, after
the step's outputs are written); the thread, which otherwise sleeps in WFI,
builds the frame from it into a ring buffer and feeds UART0's 16-byte
transmit FIFO from the ring at every wake-up. A snapshot that finds the
previous one not yet taken by the thread, or a frame that finds the ring
full, is dropped and counted (the ``dropped`` field of every later frame).
The step never waits for the UART.

Frame, version 1 (little-endian, no padding; :data:`FIELDS`)::

    0  u8   0xA5, 0x5A      sync
    2  u8   version         1
    3  u8   flags           bit 0: a certificate margin follows u; bit 1: the calibration image
    4  u8   nq              joints
    5  u8   0               reserved
    6  u16  length          bytes of the whole frame, CRC included
    8  u32  seq             the loop step the frame is of (0, decimation, 2 decimation, ...)
    12 u32  dropped         frames dropped since reset (snapshot not taken, ring full)
    16 u32  status          the step's status (<P>_STATUS_* of <p>_fw_step)
    20 u32  fault           <p>_fw_fault after the step (0 while running)
    24 u16  counts[nq]      the raw ADC counts the step read
       f32  q[nq]           the measured angles the law got (rad)
       f32  v[nq]           the estimated velocities the law got (rad/s)
       f32  u[nq]           the law's torque at the latest step that ran it (N m)
       f32  margin          only with flags bit 0: <p>_certificate at the step's (x, r, z)
       u16  crc             CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2 .. length - 3

The calibration image sends the same frame with flags bit 1: q, v, u and
status as its drivers-off loop leaves them (docs/TELEMETRY.md).
"""

from __future__ import annotations

import binascii
import dataclasses
import math
import struct

import numpy as np

__all__ = ["FRAME_VERSION", "SYNC", "FLAG_MARGIN", "FLAG_CALIBRATION", "BAUD_RATES", "DEFAULT_BAUD",
           "DEFAULT_MAX_HZ", "FIFO_BYTES", "FIELDS", "frame_bytes", "crc16", "Frame", "decode", "plan",
           "uart_divisors", "markdown"]

FRAME_VERSION = 1
SYNC = b"\xA5\x5A"
FLAG_MARGIN = 1
FLAG_CALIBRATION = 2
#: the standard rates a serial terminal offers (the ICDI virtual COM port takes them)
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
#: 115200 baud: every terminal's and pyserial's usual rate, and within what the debugger's virtual COM
#: port carries without loss (ours)
DEFAULT_BAUD = 115200
#: the default frame rate is the largest at most this that divides the loop rate and fits the line (ours:
#: 50 Hz is a smooth live plot; a person reads far less)
DEFAULT_MAX_HZ = 50.0
#: UART0's transmit FIFO (TM4C1294NCPDT datasheet, UART chapter: 16 x 8 bits): the most the thread can hand
#: the UART at one wake-up, once per loop period
FIFO_BYTES = 16
#: a frame may fill at most this share of the line (ours: room for the start and stop bits' jitter and for
#: frames the ring holds back)
LINE_SHARE = 0.8
#: 8 data bits, no parity, 1 stop bit: 10 bit times per byte
BITS_PER_BYTE = 10

#: (name, struct code, count: "1" or "nq", meaning) in frame order (the module docstring's table)
FIELDS = (
    ("sync", "2s", "1", "0xA5 0x5A"),
    ("version", "B", "1", f"frame format version, {FRAME_VERSION}"),
    ("flags", "B", "1", "bit 0: a certificate margin follows u; bit 1: sent by the calibration image"),
    ("nq", "B", "1", "joints"),
    ("reserved", "B", "1", "0"),
    ("length", "H", "1", "bytes of the whole frame, CRC included"),
    ("seq", "I", "1", "the loop step the frame is of (a multiple of the decimation)"),
    ("dropped", "I", "1", "frames dropped since reset (a snapshot not yet taken, or the ring buffer full)"),
    ("status", "I", "1", "the step's status: <P>_STATUS_* bits of <p>_fw_step (docs/INTERFACES.md)"),
    ("fault", "I", "1", "<p>_fw_fault after the step: 0 while running, else why the drivers are off"),
    ("counts", "H", "nq", "the raw 12-bit ADC counts the step read, joint order"),
    ("q", "f", "nq", "the measured angles the law got, rad"),
    ("v", "f", "nq", "the estimated velocities the law got, rad/s"),
    ("u", "f", "nq", "the law's torque at the latest step that ran the law, N m (before torque_scale)"),
    ("margin", "f", "1 if flags bit 0", "the law's certificate margin at the step's (x, r, z); >= 0 inside"),
    ("crc", "H", "1", "CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection) of the bytes from "
                      "version to the last one before crc"),
)
_HEAD = struct.Struct("<2sBBBBHIIII")


def frame_bytes(nq: int, has_margin: bool) -> int:
    """Bytes of one frame: 26 + 14 nq, plus 4 with a certificate margin."""
    return _HEAD.size + 14 * int(nq) + (4 if has_margin else 0) + 2


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (Python's own binascii, not the C table the image uses)."""
    return binascii.crc_hqx(bytes(data), 0xFFFF)


def crc_table() -> list[int]:
    """The 256 entries of the byte-wise CRC-16/CCITT-FALSE table (the image's)."""
    out = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        out.append(c & 0xFFFF)
    return out


@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded frame (the raw float32 values kept as numpy float32, so they compare bit for bit)."""

    version: int
    flags: int
    seq: int
    dropped: int
    status: int
    fault: int
    counts: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    margin: np.float32 | None
    offset: int  # where the frame started in the stream

    @property
    def calibration(self) -> bool:
        return bool(self.flags & FLAG_CALIBRATION)


def decode(stream: bytes) -> tuple[list[Frame], dict]:
    """Every valid frame in a byte stream, and what was skipped.

    Scans for the sync bytes, checks version, length and CRC, and resynchronises
    one byte later on any mismatch (a frame cut by a port opened mid-stream, a
    corrupted byte).

    Returns
    -------
    (list of Frame, dict)
        The frames in stream order; ``{"skipped_bytes", "bad_crc", "bad_header", "trailing_bytes"}``.
    """
    data = bytes(stream)
    frames, i = [], 0
    info = {"skipped_bytes": 0, "bad_crc": 0, "bad_header": 0, "trailing_bytes": 0}
    while True:
        j = data.find(SYNC, i)
        if j < 0:
            info["skipped_bytes"] += len(data) - i
            break
        info["skipped_bytes"] += j - i
        if j + _HEAD.size > len(data):
            info["trailing_bytes"] = len(data) - j
            break
        sync, version, flags, nq, _, length, seq, dropped, status, fault = _HEAD.unpack_from(data, j)
        if version != FRAME_VERSION or not 1 <= nq <= 8 or length != frame_bytes(nq, flags & FLAG_MARGIN):
            info["bad_header"] += 1
            i = j + 1
            continue
        if j + length > len(data):
            info["trailing_bytes"] = len(data) - j
            break
        body = data[j:j + length]
        if crc16(body[2:-2]) != struct.unpack_from("<H", body, length - 2)[0]:
            info["bad_crc"] += 1
            i = j + 1
            continue
        off = _HEAD.size
        counts = np.frombuffer(body, "<u2", nq, off)
        off += 2 * nq
        q, v, u = (np.frombuffer(body, "<f4", nq, off + 4 * nq * k) for k in range(3))
        off += 12 * nq
        margin = np.frombuffer(body, "<f4", 1, off)[0] if flags & FLAG_MARGIN else None
        frames.append(Frame(version, flags, seq, dropped, status, fault, counts.copy(), q.copy(), v.copy(),
                            u.copy(), margin, j))
        i = j + length
    return frames, info


def uart_divisors(baud: int, sysclk_hz: int) -> tuple[int, int, float]:
    """UARTIBRD, UARTFBRD for ``baud`` at ``sysclk_hz`` (HSE = 0: BRD = sysclk / (16 baud), FBRD = round(frac 64))
    and the baud rate they give (TM4C1294NCPDT datasheet, UART chapter, "Baud-Rate Generation")."""
    brd = sysclk_hz / (16.0 * baud)
    ibrd = int(brd)
    fbrd = int(round((brd - ibrd) * 64))
    if fbrd == 64:
        ibrd, fbrd = ibrd + 1, 0
    if not 1 <= ibrd <= 0xFFFF:
        raise ValueError(f"telemetry_baud {baud}: no UART divisor at {sysclk_hz} Hz")
    return ibrd, fbrd, sysclk_hz / (16.0 * (ibrd + fbrd / 64.0))


def plan(*, nq: int, has_margin: bool, rate_hz: float, telemetry_hz: float | None, baud: int) -> dict:
    """The frame rate, decimation and the line's load of a design's telemetry, or why it cannot be.

    The frame rate must divide the loop rate (a frame every ``decimation``-th
    step) and the frames must fit both the line (:data:`LINE_SHARE` of
    ``baud / 10`` bytes per second) and what the thread can hand the UART
    (:data:`FIFO_BYTES` per loop period). ``telemetry_hz`` None: the largest
    rate up to :data:`DEFAULT_MAX_HZ` that does; 0: no telemetry.

    Raises
    ------
    ValueError
        A rate that does not divide the loop rate or does not fit (the message
        gives the largest one that would).
    """
    size = frame_bytes(nq, has_margin)
    if baud not in BAUD_RATES:
        raise ValueError(f"telemetry_baud {baud}: one of {', '.join(map(str, BAUD_RATES))}")
    budget = min(LINE_SHARE * baud / BITS_PER_BYTE, FIFO_BYTES * rate_hz)  # bytes per second
    max_hz = budget / size
    if telemetry_hz == 0:
        return {"enabled": False, "frame_bytes": size, "baud": baud}
    if telemetry_hz is None:
        d = max(1, math.ceil(rate_hz / min(DEFAULT_MAX_HZ, max_hz) - 1e-9))
        while rate_hz / d > max_hz or abs(rate_hz / d - round(rate_hz / d, 9)) > 1e-9:
            d += 1
    else:
        d = rate_hz / telemetry_hz
        if d < 1 - 1e-9 or abs(d - round(d)) > 1e-6:
            raise ValueError(f"telemetry_hz {telemetry_hz:g}: not the loop rate ({rate_hz:g} Hz) over a whole "
                             f"number of steps; e.g. {rate_hz / math.ceil(rate_hz / min(DEFAULT_MAX_HZ, max_hz)):g} "
                             "Hz")
        d = int(round(d))
        if rate_hz / d > max_hz * (1 + 1e-9):
            raise ValueError(f"telemetry_hz {telemetry_hz:g}: {size}-byte frames at {rate_hz / d:g} Hz need "
                             f"{size * rate_hz / d:.0f} bytes/s; the line carries {budget:.0f} (the smaller of "
                             f"{LINE_SHARE:g} x {baud} baud / 10 and {FIFO_BYTES} bytes per loop period): at most "
                             f"{max_hz:.3g} Hz, or a higher telemetry_baud")
    hz = rate_hz / d
    return {"enabled": True, "frame_bytes": size, "decimation": int(d), "hz": hz, "baud": baud,
            "bytes_per_s": size * hz, "line_share": size * hz * BITS_PER_BYTE / baud,
            "budget_bytes_per_s": budget}


def markdown() -> str:
    """docs/TELEMETRY.md: the frame format, from :data:`FIELDS` (``make docs``)."""
    lines = ["# Telemetry on the debug port", "",
             "Generated by `make docs` from `codegen.telemetry`; do not edit by hand.", "",
             "Every shipped image sends frames on UART0 (PA0/PA1), which the EK-TM4C1294XL's debugger brings "
             "to the host as a virtual COM port over the debug USB cable (Linux: `/dev/ttyACM0`): 8 data bits, "
             "no parity, 1 stop bit, at `[board] telemetry_baud` (default "
             f"{DEFAULT_BAUD}), one frame every `decimation`-th loop step (`[board] telemetry_hz`: by default the "
             f"largest rate up to {DEFAULT_MAX_HZ:g} Hz that divides the loop rate and fits the line). The "
             "design's report (its board notes) gives the rate, the decimation and the frame size.", "",
             "The loop never waits for the UART: its SysTick handler only copies a snapshot of the step after the "
             "step's outputs are written; the thread builds the frame into a ring buffer and hands UART0's "
             f"{FIFO_BYTES}-byte FIFO what fits at each wake-up (once a period). A snapshot the thread has not yet "
             "taken, or a frame that finds the ring full, is dropped and counted in `dropped`. The budget "
             "(`budget.telemetry` in metrics.json) gives the handler's and the thread's cycles.", "",
             f"## Frame, version {FRAME_VERSION}", "",
             "Little-endian, no padding; float32 is IEEE 754 single precision.", "",
             "| offset | field | type | count | meaning |", "|---|---|---|---|---|"]
    const, per_nq = 0, 0  # the offset is const + per_nq x nq
    sizes = {"2s": 2, "B": 1, "H": 2, "I": 4, "f": 4}
    types = {"2s": "2 bytes", "B": "u8", "H": "u16", "I": "u32", "f": "float32"}
    for name, code, count, what in FIELDS:
        at = str(const) if not per_nq else f"{const} + {per_nq} nq"
        at += " (24 + 14 nq without a margin)" if name == "crc" else ""
        lines.append(f"| {at} | `{name}` | {types[code]} | {count} | {what} |")
        if count == "nq":
            per_nq += sizes[code]
        else:
            const += sizes[code]
    lines += ["", f"Size: 26 + 14 nq bytes, plus 4 with a margin (a 6-joint frame with a margin: "
              f"{frame_bytes(6, True)} bytes). The CRC is Python's `binascii.crc_hqx(frame[2:-2], 0xFFFF)`.", "",
              "## Reading it", "",
              "- `synth-monitor PORT_OR_FILE --csv run.csv` decodes the stream (a serial port, or a file "
              "recorded with e.g. `cat /dev/ttyACM0 > run.bin`) and writes one CSV row per frame "
              "(docs/BRING_UP.md).",
              "- To decode in your own code: find `A5 5A`, read the 24-byte head, check `version` and "
              "`length`, check the CRC; on any mismatch move one byte on and search again.",
              "- `seq` increases by the decimation from frame to frame; a gap larger than that is frames lost on "
              "the way (the port opened late, a full host buffer) or dropped on the board (`dropped` grew).",
              "- `fault` != 0: the drivers are off and stay off until reset; its bits are `<P>_FW_FAULT_*` of "
              "`firmware/<prefix>_main.c` and its low bits the status of the step that faulted.",
              "- The calibration image (flags bit 1) keeps the drivers off and sends the raw counts; its q is "
              "the design's calibration of them, v and u are 0.",
              "", "Firmware in the loop (`verify.board.firmware_loop`) decodes every frame an image sends "
              "and compares it with the emulated state of its step, bit for bit."]
    return "\n".join(lines) + "\n"
