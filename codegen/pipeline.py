"""The codegen pipeline: law -> C sources -> host .so / target ELF -> manifest.

Stages, one module each: ``spec`` (validate), ``casadi_c`` (CasADi C of
the step), ``render`` (Jinja2 wrapper and target sources), ``build``
(gcc / arm-none-eabi-gcc, symbol gate, sizes), ``manifest``.
"""

import dataclasses
import json
import os
import shutil
import tempfile
import warnings

import casadi as ca

from . import board as board_mod, build, casadi_c, manifest, render, spec as spec_mod
from .errors import CodegenError

__all__ = ["Artifacts", "emit"]

#: Bumped when the generator changes the meaning of its output.
FORMAT = "codegen/1"
#: What emit owns inside out_dir; anything else there is left alone.
_OWNED = ("c", "host", "firmware", "manifest.json")


@dataclasses.dataclass(frozen=True)
class Artifacts:
    """Result of :func:`emit`. All paths are absolute.

    Attributes
    ----------
    out_dir : str
    prefix : str
    digest : str
        ``"sha256:<hex>"``, also in every generated file's header.
    c_dir : str
        ``out_dir/c``: CasADi C, wrapper, forced include.
    header : str
        ``out_dir/c/<prefix>_controller.h``.
    host_lib : str
        ``out_dir/host/lib<prefix>.so``.
    target_elf : str or None
        ``out_dir/firmware/<prefix>.elf``; None if the target build was
        skipped (no cross compiler) or disabled.
    manifest : str
        ``out_dir/manifest.json``.
    sizes : dict
        ``{"elf": {text, data, bss}, "controller_objects": {...},
        "footprint": {...}}``; empty without a target build.
    """

    out_dir: str
    prefix: str
    digest: str
    c_dir: str
    header: str
    host_lib: str
    target_elf: object
    manifest: str
    sizes: dict


def _digest(spec, fn, board=None, cert_fn=None):
    extra = [FORMAT.encode(), ca.__version__.encode(),
             json.dumps(casadi_c.CASADI_OPTIONS, sort_keys=True).encode(),
             fn.serialize().encode(),
             (cert_fn.serialize() if cert_fn is not None else "no certificate").encode(),
             json.dumps(build.flag_sets(spec.prefix), sort_keys=True).encode()]
    extra += list(render.template_digest_parts())
    if board is not None:
        extra += list(board_mod.digest_parts(board))
    return spec_mod.digest(spec, extra)


def _write_sources(root, spec, fn, digest, board=None, cert_fn=None):
    p = spec.prefix
    c_dir = os.path.join(root, "c")
    fw_dir = os.path.join(root, "firmware")
    os.makedirs(c_dir)
    os.makedirs(fw_dir)
    casadi_c.generate(fn, c_dir)
    if cert_fn is not None:
        casadi_c.generate(cert_fn, c_dir)      # <p>_cert.{c,h}: the certificate, same printer
    ctx, sched = render.context(spec, digest, board=board)
    # the input elements the step tests before the law: those a NaN/Inf in which the law's
    # u or z_next need not show (casadi_c.nonfinite_reaching_inputs); the others show there
    reaching = casadi_c.nonfinite_reaching_inputs(fn)
    ctx = dict(ctx, x_tested=[i for i in range(spec.nx) if (0, i) not in reaching],
               r_tested=[i for i in range(spec.nr) if (1, i) not in reaching])
    render.render("f32.h.j2", ctx, os.path.join(c_dir, f"{p}_f32.h"))
    render.render("controller.h.j2", ctx, os.path.join(c_dir, f"{p}_controller.h"))
    render.render("controller.c.j2", ctx, os.path.join(c_dir, f"{p}_controller.c"))
    controller = [(f"c/{p}_law.c", True)] + ([(f"c/{p}_cert.c", True)] if cert_fn is not None else []) \
        + [(f"c/{p}_controller.c", False)]
    if board is not None:
        # the board layer is portable C, built beside the controller for the host and the target
        board_mod.write_sources(board, spec, c_dir, digest)
        controller += board_mod.source_files(board, p)
    # startup (FPU, clock), the SysTick loop, the linker script, and with a board its register-level I/O
    firmware = render.firmware_sources(ctx, root)
    return controller, firmware, sched


def _install(tmp, out_dir):
    """Move the finished build ``tmp`` into ``out_dir``.

    A new out_dir is one rename. An existing one keeps files emit does not
    own (e.g. a report written by verify); each owned entry is swapped by
    rename, the old one removed afterwards.
    """
    if not os.path.exists(out_dir):
        os.rename(tmp, out_dir)
        return
    if not os.path.isdir(out_dir):
        raise CodegenError(f"out_dir {out_dir!r} exists and is not a directory")
    trash = tempfile.mkdtemp(prefix=".codegen-old-", dir=os.path.dirname(out_dir))
    try:
        for name in _OWNED:
            dst = os.path.join(out_dir, name)
            if os.path.lexists(dst):
                os.rename(dst, os.path.join(trash, name))
            os.rename(os.path.join(tmp, name), dst)
    finally:
        shutil.rmtree(trash, ignore_errors=True)
        shutil.rmtree(tmp, ignore_errors=True)


