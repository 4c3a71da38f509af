"""The PI GCS error codes that the emulator sets and the backend reports, and the backend's
exceptions.

A GCS controller keeps the code of the last error; ``ERR?`` returns it and resets it to 0.
The codes below are PI's (GCS 2.0, controller errors); the texts are qpucm's short
descriptions of them. The backend prefers PIPython's own text for any code it reports.
"""

from __future__ import annotations

from qpucm.exceptions import LinkError

NO_ERROR = 0
PARAM_SYNTAX = 1
UNKNOWN_COMMAND = 2
COMMAND_TOO_LONG = 3
MOVE_WITHOUT_REF_OR_NO_SERVO = 5
POS_OUT_OF_LIMITS = 7
VEL_OUT_OF_LIMITS = 8
SET_PIVOT_NOT_POSSIBLE = 9
STOPPED_BY_COMMAND = 10
INVALID_AXIS = 15
PARAM_OUT_OF_RANGE = 17

MEANINGS = {
    NO_ERROR: "no error",
    PARAM_SYNTAX: "parameter syntax error",
    UNKNOWN_COMMAND: "unknown command",
    COMMAND_TOO_LONG: "command too long or command buffer overrun",
    MOVE_WITHOUT_REF_OR_NO_SERVO: "move attempted on an unreferenced axis or with servo off",
    POS_OUT_OF_LIMITS: "position out of limits",
    VEL_OUT_OF_LIMITS: "velocity out of limits",
    SET_PIVOT_NOT_POSSIBLE: "pivot point set while U, V and W are not all 0",
    STOPPED_BY_COMMAND: "controller was stopped by command",
    INVALID_AXIS: "invalid axis identifier",
    PARAM_OUT_OF_RANGE: "parameter out of range",
}


def meaning(code: int) -> str:
    """qpucm's short text of a GCS error ``code`` (``"error <code>"`` for one it lacks)."""
    return MEANINGS.get(code, f"error {code}")


class PIControllerError(LinkError):
    """The PI controller reported a GCS error (``ERR?`` was not 0), or the connection to it
    was lost: the run stops with this one line.

    Attributes:
        code: the GCS error code (PIPython's negative codes are interface errors, e.g. -7,
            a timeout), or None for a lost connection without one.
        meaning: what the code means.
    """

    def __init__(self, where: str, action: str, code: int | None, meaning: str) -> None:
        self.code, self.meaning = code, meaning
        what = f"GCS error {code} ({meaning})" if code is not None else meaning
        on = f" on {action}" if action else ""
        super().__init__(f"PI controller at {where}: {what}{on}")
