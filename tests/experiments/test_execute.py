"""The closed loop: scripted planners pin every stop reason and count; tiny real S-LSRs
show a seeded run repeats exactly, in the library and on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from enslsr.aggregator.ensemble import plan_choice
from enslsr.cli import main
from enslsr.errors import Code, ConfigError, RemoteError
from enslsr.experiments import execute as X
from enslsr.experiments.questions import prepare
from enslsr.plan import Plan, SelectedPlan
from enslsr.tasks.env import TaskEnv
from enslsr.worker.workspace import load_or_build, name_of
from tests.conftest import another_stacking_dataset

TINY = {"tuples": 80, "holdout": 40, "size": 32, "epochs": 1, "width": 4}


def plan_of(actions, states) -> Plan:
    """A plan whose node i holds the one observation ``states[i]`` (observation ids are
    state ids, so ``JUDGE`` gives every node its true state)."""
    k = len(actions)
    return Plan(
        tuple(range(k + 1)),
        np.zeros((k + 1, 2), np.float32),
        np.asarray(actions, np.float32).reshape(k, 4),
        tuple(np.array([s]) for s in states),
    )


class Scripted:
    """A planner that reads the true state from the environment (it cannot be wrong unless
    told to be): ``mode`` oracle, illegal, none, fail, or low (agreement 0.1)."""

    name = "scripted"

    def __init__(self, env: TaskEnv, mode: str = "oracle") -> None:
        self.env, self.mode, self.calls = env, mode, 0

    def __call__(self, observation, goal) -> X.Answer:
        self.calls += 1
        env, t = self.env, self.env.task
        here = t.state_id(env.state)
        if self.mode == "fail":
            raise RemoteError(Code.DEADLINE, "scripted failure")
        if self.mode == "none":
            return X.Answer([], 0.0)
        if self.mode == "illegal":
            bad = next(
                a for a in np.ndindex(*env.action_space.nvec) if t.apply(env.state, a) is None
            )
            return X.Answer([SelectedPlan("x", 0, 1.0, plan_of([bad], [here, here]))], 1.0)
        state, actions, states = env.state, [], [here]
        while env.distance(state) > 0:  # a true shortest path
            d = env.distance(state)
            a = next(a for a in t.actions(state) if env.distance(t.apply(state, a)) == d - 1)
            state = t.apply(state, a)
            actions.append(a)
            states.append(t.state_id(state))
        plan = plan_of(actions, states)
        return X.Answer([SelectedPlan("x", 0, 1.0, plan)], 0.1 if self.mode == "low" else 1.0)


JUDGE = np.arange(TaskEnv("stacking").task.n_states)


@pytest.fixture
def env():
    return TaskEnv("stacking", size=16)


EPISODES = [(0, 100), (5, 200), (17, 17)]


def test_an_oracle_reaches_every_goal_in_the_fewest_steps(env):
    recs = X.run_episodes(env, Scripted(env), EPISODES, seed=0, judge=JUDGE)
    for r in recs:
        assert r["success"] and r["stop"] == X.REACHED and r["steps"] == r["shortest"]
        assert r["queries"] == r["steps"] + 1 and r["replans"] == r["steps"]
        assert r["illegal"] == r["detours"] == r["wrong_plans"] == 0 and not r["false_stop"]
        assert r["plan_failures"] == [None] * r["steps"] and r["plan_switches"] == 0
        assert r["final_distance"] == 0 and len(r["latency_ms"]) == r["queries"]
    assert recs[2]["steps"] == 0  # start equal to goal: the first plan has no action
    s = X.summarize(recs)
    assert s["success"] == 100.0 and s["stops"] == {X.REACHED: 3} and s["mean_extra_steps"] == 0
    assert s["wrong_plan_episodes"] == 0.0 and s["illegal_repeats"] == 0
    assert X.summarize(X.run_episodes(env, Scripted(env), EPISODES, seed=0))["wrong_plans"] is None


def test_illegal_actions_leave_the_scene_and_count_until_the_step_limit(env):
    cfg = X.LoopConfig(max_steps=4)
    [r] = X.run_episodes(env, Scripted(env, "illegal"), EPISODES[:1], seed=0, cfg=cfg, judge=JUDGE)
    assert r["stop"] == X.MAX_STEPS and r["steps"] == 4 and r["illegal"] == 4 == r["wrong_plans"]
    assert r["detours"] == 0 and set(r["plan_failures"]) == {"wrong goal node"}
    assert r["distances"] == [r["shortest"]] * 5 and len(r["illegal_actions"]) == 4
    assert not r["success"]
    # the same illegal action four times: each after the first repeats the one just tried
    assert X.illegal_repeats(r) == 3 and X.summarize([r])["illegal_repeats"] == 3


def test_illegal_repeats_count_only_an_illegal_action_tried_again_at_once():
    a, b = [0, 0, 1, 0], [2, 2, 1, 1]
    rec = {"actions": [a, b, b, a, a], "legal": [True, False, False, False, True]}
    assert X.illegal_repeats(rec) == 1  # step 2 repeats step 1; step 3 is another action
    assert X.illegal_repeats({"actions": [b, b], "legal": [True, False]}) == 0
    assert X.illegal_repeats({"actions": [], "legal": []}) == 0


def test_no_plan_stops_at_once(env):
    [r] = X.run_episodes(env, Scripted(env, "none"), EPISODES[:1], seed=0)
    assert (r["stop"], r["steps"], r["queries"], r["success"]) == (X.NO_PLAN, 0, 1, False)


def test_a_failing_planner_is_asked_again_then_the_episode_stops(env):
    p = Scripted(env, "fail")
    [r] = X.run_episodes(env, p, EPISODES[:1], seed=0, cfg=X.LoopConfig(query_retries=2))
    assert r["stop"] == X.NO_ANSWER and p.calls == 3 and r["query_errors"] == [Code.DEADLINE] * 3


def test_low_agreement_is_refused_with_bounded_second_looks(env):
    p = Scripted(env, "low")
    cfg = X.LoopConfig(min_agreement=0.5, confidence_retries=2)
    [r] = X.run_episodes(env, p, EPISODES[:1], seed=0, cfg=cfg)
    assert r["stop"] == X.NOT_CONFIDENT and r["steps"] == 0 and p.calls == 3
    [ok] = X.run_episodes(env, Scripted(env, "low"), EPISODES[:1], seed=0)  # no threshold
    assert ok["success"]


def test_on_step_hook_sees_every_step(env):
    seen = []
    X.run_episodes(
        env, Scripted(env), EPISODES[:2], seed=0, on_step=lambda e, s: seen.append((e, s))
    )
    assert (
        seen[0] == (0, 0)
        and (1, 0) in seen
        and len(seen)
        == sum(
            1 + d
            for d in (
                env.reset(options={"start": s, "goal": g})[1]["distance"] for s, g in EPISODES[:2]
            )
        )
    )


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="min_agreement"):
        X.LoopConfig(min_agreement=1.5)
    with pytest.raises(ConfigError, match="max_steps"):
        X.LoopConfig(max_steps=0)
    with pytest.raises(ConfigError, match="episodes"):
        X.random_episodes(TaskEnv("stacking").task, 0, 0)
    with pytest.raises(ConfigError, match="seed"):
        X.episode_seeds(-1, 0)


@pytest.mark.parametrize("task", ["stacking", "harvesting"])
def test_random_episodes_are_seeded_and_reachable(task):
    t = TaskEnv(task).task
    a, b = X.random_episodes(t, 30, 4), X.random_episodes(t, 30, 4)
    assert a == b != X.random_episodes(t, 30, 5)
    assert all(s != g and t.reachability[s, g] for s, g in a)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Six tiny S-LSRs (3 mapping modules x c_max 1, 5, min node size 4) on 32 px stacking."""
    runs = tmp_path_factory.mktemp("runs")
    ds, models = prepare("stacking", runs, 3, 0, progress=False, scale=TINY)
    slsrs = [
        load_or_build(models, m, ds, cmax=c, min_node_size=4) for m in range(3) for c in (1, 5)
    ]
    return ds, models, slsrs


