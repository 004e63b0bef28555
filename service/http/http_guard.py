"""uvicorn's httptools protocol with the limits it lacks: request head size and field count, and timeouts for
a connection that is slow to send its head or body (or sends nothing at all).

Without them one client can hold the service's single event loop: a 50 MB header is parsed (and joined piece
by piece) as it arrives, and a connection that trickles its head or body stays open indefinitely. Here the
head is fed to the parser only up to ``max_header_bytes``; past that, or past ``max_header_count`` fields, the
request is answered 431 (414 while the URL is still being read) and the connection closed, before the rest is
read. A head not complete ``header_timeout_s`` after the connection opened or its last answer went out, and a
body not complete ``body_timeout_s`` after its head, end with 408 (when nothing was answered yet) and a
closed connection — the handler then sees the client as gone, as on any disconnect.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any

import httptools
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

REASONS = {
    408: b"Request Timeout",
    414: b"URI Too Long",
    431: b"Request Header Fields Too Large",
}


@dataclass(frozen=True)
class HttpLimits:
    max_header_bytes: int = 32_768
    max_header_count: int = 100
    header_timeout_s: float = 10.0
    body_timeout_s: float = 20.0


class _Refused(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """One HTTP/1.1 connection, with ``limits`` (set on the subclass that ``protocol_class`` makes)."""

    limits = HttpLimits()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._head_bytes = 0
        self._header_count = 0
        self._in_head = True
        self._in_url = True
        self._refused = False
        self._timer: asyncio.TimerHandle | None = None

    # ----- timers -----------------------------------------------------------------------------------

    def _arm(self, seconds: float, what: str) -> None:
        self._disarm()
        self._timer = self.loop.call_later(seconds, self._timed_out, what)

    def _disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _timed_out(self, what: str) -> None:
        self._timer = None
        if self.transport is None or self.transport.is_closing():
            return
        answered = self.cycle is not None and self.cycle.response_started and not self.cycle.response_complete
        if answered:
            self.transport.close()  # an answer is under way: it cannot be replaced by a 408
        else:
            self._refuse(408, f"the request's {what} did not arrive in time")

    # ----- refusing ---------------------------------------------------------------------------------

    def _refuse(self, status: int, message: str) -> None:
        """Answer ``status`` with ``message`` and close the connection; nothing more of it is read."""
        self._refused = True
        self._disarm()
        if self.transport.is_closing():
            return
        body = message.encode("ascii", "replace")
        head = [b"HTTP/1.1 %d %s\r\n" % (status, REASONS[status])]
        for name, value in self.server_state.default_headers:
            head.extend([name, b": ", value, b"\r\n"])
        head.append(b"content-type: text/plain; charset=utf-8\r\ncontent-length: %d\r\nconnection: close\r\n\r\n"
                    % len(body))
        self.transport.write(b"".join(head) + body)
        self.transport.close()

    # ----- protocol ---------------------------------------------------------------------------------

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm(self.limits.header_timeout_s, "head")

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        self._unset_keepalive_if_required()
        view = memoryview(data)
        while view and not self._refused:
            if self._in_head:
                room = self.limits.max_header_bytes - self._head_bytes
                if room <= 0:
                    if self._in_url:
                        self._refuse(414, f"the request's URL is longer than {self.limits.max_header_bytes} bytes")
                    else:
                        self._refuse(431, f"the request's head is longer than {self.limits.max_header_bytes} "
                                     "bytes")
                    return
                piece, view = view[:room], view[room:]
                self._head_bytes += len(piece)
            else:
                piece, view = view, view[len(view):]
            if not self._feed(bytes(piece)):
                return

    def _feed(self, data: bytes) -> bool:
        """Feed the parser as uvicorn does; False once the connection is done with (refused, upgraded)."""
        try:
            self.parser.feed_data(data)
        except httptools.HttpParserError as error:
            refused = error.__context__
            if isinstance(refused, _Refused):
                self._refuse(refused.status, refused.message)
            else:
                self.logger.warning("Invalid HTTP request received.")
                self._refused = True
                self._disarm()
                self.send_400_response("Invalid HTTP request received.")
            return False
        except httptools.HttpParserUpgrade:
            self._disarm()
            if self._should_upgrade():
                self.handle_websocket_upgrade()
            else:
                self._unsupported_upgrade_warning()
            return False
        return not self.transport.is_closing()

    def on_message_begin(self) -> None:
        self._in_head = True
        self._in_url = True
        self._head_bytes = 0
        self._header_count = 0
        super().on_message_begin()

    def on_header(self, name: bytes, value: bytes) -> None:
        self._in_url = False
        self._header_count += 1
        if self._header_count > self.limits.max_header_count:
            raise _Refused(431, f"the request has more than {self.limits.max_header_count} header fields")
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._in_head = False
        self._in_url = False
        if self._has_body():
            self._arm(self.limits.body_timeout_s, "body")
        else:
            self._disarm()
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._disarm()
        super().on_message_complete()
        if self.cycle is not None and self.cycle.response_complete:  # answered before its body was all read
            self._arm(self.limits.header_timeout_s, "head")

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing() and self._timer is None:
            self._arm(self.limits.header_timeout_s, "head")

    def _has_body(self) -> bool:
        for name, value in self.headers:
            if name == b"transfer-encoding" or (name == b"content-length" and value.strip() not in (b"", b"0")):
                return True
        return False


def protocol_class(limits: HttpLimits) -> type[GuardedHttpToolsProtocol]:
    """The protocol class for uvicorn's ``http=`` with these limits."""
    return type("GuardedHttpToolsProtocol", (GuardedHttpToolsProtocol,), {"limits": limits})
