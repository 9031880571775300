"""The layers in docs/architecture.md are what the imports show.

The module table in docs/architecture.md lists the library top to bottom in pipeline order; a
module may import only modules in its own row or a row above it. Every import is checked,
also the lazy ones inside functions, and every module must be in the table.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "afrid"


def _layers() -> dict[str, int]:
    """Top-level unit (``model``, ``logs``, ``commands``) -> row number in the table."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    layers: dict[str, int] = {}
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    for i, row in enumerate(rows):
        first = row.split("|")[1]
        for name in re.findall(r"`([\w/]+?)(?:\.py|/)?`", first):
            layers[name.strip("/")] = i
    return layers


def _unit(module: str) -> str:
    """``afrid.logs.mlg`` -> ``logs``; ``afrid.model`` -> ``model``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> set[str]:
    package = list(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("afrid"):
                out.add(target)
                if not node.module:  # from . import name
                    out.update(f"{target}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("afrid"))
    return out


def test_every_module_is_in_the_table_and_imports_only_upwards():
    layers = _layers()
    problems = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        unit = rel.parts[1] if len(rel.parts) > 1 else "__init__"
        if unit in ("__init__", "__main__"):
            continue
        if unit not in layers:
            problems.append(f"{rel}: not in docs/architecture.md's module table; add its row")
            continue
        for target in _imports(path):
            dep = _unit(target)
            if dep in ("__init__",) or target == "afrid":
                continue
            if dep not in layers:
                if (PACKAGE / f"{dep}.py").exists() or (PACKAGE / dep).is_dir():
                    problems.append(f"{rel} imports {target}, which the table does not list")
                continue
            if layers[dep] > layers[unit]:
                problems.append(f"{rel} imports {target}: against the pipeline's direction")
    assert not problems, "\n".join(problems)


def test_the_table_is_read():
    layers = _layers()
    assert layers["errors"] < layers["model"] < layers["simulate"] < layers["bench"]
    assert layers["arx"] < layers["fit"] < layers["assemble"] < layers["validate"]
    assert layers["commands"] == max(layers.values())
