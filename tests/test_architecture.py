"""The package's architecture, read from the source with ``ast`` (no imports run).

* The intra-package import graph has no cycle: every ``import`` of one of the package's
  own modules counts, at module level or inside a function, relative or absolute.
* No module loads one of the package's own modules by name at run time
  (``importlib.import_module`` / ``__import__``): those imports hide from the graph, and a
  failing one is easy to swallow.
* Notebooks and benchmarks use only the public API (no ``glideslope_jax._private`` module).
* Plotting stays in the plotting modules: no other module imports matplotlib (the core runs
  without it), none uses pyplot, and nothing switches matplotlib's backend
  (``matplotlib.use``), which would disturb a notebook's or a user's own plotting.
"""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "glideslope_jax"
PKG_DIR = ROOT / PACKAGE


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    mods = {}
    for path in sorted(PKG_DIR.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def _resolve(name: str, mods: dict[str, Path]) -> str | None:
    """The package module a dotted name refers to (a module, or a name inside one)."""
    while name:
        if name in mods:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str, path: Path, mods: dict[str, Path]) -> list[tuple[str, int]]:
    """(imported package module, line) for every import in the file, at any depth."""
    is_pkg = path.name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = _resolve(alias.name, mods)
                if target:
                    found.append((target, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - (node.level - 1)]
                prefix = ".".join(anchor + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            if not (prefix == PACKAGE or prefix.startswith(PACKAGE + ".")):
                continue
            for alias in node.names:
                # ``from pkg import _mod`` imports the module ``pkg._mod``; ``from pkg._mod
                # import name`` imports ``pkg._mod``.
                target = _resolve(f"{prefix}.{alias.name}", mods) or _resolve(prefix, mods)
                if target:
                    found.append((target, node.lineno))
    return found


def _graph() -> dict[str, dict[str, int]]:
    mods = _modules()
    graph = {}
    for module, path in mods.items():
        edges = {}
        for target, line in _imports(module, path, mods):
            if target != module:
                edges.setdefault(target, line)
        graph[module] = edges
    return graph


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle per strongly connected component with more than one module (Tarjan)."""
    index, low, on_stack, stack, comps = {}, {}, set(), [], []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(set(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)

    cycles = []
    for comp in sorted(comps, key=min):
        start = min(comp)
        # Shortest path back to ``start`` inside the component (breadth first).
        prev, frontier = {start: None}, [start]
        while frontier and start not in [w for v in frontier for w in graph[v]]:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w in comp and w not in prev:
                        prev[w] = v
                        nxt.append(w)
            frontier = nxt
        last = next(v for v in frontier if start in graph[v])
        path = [last]
        while prev[path[-1]] is not None:
            path.append(prev[path[-1]])
        cycles.append(list(reversed(path)) + [start])
    return cycles


def _describe(cycle: list[str], graph: dict[str, dict[str, int]]) -> str:
    hops = [f"{a} (line {graph[a][b]}) -> {b}" for a, b in zip(cycle, cycle[1:])]
    return "\n    ".join(hops)


def test_the_graph_sees_the_package():
    graph = _graph()
    assert f"{PACKAGE}._cw" in graph and f"{PACKAGE}._pipeline" in graph[PACKAGE]


def test_no_import_cycles():
    graph = _graph()
    cycles = _cycles(graph)
    assert not cycles, "import cycles in the package:\n  " + "\n  ".join(
        "cycle:\n    " + _describe(c, graph) for c in cycles
    )


def _dynamic_imports(path: Path) -> list[str]:
    """Calls of ``importlib.import_module`` / ``__import__`` / ``importlib.__import__``
    whose first argument names (or may name) one of the package's own modules."""
    bad = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
        if name not in ("import_module", "__import__"):
            continue
        arg = node.args[0] if node.args else None
        literal = arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else None
        relative = any(k.arg == "package" for k in node.keywords) or len(node.args) > 1
        # A computed module name (not a literal) may be one of ours: refuse it too.
        if literal is None or literal.startswith((".", PACKAGE)) or relative:
            bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    return bad


def test_no_dynamic_imports_of_own_modules():
    bad = [hit for path in sorted(PKG_DIR.rglob("*.py")) for hit in _dynamic_imports(path)]
    assert not bad, "the package loads its own modules by name (import them explicitly):\n  " + "\n  ".join(bad)


PLOTTING = {f"{PACKAGE}._figures", f"{PACKAGE}._plots"}
"""The plotting modules (object-oriented matplotlib, imported lazily inside their functions).
Only the command-line modules sit above them in the layering."""


def _matplotlib_uses(path: Path) -> tuple[list[str], list[str]]:
    """(imports of matplotlib, pyplot imports and ``matplotlib.use`` calls) in one file."""
    imports, bad = [], []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [f"{node.module}.{a.name}" for a in node.names]
        where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', 0)}"
        for name in names:
            if name.split(".")[0] == "matplotlib":
                imports.append(f"{where}: import {name}")
            if "pyplot" in name.split("."):
                bad.append(f"{where}: import {name} (use matplotlib.figure.Figure)")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "use":
            owner = node.func.value
            if isinstance(owner, ast.Name) and owner.id in ("matplotlib", "mpl"):
                bad.append(f"{where}: {ast.unparse(node)} (a global backend switch)")
    return imports, bad


def test_only_the_plotting_modules_import_matplotlib():
    mods = _modules()
    assert PLOTTING <= set(mods)
    wrong = [hit for m, path in mods.items() if m not in PLOTTING for hit in _matplotlib_uses(path)[0]]
    assert not wrong, "matplotlib outside the plotting modules (move the plot to _plots.py):\n  " + "\n  ".join(wrong)


def test_no_pyplot_and_no_backend_switch():
    bad = [hit for path in sorted(PKG_DIR.rglob("*.py")) for hit in _matplotlib_uses(path)[1]]
    assert not bad, "pyplot state or a backend switch in the package:\n  " + "\n  ".join(bad)


# ``glideslope_jax._x`` / ``from glideslope_jax._x import`` / ``gs._x`` (the notebooks' alias).
PRIVATE = re.compile(r"\bglideslope_jax\._|\bgs\._")


def _sources():
    """(file, [(line number, text)]) for every benchmark script and notebook code cell."""
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        if path.name == "numpy_model.py":  # the independent NumPy baseline (no package code)
            continue
        yield path, list(enumerate(path.read_text().splitlines(), 1))
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(path.read_text())["cells"]
        lines = []
        for i, cell in enumerate(cells):
            if cell["cell_type"] != "code":
                continue
            src = cell["source"]
            src = "".join(src) if isinstance(src, list) else src
            lines += [(f"cell {i} line {j}", text) for j, text in enumerate(src.splitlines(), 1)]
        yield path, lines


def test_notebooks_and_benchmarks_use_the_public_api():
    bad = [
        f"{path.relative_to(ROOT)}:{where}: {text.strip()}"
        for path, lines in _sources()
        for where, text in lines
        if PRIVATE.search(text)
    ]
    assert not bad, "private modules used outside the package (export the names from glideslope_jax):\n  " + (
        "\n  ".join(bad)
    )


def test_numpy_baseline_is_independent():
    """benchmarks/numpy_model.py is the independent NumPy baseline: no package code in it."""
    path = ROOT / "benchmarks" / "numpy_model.py"
    tree = ast.parse(path.read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [n for n in names if n.split(".")[0] == PACKAGE]


MAX_LINES = 420
"""The most lines a module of the package may have (issue #14: "no module over ~400 lines")."""


def test_no_module_is_too_long():
    long = {
        str(path.relative_to(ROOT)): n
        for path in sorted(PKG_DIR.rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines (split them by idea): {long}"


MAX_POSITIONAL = 6
"""The most positional parameters a function of the package may take (issue #14): the rest
are keyword-only, or bundled in the stage's config or a small NamedTuple."""


PUBLIC_SIGNATURES_KEPT = {"arc_fov_max", "arc_fov_humps"}
"""Public functions whose positional signatures predate the rule and stay as they are (issue
#14: public names and behaviour stay): an arc's start time, duration, start state and axis,
then the sample count, which users pass positionally."""


def _positional_count(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    names = [a.arg for a in fn.args.posonlyargs + fn.args.args]
    return len(names) - (names[:1] in (["self"], ["cls"]))


def test_no_function_takes_too_many_positional_parameters():
    many = [
        f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n})"
        for path in sorted(PKG_DIR.rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text(), str(path)))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
        and node.name not in PUBLIC_SIGNATURES_KEPT
        and (n := _positional_count(node)) > MAX_POSITIONAL
    ]
    assert not many, f"functions with more than {MAX_POSITIONAL} positional parameters:\n  " + "\n  ".join(many)
