"""``make campaign``: every design's full robustness campaign, built, run on Dask and installed under build/campaigns.

The campaign itself (drawn plants, runs, statement) is :mod:`verify.campaigns.campaign`;
this drives it over design files as a build does: the law and its host library
from :mod:`verify.driver.stages`, the report from :mod:`verify.reporting.report`,
the folder installed only when the campaign's checks passed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from ..campaigns.campaign import close_client, local_client, stage

def _install_dir(tmp: Path, final: Path) -> None:
    old = final.with_name(f".{final.name}.old.{os.getpid()}")
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


def full_campaign(design_path, out_root, *, client, runs: int | None = None, with_plots: bool = True,
                  command: str = "python -m verify.driver.full_campaign") -> Path:
    """Build a design's law and host library, run its full campaign, install ``out_root/<name>/``.

    The folder holds ``metrics.json`` (``{"design", "campaign", "checks"}``), ``campaign_runs.json``
    (every run's figures), ``report.md`` and the plots; it replaces the previous one only when the
    campaign's checks passed (:class:`verify.driver.stages.VerificationFailed` otherwise).
    """
    import codegen

    from .stages import VerificationFailed, _json_safe, board_of, prepare, timed_board
    from ..reporting.report import campaign_lines, checks_lines, plot_campaign, scope_lines, verification_scope

    st = prepare(design_path)
    if "campaign" not in st.cfg:
        raise ValueError(f"{design_path}: no [campaign] table")
    spec, _ = board_of(st)
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{st.name}.{os.getpid()}.", dir=out_root))
    try:
        # the image is built for its cycle count: the drawn plants see the torque at the board's latency
        art = codegen.emit(st.law, tmp / "code", prefix=st.cfg["codegen"]["prefix"], target=spec is not None,
                           board=spec)
        if spec is not None:
            emit = lambda s: codegen.emit(st.law, tmp / "code", prefix=st.cfg["codegen"]["prefix"],  # noqa: E731
                                          target=True, board=s)
            art, spec = timed_board(st, art, spec, emit=emit)[:2]
        out = stage(st, art, spec, short=False, client=client, runs=runs)
        failed = [c for c in out.checks if not c.passed]
        scope = verification_scope(command=command, run_s=None, design_run_s=None, campaign=out.metrics,
                                   full_campaign_run_s=st.cfg["campaign"].get("duration") or st.scenario.duration,
                                   firmware_loop=None)
        metrics = _json_safe({"design": st.name, "campaign": out.metrics, "scope": scope,
                              "checks": [c.as_dict() for c in out.checks]})
        if failed:
            raise VerificationFailed(st.name, failed)
        plots = []
        if with_plots:
            nominal = None
            if spec is not None:  # the model's plant in the measured loop over a run's length, beside the worst
                from dataclasses import replace

                from codegen.board import HostBoard

                from ..loops.closed_loop import simulate
                from ..loops.controllers import FirmwareController

                law = st.law
                hb = HostBoard(art.host_lib, art.prefix, spec, nx=law.nx, nr=law.nr, nz=law.nz)
                sc = replace(st.scenario, duration=out.metrics["duration_s"])
                nominal = simulate(sc, FirmwareController(hb))
            plots = plot_campaign(out.results, out.worst, nominal, tmp, output_names=st.scenario.output_names,
                                  title=st.name, stable_error=out.metrics.get("stable_error"))
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
        (tmp / "campaign_runs.json").write_text(json.dumps(_json_safe(out.results), indent=1) + "\n")
        lines = [f"# {st.name}: full robustness campaign", "", f"{st.cfg.get('title', st.name)}.", ""]
        lines += scope_lines(metrics["scope"])
        lines += checks_lines(metrics["checks"]) + campaign_lines(metrics["campaign"])
        lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
        (tmp / "report.md").write_text("\n".join(lines), encoding="utf-8")
        shutil.rmtree(tmp / "code")  # the campaign's own build of the design: the design's build is make synth's
        _install_dir(tmp, out_root / st.name)
        return out_root / st.name
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m verify.driver.full_campaign",
                                     description="Every design's full robustness campaign on Dask (make campaign).")
    parser.add_argument("designs", nargs="+", type=Path, help="design TOML files")
    parser.add_argument("--out", type=Path, default=Path("build") / "campaigns",
                        help="output root (default: build/campaigns)")
    parser.add_argument("--scheduler", default=None,
                        help="address of a running Dask scheduler (tcp://host:8786); default: the design file's "
                             "[campaign] scheduler, else a local cluster on this machine's cores")
    parser.add_argument("--workers", type=int, default=None, help="workers of the local cluster (default: the cores)")
    parser.add_argument("--runs", type=int, default=None, help="runs per design (default: the [campaign] table's)")
    parser.add_argument("--no-plots", dest="plots", action="store_false", help="draw no plots")
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.runs is not None and args.runs < 1:
        parser.error("--runs must be at least 1")
    if args.scheduler is not None and "://" not in args.scheduler:
        parser.error(f"--scheduler must be a Dask scheduler address such as tcp://host:8786, got {args.scheduler!r}")
    import shlex

    from distributed import Client

    from . import design_file

    command = "python -m verify.driver.full_campaign " + shlex.join(map(str, sys.argv[1:] if argv is None else argv))

    clients: dict = {}

    def client_for(design: Path):
        address = args.scheduler or design_file.read(design).get("campaign", {}).get("scheduler")
        key = address or "local"
        if key not in clients:
            clients[key] = Client(address) if address else local_client(workers=args.workers)
        return clients[key]

    failures = []
    try:
        for d in args.designs:
            if "campaign" not in design_file.read(d):
                print(f"== {d}: no [campaign] table, skipped", flush=True)
                continue
            t0 = time.perf_counter()
            try:
                out = full_campaign(d, args.out, client=client_for(d), runs=args.runs, with_plots=args.plots,
                                    command=command)
            except Exception as exc:  # report every design, then fail
                failures.append(str(d))
                print(f"== {d}\nFAILED {d}: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                continue
            m = json.loads((out / "metrics.json").read_text())["campaign"]
            print(f"== {d}\n   -> {out}/report.md in {time.perf_counter() - t0:.1f} s: {m['statement']}; "
                  f"{m['runs_per_second_per_core']:.3g} runs/s per core", flush=True)
    finally:
        for key, c in clients.items():
            if key == "local":
                close_client(c)
            else:
                c.close()
    if failures:
        print(f"{len(failures)} design(s) failed: {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    # run as verify.driver.full_campaign, not __main__: the tasks sent to the workers name their function by module
    from verify.driver.full_campaign import main as _main

    sys.exit(_main())
