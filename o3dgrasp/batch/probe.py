"""Is there a Dask scheduler at ``--scheduler``?  Asked before any work, in bounded time.

Dask's own client is a poor judge of an address where no scheduler runs: it waits about
ten minutes on an HTTP server (which waits for a request line that never comes), reads
a service's banner (``SSH-2.0-…``) as frame sizes and fails allocating exabytes, and
takes a missing scheduler file for an address without a port.  So the address is asked
here first, with a plain socket and a deadline:

1. a TCP connection (refused, unknown host, no answer: no scheduler);
2. for ``tcp://``: the greeting every Dask server sends as soon as it accepts a
   connection (a Dask frame: 8-byte length, frame count and sizes, a msgpack
   handshake), checked byte by byte before anything is believed — an HTTP server sends
   nothing, a banner has the wrong lengths;
3. our own handshake and one ``identity`` call: the answer must say ``Scheduler`` (a
   worker's or a nanny's address greets the same way but is not a scheduler).

``tls://``, ``ws://`` and ``wss://`` addresses get step 1 only (their greeting is
encrypted or framed otherwise); Dask's client then connects within ``timeout_s``.
"""

from __future__ import annotations

import json
import os
import re
import socket
import struct
import time
from pathlib import Path

from ..errors import InvalidInputError, SourceError

__all__ = ["is_address", "scheduler_address"]

#: ``tcp://host:port`` and the like (any scheme), or a bare ``host:port`` / ``[v6]:port``.
_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.\-]*)://(.*)$")
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.%\w]+\]|[^\s/\\:\[\]]+):(\d+)$")

#: Schemes whose first bytes are a Dask frame (the greeting is read and checked).
_FRAMED = ("tcp",)
_CONNECTED = ("tcp", "tls", "ws", "wss")

#: A Dask greeting is about 60 bytes; an identity answer without workers well under 1 kB.
_MAX_FRAME = 1 << 20

_Q = struct.Struct("<Q")


class _NotDask(Exception):
    """What the far end sent is not Dask's protocol (the message says what it sent)."""


def is_address(text: str) -> bool:
    """Whether ``--scheduler TEXT`` is an address (else a scheduler file), as the probe
    reads it: an existing file is a file; ``SCHEME://…`` and ``HOST:PORT`` are addresses."""
    if os.path.isfile(text):
        return False
    return bool(_SCHEME.match(text) or _HOST_PORT.match(text))


def scheduler_address(text: str, *, timeout_s: float = 10.0) -> str:
    """The address of the Dask scheduler ``--scheduler TEXT`` names, once it has answered.

    *text* is an address (``tcp://host:8786``, ``host:8786``) or a scheduler file
    (``dask scheduler --scheduler-file FILE``: JSON with an ``address``).  Everything
    is done within about *timeout_s*.

    Raises
    ------
    SourceError
        No such scheduler file, or no Dask scheduler answers at the address (the
        message, one line, names the address and what answered instead).
    InvalidInputError
        A scheduler file that is not JSON or names no address; an address without a port.
    """
    if is_address(text):
        _probe(text, timeout_s=timeout_s, where=f"--scheduler {text}")
        return text
    address = _read_scheduler_file(text)
    _probe(address, timeout_s=timeout_s, where=f"--scheduler {text}: its scheduler {address}")
    return address


def _read_scheduler_file(text: str) -> str:
    where = f"--scheduler {text}"
    p = Path(text)
    if not p.exists():
        raise SourceError(
            f"{where}: no such scheduler file (and not an address: tcp://HOST:PORT or HOST:PORT)"
        )
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SourceError(
            f"{where}: the scheduler file cannot be read ({exc.strerror or type(exc).__name__})"
        ) from None
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise InvalidInputError(
            f"{where}: not a Dask scheduler file (not JSON; `dask scheduler --scheduler-file` "
            "writes one)"
        ) from None
    address = doc.get("address") if isinstance(doc, dict) else None
    if not isinstance(address, str) or not address.strip():
        raise InvalidInputError(f"{where}: not a Dask scheduler file (no \"address\" in it)")
    return address.strip()


def _split(address: str, where: str) -> tuple[str, str, int] | None:
    """(scheme, host, port) of an address; None for a scheme without host and port."""
    m = _SCHEME.match(address)
    scheme, rest = (m.group(1).lower(), m.group(2)) if m else ("tcp", address)
    if scheme not in _CONNECTED:
        return None  # inproc://, ucx:// …: Dask's client alone judges those
    rest = rest.rstrip("/")
    hp = _HOST_PORT.match(rest)
    if hp is None:
        raise InvalidInputError(
            f"{where}: not a scheduler address with a port ({scheme}://HOST:PORT, e.g. "
            f"{scheme}://{rest or 'localhost'}:8786)"
        )
    host = hp.group(1)
    if host.startswith("["):
        host = host[1:-1]
    return scheme, host, int(hp.group(2))


