"""The docs against the code and the paper.

- every `eq:` label cited in `bistrip_jax/` (and in README.md, docs/*.md) is a `\\label` of
  the paper, and each label cited in the package is mapped in docs/equations.md;
- every code location named in docs/equations.md imports, and its table row's label is
  cited at that location; every equation label of sec. 2-7 is on that page;
- every relative link of README.md and docs/*.md points to an existing file;
- docs/api.md: every name listed under a module heading exists there and takes the
  arguments written for it, every name a package's `__init__.py` exports is listed, the
  calls of its snippets fit the current signatures, and the closed-form snippet runs and
  gives the paper's numbers;
- README.md: its library example fits the signatures (and runs: slow), it is at most
  12 KB, and its headline table and docs/performance.md are what
  `benchmarks/performance_page.py` makes of the records in `benchmarks/results/`;
- README, docs, benchmarks and notebooks say what the code does and what was measured,
  not how it was made (no diary words).

Cheap: imports and one closed-form evaluation, no solve (heavy snippets are checked, not
run, except by the slow test of the README's example).
"""

import ast
import importlib
import importlib.util
import inspect
import math
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "bistrip_jax"
DOCS = ROOT / "docs"
# CI runs in a fresh clone with shared/ beside it, at the same relative place as here.
PAPER = ROOT.parent / "shared" / "paper" / "dias-audoly-folded-strips.tex"

LABEL = re.compile(r"eq:[A-Za-z0-9_+-]*[A-Za-z0-9_+]")
TEX_LABEL = re.compile(r"\\label\{(eq:[^}]*)\}")
CODE_SPAN = re.compile(r"`([^`\n]+)`")
LAYERS = ("_validation", "model", "base_state", "analysis", "solvers", "continuation", "stability",
          "scenes", "fitting", "maps", "plotting", "cli")
LOCATION = re.compile(r"^((?:%s)(?:\.[A-Za-z_]\w*)*)(?:: ([A-Za-z_]\w*))?$" % "|".join(LAYERS))


def _doc_files():
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def _paper_text() -> str:
    if not PAPER.is_file():
        pytest.fail(f"the paper is missing: expected {PAPER} (shared/ beside the repository, "
                    "as in CI); the label checks need it")
    return PAPER.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def paper_labels():
    labels = set(TEX_LABEL.findall(_paper_text()))
    assert len(labels) > 100, f"only {len(labels)} eq: labels read from {PAPER}"
    return labels


def _package_citations():
    """label -> set of files citing it, over every .py file of the package."""
    cited = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        for label in LABEL.findall(path.read_text(encoding="utf-8")):
            cited.setdefault(label, set()).add(str(path.relative_to(ROOT)))
    return cited


def test_package_cites_only_labels_of_the_paper(paper_labels):
    cited = _package_citations()
    assert len(cited) > 30, cited  # the package cites ~50 labels: the scan must find them
    missing = {label: sorted(files) for label, files in cited.items() if label not in paper_labels}
    assert not missing, f"labels cited in bistrip_jax/ but absent from the paper: {missing}"


def test_docs_cite_only_labels_of_the_paper(paper_labels):
    missing = {}
    for path in _doc_files():
        for label in LABEL.findall(path.read_text(encoding="utf-8")):
            if label not in paper_labels:
                missing.setdefault(path.name, set()).add(label)
    assert not missing, f"labels in the docs that are not in the paper: {missing}"


def _equation_rows():
    """(label, [locations]) for each row of the tables under '## Implemented (cited ...)'."""
    text = (DOCS / "equations.md").read_text(encoding="utf-8")
    section = text.split("## Implemented (cited in the package)", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].startswith("`eq:"):
            continue
        labels = LABEL.findall(cells[0])
        assert len(labels) == 1, f"one label per row expected: {line}"
        locations = [m for m in CODE_SPAN.findall(cells[2]) if LOCATION.match(m)]
        rows.append((labels[0], locations))
    return rows


