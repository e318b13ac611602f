"""The package's structure, read from its source with the standard library's `ast`.

- no import cycles among `bistrip_jax` modules, imports inside functions included;
- the CLI modules import only the public API (`from .. import X`), `bistrip_jax.plotting`
  and other CLI modules (plus the standard library and third parties).
- `import bistrip_jax` reaches every layer, not `plotting` nor the CLI; only `plotting`
  imports matplotlib.

Cheap: parses the source, imports nothing of the package.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "bistrip_jax"
TOP = PACKAGE.name


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict:
    """module name -> (path, parsed tree), for every `.py` file of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        out[_module_name(path)] = (path, ast.parse(path.read_text(encoding="utf-8"), str(path)))
    return out


MODULES = _modules()


def _is_package(name: str) -> bool:
    return MODULES[name][0].name == "__init__.py"


def _literal(tree, node):
    """The value of the literal `node`, or of the module-level name it is (`X = {...}`)."""
    if isinstance(node, ast.Name):
        node = next(a.value for a in tree.body if isinstance(a, ast.Assign)
                    and any(getattr(t, "id", None) == node.id for t in a.targets))
    return ast.literal_eval(node)


def _imports(name: str):
    """`(line, target module)` for every import of a package module in module `name`,
    wherever it stands (module level, functions, classes, branches).

    `import a.b` and `from a import b` with `a.b` a module count as `a.b`; `from a import x`
    with `x` not a module counts as `a` (for a package, its `__init__`).  Relative imports
    are resolved against the module's package.  A package's lazy imports (an `__init__.py`'s
    `_lazy.attach(__name__, submodules=..., submod_attrs=...)`: each module imported at the
    first use of one of its names) count as imports of the modules they name.
    """
    package = name if _is_package(name) else name.rpartition(".")[0]
    for node in ast.walk(MODULES[name][1]):
        if _is_package(name) and isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "attach":
            given = {k.arg: _literal(MODULES[name][1], k.value) for k in node.keywords}
            for sub in [*given.get("submodules", ()), *given.get("submod_attrs", {})]:
                yield node.lineno, f"{package}.{sub}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == TOP or alias.name.startswith(TOP + "."):
                    yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if source != TOP and not source.startswith(TOP + "."):
                continue
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                yield node.lineno, sub if sub in MODULES else source


def _graph() -> dict:
    """module -> {imported module: first line}, edges inside the package only."""
    graph = {}
    for name in MODULES:
        edges = graph.setdefault(name, {})
        for line, target in _imports(name):
            if target not in MODULES:
                raise AssertionError(f"{MODULES[name][0]}:{line}: imports {target}, which is not a "
                                     "module of the package")
            if target != name:
                edges.setdefault(target, line)
    return graph


def _find_cycle(graph: dict, within=None):
    """One cycle `[m0, m1, ..., m0]` of the graph (restricted to the nodes `within`), or
    `None` (iterative depth-first search)."""
    nodes = set(graph) if within is None else set(within)
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(nodes, WHITE)
    children_of = lambda n: iter(sorted(c for c in graph[n] if c in nodes))
    for root in sorted(nodes):
        if colour[root] != WHITE:
            continue
        stack, path = [(root, children_of(root))], [root]
        colour[root] = GREY
        while stack:
            node, children = stack[-1]
            for child in children:
                if colour[child] == GREY:
                    return path[path.index(child):] + [child]
                if colour[child] == WHITE:
                    colour[child] = GREY
                    stack.append((child, children_of(child)))
                    path.append(child)
                    break
            else:
                colour[node] = BLACK
                stack.pop()
                path.pop()
    return None


def _cyclic_groups(graph: dict) -> list:
    """The strongly connected components with more than one module, as frozensets: each
    holds every module that lies on a cycle with another one."""
    reach = {}
    for root in graph:  # 60 modules: a search from each is cheap
        seen, todo = set(), [root]
        while todo:
            for child in graph[todo.pop()]:
                if child not in seen:
                    seen.add(child)
                    todo.append(child)
        reach[root] = seen
    groups = {frozenset(m for m in graph if m in reach[root] and root in reach[m]) | {root}
              for root in graph if root in reach[root]}
    return sorted((g for g in groups if len(g) > 1), key=sorted)


def _describe(graph: dict, cycle: list) -> str:
    return "\n".join(f"  {a} -> {b}  ({MODULES[a][0].relative_to(ROOT)}:{graph[a][b]})"
                     for a, b in zip(cycle, cycle[1:]))


