"""Stage 4: manifest.json -- what was built, from what, how big.

The manifest is written last, from the finished build tree. Its ``files``
map holds the sha256 of every file except itself.
"""

import json
import os

from .render import sha256_file

__all__ = ["FLASH_BYTES", "SRAM_BYTES", "board_entry", "footprint", "file_hashes", "write"]

#: TM4C129 (TM4C1294NCPDT) memories.
FLASH_BYTES = 1024 * 1024
SRAM_BYTES = 256 * 1024


def footprint(elf_size, stack_bytes):
    """Check an ELF's Berkeley sizes against the TM4C129 memories.

    Parameters
    ----------
    elf_size : dict
        ``{"text", "data", "bss"}`` of the linked ELF; ``bss`` includes
        the linker script's stack reserve.
    stack_bytes : int
        The stack reserve inside ``bss``.

    Returns
    -------
    dict
        Flash = text + data (initializers live in flash), SRAM = data +
        bss, each with its limit and percentage, and ``fits``.
    """
    flash = elf_size["text"] + elf_size["data"]
    sram = elf_size["data"] + elf_size["bss"]
    return dict(
        device="TM4C129 (Cortex-M4F, 120 MHz)",
        flash_bytes=flash, flash_limit=FLASH_BYTES,
        flash_used_pct=round(100.0 * flash / FLASH_BYTES, 3),
        sram_bytes=sram, sram_limit=SRAM_BYTES,
        sram_used_pct=round(100.0 * sram / SRAM_BYTES, 3),
        stack_reserve_bytes=stack_bytes,
        fits=flash <= FLASH_BYTES and sram <= SRAM_BYTES)


def board_entry(board, *, prefix: str):
    """The manifest's ``board``: the board layer's pins, calibration, PWM, estimator and r(k), or None.

    Parameters
    ----------
    board : codegen.board.BoardSpec or None
    prefix : str
        The design's prefix: a board's observer is the wrapper ``observer_wrapper.prefix``
        (``<prefix>_obs``) in the same library, with its sizes.
    """
    if board is None:
        return None
    out = board.summary()
    out["reference_table_bytes"] = board.reference.table_bytes  # flash of r(k), for the budget
    if board.observer is not None:
        from .board import observer_prefix

        o = board.observer
        out["observer_wrapper"] = {"prefix": observer_prefix(prefix), "nx": o.nx, "nr": o.nr, "nz": o.nz,
                                   "nu": o.nu}
    return out


def file_hashes(root, skip=("manifest.json",)):
    """``{relative path: sha256}`` of every file under ``root``, sorted."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            path = os.path.join(dirpath, name)
            rel = os.path.relpath(path, root).replace(os.sep, "/")
            if rel not in skip:
                out[rel] = sha256_file(path)
    return dict(sorted(out.items()))


def write(root, data):
    """Write ``data`` (plus the file hashes) as ``root/manifest.json``.

    Returns
    -------
    str
        Path of the manifest.
    """
    data = dict(data, files=file_hashes(root))
    path = os.path.join(root, "manifest.json")
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        json.dump(data, fh, indent=2, sort_keys=False)
        fh.write("\n")
    return path
