"""The cycle on zenoh: publishers fed from the cycle's bounded queue, command queryables
handed to the cycle's loop, a liveliness token (DESIGN §7; payloads in
:mod:`gateway.telemetry.payloads`).

Publishing runs as a task of the cycle's loop between ticks, fed by
:meth:`gateway.cycle.Cycle.subscribe` (when it falls behind, records drop and are counted —
the tick never waits). ``state`` and ``cables`` are decimated and may drop under congestion;
``events`` are reliable and blocking. A query arrives on a zenoh thread: its JSON is parsed
and its credential checked there, then the command runs in the loop (``Cycle.command``) and
the reply goes back from the loop when the cycle answers. Nothing a query carries can raise
into the cycle.
"""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from concurrent.futures import Future
from typing import Any

import zenoh

from gateway.commands import Reply
from gateway.cycle import Cycle
from gateway.records import Event, TickRecord
from gateway.telemetry import payloads
from gateway.telemetry.auth import Verifier

log = logging.getLogger(__name__)


class ZenohBridge:
    def __init__(
        self,
        cycle: Cycle,
        session: zenoh.Session,
        robot: str,
        verifier: Verifier,
        state_every: int = 1,
        cables_every: int = 10,
        diag_period_s: float = 1.0,
    ) -> None:
        for name, value in (("state_every", state_every), ("cables_every", cables_every)):
            if value < 1:
                raise ValueError(f"{name}: must be ≥ 1 tick, got {value}")
        self.cycle, self.session, self.robot = cycle, session, robot
        self.verifier = verifier
        self._verify_lock = threading.Lock()
        self.state_every, self.cables_every = state_every, cables_every
        self.diag_period_s = diag_period_s
        self.prefix = f"cdpr/{robot}"
        self._names = cycle.limits.names
        self._loop: asyncio.AbstractEventLoop | None = None
        self._declared: list[Any] = []
        self.commands_refused = 0
        self.publish_failures = 0
        """Records or events that could not be published (logged: the first, every 1000th)."""

    def start(self) -> asyncio.Task[None]:
        """Declare everything and start publishing (call from the cycle's loop)."""
        self._loop = asyncio.get_running_loop()
        s, p = self.session, self.prefix
        drop = zenoh.CongestionControl.DROP
        self._state = s.declare_publisher(f"{p}/state", congestion_control=drop)
        self._cables = s.declare_publisher(f"{p}/cables", congestion_control=drop)
        self._diag = s.declare_publisher(f"{p}/diag/cycle", congestion_control=drop)
        self._events = s.declare_publisher(
            f"{p}/events",
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._declared = [
            self._state,
            self._cables,
            self._diag,
            self._events,
            s.declare_queryable(f"{p}/cmd/*", self._on_query),
            s.declare_queryable(f"{p}/info", self._on_info),
            s.liveliness().declare_token(f"{p}/alive"),
        ]
        queue = self.cycle.subscribe()
        return asyncio.create_task(self._publish(queue), name="zenoh publisher")

    def close(self) -> None:
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared = []

    # ---- telemetry ---------------------------------------------------------------------

    async def _publish(self, queue: asyncio.Queue[TickRecord | Event]) -> None:
        next_diag = 0.0
        while True:
            item = await queue.get()
            try:
                next_diag = self._put(item, next_diag)
            except Exception as error:  # a payload bug must not end telemetry: said, counted
                self.publish_failures += 1
                if self.publish_failures == 1 or self.publish_failures % 1000 == 0:
                    log.error(
                        "telemetry: could not publish a %s (%d so far): %r",
                        type(item).__name__,
                        self.publish_failures,
                        error,
                    )

    def _put(self, item: TickRecord | Event, next_diag: float) -> float:
        """Publish what ``item`` is due to give; the time the next diagnostics are due."""
        if isinstance(item, Event):
            self._events.put(payloads.dumps(payloads.event(self.robot, item)))
            return next_diag
        if item.index % self.state_every == 0:
            self._state.put(payloads.dumps(payloads.state(self.robot, item)))
        if item.index % self.cables_every == 0:
            self._cables.put(payloads.dumps(payloads.cables(self.robot, self._names, item)))
        if item.time_s >= next_diag:
            next_diag = item.time_s + self.diag_period_s
            diag = payloads.diagnostics(
                self.robot, self.cycle.diagnostics(), self.cycle.dropped_records
            )
            self._diag.put(payloads.dumps(diag))
        return next_diag

    def _on_info(self, query: zenoh.Query) -> None:
        """What a monitor needs once: cable names and tension boxes, rate, pose axes."""
        cycle = self.cycle
        info = payloads.info(
            self.robot,
            cycle.rate_hz,
            cycle.model.pattern.pose_names,
            self._names,
            cycle.model.t_min_N,
            cycle.model.t_max_N,
        )
        query.reply(query.key_expr, payloads.dumps(info))

    # ---- commands ----------------------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        """A zenoh thread: validate, check the credential, hand over to the loop."""
        name = str(query.key_expr).rsplit("/", 1)[-1]
        args, error = self._arguments(name, query)
        if error is not None:
            self.commands_refused += 1
            self._answer(query, Reply(False, error))
            return
        assert self._loop is not None
        future = asyncio.run_coroutine_threadsafe(self.cycle.command(name, args), self._loop)
        future.add_done_callback(lambda done: self._answer(query, _outcome(done)))

    def _arguments(self, name: str, query: zenoh.Query) -> tuple[dict[str, Any], str | None]:
        text = query.payload.to_string() if query.payload is not None else "{}"
        try:
            body = json.loads(text or "{}")
        except json.JSONDecodeError as error:
            return {}, f"{name}: payload is not JSON ({error.msg} at char {error.pos})"
        if not isinstance(body, dict):
            return {}, f"{name}: payload must be a JSON object, got {type(body).__name__}"
        auth = body.pop("auth", None)
        with self._verify_lock:
            why = self.verifier.check(name, body, auth)
        return body, (None if why is None else f"{name}: {why}")

    @staticmethod
    def _answer(query: zenoh.Query, reply: Reply) -> None:
        try:
            query.reply(query.key_expr, payloads.dumps(payloads.reply(reply)))
        finally:
            query.drop()


def _outcome(done: Future[Reply]) -> Reply:
    error = done.exception()
    if error is not None:  # a bug in a command handler: said, not swallowed
        return Reply(False, f"internal error: {error!r}")
    return done.result()
