"""Finding a gateway before acting (DESIGN §7): every gateway holds the liveliness token
``cdpr/<robot>/alive`` while it runs. A client that has just opened its session (through
a router the declarations arrive a moment later) waits, bounded, for the token of its
robot — or, without a robot name, for the live robots — before it queries, and says which
robot and which endpoints when none appears.
"""

from __future__ import annotations

import time

import zenoh

POLL_S = 0.05
"""Between two liveliness queries while waiting."""


class NoGatewayError(RuntimeError):
    """No gateway (of the robot asked for) appeared within the wait."""


def live_robots(session: zenoh.Session, timeout_s: float = 0.5) -> list[str]:
    """Names of the robots whose gateway's token is routed to ``session`` now."""
    names = set()
    for reply in session.liveliness().get("cdpr/*/alive", timeout=timeout_s):
        if reply.ok is not None:
            names.add(str(reply.ok.key_expr).split("/")[1])
    return sorted(names)


def wait_for_robots(
    session: zenoh.Session, robot: str | None, endpoints: list[str], timeout_s: float
) -> list[str]:
    """The live robots once ``robot`` is among them (None: once some are live and two
    queries in a row agree on which), within ``timeout_s``; NoGatewayError naming the robot
    and ``endpoints`` otherwise."""
    end = time.monotonic() + timeout_s
    seen: list[str] = []
    while True:
        robots = live_robots(session, min(0.5, max(0.05, end - time.monotonic())))
        if robot in robots:
            return robots
        # without a name, the set must hold still for one more query: right after the
        # session opens the routed tokens arrive one by one, and a client that took the
        # first robot seen for "the one live robot" would act on the wrong one
        if robot is None and robots and (robots == seen or time.monotonic() >= end):
            return robots
        seen = sorted(set(seen) | set(robots))
        if time.monotonic() >= end:
            live = f" (live: {', '.join(robots)})" if robots else ""
            what = f"robot {robot!r}" if robot is not None else "any robot"
            raise NoGatewayError(
                f"no gateway of {what} appeared within {timeout_s:g} s via "
                f"{', '.join(endpoints) or 'the zenoh config'}{live}"
            )
        time.sleep(POLL_S)


def choose_robot(robots: list[str], robot: str | None) -> str:
    """``robot``, or the one live robot; ValueError naming them when there are several."""
    if robot is not None:
        return robot
    if len(robots) == 1:
        return robots[0]
    raise ValueError(f"several robots are live ({', '.join(robots)}): give --robot")
