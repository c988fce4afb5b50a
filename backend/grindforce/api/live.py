"""Where the loop's events go: the run record (database), the live stream (websockets) and the 3D view.

The supervisor calls :meth:`EventRouter.handle` from its dispatcher thread with
every event of the worker, in order. Each consumer is cheap there:

* :class:`RunRecorder` hands samples to the :class:`~grindforce.store.writer.StoreWriter`
  (a queue; the writer thread stores them at most ``trace_flush_s`` later, and through a
  database outage when it is back) and queues the run's end (status, metrics, fault) behind
  them; at a run's end it catches up from the worker's journal if the trace lacks samples
  (:func:`grindforce.store.journal.replay`), and when the worker dies it ends the run
  faulted with the exit note the worker journaled, if any. Nothing here waits on the database;
* :class:`LiveHub` moves the event onto the server's event loop, where a
  broadcaster wakes on it, waits ``interval_s`` (2 ms: the events the worker sent
  together) for more, packs everything that arrived into one numbered frame (the worker
  sends a batch every tick of a 28 ms cell, every 28 ms of ticks of a faster one, so
  about 36 frames a second in a pass) and puts it in every client's bounded queue; a full queue
  drops its *oldest* frame, so a slow or stuck client loses frames (and sees the
  gap in the sequence numbers) but never delays another client, the recorder or
  the loop;
* the 3D view is moved at most 30 times a second (:class:`~grindforce.viz.scene.ToolScene`
  rate-limits itself).
"""

from __future__ import annotations

import asyncio
import json
import logging
import time

import numpy as np


from ..control.disturbances import CONTOUR_SPEED
from ..loop.runner import COLUMNS
from ..loop.supervisor import nan_to_none
from ..store.recorder import RunRecorder, _run_id
from ..store.traces import STATE_CODES, STATE_NAMES, rows_to_channels
from ..viz.poses import replay_pose, show_sample

log = logging.getLogger("grindforce.live")


class LiveHub:
    """Fans the worker's events out to websocket clients, each with its own bounded queue."""

    def __init__(self, queue_frames: int = 200, interval_s: float = 0.002):
        self.queue_frames = queue_frames
        self.interval_s = interval_s
        self.clients: set[asyncio.Queue] = set()
        self.seq = 0
        self.dropped = 0
        self._pending: list[dict] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task | None = None
        self._wake: asyncio.Event | None = None
        self.last_state: dict | None = None

    async def start(self):
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self._task = asyncio.create_task(self._broadcast())

    async def stop(self):
        if self._task:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass

    def publish(self, event: dict) -> None:
        """From any thread."""
        if event.get("type") == "state":
            self.last_state = event
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._ingest, event)
            except RuntimeError:  # the loop is shutting down
                pass

    def _ingest(self, event: dict) -> None:
        self._pending.append(event)
        self._wake.set()

    def subscribe(self) -> asyncio.Queue:
        q: asyncio.Queue = asyncio.Queue(self.queue_frames)
        self.clients.add(q)
        return q

    def unsubscribe(self, q: asyncio.Queue) -> None:
        self.clients.discard(q)

    def frame(self, events: list[dict], *, advance: bool = True) -> str:
        """One numbered frame; ``advance=False`` repeats the current number (a new client's first frame)."""
        if advance:
            self.seq += 1
        return json.dumps({"seq": self.seq, "sent": time.time(), "events": events}, allow_nan=False,
                          default=str, separators=(",", ":"))

    async def _broadcast(self):
        while True:
            await self._wake.wait()
            await asyncio.sleep(self.interval_s)  # let a burst of events share one frame
            self._wake.clear()
            if not self._pending:
                continue
            events, self._pending = self._pending, []
            try:
                text = self.frame(nan_to_none(events))
            except (TypeError, ValueError):
                log.exception("could not encode a live frame")
                continue
            for q in list(self.clients):
                if q.full():
                    q.get_nowait()  # drop this client's oldest frame; the gap shows in seq
                    self.dropped += 1
                q.put_nowait(text)


