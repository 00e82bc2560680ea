"""A listening TCP socket for pyserial's `socket://HOST:PORT`; one client at a time, the next one
is accepted when it leaves."""
from __future__ import annotations

import selectors
import socket

from rigcore.errors import UserError

from .base import FdByteLink, Link, Transport


def parse_host_port(text: str, option: str = "--tcp") -> tuple[str, int]:
    """'HOST:PORT' (HOST may be empty for 127.0.0.1; PORT 0 picks a free port)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        raise UserError(f"{option}: expected HOST:PORT, got {text!r}")
    try:
        port_n = int(port)
    except ValueError:
        raise UserError(f"{option}: port {port!r} is not a number") from None
    if not 0 <= port_n <= 65535:
        raise UserError(f"{option}: port {port_n} out of range 0..65535")
    return host.strip("[]") or "127.0.0.1", port_n


def listen(address: str) -> "TcpTransport":
    """A TcpTransport on 'HOST:PORT' (`rig mock --tcp`)."""
    return TcpTransport(*parse_host_port(address))


SEND_BUFFER_BYTES = 256 * 1024
"""Kernel send buffer of a client's socket: bounds how far the model runs ahead of the host in
as-fast-as-possible mode (autotuned buffers grow to megabytes)."""


class TcpTransport(Transport):
    """`--tcp HOST:PORT`; `url` is `socket://HOST:PORT` with the port actually bound."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise UserError(f"--tcp: cannot bind {host}:{port}: {exc.strerror}") from None
        self._sock.listen(1)
        self._sock.setblocking(False)
        bound_host, bound_port = self._sock.getsockname()[:2]
        shown = f"[{bound_host}]" if family == socket.AF_INET6 else bound_host
        self.url = f"socket://{shown}:{bound_port}"
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._sock, selectors.EVENT_READ)

    def accept(self, timeout_s: float) -> Link | None:
        if not self._sel.select(max(timeout_s, 0.0)):
            return None
        try:
            conn, _ = self._sock.accept()
        except BlockingIOError:
            return None
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        return FdByteLink(conn.fileno(), conn.recv, conn.send, on_close=conn.close)

    def close(self) -> None:
        self._sel.close()
        self._sock.close()
