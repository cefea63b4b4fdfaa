"""Latent Space Roadmap build: cluster latent codes, link clusters by action tuples.

The clustering (average linkage) is computed once; the cut height is then chosen exactly
over every distinct cut of that one linkage by a single incremental sweep over the merges,
maximising the number of edges subject to at most ``cmax`` weakly connected components.
The final graph is rebuilt from scratch at the chosen height (``cut_graph``), the same
helper used for brute-force checks and by the published-procedure baseline.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist, pdist

from enslsr.defaults import DEFAULT_CMAX, DEFAULT_VOTE
from enslsr.errors import ConfigError, check_int
from enslsr.plan import SAME_ACTION_TOL

_FLIP = (0, 2, 1, 3)  # edge mask seen from the other end: bit0 X->Y, bit1 Y->X
_W_DIRECTED = (0, 1, 1, 2)  # number of directed edges a mask stands for
_W_UNDIRECTED = (0, 1, 1, 1)
UNREACHABLE = np.iinfo(np.uint16).max  # hops_to of a node with no path to the goal
HOP_TABLE_MAX_NODES = 8192  # 128 MiB of uint16; larger roadmaps search once per goal
HOP_BLOCK_ROWS = 256  # rows of the hop table read at a time when scanning all of it


@dataclass(frozen=True)
class RoadmapConfig:
    """Parameters of the roadmap build (validated on construction)."""

    cmax: int = DEFAULT_CMAX
    min_node_size: int = 1
    metric: str = "cityblock"
    # infer the edge A -> C wherever A -> B and B -> C move the same object twice (the
    # second action picks where the first placed): one pick-and-place does the same
    compose: bool = True
    # after the cut, join the nodes the data says are one scene: two views of one scene (a
    # no-action tuple) in two nodes, and the nodes one action leads to from one node (or
    # comes from into one node), since a scene and a pick-and-place determine the next;
    # it never joins two scenes when the actions are exact (grid or quantised coordinates)
    merge_evidence: bool = True
    # the second kind of evidence above (one action from one node leads to one scene);
    # it iterates to a fixed point, so one node that mixes two scenes (a member that
    # confuses them) spreads the mix along every action: off by default
    merge_by_action: bool = False
    # at most how many rounds the by-action join runs (each joins what one action out of or
    # into the nodes of the round before says; it stops early once a round joins nothing):
    # 20, the cap it always had; 1 takes only the direct evidence, so a node that mixes two
    # scenes spreads the mix one action far, not along every action
    merge_rounds: int = 20
    # also merge nodes whose centroids lie closer than this quantile of the latent
    # distances of no-action pairs (single linkage; None: not at all). Off by default:
    # where views of one scene spread as far as scenes lie apart it joins scenes
    merge_quantile: float | None = None
    # how a query's latent snaps to a node: its ``vote`` nearest training observations vote
    # for their nodes with weight 1 / distance (planner.snap_node); 0: the nearest
    # centroid, the published rule (enslsr.defaults.DEFAULT_VOTE says why 9)
    vote: int = DEFAULT_VOTE

    def __post_init__(self) -> None:
        for name in ("cmax", "min_node_size", "merge_rounds"):
            check_int(name, getattr(self, name), 1)
        v = self.vote
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ConfigError(
                f"vote must be an integer >= 0 (0: the nearest centroid), got {v!r}", "vote"
            )
        if not isinstance(self.metric, str) or not self.metric:
            raise ConfigError(f"metric must be a non-empty string, got {self.metric!r}", "metric")
        q = self.merge_quantile
        if q is not None and (isinstance(q, bool) or not 0.0 < q <= 1.0):
            raise ConfigError(
                f"merge_quantile must be in (0, 1] or None, got {q!r}", "merge_quantile"
            )

    def to_dict(self) -> dict:
        return {
            "cmax": int(self.cmax),
            "min_node_size": int(self.min_node_size),
            "metric": self.metric,
            "compose": bool(self.compose),
            "merge_evidence": bool(self.merge_evidence),
            "merge_by_action": bool(self.merge_by_action),
            "merge_quantile": self.merge_quantile,
            # only where it acts, so S-LSRs built before the option keep their identity
            **({"merge_rounds": int(self.merge_rounds)} if self.merge_by_action else {}),
            # likewise: S-LSRs built before snapped to the nearest centroid (vote 0)
            **({"vote": int(self.vote)} if self.vote else {}),
        }


def action_join(rounds: int) -> dict:
    """The :class:`RoadmapConfig` settings of a by-action join in ``rounds`` rounds, with 0
    meaning none (the command line's and the experiments' way to name it in one number)."""
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
        raise ConfigError(
            f"merge_rounds must be an integer >= 0 (0: no join by action), got {rounds!r}",
            "merge_rounds",
        )
    return {"merge_by_action": True, "merge_rounds": int(rounds)} if rounds else {}


REVERSALS = ("swap", "negate", "none")  # how an action is walked back along an edge


def reverse_action(actions: np.ndarray, how: str = "swap") -> np.ndarray:
    """The way back along an edge. ``swap``: pick and place trade places, (p_x, p_y, r_x,
    r_y) -> (r_x, r_y, p_x, p_y) (an action vector of width 2h is a pick, the first h, and a
    place, the last h); ``negate``: -u (a displacement); ``none``: there is no way back."""
    actions = np.asarray(actions)
    if how == "negate":
        return -actions
    if how != "swap":
        raise ValueError(f"actions reversed by {how!r} cannot be walked backwards")
    width = actions.shape[-1]
    if width % 2:
        raise ValueError(f"an action of width {width} has no pick and place halves to swap")
    h = width // 2
    return np.concatenate([actions[..., h:], actions[..., :h]], axis=-1)


@dataclass
class Roadmap:
    """A built roadmap: kept nodes (centroid + composition) and edges with mean actions."""

    directed: bool
    cmax: int
    threshold: float
    centroids: np.ndarray
    compositions: list[np.ndarray]
    edges: np.ndarray
    edge_actions: np.ndarray
    edge_counts: np.ndarray
    reverse: str = "swap"  # how an undirected edge's action is walked back (REVERSALS)
    # a query snaps to the node its ``vote`` nearest training observations vote for
    # (planner.snap_node; ``member_latents``: the latents of every composed observation, in
    # the order of the compositions' ids); 0 or no latents: to the nearest centroid
    vote: int = 0
    member_latents: np.ndarray | None = None
    _graph: nx.Graph | None = field(default=None, init=False, repr=False, compare=False)
    _adj: tuple | None = field(default=None, init=False, repr=False, compare=False)
    _hop_table: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _steps: dict | None = field(default=None, init=False, repr=False, compare=False)
    _c64: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _voters: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def graph(self) -> nx.Graph | nx.DiGraph:
        """The roadmap as a networkx graph (cached); undirected edges carry their 'src'."""
        if self._graph is None:
            g = nx.DiGraph() if self.directed else nx.Graph()
            g.add_nodes_from(range(len(self.centroids)))
            rows = zip(self.edges.tolist(), self.edge_actions, self.edge_counts, strict=True)
            for (u, v), act, cnt in rows:
                g.add_edge(u, v, action=act, src=u, count=int(cnt))
            self._graph = g
        return self._graph

    def _adjacency(self) -> tuple[csr_matrix, csr_matrix]:
        """(successors, predecessors) as CSR matrices with ascending column ids (cached)."""
        if self._adj is None:
            n = len(self.centroids)
            e = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
            if not self.directed:
                e = np.concatenate([e, e[:, ::-1]])
            ones = np.ones(len(e), dtype=bool)
            fwd = csr_matrix((ones, (e[:, 0], e[:, 1])), shape=(n, n))
            fwd.sum_duplicates()  # also sorts each row's column ids
            back = fwd.T.tocsr()
            back.sort_indices()
            self._adj = (fwd, back)
        return self._adj

    def centroids64(self) -> np.ndarray:
        """The centroids as float64 (cached), for exact nearest-node distances."""
        if self._c64 is None:
            self._c64 = np.asarray(self.centroids, dtype=np.float64)
        return self._c64

    def voters(self) -> tuple[cKDTree, np.ndarray] | None:
        """(k-d tree over the latents (float64) of the training observations a query's snap
        counts, node of each), built on first use and cached; None when the roadmap snaps
        to the nearest centroid."""
        if not self.vote or self.member_latents is None or not len(self.member_latents):
            return None
        if self._voters is None:
            sizes = [len(c) for c in self.compositions]
            nodes = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes)
            self._voters = (cKDTree(np.asarray(self.member_latents, dtype=np.float64)), nodes)
        return self._voters

    @property
    def action_dim(self) -> int:
        """Width A of the roadmap's actions."""
        return int(np.asarray(self.edge_actions).shape[1])

    def step_action(self, u: int, v: int) -> np.ndarray:
        """The action (float32, A) that takes node ``u`` to node ``v`` along their edge;
        an undirected edge walked from its other end gives the reversed action."""
        if self._steps is None:
            steps: dict = {}
            acts = np.asarray(self.edge_actions, dtype=np.float32).reshape(-1, self.action_dim)
            for (a, b), act in zip(np.asarray(self.edges).reshape(-1, 2).tolist(), acts):
                if not self.directed:  # a later duplicate wins, as in graph()
                    steps[b, a] = reverse_action(act, self.reverse)
                steps[a, b] = act
            self._steps = steps
        return self._steps[u, v]

    def successors(self, u: int) -> np.ndarray:
        """Ids of the nodes one edge away from ``u`` (either way if undirected), ascending."""
        fwd = self._adjacency()[0]
        return fwd.indices[fwd.indptr[u] : fwd.indptr[u + 1]]

    def hops_to(self, goal: int) -> np.ndarray:
        """Edges on a shortest path from every node to ``goal``; UNREACHABLE where none.

        Breadth-first searches in scipy's C code over the reversed edges: from every node
        at once on first use (a uint16 table of n x n entries), or per goal
        above ``HOP_TABLE_MAX_NODES`` nodes."""
        back = self._adjacency()[1]
        if len(self.centroids) > HOP_TABLE_MAX_NODES:
            d = shortest_path(back, directed=True, unweighted=True, indices=int(goal))
            return np.where(np.isfinite(d), d, UNREACHABLE).astype(np.int64)
        if self._hop_table is None:
            d = shortest_path(back, directed=True, unweighted=True)  # row g: hops to g
            self._hop_table = np.where(np.isfinite(d), d, UNREACHABLE).astype(np.uint16)
        return self._hop_table[int(goal)].astype(np.int64)

    def longest_route(self) -> tuple[int, int, int]:
        """``(start, goal, hops)``: a pair of nodes with a path between them that is the
        longest shortest path of the roadmap (``(0, 0, 0)`` when no edge joins any two);
        from the hop table, or above ``HOP_TABLE_MAX_NODES`` nodes the farthest node from
        node 0's side of one search."""
        n = len(self.centroids)
        if n == 0:
            return 0, 0, 0
        if n > HOP_TABLE_MAX_NODES:
            d = self.hops_to(0)
            d = np.where(d == UNREACHABLE, -1, d)
            u = int(np.argmax(d))
            return u, 0, int(max(d[u], 0))
        self.hops_to(0)  # builds the table
        best = (0, 0, 0)
        for lo in range(0, n, HOP_BLOCK_ROWS):  # in blocks: no n x n copy of the table
            block = self._hop_table[lo : lo + HOP_BLOCK_ROWS]
            d = np.where(block == UNREACHABLE, -1, block.astype(np.int32))
            g, u = np.unravel_index(int(np.argmax(d)), d.shape)  # row g: hops to g
            if d[g, u] > best[2]:
                best = (int(u), int(lo + g), int(d[g, u]))
        return best

    def n_components(self) -> int:
        """Number of weakly connected components of the roadmap graph."""
        g = self.graph()
        if g.number_of_nodes() == 0:
            return 0
        if self.directed:
            return nx.number_weakly_connected_components(g)
        return nx.number_connected_components(g)

    def to_arrays(self) -> dict[str, np.ndarray | int | float | bool]:
        """Flat arrays for serialisation; compositions as CSR (comp_ptr, comp_ids)."""
        sizes = [len(c) for c in self.compositions]
        ptr = np.zeros(len(sizes) + 1, dtype=np.int64)
        np.cumsum(sizes, out=ptr[1:])
        ids = (
            np.concatenate(self.compositions).astype(np.int64)
            if self.compositions
            else np.zeros(0, dtype=np.int64)
        )
        return {
            "directed": bool(self.directed),
            "cmax": int(self.cmax),
            "threshold": float(self.threshold),
            "centroids": np.asarray(self.centroids, dtype=np.float32),
            "comp_ptr": ptr,
            "comp_ids": ids,
            "edges": np.asarray(self.edges, dtype=np.int64),
            "edge_actions": np.asarray(self.edge_actions, dtype=np.float32),
            "edge_counts": np.asarray(self.edge_counts, dtype=np.int64),
            "reverse": str(self.reverse),
            **(
                {
                    "vote": int(self.vote),
                    "member_latents": np.asarray(self.member_latents, dtype=np.float32),
                }
                if self.vote and self.member_latents is not None
                else {}
            ),
        }

    @classmethod
    def from_arrays(cls, d: dict) -> Roadmap:
        """Inverse of ``to_arrays``; raises ValueError naming the first malformed field."""

        def get(name: str) -> np.ndarray:
            if name not in d:
                raise ValueError(f"roadmap field {name!r} is missing")
            return np.asarray(d[name])

        def scalar(name: str, kinds: str) -> np.generic:
            a = get(name)
            if a.shape != () or a.dtype.kind not in kinds:
                raise ValueError(f"roadmap field {name!r} must be a scalar of kind {kinds!r}")
            return a.item()

        def arr(name: str, kinds: str, ndim: int, width: int | None = None) -> np.ndarray:
            a = get(name)
            if a.dtype.kind not in kinds or a.ndim != ndim or (width and a.shape[1] != width):
                raise ValueError(
                    f"roadmap field {name!r} has dtype {a.dtype} shape {a.shape}, expected "
                    f"kind {kinds!r} with {ndim} dims" + (f" x {width}" if width else "")
                )
            return a

        directed = scalar("directed", "b")
        cmax = scalar("cmax", "iu")
        threshold = float(scalar("threshold", "fiu"))
        if cmax < 1:
            raise ValueError(f"roadmap field 'cmax' must be >= 1, got {cmax}")
        centroids = arr("centroids", "f", 2).astype(np.float32)
        ptr = arr("comp_ptr", "iu", 1).astype(np.int64)
        ids = arr("comp_ids", "iu", 1).astype(np.int64)
        edges = arr("edges", "iu", 2, 2).astype(np.int64)
        actions = arr("edge_actions", "f", 2).astype(np.float32)
        if actions.shape[1] < 1:
            raise ValueError("roadmap field 'edge_actions' has no action columns")
        counts = arr("edge_counts", "iu", 1).astype(np.int64)
        n = len(centroids)
        if len(ptr) != n + 1 or ptr[0] != 0 or ptr[-1] != len(ids) or np.any(np.diff(ptr) < 1):
            raise ValueError("roadmap field 'comp_ptr' does not match centroids/comp_ids")
        if len(edges) and (
            edges.min() < 0 or edges.max() >= n or np.any(edges[:, 0] == edges[:, 1])
        ):
            raise ValueError("roadmap field 'edges' holds an out-of-range node or a self-loop")
        if len(actions) != len(edges) or len(counts) != len(edges) or np.any(counts < 0):
            raise ValueError("roadmap fields 'edge_actions'/'edge_counts' do not match 'edges'")
        if not (np.isfinite(centroids).all() and np.isfinite(actions).all()):
            raise ValueError("roadmap field 'centroids' or 'edge_actions' is not finite")
        reverse = d.get("reverse", "swap")  # roadmaps written before it was recorded: swap
        if isinstance(reverse, np.ndarray) and reverse.shape == () and reverse.dtype.kind == "U":
            reverse = str(reverse)  # as np.load gives it
        if not isinstance(reverse, str) or reverse not in REVERSALS:
            raise ValueError(f"roadmap field 'reverse' must be one of {REVERSALS}, got {reverse!r}")
        if not directed and reverse == "none":
            raise ValueError("an undirected roadmap needs a way to reverse its actions")
        comps = [ids[ptr[i] : ptr[i + 1]].copy() for i in range(n)]
        vote, voters = 0, None  # roadmaps written before the vote: the nearest centroid
        if "vote" in d:
            vote = int(scalar("vote", "iu"))
            if vote < 1:
                raise ValueError(f"roadmap field 'vote' must be >= 1 when stored, got {vote}")
            voters = arr("member_latents", "f", 2).astype(np.float32)
            if voters.shape != (len(ids), centroids.shape[1]):
                raise ValueError(
                    f"roadmap field 'member_latents' has shape {voters.shape}, expected "
                    f"{(len(ids), centroids.shape[1])} (one latent per composed observation)"
                )
            if not np.isfinite(voters).all():
                raise ValueError("roadmap field 'member_latents' is not finite")
        return cls(
            bool(directed),
            int(cmax),
            threshold,
            centroids,
            comps,
            edges,
            actions,
            counts,
            reverse,
            vote,
            voters,
        )


