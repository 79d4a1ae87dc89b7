"""TOML out: a design-file configuration written back as a design file (the standard library reads TOML only)."""

from __future__ import annotations

import json
import math

__all__ = ["toml_value", "to_toml"]


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isfinite(v):
            return repr(v)
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def to_toml(cfg: dict, *, header: str = "") -> str:
    """A design-file configuration as TOML: scalars first, then tables, arrays of tables as ``[[name]]``."""
    out = [f"# {line}" for line in header.splitlines()] + ([""] if header else [])

    def emit(table: dict, path: list):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) and not _is_table_array(v)}
        for k, v in scalars.items():
            out.append(f"{_toml_key(k)} = {toml_value(v)}")
        for k, v in table.items():
            if isinstance(v, dict):
                out.extend(["", "[" + ".".join(_toml_key(p) for p in path + [k]) + "]"])
                emit(v, path + [k])
            elif _is_table_array(v):
                for row in v:
                    out.extend(["", "[[" + ".".join(_toml_key(p) for p in path + [k]) + "]]"])
                    emit(row, path + [k])

    emit(cfg, [])
    return "\n".join(out) + "\n"


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
