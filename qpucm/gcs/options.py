"""The options of ``robot: {type: pi-gcs, host: 127.0.0.1, port: 50000, ...}``, checked when
a scenario is loaded (this module needs nothing above :mod:`qpucm.fields`, so that the robot
spec may import it; :mod:`qpucm.gcs.backend` uses them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from qpucm.exceptions import ConfigError, quote
from qpucm.fields import Fields

#: The ``type`` of a PI GCS robot in a scenario.
PI_GCS_TYPE = "pi-gcs"


@dataclass(frozen=True)
class PIGCSOptions:
    """How to reach and drive the controller (``robot: {type: pi-gcs, ...}``).

    Attributes:
        host, port: the controller's TCP address (PI's default port is 50000).
        velocity_mm_s: the system velocity sent with VLS, mm/s.
        timeout_s: how long PIPython waits for a reply, s.
        settle_timeout_s: how long to wait for ONT? after a MOV (wall clock), s.
        poll_s: wall s between two ONT? polls (0: poll again at once).
    """

    host: str = "127.0.0.1"
    port: int = 50000
    velocity_mm_s: float = 20.0
    timeout_s: float = 2.0
    settle_timeout_s: float = 60.0
    poll_s: float = 0.0


def parse_pi_gcs(raw: Any, field: str = "robot") -> PIGCSOptions:
    """The options of a ``robot: {type: pi-gcs, host, port, ...}`` mapping.

    Raises:
        ConfigError: naming the bad key and what is allowed.
    """
    f = Fields(raw, field)
    f.string("type", choices=(PI_GCS_TYPE,))
    host = f.string("host", "127.0.0.1")
    if not host or len(host) > 253 or any(c.isspace() for c in host):
        raise ConfigError(f.name("host"), f"must be an IP address or host name, got {quote(host)}")
    options = PIGCSOptions(
        host=host,
        port=f.integer("port", 50000, minimum=1, maximum=65535),
        velocity_mm_s=f.number("velocity_mm_s", 20.0, positive=True, maximum=1000.0, unit="mm/s"),
        timeout_s=f.number("timeout_s", 2.0, positive=True, maximum=600.0, unit="s"),
        settle_timeout_s=f.number(
            "settle_timeout_s", 60.0, positive=True, maximum=3600.0, unit="s"
        ),
        poll_s=f.number("poll_s", 0.0, minimum=0.0, maximum=1.0, unit="s"),
    )
    f.done()
    return options