class RunWaiters:
    """Wakes the long-polls of ``GET /api/runs/{id}/wait`` when their run ends, and keeps each run's progress.

    :meth:`handle` keeps the progress; a waiter is woken by :meth:`recorded`, which the recorder
    calls once the run's end (or the worker's ``exit``) is stored, so the run a woken waiter reads
    has ended in the database (while the database is out, waiters time out and ask again).
    A waiter is an :class:`asyncio.Event` on the server's event loop: waiting holds neither a
    thread nor a database session.
    """

    def __init__(self):
        self._loop: asyncio.AbstractEventLoop | None = None
        self.wake_on_events = True
        """Wake on the ``result``/``exit`` events themselves; False when a recorder calls :meth:`recorded`
        once the run's end is stored (the :class:`EventRouter` wires it)."""
        self._waiters: dict[int, set[asyncio.Event]] = {}
        self.progress: dict[int, dict] = {}
        """Per run: ``k`` (the last tick stored) and ``state`` (the last pass state), from the events."""

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def handle(self, event: dict) -> None:
        """From the dispatcher thread."""
        kind = event.get("type")
        run_id = _run_id(event)
        if kind == "samples" and run_id is not None and event.get("rows"):
            try:
                k = event["rows"][-1][list(event["columns"]).index("k")]
                self.progress.setdefault(run_id, {})["k"] = int(k)
            except (ValueError, TypeError, IndexError, KeyError):
                pass
        elif kind == "state" and run_id is not None:
            self.progress.setdefault(run_id, {})["state"] = event.get("state")
        if kind in ("result", "exit"):
            if run_id is not None:
                self.progress.pop(run_id, None)
            if self.wake_on_events:
                self._wake(None if kind == "exit" else run_id)
        while len(self.progress) > 64:  # runs whose end was never seen: keep the newest few
            self.progress.pop(next(iter(self.progress)))

    def recorded(self, run_id: int | None) -> None:
        """From any thread: the end of ``run_id`` is stored (None: the worker's exit is) - wake its waiters."""
        self._wake(run_id)

    def _wake(self, run_id: int | None) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self._set, run_id)
        except RuntimeError:  # the loop is shutting down
            pass

    def _set(self, run_id: int | None) -> None:
        groups = self._waiters.values() if run_id is None else [self._waiters.get(run_id, ())]
        for group in list(groups):
            for ev in list(group):
                ev.set()

    def register(self, run_id: int) -> asyncio.Event:
        """On the event loop: an event set when ``run_id`` ends (or the worker exits)."""
        ev = asyncio.Event()
        self._waiters.setdefault(run_id, set()).add(ev)
        return ev

    def unregister(self, run_id: int, ev: asyncio.Event) -> None:
        group = self._waiters.get(run_id)
        if group is not None:
            group.discard(ev)
            if not group:
                del self._waiters[run_id]


class EventRouter:
    """The one subscriber to the supervisor: recorder, run waiters, live hub and 3D view, in that order."""

    def __init__(self, recorder: RunRecorder | None, hub: LiveHub | None, scene=None,
                 waiters: RunWaiters | None = None):
        self.recorder = recorder
        self.hub = hub
        self.scene = scene
        self.waiters = waiters
        self.surface = None
        """The 3D view's ground weld surface (api/grind_view.py), set by the first grinding job pass."""
        if recorder is not None and waiters is not None and hasattr(recorder.writer, "call"):
            recorder.on_recorded = waiters.recorded  # a waiter wakes once the run's end is in the database
            waiters.wake_on_events = False
        self._contour_speed: dict[int, float] = {}
        """The contour speed of each armed run (mm/s), from its spec: the 3D view walks the tool at it."""

    def armed(self, run_id: int, spec) -> None:
        """A pass of ``spec`` (product units) is armed as run ``run_id``: the 3D view shows its contour and walks
        its samples at its contour speed."""
        self._contour_speed = {run_id: spec.contour_speed}  # only the pass armed last can be running
        if self.scene is not None:
            s = np.linspace(0.0, spec.ticks * spec.contour_speed * spec.period, 200)
            self.scene.set_contour(s, spec.disturbance.at(s))

    def handle(self, event: dict) -> None:
        consumers = (
            ("recorder", self.recorder.handle if self.recorder else None),
            ("run waiters", self.waiters.handle if self.waiters else None),
            ("live hub", self.hub.publish if self.hub else None),
            ("3D view", self._viz if self.scene is not None else None),
            ("ground surface", self.surface.handle if self.surface is not None else None),
        )
        for name, consume in consumers:
            if consume is None:
                continue
            try:
                consume(event)
            except Exception:  # one consumer's failure never stops the others (or the worker's events)
                log.exception("the %s failed on a %s event", name, event.get("type"))

    def _viz(self, event: dict) -> None:
        if event.get("type") == "state" and event.get("state") in ("IDLE", "ARMED"):
            self.scene.rest(event["state"])  # no pass: the tool at rest, not the last pass's pose
            return
        if event.get("type") != "samples" or not event.get("rows"):
            return
        cols = {c: i for i, c in enumerate(event["columns"])}
        row = event["rows"][-1]
        speed = self._contour_speed.get(_run_id(event), CONTOUR_SPEED)
        show_sample(self.scene, {c: row[i] for c, i in cols.items()}, speed)


__all__ = ["EventRouter", "LiveHub", "RunRecorder", "RunWaiters", "STATE_CODES", "STATE_NAMES", "rows_to_channels", "show_sample",
           "replay_pose",
           "COLUMNS"]
