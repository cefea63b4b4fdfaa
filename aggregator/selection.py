"""ENS-LSR plan selection (the paper's Algorithm 1), pure numpy, no network.

Input: for each of the m members, the list of its candidate plans for one query. A plan is
anything with ``actions`` ((k, A) actions of one width A for every plan: A = 4 for the
simulated tasks' pick-and-places, any A for an imported dataset's action vectors) and
``compositions`` (k + 1 arrays of training-observation ids, one per node), e.g.
:class:`worker.planner.Plan`.

For a plan P_ij (member i, plan j) the cumulative score is

    c_ij = sum over the other members k that returned plans of  max_l s(P_ij, P_kl)

and the output is every plan whose score equals the maximum (ties kept). The similarity
``s`` is by default s^u + s^n:

* ``s^u`` action similarity: the action plans are flattened (p_x, p_y, r_x, r_y, ...; A
  values per action), the shorter zero-padded to the longer, and s^u = (1 + cos) / 2, in
  [0, 1].
* ``s^n`` node similarity: Jaccard similarity of the unions of the plans' node
  compositions, in [0, 1].

Ablation measures (the paper's section on similarity measures), each usable alone:

* ``su_eucl``: minus the Euclidean distance of the action plans; only defined for plans of
  equal length.
* ``su_edit``: minus the weighted edit distance turning one action plan into the other; two
  actions are equal when their Euclidean distance is below 0.5; insertion costs 0.5,
  deletion 1. The paper's substitution cost is cut off in its text: we charge 1.0, the cost
  of a deletion, so replacing a wrong action is never dearer than dropping it.
* ``sn_indiv``: the sum over node positions of the Jaccard similarity of the individual node
  compositions; only defined for plans with the same number of nodes.

Edge cases, decided here once (tests pin each):

* A member that returned no plans takes no part: it neither scores nor is scored against
  (the max over its empty set is undefined), so it does not lower anyone's score.
* One member only (or only one member with plans): every score is the empty sum 0, so all
  of its plans are selected, which is what Algorithm 1 gives when nobody can disagree.
* No plans at all: the selection is empty.
* Zero-length plans (start node = goal node, no actions): their padded action vector is
  all zeros. Cosine of two zero vectors is taken as 1 (identical empty plans), of a zero
  and a non-zero vector as 0 (s^u = 0.5). Their node set is the one node's composition.
* Where a measure is undefined for a pair (``su_eucl`` and ``sn_indiv`` across lengths) the
  pair is left out of that member's max; when no plan of member k is comparable, member k
  adds the measure's floor: 0 for ``sn_indiv`` (no overlap), and for ``su_eucl`` the lowest
  value defined in that query minus 1, so an unmatched plan is never rewarded over a
  matched one (an empty sum would otherwise beat every negative distance).
* Ties: scores within ``TIE_TOL`` of the maximum count as equal (float sums in a different
  order differ in the last bits).

Agreement (:func:`agreement`), how far the members back a selected set, in [0, 1]: the
lowest cumulative score among the selected plans divided by the number of other members
that answered (``answered - 1``, members that answered without a plan included, so a
member that found no path counts against agreement) and by the largest similarity of one
pair (2 for ``s``, 1 for ``su`` and ``sn``). For ENS-LSR every selected plan has the
maximum score, so this is the maximum c_ij normalised; for the naive ensemble (every plan
selected) it is the weakest plan's, since the caller may draw any of them. 1.0 means
every other member proposed an identical plan (same actions, same node compositions).
Only one member answered at all, and with plans: 1.0 (nobody can disagree); one member
with plans among others that answered without: 0.0 (each of those counts against it,
as above). No plan selected: 0.0.
The unbounded ablation measures (``su_eucl``, ``su_edit``, ``sn_indiv``) have none (None).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from enslsr.errors import ConfigError, InputError

MEASURES = ("s", "su", "sn", "su_eucl", "su_edit", "sn_indiv")
AGREEMENT_SCALE = {"s": 2.0, "su": 1.0, "sn": 1.0}  # the largest similarity of one pair
TIE_TOL = 1e-9
EDIT_TAU = 0.5
EDIT_INSERT = 0.5
EDIT_DELETE = 1.0
EDIT_SUBSTITUTE = 1.0


@dataclass(frozen=True)
class Candidates:
    """Every candidate plan of one query, flattened: plan p belongs to ``member[p]``."""

    member: np.ndarray  # (P,) member index of each plan (members in input order)
    index: np.ndarray  # (P,) the plan's index within its member's list
    lengths: np.ndarray  # (P,) number of actions
    actions: np.ndarray  # (P, A * L) flattened, zero-padded action plans
    node_sets: np.ndarray  # (P, N) bool: union of the plan's node compositions
    node_ids: np.ndarray  # (M,) renumbered observation id of each (node, observation) entry
    node_of: np.ndarray  # (M,) global node number t of each entry (plans' nodes in order)
    node_start: np.ndarray  # (P + 1,) plan p's nodes are node numbers node_start[p]..[p+1]-1
    n_members: int
    width: int = 4  # A, the values of one action

    @classmethod
    def from_plans(cls, plan_sets: Sequence[Sequence]) -> Candidates:
        member, index, acts, comps = [], [], [], []
        width = None
        for i, plans in enumerate(plan_sets):
            for j, p in enumerate(plans):
                a = np.asarray(p.actions, dtype=np.float64)
                if a.ndim != 2 and a.size == 0:
                    a = a.reshape(0, width or 4)
                if a.ndim != 2:
                    raise InputError(
                        f"plan {j} of member {i} has actions of shape {a.shape}, not (k, A)"
                    )
                if width is None and len(a):
                    width = a.shape[1]
                if len(a) and a.shape[1] != width:
                    raise InputError(
                        f"plan {j} of member {i} has actions of width {a.shape[1]}, "
                        f"another plan's have {width}"
                    )
                c = [np.asarray(x, dtype=np.int64).ravel() for x in p.compositions]
                if len(c) != len(a) + 1:
                    raise InputError(
                        f"plan {j} of member {i} has {len(a)} actions but {len(c)} nodes"
                    )
                member.append(i), index.append(j), acts.append(a), comps.extend(c)
        n = len(member)
        width = width or 4
        lengths = np.array([len(a) for a in acts], dtype=np.int64)
        flat = np.zeros((n, width * int(lengths.max()) if n else 0))
        for p, a in enumerate(acts):
            flat[p, : a.size] = a.ravel()
        node_start = np.concatenate([[0], np.cumsum(lengths + 1)]).astype(np.int64)
        sizes = np.array([len(x) for x in comps], dtype=np.int64)
        raw = np.concatenate(comps) if comps else np.zeros(0, dtype=np.int64)
        # observation ids that occur anywhere, renumbered 0..N-1 so bit sets stay small
        ids, node_ids = np.unique(raw, return_inverse=True)
        node_of = np.repeat(np.arange(len(comps), dtype=np.int64), sizes)
        plan_of_node = np.repeat(np.arange(n, dtype=np.int64), lengths + 1)
        sets = np.zeros((n, len(ids)), dtype=bool)
        sets[plan_of_node[node_of], node_ids] = True
        return cls(
            np.array(member, dtype=np.int64),
            np.array(index, dtype=np.int64),
            lengths,
            flat,
            sets,
            node_ids.astype(np.int64),
            node_of,
            node_start,
            len(plan_sets),
            int(width),
        )

    def node_bits(self, nodes: np.ndarray) -> np.ndarray:
        """(len(nodes), N) bool: the composition of each given global node number."""
        out = np.zeros((len(nodes), self.node_sets.shape[1]), dtype=bool)
        row = np.full(int(self.node_start[-1]), -1, dtype=np.int64)
        row[nodes] = np.arange(len(nodes))
        hit = row[self.node_of] >= 0
        out[row[self.node_of[hit]], self.node_ids[hit]] = True
        return out

    def __len__(self) -> int:
        return len(self.member)


@dataclass(frozen=True)
class Selection:
    """The selected plans as (member, plan index) pairs, with every plan's score."""

    selected: list[tuple[int, int]]
    scores: list[np.ndarray]  # per member, one score per plan (empty for no plans)
    best: float | None  # the maximum score, None when there were no plans


