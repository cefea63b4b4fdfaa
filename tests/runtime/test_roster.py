"""The aggregator's roster decides the ensemble's dataset fingerprint by the live members
(most members with known info win), again whenever members come and go; a pinned
fingerprint never moves."""

from __future__ import annotations

from enslsr.aggregator.service import Roster
from tests.runtime.test_wire import info


def roster(*members: tuple[str, str], pinned: str | None = None) -> Roster:
    r = Roster(pinned)
    for m, fp in members:
        r.join(m)
        r.set_info(info(m, fp))
    return r


def test_the_fingerprint_most_live_members_share_wins_whoever_came_first():
    r = roster(("x", "foreign"), ("a", "real"), ("b", "real"))
    assert r.fingerprint == "real" and r.split() == (["a", "b"], ["x"])


def test_a_tie_keeps_the_current_choice_and_a_majority_moves_it():
    r = roster(("a", "fp1"), ("x", "fp0"))
    assert r.fingerprint == "fp1"  # a tie keeps what was decided
    r.join("y")
    r.set_info(info("y", "fp0"))
    assert r.fingerprint == "fp0" and r.split() == (["x", "y"], ["a"])


def test_never_stuck_on_members_that_left():
    r = roster(("x", "foreign"))
    assert r.fingerprint == "foreign"
    r.join("a")  # joined, info not known yet: asked, not excluded
    assert r.split() == (["a", "x"], [])
    r.leave("x")
    assert r.fingerprint is None  # nobody with known info: undecided
    r.set_info(info("a", "real"))
    assert r.fingerprint == "real" and r.split() == (["a"], [])


def test_info_of_a_member_that_is_not_live_counts_for_nothing():
    r = roster(("a", "real"))
    r.set_info(info("ghost", "foreign"))
    r.set_info(info("ghost2", "foreign"))
    assert r.fingerprint == "real" and r.live() == ["a"]


def test_a_pinned_fingerprint_never_moves():
    r = roster(("x", "foreign"), ("y", "foreign"), pinned="real")
    assert r.fingerprint == "real" and r.split() == ([], ["x", "y"])
    r.leave("x"), r.leave("y")
    assert r.fingerprint == "real"


def test_process_plan_max_adds_up_the_members_one_process_plans_in_turn():
    from dataclasses import replace
    from types import SimpleNamespace

    from enslsr.aggregator.service import process_plan_max

    def reply(member, pid, ms, host="h1"):
        return SimpleNamespace(info=replace(info(member, "fp"), pid=pid, host=host), plan_ms=ms)

    packed = [reply("a", 7, 3.0), reply("b", 7, 4.0), reply("c", 8, 5.0)]
    assert process_plan_max(packed) == 7.0  # a and b share process 7: 3 + 4 > 5
    assert process_plan_max([reply("a", 7, 3.0), reply("b", 7, 4.0, host="h2")]) == 4.0
    assert process_plan_max([reply("a", 0, 3.0), reply("b", 0, 4.0)]) == 4.0  # pid unknown
    assert process_plan_max([]) == 0.0