def test_every_cited_label_is_mapped_in_equations_md():
    mapped = {label for label, _ in _equation_rows()}
    unmapped = {label: sorted(files) for label, files in _package_citations().items() if label not in mapped}
    assert not unmapped, f"labels cited in the package but missing from docs/equations.md: {unmapped}"


def test_equations_md_covers_every_label_of_sections_2_to_7():
    """Each equation label of sec. 2-7 is on the page: implemented, or listed as not
    implemented with the reason."""
    tex = _paper_text()
    start, end = tex.index("\\label{sec:singleStrip}"), tex.index("\\section{Conclusion}")
    labels = TEX_LABEL.findall(tex[start:end])
    assert len(labels) > 100, len(labels)
    page = set(CODE_SPAN.findall((DOCS / "equations.md").read_text(encoding="utf-8")))
    absent = [label for label in labels if label not in page]
    assert not absent, f"labels of sec. 2-7 missing from docs/equations.md: {absent}"


def _resolve(location: str):
    """`mod.sub: name` -> (module, object); `mod.sub` -> (module, module) (or a module attribute)."""
    m = LOCATION.match(location)
    assert m, location
    path, name = m.group(1), m.group(2)
    full = f"bistrip_jax.{path}"
    layer, _, module_name = path.rpartition(".")
    if layer and importlib.util.find_spec(f"bistrip_jax.{layer}._{module_name}") is not None:
        full = f"bistrip_jax.{layer}._{module_name}"  # `layer.module` names a private `layer._module`
    try:
        module = importlib.import_module(full)
    except ModuleNotFoundError as e:
        if e.name != full or "." not in full:
            raise
        parent, attr = full.rsplit(".", 1)
        module = importlib.import_module(parent)
        assert hasattr(module, attr), f"{location}: {parent} has no attribute {attr}"
        return module, getattr(module, attr)
    if name is None:
        return module, module
    assert hasattr(module, name), f"{location}: {full} has no attribute {name}"
    return module, getattr(module, name)


def test_equations_md_code_locations_exist_and_cite_their_label():
    text = (DOCS / "equations.md").read_text(encoding="utf-8")
    locations = sorted({m for m in CODE_SPAN.findall(text) if LOCATION.match(m)})
    assert len(locations) > 40, locations  # the page names ~70 locations: the scan must find them
    for location in locations:
        _resolve(location)
    # A row's label must be cited by one of its locations: in the source of a named object,
    # or in the docstring of a bare module.
    wrong = []
    for label, row_locations in _equation_rows():
        assert row_locations, f"{label}: no code location in its row"
        texts = []
        for location in row_locations:
            module, obj = _resolve(location)
            if obj is module:
                texts.append(module.__doc__ or "")
                continue
            try:
                texts.append(inspect.getsource(obj))
            except (TypeError, OSError):  # a constant: nothing to read
                pass
        if not any(label in t for t in texts):
            wrong.append((label, row_locations))
    assert not wrong, f"rows whose code locations do not cite their label: {wrong}"


LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def test_relative_links_point_to_existing_files():
    broken, count = [], 0
    for path in _doc_files():
        text = path.read_text(encoding="utf-8")
        text = re.sub(r"```.*?```", "", text, flags=re.S)  # links in code blocks are code
        for target in LINK.findall(text):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                continue  # URL or in-page anchor
            count += 1
            if not (path.parent / target.split("#", 1)[0]).exists():
                broken.append(f"{path.relative_to(ROOT)}: {target}")
    assert count > 5, count  # README and docs link each other: the scan must find the links
    assert not broken, f"broken relative links: {broken}"


# -- docs/api.md ---------------------------------------------------------------------------

HEADING_MODULE = re.compile(r"^#+ .*?`(bistrip_jax(?:\.\w+)*)`")
BULLET_NAMES = re.compile(r"^- ((?:`[^`]+`(?:, )?)+)")


