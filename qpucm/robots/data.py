"""Where the robot descriptions live: ``robots/<name>/`` in the source tree, or
``qpucm/_robots/<name>/`` in an installed wheel (pyproject's ``force-include``)."""

from __future__ import annotations

from pathlib import Path

from qpucm.exceptions import UnknownNameError

_PACKAGE_DIR = Path(__file__).resolve().parent.parent


def robot_data_roots() -> list[Path]:
    """The folders that may hold robot descriptions, installed location first."""
    roots = [_PACKAGE_DIR / "_robots", _PACKAGE_DIR.parent / "robots"]
    return [r for r in roots if r.is_dir()]


def robot_data_names() -> list[str]:
    """Names of the robot folders found in :func:`robot_data_roots`, sorted."""
    names = {p.name for root in robot_data_roots() for p in root.iterdir() if p.is_dir()}
    return sorted(n for n in names if not n.startswith((".", "_")))


def robot_data_dir(name: str) -> Path:
    """The folder of robot ``name`` (e.g. ``"spacefab"``).

    Raises:
        UnknownNameError: no such folder; the message lists the valid names.
    """
    if isinstance(name, str) and name and "/" not in name and "\\" not in name:
        for root in robot_data_roots():
            candidate = root / name
            if candidate.is_dir() and not name.startswith((".", "_")):
                return candidate
    raise UnknownNameError("robot data", str(name), robot_data_names())