def _probe(address: str, *, timeout_s: float, where: str) -> None:
    split = _split(address, where)
    if split is None:
        return
    scheme, host, port = split
    deadline = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except socket.gaierror:
        raise SourceError(f"{where}: no Dask scheduler answers (unknown host {host!r})") from None
    except TimeoutError:
        raise SourceError(
            f"{where}: no Dask scheduler answers (no answer in {timeout_s:g} s)"
        ) from None
    except OSError as exc:
        reason = (exc.strerror or type(exc).__name__).lower()
        raise SourceError(f"{where}: no Dask scheduler answers ({reason})") from None
    with sock:
        if scheme not in _FRAMED:
            return
        try:
            greeting = _read_frame(sock, deadline, timeout_s=timeout_s)
            if not (isinstance(greeting, dict) and "pickle-protocol" in greeting):
                raise _NotDask("it greets with a frame that is not Dask's handshake")
            mine = {
                "compression": None,
                "python": (3, 0, 0),
                "pickle-protocol": min(int(greeting["pickle-protocol"]), 5),
            }
            _send_frame(sock, mine)
            _send_frame(sock, {"op": "identity", "n_workers": 0, "reply": True})
            answer = _read_frame(sock, deadline, timeout_s=timeout_s)
            _send_frame(sock, {"op": "close", "reply": False})
        except _NotDask as exc:
            raise SourceError(f"{where}: not a Dask scheduler ({exc})") from None
        except OSError as exc:
            raise SourceError(
                f"{where}: not a Dask scheduler (the connection failed: "
                f"{(exc.strerror or type(exc).__name__).lower()})"
            ) from None
    kind = answer.get("type") if isinstance(answer, dict) else None
    if kind != "Scheduler":
        what = (
            f"a Dask {kind}, not a scheduler"
            if isinstance(kind, str) and kind
            else "not a Dask scheduler (it speaks Dask's protocol, but not as a scheduler: "
            "a worker's address?)"
        )
        raise SourceError(f"{where}: {what}; give the address `dask scheduler` prints")


def _recv_exactly(sock: socket.socket, n: int, deadline: float, *, timeout_s: float,
                  got: bytes = b"") -> bytes:
    data = bytearray(got)
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _NotDask(
                _what(bytes(data)) + f" in {timeout_s:g} s; a Dask scheduler greets at once"
            )
        sock.settimeout(left)
        try:
            chunk = sock.recv(min(65536, n - len(data)))
        except TimeoutError:
            continue
        if not chunk:
            raise _NotDask(_what(bytes(data), closed=True))
        data += chunk
    return bytes(data)


def _what(data: bytes, *, closed: bool = False) -> str:
    if not data:
        return "it closed the connection without a word" if closed else "it sent nothing"
    return f"it answered {_shown(data)}" + (" and closed the connection" if closed else "")


def _shown(data: bytes) -> str:
    text = data[:40].decode("ascii", "replace")
    text = "".join(c if c.isprintable() else "·" for c in text.rstrip("\r\n"))
    return repr(text + ("…" if len(data) > 40 else ""))


def _read_frame(sock: socket.socket, deadline: float, *, timeout_s: float):
    """One Dask message (its first frame, msgpack-decoded), checked before it is trusted."""
    head = _recv_exactly(sock, 8, deadline, timeout_s=timeout_s)
    (total,) = _Q.unpack(head)
    if not 16 <= total <= _MAX_FRAME:
        raise _NotDask(_what(head + _peek(sock)))
    body = _recv_exactly(sock, 8 + total, deadline, timeout_s=timeout_s, got=head)[8:]
    (count,) = _Q.unpack_from(body, 0)
    if not 1 <= count <= (total - 8) // 8:
        raise _NotDask(_what(head + body))
    sizes = struct.unpack_from(f"<{count}Q", body, 8)
    start = 8 + 8 * count
    if sum(sizes) != total - start:
        raise _NotDask(_what(head + body))
    first = body[start : start + sizes[0]]
    try:
        import msgpack

        return msgpack.unpackb(first, raw=False, strict_map_key=False)
    except Exception:  # noqa: BLE001 - anything that does not decode is not Dask's
        raise _NotDask(_what(head + body)) from None


def _peek(sock: socket.socket) -> bytes:
    """A few more bytes, if they are there already (to show what answered)."""
    sock.settimeout(0.05)
    try:
        return sock.recv(32)
    except OSError:
        return b""


def _send_frame(sock: socket.socket, message: dict) -> None:
    import msgpack

    frame = msgpack.packb(message, use_bin_type=True)
    prelude = _Q.pack(1) + _Q.pack(len(frame))
    sock.sendall(_Q.pack(len(prelude) + len(frame)) + prelude + frame)
