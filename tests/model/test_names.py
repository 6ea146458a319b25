"""The task frame's axes and the tip variables' names: built in `continuum_arm.names` and nowhere else.

Every module of the package is parsed with `ast`: none but names.py assigns a name `AXES` or spells the
axes itself, as the string "xyz" or a tuple or list "x", "y", "z".
"""
from __future__ import annotations

import ast
from pathlib import Path

import continuum_arm
from continuum_arm import names

PACKAGE_DIR = Path(continuum_arm.__file__).resolve().parent
HOME = PACKAGE_DIR / "names.py"


def own_axes(path: Path) -> list[str]:
    """Where the module at `path` defines axis names of its own: 'line N: ...' for each, in line order."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, ast.AnnAssign) else []
        if any(isinstance(t, ast.Name) and t.id == "AXES" for t in targets):
            found.append((node.lineno, "assigns AXES"))
        elif isinstance(node, ast.Constant) and node.value == "xyz":
            found.append((node.lineno, "the string 'xyz'"))
        elif (isinstance(node, (ast.Tuple, ast.List))
              and [getattr(e, "value", None) for e in node.elts] == ["x", "y", "z"]):
            found.append((node.lineno, f"the axes as a {type(node).__name__.lower()}"))
    return [f"line {line}: {what}" for line, what in sorted(found)]


def test_no_module_but_names_defines_the_axes():
    found = {str(path.relative_to(PACKAGE_DIR)): own_axes(path) for path in sorted(PACKAGE_DIR.rglob("*.py"))
             if path != HOME}
    found = {path: lines for path, lines in found.items() if lines}
    assert not found, "define the axes in continuum_arm/names.py only, import them from there: " + str(found)


def test_the_scan_finds_each_way_of_spelling_the_axes(tmp_path):
    source = tmp_path / "m.py"
    source.write_text('AXES = "xy"\nfor a in "xyz":\n    pass\nV: tuple = ("x", "y", "z")\nW = ["x", "y", "z"]\n'
                      'ok = ("x", "z"), "xyz dimensions"\n')
    assert own_axes(source) == ["line 1: assigns AXES", "line 2: the string 'xyz'", "line 4: the axes as a tuple",
                                "line 5: the axes as a list"]


def test_the_names_of_the_tip_vectors():
    assert names.AXES == ("x", "y", "z")
    assert names.vector("tip") == ["tip.x", "tip.y", "tip.z"]
    assert names.vector("mass", names.VELOCITY) == ["mass.vx", "mass.vy", "mass.vz"]
    assert names.tip(3, names.FORCE) == ["tip[3].Fx", "tip[3].Fy", "tip[3].Fz"]
    assert names.tip(2, names.VELOCITY) == ["tip[2].vx", "tip[2].vy", "tip[2].vz"]
    assert names.tips(2) == ["tip[1].x", "tip[1].y", "tip[1].z", "tip[2].x", "tip[2].y", "tip[2].z"]
    assert names.tips(0) == []
