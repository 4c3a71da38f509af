"""Sphinx configuration of qpucm's API reference (``sphinx-build -W -b html docs OUT``).

The reference is built from the package's Google-style docstrings (autodoc + napoleon); the
guides and the prose pages are Markdown (myst-parser). Warnings are errors in CI
(``tests/test_docs.py``), so a docstring that does not render fails the tests.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the source tree, whether or not qpucm is installed
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

import qpucm  # noqa: E402 - after the path is set

project = "qpucm"
author = "the qpucm authors"
copyright = "the qpucm authors, BSD-3-Clause"  # noqa: A001 - Sphinx's own name
release = version = qpucm.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "myst_parser",
    "qpucm_api",  # docs/_ext: every module of a package, the table of qpucm.__all__
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

# -- autodoc: members in source order, the types in the signatures ----------------------
autodoc_default_options = {
    "member-order": "bysource",
    # each name on the page of the module that defines it, not again where it is re-exported
    "ignore-module-all": True,
}
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = False  # True reads every source again: +10 s
autodoc_class_signature = "mixed"
# signatures say "Array" (qpucm.geometry.se3.Array), not numpy's expanded generic
autodoc_type_aliases = {"Array": "Array"}

# -- napoleon: the Google style the code uses; Attributes as fields, not as new objects --
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True  # "Attributes:" of a dataclass would otherwise duplicate its fields
napoleon_use_rtype = False
napoleon_attr_annotations = True

# -- myst: the guides and README-like pages ----------------------------------------------
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

# link-protocol.md shows JSON replies with "..." for the elided keys: not valid JSON, on
# purpose; Pygments then highlights it in relaxed mode, which is all that warning says.
suppress_warnings = ["misc.highlighting_failure"]

html_theme = "alabaster"
html_title = "qpucm reference"
html_static_path: list[str] = []