def _strip_time(recs):
    return [{k: v for k, v in r.items() if k != "latency_ms"} for r in recs]


@pytest.mark.parametrize("method", ["ensemble", "naive", "single"])
def test_a_seeded_run_repeats_exactly(tiny, method):
    ds, _, slsrs = tiny
    use = slsrs[:1] if method == "single" else slsrs
    eps = X.random_episodes(ds.task, 3, 0)
    cfg = X.LoopConfig(max_steps=4)
    runs = [
        X.run_episodes(
            TaskEnv(ds.task, size=32), X.InProcessPlanner(use, method), eps, seed=1, cfg=cfg
        )
        for _ in range(2)
    ]
    assert _strip_time(runs[0]) == _strip_time(runs[1])
    for r in runs[0]:
        assert r["stop"] in X.STOPS and 0 <= r["steps"] <= 4
        assert all(a is None or 0.0 <= a <= 1.0 for a in r["agreement"])
        assert r["success"] == (r["final_distance"] == 0)


@pytest.mark.parametrize("method", ["ensemble", "naive"])
def test_the_in_process_planner_answers_as_plan_choice(tiny, method):
    ds, _, slsrs = tiny
    planner = X.InProcessPlanner(slsrs[::-1], method)  # any order: members go by id
    for a, b in ((0, 1), (5, 30), (7, 7)):
        got = planner(ds.holdout[a], ds.holdout[b])
        want = plan_choice(
            sorted(slsrs, key=name_of), ds.holdout[a], ds.holdout[b], method=method, max_plans=20
        )
        assert [(p.member, p.index, p.score) for p in got.plans] == [
            (p.member, p.index, p.score) for p in want.plans
        ]
        assert got.agreement == want.agreement
        assert planner(ds.holdout[a], ds.holdout[b]) is got  # memoised