def _cosine01(a: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(a, axis=1)
    zero = norm == 0
    unit = a / np.where(zero, 1.0, norm)[:, None]
    cos = np.clip(unit @ unit.T, -1.0, 1.0)
    cos[np.ix_(zero, zero)] = 1.0  # two empty (or all-zero) plans are the same plan
    return 0.5 * (1.0 + cos)


def _jaccard(sets: np.ndarray) -> np.ndarray:
    b = sets.astype(np.float32)
    inter = (b @ b.T).astype(np.float64)  # exact: counts far below 2**24
    size = sets.sum(axis=1).astype(np.float64)
    union = size[:, None] + size[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def _equal_length(c: Candidates) -> np.ndarray:
    return c.lengths[:, None] == c.lengths[None, :]


def _eucl(c: Candidates) -> np.ndarray:
    a = c.actions
    sq = (a * a).sum(axis=1)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * (a @ a.T), 0.0)
    out = -np.sqrt(d2)
    out[~_equal_length(c)] = np.nan
    return out


def _edit(c: Candidates) -> np.ndarray:
    """Minus the weighted edit distance from each plan (rows) to each plan (columns),
    dynamic programming vectorised over all pairs at once."""
    n = len(c)
    lmax = int(c.lengths.max()) if n else 0
    acts = c.actions.reshape(n, lmax, c.width)
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    ii, jj = ii.ravel(), jj.ravel()
    la, lb = c.lengths[ii], c.lengths[jj]
    # d[x][y]: cost of turning the first x actions of a into the first y actions of b
    prev = np.tile(np.arange(lmax + 1) * EDIT_INSERT, (len(ii), 1))
    result = np.where(lb == 0, la * EDIT_DELETE, 0.0).astype(np.float64)
    result = np.where(la == 0, lb * EDIT_INSERT, result)
    for x in range(1, lmax + 1):
        cur = np.empty_like(prev)
        cur[:, 0] = x * EDIT_DELETE
        ax = acts[ii, x - 1]
        for y in range(1, lmax + 1):
            same = np.linalg.norm(ax - acts[jj, y - 1], axis=1) < EDIT_TAU
            cur[:, y] = np.minimum(
                np.minimum(prev[:, y] + EDIT_DELETE, cur[:, y - 1] + EDIT_INSERT),
                prev[:, y - 1] + np.where(same, 0.0, EDIT_SUBSTITUTE),
            )
        hit = la == x
        result[hit] = cur[hit, lb[hit]]
        prev = cur
    return -result.reshape(n, n)


def _indiv(c: Candidates) -> np.ndarray:
    n = len(c)
    out = np.full((n, n), np.nan)
    for length in np.unique(c.lengths).tolist():
        group = np.flatnonzero(c.lengths == length)
        total = np.zeros((len(group), len(group)))
        for t in range(length + 1):
            total += _jaccard(c.node_bits(c.node_start[group] + t))
        out[np.ix_(group, group)] = total
    return out


def similarity_matrix(c: Candidates, measure: str = "s") -> np.ndarray:
    """(P, P) similarity of every candidate to every other; NaN where undefined."""
    if measure not in MEASURES:
        raise ConfigError(
            f"unknown similarity {measure!r}; choose one of {', '.join(MEASURES)}", "measure"
        )
    if len(c) == 0:
        return np.zeros((0, 0))
    if measure == "s":
        return _cosine01(c.actions) + _jaccard(c.node_sets)
    if measure == "su":
        return _cosine01(c.actions)
    if measure == "sn":
        return _jaccard(c.node_sets)
    if measure == "su_eucl":
        return _eucl(c)
    if measure == "su_edit":
        return _edit(c)
    return _indiv(c)


def _floor(sim: np.ndarray, measure: str) -> float:
    if measure == "su_eucl":
        defined = sim[np.isfinite(sim)]
        return (float(defined.min()) if defined.size else 0.0) - 1.0
    return 0.0


def scores_from_similarity(sim: np.ndarray, member: np.ndarray, measure: str = "s") -> np.ndarray:
    """c_ij of Algorithm 1 from a precomputed (P, P) similarity matrix (NaN = undefined) and
    each candidate's member; experiments reuse one matrix for every sub-ensemble."""
    n = len(member)
    if n == 0:
        return np.zeros(0)
    order = np.argsort(member, kind="stable")  # candidates usually come grouped; be sure
    sim = sim[np.ix_(order, order)]
    members = member[order]
    starts = np.flatnonzero(np.r_[True, members[1:] != members[:-1]])
    # per (plan, other member): max over that member's plans, NaN (undefined) ignored
    filled = np.where(np.isnan(sim), -np.inf, sim)
    best = np.maximum.reduceat(filled, starts, axis=1)
    best[~np.isfinite(best)] = _floor(sim, measure)
    own = members[:, None] == members[starts][None, :]
    scores = np.where(own, 0.0, best).sum(axis=1)
    out = np.empty(n)
    out[order] = scores
    return out


def cumulative_scores(c: Candidates, measure: str = "s") -> np.ndarray:
    """c_ij of Algorithm 1 for every candidate, in candidate order."""
    return scores_from_similarity(similarity_matrix(c, measure), c.member, measure)


def argmax_set(scores: np.ndarray) -> np.ndarray:
    """Positions of the highest scores, ties (within TIE_TOL) kept."""
    if len(scores) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(scores >= float(scores.max()) - TIE_TOL)


def select(plan_sets: Sequence[Sequence], measure: str = "s") -> Selection:
    """Algorithm 1: the plans with the highest cumulative comparison score (ties kept)."""
    c = Candidates.from_plans(plan_sets)
    scores = cumulative_scores(c, measure)
    per_member = [scores[c.member == i] for i in range(len(plan_sets))]
    if len(c) == 0:
        return Selection([], per_member, None)
    keep = argmax_set(scores)
    return Selection(
        [(int(c.member[p]), int(c.index[p])) for p in keep], per_member, float(scores.max())
    )


def naive(plan_sets: Sequence[Sequence]) -> list[tuple[int, int]]:
    """The naive ensemble: every plan of every member."""
    return [(i, j) for i, plans in enumerate(plan_sets) for j in range(len(plans))]


def agreement(scores: Sequence[float], answered: int, measure: str = "s") -> float | None:
    """The agreement of a selected set (see the module docstring) from the cumulative scores
    of its plans and the number of members that answered; None for unbounded measures."""
    if measure not in MEASURES:
        raise ConfigError(
            f"unknown similarity {measure!r}; choose one of {', '.join(MEASURES)}", "measure"
        )
    if measure not in AGREEMENT_SCALE:
        return None
    scores = np.asarray(scores, dtype=np.float64)
    if scores.size == 0:
        return 0.0
    if answered <= 1:
        return 1.0
    value = float(scores.min()) / ((answered - 1) * AGREEMENT_SCALE[measure])
    return min(max(value, 0.0), 1.0)
