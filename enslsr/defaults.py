"""One source for the defaults that several parts of the project share.

The transport endpoint, the ensemble name and the selection methods are used by the
services, the client, the deployment, the command line and the experiments alike; each is
written here once.
"""

from __future__ import annotations

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"  # the local router, on loopback
DEFAULT_ENSEMBLE = "default"  # the ensemble name on the wire
METHODS = ("ensemble", "naive")  # ENS-LSR (Algorithm 1) or the union of every member's plans
DEFAULT_METHOD = "ensemble"
LEASE_MS = 2000  # a hung service is declared gone after this (Zenoh's link lease)

# The roadmap's c_max (the most weakly connected components its clustering threshold may
# leave) when none is named: the S-LSR files of `enslsr build`, the experiments' q1, q3 and
# quality ensembles, `make demo` and the benchmarks. The paper measures q1 at c_max 20 and
# finds the best single S-LSRs at 10 and 20; on this project's paper-preset members
# (`enslsr experiment cmax`, results/README.md) c_max 10 gave ENS-LSR more correct and
# more often shortest plans than 20 on both tasks (with the nearest-centroid snap of the
# time: stacking 99.2 against 98.6 % all, 85.5 against 76.4 % of optimal length;
# harvesting 92.7 against 90.8, 84.6 against 81.2; with the vote below: 99.3 against
# 99.3, 88.3 against 82.2; 92.7 against 92.2, 87.0 against 84.2).
# Lower values trade the bad members' plans for fewer detours (c_max 1: more optimal plans,
# single members worse on average). `--cmax 20` gives the paper's own setting.
DEFAULT_CMAX = 10

# How a member places an observation (a query's start or goal) on its roadmap: its
# DEFAULT_VOTE nearest training observations (L1, in the member's latent space) vote for
# their nodes, each with weight 1 / distance. 0 snaps to the nearest centroid, the
# published procedure. One scene often has several nodes (its views spread over two
# clusters); the nearest centroid then often picks a node that holds few of the scene's
# views and few of its edges, where the views around the query pick the well-connected
# node. On the paper-preset members (c_max 10; results/README.md, "How a member places a
# query") it lifts the good members (harvesting m04: 89.6 -> 97.5 % all) and ENS-LSR's
# optimal-length plans (stacking 85.5 -> 88.3, harvesting 84.6 -> 87.0) at the same or
# better % all (99.2 -> 99.3, 92.7 -> 92.7). More voters reach into neighbouring scenes
# (a vote of 15: stacking 98.3); the weights keep an observation on the query decisive.
DEFAULT_VOTE = 9

# Task presets: the render settings of a new dataset and the members' training budget.
# "paper" is the regime the ENS-LSR paper measures (members that propose wrong plans on
# part of the queries, so the selection has something to filter): stacking under a wider
# random lighting range (x1.6) with 3000 optimizer steps per member, harvesting with the
# white and black grapes' colours pulled 22 % toward each other. "easy" is the tasks'
# own rendering (no member ever proposes a wrong plan there). Anything given explicitly on
# the command line wins over the preset.
RENDER_KEYS = ("lighting", "contrast", "noise", "jitter", "harsh", "harsh_lighting")
PRESETS: dict[str, dict[str, dict[str, float]]] = {
    "paper": {
        "stacking": {"lighting": 1.6, "steps": 3000},
        "harvesting": {"contrast": 0.78, "steps": 2400},
    },
    "easy": {"stacking": {"steps": 2400}, "harvesting": {"steps": 2400}},
}
DEFAULT_PRESET = "paper"


def preset(name: str, task: str) -> dict[str, float]:
    """The settings of preset ``name`` for ``task``: render settings (keys of RENDER_KEYS,
    only those the preset changes) and ``steps``."""
    from enslsr.errors import ConfigError

    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}", "preset")
    if task not in PRESETS[name]:
        raise ConfigError(f"unknown task {task!r}; choose one of {sorted(PRESETS[name])}", "task")
    return dict(PRESETS[name][task])


def preset_of(task: str, render: dict) -> str | None:
    """The preset whose render settings ``render`` (a dataset manifest's) are, if any."""
    base = {"lighting": 1.0, "contrast": 1.0, "noise": 1.0, "jitter": 1.0, "harsh": 0.0}

    def full(settings: dict) -> dict:
        return {k: float(settings.get(k, v)) for k, v in base.items()}

    for name, tasks in PRESETS.items():
        if task in tasks and full(tasks[task]) == full(render):
            return name
    return None


# Where encoders and decoders run (worker.model.resolve_device); here, not in worker.model,
# so that the command line and the torch-free services (router, aggregator, client) name
# the choices without importing torch.
DEVICES = ("auto", "cpu", "cuda")
