"""``make fil``: every robot design's image in the loop over its whole duration (``make synth`` runs 0.5 s of it).

The run and its gate are :mod:`verify.board.firmware_loop`; this builds each
design's image as a build does (:mod:`verify.driver.stages`) and runs the gate
over the design's full duration.
"""

from __future__ import annotations

from ..board.firmware_loop import gate


def main(argv=None) -> int:
    """``make fil``: every robot design's image in the loop over its whole duration."""
    import argparse
    import sys
    import tempfile
    from pathlib import Path

    import codegen

    from . import stages

    parser = argparse.ArgumentParser(prog="python -m verify.driver.full_fil", description=main.__doc__)
    parser.add_argument("designs", nargs="+", type=Path)
    parser.add_argument("--duration", type=float, default=None, help="seconds (default: each design's own)")
    args = parser.parse_args(argv)
    failed = []
    for path in args.designs:
        st = stages.prepare(path)
        spec, why = stages.board_of(st)
        if spec is None:
            print(f"== {path}: no board ({why})", flush=True)
            continue
        with tempfile.TemporaryDirectory() as tmp:
            art = codegen.emit(st.law, tmp, prefix=st.cfg["codegen"]["prefix"],
                               target=st.cfg["codegen"].get("target", True), board=spec)
            emit = lambda s: codegen.emit(st.law, tmp, prefix=st.cfg["codegen"]["prefix"],  # noqa: E731
                                          target=st.cfg["codegen"].get("target", True), board=s)
            art, spec = stages.timed_board(st, art, spec, emit=emit)[:2]  # the latency the image writes its duty at
            m, checks, _ = gate(st, art, spec, window_s=args.duration)
        if isinstance(m, str):
            print(f"== {path}: {m}", flush=True)
            failed.append(str(path))
            continue
        print(f"== {path}: {'pass' if m['pass'] else 'FAIL'}: {checks[0].figures}; "
              f"{m['emulation_us_per_step']:.0f} us of emulation per period ({m['emulation_s']:.1f} s)", flush=True)
        if not m["pass"]:
            failed.append(str(path))
    if failed:
        print(f"{len(failed)} design(s) failed firmware in the loop: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