def emit(law, out_dir, *, prefix, target=True, board=None):
    """Generate, build and check the C controller for ``law``.

    Parameters
    ----------
    law : synth.law.Law
        Read by attribute only (see :mod:`codegen.spec`).
    out_dir : str or os.PathLike
        Receives ``c/``, ``host/``, ``firmware/`` and ``manifest.json``
        (other files in it are kept). Written atomically: the build happens
        in a temporary directory next to ``out_dir`` and is renamed into
        place only when every step succeeded.
    prefix : str
        Prefix of every exported C symbol: a lowercase C identifier of at
        most 24 characters.
    target : bool
        Build the Cortex-M4F ELF too. If arm-none-eabi-gcc or its C library
        (newlib) is missing the target is skipped with a warning naming the
        package to install, before anything is compiled, and a manifest entry
        (:func:`codegen.build.target_toolchain_problem`).
    board : codegen.board.BoardSpec, optional
        The board layer of a robot design: also writes ``c/<prefix>_board.{h,c}``
        (and ``c/<prefix>_ref.{c,h}`` for a closed-form r(k)), built into the
        host library (which then exports ``<prefix>_fw_step``) and the target.
        None: no board files (the law's step only).

    Returns
    -------
    Artifacts

    Raises
    ------
    ValueError
        Invalid prefix or law (see :func:`codegen.spec.law_spec`).
    CodegenError
        A compile or link failed, or the target ELF contains double or
        heap symbols, or does not fit the TM4C129. Nothing is left behind.
    """
    spec = spec_mod.law_spec(law, prefix)
    out_dir = os.path.abspath(os.fspath(out_dir))
    parent = os.path.dirname(out_dir)
    os.makedirs(parent, exist_ok=True)
    fn = casadi_c.law_function(spec)
    cert_fn = casadi_c.certificate_function(spec)
    digest = "sha256:" + _digest(spec, fn, board, cert_fn)
    p = spec.prefix
    # the cross toolchain and its C library are looked at before anything is compiled: a missing one is named
    problem = build.target_toolchain_problem() if target else None
    if problem is not None:
        warnings.warn(problem, RuntimeWarning, stacklevel=2)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out_dir)}.tmp-", dir=parent)
    try:
        controller, firmware, sched = _write_sources(tmp, spec, fn, digest, board, cert_fn)
        host_lib = build.build_host(tmp, p, controller)
        sizes, target_state, elf = {}, None, None
        if not target:
            target_state = "disabled: emit(target=False)"
        elif problem is not None:
            target_state = problem
        else:
            tb = build.build_target(tmp, p, controller, firmware)
            elf = tb["elf"]
            build.gate_symbols(elf, tmp)
            measured = build.size_berkeley([elf] + tb["controller_objects"], tmp)
            objs = {os.path.basename(o): measured[o] for o in tb["controller_objects"]}
            total = {k: sum(v[k] for v in objs.values()) for k in ("text", "data", "bss")}
            sizes = dict(elf=measured[elf],
                         controller_objects=dict(objs, total=total),
                         footprint=manifest.footprint(measured[elf], render.STACK_BYTES))
            if not sizes["footprint"]["fits"]:
                raise CodegenError(f"{elf} does not fit the TM4C129: "
                                   f"{sizes['footprint']}")
            target_state = "built"
        data = dict(
            format=FORMAT, prefix=p, law=spec.name, digest=digest,
            nx=spec.nx, nr=spec.nr, nz=spec.nz, nu=spec.nu,
            period=spec.period, systick=dict(sched, cpu_hz=render.CPU_HZ),
            casadi=dict(version=ca.__version__, options=casadi_c.CASADI_OPTIONS),
            flags=build.flag_sets(p),
            compilers=dict(host=build.tool_version(build.HOST_CC),
                           target=build.tool_version(build.TARGET_CC)
                           if target_state == "built" else None),
            target=target_state,
            wrapper=spec_mod.wrapper_manifest(spec),
            certificate=spec_mod.certificate_manifest(spec),
            host_lib=host_lib, target_elf=elf, sizes=sizes,
            board=manifest.board_entry(board, prefix=p),
            notes=list(spec.notes))
        manifest.write(tmp, data)
        _install(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    c_dir = os.path.join(out_dir, "c")
    return Artifacts(
        out_dir=out_dir, prefix=p, digest=digest, c_dir=c_dir,
        header=os.path.join(c_dir, f"{p}_controller.h"),
        host_lib=os.path.join(out_dir, host_lib),
        target_elf=os.path.join(out_dir, elf) if elf else None,
        manifest=os.path.join(out_dir, "manifest.json"), sizes=sizes)
