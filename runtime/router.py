"""A Zenoh router in a Python process (no plugins; the standard ``zenohd`` also works)."""

from __future__ import annotations

from dataclasses import dataclass, field

from enslsr.defaults import DEFAULT_ENDPOINT
from enslsr.errors import Code
from enslsr.runtime.signals import StopSignal
from enslsr.runtime.transport import (
    config_endpoints,
    limit_heap_growth,
    open_session,
    zenoh_config,
)


@dataclass
class RouterConfig:
    """Where the router listens and which other routers it connects to."""

    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)
    config_file: str | None = None  # a JSON5 file (TLS, access control); listen [] keeps its


def serve(cfg: RouterConfig, stop: StopSignal) -> int:
    """Run the router until ``stop`` is set."""
    limit_heap_growth()  # an oversized request it drops must not stay in its heap
    zcfg = zenoh_config(
        "router", listen=cfg.listen, connect=cfg.connect, config_file=cfg.config_file, lease_ms=None
    )
    where = ",".join(config_endpoints(zcfg, "listen", "router"))
    with open_session(zcfg, f"router cannot listen on {where}", Code.INTERNAL):
        print(f"router ready: listen={where}", flush=True)
        stop.wait()
    return 0
