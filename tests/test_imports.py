"""Module boundaries: what inference imports, and no import cycles between the package's modules."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "graph_covis_pyg"


def _loaded_after(statement: str) -> list[str]:
    """``sys.modules`` of a fresh interpreter after running ``statement``."""
    code = f"import json, sys\n{statement}\nprint(json.dumps(sorted(sys.modules)))"
    res = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.splitlines()[-1])


def test_inference_imports_neither_gtsam_nor_training():
    loaded = _loaded_after("import graph_covis_pyg.inference\nimport graph_covis_pyg.models.checkpoint\n"
                           "import graph_covis_pyg.predict_cli\nimport graph_covis_pyg.weights")
    assert "graph_covis_pyg.inference" in loaded
    assert "gtsam" not in loaded
    assert [m for m in loaded if m == "graph_covis_pyg.training" or m.startswith("graph_covis_pyg.training.")] == []
    assert "tensorboard" not in loaded


def test_old_import_paths_give_the_same_objects():
    from graph_covis_pyg import data, errors
    from graph_covis_pyg.data import zind
    from graph_covis_pyg.models import checkpoint as model_ckpt
    from graph_covis_pyg.training import checkpoint as train_ckpt
    from graph_covis_pyg import training

    assert data.ZindFormatError is zind.ZindFormatError is errors.ZindFormatError
    assert issubclass(errors.ZindFormatError, ValueError)
    assert train_ckpt.CheckpointError is training.CheckpointError is model_ckpt.CheckpointError is errors.CheckpointError
    for name in ("CHECKPOINT_FORMAT", "load_checkpoint", "save_checkpoint", "normalized_model_config",
                 "file_sha256", "metadata_beside", "build_model", "load_model"):
        assert getattr(train_ckpt, name) is getattr(model_ckpt, name), name
    from graph_covis_pyg.training import loop

    assert loop.load_model is training.load_model is model_ckpt.load_model
    assert loop.build_model is training.build_model is model_ckpt.build_model
    from graph_covis_pyg import cli, predict_cli

    assert cli.UsageError is predict_cli.UsageError is errors.UsageError


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def module_import_graph(package: Path, lazy: bool = False) -> nx.DiGraph:
    """Edges ``a -> b`` for every module-level import of package module ``b`` by module ``a``.

    Imports inside functions (lazy imports) and under ``if TYPE_CHECKING:`` do not run when the
    module is imported, so they are not edges, unless ``lazy`` is true: then every import that can
    run (function-level ones too, not those under ``TYPE_CHECKING``) is an edge, and a cycle is a
    circle of modules that need each other, hidden or not by a lazy import. ``from pkg import name``
    is an edge to the submodule ``pkg.name`` when that is a module, else to ``pkg``.
    """
    root = package.parent
    modules: dict[str, tuple[Path, bool]] = {}
    for f in package.rglob("*.py"):
        parts = list(f.relative_to(root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        modules[".".join(parts[:-1] if is_pkg else parts)] = (f, is_pkg)
    graph = nx.DiGraph()
    graph.add_nodes_from(modules)

    def resolve(target: str) -> str | None:
        while target not in modules and "." in target:
            target = target.rpartition(".")[0]
        return target if target in modules else None

    for name, (path, is_pkg) in modules.items():
        here = name if is_pkg else name.rpartition(".")[0]

        def add(target: str | None) -> None:
            target = resolve(target) if target else None
            if target is not None and target != name:
                graph.add_edge(name, target)

        def visit(body: list[ast.stmt]) -> None:
            for node in body:
                if isinstance(node, ast.Import):
                    for alias in node.names:
                        add(alias.name)
                elif isinstance(node, ast.ImportFrom):
                    if node.level:
                        base = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                        mod = ".".join(base + ([node.module] if node.module else []))
                    else:
                        mod = node.module or ""
                    for alias in node.names:
                        add(f"{mod}.{alias.name}" if f"{mod}.{alias.name}" in modules else mod)
                elif isinstance(node, ast.If):
                    if not _is_type_checking(node.test):
                        visit(node.body)
                    visit(node.orelse)
                elif isinstance(node, ast.Try):
                    visit(node.body)
                    for handler in node.handlers:
                        visit(handler.body)
                    visit(node.orelse)
                    visit(node.finalbody)
                elif isinstance(node, (ast.With, ast.For, ast.While)):
                    visit(node.body)
                elif lazy and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    visit(node.body)

        visit(ast.parse(path.read_text(), filename=str(path)).body)
    return graph


def test_the_checker_finds_a_cycle_and_ignores_lazy_imports(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("from .b import thing\n")
    (pkg / "a.py").write_text("from .sub import b\n")
    (pkg / "sub" / "b.py").write_text("from typing import TYPE_CHECKING\nimport pkg.c\nif TYPE_CHECKING:\n"
                                      "    from .. import a\nthing = 1\n")
    (pkg / "c.py").write_text("from pkg.sub.b import thing\n\ndef f():\n    from . import a\n")
    graph = module_import_graph(pkg)
    assert set(graph.edges) == {("pkg.a", "pkg.sub.b"), ("pkg.sub", "pkg.sub.b"), ("pkg.sub.b", "pkg.c"),
                                ("pkg.c", "pkg.sub.b")}
    assert sorted(map(sorted, nx.simple_cycles(graph))) == [["pkg.c", "pkg.sub.b"]]


def test_the_lazy_checker_sees_function_level_imports(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("class K:\n    def f(self):\n        from .a import x\n")
    assert nx.is_directed_acyclic_graph(module_import_graph(pkg))
    assert sorted(map(sorted, nx.simple_cycles(module_import_graph(pkg, lazy=True)))) == [["pkg.a", "pkg.b"]]


def test_no_circles_through_lazy_imports():
    graph = module_import_graph(PACKAGE, lazy=True)
    cycles = sorted(sorted(c) for c in nx.simple_cycles(graph) if not _package_init_cycle(c))
    assert cycles == [], f"import circles (function-level imports included): {cycles}"


def _package_init_cycle(cycle: list[str]) -> bool:
    """A package's ``__init__`` re-exporting a submodule that imports a sibling through the
    package (``from . import x``) is not a circle of two modules that need each other."""
    return len(cycle) == 2 and any(a.startswith(b + ".") or b.startswith(a + ".") for a, b in [cycle])


def private_imports(package: Path) -> list[str]:
    """``module: from X import _name`` for every import of an underscore name of another module
    of the package (dunder names and the package's private ``_warnings`` style modules aside)."""
    root = package.parent
    found = []
    for f in sorted(package.rglob("*.py")):
        rel = f.relative_to(root).as_posix()
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith(package.name)):
                for alias in node.names:
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        found.append(f"{rel}: from {'.' * node.level}{node.module or ''} import {alias.name}")
    return found


def test_no_private_names_across_modules(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("from .b import _hidden, public\nfrom . import _mod\n")
    assert private_imports(pkg) == ["pkg/a.py: from .b import _hidden", "pkg/a.py: from . import _mod"]
    assert private_imports(PACKAGE) == []


def test_no_import_cycles_between_the_package_modules():
    graph = module_import_graph(PACKAGE)
    assert graph.number_of_edges() > 50  # the parser sees the package's imports
    assert ("graph_covis_pyg.predict_cli", "graph_covis_pyg.errors") in graph.edges
    cycles = sorted(sorted(c) for c in nx.simple_cycles(graph))
    assert cycles == [], f"import cycles (module-level imports): {cycles}"


@pytest.mark.parametrize("module", ["graph_covis_pyg.data.images", "graph_covis_pyg.data.zind",
                                    "graph_covis_pyg.predict_cli", "graph_covis_pyg.cli"])
def test_each_module_imports_first(module):
    # a cycle hidden by import order shows when the module is the first one imported
    loaded = _loaded_after(f"import {module}")
    assert module in loaded
