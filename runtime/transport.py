"""One transport-config helper for every process: mode, explicit endpoints, no scouting.

Every configuration the project writes disables multicast scouting and names its
endpoints. Shared memory between local processes is off: with Zenoh's defaults a client
session's shared-memory segments were mapped by the router and the aggregator and never
released while they ran, and a query promoted to shared memory can be dropped when its
receiver stalls (Zenoh issue 2628). A peer that keeps Zenoh's default shared-memory
settings then talks to our processes over the network transport only.

Sizes are bounded by Zenoh itself, before a message is held in full: every process
refuses to reassemble a message over :data:`MAX_MESSAGE_BYTES` (the largest reply the
protocol allows, plus framing; ``transport/link/rx/max_message_size``, whose default is
1 GiB), and a router drops any query on ``enslsr/**`` whose payload is over
:data:`MAX_QUERY_PAYLOAD` (``low_pass_filter``), so an oversized plan request never
reaches the aggregator; one that gets there anyway (a router configured otherwise) is
refused with ``TOO_LARGE``.
"""

from __future__ import annotations

import ctypes
import json
import platform
import threading
import time
from typing import Any

from enslsr.defaults import DEFAULT_ENDPOINT, LEASE_MS
from enslsr.errors import Code, ConfigError, TransportError
from enslsr.wire.limits import MAX_REPLY_BYTES, MAX_REQUEST_BYTES

MODES = ("router", "client", "peer")
CONNECT_TIMEOUT_MS = 3000  # a client fails within seconds, not never, when no router
MAX_MESSAGE_BYTES = MAX_REPLY_BYTES + 1024 * 1024  # largest reply plus message framing
MAX_QUERY_PAYLOAD = MAX_REQUEST_BYTES + 64 * 1024  # a router drops larger plan requests


MMAP_THRESHOLD = 256 * 1024  # bytes; see limit_heap_growth
# A worker's: its encoder's activations (a batch of two images) are blocks of a few hundred
# KiB allocated and freed layer by layer; mapped and unmapped one by one they cost a third
# of a plan's CPU (bench serve's members: 6.1 against 4.3 ms a plan, measured). Blocks of
# 4 MiB and more (large replies with images) are still mapped on their own.
WORKER_MMAP_THRESHOLD = 4 * 1024 * 1024
# ... and the free top of a worker's heap is not handed back after every plan (glibc's
# default, 128 KiB, returns and refaults those pages once per plan in the planning thread's
# heap: 3.42 against 3.13 ms a plan); the periodic trim (TRIM_EVERY_S) still returns it.
WORKER_TRIM_THRESHOLD = 64 * 1024 * 1024
TRIM_EVERY_S = 10.0  # see limit_heap_growth
_M_MMAP_THRESHOLD = -3  # glibc's mallopt parameters
_M_TRIM_THRESHOLD = -1
_trimming: list[threading.Thread] = []


def limit_heap_growth(
    trim_every_s: float = TRIM_EVERY_S,
    threshold: int = MMAP_THRESHOLD,
    trim_threshold: int | None = None,
) -> bool:
    """Keep a long-running process's heap from holding on to what large messages left
    behind (glibc only; True when set).

    The C allocator maps every block of ``threshold`` bytes or more on its own and
    unmaps it when freed: by default glibc raises that threshold, up to 32 MiB, each time
    such a block is freed, after which requests and replies with images (hundreds of KiB to
    4 MiB, in Python and in Zenoh alike) come from the per-thread heaps and fragment them.
    And every ``trim_every_s`` a daemon thread hands the heaps' free pages back to the
    system (``malloc_trim``): a message Zenoh reassembles from 64 KiB fragments (a
    router checking an oversized request) is freed in pieces that the heap keeps
    otherwise. ``deploy`` also sets ``MALLOC_MMAP_THRESHOLD_`` for every process it
    starts."""
    if platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(None)
        ok = bool(libc.mallopt(_M_MMAP_THRESHOLD, int(threshold)))
        if trim_threshold is not None:
            ok = ok and bool(libc.mallopt(_M_TRIM_THRESHOLD, int(trim_threshold)))
    except (OSError, AttributeError):
        return False
    if trim_every_s > 0 and not _trimming:

        def trim() -> None:
            while True:
                time.sleep(trim_every_s)
                libc.malloc_trim(0)

        _trimming.append(threading.Thread(target=trim, name="heap-trim", daemon=True))
        _trimming[0].start()
    return ok


