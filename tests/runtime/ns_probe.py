"""A client that asks the ensemble again and again and prints one JSON line per query;
test_netns.py runs it inside a network namespace (``python ns_probe.py CONFIG PAIRS.npz``).

Bounded in count (``--max-queries``) and in time (``--max-seconds``); SIGTERM ends it.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("pairs")
    ap.add_argument("--deadline", type=float, default=2.0)
    ap.add_argument("--max-queries", type=int, default=20000)
    ap.add_argument("--max-seconds", type=float, default=900.0)
    ap.add_argument("--pace", type=float, default=0.05, help="seconds between queries")
    args = ap.parse_args()

    from enslsr.client.api import Client
    from enslsr.errors import RemoteError, TransportError

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    data = np.load(args.pairs)
    starts, goals = data["starts"], data["goals"]
    t_end = time.monotonic() + args.max_seconds
    client = None
    while client is None:  # the router may still be starting on a busy machine
        try:
            client = Client([], config_file=args.config)
        except TransportError:
            if stop or time.monotonic() > t_end:
                raise
            time.sleep(0.5)
    with client as c:
        for i in range(args.max_queries):
            if stop or time.monotonic() > t_end:
                break
            t0 = time.monotonic()
            line: dict = {"i": i, "t": time.time()}
            try:
                r = c.plan(starts[i % len(starts)], goals[i % len(goals)], deadline=args.deadline)
                line |= {"ok": True, "answered": r.answered, "missing": r.missing}
                line |= {"total_ms": r.timings_ms.get("total"), "failed": sorted(r.failed)}
            except (RemoteError, TransportError) as e:
                line |= {"ok": False, "code": e.code, "message": e.message}
            line["client_ms"] = round((time.monotonic() - t0) * 1e3, 1)
            print(json.dumps(line), flush=True)
            time.sleep(args.pace)
    return 0


if __name__ == "__main__":
    sys.exit(main())