def _api_entries():
    """module name -> names listed as bullets under its heading in docs/api.md."""
    entries, module = {}, None
    for line in (DOCS / "api.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            m = HEADING_MODULE.match(line)
            module = m.group(1) if m else None
            if module:
                entries.setdefault(module, set())
            continue
        m = BULLET_NAMES.match(line)
        if module and m:
            for span in CODE_SPAN.findall(m.group(1)):
                entries[module].add(re.match(r"[A-Za-z_]\w*", span).group(0))
    return entries


def _api_signatures():
    """(module, name, [argument names]) for each bullet of docs/api.md written `name(args)`."""
    out, module = [], None
    for line in (DOCS / "api.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            m = HEADING_MODULE.match(line)
            module = m.group(1) if m else None
            continue
        m = re.match(r"^- `([A-Za-z_]\w*)\((.*?)\)`", line)
        if module and m:
            args, depth, current = [], 0, ""
            for ch in m.group(2) + ",":  # split at top-level commas
                depth += ch in "([{" and 1 or 0
                depth -= ch in ")]}" and 1 or 0
                if ch == "," and depth == 0:
                    args.append(current.strip())
                    current = ""
                else:
                    current += ch
            names = [re.match(r"\**([A-Za-z_]\w*)", a).group(1) for a in args if re.match(r"\**[A-Za-z_]", a)]
            out.append((module, m.group(1), names))
    return out


def test_api_md_names_exist():
    entries = _api_entries()
    assert len(entries) > 10 and sum(map(len, entries.values())) > 150, entries
    missing = []
    for module_name, names in entries.items():
        module = importlib.import_module(module_name)
        missing += [f"{module_name}.{n}" for n in sorted(names) if not hasattr(module, n)]
    assert not missing, f"listed in docs/api.md but absent from the code: {missing}"
    # The arguments written in a bullet `name(a, b=1, *, c)` are parameters of the code's name.
    signatures = _api_signatures()
    assert len(signatures) > 100, len(signatures)
    wrong = []
    for module_name, name, args in signatures:
        params = inspect.signature(getattr(importlib.import_module(module_name), name)).parameters
        wrong += [f"{module_name}.{name}: {a}" for a in args if a not in params]
    assert not wrong, f"arguments in docs/api.md that the code does not take: {wrong}"


def _init_exports(init: Path):
    """What an `__init__.py` exports: `__all__` if it has one (a list, or the names given to
    `lazy_loader.attach`), else its relative imports and its public top-level functions and
    classes."""
    tree = ast.parse(init.read_text(encoding="utf-8"))
    names = []
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in ast.walk(node.targets[0])):
            if isinstance(node.value, ast.Call) and getattr(node.value.func, "attr", None) == "attach":
                given = {k.arg: ast.literal_eval(k.value) for k in node.value.keywords}
                return [*given.get("submodules", ()), *(n for ns in given.get("submod_attrs", {}).values() for n in ns)]
            return list(ast.literal_eval(node.value))
        if isinstance(node, ast.ImportFrom) and node.level >= 1:
            names += [a.asname or a.name for a in node.names]
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.append(node.name)
    return [n for n in names if not n.startswith("_")]


def test_api_md_lists_every_package_export():
    """Each layer's exports under its heading (the top level's: test_api_md_documents_the_flat_api)."""
    entries = _api_entries()
    inits = sorted(PACKAGE.glob("*/__init__.py"))
    unlisted = []
    for init in inits:
        rel = init.parent.relative_to(ROOT).as_posix().replace("/", ".")
        exports = _init_exports(init)
        if not exports:
            continue
        listed = entries.get(rel, set())
        unlisted += [f"{rel}.{n}" for n in exports if n not in listed]
    assert not unlisted, f"exported but not listed in docs/api.md (under the package's heading): {unlisted}"


#: the layers whose public names the top level re-exports (plotting and cli are imported apart)
FLAT_LAYERS = ("model", "base_state", "analysis", "solvers", "continuation", "stability", "scenes",
               "fitting", "maps")


def test_api_md_documents_the_flat_api():
    """Every name of `bistrip_jax.__all__` is listed, at the top level or under its layer's
    heading (and is that layer's object); every name listed under a layer's heading is in
    `bistrip_jax.__all__` (submodules aside), the same object."""
    import bistrip_jax

    entries = _api_entries()
    top = entries.get("bistrip_jax", set())
    public = set(bistrip_jax.__all__)
    assert len(public) > 120 and {"solve_ring", "RingParameters", "Shooting", "continue_branch",
                                  "branch_stability", "window_map", "fit_pinch"} <= public, sorted(public)
    assert "plotting" not in public and "cli" not in public
    layers = {name: importlib.import_module(f"bistrip_jax.{name}") for name in FLAT_LAYERS}
    # a name listed under a layer: in __all__, the same object at the top level
    not_flat = []
    for name, module in layers.items():
        for n in sorted(entries.get(module.__name__, ())):
            if inspect.ismodule(getattr(module, n, None)):
                continue  # a submodule: reached through its layer
            if n == "RESULTS" and issubclass(getattr(module, n), bistrip_jax.RESULTS):
                continue  # the result family: each layer's extends the top level's (the solvers')
            if n not in public or getattr(bistrip_jax, n) is not getattr(module, n):
                not_flat.append(f"{module.__name__}.{n}")
    assert not not_flat, f"listed under a layer in docs/api.md but not `from bistrip_jax import` it: {not_flat}"
    # a name of __all__: listed at the top level or under the layer that holds it
    undocumented = [n for n in sorted(public - top)
                    if not any(n in entries.get(m.__name__, ()) and getattr(m, n, None) is getattr(bistrip_jax, n)
                               for m in layers.values())]
    assert not undocumented, f"in bistrip_jax.__all__ but not listed in docs/api.md: {undocumented}"
    missing = [n for n in sorted(top) if n not in public]
    assert not missing, f"listed under the top level of docs/api.md but not in bistrip_jax.__all__: {missing}"


def _api_snippets():
    """(code, execute) for each ```python block of docs/api.md; `execute` when the block is
    preceded by the marker `<!-- test: execute -->`."""
    text = (DOCS / "api.md").read_text(encoding="utf-8")
    return [(m.group(2), bool(m.group(1)))
            for m in re.finditer(r"(<!-- test: execute -->\s*)?```python\n(.*?)```", text, re.S)]


def _check_calls(code: str):
    """Run the snippet's imports, then bind every call to a function it imported (or an
    attribute of an imported module) to that function's signature."""
    tree = ast.parse(code)
    ns = {}
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            exec(compile(ast.Module([node], []), "<api.md>", "exec"), ns)

    def lookup(expr):
        if isinstance(expr, ast.Name):
            if expr.id not in ns:
                return None
            return ns[expr.id]
        if isinstance(expr, ast.Attribute):
            base = lookup(expr.value)
            if base is None or not inspect.ismodule(base):
                return None
            assert hasattr(base, expr.attr), f"{ast.unparse(expr)}: no such attribute"
            return getattr(base, expr.attr)
        return None

    checked = 0
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = lookup(node.func)
        if f is None or not callable(f) or getattr(f, "__module__", "").split(".")[0] != "bistrip_jax":
            continue
        if any(isinstance(a, ast.Starred) for a in node.args) or any(k.arg is None for k in node.keywords):
            continue
        try:
            inspect.signature(f).bind(*node.args, **{k.arg: k.value for k in node.keywords})
        except TypeError as e:
            raise AssertionError(f"docs/api.md: `{ast.unparse(node)}` does not fit {f.__name__}"
                                 f"{inspect.signature(f)}: {e}") from None
        checked += 1
    return checked


def test_api_md_snippets_fit_the_signatures():
    snippets = _api_snippets()
    assert len(snippets) >= 5, len(snippets)  # the five workflows of the brief
    checked = [_check_calls(code) for code, _ in snippets]
    assert all(c > 0 for c in checked), checked  # each snippet calls the package


def test_api_md_closed_form_snippet_runs_and_gives_the_paper_numbers():
    run = [code for code, execute in _api_snippets() if execute]
    assert len(run) == 1, "exactly one snippet is marked <!-- test: execute -->"
    ns = {}
    exec(compile(run[0], "<api.md>", "exec"), ns)
    Kr, b0, t = 155.0, 0.535, math.tan(0.535)
    # The paper quotes 0.177 (ridge) and 0.537 (transition) to 3 digits; 0.1775 is
    # truncated there (as in test_cli), hence 1e-3 on the last digit.
    assert abs(ns["ridge"] - 0.177) < 1e-3
    assert abs(ns["transition"] - 0.537) < 1e-3
    # Independent route: the criteria solved for beta_n by hand (rounding only, 1e-12).
    ridge = b0 - t / (2 * Kr) * (Kr + 4 + t**2 / 2) / (0.5 + t**2)  # eq:RidgeModeCriterion, n = 2
    centerline = b0 + (2 * 4 - 1) * t / (2 * Kr)                    # eq:centerlineModeCriterion
    assert abs(ns["ridge"] - ridge) < 1e-12
    assert abs(ns["centerline"] - centerline) < 1e-12
    assert abs(ns["transition"] - (b0 + t / (2 * Kr))) < 1e-12
    first = {f.direction: f for f in ns["table"].first}
    assert (first["decreasing"].family, first["decreasing"].n) == ("ridge", 2)
    assert (first["increasing"].family, first["increasing"].n) == ("centerline", 2)



# -- README.md and docs/performance.md ---------------------------------------------------


def _readme_snippets():
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)


