"""The controller-robot link: a robot server behind ZeroMQ, and a drive that talks to it.

* :mod:`qpucm.link.protocol`: the versioned message format (docs/link-protocol.md);
* :mod:`qpucm.link.transport`: the ZeroMQ sockets, their timeouts and the key check;
* :mod:`qpucm.link.keys`: CURVE key files (``qpucm keys``) and the allowed clients;
* :mod:`qpucm.link.server`: :class:`RobotServer` (robot + drive + watchdog);
* :mod:`qpucm.link.limits`: what an ``init`` or a command may ask of the robot;
* :mod:`qpucm.link.process`: :class:`ServerProcess` (a server in a child process);
* :mod:`qpucm.link.client`: :class:`RemoteDrive`, the same interface as
  :class:`qpucm.robots.base.Drive`;
* :mod:`qpucm.link.cli`: ``qpucm serve``, ``qpucm keys`` and :func:`link_drive` for
  ``qpucm run --link``.
"""

from qpucm.link.client import LinkClient, RemoteDrive
from qpucm.link.keys import ClientKeys, KeyFolder, ServerKeys
from qpucm.link.process import ServerProcess
from qpucm.link.protocol import MAX_FRAME, VERSION, ProtocolError
from qpucm.link.server import RobotServer

__all__ = [
    "MAX_FRAME",
    "VERSION",
    "ClientKeys",
    "KeyFolder",
    "LinkClient",
    "ProtocolError",
    "RemoteDrive",
    "RobotServer",
    "ServerKeys",
    "ServerProcess",
]
