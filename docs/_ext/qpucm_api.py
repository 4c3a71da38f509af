"""Two directives that keep the reference in step with the code, without edits to ``docs/``:

* ``.. qpucm-modules:: qpucm.area``: one section per module of a package, each its
  automodule, so a module added to ``qpucm/`` is in the reference (and its docstrings are
  under ``-W``);
* ``.. qpucm-exports::``: a table of ``qpucm.__all__``, each name linked to where it is
  defined, with its docstring's first paragraph.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from typing import Any

from docutils import nodes
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective


def module_names(package: str) -> list[str]:
    """The importable modules of ``package`` (not its sub-packages, not ``_private`` ones)."""
    pkg = importlib.import_module(package)
    found = pkgutil.iter_modules(pkg.__path__)
    return sorted(f"{package}.{m.name}" for m in found if not m.ispkg and m.name[0] != "_")


def module_sections(package: str) -> str:
    """reStructuredText: a titled ``automodule`` with its members for each module."""
    lines: list[str] = []
    for name in module_names(package):
        title = f"``{name}``"
        lines += [title, "-" * len(title), "", f".. automodule:: {name}", "   :members:", ""]
    return "\n".join(lines)


class QpucmModules(SphinxDirective):
    """The directive: its one argument is a package's dotted name."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        package = self.arguments[0]
        for name in module_names(package):  # rebuild the page when a module changes
            module = importlib.import_module(name)
            if module.__file__:
                self.env.note_dependency(module.__file__)
        return self.parse_text_to_nodes(module_sections(package), allow_section_headings=True)


def summary(obj: object) -> str:
    """The first paragraph of ``obj``'s docstring, on one line."""
    doc = inspect.getdoc(obj) or ""
    return " ".join(doc.split("\n\n")[0].split())


def exports_table() -> str:
    """reStructuredText: a list-table of ``qpucm.__all__`` (the version left out)."""
    import qpucm

    lines = [".. list-table::", "   :header-rows: 1", "   :widths: 25 75", ""]
    lines += ["   * - name", "     - what it is"]
    for name in qpucm.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(qpucm, name)
        target = f"{obj.__module__}.{obj.__qualname__}"
        lines += [f"   * - :py:obj:`qpucm.{name} <{target}>`", f"     - {summary(obj)}"]
    return "\n".join(lines) + "\n"


class QpucmExports(SphinxDirective):
    """The table of the public API; no argument."""

    def run(self) -> list[nodes.Node]:
        return self.parse_text_to_nodes(exports_table())


#: Sphinx 9 prints an aliased annotation nested in a generic (``Callable[[Array], Array]``)
#: as ``TypeAliasForwardRef('Array')``
_ALIAS_REPR = re.compile(r"TypeAliasForwardRef\('([^']*)'\)")


def plain_aliases(
    app: Sphinx,
    what: str,
    name: str,
    obj: object,
    options: object,
    signature: str | None,
    return_annotation: str | None,
) -> tuple[str | None, str | None]:
    """``autodoc-process-signature``: the alias's own name in place of its repr."""

    def clean(text: str | None) -> str | None:
        return None if text is None else _ALIAS_REPR.sub(r"\1", text)

    return clean(signature), clean(return_annotation)


def setup(app: Sphinx) -> dict[str, Any]:
    app.connect("autodoc-process-signature", plain_aliases)
    app.add_directive("qpucm-modules", QpucmModules)
    app.add_directive("qpucm-exports", QpucmExports)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
