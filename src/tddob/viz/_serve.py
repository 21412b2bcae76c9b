"""Child-process entry point: ``python -m tddob.viz._serve`` runs meshcat's server on 127.0.0.1.

Kept apart from ``_server`` (which the package imports) so that ``-m`` runs it fresh.
"""

from __future__ import annotations

import socket
import sys
from typing import Any

HOST = "127.0.0.1"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _serve() -> None:  # pragma: no cover - runs in the child process
    import tornado.web
    from meshcat.servers import zmqserver

    listen = tornado.web.Application.listen

    def local_listen(self: Any, port: int, address: str = HOST, **kw: Any) -> Any:
        return listen(self, port, address=HOST, **kw)

    tornado.web.Application.listen = local_listen  # type: ignore[method-assign,assignment]
    sys.argv = [sys.argv[0], "--zmq-url", f"tcp://{HOST}:{_free_port()}"]
    zmqserver.main()


if __name__ == "__main__":
    _serve()
