"""``synth-monitor``: the image's telemetry (docs/TELEMETRY.md) from the board's port or a recording, to CSV and figures.

::

    synth-monitor /dev/ttyACM0 --seconds 10 --csv run.csv --record run.bin
        reads the LaunchPad's virtual COM port for 10 s, keeps the raw bytes and
        writes one CSV row per frame;
    synth-monitor run.bin --csv run.csv --design designs/arm2_pdff.toml
        decodes a recorded stream and, with the design, prints the run's figures
        (tracking error against the design's reference, torque, saturation,
        drivers off) beside the same figures of the simulated run: the design's
        image in the emulated TM4C1294 against its plant (firmware in the loop,
        :mod:`verify.board.firmware_loop`) over as many steps, its telemetry
        decoded the same way.

A source that is a character device is read as a serial port (raw, the
design's ``telemetry_baud`` or ``--baud``, through termios), anything else
as a recorded file.
"""

from __future__ import annotations

import argparse
import csv
import os
import stat
import sys

import numpy as np

from codegen import telemetry

__all__ = ["main", "frames_to_csv", "figures", "simulated_stream"]


def frames_to_csv(frames, path, *, joint_names=None, rate_hz=None) -> int:
    """One row per frame: seq, t (s, with the loop rate), dropped, status, fault, counts, q, v, u, margin."""
    if not frames:
        raise ValueError("no frame decoded: is this the board's telemetry (docs/TELEMETRY.md)?")
    n = len(frames[0].counts)
    names = list(joint_names) if joint_names is not None else [str(j) for j in range(n)]
    head = ["seq", "t_s", "dropped", "status", "fault", "calibration"]
    for what in ("counts", "q", "v", "u"):
        head += [f"{what}_{name}" for name in names]
    head.append("margin")
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for f in frames:
            t = f.seq / rate_hz if rate_hz else ""
            w.writerow([f.seq, t, f.dropped, f.status, f.fault, int(f.calibration)] + f.counts.tolist()
                       + [repr(float(x)) for x in np.concatenate([f.q, f.v, f.u])]
                       + ["" if f.margin is None else repr(float(f.margin))])
    return len(frames)


def figures(frames, *, rate_hz, reference, nq) -> dict:
    """The run's figures from its frames: per joint the tracking error against r(t)'s first nq entries (q_d), the
    torque, and the shares of frames saturated (status bit 1) and with the drivers off (bit 16 or a fault)."""
    if not frames:
        raise ValueError("no frames")
    t = np.array([f.seq for f in frames]) / rate_hz
    q = np.array([f.q for f in frames], float)
    u = np.array([f.u for f in frames], float)
    qd = np.array([np.asarray(reference(tk), float)[:nq] for tk in t])
    e = q - qd
    status = np.array([f.status for f in frames])
    return {"frames": len(frames), "duration_s": float(t[-1] - t[0]),
            "rms_error": np.sqrt((e ** 2).mean(axis=0)).tolist(), "max_abs_error": np.abs(e).max(axis=0).tolist(),
            "rms_torque": np.sqrt((u ** 2).mean(axis=0)).tolist(), "peak_torque": np.abs(u).max(axis=0).tolist(),
            "saturated_share": float(np.mean(status & 1 != 0)),
            "drivers_off_share": float(np.mean((status & 16 != 0) | (np.array([f.fault for f in frames]) != 0))),
            "dropped": int(frames[-1].dropped)}


def simulated_stream(st, spec, n_steps, out_dir) -> bytes:
    """The telemetry the design's image sends in firmware in the loop over ``n_steps`` (built into ``out_dir``)."""
    import codegen

    from ..board import firmware_loop
    from codegen.emulator import Tm4c1294
    from . import pipeline

    art = codegen.emit(st.law, out_dir, prefix=st.cfg["codegen"]["prefix"], board=spec)
    spec = pipeline.board_timing(art, spec, st=st)[0]
    kept = {}

    def make(elf):
        kept["emu"] = Tm4c1294(elf)
        return kept["emu"]

    firmware_loop.run(art, spec, st.scenario, n_steps=n_steps, emulator=make)
    return kept["emu"].uart0.received()


