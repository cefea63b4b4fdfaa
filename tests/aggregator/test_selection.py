"""Algorithm 1 on hand-made cases, scores computed by hand; edge cases; the measures."""

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enslsr.aggregator.ensemble import choose
from enslsr.aggregator.selection import (
    Candidates,
    agreement,
    cumulative_scores,
    naive,
    select,
    similarity_matrix,
)
from enslsr.experiments.bench_select import algorithm1_loop, synthetic_candidates


@dataclass(frozen=True)
class P:
    actions: np.ndarray
    compositions: tuple


def plan(actions, comps):
    return P(np.asarray(actions, dtype=np.float32).reshape(-1, 4), tuple(map(np.array, comps)))


A = plan([[0, 0, 1, 0]], [[1, 2], [3]])  # nodes {1,2,3}
B = plan([[0, 0, 1, 0]], [[1, 2], [3, 4]])  # {1,2,3,4}
C = plan([[1, 0, 0, 0]], [[1], [5]])  # {1,5}
D = plan([[0, 0, 1, 0], [1, 0, 2, 0]], [[1], [3], [6]])  # {1,3,6}
HAND = [[A], [B, C], [D]]


def test_hand_case_scores_and_argmax():
    # s(A,B) = 1 (same actions) + 3/4;  s(A,C) = 0.5 (orthogonal) + 1/4
    # s(A,D): cos = 1/sqrt(6) after zero padding, Jaccard {1,3}/{1,2,3,6} = 1/2
    sad = 0.5 * (1 + 1 / math.sqrt(6)) + 0.5
    sbd = 0.5 * (1 + 1 / math.sqrt(6)) + 2 / 5
    scd = 0.5 + 1 / 4
    c_a = max(1.75, 0.75) + sad
    c_b = 1.75 + sbd
    c_c = 0.75 + scd
    c_d = sad + max(sbd, scd)
    sel = select(HAND)
    np.testing.assert_allclose(sel.scores[0], [c_a])
    np.testing.assert_allclose(sel.scores[1], [c_b, c_c])
    np.testing.assert_allclose(sel.scores[2], [c_d])
    assert sel.selected == [(0, 0)]
    assert sel.best == pytest.approx(c_a)


def test_one_plan_per_other_member_counts():
    # member 1 returning the same plan twice must not double its weight
    twice = [[A], [B, B], [D]]
    np.testing.assert_allclose(select(twice).scores[0], select([[A], [B], [D]]).scores[0])


def test_ties_are_all_kept():
    sel = select([[A], [A]])
    assert sel.selected == [(0, 0), (1, 0)]
    np.testing.assert_allclose(sel.scores[0], [2.0])


def test_member_without_plans_takes_no_part():
    with_empty = select([[A], [], [B, C], [D]])
    without = select(HAND)
    np.testing.assert_allclose(with_empty.scores[0], without.scores[0])
    np.testing.assert_allclose(with_empty.scores[2], without.scores[1])
    assert with_empty.scores[1].shape == (0,)
    assert with_empty.selected == [(0, 0)]


def test_single_member_selects_all_its_plans():
    sel = select([[B, C]])
    assert sel.selected == [(0, 0), (0, 1)]
    np.testing.assert_allclose(sel.scores[0], [0.0, 0.0])
    # only one member with plans is the same case
    assert select([[], [B, C], []]).selected == [(1, 0), (1, 1)]


def test_no_plans_at_all():
    sel = select([[], []])
    assert sel.selected == [] and sel.best is None
    assert select([]).selected == []


def test_zero_length_plans():
    z1 = plan(np.zeros((0, 4)), [[1, 2]])
    z2 = plan(np.zeros((0, 4)), [[1, 2, 3]])
    sim = similarity_matrix(Candidates.from_plans([[z1], [z2], [A]]))
    assert sim[0, 1] == pytest.approx(1.0 + 2 / 3)  # both empty: cos taken as 1
    assert sim[0, 2] == pytest.approx(0.5 + 2 / 3)  # empty vs A: cos 0; {1,2} in {1,2,3}
    assert select([[z1], [z2]]).selected == [(0, 0), (1, 0)]


def test_all_members_agreeing_selects_every_copy():
    sel = select([[A], [A], [A], [A]])
    assert len(sel.selected) == 4
    np.testing.assert_allclose(np.concatenate(sel.scores), [6.0] * 4)


def test_measures_by_hand():
    c = Candidates.from_plans(HAND)  # candidate order: A, B, C, D
    su = similarity_matrix(c, "su")
    assert su[0, 1] == pytest.approx(1.0) and su[0, 2] == pytest.approx(0.5)
    sn = similarity_matrix(c, "sn")
    assert sn[0, 1] == pytest.approx(0.75) and sn[2, 3] == pytest.approx(0.25)
    eu = similarity_matrix(c, "su_eucl")
    assert eu[0, 2] == pytest.approx(-math.sqrt(2)) and np.isnan(eu[0, 3])
    ind = similarity_matrix(c, "sn_indiv")
    # A vs B: node 1 {1,2} vs {1,2} = 1, node 2 {3} vs {3,4} = 1/2
    assert ind[0, 1] == pytest.approx(1.5) and np.isnan(ind[0, 3])
    assert ind[0, 2] == pytest.approx(1 / 2 + 0)  # {1,2} vs {1}; {3} vs {5}


