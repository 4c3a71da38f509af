"""``mypy --strict`` passes on the public API: ``tests/typing/public_api.py`` uses every name of
``qpucm.__all__`` the way the README and the guides do. qpucm's own modules are read for
their types but graded by ``mypy qpucm`` (CI's settings), not here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import qpucm

ROOT = Path(__file__).resolve().parents[1]
USER_PROGRAM = ROOT / "tests" / "typing" / "public_api.py"


def test_the_user_program_uses_every_public_name() -> None:
    text = USER_PROGRAM.read_text("utf-8")
    unused = [n for n in qpucm.__all__ if f"qpucm.{n}" not in text]
    assert not unused, f"add a use of {', '.join(unused)} to {USER_PROGRAM.name}"


def test_mypy_strict_passes_on_the_public_api() -> None:
    command = [sys.executable, "-m", "mypy", "--strict", "--follow-imports=silent"]
    done = subprocess.run(
        [*command, str(USER_PROGRAM)], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stdout + done.stderr