def test_the_execute_command_prints_the_records(tiny, capsys):
    _, models, _ = tiny
    argv = ["execute", "--task", "stacking", "--episodes", "2", "--max-steps", "3"]
    argv += ["--slsr", str(Path(models) / "slsr"), "--seed", "3", "--json", "--quiet"]
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["episodes"] == 2 and len(res["records"]) == 2
    for key in ("success", "stops", "latency_ms", "illegal_actions", "queries"):
        assert key in res
    for key in ("success", "steps", "replans", "stop", "illegal_actions", "latency_ms"):
        assert key in res["records"][0]
    assert main(argv) == 0
    again = json.loads(capsys.readouterr().out)
    assert _strip_time(again["records"]) == _strip_time(res["records"])
    assert res["render_from"] == str(tiny[0].path)  # the dataset the models folder records


def test_moved_slsrs_render_as_their_dataset_did(tiny, capsys, tmp_path):
    """S-LSRs copied away from their models folder (no dataset to find) render as the
    settings they record, so the episodes are the ones run beside their dataset."""
    import shutil

    ds, models, _ = tiny
    moved = tmp_path / "moved"
    shutil.copytree(Path(models) / "slsr", moved)
    argv = ["execute", "--task", "stacking", "--episodes", "2", "--max-steps", "3"]
    argv += ["--seed", "3", "--json", "--quiet", "--slsr"]
    assert main([*argv, str(Path(models) / "slsr")]) == 0
    here = json.loads(capsys.readouterr().out)
    assert main([*argv, str(moved)]) == 0
    away = json.loads(capsys.readouterr().out)
    assert away["render_from"] == "the S-LSRs' manifests"
    assert away["render"] == here["render"] == ds.task.render_params
    for key in ("actions", "steps", "stop", "success"):  # the same episodes, step for step
        assert [r[key] for r in away["records"]] == [r[key] for r in here["records"]], key


def test_execute_without_a_dataset_renders_as_the_default_preset_and_says_so(capsys):
    from argparse import Namespace

    from enslsr.cli.execute import _env_and_judge
    from enslsr.defaults import DEFAULT_PRESET, preset

    args = Namespace(task="stacking", lighting=None, contrast=None, quiet=False)
    env, judge, how = _env_and_judge(args, None, 32)
    assert judge is None and how["render_from"] == f"preset {DEFAULT_PRESET}"
    assert how["render"]["lighting"] == preset(DEFAULT_PRESET, "stacking")["lighting"]
    assert env.task.lighting == how["render"]["lighting"]
    assert "no --data" in capsys.readouterr().err
    args.lighting = 1.2
    _, _, how = _env_and_judge(args, None, 32)
    assert how["render"]["lighting"] == 1.2 and how["render_from"].endswith("--lighting 1.2")


def test_the_execute_command_names_bad_flags(tiny, capsys):
    _, models, _ = tiny
    base = ["execute", "--task", "stacking", "--slsr", str(Path(models) / "slsr")]
    for extra, flag in (
        (["--min-agreement", "3"], "--min-agreement"),
        (["--max-steps", "0"], "--max-steps"),
        (["--method", "single"], "--slsr"),
        (["--episodes", "0"], "--episodes"),
        (["--connect", "tcp/127.0.0.1:9"], "--connect"),  # Zenoh options mean nothing here
        (["--config", "/nowhere.json5"], "--config"),
        (["--deadline", "1"], "--deadline"),
        (["--ensemble", "other"], "--ensemble"),
    ):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert err.startswith("enslsr execute: error: ") and flag in err, err


class Repeating(Scripted):
    """Proposes the same illegal pick-and-place first, then the oracle's plan; honours
    ``avoid_first`` as the ensemble does (drops the plans beginning with it)."""

    def __init__(self, env: TaskEnv) -> None:
        super().__init__(env, "illegal")
        self.avoided = []

    def __call__(self, observation, goal, avoid_first=()) -> X.Answer:
        self.avoided.append([list(a) for a in avoid_first])
        bad = Scripted.__call__(self, observation, goal).plans
        self.mode = "oracle"
        good = Scripted.__call__(self, observation, goal).plans
        self.mode = "illegal"
        keep = [
            p
            for p in bad + good
            if not len(p.plan.actions)
            or not any(np.allclose(p.plan.actions[0], a) for a in avoid_first)
        ]
        return X.Answer(keep[:1], 1.0)


