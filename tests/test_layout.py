"""The layout holds the architecture: one-way imports, no simulation or plots in synth, scenarios only wire.

These read the sources (import statements and calls), so a violation fails
here before it spreads: DESIGN.md's "nothing flows backwards".
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: stage -> the stages it may import (plants -> synth -> codegen -> verify)
MAY_IMPORT = {"plants": {"plants"}, "synth": {"plants", "synth"}, "codegen": {"codegen"},
              "verify": {"plants", "synth", "codegen", "verify"}}


def _modules(package):
    return sorted((ROOT / package).rglob("*.py"))


def _imports(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


@pytest.mark.parametrize("package", sorted(MAY_IMPORT))
def test_stages_import_only_earlier_stages(package):
    bad = []
    for f in _modules(package):
        for name in _imports(f):
            top = name.split(".")[0]
            if top in MAY_IMPORT and top not in MAY_IMPORT[package]:
                bad.append(f"{f.relative_to(ROOT)} imports {name}")
    assert not bad, bad


def test_synth_has_no_plots_and_no_simulators():
    bad = [f"{f.relative_to(ROOT)} imports {n}" for f in _modules("synth") for n in _imports(f)
           if n.split(".")[0] == "matplotlib" or n.startswith("verify")]
    bad += [f"{f.relative_to(ROOT)} defines {n.name}" for f in _modules("synth")
            for n in ast.walk(ast.parse(f.read_text(encoding="utf-8")))
            if isinstance(n, ast.FunctionDef) and n.name.startswith(("simulate", "plot"))]
    assert not bad, bad


def test_law_modules_hold_no_paper_tables():
    """Printed numbers of a paper live in verify/scenarios (module-level PAPER_* constants are not in synth)."""
    bad = [f"{f.relative_to(ROOT)}: {t.id}" for f in _modules("synth")
           for n in ast.parse(f.read_text(encoding="utf-8")).body if isinstance(n, ast.Assign)
           for t in n.targets if isinstance(t, ast.Name) and t.id.startswith(("PAPER_", "SECTION"))]
    assert not bad, bad


def test_scenarios_never_design_a_law():
    bad = []
    for f in _modules("verify/scenarios"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr in ("design", "family", "law") \
                    and not (isinstance(node.func.value, ast.Name) and node.func.value.id in ("self", "np")):
                bad.append(f"{f.relative_to(ROOT)}:{node.lineno} calls .{node.func.attr}(...)")
    assert not bad, bad


# ---------------------------------------------------------------------------------------------------
# the import graph of the whole code: modules of plants, synth, codegen and verify, with the imports
# made inside functions too (a lazy import is still a dependency)

PACKAGES = ("plants", "synth", "codegen", "verify")


def _module_files():
    """``{dotted module name: path}``; a package is its ``__init__``."""
    out = {}
    for package in PACKAGES:
        for f in _modules(package):
            parts = f.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _targets(path, name, mods):
    """The modules of ``mods`` that a module's import statements load (the named ones, not their parents)."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                package = name.split(".") if is_package else name.split(".")[:-1]
                base = package[:len(package) - (node.level - 1)] + ([node.module] if node.module else [])
                base = ".".join(base)
            else:
                base = node.module or ""
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in mods:
                    yield sub
                elif base in mods:
                    yield base
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name in mods:
                    yield a.name


def import_graph():
    """``{module: set of modules it imports}`` over the four packages."""
    mods = _module_files()
    return {m: {t for t in _targets(f, m, mods) if t != m} for m, f in mods.items()}


def _circles(graph):
    """The strongly connected components of more than one module (Tarjan's algorithm, iteratively)."""
    index, low, on_stack, stack, out, counter = {}, {}, set(), [], [], [0]
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_the_import_graph_has_no_circle():
    """No set of modules imports itself round a loop, anywhere in the code: no exception list."""
    assert _circles(import_graph()) == []


def test_the_circle_finder_finds_a_circle():
    """The finder above is not vacuous: a three-module loop and a two-module one are found, a chain is not."""
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"e"}, "e": {"d", "a"}, "f": {"a"}}
    assert sorted(_circles(g)) == [["a", "b", "c"], ["d", "e"]]
    assert _circles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


#: verify's jobs, each with the jobs it may import (docs/ARCHITECTURE.md draws the same order): the driver
#: may use every job, judging may use the loops, the loops use none of the others
JOBS = ("loops", "checks", "scenarios", "board", "campaigns", "reporting", "driver")
MAY_USE = {job: set(JOBS[:i]) for i, job in enumerate(JOBS)}
MAY_USE["sweeps"] = set(JOBS)  # whole builds run for figures: above the driver
MAY_USE["attack"] = set(JOBS)
#: verify's top-level modules besides __init__: each a shim a user-facing path needs (docs/ARCHITECTURE.md)
TOP_MODULES = {"verify.pipeline"}


