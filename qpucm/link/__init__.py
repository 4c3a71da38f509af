"""The controller-robot link: a robot server behind a socket, and a drive that talks to it.

* :mod:`qpucm.link.protocol`: the versioned wire format (docs/link-protocol.md);
* :mod:`qpucm.link.server`: :class:`RobotServer` (sockets, robot + drive + watchdog);
* :mod:`qpucm.link.limits`: what an ``init`` or a command may ask of the robot;
* :mod:`qpucm.link.process`: :class:`ServerProcess` (a server in a child process);
* :mod:`qpucm.link.client`: :class:`RemoteDrive`, the same interface as
  :class:`qpucm.robots.base.Drive`;
* :mod:`qpucm.link.cli`: ``qpucm serve`` and :func:`link_drive` for ``qpucm run --link``.
"""

from qpucm.link.client import LinkClient, RemoteDrive
from qpucm.link.process import ServerProcess
from qpucm.link.protocol import MAX_FRAME, VERSION, ProtocolError
from qpucm.link.server import RobotServer

__all__ = [
    "MAX_FRAME",
    "VERSION",
    "LinkClient",
    "ProtocolError",
    "RemoteDrive",
    "RobotServer",
    "ServerProcess",
]