def test_no_repeat_asks_to_avoid_the_action_just_executed(env):
    cfg = X.LoopConfig(max_steps=8)
    [stuck] = X.run_episodes(env, Repeating(env), EPISODES[:1], seed=0, cfg=cfg)
    assert stuck["illegal"] == 8 and not stuck["success"]  # the same illegal action, again
    p = Repeating(env)
    [r] = X.run_episodes(env, p, EPISODES[:1], seed=0, cfg=X.LoopConfig(max_steps=8, no_repeat=1))
    # the illegal action is tried, avoided once, tried again after a legal step (only the
    # action just executed is avoided): never twice in a row, and the goal is reached
    assert r["success"] and 1 <= r["illegal"] <= (r["steps"] + 1) // 2
    assert p.avoided[0] == [] and p.avoided[1] == [r["actions"][0]]
    assert all(a != b for a, b in zip(r["actions"], r["actions"][1:]))
    assert "no_repeat" not in X.LoopConfig().key() and X.LoopConfig(no_repeat=1).key()["no_repeat"]
    p2 = Repeating(env)
    [r2] = X.run_episodes(env, p2, EPISODES[:1], seed=0, cfg=X.LoopConfig(no_repeat=2))
    assert p2.avoided[2] == r2["actions"][:2]  # the last two executed, oldest first
    for bad in (True, -1, 17, 1.0):
        with pytest.raises(ConfigError, match="no_repeat"):
            X.LoopConfig(no_repeat=bad)


@pytest.mark.parametrize(("method", "k"), [("ensemble", 1), ("naive", 1), ("ensemble", 2)])
def test_no_repeat_with_real_members_never_executes_a_recent_action_again(tiny, method, k):
    ds, _, slsrs = tiny
    eps = X.random_episodes(ds.task, 4, 2)
    cfg = X.LoopConfig(max_steps=6, no_repeat=k)
    planner = X.InProcessPlanner(slsrs, method)
    recs = X.run_episodes(TaskEnv(ds.task, size=32), planner, eps, seed=1, cfg=cfg)
    for r in recs:
        a = r["actions"]
        assert all(a[i] not in a[max(i - k, 0) : i] for i in range(len(a))), a
    again = X.run_episodes(TaskEnv(ds.task, size=32), planner, eps, seed=1, cfg=cfg)
    assert _strip_time(again) == _strip_time(recs)


def test_execute_refuses_a_dataset_the_members_were_not_built_on(tiny, capsys, tmp_path):
    """Another stacking dataset would render other scenes and judge by other states."""
    _, models, _ = tiny
    other = another_stacking_dataset(tmp_path / "other")
    capsys.readouterr()
    argv = ["execute", "--task", "stacking", "--slsr", str(Path(models) / "slsr")]
    assert main([*argv, "--episodes", "1", "--data", str(other)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("enslsr execute: error: --data") and "the members were built on" in err


def test_the_execute_summary_line_names_false_stops(tiny, capsys):
    _, models, _ = tiny
    argv = ["execute", "--task", "stacking", "--slsr", str(Path(models) / "slsr"), "--quiet"]
    assert main([*argv, "--episodes", "6", "--max-steps", "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert main([*argv, "--episodes", "6", "--max-steps", "3"]) == 0
    line = capsys.readouterr().out
    assert (f"{res['false_stops']} false stops" in line) == (res["false_stops"] > 0), line


def test_the_in_process_ensemble_orders_members_by_id_as_the_aggregator(tiny):
    """The selected set comes in one order whatever order the S-LSRs are given in, so a
    seeded draw from it picks the plan the Zenoh path picks; images by default."""
    from enslsr.aggregator.ensemble import plan_choice

    ds, _, slsrs = tiny
    a, b = ds.holdout[0], ds.holdout[5]
    one, other = plan_choice(slsrs, a, b), plan_choice(slsrs[::-1], a, b)
    key = [(p.member, p.index, p.score) for p in one.plans]
    assert key == [(p.member, p.index, p.score) for p in other.plans] and key
    assert [m for m, _, _ in key] == sorted(m for m, _, _ in key)
    assert one.agreement == other.agreement
    assert all(p.plan.images is not None for p in one.plans)  # "both", as SLSR.plan


@pytest.mark.parametrize(
    "kw, shown",
    [({"max_plans": 0}, "max_plans must be an integer >= 1"), ({"cache": -1}, "cache must be")],
)
def test_the_in_process_planner_checks_its_settings_when_made(tiny, kw, shown):
    with pytest.raises(ConfigError, match=shown):
        X.InProcessPlanner(tiny[2], "ensemble", **kw)
