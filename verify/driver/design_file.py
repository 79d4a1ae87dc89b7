"""Design files: read, validate, and expand their variants.

A design file (``designs/<name>.toml``) declares one experiment::

    title = "..."
    compare_with = "other_design"      # optional: a design file in the same folder (or a list), run in this scenario
    [plant]      robot = "arm2" | urdf = "path.urdf";  [plant.options]
    [reference]  kind = "circle", ...                   # optional: r(t), synth.references.KINDS
    [law]        family = "...", rate_hz = 1000.0;      [law.options]
    [scenario]   kind = "...", ...                      # verify.scenarios.SCENARIOS
    [codegen]    prefix = "...", target = true
    [board]      sensors, drivers, estimator, pins (verify.board.table)        # optional: the rig
    [board.requirements]  what the board's gates judge by (verify.checks.requirements)  # optional
    [tune]       what synth-build --tune searches (verify.driver.tune)          # optional
    [campaign]   runs, spreads, noise, seed (verify.campaigns.campaign)             # optional: drawn plants
    [[variants]] name = "...", paper = {...}, law.options = {...}   # rows of a paper's table
    [variant_grid] name = "...", "law.options.n_preview" = [1, 10]  # optional grid over the rows

Every structural problem is a :class:`DesignFileError` (a ``ValueError``)
whose message names the file, the table and the key, and what is allowed.
The values of the option tables are checked later, by the schema of the
family, reference kind or experiment they go to (:mod:`synth.options`).
"""

from __future__ import annotations

import copy
import itertools
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from plants import perturbation
from synth.options import RATE_HZ, OptionError


class DesignFileError(ValueError):
    """A design file is unreadable or malformed (the message names file, table, key)."""


#: allowed keys of each table of a design file (the option tables are open: their schemas check them)
KEYS = {
    "": ("title", "compare_with", "plant", "reference", "law", "scenario", "codegen", "board", "campaign",
         "variants", "variant_grid", "tune"),
    "plant": ("robot", "urdf", "options"),
    "law": ("family", "rate_hz", "options"),
    "codegen": ("prefix", "target"),
}
#: tables a variant may override
VARIANT_TABLES = ("plant", "reference", "law", "scenario")
#: a C identifier prefix for every generated symbol (lower case, as the generated files' names)
PREFIX_RE = re.compile(r"^[a-z][a-z0-9_]{0,15}$")


@dataclass(frozen=True)
class Variant:
    """One variant of a design: its name, the grid point, the paper's figures and the merged config.

    Attributes
    ----------
    name : str
    grid : dict
        ``{"law.options.n_preview": 10, ...}`` of the grid point ({} without a grid).
    paper : dict
        The paper's printed figures for this row ({} if none).
    cfg : dict
        The design's configuration with the variant's overrides merged in.
    in_grid : bool
        A point of a grid search (a grid point without a design is recorded,
        not an error); False for the rows at the design's own settings.
    """

    name: str
    grid: dict
    paper: dict
    cfg: dict
    in_grid: bool


def _where(path, table):
    return f"{path}: [{table}]" if table else f"{path}:"


def _check_keys(table: dict, name: str, path) -> None:
    unknown = sorted(set(table) - set(KEYS[name]))
    if unknown:
        where = f"[{name}]" if name else "the top level"
        raise DesignFileError(f"{path}: unknown key(s) {unknown} in {where}; allowed: {sorted(KEYS[name])}")


def _need_table(cfg: dict, name: str, path, required: bool = True) -> dict:
    if name not in cfg:
        if required:
            raise DesignFileError(f"{path}: missing table [{name}]")
        return {}
    if not isinstance(cfg[name], dict):
        raise DesignFileError(f"{path}: {name} must be a table [{name}], got {type(cfg[name]).__name__}")
    return cfg[name]


def _need_str(table: dict, key: str, where: str) -> str:
    if key not in table:
        raise DesignFileError(f"{where} needs {key}")
    v = table[key]
    if not isinstance(v, str) or not v:
        raise DesignFileError(f"{where} {key} must be a non-empty string, got {v!r}")
    return v


