"""Shortest-path planning on a Latent Space Roadmap.

Start and goal latents snap to a node (:func:`snap_node`: a distance-weighted vote of the
latent's nearest training observations for their nodes, or on roadmaps built without it
the L1-nearest centroid); every shortest path by hop count
between them is a candidate plan (latent plan, oriented action plan, node compositions),
and a member answers distinct action sequences only (for grid actions, distinct in the
cells they pick and place as well). Paths come in lexicographic order of
their node ids, enumerated lazily in that order so the ``max_plans`` cap bounds the work
even when there are exponentially many paths.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from enslsr.errors import InputError, check_int
from enslsr.plan import SAME_ACTION_TOL, Plan
from enslsr.worker.roadmap import UNREACHABLE, Roadmap

ENUMERATE_PER_PLAN = 20  # paths looked at per plan asked for, when many repeat actions


def _check_z(roadmap: Roadmap, z: np.ndarray, name: str) -> np.ndarray:
    z = np.asarray(z)
    d = roadmap.centroids.shape[1] if roadmap.centroids.ndim == 2 else None
    if z.ndim != 1 or (d is not None and z.shape[0] != d):
        raise InputError(f"{name} must have shape ({d},), got {z.shape}")
    if z.dtype.kind not in "fiu" or not np.isfinite(z).all():
        raise InputError(f"{name} must hold finite real numbers")
    return z.astype(np.float64)


def nearest_node(roadmap: Roadmap, z: np.ndarray) -> int:
    """Index of the centroid nearest to z in L1 (cityblock) distance, lowest id on ties."""
    z = _check_z(roadmap, z, "z")
    if len(roadmap.centroids) == 0:
        raise ValueError("the roadmap has no nodes")
    return int(np.argmin(np.abs(roadmap.centroids64() - z).sum(axis=1)))


def snap_node(roadmap: Roadmap, z: np.ndarray) -> int:
    """The node a latent stands for. With the roadmap's ``vote`` k (and its training
    observations' latents): a k-nearest-neighbour vote over the nodes' compositions, each
    of the k L1-nearest training observations voting for its node with weight 1 / distance
    (a node of many views around the query outvotes a stray view of another, while an
    observation that sits on the query still decides alone); ties go to the node of the
    nearest voter. Without: :func:`nearest_node`."""
    voters = roadmap.voters()
    if voters is None:
        return nearest_node(roadmap, z)
    z = _check_z(roadmap, z, "z")
    tree, nodes = voters
    k = min(int(roadmap.vote), tree.n)
    d, near = tree.query(z, k=k, p=1)  # the k L1-nearest (a k-d tree: no scan of all)
    d, near = np.atleast_1d(d), np.atleast_1d(near)
    order = np.lexsort((near, d))  # by distance, then by row: deterministic
    d, votes = d[order], nodes[near[order]]
    weight = np.bincount(votes, weights=1.0 / np.maximum(d, 1e-12))
    top = weight[votes] == weight.max()  # the heaviest nodes' voters, in distance order
    return int(votes[np.argmax(top)])


def _shortest_paths(roadmap: Roadmap, start: int, goal: int) -> Iterator[list[int]]:
    """Every shortest path start -> goal, lazily, in lexicographic order of node ids."""
    if start == goal:
        yield [start]
        return
    dist = roadmap.hops_to(goal)  # hops from each node to the goal
    if dist[start] == UNREACHABLE:
        return

    def steps(u: int):  # neighbours one hop closer to the goal, in id order
        nb = roadmap.successors(u)
        return iter(nb[dist[nb] == dist[u] - 1].tolist())

    path, stack = [start], [steps(start)]
    while stack:
        nxt = next(stack[-1], None)
        if nxt is None:
            stack.pop()
            path.pop()
        elif nxt == goal:
            yield [*path, nxt]
        else:
            path.append(nxt)
            stack.append(steps(nxt))


def plan_paths(
    roadmap: Roadmap,
    z_start: np.ndarray,
    z_goal: np.ndarray,
    *,
    max_plans: int = 100,
    cells: bool = False,
) -> list[Plan]:
    """The shortest plans between the nodes z_start and z_goal snap to (:func:`snap_node`;
    at most max_plans, deterministic order); an empty list when there is no path or no node.
    ``cells``: the actions are grid cells (see :func:`plan_between_nodes`)."""
    check_int("max_plans", max_plans, 1)
    z_start = _check_z(roadmap, z_start, "z_start")
    z_goal = _check_z(roadmap, z_goal, "z_goal")
    if len(roadmap.centroids) == 0:
        return []
    start, goal = snap_node(roadmap, z_start), snap_node(roadmap, z_goal)
    return plan_between_nodes(roadmap, start, goal, max_plans=int(max_plans), cells=cells)


def plan_between_nodes(
    roadmap: Roadmap,
    start: int,
    goal: int,
    *,
    max_plans: int,
    distinct: bool = True,
    cells: bool = False,
) -> list[Plan]:
    """The shortest plans from node ``start`` to node ``goal`` with distinct action
    sequences (:func:`enslsr.plan.same_actions`): of paths that repeat another's actions
    through other nodes (several nodes of one scene state), the first in lexicographic node
    order is kept. With ``cells`` (grid actions, executed on the nearest cell) two plans
    are also the same when every action rounds to the same cells: an edge's action is the
    mean of its tuples', so a node that mixes scenes gives means such as (0.4, 0.4, 1.6,
    1.4) that lie further than the tolerance from (0, 0, 2, 1) and still pick and place
    on the same cells. At most ``max_plans``, from at most ``ENUMERATE_PER_PLAN *
    max_plans`` paths looked at. ``distinct=False`` keeps every path (the first
    ``max_plans``)."""
    plans: list[Plan] = []
    width = roadmap.action_dim
    kept = kept_cells = np.zeros(0)  # the kept plans' actions and their rounded cells
    for k, path in enumerate(_shortest_paths(roadmap, start, goal)):
        if len(plans) >= max_plans or k >= ENUMERATE_PER_PLAN * max_plans:
            break
        acts = np.zeros((len(path) - 1, width), dtype=np.float32)
        for i, (u, v) in enumerate(zip(path, path[1:], strict=False)):
            acts[i] = roadmap.step_action(u, v)
        if distinct:
            # same_actions against every kept plan at once: shortest paths share a length
            n, rounded = len(plans), np.rint(acts)
            if not plans:
                kept, kept_cells = np.zeros((2, max_plans, *acts.shape))
            elif (
                len(acts) == 0
                or np.all(np.linalg.norm(kept[:n] - acts, axis=-1) < SAME_ACTION_TOL, 1).any()
                or (cells and np.all(kept_cells[:n] == rounded, axis=(1, 2)).any())
            ):
                continue
            kept[n], kept_cells[n] = acts, rounded
        plans.append(
            Plan(
                nodes=tuple(int(p) for p in path),
                latents=roadmap.centroids[path].copy(),
                actions=acts,
                compositions=tuple(roadmap.compositions[p] for p in path),
            )
        )
    return plans
