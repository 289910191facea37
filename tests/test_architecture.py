"""The package's import graph runs one way: each layer imports only the layers before it (README §Architecture)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_cmdp"
LAYERS = [
    {"utils", "keys", "constraints", "launchers", "io", "conf"},
    {"optim"},
    {"objectives"},
    {"transforms"},
    {"envs"},
    {"exact"},
    {"modules"},
    {"estimators"},
    {"updates"},
    {"algorithms"},
    {"trainers"},
    {"analysis"},
    {"apps"},
]


def _layer(name: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if name in layer)


def test_no_module_imports_a_later_layer():
    upward = []
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE).parts
        if parts == ("__init__.py",):
            continue
        source = parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("torchrl_cmdp."):
                target = node.module.split(".")[1]
                if target != source and _layer(target) >= _layer(source):
                    upward.append(f"{path.relative_to(PACKAGE)} imports {node.module}")
    assert upward == []
