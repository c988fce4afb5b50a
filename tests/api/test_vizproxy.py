"""The 3D view is reached through the console: HTTP and websocket proxied under /viz, behind the login."""

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from grindforce.api.vizproxy import COOKIE, make_viz_router
from grindforce.viz.scene import ToolScene


@pytest.fixture(scope="module")
def client():
    scene = ToolScene()

    async def auth(token):
        return token == "good"

    app = FastAPI()
    app.include_router(make_viz_router(lambda: scene.port, auth))
    with TestClient(app) as c:
        yield c, scene
    scene.close()


def test_page_needs_a_token(client):
    c, _ = client
    assert c.get("/viz/").status_code == 401
    assert c.get("/viz/?token=bad").status_code == 401


def test_token_sets_a_cookie_and_serves_the_viser_client(client):
    c, _ = client
    r = c.get("/viz/?token=good")
    assert r.status_code == 200
    assert b"<html" in r.content[:2000].lower()
    assert r.cookies.get(COOKIE) == "good"
    # the cookie alone is enough afterwards (the viser client's own requests carry it)
    assert c.get("/viz/", cookies={COOKIE: "good"}).status_code == 200


def test_websocket_is_proxied_to_viser(client):
    c, scene = client
    c.cookies.clear()
    with pytest.raises(WebSocketDisconnect) as exc:
        with c.websocket_connect("/viz"):
            pass
    assert exc.value.code == 4401
    with c.websocket_connect("/viz?token=good", subprotocols=["viser-v1.1.1"]) as ws:
        first = ws.receive_bytes()  # viser's msgpack scene messages
        assert len(first) > 0
