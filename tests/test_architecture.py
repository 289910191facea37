"""The import graph runs one way: each layer of the library imports only the layers before it, the library never
imports the reproduction package, and ``import torchrl_cmdp`` loads no Hydra (README §Architecture)."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torchrl_cmdp"
LAYERS = [
    {"utils", "keys", "constraints", "io", "conf", "streams"},
    {"optim"},
    {"objectives"},
    {"transforms"},
    {"envs"},
    {"exact"},
    {"modules"},
    {"data"},
    {"estimators"},
    {"updates"},
    {"algorithms"},
    {"trainers"},
    {"deploy"},
]


def _layer(name: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if name in layer)


def _imports(path: Path) -> list[str]:
    return [
        node.module
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ImportFrom) and node.module
    ] + [
        alias.name
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Import)
        for alias in node.names
    ]


def test_no_module_imports_a_later_layer():
    upward = []
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).parts
        if parts == ("__init__.py",):
            continue
        source = parts[0].removesuffix(".py")
        for module in _imports(path):
            if module.startswith("torchrl_cmdp."):
                target = module.split(".")[1]
                if target != source and _layer(target) >= _layer(source):
                    upward.append(f"{path.relative_to(PACKAGE)} imports {module}")
            if module.split(".")[0] in ("reproduction", "hydra", "omegaconf"):
                upward.append(f"{path.relative_to(PACKAGE)} imports {module}")
    assert upward == []


def test_importing_the_library_loads_no_hydra():
    code = (
        "import importlib, pkgutil, sys, torchrl_cmdp\n"
        "for m in pkgutil.walk_packages(torchrl_cmdp.__path__, 'torchrl_cmdp.'): importlib.import_module(m.name)\n"
        "print(sorted(m for m in sys.modules if m.startswith(('hydra', 'omegaconf'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert out.strip() == "[]"


def test_no_function_of_the_update_and_trainer_layers_is_over_60_lines():
    """Small pieces with one job (issue #41): every function or method in ``updates/`` and ``trainers/`` fits on a
    screen, docstring included."""
    long = []
    for folder in ("updates", "trainers"):
        for path in sorted((PACKAGE / folder).glob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    length = node.end_lineno - node.lineno + 1
                    if length > 60:
                        long.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name} ({length} lines)")
    assert long == []
