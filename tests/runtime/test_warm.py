"""A member warms up before it joins: the first query after it starts costs what the
following ones cost, in the member's own plan time (not wall time)."""

from __future__ import annotations

import numpy as np

from enslsr.client.api import Client
from tests.runtime.conftest import UP_S, Cluster, pairs

QUERIES = 9
MEMBERS = 3  # fresh members started one after the other (of the fixture's five)


def test_the_first_query_costs_what_the_following_ones_cost(ensemble, tmp_path):
    ds, folder = ensemble
    queries = pairs(ds, 1 + QUERIES, seed=3)
    ratios = []
    c = Cluster(tmp_path)
    try:
        c.aggregator()
        for path in sorted(folder.glob("*.slsr"))[:MEMBERS]:
            c.worker(path)
            with Client(c.endpoint, connect_timeout=UP_S) as client:
                c.wait_members(client, {path.stem})
                # images both: the first query renders decoded and observed pictures too
                plan_ms = [
                    client.plan(s, g, deadline=10.0, images="both").timings_ms["member_plan_max"]
                    for s, g in queries
                ]
            c.stop(path.stem)
            first, rest = plan_ms[0], float(np.median(plan_ms[1:]))
            assert rest > 0
            ratios.append(first / rest)
    finally:
        c.close()
    # each fresh member's first query within 2x of its following ones (the median over
    # the members, so one scheduling hiccup on a busy machine cannot decide it)
    assert float(np.median(ratios)) <= 2.0, ratios
