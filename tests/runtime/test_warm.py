"""A member warms up before it joins: the first query after it starts costs what the same
query costs when asked again later, in the member's own plan time (not wall time): the
planning thread's CPU time, which other tests loading the same cores do not inflate.

The same query, not the following ones: on the fixture's small roadmaps most queries find
no plan and one that finds a plan decodes its images, twice the work."""

from __future__ import annotations

import numpy as np

from enslsr.client.api import Client
from enslsr.worker.slsr import LatentCodes
from tests.runtime.conftest import UP_S, Cluster, pairs

MEMBERS = 3  # fresh members started one after the other (of the fixture's five)
AGAIN = 2  # the first query asked again, each time after more others than the codes cache holds


def test_the_first_query_costs_what_it_costs_when_asked_again(ensemble, tmp_path):
    ds, folder = ensemble
    gap = LatentCodes().size + 1  # the member has forgotten the first query's latent codes
    first_q, *others = pairs(ds, 1 + AGAIN * gap, seed=3)
    order = [first_q]
    for k in range(AGAIN):
        order += [*others[k * gap : (k + 1) * gap], first_q]
    ratios, seen = [], []
    c = Cluster(tmp_path)
    try:
        c.aggregator()
        for path in sorted(folder.glob("*.slsr"))[:MEMBERS]:
            c.worker(path)
            with Client(c.endpoint, connect_timeout=UP_S) as client:
                c.wait_members(client, {path.stem})
                # images both: the first query renders decoded and observed pictures too
                cpu = [
                    client.plan(s, g, deadline=10.0, images="both").timings_ms[
                        "member_plan_cpu_max"
                    ]
                    for s, g in order
                ]
            c.stop(path.stem)
            asked_again = cpu[gap + 1 :: gap + 1]  # where the order repeats the first query
            assert len(asked_again) == AGAIN and len(cpu) == len(order)
            again = float(np.median(asked_again))
            assert again > 0
            ratios.append(cpu[0] / again)
            seen.append((path.stem, round(cpu[0], 2), round(again, 2), round(np.median(cpu), 2)))
    finally:
        c.close()
    # each fresh member's first query within 2x of the same query later (the median over
    # the members, so one hiccup cannot decide it)
    assert float(np.median(ratios)) <= 2.0, (ratios, seen)
