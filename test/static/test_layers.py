"""The package's layers hold: no import circle anywhere in terrain_deform, and the light modules
(the node's ROS-free logic, core's types, geometry and materials) load neither numba nor rclpy."""
import ast
import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]
PACKAGE = REPO / "terrain_deform"

# What a settings check, a parameter table or a schedule test may import without compiling a
# kernel or starting ROS: every module of shell/ and core's light ones.
SHELL = sorted(f"terrain_deform.shell.{p.stem}" for p in (PACKAGE / "shell").glob("*.py") if p.stem != "__init__")
LIGHT = ["terrain_deform.shell", *SHELL,
         "terrain_deform.core", "terrain_deform.core.types", "terrain_deform.core.math3d", "terrain_deform.core.grid",
         "terrain_deform.core.materials", "terrain_deform.core.model", "terrain_deform.core.explosion",
         "terrain_deform.core.contact_law", "terrain_deform.core.bodies", "terrain_deform.core.elevation",
         "terrain_deform.core.earthmoving",
         "terrain_deform.core.persistence"]


def _module_name(path: pathlib.Path, root: pathlib.Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(path: pathlib.Path, root: pathlib.Path, modules: set[str]) -> set[str]:
    """The package modules path imports, at any depth (a function's import too), leaving out
    `if TYPE_CHECKING:` blocks, which never run."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for other in child.orelse:
                    visit(other)
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names if a.name in modules)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - child.level + 1]
                    source = ".".join(base + ([child.module] if child.module else []))
                else:
                    source = child.module or ""
                for alias in child.names:
                    target = f"{source}.{alias.name}"
                    if target in modules:  # `from . import kernels`: the submodule
                        found.add(target)
                    elif source in modules:
                        found.add(source)
            visit(child)

    visit(ast.parse(path.read_text(), str(path)))
    found.discard(name)
    return found


def _graph(package: pathlib.Path = PACKAGE) -> dict[str, set[str]]:
    root = package.parent
    paths = [p for p in package.rglob("*.py") if "__pycache__" not in p.parts]
    modules = {_module_name(p, root) for p in paths}
    return {_module_name(p, root): _imports(p, root, modules) for p in paths}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def connect(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def test_no_module_of_the_package_imports_itself_through_others():
    graph = _graph()
    assert len(graph) > 40 and "terrain_deform.core.simulator" in graph
    assert "terrain_deform.core.surface" in graph["terrain_deform.core.simulator"]
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_circle_through_a_lazy_import(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "__init__.py").write_text("")
    (package / "patch.py").write_text("def build():\n    from .sim import Sim  # lazy, as a circle hides\n")
    (package / "sim.py").write_text("from .patch import build\nfrom .sub import leaf\n")
    (package / "sub" / "leaf.py").write_text("from typing import TYPE_CHECKING\n"
                                             "if TYPE_CHECKING:\n    from .. import sim\n")
    graph = _graph(package)
    assert graph["pkg.sim"] == {"pkg.patch", "pkg.sub.leaf"} and graph["pkg.sub.leaf"] == set()
    assert _cycles(graph) == [["pkg.patch", "pkg.sim"]]


def test_the_light_modules_load_neither_numba_nor_rclpy():
    script = ("import importlib, sys\n"
              f"for name in {LIGHT!r}:\n"
              "    importlib.import_module(name)\n"
              "    heavy = sorted(m for m in ('numba', 'rclpy') if m in sys.modules)\n"
              "    if heavy:\n"
              "        print(name, heavy)\n"
              "        break\n")
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "", result.stdout