def request_filter() -> list[dict]:
    """The routers' ``low_pass_filter``: queries on the project's keys carry at most
    :data:`MAX_QUERY_PAYLOAD` bytes of payload."""
    return [
        {
            "id": "enslsr-request-size",
            "flows": ["ingress"],
            "messages": ["query"],
            "key_exprs": ["enslsr/**"],
            "size_limit": MAX_QUERY_PAYLOAD,
        }
    ]


def transport_settings(
    mode: str,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    lease_ms: int | None = None,
    connect_timeout_ms: int = CONNECT_TIMEOUT_MS,
) -> dict[str, Any]:
    """The Zenoh config keys every process of the project sets, as a plain dict so it is
    testable without Zenoh."""
    if mode not in MODES:
        raise ConfigError(f"zenoh mode {mode!r} is not one of {MODES}", "mode")
    s: dict[str, Any] = {
        "mode": mode,
        "scouting/multicast/enabled": False,
        "listen/endpoints": list(listen or []),
        "connect/endpoints": list(connect or []),
        "transport/shared_memory/enabled": False,
        "transport/link/rx/max_message_size": MAX_MESSAGE_BYTES,
    }
    if mode == "router":
        s["low_pass_filter"] = request_filter()
    if mode == "client":
        s["connect/timeout_ms"] = int(connect_timeout_ms)
    if lease_ms is not None:
        s["transport/link/tx/lease"] = int(lease_ms)
    return s


def zenoh_config(
    mode: str,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config_file: str | None = None,
    lease_ms: int | None = LEASE_MS,
    connect_timeout_ms: int = CONNECT_TIMEOUT_MS,
):
    """A ``zenoh.Config``: from ``config_file`` (JSON5, e.g. the deploy configs with TLS
    and access control) when given, then our settings on top; endpoints given here replace
    the file's, and multicast scouting is always off. Every endpoint stays explicit: a
    router whose file names no listen endpoint listens on ``DEFAULT_ENDPOINT`` (loopback;
    Zenoh's own default would be every interface, ``tcp/[::]:7447``; an empty list would
    listen nowhere), and a client whose file names no router to connect to is refused."""
    import zenoh

    try:
        cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    except zenoh.ZError as e:
        why = zenoh_reason(e).replace("\n", " ")
        raise ConfigError(f"cannot read Zenoh config {config_file}: {why}", "config") from e
    settings = transport_settings(
        mode,
        connect=connect,
        listen=listen,
        lease_ms=lease_ms,
        connect_timeout_ms=connect_timeout_ms,
    )
    if config_file:  # the file's endpoints win unless given here
        settings = {k: v for k, v in settings.items() if not (k.endswith("/endpoints") and not v)}
        if mode == "router" and not listen and not _file_listens(cfg, config_file):
            settings["listen/endpoints"] = [DEFAULT_ENDPOINT]
        if mode == "client" and not connect and not config_endpoints(cfg, "connect", mode):
            raise ConfigError(
                f"{config_file} names no router to connect to (connect/endpoints); "
                "give one (--connect, connect=)",
                "connect",
            )
    for key, value in settings.items():
        try:
            cfg.insert_json5(key, json.dumps(value))
        except zenoh.ZError as e:
            if not key.endswith("/endpoints"):
                why = zenoh_reason(e)
                raise ConfigError(f"Zenoh refused {key} = {value!r}: {why}", "config") from e
            field = key.split("/")[0]  # connect or listen
            raise ConfigError(
                f"{field} endpoints {value!r}: each must be <protocol>/<address>, "
                "e.g. tcp/127.0.0.1:7447",
                field,
            ) from e
    return cfg


