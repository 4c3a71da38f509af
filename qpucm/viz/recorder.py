"""meshcat's viewer window without a server: the scene kept in memory, written as one page.

:class:`SceneRecorder` stands in for ``meshcat.visualizer.ViewerWindow``: it keeps the scene
tree the way meshcat's server does and writes it as one self-contained HTML page that embeds
meshcat's viewer script (:data:`_HTML`), so the page opens offline.
"""

from __future__ import annotations

import base64
from collections.abc import Iterator
from importlib import resources
from typing import Any

import umsgpack

from qpucm.exceptions import ConfigError


class _Node:
    __slots__ = ("children", "object", "properties", "transform", "animation")

    def __init__(self) -> None:
        self.children: dict[str, _Node] = {}
        self.object: bytes | None = None
        self.properties: list[bytes] = []
        self.transform: bytes | None = None
        self.animation: bytes | None = None

    def find(self, parts: list[str]) -> _Node:
        node = self
        for p in parts:
            node = node.children.setdefault(p, _Node())
        return node

    def walk(self) -> Iterator[_Node]:
        yield self
        for child in self.children.values():
            yield from child.walk()


class SceneRecorder:
    """A stand-in for ``meshcat.visualizer.ViewerWindow`` that keeps the scene in memory.

    ``meshcat.Visualizer(window=SceneRecorder())`` draws into it exactly as into a server;
    the recorder keeps the latest object, transform and properties of every node (as the
    meshcat server does) and :meth:`static_html` writes them into one page that embeds
    meshcat's viewer script, so the page opens offline with no server. The animation is
    replayed after every other command.
    """

    def __init__(self) -> None:
        self.tree = _Node()
        self.animation: bytes | None = None

    # The interface meshcat.Visualizer uses:
    def send(self, command: Any) -> None:
        """Apply a meshcat command object (``SetObject``, ``SetTransform``, ...)."""
        self.apply(command.lower())

    def get_scene(self) -> str:
        return self.static_html()

    def apply(self, data: dict[str, Any]) -> None:
        """Apply a lowered meshcat command (a dict with ``type`` and ``path``)."""
        kind = data["type"]
        parts = [p for p in str(data.get("path", "")).split("/") if p]
        blob = umsgpack.packb(data)
        if kind == "set_animation":
            self.animation = blob
            return
        if kind == "delete":
            if parts:
                parent = self.tree.find(parts[:-1])
                parent.children.pop(parts[-1], None)
            else:
                self.tree = _Node()
            return
        node = self.tree.find(parts)
        if kind == "set_object":
            node.object = blob
            node.properties = []
        elif kind == "set_transform":
            node.transform = blob
        elif kind == "set_property":
            node.properties.append(blob)
        else:
            raise ConfigError("meshcat command", f"unsupported type {kind!r}")

    def commands(self) -> list[bytes]:
        """The msgpack-encoded commands that rebuild the scene, in tree order."""
        out: list[bytes] = []
        for node in self.tree.walk():
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out

    def static_html(self, title: str = "qpucm", overlay: str = "", script: str = "") -> str:
        """The scene as a self-contained HTML page (meshcat's viewer inlined, no network).

        Args:
            title: the page title.
            overlay: HTML shown in a box at the bottom left (already escaped).
            script: extra JavaScript run after the scene is built (``viewer`` is in scope).
        """
        js = resources.files("meshcat").joinpath("viewer/dist/main.min.js").read_text("utf-8")
        blobs = ",\n".join('"' + base64.b64encode(b).decode("ascii") + '"' for b in self.commands())
        return _HTML.format(
            title=_escape(title),
            mainjs=js.replace("</script", "<\\/script"),
            commands=blobs,
            overlay=f'<div id="qpucm-overlay">{overlay}</div>' if overlay else "",
            script=script,
        )


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#qpucm-overlay {{ position: absolute; left: 8px; bottom: 8px; padding: 4px 8px;
  font: 12px/1.35 sans-serif; color: #222; background: rgba(255, 255, 255, 0.8); }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {{
  var blobs = [
{commands}
  ];
  for (var i = 0; i < blobs.length; i++) {{
    var bin = atob(blobs[i]);
    var bytes = new Uint8Array(bin.length);
    for (var k = 0; k < bin.length; k++) bytes[k] = bin.charCodeAt(k);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
{script}
</script>
</body>
</html>
"""
