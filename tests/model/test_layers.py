"""The package's layers: every module imports only the layers its subpackage's docstring allows.

Each subpackage of continuum_arm is a layer; its docstring says on one line, "Layers it may import: ...",
which other layers it may import ("none", or "all"). The top-level docstring names the shared helpers
("Shared by every layer: ..."), which import no layer and which every layer may import. Every import
of every module (at the top or inside a function) is parsed with `ast`; the rules hold when nothing but
the command line (`cli`) and `tools` itself imports `tools`, and when the layers import one another
without a cycle.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import continuum_arm

PACKAGE = "continuum_arm"
PACKAGE_DIR = Path(continuum_arm.__file__).resolve().parent
RULE = re.compile(r"^Layers it may import: (.+)\.$", re.MULTILINE)
SHARED_RULE = re.compile(r"^Shared by every layer: (.+)\.$", re.MULTILINE)
ENTRY_POINTS = {"cli"}   # top-level modules that may import every layer, tools included
TOOLS = "tools"


def module_files() -> dict[str, Path]:
    """Every module of the package by its dotted name (a subpackage by its own name)."""
    modules = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = path.relative_to(PACKAGE_DIR).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join((PACKAGE, *parts))] = path
    return modules


def layers() -> list[str]:
    """The subpackages of the package, each a layer."""
    return sorted(p.parent.name for p in PACKAGE_DIR.glob("*/__init__.py"))


def docstring(path: Path) -> str:
    return ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""


def rules() -> dict[str, set[str]]:
    """The layers each layer may import, read from its docstring; "all" stands for every layer."""
    out = {}
    for layer in layers():
        found = RULE.findall(docstring(PACKAGE_DIR / layer / "__init__.py"))
        assert len(found) == 1, f"{layer}/__init__.py: expected one line 'Layers it may import: ...', got {found}"
        names = {name.strip() for name in found[0].split(",")}
        out[layer] = set(layers()) if names == {"all"} else set() if names == {"none"} else names
    return out


def shared_modules() -> set[str]:
    found = SHARED_RULE.findall(docstring(PACKAGE_DIR / "__init__.py"))
    assert len(found) == 1, f"__init__.py: expected one line 'Shared by every layer: ...', got {found}"
    return {name.strip() for name in found[0].split(",")}


def imported_modules(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of the package that module `name` (its file `path`) imports, as dotted names: for
    ``from X import y`` the module X.y where y is one, else X."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == PACKAGE}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != PACKAGE:
                continue
            subs = {f"{target}.{a.name}" for a in node.names} & known
            out |= subs or {target}
    return out


def unit_of(module: str) -> str:
    """The layer of a module of the package, or its own name for a top-level module ("" for the package
    itself, the public API)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def import_graph() -> dict[str, set[str]]:
    """unit (layer or top-level module) -> the other units its modules import."""
    modules = module_files()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        unit = unit_of(name)
        graph.setdefault(unit, set()).update(unit_of(m) for m in imported_modules(name, path, set(modules)))
    for unit in graph:
        graph[unit].discard(unit)
    return graph


def violations(graph: dict[str, set[str]], allowed: dict[str, set[str]], shared: set[str]) -> list[str]:
    """What breaks the rules in `graph`: a layer importing a layer it may not, a shared helper importing
    any part of the package, anything but `cli` and the tools importing the tools. The public API (the
    package itself) counts as the layers it imports."""
    api = graph.get("", set())
    out = []
    for unit, imports in sorted(graph.items()):
        expanded = (imports - {""}) | (api if "" in imports else set())
        if unit in allowed:
            out += [f"layer {unit} imports {other}, not among the layers it may import "
                    f"({', '.join(sorted(allowed[unit])) or 'none'})"
                    for other in sorted(expanded - allowed[unit] - shared)]
        elif unit in shared:
            out += [f"shared module {unit} imports {other}: a shared helper imports no part of the package"
                    for other in sorted(imports)]
        if TOOLS in expanded and unit not in ENTRY_POINTS | {TOOLS}:
            out.append(f"{unit or 'the package'} imports {TOOLS}: only {', '.join(sorted(ENTRY_POINTS))} may")
    return out


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of `graph` (its nodes in order, the first repeated at the end), or None."""
    state: dict[str, int] = {}    # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_every_layer_states_which_layers_it_may_import_and_names_only_layers():
    allowed = rules()
    assert set(allowed) == {"kernel", "tables", "model", "simulation", "fmu", "cosim", "scenarios", "control",
                            "identification", "tools"}
    for layer, names in allowed.items():
        assert names <= set(layers()), f"{layer}: unknown layers {sorted(names - set(layers()))}"
        assert layer not in names or names == set(layers()), f"{layer} lists itself"


def test_the_shared_helpers_are_top_level_modules():
    for name in shared_modules():
        assert (PACKAGE_DIR / f"{name}.py").is_file(), f"shared module {name}: no {name}.py at the top"


def test_every_module_imports_only_what_its_layer_may():
    found = violations(import_graph(), rules(), shared_modules())
    assert not found, "\n".join(found)


def test_the_layers_import_one_another_without_a_cycle():
    graph = import_graph()
    assert cycle({u: v for u, v in graph.items() if u != "cli"}) is None, "the imports"
    declared = {layer: names for layer, names in rules().items() if layer != TOOLS}
    assert cycle(declared) is None, "the docstrings' rules"


def test_the_top_level_exports_the_users_entry_points():
    from continuum_arm import ArmParameters, ContinuumArm, SectionParameters, simulate  # noqa: F401

    assert set(continuum_arm.__all__) == {"ArmParameters", "ContinuumArm", "SectionParameters", "simulate"}


def test_the_import_parser_resolves_relative_imports_of_submodules(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("from . import arm, kinematics\nfrom ..kernel import binding\nfrom ..tables.cache import x\n"
                      "def f():\n    from ..fmu import variables\n    import continuum_arm.cosim.hosts\n")
    known = {"continuum_arm.model.arm", "continuum_arm.model.kinematics", "continuum_arm.kernel.binding",
             "continuum_arm.tables.cache", "continuum_arm.fmu.variables"}
    assert imported_modules("continuum_arm.model.m", source, known) == known | {"continuum_arm.cosim.hosts"}


@pytest.mark.parametrize("graph, expected", [
    ({"model": {"fmu"}}, "layer model imports fmu"),
    ({"scenarios": {""}, "": {"model", "control"}}, "layer scenarios imports control"),
    ({"plotting": {"model"}}, "shared module plotting imports model"),
    ({"identification": {"tools"}}, "identification imports tools"),
    ({"checkout": {"tools"}}, "checkout imports tools"),
])
def test_a_forbidden_import_is_reported(graph, expected):
    allowed = {"model": {"kernel"}, "fmu": {"model"}, "scenarios": {"model", "fmu"},
               "identification": {"model", "tools"}, "control": set(), "tools": set()}
    found = violations(graph, allowed, {"plotting", "checkout"})
    assert any(expected in v for v in found), found


def test_a_cycle_is_found():
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
