"""The transport's floor: what one and two Zenoh round trips cost with no planning at all.

``bench serve`` starts two peer processes through the deployment's router: an *echo*
(answers every query on ``KEY_ECHO`` with a reply of a given size, at once) and a *relay*
(answers a query on ``KEY_RELAY`` by getting ``KEY_ECHO`` and passing the echo's reply
back: the aggregator's hop without its work). A client's get on ``KEY_ECHO`` is the floor
of one hop (client -> router -> member), one on ``KEY_RELAY`` the floor of the system's
two hops (client -> aggregator -> member). The keys live outside the ensembles' space.

The same two peers can also run without the router (``listen``: Zenoh's peer mode, the
echo listening on a loopback port and the relay connecting to it directly, as the client
does to both): that floor, against the routed one, is what the router's hop costs, the
price of the one-router-per-host design on one machine.
"""

from __future__ import annotations

import logging
import threading
import time

from enslsr.runtime.signals import StopSignal
from enslsr.runtime.transport import open_session, zenoh_config

KEY_ECHO = "enslsr-bench/floor/echo"
KEY_RELAY = "enslsr-bench/floor/relay"
ROLES = ("echo", "relay")

log = logging.getLogger("enslsr.floor")


def serve_peer(
    role: str,
    connect: list[str],
    stop: StopSignal,
    reply_bytes: int = 1024,
    listen: list[str] | None = None,
) -> int:
    """Run an echo or a relay until ``stop``; replies carry ``reply_bytes`` bytes (echo).
    With ``listen`` it is a Zenoh peer listening there (no router; ``connect`` may be
    empty), else a client of the router at ``connect``."""
    import zenoh

    if role not in ROLES:
        from enslsr.errors import ConfigError

        raise ConfigError(f"floor peer role must be one of {ROLES}, got {role!r}", "role")
    mode = "peer" if listen else "client"
    config = zenoh_config(mode, connect=connect, listen=listen)
    session = open_session(config, f"floor {role}")
    body = b"x" * int(reply_bytes)
    worker = None
    if role == "echo":

        def answer(query) -> None:  # short and non-blocking: answered in Zenoh's thread
            with query:
                query.reply(KEY_ECHO, body, express=True)

        queryable = session.declare_queryable(KEY_ECHO, answer)
        key = KEY_ECHO
    else:  # the relay blocks on its own get: a channel drained by its own thread
        key = KEY_RELAY
        queryable = session.declare_queryable(KEY_RELAY, zenoh.handlers.FifoChannel(64))

        def relay() -> None:
            for query in queryable.handler:  # ends when the queryable is undeclared
                with query:
                    payload = query.payload.to_bytes() if query.payload is not None else b""
                    for r in session.get(KEY_ECHO, payload=payload, timeout=5.0):
                        if r.ok is not None:
                            query.reply(KEY_RELAY, r.ok.payload.to_bytes(), express=True)

        worker = threading.Thread(target=relay, name="floor-relay", daemon=True)
        worker.start()
    token = session.liveliness().declare_token(f"{key}/ready")
    log.info("floor %s on %s", role, key)
    try:
        stop.wait()
    finally:
        token.undeclare()
        queryable.undeclare()
        if worker is not None:
            worker.join(timeout=5)
        session.close()
    return 0


def measure(session, key: str, queries: int, payload: bytes = b"") -> list[float]:
    """Milliseconds of ``queries`` sequential gets on ``key`` (each must be answered)."""
    out = []
    for _ in range(int(queries)):
        t = time.perf_counter()
        replies = [r for r in session.get(key, payload=payload, timeout=5.0) if r.ok is not None]
        out.append((time.perf_counter() - t) * 1e3)
        if not replies:
            from enslsr.errors import Code, TransportError

            raise TransportError(Code.NO_AGGREGATOR, f"no reply on {key} within 5 s")
    return out


def ready(session, role: str) -> bool:
    """Whether the ``role`` peer has declared itself."""
    key = (KEY_ECHO if role == "echo" else KEY_RELAY) + "/ready"
    return any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0))
