"""A meshcat "window" that needs no server: it records commands and writes static HTML.

meshcat 0.3.2's ``Visualizer.static_html()`` asks the zmq server for the scene (the
server keeps a tree of the last object/transform/properties/animation per path and
inlines ``main.min.js``), so it needs a running server process. :class:`Recorder`
keeps the same tree in-process and renders the same page, with three differences:

* commands are decoded synchronously (``atob``) instead of through
  ``fetch("data:...")``, so the scene is complete when the page's script ends;
* the page never calls ``viewer.connect()`` (no websocket) and disables it;
* a Content-Security-Policy forbids every network fetch (only inline script, inline
  style, data: and blob: URLs), so even a library inside ``main.min.js`` cannot reach out.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

__all__ = ["Recorder", "TeeWindow", "static_html", "srcdoc_iframe"]

_CSP = ("default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; "
        "style-src 'unsafe-inline'; img-src data: blob:; media-src data: blob:; "
        "connect-src data: blob:; worker-src blob:; font-src data:")


class _Node:
    __slots__ = ("children", "object", "properties", "transform")

    def __init__(self) -> None:
        self.children: dict[str, _Node] = {}
        self.object: bytes | None = None
        self.properties: list[bytes] = []
        self.transform: bytes | None = None

    def find(self, parts: list[str]) -> _Node:
        node = self
        for p in parts:
            node = node.children.setdefault(p, _Node())
        return node

    def walk(self) -> Any:
        yield self
        for c in self.children.values():
            yield from c.walk()


class Recorder:
    """Stands in for ``meshcat.visualizer.ViewerWindow``: ``send(command)`` records.

    Use as ``meshcat.Visualizer(window=Recorder())``; nothing is started or opened.
    """

    def __init__(self) -> None:
        self.tree = _Node()
        self.animation: bytes | None = None
        self.extra_js: list[str] = []

    # the ViewerWindow interface that Visualizer uses
    def send(self, command: Any) -> None:
        import umsgpack

        data = command.lower()
        packed = umsgpack.packb(data)
        kind = data["type"]
        parts = [p for p in str(data.get("path", "")).split("/") if p]
        if kind == "set_object":
            node = self.tree.find(parts)
            node.object = packed
            node.properties = []
        elif kind == "set_transform":
            self.tree.find(parts).transform = packed
        elif kind == "set_property":
            self.tree.find(parts).properties.append(packed)
        elif kind == "set_animation":
            self.animation = packed
        elif kind == "delete":
            if parts:
                parent = self.tree.find(parts[:-1])
                parent.children.pop(parts[-1], None)
            else:
                self.tree = _Node()
        else:
            raise ValueError(f"Recorder: unsupported meshcat command {kind!r}")

    def get_scene(self) -> str:
        return static_html(self.commands(), extra_js="\n".join(self.extra_js))

    def close(self) -> None:  # Visualizer.close() calls window.close()
        pass

    def commands(self) -> list[bytes]:
        """The msgpack'd commands that rebuild the scene, in replay order."""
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

    def paths(self) -> list[str]:
        """Every path that has an object, as ``/a/b/c``."""
        found: list[str] = []

        def rec(node: _Node, prefix: str) -> None:
            if node.object is not None:
                found.append(prefix or "/")
            for k, c in node.children.items():
                rec(c, f"{prefix}/{k}")

        rec(self.tree, "")
        return found


class TeeWindow:
    """Sends every command to a live meshcat window and to a :class:`Recorder`."""

    def __init__(self, live: Any, recorder: Recorder) -> None:
        self.live = live
        self.recorder = recorder

    def send(self, command: Any) -> None:
        self.recorder.send(command)
        self.live.send(command)

    def get_scene(self) -> str:
        return self.recorder.get_scene()

    def close(self) -> None:
        pass


def viewer_js_path() -> Path:
    import meshcat

    return Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"


def static_html(commands: list[bytes], *, title: str = "tddob - meshcat",
                extra_js: str = "") -> str:
    """A self-contained page that replays ``commands`` in meshcat's bundled viewer."""
    js = viewer_js_path().read_text(encoding="utf-8")
    if "</script" in js.lower():  # cannot happen with meshcat 0.3.2's bundle; guard the inline
        js = js.replace("</script", "<\\/script").replace("</SCRIPT", "<\\/SCRIPT")
    blobs = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    return f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{_CSP}">
<title>{html.escape(title)}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
viewer.connect = function () {{ console.info("tddob: static page, no websocket"); }};
(function () {{
  var blobs = {blobs};
  for (var i = 0; i < blobs.length; i++) {{
    var bin = atob(blobs[i]);
    var bytes = new Uint8Array(bin.length);
    for (var j = 0; j < bin.length; j++) bytes[j] = bin.charCodeAt(j);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
{extra_js}
</script>
</body>
</html>
"""


def srcdoc_iframe(page: str, *, height: int = 480) -> str:
    """An ``<iframe srcdoc>`` holding ``page``: it keeps working after the kernel stops."""
    doc = page.replace("&", "&amp;").replace('"', "&quot;")
    return (f'<div style="height: {int(height)}px; width: 100%; overflow: hidden; resize: both">'
            f'<iframe srcdoc="{doc}" style="width: 100%; height: 100%; border: none" '
            'sandbox="allow-scripts"></iframe></div>')