def config_endpoints(cfg, key: str, mode: str) -> list[str]:
    """The ``key`` ("connect" or "listen") endpoints a ``zenoh.Config`` gives ``mode``:
    JSON5 allows a list, or a map from mode to list; an entry may also be a group of
    locators (``{strategy, locators}``), whose locators are listed."""
    value = json.loads(cfg.get_json(f"{key}/endpoints"))
    if isinstance(value, dict):
        value = value.get(mode, [])
    out: list[str] = []
    for e in value or []:
        out += [str(x) for x in e.get("locators", [])] if isinstance(e, dict) else [str(e)]
    return out


def _without_comments(text: str) -> str:
    """JSON5 ``text`` with its ``//`` and ``/* */`` comments cut out; strings kept whole
    (a key expression such as ``"enslsr/*/plan"`` holds what looks like a comment)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if c in "\"'":
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            out.append(text[i : j + 1])
            i = j + 1
        elif text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = n if j < 0 else j + 2
        else:
            out.append(c)
            i += 1
    return "".join(out)


def _file_listens(cfg, config_file: str) -> bool:
    """Whether a router's config file names where to listen: a ``listen`` key in the file
    (Zenoh fills in its every-interface default when there is none) with at least one
    endpoint for a router."""
    import re

    try:
        text = open(config_file, encoding="utf-8").read()
    except OSError:
        return False
    text = _without_comments(text)
    named = re.search(r"""(^|[{,\s])["']?listen["']?\s*:""", text) is not None
    return named and bool(config_endpoints(cfg, "listen", "router"))


def open_session(config, what: str, code: str = Code.NO_AGGREGATOR):
    """``zenoh.open`` with Zenoh's failure (no router, port taken, bad TLS files) turned into
    a :class:`TransportError` whose one-line message says what could not start."""
    import zenoh

    try:
        return zenoh.open(config)
    except zenoh.ZError as e:
        raise TransportError(code, f"{what} ({zenoh_reason(e)})") from e


def router_connected(session) -> bool:
    """Whether this client session has a router to talk through right now (Zenoh
    reconnects by itself when a lost router comes back)."""
    return any(True for _ in session.info.routers_zid())


def log_router_links(session, log):
    """Log each loss and each return of this session's router connection (a service's
    log would otherwise show only members leaving and joining); the listener, to keep,
    or None where this Zenoh has no transport events."""
    import zenoh

    declare = getattr(session.info, "declare_transport_events_listener", None)
    if declare is None:
        return None

    def on_event(event) -> None:
        t = event.transport
        if t.whatami != zenoh.WhatAmI.ROUTER:
            return
        if event.kind == zenoh.SampleKind.PUT:
            log.info("connected to router %s", t.zid)
        else:
            log.warning("lost the connection to router %s; reconnecting when it is back", t.zid)

    return declare(zenoh.handlers.Callback(on_event), history=False)


def tcp_listening(endpoint: str, timeout: float = 0.5) -> bool:
    """Whether a TCP connection to a ``tcp/HOST:PORT`` endpoint opens (other kinds: False):
    tells "nothing there" from "something there refused the Zenoh session"."""
    import socket

    proto, _, addr = str(endpoint).partition("/")
    host, _, port = addr.rpartition(":")
    if proto != "tcp" or not host or not port.isdigit():
        return False
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def zenoh_reason(e: BaseException) -> str:
    """A Zenoh error's text without the Rust source location Zenoh appends to it."""
    return str(e).split(" at /")[0].strip()


def token_held(session, key: str, wait_s: float = 0.0) -> bool:
    """Whether a liveliness token on ``key`` is held by a live session, looking again for up
    to ``wait_s`` while it is: a process that died without closing its session keeps its
    token until its lease ends."""
    import time

    t_end = time.monotonic() + wait_s
    while any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0)):
        if time.monotonic() >= t_end:
            return True
        time.sleep(0.1)
    return False
