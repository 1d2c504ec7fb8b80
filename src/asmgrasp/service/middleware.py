"""The ASGI middleware that bounds a request's body before the app reads it: in time
(:class:`BodyTimeout`: 408) and in size (:class:`BodyLimit`: 413), each answering and closing the
connection itself. The "Time" paragraph of :mod:`asmgrasp.service.app` says why."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]


#: The largest JSON (or other non-multipart) request body, bytes: a plan's request with a 16 KiB cell file is 20 KiB.
MAX_JSON_BYTES = 1 * 2**20
#: What a multipart upload may carry beyond the file itself (its boundaries and form fields), bytes.
MULTIPART_SLACK = 64 * 2**10


async def _answer_and_close(send: Send, status: int, detail: str) -> None:
    """A JSON answer ``{"detail": ...}`` with ``connection: close`` (the server then closes the
    connection), sent by a middleware before the app has answered."""
    import json

    body = json.dumps({"detail": detail}, separators=(",", ":")).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), (b"connection", b"close")]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body, "more_body": False})


class BodyTimeout:
    """ASGI middleware: each read of a request's body waits at most ``timeout_s`` and the whole body
    at most ``4 * timeout_s``; past that it answers 408 (``connection: close``, so the server closes
    the connection) and tells the app the client went away. Reads after the body is complete (an
    app waiting for a disconnect) are left alone."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]], timeout_s: float) -> None:
        self.app, self.timeout_s = app, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 4 * self.timeout_s
        state = {"body_done": False, "timed_out": False, "started": False}

        async def timed_receive() -> Message:
            if state["timed_out"]:
                return {"type": "http.disconnect"}
            if state["body_done"]:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), max(0.0, min(self.timeout_s, deadline - loop.time())))
            except TimeoutError:
                state["timed_out"] = True
                if not state["started"]:
                    state["started"] = True
                    await _answer_and_close(send, 408, "the request body did not arrive in time")
                return {"type": "http.disconnect"}
            if message.get("type") != "http.request" or not message.get("more_body", False):
                state["body_done"] = True
            return message

        async def tracked_send(message: Message) -> None:
            if state["timed_out"]:
                return  # the 408 has gone: what the app answers to the "disconnect" goes nowhere
            if message.get("type") == "http.response.start":
                state["started"] = True
            await send(message)

        try:
            await self.app(scope, timed_receive, tracked_send)
        except Exception:
            if not state["timed_out"]:
                raise  # an app's failure after a timeout is its reaction to the disconnect


class BodyLimit:
    """ASGI middleware: a request body over its limit is answered 413 before the app reads it
    whole: at once when its ``content-length`` says so, else as soon as what has arrived passes the
    limit (``connection: close``; the app is told the client went away). JSON bodies may be
    ``json_bytes``, multipart uploads ``upload_bytes`` plus :data:`MULTIPART_SLACK`."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]], json_bytes: int, upload_bytes: int) -> None:
        self.app, self.json_bytes, self.upload_bytes = app, json_bytes, upload_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        multipart = headers.get(b"content-type", b"").lower().startswith(b"multipart/")
        limit = self.upload_bytes + MULTIPART_SLACK if multipart else self.json_bytes
        what = "an upload" if multipart else "a JSON body"
        state = {"seen": 0, "refused": False, "started": False}

        async def refuse() -> None:
            state["refused"] = True
            if state["started"]:
                return
            state["started"] = True
            await _answer_and_close(send, 413, f"{what} is limited to {limit} bytes; this request is larger")

        length = headers.get(b"content-length")
        if length is not None and length.strip().isdigit() and int(length) > limit:
            await refuse()
            return

        async def counted_receive() -> Message:
            if state["refused"]:
                return {"type": "http.disconnect"}
            message = await receive()
            if message.get("type") == "http.request":
                state["seen"] += len(message.get("body", b""))
                if state["seen"] > limit:
                    await refuse()
                    return {"type": "http.disconnect"}
            return message

        async def tracked_send(message: Message) -> None:
            if state["refused"]:
                return
            if message.get("type") == "http.response.start":
                state["started"] = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except Exception:
            if not state["refused"]:
                raise
