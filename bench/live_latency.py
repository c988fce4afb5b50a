"""End-to-end latency of the live stream and the loop's tick lateness under server load (issue 5).

Starts the real server (uvicorn, real worker, SQLite in a temp dir) as a subprocess, runs
passes on the simulated cell and measures:

1. latency from a sample's wall-clock time in the worker (it travels with each batch) to its
   arrival at a websocket client, p50 / p99 / max over every sample, with 1 and with 50 clients;
2. the loop's tick lateness (p50 / p99 / max, overruns) in three passes: nobody watching
   (the baseline), 50 websocket clients streaming, and 50 clients plus a REST client asking for
   run lists as fast as it can; printed with ratios against the baseline.

    python bench/live_latency.py [--seconds 20] [--clients 50] [--period 0.028] [--rest-rate 0]

``--period 0.004`` runs the simulated cell at 4 ms (RSI's cycle, issue 15): 250 samples/s to every
client. ``--rest-rate 200`` offers 200 run lists per second (0: one connection as fast as it can):
the REST client is a process of its own (so the 50 websocket clients of this process do not
hold its interpreter) with ``--rest-connections`` connections, each paced at its share of the
rate; it prints the rate it reached and its request latency. ``--only-loaded`` runs only the
baseline and the pass with every client and the REST client (a 10-minute measurement in 20),
``--only-clients`` the baseline and the pass with every client and no REST client.

Figures are printed, never asserted (the machine is shared). Targets: latency p99 < 60 ms;
tick lateness p99 < 0.5 ms with 50 clients and a busy REST client.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.server import Server  # noqa: E402  (the one server starter)
T = 0.028
"""s: the profile's ticks count 28 ms whatever the cell's period."""


def start_server(tmp: Path, period: float = T) -> Server:
    return Server(tmp, env={"GRINDFORCE_LOG_LEVEL": "warning", "GRINDFORCE_CELL__OPTIONS__PERIOD_S": repr(period)})


def pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


async def client(port, token, stop: asyncio.Event, latencies: list, run_id: str, period: float = T):
    """One websocket client; per received frame it keeps (received, the frame's server time, the batch's wall time,
    how many ticks each sample came before the batch's last): the arithmetic waits for the end of the pass, so this
    process's own work delays the receipt stamps as little as it can (:func:`split_latencies`)."""
    from websockets.asyncio.client import connect

    async with connect(f"ws://127.0.0.1:{port}/ws/live", max_size=None,
                       additional_headers={"Authorization": f"Bearer {token}"}) as ws:
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            now = time.time()
            frame = json.loads(msg)
            for ev in frame["events"]:
                if ev["type"] == "samples" and ev.get("wall") and ev.get("run_id") == run_id:
                    k = ev["columns"].index("k")
                    ks = [row[k] for row in ev["rows"]]
                    latencies.append((now, frame["sent"], ev["wall"], ks[-1], ks))
                if ev["type"] == "result" and ev.get("run_id") == run_id:
                    stop.set()


def split_latencies(frames: list, period: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample, ms: end to end (the sample's wall time in the worker to its receipt), in the server (to the
    frame that carried it being built: the worker's batch, the pipe, the 10 ms batching) and delivery (the frame
    built to received: the server's send, the socket and this process's event loop)."""
    total, server, delivery = [], [], []
    for now, sent, wall, k_last, ks in frames:
        born = wall - (k_last - np.asarray(ks, dtype=float)) * period
        total.append(now - born)
        server.append(sent - born)
        delivery.append(np.full(born.size, now - sent))
    if not total:
        return np.array([]), np.array([]), np.array([])
    return tuple(np.concatenate(x) * 1000.0 for x in (total, server, delivery))  # type: ignore[return-value]


def run_pass(api: httpx.Client, ids: dict) -> str:
    r = api.post("/api/runs", json=ids)
    r.raise_for_status()
    return str(r.json()["id"])


def wait_end(api, run_id, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        run = api.get(f"/api/runs/{run_id}").json()
        if run["status"] not in ("created", "running"):
            api.post("/api/cell/reset")
            return run
        time.sleep(0.2)
    raise RuntimeError("pass did not end")


def _rest_connection(base_url, headers, rate, offset, stop, out):
    """One keep-alive connection asking for run lists, paced at ``rate`` per second (0: flat out)."""
    lat = []
    with httpx.Client(base_url=base_url, headers=headers, timeout=10) as c:
        t0, i = time.monotonic() + offset, 0
        while not stop.is_set():
            if rate > 0:  # the i-th request at t0 + i / rate, however late the earlier ones came back
                time.sleep(max(0.0, t0 + i / rate - time.monotonic()))
            t = time.perf_counter()
            c.get("/api/runs", params={"limit": 50}).raise_for_status()
            lat.append(time.perf_counter() - t)
            i += 1
    out.extend(lat)


def _rest_process(base_url, headers, rate, connections, stop, queue):
    """The REST client's process: ``connections`` threads sharing ``rate``; puts (requests, seconds, latencies)."""
    outs = [[] for _ in range(connections)]
    share = rate / connections if rate > 0 else 0.0
    threads = [threading.Thread(target=_rest_connection,
                                args=(base_url, headers, share, (j / rate) if rate > 0 else 0.0, stop, outs[j]))
               for j in range(connections)]
    t0 = time.monotonic()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    lat = [x for o in outs for x in o]
    queue.put((len(lat), time.monotonic() - t0, lat))


class RestLoad:
    """The REST client beside the websocket clients, in a process of its own (spawned: no inherited loop)."""

    def __init__(self, api: httpx.Client, rate: float, connections: int):
        ctx = mp.get_context("spawn")
        self.stop_event, self.queue = ctx.Event(), ctx.Queue()
        conns = max(1, connections) if rate > 0 else 1
        self.proc = ctx.Process(target=_rest_process, daemon=True,
                                args=(str(api.base_url), dict(api.headers), rate, conns, self.stop_event, self.queue))
        self.proc.start()

    def stop(self) -> dict:
        self.stop_event.set()
        n, seconds, lat = self.queue.get(timeout=60)
        self.proc.join(10)
        ms = np.asarray(lat) * 1000.0
        return {"requests": n, "rate": n / seconds if seconds > 0 else 0.0,
                "p50_ms": pct(ms, 50), "p99_ms": pct(ms, 99)}


async def stream_pass(port, token, api, ids, n_clients, seconds, rest_hammer=False, period=T, rest_rate=0.0,
                      rest_connections=4):
    latencies: list[float] = []
    stop = asyncio.Event()
    # clients connect first, then the pass starts; run_id is filled in once known
    run_box = {}

    async def start_and_watch():
        await asyncio.sleep(0.5)
        run_box["id"] = await asyncio.to_thread(run_pass, api, ids)

    starter = asyncio.create_task(start_and_watch())
    await asyncio.sleep(0)
    await starter
    run_id = run_box["id"]
    rest = RestLoad(api, rest_rate, rest_connections) if rest_hammer else None
    tasks = [asyncio.create_task(client(port, token, stop, latencies, run_id, period)) for _ in range(n_clients)]
    try:
        await asyncio.wait_for(stop.wait(), timeout=seconds + 30)
    finally:
        stop.set()
        rest_figures = rest.stop() if rest else None
        await asyncio.gather(*tasks, return_exceptions=True)
    run = await asyncio.to_thread(wait_end, api, run_id, 30)
    return split_latencies(latencies, period), run, rest_figures


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each pass")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--period", type=float, default=T, help="the simulated cell's tick, s (0.004: RSI's)")
    ap.add_argument("--rest-rate", type=float, default=0.0,
                    help="run lists per second offered (0: one connection as fast as it can)")
    ap.add_argument("--rest-connections", type=int, default=4, help="the REST client's connections sharing the rate")
    ap.add_argument("--only-loaded", action="store_true",
                    help="only the baseline and the pass with every client and the REST client")
    ap.add_argument("--only-clients", action="store_true",
                    help="only the baseline and the pass with every client, no REST client (the stream's target)")
    args = ap.parse_args()
    ticks = int(args.seconds / T)  # of the profile's 28 ms: args.seconds at any period
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        server = start_server(tmp, args.period)
        proc, port, token = server.proc, server.port, server.token()
        try:
            api = httpx.Client(base_url=f"http://127.0.0.1:{port}", headers={"Authorization": f"Bearer {token}"},
                               timeout=10)
            prof = api.post("/api/profiles", json={"name": "bench", "profile": {
                "kind": "sinusoid", "amplitude": 5.0, "offset": 2.0, "frequency": 0.14, "ticks": ticks}}).json()["id"]
            cfg = api.post("/api/controller-configs", json={"name": "nl", "law": {"kind": "nonlinear"}}).json()["id"]
            model = api.get("/api/compliance-models").json()["items"][0]["id"]
            ids = {"profile_id": prof, "controller_config_id": cfg, "compliance_model_id": model}
            print(f"passes of {args.seconds:g} s on a {args.period * 1e3:g} ms cell "
                  f"({int(round(ticks * T / args.period))} ticks), server pid {proc.pid}")
            results = {}
            passes = [("baseline: nobody watching", 0, False), ("1 client", 1, False),
                      (f"{args.clients} clients", args.clients, False),
                      (f"{args.clients} clients + REST run lists", args.clients, True)]
            if args.only_loaded:
                passes = [passes[0], passes[-1]]
            elif args.only_clients:
                passes = [passes[0], passes[2]]
            for label, n, hammer in passes:
                if n == 0:
                    run_id = run_pass(api, ids)
                    run = wait_end(api, run_id, args.seconds + 30)
                    lat, rest = np.array([]), None
                else:
                    (lat, in_server, delivery), run, rest = asyncio.run(
                        stream_pass(port, token, api, ids, n, args.seconds, hammer, args.period, args.rest_rate,
                                    args.rest_connections))
                tick = run["metrics"]["lateness"]
                results[label] = tick
                line = (f"{label:38s} tick lateness p50 {tick['p50_ms']:.4f} p99 {tick['p99_ms']:.4f} "
                        f"max {tick['max_ms']:.3f} ms, overruns {tick['overruns']}")
                if lat.size:
                    line += (f" | stream latency p50 {pct(lat, 50):.1f} p99 {pct(lat, 99):.1f} max {lat.max():.1f} ms "
                             f"over {lat.size} samples (of it in the server p50 {pct(in_server, 50):.1f} p99 "
                             f"{pct(in_server, 99):.1f} ms, delivery p50 {pct(delivery, 50):.1f} p99 "
                             f"{pct(delivery, 99):.1f} ms)")
                if rest:
                    offered = f"{args.rest_rate:g}/s offered" if args.rest_rate > 0 else "flat out"
                    line += (f" | REST run lists ({offered}): {rest['requests']} at {rest['rate']:.0f}/s, "
                             f"p50 {rest['p50_ms']:.1f} p99 {rest['p99_ms']:.1f} ms")
                print(line, flush=True)
            base = results["baseline: nobody watching"]
            for label, tick in results.items():
                if base["p99_ms"]:
                    print(f"  p99 lateness ratio vs baseline, {label}: {tick['p99_ms'] / base['p99_ms']:.2f}")
        finally:
            server.stop()


if __name__ == "__main__":
    main()
