"""A live meshcat server bound to 127.0.0.1 only, stopped when the ``with`` block ends.

meshcat 0.3.2's own launcher binds zmq to 127.0.0.1 but lets tornado listen on every
interface (``app.listen(port)`` without an address), and only kills the process at
interpreter exit. ``python -m tddob.viz._serve`` starts meshcat's bridge with tornado's
listen forced to 127.0.0.1 and zmq on a free 127.0.0.1 port; :func:`meshcat_server` launches it,
connects a ``meshcat.Visualizer`` and terminates the process (then kills it) on exit.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

from tddob.errors import SimulationError

__all__ = ["meshcat_server", "HOST"]

HOST = "127.0.0.1"


def _read_urls(proc: subprocess.Popen[bytes], deadline: float) -> dict[str, str]:
    """The ``zmq_url=`` and ``web_url=`` lines the server prints first (unbuffered reads)."""
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    found: dict[str, str] = {}
    buf = b""
    sel = selectors.DefaultSelector()
    sel.register(fd, selectors.EVENT_READ)
    try:
        while len(found) < 2:
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                raise SimulationError(f"viz: the meshcat server did not start (got "
                                      f"{sorted(found)}, exit code {proc.poll()})")
            if not sel.select(timeout=min(left, 0.5)):
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                continue
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for raw in lines:
                line = raw.decode("utf-8", "replace").strip()
                for key in ("zmq_url", "web_url"):
                    if line.startswith(key + "="):
                        found[key] = line[len(key) + 1:]
    finally:
        sel.close()
    return found


@contextlib.contextmanager
def meshcat_server(*, timeout: float = 20.0) -> Iterator[Any]:
    """Start a meshcat server on 127.0.0.1, yield a connected ``meshcat.Visualizer``.

    The server process (and its session) is terminated when the block exits, killed if
    it does not stop within 5 s; ``vis.url()`` is the page to open in a browser.

    Raises:
        SimulationError: the server did not report its URLs within ``timeout`` seconds.
    """
    import meshcat
    import zmq
    from meshcat.visualizer import ViewerWindow

    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-u", "-m", "tddob.viz._serve"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    window = None
    try:
        deadline = time.monotonic() + timeout
        urls = _read_urls(proc, deadline)
        zmq_url, web_url = urls["zmq_url"], urls["web_url"]
        window = ViewerWindow.__new__(ViewerWindow)  # skip its print and its own server launch
        window.server_proc = None
        window.zmq_url = zmq_url
        window.web_url = web_url
        window.connect_zmq()
        window.zmq_socket.setsockopt(zmq.LINGER, 0)
        window.server_pid = proc.pid  # type: ignore[attr-defined]
        vis = meshcat.Visualizer(window=window)
        yield vis
    finally:
        if window is not None and getattr(window, "zmq_socket", None) is not None:
            window.zmq_socket.close(linger=0)
        _stop(proc)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    if proc.stdout is not None:
        proc.stdout.close()