def test_graph_sees_the_imports():
    """The scan finds the package's imports, those inside functions too."""
    graph = _graph()
    assert len(graph) > 50, sorted(graph)
    assert sum(map(len, graph.values())) > 150, sum(map(len, graph.values()))
    # `from .shooting import ...` at module level, and a submodule named in `from pkg import`
    assert "bistrip_jax.solvers.shooting" in graph["bistrip_jax.solvers._solve"]
    assert "bistrip_jax.cli._common" in graph["bistrip_jax.cli.solve"]
    # the finder reports a cycle it is given
    toy = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}
    assert _find_cycle(toy) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b": 1}, "b": {}, "c": {"a": 1, "b": 1}}) is None
    assert _cyclic_groups(toy) == [frozenset("abc")]
    assert _find_cycle(toy, within={"a", "d"}) is None


def test_no_import_cycles():
    graph = _graph()
    groups = _cyclic_groups(graph)
    assert not groups, "import cycles among bistrip_jax modules:\n" + "\n\n".join(
        _describe(graph, _find_cycle(graph, g)) for g in groups)


#: what a CLI module may import from the package: the public API (the top level), the
#: plotting layer and the CLI's own modules
CLI_ALLOWED = (TOP, f"{TOP}.plotting")
CLI_PACKAGE = f"{TOP}.cli"

def _cli_modules():
    return sorted(m for m in MODULES if m == CLI_PACKAGE or m.startswith(CLI_PACKAGE + "."))


def _cli_violations(name: str) -> list:
    out = []
    for line, target in _imports(name):
        if target in CLI_ALLOWED or target == CLI_PACKAGE or target.startswith(CLI_PACKAGE + "."):
            continue
        out.append(f"{MODULES[name][0].relative_to(ROOT)}:{line}: imports {target}")
    for node in ast.walk(MODULES[name][1]):  # matplotlib only through bistrip_jax.plotting
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                 else [])
        out += [f"{MODULES[name][0].relative_to(ROOT)}:{node.lineno}: imports {n}"
                for n in names if n == "matplotlib" or n.startswith("matplotlib.")]
    return list(dict.fromkeys(out))  # one line per import statement and target


def test_cli_imports_only_the_public_api_and_plotting():
    modules = _cli_modules()
    assert len(modules) >= 7, modules  # __init__, main, _common and the five commands
    wrong = [v for m in modules for v in _cli_violations(m)]
    assert not wrong, ("CLI modules import the package only as `from .. import X` (the public "
                       "API), `from ..plotting import X` and other CLI modules:\n  "
                       + "\n  ".join(wrong))


def test_cli_check_sees_a_violation():
    """The check flags an import from inside a layer, and passes the public forms."""
    tree = ast.parse("from ..solvers import solve_ring\nfrom .. import solve_ring\n"
                     "from ..plotting import plot_diagram\nfrom . import _common\nimport matplotlib.pyplot\n")
    MODULES["bistrip_jax.cli._probe"] = (PACKAGE / "cli" / "_probe.py", tree)
    try:
        found = _cli_violations("bistrip_jax.cli._probe")
    finally:
        del MODULES["bistrip_jax.cli._probe"]
    assert [v.split(": ", 1)[1] for v in found] == ["imports bistrip_jax.solvers", "imports matplotlib.pyplot"]


def _closure(graph: dict, root: str) -> set:
    seen, todo = {root}, [root]
    while todo:
        for child in graph[todo.pop()]:
            if child not in seen:
                seen.add(child)
                todo.append(child)
    return seen


def test_the_package_import_leaves_out_plotting_and_the_cli():
    """`import bistrip_jax` reaches every layer but neither `plotting` (matplotlib) nor the
    CLI, and only `plotting` imports matplotlib."""
    graph = _graph()
    reached = _closure(graph, TOP)
    layers = ("model", "base_state", "analysis", "solvers", "continuation", "stability", "scenes",
              "fitting", "maps")
    assert {f"{TOP}.{layer}" for layer in layers} <= reached, sorted(reached)
    assert not [m for m in reached if m.startswith((f"{TOP}.plotting", f"{TOP}.cli"))], sorted(reached)
    matplotlib_users = sorted(
        name for name, (_, tree) in MODULES.items() for node in ast.walk(tree)
        if (isinstance(node, ast.Import) and any(a.name.split(".")[0] == "matplotlib" for a in node.names))
        or (isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] == "matplotlib"))
    assert matplotlib_users and all(m.startswith(f"{TOP}.plotting") for m in matplotlib_users), matplotlib_users

