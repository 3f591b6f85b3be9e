"""The product's layering, read from the source (every import, those inside functions too).

- nothing in ``bevfg``, ``network`` or ``graph`` imports ``experiments`` (the lab uses the product,
  never the other way round);
- ``network`` and ``graph`` never import each other;
- ``network`` imports nothing from ``bevfg.frontends`` or ``bevfg.pipeline`` (only the small shared
  core: geometry, types, config, io, ...).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PRODUCT = ("bevfg", "network", "graph")

#: package -> module prefixes it must not import
FORBIDDEN = {
    "bevfg": ("experiments",),
    "network": ("experiments", "graph", "bevfg.frontends", "bevfg.pipeline"),
    "graph": ("experiments", "network"),
}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every module ``path`` imports, relative imports resolved.

    ``from a.b import c`` gives both ``a.b`` and ``a.b.c`` (``c`` may be a module).
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[: len(package) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            out += [(node.lineno, base)] if base else []
            out += [(node.lineno, f"{base}.{a.name}" if base else a.name) for a in node.names if a.name != "*"]
    return out


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def violations(root: Path) -> list[str]:
    """``file:line: imports X`` for every forbidden import in the product packages under ``root``."""
    found = []
    for package, forbidden in FORBIDDEN.items():
        for path in sorted((root / package).rglob("*.py")):
            for line, name in imported_modules(path, root):
                bad = [p for p in forbidden if _within(name, p)]
                if bad:
                    found.append(f"{path.relative_to(root)}:{line}: imports {name}")
    return sorted(set(found))


def test_the_product_packages_import_only_down_the_layers():
    assert all((REPO / p).is_dir() for p in PRODUCT)
    found = violations(REPO)
    assert not found, "forbidden imports:\n" + "\n".join(found)


def _write(root: Path, rel: str, text: str) -> None:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


@pytest.mark.parametrize(
    ("rel", "source", "expected"),
    [
        ("bevfg/eval/x.py", "from experiments.forward_motion import study\n", "experiments.forward_motion"),
        ("network/x.py", "def f():\n    from graph.smoother import S\n", "graph.smoother"),
        ("network/sub/x.py", "import bevfg.pipeline.run\n", "bevfg.pipeline.run"),
        ("network/x.py", "from bevfg import frontends\n", "bevfg.frontends"),
        ("network/x.py", "def f():\n    from bevfg.frontends.ipm import blend_yaw\n", "bevfg.frontends.ipm"),
        ("graph/x.py", "import network\n", "network"),
        ("graph/sub/x.py", "from ... import network\n", "network"),
    ],
)
def test_a_forbidden_import_is_found(tmp_path, rel, source, expected):
    for p in PRODUCT:
        _write(tmp_path, f"{p}/__init__.py", "")
    _write(tmp_path, rel, source)
    found = violations(tmp_path)
    assert any(v.startswith(rel) and v.endswith(f"imports {expected}") for v in found), found


def test_allowed_imports_are_not_flagged(tmp_path):
    _write(tmp_path, "network/x.py", "from bevfg.geometry import se2\nimport graphviz\nfrom . import y\n")
    _write(tmp_path, "graph/x.py", "from bevfg.types import Trajectory\nimport networkx\n")
    _write(tmp_path, "bevfg/pipeline/x.py", "from network.model import M\nfrom graph.smoother import S\n")
    assert violations(tmp_path) == []
