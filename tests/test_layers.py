"""The import direction written at the top of the package (``harness.LAYERS``): no module imports
from a layer above its own, so the engines know nothing of the comparison, the experiments nothing
of the report, and only the CLI knows every command."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import harness

PACKAGE = Path(harness.__file__).parent
MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py" or p.parent != PACKAGE)


def _layer(parts: list[str]) -> int | None:
    """The layer of ``harness.<parts>``, None outside harness or for the package itself."""
    return harness.LAYERS[parts[0]] if parts and parts[0] in harness.LAYERS else None


def _imported(path: Path) -> list[tuple[int, list[str]]]:
    """``(line, dotted name under harness)`` of every harness import in ``path``, relative ones resolved."""
    package = list(path.relative_to(PACKAGE.parent).parts[:-1])  # harness, harness.engines, ...
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = (package[: len(package) - node.level + 1] if node.level else []) + (node.module or "").split(".")
            base = [b for b in base if b]
            out += [(node.lineno, base + [a.name]) for a in node.names] if base == ["harness"] else [(node.lineno, base)]
    return [(line, name[1:]) for line, name in out if name[:1] == ["harness"]]


def test_every_module_has_a_layer():
    tops = {p.relative_to(PACKAGE).with_suffix("").parts[0] for p in MODULES}
    assert tops <= set(harness.LAYERS), f"modules without a layer in harness.LAYERS: {sorted(tops - set(harness.LAYERS))}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_no_upward_import(path):
    mine = _layer(list(path.relative_to(PACKAGE).with_suffix("").parts))
    upward = [f"line {line}: harness.{'.'.join(name)} (layer {_layer(name)})"
              for line, name in _imported(path) if (_layer(name) or 0) > mine]
    assert not upward, f"{path.relative_to(PACKAGE)} (layer {mine}) imports from above: {'; '.join(upward)}"
