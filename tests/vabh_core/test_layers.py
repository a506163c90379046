"""The layers of vabh_core (docs/dev/architecture.md): every import points down.

A module may import its own layer and the layers below it, never one above, and
nothing in vabh_core imports ROS or the packages built on it."""

import ast
from pathlib import Path

import pytest

import vabh_core

CORE = Path(vabh_core.__file__).parent
# bottom to top; the top modules (params, errors, text) are layer 0
LAYERS = ("", "records", "model", "control", "signals", "rt", "workflows")
FORBIDDEN = ("rclpy", "vabh_ros", "vabh_msgs", "vabh.", "rosbag2_py")


def _layer(module: str) -> int:
    """The layer of a dotted ``vabh_core...`` module."""
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 2 and parts[1] in LAYERS else 0


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every module ``path`` imports (at the top or inside a function), absolute."""
    here = ["vabh_core", *path.relative_to(CORE).with_suffix("").parts]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[:len(here) - node.level] if node.level else []
            mod = ".".join([*base, *([node.module] if node.module else [])])
            out += [(node.lineno, f"{mod}.{a.name}" if not node.module else mod)
                    for a in node.names]
    return out


MODULES = sorted(p for p in CORE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(CORE)))
def test_every_import_points_down(path):
    rel = path.relative_to(CORE)
    own = LAYERS.index(rel.parts[0]) if len(rel.parts) > 1 else 0
    for line, mod in _imports(path):
        assert not mod.startswith(FORBIDDEN), f"{rel}:{line} imports {mod}"
        if mod.startswith("vabh_core."):
            assert _layer(mod) <= own, (f"{rel}:{line} imports {mod}, a layer above its own "
                                        f"({LAYERS[_layer(mod)]} over {LAYERS[own] or 'top'})")


def test_every_layer_is_a_documented_package():
    doc = vabh_core.__doc__ or ""
    for layer in LAYERS[1:]:
        pkg = CORE / layer
        assert (pkg / "__init__.py").exists(), layer
        assert f"``{layer}``" in doc, f"vabh_core's docstring does not map {layer}"
        init = ast.parse((pkg / "__init__.py").read_text())
        names = next(ast.literal_eval(n.value) for n in init.body if isinstance(n, ast.Assign)
                     and any(getattr(t, "id", "") == "__all__" for t in n.targets))
        on_disk = {p.stem for p in pkg.glob("*.py") if p.stem != "__init__"}
        assert set(names) <= on_disk, layer
        assert on_disk - {"_rtloop"} <= set(names), f"{layer}.__all__ misses a module"
        doc_layer = ast.get_docstring(init) or ""
        for m in names:
            assert f"``{m}``" in doc_layer, f"{layer}'s docstring does not map {m}"
