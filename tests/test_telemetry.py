"""codegen.telemetry: the frame decoder against frames packed here field by field, the rate plan's rules, the page."""

import struct

import numpy as np
import pytest

from codegen import telemetry
from verify.driver import options_doc


def _pack(seq, nq, margin=None, flags=0, dropped=0, status=0, fault=0, seed=0):
    """A frame packed from the docstring's table with struct, and its CRC by a bitwise loop (not binascii)."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 4096, nq).astype("<u2")
    q, v, u = (rng.normal(size=nq).astype("<f4") for _ in range(3))
    flags |= telemetry.FLAG_MARGIN if margin is not None else 0
    length = 26 + 14 * nq + (4 if margin is not None else 0)
    body = struct.pack("<BBBBHIIII", 1, flags, nq, 0, length, seq, dropped, status, fault)
    body += counts.tobytes() + q.tobytes() + v.tobytes() + u.tobytes()
    body += struct.pack("<f", margin) if margin is not None else b""
    crc = 0xFFFF
    for byte in body:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return b"\xA5\x5A" + body + struct.pack("<H", crc), (counts, q, v, u)


def test_decoder_reads_frames_packed_from_the_table():
    a, (counts, q, v, u) = _pack(40, 3, margin=-0.25, status=16, fault=0x04000018, seed=1)
    b, _ = _pack(60, 3, seed=2)
    assert len(a) == telemetry.frame_bytes(3, True) and len(b) == telemetry.frame_bytes(3, False)
    frames, info = telemetry.decode(b"\x00\x13" + a + b + a[:10])  # junk before, a frame cut at the end
    assert [f.seq for f in frames] == [40, 60] and info["skipped_bytes"] == 2 and info["trailing_bytes"] == 10
    f = frames[0]
    assert (f.status, f.fault, f.margin) == (16, 0x04000018, np.float32(-0.25))
    assert f.counts.tobytes() == counts.tobytes() and f.q.tobytes() == q.tobytes()
    assert f.v.tobytes() == v.tobytes() and f.u.tobytes() == u.tobytes() and frames[1].margin is None
    bad = bytearray(a)
    bad[30] ^= 0x01
    frames, info = telemetry.decode(bytes(bad) + b)
    assert [f.seq for f in frames] == [60] and info["bad_crc"] == 1
    # the image's table-driven CRC (codegen.telemetry.crc_table, printed into the C) is the same CRC
    table = telemetry.crc_table()
    crc = 0xFFFF
    for byte in a[2:-2]:
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ byte) & 0xFF]
    assert crc == struct.unpack("<H", a[-2:])[0] == telemetry.crc16(a[2:-2])


def test_the_rate_plan_divides_the_loop_rate_and_fits_the_line():
    p = telemetry.plan(nq=6, has_margin=True, rate_hz=1000.0, telemetry_hz=None, baud=115200)
    assert (p["decimation"], p["hz"], p["frame_bytes"]) == (20, 50.0, 114)
    assert p["bytes_per_s"] * 10 <= 0.8 * 115200
    # a 100 Hz loop hands the UART at most 16 bytes a period: 1600 B/s, 68-byte frames at most 23.5 Hz
    slow = telemetry.plan(nq=3, has_margin=False, rate_hz=100.0, telemetry_hz=None, baud=115200)
    assert slow["hz"] == 20.0 and slow["decimation"] == 5
    with pytest.raises(ValueError, match="whole number of steps"):
        telemetry.plan(nq=2, has_margin=False, rate_hz=1000.0, telemetry_hz=300.0, baud=115200)
    with pytest.raises(ValueError, match="at most .* Hz, or a higher telemetry_baud"):
        telemetry.plan(nq=6, has_margin=True, rate_hz=1000.0, telemetry_hz=500.0, baud=115200)
    with pytest.raises(ValueError, match="one of 9600"):
        telemetry.plan(nq=2, has_margin=False, rate_hz=1000.0, telemetry_hz=None, baud=100000)
    assert not telemetry.plan(nq=2, has_margin=False, rate_hz=1000.0, telemetry_hz=0, baud=115200)["enabled"]
    ibrd, fbrd, actual = telemetry.uart_divisors(115200, 120_000_000)
    assert (ibrd, fbrd) == (65, 7) and abs(actual / 115200 - 1) < 1e-3  # 120e6 / (16 x 115200) = 65.104


def test_telemetry_page_is_the_field_table():
    assert options_doc.TELEMETRY_DOC.read_text(encoding="utf-8") == options_doc.render_telemetry(), \
        "docs/TELEMETRY.md is out of date: run `make docs`"
