"""``synth-calibrate``: measure each joint's potentiometer counts at its stops and write them into the design file.

The uses (docs/BRING_UP.md)::

    synth-calibrate designs/arm2_pdff.toml --build build/arm2_pdff-cal
        builds the calibration image (drivers never enabled, the raw counts on the
        telemetry), checks it in the emulated TM4C1294 (enable pins low every period)
        and says how to flash it;
    synth-calibrate designs/arm2_pdff.toml --port /dev/ttyACM0
        guides the person through moving each joint to its q_min stop and its q_max
        stop while it reads the stream from the board's virtual COM port;
    synth-calibrate designs/arm2_pdff.toml --recording session.bin
        the same from a recorded stream (e.g. ``cat /dev/ttyACM0 > session.bin`` during
        the moves, or ``--emulate``'s recording);
    synth-calibrate my_arm2.toml --torque-scale 0.3
        writes the bring-up torque scale (step 5; 1 for the full run).

Either way the stops (:func:`verify.board.calibration.stops`) are checked
against the potentiometer's range and the design's resolution
(:func:`verify.board.calibration.check_span`) and written as ``[board]
counts_at_min`` / ``counts_at_max`` into the design file (``--write``, default
the design file itself), which :func:`verify.driver.design_file.load` and the
``[board]`` schema must accept before it replaces the old one.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time

from codegen import telemetry

from ..board import calibration as cal
from . import design_file

__all__ = ["main", "write_design", "read_port"]

def write_design(design_path, out_path, counts_at_min, counts_at_max, *, source: str) -> str:
    """Write ``counts_at_min``/``counts_at_max`` into the design file's ``[board]`` table (:func:`write_board_keys`)."""
    return write_board_keys(design_path, out_path,
                            {"counts_at_min": list(map(int, counts_at_min)),
                             "counts_at_max": list(map(int, counts_at_max))},
                            comment=f"measured by synth-calibrate ({source})")