def test_readme_is_short_and_its_example_fits_the_signatures():
    assert len((ROOT / "README.md").read_bytes()) <= 12 * 1024
    snippets = _readme_snippets()
    assert len(snippets) == 1, "the README holds one library example"
    assert _check_calls(snippets[0]) >= 3  # RingParameters, solve_ring, solution_derivatives


@pytest.mark.slow
def test_readme_example_runs():
    ns = {}
    exec(compile(_readme_snippets()[0], "<README.md>", "exec"), ns)
    assert bool(ns["sol"].converged)
    assert 0.04 < float(ns["sol"].I_r) < 0.06  # the ridge branch at beta_n = 0.18 (I_r ~ 0.048)


def _performance_page():
    path = ROOT / "benchmarks" / "performance_page.py"
    spec = importlib.util.spec_from_file_location("performance_page", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_performance_page_and_readme_table_are_generated_from_the_records():
    pp = _performance_page()
    records = pp.load()
    assert {"diagram", "solve", "first_solve", "speed_accuracy", "maps"} <= set(records), sorted(records)
    for name, rec in records.items():
        assert rec.get("commit") and rec.get("machine"), f"benchmarks/results/{name}.json: no commit or machine"
    page = (DOCS / "performance.md").read_text(encoding="utf-8")
    assert page == pp.render(records), "docs/performance.md is stale: run python benchmarks/performance_page.py"
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert readme == pp.readme_with_headline(readme, records), (
        "the README's headline table is stale: run python benchmarks/performance_page.py")
    # the generated text carries the records' numbers: a changed record changes the page
    changed = dict(records, diagram=dict(records["diagram"], warm_s=records["diagram"]["warm_s"] + 1.0))
    assert pp.render(changed) != page and pp.headline(changed) != pp.headline(records)


#: words that tell how or when the project was made rather than what it does
DIARY = re.compile(r"\b(sessions?|seventh|eighth|previously|used to|at the start of|"
                   r"earlier (?:run|version|code|session|measurement)s?|this task)\b", re.I)


def test_no_diary_in_readme_docs_benchmarks_and_notebooks():
    files = [ROOT / "README.md", *sorted(DOCS.glob("*.md")), *sorted((ROOT / "benchmarks").glob("*.py")),
             *sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.py")),
             *[PACKAGE / f for f in ("__init__.py", "_config.py", "_export_cache.py", "cli/_common.py", "cli/main.py")]]
    assert len(files) > 20, files
    hits = [f"{p.relative_to(ROOT)}:{i}: {m.group(0)}" for p in files
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            for m in DIARY.finditer(line)]
    assert not hits, f"text about how the project was made (history goes in commit messages): {hits}"
