"""The Gymnasium environments: the conformance checker, seeded repeatability, the rules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from enslsr.errors import ConfigError
from enslsr.tasks.env import ENV_IDS, TaskEnv

TASKS = sorted(ENV_IDS)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS.values()))
def test_registered_envs_pass_gymnasiums_checker(env_id):
    env = gym.make(env_id, size=32)
    try:
        check_env(env.unwrapped)
    finally:
        env.close()


def test_make_imports_the_module_itself():
    env = gym.make("enslsr.tasks.env:enslsr/GrapeHarvesting-v0", size=32)
    assert env.unwrapped.task.name == "harvesting"
    assert env.spec.max_episode_steps > 0


def _sample(space, rng):
    return np.array([rng.integers(n) for n in space.nvec])


@pytest.mark.parametrize("task", TASKS)
def test_a_seeded_episode_repeats_step_for_step(task):
    def run(seed):
        env = TaskEnv(task, size=32)
        obs, info = env.reset(seed=seed)
        out = [(obs, info["state"], info["goal_state"])]
        rng = np.random.default_rng(seed)
        for _ in range(12):
            legal = env.task.actions(env.state)
            pick = legal and rng.random() < 0.7  # mostly legal moves, some illegal ones
            act = legal[rng.integers(len(legal))] if pick else _sample(env.action_space, rng)
            obs, reward, term, _, info = env.step(act)
            out.append((obs, info["state"], info["legal"], reward, term))
        return out

    a, b, other = run(3), run(3), run(4)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:]
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a, other, strict=True))


@pytest.mark.parametrize("task", TASKS)
def test_legal_actions_follow_the_rules_and_illegal_ones_change_nothing(task):
    env = TaskEnv(task, size=32)
    obs, info = env.reset(seed=0, options={"start": 5})
    start = info["state"]
    assert info["legal"] and info["action"] is None and env.state == env.task.states[5]
    illegal = next(
        a for a in np.ndindex(*env.action_space.nvec) if env.task.apply(start, a) is None
    )
    obs2, reward, term, trunc, info = env.step(np.array(illegal))
    assert not info["legal"] and info["state"] == start and reward == 0.0
    assert not np.array_equal(obs, obs2)  # a fresh picture of the same scene
    legal = env.task.actions(start)[0]
    _, _, _, _, info = env.step(legal)
    assert info["legal"] and info["state"] == env.task.apply(start, legal)
    assert info["action"] == tuple(legal)


@pytest.mark.parametrize("task", TASKS)
def test_start_and_goal_options_reaching_the_goal_terminates(task):
    env = TaskEnv(task, size=32)
    t = env.task
    start = t.states[0]
    action = t.actions(start)[0]
    goal = t.apply(start, action)
    obs, info = env.reset(seed=1, options={"start": start, "goal": goal})
    assert info["state"] == start and info["goal_state"] == goal and info["distance"] == 1
    assert obs.shape == (32, 32, 3) and obs.dtype == np.uint8
    assert np.array_equal(env.goal_image, info["goal_image"])
    _, reward, term, trunc, info = env.step(action)
    assert (reward, term, trunc, info["distance"]) == (1.0, True, False, 0)
    assert np.array_equal(env.render(), env.render()) and env.render().shape == (32, 32, 3)
    again = env.observe()
    assert not np.array_equal(again, obs) and np.array_equal(env.render(), again)


@pytest.mark.parametrize("task", TASKS)
def test_drawn_goals_are_reachable(task):
    env = TaskEnv(task, size=16)
    for seed in range(20):
        _, info = env.reset(seed=seed)
        assert info["distance"] >= 1


def test_a_given_goal_gets_a_start_that_can_reach_it():
    """Harvesting has goals some states cannot reach: a drawn start is one that can."""
    env = TaskEnv("harvesting", size=16)
    reach = env.task.reachability
    col = reach.sum(axis=0)  # how many states reach each one (itself included)
    goal = next(j for j in range(env.task.n_states) if 1 < col[j] < env.task.n_states)
    for seed in range(20):
        _, info = env.reset(seed=seed, options={"goal": goal})
        assert info["distance"] >= 1, seed


def test_options_take_a_0d_array_and_must_be_a_dict():
    env = TaskEnv("stacking", size=16)
    _, info = env.reset(seed=0, options={"start": np.array(5), "goal": np.int64(7)})
    assert info["state"] == env.task.states[5] and info["goal_state"] == env.task.states[7]
    with pytest.raises(ConfigError, match="options must be a dict"):
        env.reset(options=[("start", 0)])


def test_an_unknown_environment_setting_is_named():
    import gymnasium as gym

    with pytest.raises(ConfigError, match=r"unknown environment settings \['foo'\]"):
        TaskEnv("stacking", size=16, foo=1)
    with pytest.raises(ConfigError, match="foo"):
        gym.make("enslsr/BoxStacking-v0", size=16, foo=1)


def test_bad_options_and_actions_are_named():
    env = TaskEnv("stacking", size=16)
    with pytest.raises(ConfigError, match="colour"):
        env.reset(options={"colour": 1})
    with pytest.raises(ConfigError, match="start"):
        env.reset(options={"start": (9, 9, 9)})
    with pytest.raises(ConfigError, match="999"):
        env.reset(options={"goal": 999})
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action"):
        env.step(np.array([0, 0, 5, 0]))
    with pytest.raises(ConfigError, match="action"):
        env.step([0.5, 0, 1, 0])
    with pytest.raises(ConfigError, match="render_mode"):
        TaskEnv("stacking", render_mode="human")