def test_verify_holds_only_its_jobs_and_the_named_shims():
    """verify's top level: the job subpackages and at most three small modules (``__init__`` and the shims)."""
    top = ROOT / "verify"
    packages = {p.name for p in top.iterdir() if (p / "__init__.py").exists()}
    modules = {f"verify.{p.stem}" for p in top.glob("*.py") if p.name != "__init__.py"}
    assert packages == set(MAY_USE)
    assert modules == TOP_MODULES
    assert len(modules) + 1 <= 3
    for m in modules:
        assert len((top / f"{m.split('.')[-1]}.py").read_text().splitlines()) <= 10, m


def test_verify_jobs_import_one_way():
    """Each job of verify imports only its own modules and the jobs below it; none imports a shim."""
    graph = import_graph()
    bad = []
    for m, deps in sorted(graph.items()):
        parts = m.split(".")
        if parts[0] != "verify" or len(parts) < 2 or m in TOP_MODULES:
            continue
        job = parts[1]
        for d in sorted(deps):
            dp = d.split(".")
            if dp[0] != "verify" or len(dp) < 2:
                continue
            if d in TOP_MODULES or (dp[1] != job and dp[1] not in MAY_USE[job]):
                bad.append(f"{m} ({job}) imports {d}")
    assert not bad, bad


def test_the_one_way_rule_is_not_vacuous():
    """The loops import nothing above them, and the driver does use the others: the rule has edges to hold."""
    graph = import_graph()
    loops = {d.split(".")[1] for m, ds in graph.items() if m.startswith("verify.loops.") for d in ds
             if d.startswith("verify.")}
    assert loops == {"loops"}
    driver = {d.split(".")[1] for m, ds in graph.items() if m.startswith("verify.driver.") for d in ds
              if d.startswith("verify.")}
    assert driver >= {"loops", "checks", "scenarios", "board", "campaigns", "reporting"}


def test_every_subpackage_says_its_job_first():
    """Each ``__init__.py`` opens with a docstring whose first line is one sentence on its job."""
    bad = []
    for package in PACKAGES:
        for f in sorted((ROOT / package).rglob("__init__.py")):
            doc = ast.get_docstring(ast.parse(f.read_text(encoding="utf-8")))
            first = (doc or "").splitlines()[0] if doc else ""
            if not first.endswith(".") or first.count(". ") > 0:
                bad.append(f"{f.relative_to(ROOT)}: {first!r}")
    assert not bad, bad


# ---------------------------------------------------------------------------------------------------
# docs/ARCHITECTURE.md against the tree

ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"


def _section(title):
    text = ARCHITECTURE.read_text(encoding="utf-8")
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def test_the_architecture_page_has_a_row_for_every_subpackage_and_no_other():
    """Every package and folder of code (``__init__.py``, or the templates) has its row; every row is a real folder."""
    rows = set(re.findall(r"^\| `([\w/]+/)` \|", _section("Packages"), flags=re.M))
    tree = {f"{p.parent.relative_to(ROOT).as_posix()}/" for package in PACKAGES
            for p in (ROOT / package).rglob("__init__.py")}
    tree.add("codegen/templates/")
    assert rows == tree, (sorted(tree - rows), sorted(rows - tree))


def test_the_architecture_page_states_the_import_order_the_test_holds():
    order = re.search(r"^(loops → .*)$", _section("Which imports which"), flags=re.M).group(1)
    assert [j.strip() for j in re.split(r"→|,", order)] == list(JOBS) + ["sweeps", "attack"]
    assert set(MAY_USE) == set(JOBS) | {"sweeps", "attack"}


def test_the_architecture_page_names_every_shim():
    shims = set(re.findall(r"`verify/(\w+)\.py`", _section("Which imports which")))
    assert {f"verify.{s}" for s in shims} == TOP_MODULES


def test_the_architecture_page_where_to_add_names_real_places():
    """Each file or folder named in "Where to add" exists (a pattern with <...> must have its folder)."""
    missing = []
    for path in re.findall(r"`((?:synth|plants|codegen|verify|tests|docs)/[\w/<>.-]+)`", _section("Where to add")):
        p = ROOT / (path.split("<")[0].rsplit("/", 1)[0] if "<" in path else path)
        if not p.exists():
            missing.append(path)
    assert not missing, missing