@dataclass(frozen=True)
class CutGraph:
    """The pruned graph at one cut, nodes numbered by their first observation row."""

    labels: np.ndarray  # (n,) cluster label of each observation row, 0..K-1
    kept: np.ndarray  # (N,) cluster label of each kept node, in node order
    edges: np.ndarray  # (E, 2) int64 node indices
    edge_actions: np.ndarray  # (E, A) float64 mean action, oriented edges[:,0] -> edges[:,1]
    edge_counts: np.ndarray  # (E,) int64
    n_components: int


def cut_graph(
    labels: np.ndarray,
    pairs: np.ndarray,
    actions: np.ndarray | None,
    *,
    directed: bool,
    min_node_size: int,
    reverse: str = "swap",
) -> CutGraph:
    """Graph of one flat clustering: no self-loops, small then isolated nodes pruned;
    undirected edges are stored (low, high) with their actions reversed by ``reverse``."""
    _, labels = np.unique(np.asarray(labels), return_inverse=True)
    labels = labels.astype(np.int64)
    k = int(labels.max()) + 1 if len(labels) else 0
    big = np.bincount(labels, minlength=k) >= min_node_size
    la, lb = labels[pairs[:, 0]], labels[pairs[:, 1]]
    keep = (la != lb) & big[la] & big[lb]
    la, lb = la[keep], lb[keep]
    acts = None if actions is None else np.asarray(actions, dtype=np.float64)[keep]
    # node order: by the first observation row in each cluster, deterministic for the input
    first = np.full(k, len(labels), dtype=np.int64)
    np.minimum.at(first, labels, np.arange(len(labels)))
    used = np.zeros(k, dtype=bool)
    used[la] = True
    used[lb] = True
    kept = np.flatnonzero(used)
    kept = kept[np.argsort(first[kept], kind="stable")]
    node_of = np.full(k, -1, dtype=np.int64)
    node_of[kept] = np.arange(len(kept))
    su, sv = node_of[la], node_of[lb]
    if not directed:  # re-orient along node ids so edges are stored as (low, high)
        flip = su > sv
        su, sv = np.where(flip, sv, su), np.where(flip, su, sv)
        if acts is not None:
            acts = np.where(flip[:, None], reverse_action(acts, reverse), acts)
    keys, inv = np.unique(su * max(len(kept), 1) + sv, return_inverse=True)
    counts = np.bincount(inv, minlength=len(keys)).astype(np.int64)
    mean = np.zeros((len(keys), 4 if acts is None else acts.shape[1]))
    if acts is not None:
        np.add.at(mean, inv, acts)
        mean /= np.maximum(counts, 1)[:, None]
    edges = np.stack([keys // max(len(kept), 1), keys % max(len(kept), 1)], axis=1)
    n_comp = 0
    if len(kept):
        adj = coo_matrix(
            (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(kept), len(kept))
        )
        n_comp = int(connected_components(adj, directed=False)[0])
    return CutGraph(labels, kept, edges.astype(np.int64), mean, counts, n_comp)


def compute_linkage(latents: np.ndarray, metric: str = "cityblock") -> np.ndarray:
    """Average-linkage tree of the latent codes (the expensive part, done once).

    The condensed distances go in, not the codes: given a square code matrix that happens
    to be symmetric with a zero diagonal, linkage would warn that it looks like a distance
    matrix (it still treats it as codes; pdist is what it would compute)."""
    return linkage(pdist(np.asarray(latents, dtype=np.float64), metric=metric), method="average")


def cut_thresholds(z: np.ndarray) -> np.ndarray:
    """Every distinct cut height of a linkage: its distinct merge heights, plus 0.0 for the
    all-singletons cut when no merge has height 0 (identical points cannot be separated)."""
    heights = np.unique(z[:, 2])
    return np.concatenate([[0.0], heights]) if len(heights) and heights[0] > 0 else heights


def evaluate_cut(
    z: np.ndarray, pairs: np.ndarray, threshold: float, *, directed: bool, min_node_size: int
) -> tuple[int, int]:
    """(edges, weakly connected components) at one cut, from scratch (brute force)."""
    g = cut_graph(
        fcluster(z, float(threshold), "distance"),
        pairs,
        None,
        directed=directed,
        min_node_size=min_node_size,
    )
    return len(g.edges), g.n_components


def sweep_cuts(
    z: np.ndarray, pairs: np.ndarray, *, directed: bool, min_node_size: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges and components at every distinct cut, in one incremental pass over the merges.

    Nodes are union-find representatives; each keeps a dict neighbour -> direction mask and
    ``bw`` (weighted degree towards big nodes, big = size >= min_node_size). Merges fold the
    smaller dict into the larger (self-loops vanish). Components of the big graph live in a
    second union-find with an edge count per component; contraction never splits a component,
    and a component without edges is a lone node, pruned as isolated, so it is not counted.
    """
    n = z.shape[0] + 1
    m = int(min_node_size)
    w = _W_DIRECTED if directed else _W_UNDIRECTED
    size = [1] * n
    adj: list[dict | None] = [{} for _ in range(n)]
    for i, j in pairs.tolist():
        if i != j:
            mi = 1 if directed else 3
            adj[i][j] = adj[i].get(j, 0) | mi
            adj[j][i] = adj[j].get(i, 0) | _FLIP[mi]
    big0 = m <= 1
    bw = [sum(w[v] for v in d.values()) if big0 else 0 for d in adj]
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    ecomp = [0] * n
    if big0:
        for i, d in enumerate(adj):
            for j in d:
                ri, rj = find(i), find(j)
                if ri != rj:
                    parent[ri] = rj
        for i in range(n):
            ecomp[find(i)] += bw[i]
        ecomp = [e // 2 for e in ecomp]
    n_edges = sum(bw) // 2 if big0 else 0
    n_comp = sum(1 for i in range(n) if parent[i] == i and ecomp[i] > 0)
    heights = z[:, 2].tolist()
    if any(b < a for a, b in zip(heights, heights[1:], strict=False)):
        raise ValueError("linkage heights are not monotone; average linkage expected")
    thr, out_e, out_c = [], [], []
    if heights and heights[0] > 0:
        thr.append(0.0), out_e.append(n_edges), out_c.append(n_comp)
    rep = list(range(n)) + [0] * (n - 1)
    for k, (ca, cb) in enumerate(z[:, :2].astype(np.int64).tolist()):
        a, b = rep[ca], rep[cb]
        if len(adj[a]) < len(adj[b]):
            a, b = b, a
        adja, adjb = adj[a], adj[b]
        big_a, big_b = size[a] >= m, size[b] >= m
        size[a] += size[b]
        big_c = size[a] >= m
        mab = adja.pop(b, 0)
        adjb.pop(a, None)
        before = (bw[a] if big_a else 0) + (bw[b] if big_b else 0)
        if big_a and big_b:
            before -= w[mab]
        if big_b and mab:
            bw[a] -= w[mab]
        roots = set()
        if big_c and not big_a:  # a turns big: its neighbours gain it, its big ones join
            for x, mx in adja.items():
                bw[x] += w[mx]
                if size[x] >= m:
                    roots.add(find(x))
        for x, mbx in adjb.items():
            adjx = adj[x]
            del adjx[b]
            old = adja.get(x, 0)
            new = old | mbx
            big_x = size[x] >= m
            bw[x] += (w[new] - w[old] if big_c else 0) - (w[mbx] if big_b else 0)
            if big_x:
                bw[a] += w[new] - w[old]
                if big_c and not big_b:
                    roots.add(find(x))
            adjx[a] = _FLIP[new]
            adja[x] = new
        adj[b] = None
        rep[n + k] = a
        if big_c:
            delta = bw[a] - before
            n_edges += delta
            roots.add(find(a))
            if big_b:
                roots.add(find(b))
            n_comp -= sum(1 for r in roots if ecomp[r] > 0)
            total = sum(ecomp[r] for r in roots) + delta
            top = roots.pop()
            for r in roots:
                parent[r] = top
            ecomp[top] = total
            n_comp += total > 0
        if k == n - 2 or heights[k + 1] != heights[k]:
            thr.append(heights[k]), out_e.append(n_edges), out_c.append(n_comp)
    return (
        np.asarray(thr, dtype=np.float64),
        np.asarray(out_e, dtype=np.int64),
        np.asarray(out_c, dtype=np.int64),
    )


def select_cut(edges: np.ndarray, components: np.ndarray, cmax: int) -> int:
    """Index of the best cut: most edges with components <= cmax, then fewer components,
    then the smaller threshold (cuts are given in increasing threshold order)."""
    ok = np.flatnonzero(np.asarray(components) <= cmax)
    if len(ok) == 0:
        raise ValueError(f"no cut has at most cmax={cmax} weakly connected components")
    best = min(ok.tolist(), key=lambda i: (-int(edges[i]), int(components[i]), i))
    return int(best)


def _validate(
    latents: np.ndarray, obs_ids: np.ndarray, pairs: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    latents, obs_ids = np.asarray(latents), np.asarray(obs_ids)
    pairs, actions = np.asarray(pairs), np.asarray(actions)
    if latents.ndim != 2 or latents.shape[0] < 2 or latents.shape[1] < 1:
        raise ValueError(f"latents must be (n >= 2, d >= 1), got shape {latents.shape}")
    if latents.dtype.kind not in "fiu" or not np.isfinite(latents).all():
        raise ValueError("latents must be finite real numbers")
    n = latents.shape[0]
    if obs_ids.shape != (n,) or obs_ids.dtype.kind not in "iu":
        raise ValueError(f"obs_ids must be ({n},) integers, got {obs_ids.dtype} {obs_ids.shape}")
    if len(np.unique(obs_ids)) != n:
        raise ValueError("obs_ids must be unique")
    if pairs.size == 0:
        pairs = pairs.reshape(0, 2)
    if pairs.ndim != 2 or pairs.shape[1] != 2 or pairs.dtype.kind not in "iu":
        raise ValueError(f"pairs must be (T, 2) integers, got {pairs.dtype} {pairs.shape}")
    if len(pairs) and (pairs.min() < 0 or pairs.max() >= n):
        raise ValueError(f"pairs holds a row index outside [0, {n})")
    if actions.ndim != 2 or len(actions) != len(pairs) or actions.shape[1] < 1:
        raise ValueError(f"actions must be ({len(pairs)}, A) real, got shape {actions.shape}")
    if actions.dtype.kind not in "fiu":
        raise ValueError(f"actions must be real numbers, got dtype {actions.dtype}")
    if not np.isfinite(actions).all():
        raise ValueError("actions must be finite")
    return latents.astype(np.float64), obs_ids.astype(np.int64), pairs.astype(np.int64), actions


def _pair_distances(latents: np.ndarray, pairs: np.ndarray, metric: str) -> np.ndarray:
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if metric == "cityblock":  # the roadmap's metric, without a Python loop
        return np.abs(latents[pairs[:, 0]] - latents[pairs[:, 1]]).sum(axis=1)
    return np.array([cdist(latents[[a]], latents[[b]], metric)[0, 0] for a, b in pairs.tolist()])


def merge_distance(
    latents: np.ndarray, same_pairs: np.ndarray, pairs: np.ndarray, q: float, metric: str
) -> float:
    """How close two nodes must be to be taken for one scene: the ``q`` quantile of the
    latent distances between two views of one scene (``same_pairs``), but never more than
    half the 1 % quantile of the distances across an action (``pairs``): in a latent space
    that does not yet separate scenes, views of one scene lie as far apart as scenes do."""
    tau = float(np.quantile(_pair_distances(latents, same_pairs, metric), q))
    if len(pairs):
        tau = min(tau, 0.5 * float(np.quantile(_pair_distances(latents, pairs, metric), 0.01)))
    return tau


def _join(labels: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Labels after joining the clusters ``a[i]`` and ``b[i]`` for every i (and whatever
    those joins connect)."""
    k = int(labels.max()) + 1
    links = coo_matrix((np.ones(len(a)), (a, b)), shape=(k, k))
    return connected_components(links, directed=False)[1][labels]


def merge_by_evidence(
    labels: np.ndarray,
    same_pairs: np.ndarray | None,
    pairs: np.ndarray,
    actions: np.ndarray,
    *,
    directed: bool = True,
    reverse: str = "swap",
    tol: float = SAME_ACTION_TOL,
    rounds: int = 20,
) -> np.ndarray:
    """Labels after joining the clusters the data says hold one scene: the two rows of a
    no-action pair (``same_pairs``), then, until nothing changes, the clusters one action
    leads to from one cluster, and the clusters from which one action leads into one
    cluster (a scene and an action within ``tol`` determine the scene after and before).
    Undirected (every action can be undone): each tuple counts backwards too, with its
    action reversed by ``reverse`` (:func:`reverse_action`)."""
    _, labels = np.unique(np.asarray(labels), return_inverse=True)
    if same_pairs is not None and len(same_pairs):
        same_pairs = np.asarray(same_pairs, dtype=np.int64).reshape(-1, 2)
        labels = _join(labels, labels[same_pairs[:, 0]], labels[same_pairs[:, 1]])
    if len(pairs) == 0:
        return labels
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    actions = np.asarray(actions, dtype=np.float64)
    if not directed and reverse != "none" and (reverse != "swap" or actions.shape[-1] % 2 == 0):
        pairs = np.concatenate([pairs, pairs[:, ::-1]])
        actions = np.concatenate([actions, reverse_action(actions, reverse)])
    act = np.round(actions / tol).astype(np.int64)
    for _ in range(rounds):
        _, labels = np.unique(labels, return_inverse=True)
        before, after = labels[pairs[:, 0]], labels[pairs[:, 1]]
        a, b = [], []
        for src, dst in ((before, after), (after, before)):
            _, group = np.unique(np.column_stack([src, act]), axis=0, return_inverse=True)
            group = group.ravel()
            first = np.zeros(int(group.max()) + 1, dtype=np.int64)
            first[group[::-1]] = np.arange(len(group))[::-1]  # each group's first tuple
            a.append(dst), b.append(dst[first[group]])
        joined = _join(labels, np.concatenate(a), np.concatenate(b))
        if len(np.unique(joined)) == len(np.unique(labels)):
            return joined
        labels = joined
    return labels


def merge_clusters(latents: np.ndarray, labels: np.ndarray, tau: float, metric: str) -> np.ndarray:
    """Labels after joining clusters whose centroids lie within ``tau`` of each other
    (single linkage over the centroids: the clustering cut, then this scale's repair)."""
    _, labels = np.unique(np.asarray(labels), return_inverse=True)
    k = int(labels.max()) + 1 if len(labels) else 0
    if k < 2:
        return labels
    sums = np.zeros((k, latents.shape[1]))
    np.add.at(sums, labels, latents)
    centroids = sums / np.bincount(labels, minlength=k)[:, None]
    groups = fcluster(linkage(pdist(centroids, metric=metric), "single"), tau, "distance")
    return (groups - 1)[labels]


COMPOSE_ROUNDS = 3  # compositions of compositions: an object moved up to 2**3 times in a row
COMPOSE_CHUNK = 1 << 20  # candidate (step, next step) pairs looked at in one block


def _compositions(step: dict, h: int, tol: float, directed: bool) -> dict:
    """One round of :func:`compose_edges`: {(a, c): action} for every new pair of nodes,
    each with the first composition met walking ``step`` in its order (and, for each step
    a -> b, the steps out of b in theirs), in that order."""
    keys = np.array(list(step), dtype=np.int64).reshape(-1, 2)
    vals = np.array(list(step.values()), dtype=np.float64).reshape(len(keys), 2 * h)
    n = int(keys.max()) + 1
    by_src = np.argsort(keys[:, 0], kind="stable")  # each node's steps out, in step order
    lo = np.searchsorted(keys[by_src, 0], keys[:, 1], side="left")
    count = np.searchsorted(keys[by_src, 0], keys[:, 1], side="right") - lo
    known = np.sort(keys[:, 0] * n + keys[:, 1])
    begins = np.cumsum(count) - count  # where each step's pairs begin in the walk
    found_ac: list[np.ndarray] = []
    found_u: list[np.ndarray] = []
    first = 0
    while first < len(keys):  # blocks of whole steps, about COMPOSE_CHUNK pairs each
        last = max(first + 1, int(np.searchsorted(begins, begins[first] + COMPOSE_CHUNK)))
        cnt = count[first:last]
        i = np.repeat(np.arange(first, last), cnt)  # step a -> b, once per step out of b
        r = np.arange(len(i)) - np.repeat(begins[first:last] - begins[first], cnt)
        j = by_src[np.repeat(lo[first:last], cnt) + r]  # the r-th step out of b
        first = last
        a, c = keys[i, 0], keys[j, 1]
        d = vals[j, :h] - vals[i, h:]
        ok = np.sqrt(np.einsum("ij,ij->i", d, d)) < tol  # the same object picked again
        comp = np.concatenate([vals[i, :h], vals[j, h:]], axis=1)
        d = comp[:, :h] - comp[:, h:]
        ok &= np.sqrt(np.einsum("ij,ij->i", d, d)) >= tol  # not put back: an action
        ok &= c != a
        code = a * n + c
        at = np.minimum(np.searchsorted(known, code), len(known) - 1)
        ok &= known[at] != code  # not a step already
        found_ac.append(np.column_stack([a[ok], c[ok]]))
        found_u.append(comp[ok])
    ac = np.concatenate(found_ac) if found_ac else np.zeros((0, 2), np.int64)
    u = np.concatenate(found_u) if found_u else np.zeros((0, 2 * h))
    pair = ac[:, 0] * n + ac[:, 1] if directed else ac.min(1) * n + ac.max(1)
    _, kept = np.unique(pair, return_index=True)  # the first composition of each pair
    kept.sort()
    return {(int(x), int(y)): u[k] for k, (x, y) in zip(kept.tolist(), ac[kept].tolist())}


def compose_edges(
    edges: np.ndarray, actions: np.ndarray, *, directed: bool, tol: float = SAME_ACTION_TOL
) -> tuple[np.ndarray, np.ndarray]:
    """The edges (and their actions) implied by pick-and-place: where A -> B moves an
    object to a place and B -> C picks it up there again (the place of the first action
    within ``tol`` of the pick of the second, Euclidean), one action from the first pick to
    the second place takes A to C. A composition that puts the object back where it was
    (A and C one scene) adds nothing, nor does one between nodes already joined. Rounds
    repeat until nothing new appears (at most ``COMPOSE_ROUNDS``)."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    actions = np.asarray(actions, dtype=np.float64)
    width = actions.shape[-1] if actions.ndim == 2 else 0
    if width % 2 or len(edges) == 0:
        return np.zeros((0, 2), np.int64), np.zeros((0, width))
    h = width // 2
    # the walkable steps in a fixed order (the edges', then each round's new ones): the
    # first composition found in that order is the one kept for a pair of nodes
    step: dict[tuple[int, int], np.ndarray] = {}
    for (a, b), u in zip(edges.tolist(), actions):
        step[a, b] = u
        if not directed:
            step[b, a] = reverse_action(u)
    new_e: list[tuple[int, int]] = []
    new_u: list[np.ndarray] = []
    for _ in range(COMPOSE_ROUNDS):
        found = _compositions(step, h, tol, directed)
        if not found:
            break
        for (a, c), u in found.items():
            step[a, c] = u
            if not directed:
                step[c, a] = reverse_action(u)
            lo, hi = (a, c) if directed or a < c else (c, a)
            new_e.append((lo, hi))
            new_u.append(u if (lo, hi) == (a, c) else reverse_action(u))
    if not new_e:
        return np.zeros((0, 2), np.int64), np.zeros((0, width))
    return np.asarray(new_e, dtype=np.int64), np.asarray(new_u, dtype=np.float64)


def build_roadmap(
    latents: np.ndarray,
    obs_ids: np.ndarray,
    pairs: np.ndarray,
    actions: np.ndarray,
    *,
    directed: bool,
    config: RoadmapConfig = RoadmapConfig(),
    same_pairs: np.ndarray | None = None,
    pick_place: bool = True,
    reverse: str = "swap",
) -> Roadmap:
    """Build the roadmap at the exactly optimal cut of one average-linkage clustering.

    ``same_pairs`` (row pairs of two views of one scene, the no-action tuples) are evidence
    for :func:`merge_by_evidence` (``config.merge_evidence``) and set the merge distance
    (``config.merge_quantile``). Edges are composed (``config.compose``) only where the
    actions are pick-and-places (``pick_place``); an undirected roadmap walks an edge back
    with ``reverse`` (:func:`reverse_action`; ``none`` only for directed roadmaps)."""
    if reverse not in REVERSALS:
        raise ValueError(f"reverse must be one of {REVERSALS}, got {reverse!r}")
    if not directed and reverse == "none":
        raise ValueError("an undirected roadmap needs a way to reverse its actions")
    latents, obs_ids, pairs, actions = _validate(latents, obs_ids, pairs, actions)
    z = compute_linkage(latents, config.metric)
    thr, n_e, n_c = sweep_cuts(z, pairs, directed=directed, min_node_size=config.min_node_size)
    best = select_cut(n_e, n_c, config.cmax)
    threshold = float(thr[best])
    g = cut_graph(
        fcluster(z, threshold, "distance"),
        pairs,
        actions,
        directed=directed,
        min_node_size=config.min_node_size,
        reverse=reverse,
    )
    if len(g.edges) != n_e[best] or g.n_components != n_c[best]:
        raise RuntimeError(
            f"rebuild at {threshold} gives {len(g.edges)} edges/"
            f"{g.n_components} components, sweep said {n_e[best]}/{n_c[best]}"
        )
    merged = g.labels
    if config.merge_evidence:
        # a pick-and-place determines its outcome; other actions (a displacement, a
        # command) need not, so only the views of one scene are joined there
        merged = merge_by_evidence(
            merged,
            same_pairs,
            pairs if pick_place and config.merge_by_action else pairs[:0],
            actions if pick_place and config.merge_by_action else actions[:0],
            directed=directed,
            reverse=reverse,
            rounds=config.merge_rounds,
        )
    if config.merge_quantile is not None and same_pairs is not None and len(same_pairs):
        tau = merge_distance(latents, same_pairs, pairs, config.merge_quantile, config.metric)
        merged = merge_clusters(latents, merged, tau, config.metric)
    if merged is not g.labels:
        g = cut_graph(
            merged,
            pairs,
            actions,
            directed=directed,
            min_node_size=config.min_node_size,
            reverse=reverse,
        )
    edges, edge_actions, counts = g.edges, g.edge_actions, g.edge_counts
    if config.compose and pick_place:  # inferred edges carry count 0: no tuple crossed them
        more, more_u = compose_edges(edges, edge_actions, directed=directed)
        edges = np.concatenate([edges, more])
        edge_actions = np.concatenate([edge_actions, more_u])
        counts = np.concatenate([counts, np.zeros(len(more), np.int64)])
    order = np.argsort(g.labels, kind="stable")
    bounds = np.searchsorted(g.labels[order], np.arange(int(g.labels.max()) + 2))
    centroids = np.zeros((len(g.kept), latents.shape[1]), dtype=np.float32)
    compositions, voters = [], []
    for node, lab in enumerate(g.kept.tolist()):
        rows = order[bounds[lab] : bounds[lab + 1]]
        centroids[node] = latents[rows].mean(axis=0)
        rows = rows[np.argsort(obs_ids[rows], kind="stable")]  # the composition's order
        compositions.append(obs_ids[rows])
        voters.append(latents[rows])
    return Roadmap(
        bool(directed),
        config.cmax,
        threshold,
        centroids,
        compositions,
        edges,
        edge_actions.astype(np.float32),
        counts,
        reverse,
        int(config.vote),
        np.concatenate(voters).astype(np.float32) if config.vote and voters else None,
    )
