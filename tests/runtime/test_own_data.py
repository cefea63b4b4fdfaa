"""Bring your own data, end to end on loopback: an unlabelled folder import and a dataset of
6-dimensional continuous actions, each trained, built, deployed and queried over Zenoh."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from enslsr.aggregator.ensemble import plan_ensemble
from enslsr.cli import main as cli_main
from enslsr.client.api import Client
from enslsr.tasks import dataset as D
from enslsr.wire import MemberReply
from enslsr.worker.service import member_info
from enslsr.worker.slsr import SLSR
from enslsr.worker.workspace import name_of
from tests.runtime.conftest import UP_S, Cluster, pairs

N = 2  # members of each ensemble
TINY = ["--epochs", "1", "--width", "4", "--threads", "1", "--device", "cpu"]


def _export(ds: D.Dataset, out: Path) -> Path:
    argv = ["data", "export", "--format", "folder", "--data", str(ds.path), "--out", str(out)]
    assert cli_main([*argv, "--json"]) == 0
    return out


def _import_train_build(folder: Path, root: Path, *extra: str) -> tuple[D.Dataset, list[Path]]:
    data, models = root / "D", root / "M"
    argv = ["data", "import", str(folder), "--format", "folder", "--out", str(data), *extra]
    assert cli_main([*argv, "--json"]) == 0
    train = ["train", "--data", str(data), "--members", str(N), "--seed", "0"]
    assert cli_main([*train, "--out", str(models), *TINY, "--quiet"]) == 0
    assert cli_main(["build", "--models", str(models), "--cmax", "20", "--device", "cpu"]) == 0
    return D.load(data), sorted((models / "slsr").glob("*.slsr"))


@pytest.fixture(scope="module")
def unlabelled(ensemble, tmp_path_factory):
    """The stacking export without states.csv, imported, trained and built."""
    ds, _ = ensemble
    root = tmp_path_factory.mktemp("unlabelled")
    folder = _export(ds, root / "F")
    (folder / "states.csv").unlink()
    return _import_train_build(folder, root)


@pytest.fixture(scope="module")
def six(ensemble, tmp_path_factory):
    """The stacking export with two computed columns: a 6-dimensional continuous action
    (pick x, y, 0.37 x + 0.11 y, place x, y, 0.37 x + 0.11 y), reversed by swapping halves."""
    ds, _ = ensemble
    root = tmp_path_factory.mktemp("six")
    folder = _export(ds, root / "F")
    rows = list(csv.reader(open(folder / "tuples.csv")))
    out = [rows[0][:3] + ["px", "py", "pc", "rx", "ry", "rc"]]
    for r in rows[1:]:
        px, py, rx, ry = (float(v) for v in r[3:7])
        mix = [px, py, 0.37 * px + 0.11 * py, rx, ry, 0.37 * rx + 0.11 * ry]
        out.append(r[:3] + [repr(v) for v in mix])
    with open(folder / "tuples.csv", "w", newline="") as f:
        csv.writer(f).writerows(out)
    action = {"kind": "vector", "width": 6, "reverse": "swap"}
    meta = {"name": "stack6", "directed": False, "action": action}
    (folder / "dataset.json").write_text(json.dumps(meta))
    return _import_train_build(folder, root)


def _png(img: np.ndarray, path: Path) -> str:
    Image.fromarray(img).save(path)
    return str(path)


def _serve(cluster: Cluster, paths: list[Path]) -> Client:
    cluster.aggregator()
    for p in paths:
        cluster.worker(p)
    client = Client(cluster.endpoint, connect_timeout=UP_S)
    cluster.wait_members(client, {p.stem for p in paths})
    return client


def _signature(plans) -> list[tuple]:
    return [(m, i, tuple(n), np.asarray(a, np.float32).tobytes()) for m, i, n, a in plans]


def test_unlabelled_dataset_trains_builds_and_answers_over_zenoh(unlabelled, cluster, tmp_path):
    ds, paths = unlabelled
    assert not ds.labelled and ds.task is None and len(paths) == N
    with _serve(cluster, paths) as client:
        answered = 0
        for s, g in pairs(ds, 30, seed=3):
            res = client.plan(s, g, deadline=10.0, images="both", max_plans=20)
            assert sorted(res.answered) == sorted(p.stem for p in paths)
            answered += bool(res.plans)
        assert answered > 0
        # the command-line client writes the plan strip of an unlabelled dataset too
        s, g = ds.observations[ds.i[0]], ds.observations[ds.j[-1]]
        argv = ["plan", "--start", _png(s, tmp_path / "s.png"), "--goal"]
        argv += [_png(g, tmp_path / "g.png"), "--connect", cluster.endpoint, "--deadline", "10"]
        assert cli_main([*argv, "--out", str(tmp_path / "plan.png"), "--json"]) == 0
        assert Image.open(tmp_path / "plan.png").size[0] > 0


def test_evaluate_refuses_an_unlabelled_dataset(unlabelled, capsys):
    ds, paths = unlabelled
    code = cli_main(["evaluate", "--data", str(ds.path), "--slsr", str(paths[0].parent)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "state labels" in err


def test_six_dimensional_actions_plan_select_and_travel(six, cluster):
    ds, paths = six
    assert ds.u.shape[1] == 6 and ds.action.kind == "vector" and not ds.directed
    slsrs = [SLSR.load(p) for p in paths]
    names = [name_of(s) for s in slsrs]
    for s in slsrs:
        assert s.roadmap.edge_actions.shape[1] == 6
    # every roadmap action is a mean of the data's 6-dim actions: the computed columns hold
    acts = np.concatenate([s.roadmap.edge_actions for s in slsrs]).astype(np.float64)
    assert len(acts)
    for h in (0, 3):
        np.testing.assert_allclose(
            acts[:, h + 2], 0.37 * acts[:, h] + 0.11 * acts[:, h + 1], atol=1e-4
        )
    with _serve(cluster, paths) as client:
        infos = {i.member: i for i in client.status().members}
        assert {i.action["width"] for i in infos.values()} == {6}
        nonempty = 0
        for k, (s, g) in enumerate(pairs(ds, 40, seed=4)):
            want = plan_ensemble(slsrs, s, g, max_plans=50)
            res = client.plan(s, g, deadline=10.0, images=False, max_plans=50)
            assert res.answered == names, k
            got = [(p.member, p.index, p.plan.nodes, p.plan.actions) for p in res.plans]
            exp = [(c.member, c.index, c.plan.nodes, c.plan.actions) for c in want]
            assert _signature(got) == _signature(exp), k
            assert [p.score for p in res.plans] == pytest.approx([c.score for c in want]), k
            for p in res.plans:
                assert p.plan.actions.shape == (len(p.plan.nodes) - 1, 6)
            nonempty += any(len(c.plan.nodes) > 1 for c in want)
        assert nonempty > 0  # some selection holds actions, not only one-node plans
    # the wire: a member's reply with (k, 6) actions decodes to the same plans
    s, g = pairs(ds, 1, seed=5)[0]
    plans = slsrs[0].plan(s, g, max_plans=20)
    info = member_info(slsrs[0], names[0], "default")
    back = MemberReply.decode(MemberReply(info, plans, query_id="q").encode())
    assert back.info.action == ds.action.to_dict()
    for p, q in zip(plans, back.plans, strict=True):
        assert q.actions.dtype == np.float32 and q.actions.tobytes() == p.actions.tobytes()


def test_labels_judge_plans_of_an_imported_dataset(six, capsys):
    ds, paths = six
    assert ds.labelled and ds.task is None
    argv = ["evaluate", "--data", str(ds.path), "--slsr", str(paths[0].parent), "--pairs", "20"]
    assert cli_main([*argv, "--method", "ensemble", "--json"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["judge"] == "labels" and row["method"] == "ensemble"