def read(path) -> dict:
    """Parse a design file (UTF-8 TOML) into a dict.

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    DesignFileError
        Not UTF-8, or not valid TOML (with the parser's line and column).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"design file not found: {path}")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DesignFileError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8") from None
    try:
        cfg = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignFileError(f"{path}: malformed TOML ({exc})") from None
    # the perturbation test moves every float by a few ulps (plants.perturbation; identity otherwise)
    return perturbation.current().move_tree(cfg, path.stem)


def validate(cfg: dict, path) -> dict:
    """Check the structure of a design's configuration; returns it unchanged.

    Raises
    ------
    DesignFileError
        Missing or unknown tables/keys, wrong types, a bad rate or prefix.
    """
    _check_keys(cfg, "", path)
    if "title" in cfg and not isinstance(cfg["title"], str):
        raise DesignFileError(f"{path}: title must be a string")
    if "compare_with" in cfg:
        cw = cfg["compare_with"]
        if isinstance(cw, list):  # several designs: the first is `compared`, the rest `compared.others`
            if not cw or not all(isinstance(c, str) and c for c in cw) or len(set(cw)) != len(cw):
                raise DesignFileError(f"{path}: compare_with must be a design name or a list of distinct design "
                                  f"names, got {cw!r}")
        else:
            _need_str(cfg, "compare_with", f"{path}:")
    plant = _need_table(cfg, "plant", path)
    _check_keys(plant, "plant", path)
    if ("robot" in plant) == ("urdf" in plant):
        raise DesignFileError(f"{path}: [plant] needs exactly one of robot = \"<name>\" or urdf = \"<path>\"")
    _need_str(plant, "robot" if "robot" in plant else "urdf", _where(path, "plant"))
    if "options" in plant and not isinstance(plant["options"], dict):
        raise DesignFileError(f"{path}: [plant.options] must be a table")
    law = _need_table(cfg, "law", path)
    _check_keys(law, "law", path)
    _need_str(law, "family", _where(path, "law"))
    if "rate_hz" not in law:
        raise DesignFileError(f"{path}: [law] needs rate_hz (the loop rate in Hz)")
    try:
        RATE_HZ.check(law["rate_hz"])
    except OptionError as exc:
        raise DesignFileError(f"{path}: [law] {exc}") from None
    if "options" in law and not isinstance(law["options"], dict):
        raise DesignFileError(f"{path}: [law.options] must be a table")
    scen = _need_table(cfg, "scenario", path)
    _need_str(scen, "kind", _where(path, "scenario"))
    if "reference" in cfg:
        _need_str(_need_table(cfg, "reference", path), "kind", _where(path, "reference"))
    _need_table(cfg, "board", path, required=False)  # its keys: verify.board.table.BOARD_OPTIONS
    _need_table(cfg, "campaign", path, required=False)  # its keys: verify.campaigns.campaign.OPTIONS
    cg = _need_table(cfg, "codegen", path)
    _check_keys(cg, "codegen", path)
    prefix = _need_str(cg, "prefix", _where(path, "codegen"))
    if not PREFIX_RE.match(prefix):
        raise DesignFileError(f"{path}: [codegen] prefix = {prefix!r}: must be a C identifier of 1-16 lower-case "
                              "letters, digits or _, starting with a letter (it prefixes every generated symbol)")
    if "target" in cg and not isinstance(cg["target"], bool):
        raise DesignFileError(f"{path}: [codegen] target = {cg['target']!r}: must be true or false (not a string)")
    _validate_variants(cfg, path)
    return cfg


def _validate_variants(cfg: dict, path) -> None:
    rows = cfg.get("variants", [])
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise DesignFileError(f"{path}: variants must be an array of tables [[variants]]")
    names = []
    for i, row in enumerate(rows):
        where = f"{path}: [[variants]] #{i + 1}"
        names.append(_need_str(row, "name", where))
        unknown = sorted(set(row) - {"name", "paper", *VARIANT_TABLES})
        if unknown:
            raise DesignFileError(f"{where}: unknown key(s) {unknown}; allowed: name, paper, "
                                  f"{', '.join(VARIANT_TABLES)} (overrides of those tables)")
        for k in ("paper", *VARIANT_TABLES):
            if k in row and not isinstance(row[k], dict):
                raise DesignFileError(f"{where}: {k} must be a table")
    if len(set(names)) != len(names):
        raise DesignFileError(f"{path}: [[variants]] names must be unique, got {names}")
    grid = cfg.get("variant_grid")
    if grid is None:
        return
    if not isinstance(grid, dict):
        raise DesignFileError(f"{path}: variant_grid must be a table [variant_grid]")
    _need_str(grid, "name", f"{path}: [variant_grid]")
    axes = {k: v for k, v in grid.items() if k != "name"}
    if not axes:
        raise DesignFileError(f"{path}: [variant_grid] needs at least one \"table.key\" = [values] axis")
    for key, values in axes.items():
        parts = key.split(".")
        if parts[0] not in VARIANT_TABLES or len(parts) < 2:
            raise DesignFileError(f"{path}: [variant_grid] key {key!r} must be a dotted path into one of "
                                  f"{', '.join(VARIANT_TABLES)} (e.g. \"law.options.R\")")
        if not isinstance(values, list) or not values:
            raise DesignFileError(f"{path}: [variant_grid] {key!r} must be a non-empty list of values")


def load(path) -> dict:
    """Read and validate a design file (:func:`read` then :func:`validate`)."""
    return validate(read(path), path)


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` with ``override`` merged in, tables recursively (neither input is changed)."""
    out = copy.deepcopy(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _set_dotted(cfg: dict, dotted: str, value) -> dict:
    keys = dotted.split(".")
    override = value
    for k in reversed(keys):
        override = {k: override}
    return deep_merge(cfg, override)


def variants(cfg: dict, path) -> list:
    """The variants a design file declares, each with its merged configuration.

    Every ``[[variants]]`` row is built at the design's own settings and,
    when there is a ``[variant_grid]``, at every point of the grid (its
    rows then have a non-empty ``grid``); without rows the grid varies the
    design itself. Returns [] when the file declares neither.
    """
    rows = cfg.get("variants", [])
    grid = cfg.get("variant_grid")
    if not rows and grid is None:
        return []
    base = {k: v for k, v in cfg.items() if k not in ("variants", "variant_grid", "compare_with")}
    if not rows:
        rows = [{"name": "design"}]
    points = [{}]  # the design's own settings
    if grid is not None:
        axes = {k: v for k, v in grid.items() if k != "name"}
        points += [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())]
    out = []
    for row in rows:
        merged = deep_merge(base, {k: row[k] for k in VARIANT_TABLES if k in row})
        for point in points:
            c = merged
            for key, value in point.items():
                c = _set_dotted(c, key, value)
            validate(c, f"{path} (variant {row['name']!r}{', grid ' + str(point) if point else ''})")
            out.append(Variant(name=row["name"], grid=point, paper=dict(row.get("paper", {})), cfg=c,
                               in_grid=bool(point)))
    return out
