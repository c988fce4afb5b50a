"""The viser 3D view, reached through the console: an HTTP and websocket proxy under /viz/.

Viser listens on 127.0.0.1 only. The browser loads ``/viz/?token=...`` in an
iframe; the proxy checks the token once, sets an HttpOnly cookie scoped to
/viz, and forwards the page, its assets and its websocket to the viser server.
Anyone without a valid token or cookie gets 401, like the REST API.
"""

from __future__ import annotations

import asyncio
import logging
from urllib.parse import urlencode
from typing import Awaitable, Callable

import httpx
from fastapi import APIRouter, HTTPException, Request, WebSocket, status
from fastapi.responses import Response
from starlette.websockets import WebSocketDisconnect

log = logging.getLogger(__name__)

COOKIE = "gf_viz"
_HOP = {"connection", "keep-alive", "transfer-encoding", "upgrade", "content-encoding", "content-length", "host"}

Authenticate = Callable[[str | None], Awaitable[bool]]
"""Returns True when the token (from ?token= or the cookie) belongs to a user allowed to view."""


def make_viz_router(get_port: Callable[[], int | None], authenticate: Authenticate) -> APIRouter:
    router = APIRouter(tags=["3d view"])

    async def _check(token: str | None) -> None:
        if not token or not await authenticate(token):
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a valid token is needed for the 3D view")

    @router.get("/viz/{path:path}", include_in_schema=False)
    async def viz_http(path: str, request: Request):
        token = request.query_params.get("token") or request.cookies.get(COOKIE)
        await _check(token)
        port = get_port()
        if port is None:
            raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, "the 3D view is not running")
        query = urlencode([(k, v) for k, v in request.query_params.multi_items() if k != "token"])
        url = f"http://127.0.0.1:{port}/{path}" + (f"?{query}" if query else "")
        async with httpx.AsyncClient(timeout=10.0) as client:
            try:
                upstream = await client.get(url, headers={"accept-encoding": "identity"})
            except httpx.HTTPError as exc:
                raise HTTPException(status.HTTP_502_BAD_GATEWAY, f"3D view unreachable: {exc}") from None
        headers = {k: v for k, v in upstream.headers.items() if k.lower() not in _HOP}
        resp = Response(content=upstream.content, status_code=upstream.status_code, headers=headers)
        if request.query_params.get("token"):
            resp.set_cookie(COOKIE, token, httponly=True, samesite="strict", path="/viz")
        return resp

    async def _pump_ws(ws: WebSocket, port: int):
        import websockets

        sub = ws.headers.get("sec-websocket-protocol")
        protocols = [p.strip() for p in sub.split(",")] if sub else None
        async with websockets.connect(
            f"ws://127.0.0.1:{port}/", subprotocols=protocols, max_size=None, open_timeout=10
        ) as upstream:
            await ws.accept(subprotocol=upstream.subprotocol)

            async def down():
                async for msg in upstream:
                    if isinstance(msg, bytes):
                        await ws.send_bytes(msg)
                    else:
                        await ws.send_text(msg)

            async def up():
                while True:
                    m = await ws.receive()
                    if m["type"] == "websocket.disconnect":
                        return
                    if m.get("bytes") is not None:
                        await upstream.send(m["bytes"])
                    elif m.get("text") is not None:
                        await upstream.send(m["text"])

            tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
            done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for t in pending:
                t.cancel()

    @router.websocket("/viz/")
    @router.websocket("/viz")
    async def viz_ws(ws: WebSocket):
        token = ws.query_params.get("token") or ws.cookies.get(COOKIE)
        if not token or not await authenticate(token):
            await ws.close(code=4401)
            return
        port = get_port()
        if port is None:
            await ws.close(code=1013)
            return
        try:
            await _pump_ws(ws, port)
        except (WebSocketDisconnect, OSError) as exc:
            log.debug("viz websocket closed: %s", exc)
        except Exception as exc:  # the upstream closing is normal; never crash the server
            log.debug("viz websocket ended: %r", exc)

    return router