def write_board_keys(design_path, out_path, values: dict, *, comment: str) -> str:
    """Write ``values`` (key -> number or list of numbers) into the design file's ``[board]`` table.

    The rest of the file -- comments too -- is kept as it is: the keys' old
    lines (one line each) are replaced by new ones at the top of ``[board]``
    (a ``[board]`` table is added when there is none). The result is written
    to a temporary file beside ``out_path`` and must pass
    :func:`verify.driver.design_file.load` and the ``[board]`` schema
    (:data:`verify.board.table.BOARD_OPTIONS`) before it replaces ``out_path``.

    Returns
    -------
    str
        The new text.

    Raises
    ------
    verify.board.calibration.CalibrationError
        A key whose value spans several lines (edit it by hand), or a result
        the validators refuse.
    """
    from ..board.table import BOARD_OPTIONS

    key_re = re.compile(r"^\s*(" + "|".join(map(re.escape, values)) + r")\s*=")
    text = open(design_path, encoding="utf-8").read()
    lines = text.splitlines()
    start = next((i for i, ln in enumerate(lines) if re.match(r"^\s*\[board\]", ln)), None)
    new = [f"{k} = {v!r}  # {comment}" for k, v in values.items()]
    if start is None:
        lines += ["", "[board]"] + new
    else:
        end = next((i for i in range(start + 1, len(lines)) if re.match(r"^\s*\[", lines[i])), len(lines))
        kept = []
        for ln in lines[start + 1:end]:
            if key_re.match(ln):
                if ln.split("#")[0].count("[") != ln.split("#")[0].count("]"):
                    raise cal.CalibrationError(f"{design_path}: {ln.strip()!r} spans several lines; put it on one "
                                               "line (or remove it) and run synth-calibrate again")
                continue
            kept.append(ln)
        lines = lines[:start + 1] + new + kept + lines[end:]
    out = "\n".join(lines) + "\n"
    folder = os.path.dirname(os.path.abspath(out_path))
    fd, tmp = tempfile.mkstemp(prefix=".calibrated-", suffix=".toml", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(out)
        try:
            cfg = design_file.load(tmp)
            BOARD_OPTIONS.validate(dict(cfg.get("board", {})))
        except Exception as exc:  # the validators' own messages, naming the key
            raise cal.CalibrationError(f"the design file would not load: {exc}") from exc
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out


def read_port(port: str, seconds: float, baud: int) -> bytes:
    """``seconds`` of bytes from a serial port (raw mode, ``baud`` 8N1, through termios: no extra package)."""
    import termios

    fd = os.open(port, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, f"B{baud}")
        attrs[0] = 0                                   # iflag: raw
        attrs[1] = 0                                   # oflag
        attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
        attrs[3] = 0                                   # lflag: no echo, no canonical mode
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        termios.tcflush(fd, termios.TCIFLUSH)
        out, end = bytearray(), time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                out += os.read(fd, 4096)
            except BlockingIOError:
                time.sleep(0.005)
        return bytes(out)
    finally:
        os.close(fd)


def _guided(port, spec, baud, hold_s, say=print, wait=input) -> bytes:
    """The person moves each joint to its stops on prompts; the stream of the whole session."""
    stream = bytearray()
    for j, name in enumerate(spec.joint_names):
        for stop in ("q_min", "q_max"):
            wait(f"joint {j} ({name!r}): move it by hand to its {stop} stop and hold it there, then press Enter ")
            say(f"  reading {2 * hold_s:g} s; keep holding ...")
            stream += read_port(port, 2.0 * hold_s, baud)
    return bytes(stream)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="synth-calibrate", description="Measure each joint's potentiometer counts at its stops with the "
        "board's calibration image and write [board] counts_at_min / counts_at_max into the design file.")
    parser.add_argument("design", help="the design file (designs/<name>.toml)")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--build", metavar="DIR", help="build the calibration image into DIR, check its drivers stay "
                     "off in the emulator, and print how to flash it")
    src.add_argument("--port", help="read the calibration image's stream from this serial port (the LaunchPad's "
                     "virtual COM port, e.g. /dev/ttyACM0), guiding the moves joint by joint")
    src.add_argument("--recording", metavar="FILE", help="calibrate from a recorded stream")
    src.add_argument("--emulate", metavar="FILE", help="record a session of the emulated calibration image (every "
                     "joint to its present counts_at_min and counts_at_max) into FILE; nothing is written")
    src.add_argument("--torque-scale", type=float, metavar="S", help="bring-up: write [board] torque_scale = S "
                     "(0 < S <= 1; 1 for the full run) into the design file (docs/BRING_UP.md, step 5)")
    parser.add_argument("--write", metavar="TOML", help="write the calibrated design here (default: the design "
                        "file itself)")
    parser.add_argument("--hold", type=float, default=cal.HOLD_S, help="seconds a stop is held (default %(default)s)")
    args = parser.parse_args(argv)

    from . import pipeline

    if args.torque_scale is not None:
        target = args.write or args.design
        try:
            write_board_keys(args.design, target, {"torque_scale": float(args.torque_scale)},
                             comment="bring-up, synth-calibrate --torque-scale")
        except (cal.CalibrationError, OSError) as exc:
            print(f"synth-calibrate: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {target}: [board] torque_scale = {float(args.torque_scale):g}")
        return 0
    try:
        st = pipeline.prepare(args.design)
        spec, why = pipeline.board_of(st)
        if spec is None:
            raise cal.CalibrationError(f"{args.design} has no board: {why}")
        if args.build or args.emulate:
            out = args.build or tempfile.mkdtemp(prefix="synth-calibrate-")
            art, cspec = cal.build_image(st, spec, out)
            if args.emulate:
                stream, run = cal.emulated_recording(art, cspec)
                open(args.emulate, "wb").write(stream)
                print(f"wrote {args.emulate}: {len(stream)} bytes, {run['frames']} frames of the emulated "
                      "calibration image")
                return 0
            run = cal.drivers_off_run(art, cspec, lambda t: [(a + b) // 2 for a, b in
                                                           zip(spec.counts_at_min, spec.counts_at_max)], 0.2)
            ok = run["enable_low_every_period"] and run["pwm_off_every_period"] and not run["io_write_linked"]
            print(f"calibration image: {art.target_elf}")
            print(f"  emulated {run['periods']} periods: enable pins low every period: "
                  f"{run['enable_low_every_period']}, PWM off: {run['pwm_off_every_period']}, driver-enabling code "
                  f"linked: {run['io_write_linked']}, {run['frames']} telemetry frames")
            print(f"  flash it: openocd -f board/ek-tm4c1294xl.cfg -c \"program {art.target_elf} verify reset exit\"")
            print(f"  then: synth-calibrate {args.design} --port /dev/ttyACM0")
            return 0 if ok else 1
        plan = telemetry.plan(nq=spec.nq, has_margin=False, rate_hz=spec.rate_hz, telemetry_hz=spec.telemetry_hz,
                              baud=spec.telemetry_baud)
        if args.port:
            stream, source = _guided(args.port, spec, spec.telemetry_baud, args.hold), args.port
        else:
            stream, source = open(args.recording, "rb").read(), os.path.basename(args.recording)
        frames, info = telemetry.decode(stream)
        found = cal.stops(frames, nq=spec.nq, rate_hz=spec.rate_hz, decimation=plan["decimation"],
                          hold_s=args.hold)
        problems = cal.check_span(spec, found["counts_at_min"], found["counts_at_max"])
        for j, name in enumerate(spec.joint_names):
            print(f"joint {j} ({name!r}): {found['counts_at_min'][j]} counts at q_min = {spec.q_at_min[j]:.4g} rad, "
                  f"{found['counts_at_max'][j]} at q_max = {spec.q_at_max[j]:.4g} rad")
        if problems:
            raise cal.CalibrationError("refused, nothing written:\n  " + "\n  ".join(problems))
        target = args.write or args.design
        write_design(args.design, target, found["counts_at_min"], found["counts_at_max"], source=source)
        print(f"wrote {target} ({found['frames']} frames, stops held {args.hold:g} s)")
        return 0
    except (cal.CalibrationError, design_file.DesignFileError, OSError) as exc:
        print(f"synth-calibrate: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