def test_edit_similarity_costs():
    u1, u2, far = [0, 0, 1, 0], [1, 0, 2, 0], [2, 2, 0, 0]
    a = plan([u1, u2], [[1], [2], [3]])
    b = plan([u1], [[1], [2]])
    f = plan([far], [[1], [2]])
    close = plan([[0.1, 0, 1, 0.2]], [[1], [2]])  # within 0.5 of u1: the same action
    e = similarity_matrix(Candidates.from_plans([[a], [b], [f], [close]]), "su_edit")
    assert e[0, 1] == pytest.approx(-1.0)  # a -> b: delete u2
    assert e[1, 0] == pytest.approx(-0.5)  # b -> a: insert u2
    assert e[1, 2] == pytest.approx(-1.0)  # substitute (1.0) beats delete + insert (1.5)
    assert e[1, 3] == pytest.approx(0.0)
    assert np.allclose(np.diag(e), 0.0)


def test_eucl_unmatched_plan_gets_the_floor_not_a_bonus():
    # D has no equal-length partner: it must not win with an empty (zero) sum
    sel = select([[A], [B], [D]], "su_eucl")
    assert (2, 0) not in sel.selected


def test_naive_returns_everything():
    assert naive(HAND) == [(0, 0), (1, 0), (1, 1), (2, 0)]


def test_unknown_measure_is_named():
    with pytest.raises(ValueError, match="nope"):
        select(HAND, "nope")


def test_plan_with_inconsistent_nodes_is_refused():
    with pytest.raises(ValueError, match="2 actions but 1 nodes"):
        select([[plan([[0, 0, 1, 0], [1, 0, 0, 0]], [[1]])]])


def test_vectorised_equals_the_loop_transcription_on_realistic_candidates():
    cands = synthetic_candidates(members=4, plans=8, seed=3)
    assert sorted(select(cands).selected) == sorted(algorithm1_loop(cands))


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_vectorised_equals_the_loop_on_random_cases(data):
    m = data.draw(st.integers(1, 4))
    sets = []
    for _ in range(m):
        plans = []
        for _ in range(data.draw(st.integers(0, 3))):
            k = data.draw(st.integers(0, 3))
            acts = data.draw(st.lists(st.integers(0, 2), min_size=4 * k, max_size=4 * k))
            comps = [
                data.draw(st.lists(st.integers(0, 9), min_size=1, max_size=3, unique=True))
                for _ in range(k + 1)
            ]
            plans.append(plan(np.array(acts).reshape(k, 4), comps))
        sets.append(plans)
    assert sorted(select(sets).selected) == sorted(algorithm1_loop(sets))
    scores = cumulative_scores(Candidates.from_plans(sets))
    assert np.all(scores >= 0) and np.all(scores <= 2 * max(m - 1, 0) + 1e-9)


def test_agreement_is_the_best_score_per_other_member_and_pair_maximum():
    sel = select(HAND)
    # three members answered: the best plan's c_ij over 2 other members x s at most 2
    got = choose(["a", "b", "c"], HAND)
    assert got.agreement == pytest.approx(sel.best / (2 * 2.0))
    assert [(p.member, p.index) for p in got.plans] == [("a", 0)]


def test_agreement_edge_cases():
    assert choose(["a", "b"], [[A], [A]]).agreement == pytest.approx(1.0)  # identical plans
    assert choose(["a"], [[A, C]]).agreement == 1.0  # nobody can disagree
    assert choose(["a", "b"], [[], []]).agreement == 0.0  # nothing selected
    assert choose(["a"], [[]]).agreement == 0.0
    # a member that answered without a path counts against agreement
    alone = choose(["a", "b", "c"], [[A], [A], []]).agreement
    assert alone == pytest.approx(0.5)
    assert choose(["a", "b"], [[A], []]).agreement == 0.0
    assert agreement([1.0], 3, "su_eucl") is None  # unbounded measures have no scale
    assert agreement([1.0], 3, "su") == pytest.approx(0.5)
    with pytest.raises(ValueError, match="nope"):
        agreement([1.0], 3, "nope")


def test_naive_agreement_is_the_weakest_plans():
    ens, nv = choose(["a", "b", "c"], HAND), choose(["a", "b", "c"], HAND, method="naive")
    assert len(nv.plans) == 4 and all(p.score is None for p in nv.plans)
    weakest = min(float(x) for s in select(HAND).scores for x in s)
    assert nv.agreement == pytest.approx(weakest / (2 * 2.0))
    assert nv.agreement < ens.agreement


def _widen(p: P, extra: int) -> P:
    a = np.asarray(p.actions, dtype=np.float32)
    return P(np.concatenate([a, np.zeros((len(a), extra), np.float32)], axis=1), p.compositions)


@pytest.mark.parametrize("measure", ["s", "su", "sn", "su_eucl", "su_edit", "sn_indiv"])
def test_any_action_width_zero_columns_change_no_score(measure):
    wide = [[_widen(p, 2) for p in plans] for plans in HAND]
    assert Candidates.from_plans(wide).width == 6
    np.testing.assert_allclose(
        cumulative_scores(Candidates.from_plans(wide), measure),
        cumulative_scores(Candidates.from_plans(HAND), measure),
    )


def test_six_dim_actions_are_compared_on_all_their_values():
    # equal first four values, different last two: no longer the same action plan
    a = P(np.array([[0, 0, 1, 0, 5, 0]], np.float32), A.compositions)
    b = P(np.array([[0, 0, 1, 0, 0, 5]], np.float32), A.compositions)
    sim = similarity_matrix(Candidates.from_plans([[a], [b]]), "su")
    assert sim[0, 1] < 1.0 - 1e-6


def test_plans_of_two_action_widths_are_refused():
    with pytest.raises(ValueError, match="width"):
        Candidates.from_plans([[A], [_widen(B, 2)]])