def _table(names, bench, sim) -> list[str]:
    lines = ["| figure | joint | bench | simulated (firmware in the loop) |", "|---|---|---|---|"]
    for key, unit in (("rms_error", "rad"), ("max_abs_error", "rad"), ("rms_torque", "N m"),
                      ("peak_torque", "N m")):
        for j, name in enumerate(names):
            s = "" if sim is None else f"{sim[key][j]:.4g}"
            lines.append(f"| {key} ({unit}) | {name} | {bench[key][j]:.4g} | {s} |")
    for key in ("saturated_share", "drivers_off_share", "frames", "dropped"):
        s = "" if sim is None else f"{sim[key]:.4g}"
        lines.append(f"| {key} | all | {bench[key]:.4g} | {s} |")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="synth-monitor", description="Decode the board's telemetry (the "
                                     "LaunchPad's virtual COM port, or a recording) into CSV and figures.")
    parser.add_argument("source", help="a serial port (e.g. /dev/ttyACM0) or a recorded stream")
    parser.add_argument("--csv", metavar="FILE", help="write one row per frame here")
    parser.add_argument("--record", metavar="FILE", help="keep the raw bytes read from a port here")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to read a port (default %(default)s)")
    parser.add_argument("--baud", type=int, help="the port's baud rate (default: the design's telemetry_baud, else "
                        f"{telemetry.DEFAULT_BAUD})")
    parser.add_argument("--design", help="the design file the image was built from: times, joint names, and the "
                        "run's figures beside the simulated run's")
    parser.add_argument("--sim-dir", metavar="DIR", help="where the simulated run builds the image (default: a "
                        "temporary folder)")
    args = parser.parse_args(argv)

    st = spec = None
    if args.design:
        from . import pipeline

        st = pipeline.prepare(args.design)
        spec, why = pipeline.board_of(st)
        if spec is None:
            print(f"synth-monitor: {args.design} has no board: {why}", file=sys.stderr)
            return 2
    try:
        if stat.S_ISCHR(os.stat(args.source).st_mode):
            from .calibrate import read_port

            baud = args.baud or (spec.telemetry_baud if spec is not None else telemetry.DEFAULT_BAUD)
            data = read_port(args.source, args.seconds, baud)
            if args.record:
                open(args.record, "wb").write(data)
        else:
            data = open(args.source, "rb").read()
    except OSError as exc:
        print(f"synth-monitor: {exc}", file=sys.stderr)
        return 2
    frames, info = telemetry.decode(data)
    print(f"{len(data)} bytes, {len(frames)} frames (skipped {info['skipped_bytes']} bytes, {info['bad_crc']} bad "
          f"CRC, {info['trailing_bytes']} bytes of a cut frame at the end)")
    if not frames:
        print("synth-monitor: no frame decoded: the board's port and baud rate? (docs/TELEMETRY.md)",
              file=sys.stderr)
        return 1
    names = list(spec.joint_names) if spec is not None else [str(j) for j in range(len(frames[0].counts))]
    if args.csv:
        frames_to_csv(frames, args.csv, joint_names=names, rate_hz=spec.rate_hz if spec is not None else None)
        print(f"wrote {args.csv}")
    last = frames[-1]
    print(f"last frame: step {last.seq}, status {last.status:#x}, fault {last.fault:#010x}, dropped {last.dropped}"
          + (" (the calibration image)" if last.calibration else ""))
    if spec is None or last.calibration:
        return 0
    import tempfile

    ref = st.scenario.reference
    plan = telemetry.plan(nq=spec.nq, has_margin=last.margin is not None, rate_hz=spec.rate_hz,
                          telemetry_hz=spec.telemetry_hz, baud=spec.telemetry_baud)
    # run on until the frame of the recording's last step has left the simulated UART (the ring and the line)
    flush = int(np.ceil(4 * plan["frame_bytes"] / plan["budget_bytes_per_s"] * spec.rate_hz)) + plan["decimation"]
    n_steps = min(last.seq + 1 + flush, st.scenario.n_steps())
    sim_frames, _ = telemetry.decode(simulated_stream(st, spec, n_steps,
                                                      args.sim_dir or tempfile.mkdtemp(prefix="synth-monitor-")))
    # the figures over the steps both runs have frames of
    common = {f.seq for f in sim_frames} & {f.seq for f in frames}
    bench = figures([f for f in frames if f.seq in common], rate_hz=spec.rate_hz, reference=ref, nq=spec.nq)
    sim = figures([f for f in sim_frames if f.seq in common], rate_hz=spec.rate_hz, reference=ref, nq=spec.nq)
    print(f"figures over the {len(common)} steps both runs sent a frame of (the simulated run: the image in the "
          "emulated TM4C1294 against the design's plant, firmware in the loop)")
    print("\n".join(_table(names, bench, sim)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
