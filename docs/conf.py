"""Sphinx configuration of torchrl_cmdp's documentation site (docs/README in the index): the Markdown pages through
myst-parser, the API reference from each subpackage's ``__all__`` (autodoc + napoleon + autosummary). Built by
``sphinx-build -W -b html docs docs/_build/html`` (warnings are errors)."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

project = "torchrl_cmdp"
author = "The torchrl_cmdp developers"
copyright = "2026, The torchrl_cmdp developers"  # noqa: A001 - Sphinx's name
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.autosummary"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "api/generated/*.rst.txt"]
templates_path = ["_templates"]  # the class page lists only the attributes a class has (_templates/autosummary)
autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "none"  # the signatures show the types; the docstrings the meaning
napoleon_google_docstring = True
napoleon_numpy_docstring = False
myst_heading_anchors = 3
suppress_warnings = ["myst.header", "myst.xref_missing"]
html_theme = "alabaster"

#: the subpackages whose ``__all__`` is the public API, in the library's layer order
PACKAGES = (
    "constraints", "envs", "transforms", "modules", "objectives", "optim", "data", "estimators", "exact", "updates",
    "algorithms", "trainers", "io", "deploy",
)  # fmt: skip


def public_names(package: str) -> list[str]:
    module = importlib.import_module(f"torchrl_cmdp.{package}")
    names = getattr(module, "__all__", None)
    if names is None:  # a module without __all__: its classes and functions not starting with _
        own = module.__name__
        names = [n for n, v in vars(module).items() if not n.startswith("_") and getattr(v, "__module__", "") == own]
    # classes and functions get a page each; a constant (a dict of settings) is described in its module's docstring
    return sorted(n for n in names if callable(getattr(module, n)))


def write_api_pages() -> None:
    """``api/<package>.rst``: an autosummary of the package's public names (a page per name)."""
    api = Path(__file__).parent / "api"
    api.mkdir(exist_ok=True)
    index = ["API reference", "=============", "", ".. toctree::", "   :maxdepth: 1", ""]
    for package in PACKAGES:
        index.append(f"   {package}")
        names = public_names(package)
        lines = [f"torchrl_cmdp.{package}", "=" * (len(package) + 13), "", f".. automodule:: torchrl_cmdp.{package}",
                 "   :no-members:", "", f".. currentmodule:: torchrl_cmdp.{package}", "", ".. autosummary::",
                 "   :toctree: generated", "", *(f"   {n}" for n in names), ""]  # fmt: skip
        (api / f"{package}.rst").write_text("\n".join(lines))
    (api / "index.rst").write_text("\n".join(index) + "\n")


os.environ.setdefault("MUJOCO_GL", "egl")
write_api_pages()  # before autosummary reads them (it generates its stubs when the builder starts)
