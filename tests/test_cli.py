"""The command line's error paths: exit status 2 and one line on stderr naming the problem."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from enslsr.cli import main
from enslsr.tasks import dataset as D
from enslsr.worker.model import VAE, ModelConfig
from enslsr.worker.roadmap import Roadmap
from enslsr.worker.slsr import SLSR
from enslsr.worker.train import TrainConfig

SIZE = 32


def fails(capsys, *argv) -> str:
    """Run the CLI, require exit status 2 and a one-line error; return that line."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert rc == 2, (out, err)
    assert out == ""
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert err.startswith(f"enslsr {argv[0]}: error: "), err
    return err


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    ds = D.generate("stacking", 20, 10, seed=0, size=SIZE)
    return D.save(ds, tmp_path_factory.mktemp("data") / "D")


@pytest.fixture(scope="module")
def foreign_slsr(tmp_path_factory):
    """A 32 px S-LSR (untrained encoder, two-node roadmap) built on some other dataset."""
    cfg = TrainConfig(epochs=1, model=ModelConfig(image_size=SIZE, width=4, hidden=32))
    roadmap = Roadmap(
        False,
        1,
        1.0,
        np.zeros((2, 12), np.float32),
        [np.array([0]), np.array([1])],
        np.array([[0, 1]]),
        np.zeros((1, 4), np.float32),
        np.array([1]),
    )
    manifest = {
        "member": 0,
        "member_seed": 1,
        "task": "stacking",
        "dataset_fingerprint": "f" * 32,
        "config": cfg.to_dict(),
    }
    slsr = SLSR(VAE(cfg.model).eval(), roadmap, manifest)
    return slsr.save(tmp_path_factory.mktemp("slsr") / "m00-c1.slsr")


@pytest.fixture(scope="module")
def models(data, tmp_path_factory):
    """A models folder with one member trained for one epoch on ``data``."""
    out = tmp_path_factory.mktemp("models") / "M"
    assert (
        main(
            [
                "train",
                "--data",
                str(data),
                "--out",
                str(out),
                "--epochs",
                "1",
                "--width",
                "4",
                "--threads",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    return out


def png(path, side: int) -> str:
    Image.fromarray(np.full((side, side, 3), 128, np.uint8)).save(path)
    return str(path)


def test_evaluate_with_a_missing_data_dir(capsys, tmp_path, foreign_slsr):
    err = fails(capsys, "evaluate", "--data", tmp_path / "nowhere", "--slsr", foreign_slsr)
    assert str(tmp_path / "nowhere") in err and "manifest.json" in err


def test_evaluate_with_an_slsr_of_another_dataset(capsys, data, foreign_slsr):
    err = fails(capsys, "evaluate", "--data", data, "--slsr", foreign_slsr, "--pairs", 5)
    assert "f" * 32 in err and D.load(data).fingerprint in err


def test_evaluate_with_zero_pairs(capsys, data, foreign_slsr):
    err = fails(capsys, "evaluate", "--data", data, "--slsr", foreign_slsr, "--pairs", 0)
    assert "--pairs must be an integer >= 1, got 0" in err


def test_evaluate_with_more_pairs_than_the_holdout_has(capsys, data, foreign_slsr):
    err = fails(capsys, "evaluate", "--data", data, "--slsr", foreign_slsr, "--pairs", 1000)
    assert "--pairs must be at most 90" in err and "larger holdout" in err


@pytest.mark.parametrize("side", [16, 64])
def test_plan_resizes_a_square_image_of_another_size(capsys, tmp_path, foreign_slsr, side):
    """A square camera image of another size is resized as data import --size does."""
    start, goal = png(tmp_path / "a.png", side), png(tmp_path / "b.png", SIZE)
    argv = ["plan", "--slsr", foreign_slsr, "--start", start, "--goal", goal]
    assert main([str(a) for a in argv] + ["--out", str(tmp_path / "plan.png"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["resized_from"] == {"start": [side, side]}


def test_plan_refuses_an_image_that_is_not_square(capsys, tmp_path, foreign_slsr):
    start = tmp_path / "a.png"
    Image.fromarray(np.zeros((SIZE, 2 * SIZE, 3), np.uint8)).save(start)
    goal = png(tmp_path / "b.png", SIZE)
    argv = ["plan", "--slsr", foreign_slsr, "--start", start, "--goal", goal]
    err = fails(capsys, *argv, "--out", tmp_path / "plan.png")
    assert f"start is {2 * SIZE}x{SIZE} px, not square" in err
    assert not (tmp_path / "plan.png").exists()


def test_plan_with_a_file_that_is_not_an_image(capsys, tmp_path, foreign_slsr):
    (tmp_path / "a.png").write_text("not a picture")
    err = fails(
        capsys,
        "plan",
        "--slsr",
        foreign_slsr,
        "--start",
        tmp_path / "a.png",
        "--goal",
        png(tmp_path / "b.png", SIZE),
        "--out",
        tmp_path / "plan.png",
    )
    assert "cannot read image" in err and "a.png" in err


def test_plan_with_a_missing_slsr(capsys, tmp_path):
    a = png(tmp_path / "a.png", SIZE)
    err = fails(
        capsys,
        "plan",
        "--slsr",
        tmp_path / "none.slsr",
        "--start",
        a,
        "--goal",
        a,
        "--out",
        tmp_path / "plan.png",
    )
    assert "none.slsr" in err


def test_plan_with_a_good_image_writes_the_strip(capsys, tmp_path, foreign_slsr):
    a = png(tmp_path / "a.png", SIZE)
    assert (
        main(
            [
                "plan",
                "--slsr",
                str(foreign_slsr),
                "--start",
                a,
                "--goal",
                a,
                "--out",
                str(tmp_path / "plan.png"),
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["plans"] == 1
    with Image.open(tmp_path / "plan.png") as im:
        assert im.format == "PNG"


def test_plan_in_this_process_decodes_on_one_thread_as_workers_do(capsys, tmp_path, foreign_slsr):
    """More torch threads round the decoder's convolutions differently (a pixel 1/255 off
    against a worker's images), so `plan --slsr` plans on one thread, the workers' default."""
    import torch

    a = png(tmp_path / "a.png", SIZE)
    torch.set_num_threads(2)
    try:
        argv = ["plan", "--slsr", foreign_slsr, "--start", a, "--goal", a]
        assert main([*map(str, argv), "--out", str(tmp_path / "p.png"), "--json"]) == 0
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(1)
    capsys.readouterr()


def test_build_on_an_empty_folder(capsys, tmp_path):
    err = fails(capsys, "build", "--models", tmp_path)
    assert (
        err.startswith("enslsr build: error: --models: no trained members") and str(tmp_path) in err
    )


def test_build_on_an_empty_folder_with_data(capsys, tmp_path, data):
    err = fails(capsys, "build", "--models", tmp_path, "--data", data)
    assert "no trained members" in err and str(tmp_path) in err


@pytest.mark.parametrize("flag", ["--cmax", "--min-node-size"])
def test_build_with_a_bad_roadmap_value(capsys, models, flag, tmp_path):
    err = fails(capsys, "build", "--models", models, flag, 0, "--out", tmp_path)
    assert "got 0" in err


def test_build_with_a_bad_merge_rounds(capsys, models, tmp_path):
    err = fails(capsys, "build", "--models", models, "--merge-rounds", -1, "--out", tmp_path)
    assert "--merge-rounds must be an integer >= 0" in err and "got -1" in err


def test_build_with_a_bad_vote(capsys, models, tmp_path):
    err = fails(capsys, "build", "--models", models, "--vote", -1, "--out", tmp_path)
    assert "--vote must be an integer >= 0" in err and "got -1" in err


def test_build_snaps_by_vote_unless_told_and_rebuilds_on_a_change(capsys, models, tmp_path):
    """By default the artifact records the vote and keeps its observations' latents;
    --vote 0 builds the published nearest-centroid S-LSR, named as before (no vote key)."""
    from enslsr.defaults import DEFAULT_VOTE
    from enslsr.worker.slsr import SLSR

    path = tmp_path / "m00-c3.slsr"
    base = ["build", "--models", str(models), "--cmax", "3", "--out", str(tmp_path)]
    assert main(base) == 0
    voting = SLSR.load(path)
    assert voting.manifest["roadmap_config"]["vote"] == DEFAULT_VOTE == voting.roadmap.vote
    assert len(voting.roadmap.member_latents) == sum(map(len, voting.roadmap.compositions))
    assert main([*base, "--vote", "0"]) == 0
    plain = SLSR.load(path)
    assert "vote" not in plain.manifest["roadmap_config"] and plain.roadmap.voters() is None
    capsys.readouterr()


def test_build_joins_by_action_when_asked_and_rebuilds_when_not(capsys, models, tmp_path):
    """--merge-rounds 1 records the by-action join in the artifact; the same file asked
    for again without it is rebuilt with the default settings."""
    from enslsr.worker.slsr import SLSR

    path = tmp_path / "m00-c3.slsr"
    base = ["build", "--models", str(models), "--cmax", "3", "--out", str(tmp_path)]
    assert main([*base, "--merge-rounds", "1"]) == 0
    joined = SLSR.load(path).manifest["roadmap_config"]
    assert joined["merge_by_action"] is True and joined["merge_rounds"] == 1
    assert main(base) == 0
    plain = SLSR.load(path).manifest["roadmap_config"]
    assert plain["merge_by_action"] is False and "merge_rounds" not in plain
    assert len(SLSR.load(path).roadmap.centroids) >= 1
    capsys.readouterr()


def test_plan_with_zero_max_plans(capsys, tmp_path, foreign_slsr):
    a = png(tmp_path / "a.png", SIZE)
    err = fails(
        capsys,
        "plan",
        "--slsr",
        foreign_slsr,
        "--start",
        a,
        "--goal",
        a,
        "--out",
        tmp_path / "plan.png",
        "--max-plans",
        0,
    )
    assert "--max-plans must be an integer >= 1, got 0" in err


def test_evaluate_on_a_dataset_without_true_states(capsys, tmp_path, data, foreign_slsr):
    import shutil

    copy = shutil.copytree(data, tmp_path / "D")
    (copy / "states.npz").unlink()
    err = fails(capsys, "evaluate", "--data", copy, "--slsr", foreign_slsr, "--pairs", 5)
    assert "states.npz" in err


def test_build_then_evaluate_the_trained_member(capsys, models, data, tmp_path):
    assert main(["build", "--models", str(models), "--cmax", "3", "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "evaluate",
                "--data",
                str(data),
                "--slsr",
                str(tmp_path / "m00-c3.slsr"),
                "--pairs",
                "5",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert out.startswith("stacking") and "pairs=5" in out and out.count("\n") == 1


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--tuples", "0"], "--tuples must be an integer >= 1, got 0"),
        (["--tuples", "10", "--holdout", "1"], "--holdout must be an integer >= 2, got 1"),
        (
            ["--tuples", "10", "--action-fraction", "2"],
            "--action-fraction must be in [0, 1], got 2.0",
        ),
        (["--tuples", "10", "--seed", "-1"], "--seed must be an integer in [0, 4294967295]"),
        (["--tuples", "10", "--lighting", "-2"], "lighting must be in [0, 4.0], got -2.0"),
        (["--tuples", "10", "--contrast", "0"], "contrast must be in (0, 1], got 0.0"),
        (
            ["--tuples", "10", "--action-fraction", "0"],
            "--action-fraction 0.0 of 10 tuples gives no action tuple",
        ),
    ],
    ids=[
        "tuples=0",
        "holdout=1",
        "fraction=2",
        "seed=-1",
        "lighting=-2",
        "contrast=0",
        "fraction=0",
    ],
)
def test_data_with_bad_values(capsys, tmp_path, argv, shown):
    err = fails(capsys, "data", "--task", "stacking", "--out", tmp_path / "D", "--size", 16, *argv)
    assert shown in err
    assert not (tmp_path / "D").exists()


def test_data_with_wider_lighting_and_less_contrast_records_them(capsys, tmp_path):
    argv = ["data", "--task", "harvesting", "--out", tmp_path / "D", "--size", 16]
    argv += ["--tuples", "6", "--holdout", "4", "--lighting", "1.5", "--contrast", "0.8", "--json"]
    assert main([str(a) for a in argv]) == 0
    assert json.loads(capsys.readouterr().out)["render"] == {"lighting": 1.5, "contrast": 0.8}
    task = D.load(tmp_path / "D").task
    assert (task.lighting, task.contrast) == (1.5, 0.8)


def test_train_with_a_missing_data_dir(capsys, tmp_path):
    err = fails(capsys, "train", "--data", tmp_path / "nowhere", "--out", tmp_path / "M", "--quiet")
    assert "nowhere" in err


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--width", "0"], "width must be >= 1, got 0"),
        (["--subset", "0"], "--subset must be in (0, 1], got 0.0"),
        (["--batch-size", "1"], "--batch-size must be an integer >= 2, got 1"),
    ],
    ids=["width=0", "subset=0", "batch-size=1"],
)
def test_train_with_bad_values(capsys, tmp_path, data, argv, shown):
    err = fails(
        capsys, "train", "--data", data, "--out", tmp_path / "M", "--quiet", "--threads", 1, *argv
    )
    assert shown in err


def test_train_takes_a_batch_size(capsys, tmp_path, data):
    from enslsr.worker import artifact

    argv = ["train", "--data", data, "--out", tmp_path / "M", "--epochs", 1, "--width", 4]
    assert main([str(a) for a in [*argv, "--threads", 1, "--batch-size", 4, "--quiet"]]) == 0
    manifest = artifact.read(tmp_path / "M" / "member-00" / "mapping.pt", "mapping")["manifest"]
    assert manifest["config"]["batch_size"] == 4


def test_train_with_zero_epochs_is_refused(capsys, tmp_path, data):
    argv = ["train", "--data", data, "--out", tmp_path / "M", "--epochs", 0, "--threads", 1]
    err = fails(capsys, *argv, "--quiet")
    assert "--epochs must be an integer >= 1, got 0" in err
    assert not (tmp_path / "M" / "member-00").exists()  # nothing was trained


def test_no_subcommand_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_:
        main([])
    assert exit_.value.code == 2
    assert "usage" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["worker", "evaluate"])
def test_repeated_slsr_flags_add_up(cmd):
    """``--slsr a --slsr b`` means both files, like ``--slsr a b`` (not just the last)."""
    from enslsr.cli import build_parser

    extra = ["--data", "D"] if cmd == "evaluate" else []
    p = build_parser()
    assert p.parse_args([cmd, "--slsr", "a", "--slsr", "b", "c", *extra]).slsr == ["a", "b", "c"]
    assert p.parse_args([cmd, "--slsr", "a", "b", *extra]).slsr == ["a", "b"]


def usage_error(capsys, *argv) -> str:
    """Run the CLI on a value argparse's type refuses: exit status 2, the error line."""
    with pytest.raises(SystemExit) as exit_:
        main([str(a) for a in argv])
    assert exit_.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.parametrize("cmd", ["evaluate", "execute", "train", "experiment"])
@pytest.mark.parametrize("value", ["0", "-1", "two"])
def test_threads_must_be_a_positive_integer(capsys, cmd, value):
    need = {"evaluate": ["--data", "D", "--slsr", "S"], "train": ["--data", "D", "--out", "M"]}
    head = ["experiment", "q1"] if cmd == "experiment" else [cmd]
    err = usage_error(capsys, *head, *need.get(cmd, []), "--threads", value)
    assert f"argument --threads: must be an integer >= 1, got '{value}'" in err


@pytest.mark.parametrize("port", ["99999", "-1"])
def test_deploy_port_out_of_range(capsys, port):
    err = usage_error(capsys, "deploy", "up", "--slsr", "S", "--port", port)
    assert f"argument --port: must be a port number in [0, 65535], got '{port}'" in err


def test_deploy_library_refuses_a_port_out_of_range(tmp_path):
    from enslsr.deploy.deployment import Deployment
    from enslsr.errors import ConfigError

    with pytest.raises(ConfigError, match="port must be in"):
        Deployment.up([tmp_path / "x.slsr"], tmp_path / "state", port=70000)


@pytest.mark.parametrize("cmd", ["plan", "execute", "router"])
def test_a_malformed_endpoint_is_named(capsys, tmp_path, foreign_slsr, cmd):
    img = tmp_path / "a.png"
    Image.fromarray(np.zeros((SIZE, SIZE, 3), np.uint8)).save(img)
    argv = {
        "plan": ["plan", "--start", img, "--goal", img, "--out", tmp_path / "p.png"],
        "execute": ["execute", "--task", "stacking", "--episodes", 1],
        "router": ["router"],
    }[cmd]
    flag = "--listen" if cmd == "router" else "--connect"
    err = fails(capsys, *argv, flag, "garbage")
    assert f"{flag} endpoints ['garbage']: each must be <protocol>/<address>" in err


def test_client_refuses_a_malformed_endpoint():
    from enslsr.client.api import Client
    from enslsr.errors import ConfigError

    with pytest.raises(ConfigError, match=r"connect endpoints \['tcp/127.0.0.1:7447', 'x'\]"):
        Client(["tcp/127.0.0.1:7447", "x"])


@pytest.mark.parametrize("out", ["p.txt", "folder"])
def test_plan_out_must_be_a_png_file(capsys, tmp_path, foreign_slsr, out):
    (tmp_path / "folder").mkdir()
    img = tmp_path / "a.png"
    Image.fromarray(np.zeros((SIZE, SIZE, 3), np.uint8)).save(img)
    argv = ["plan", "--slsr", foreign_slsr, "--start", img, "--goal", img]
    err = usage_error(capsys, *argv, "--out", tmp_path / out)
    assert "argument --out: must name a .png file" in err


def test_data_preview_must_be_a_png_file_and_nothing_is_written(capsys, tmp_path):
    argv = ["data", "--task", "stacking", "--tuples", 4, "--holdout", 2, "--size", SIZE]
    err = usage_error(capsys, *argv, "--out", tmp_path / "D", "--preview", tmp_path / "p.txt")
    assert "argument --preview: must name a .png file" in err
    assert not (tmp_path / "D").exists()


def test_paths_the_command_cannot_write_are_named(capsys, tmp_path):
    afile = tmp_path / "a.png"
    afile.write_bytes(b"x")
    argv = ["data", "--task", "stacking", "--tuples", 4, "--holdout", 2, "--size", SIZE]
    err = fails(capsys, *argv, "--out", afile, "--quiet")
    assert f"cannot create the folder {afile}: a file of that name exists" in err
    err = fails(capsys, *argv, "--out", afile / "D", "--quiet")
    assert str(afile) in err


def _twin(path, tmp_path, *, member: int, fingerprint: str) -> str:
    """A copy of the S-LSR at ``path`` as another member, recorded on ``fingerprint``."""
    s = SLSR.load(path)
    s.manifest.update(member=member, dataset_fingerprint=fingerprint)
    return str(s.save(tmp_path / f"m{member:02d}-c1.slsr"))


def test_plan_refuses_slsrs_of_two_datasets(capsys, tmp_path, foreign_slsr):
    other = _twin(foreign_slsr, tmp_path, member=1, fingerprint="e" * 32)
    img = png(tmp_path / "a.png", SIZE)
    argv = ["plan", "--slsr", foreign_slsr, other, "--start", img, "--goal", img]
    err = fails(capsys, *argv, "--out", tmp_path / "p.png")
    assert "--slsr: m00-c1 was built on dataset ffff" in err and "m01-c1 on eeee" in err


def test_plan_in_process_lists_every_member_that_answered(capsys, tmp_path, foreign_slsr):
    twin = _twin(foreign_slsr, tmp_path, member=1, fingerprint="f" * 32)
    img = png(tmp_path / "a.png", SIZE)
    argv = ["plan", "--slsr", foreign_slsr, twin, "--start", img, "--goal", img]
    assert main([str(a) for a in argv] + ["--out", str(tmp_path / "p.png"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["answered"] == ["m00-c1", "m01-c1"] and res["missing"] == []
    assert len(res["scores"]) == len(res["indices"]) == res["plans"]
    assert res["agreement"] is None or 0.0 <= res["agreement"] <= 1.0


def test_evaluate_refuses_one_slsr_given_twice(capsys, data, models, tmp_path):
    assert main(["build", "--models", str(models), "--data", str(data), "--cmax", "1"]) == 0
    capsys.readouterr()
    path = sorted((models / "slsr").glob("*.slsr"))[0]
    err = fails(capsys, "evaluate", "--data", data, "--slsr", path, path, "--pairs", 5)
    assert "--slsr: two S-LSRs share a name" in err


@pytest.mark.parametrize("size", [20, 65])
def test_data_refuses_a_size_no_mapping_module_takes(capsys, tmp_path, size):
    argv = ["data", "--task", "stacking", "--tuples", 4, "--holdout", 2, "--size", size]
    err = fails(capsys, *argv, "--out", tmp_path / "D", "--quiet")
    assert f"--size {size}: no mapping module takes it" in err
    assert not (tmp_path / "D").exists()


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["--seed", "-1"], "--seed must be an integer in [0, 4294967295]"),
        (["--first-member", "-1"], "member numbers must be integers >= 0, got -1"),
        (["--members", "0"], "--members must be >= 1, got 0"),
        (["--steps", "5"], "give --steps or --epochs, not both"),
    ],
    ids=["seed", "first-member", "members", "steps-and-epochs"],
)
def test_train_refuses_bad_counts_in_one_line(capsys, tmp_path, data, argv, shown):
    base = ["train", "--data", data, "--out", tmp_path / "M", "--epochs", 1, "--threads", 1]
    err = fails(capsys, *base, "--quiet", *argv)
    assert shown in err


def test_a_refused_train_leaves_the_folders_record_alone(capsys, tmp_path, data, models):
    """Training into a models folder of another seed is refused before train.json changes."""
    before = (models / "train.json").read_text()
    argv = ["train", "--data", data, "--out", models, "--epochs", 1, "--width", 4]
    err = fails(capsys, *argv, "--threads", 1, "--seed", 5, "--quiet")
    assert "--out" in err and "train into another folder" in err
    assert (models / "train.json").read_text() == before


@pytest.mark.parametrize("method", ["single", "naive"])
def test_evaluate_refuses_a_similarity_its_method_does_not_use(capsys, data, foreign_slsr, method):
    err = fails(
        capsys,
        "evaluate",
        "--data",
        data,
        "--slsr",
        foreign_slsr,
        "--method",
        method,
        "--similarity",
        "sn",
    )
    assert f"--similarity sn applies to --method ensemble only (--method {method}" in err


def test_build_refuses_a_min_node_size_no_roadmap_can_meet(capsys, data, models, tmp_path):
    from enslsr.tasks import dataset as D

    n = len(D.load(data).observations)
    base = ["build", "--models", models, "--data", data, "--cmax", 1, "--out", tmp_path / "s"]
    err = fails(capsys, *base, "--min-node-size", n + 1)
    assert f"--min-node-size {n + 1} is more than the dataset's {n} observations" in err
    assert not (tmp_path / "s").exists()  # refused before anything was built
    # every observation in one node: no cut of a roadmap with edges has such a cluster
    rc = main([str(a) for a in [*base, "--min-node-size", n, "--json"]])
    out, err = capsys.readouterr()
    assert rc == 2 and json.loads(out)["slsrs"][0]["nodes"] == 0
    assert "has no node" in err and "lower --min-node-size" in err and err.count("\n") == 1


def test_version_is_the_installed_distributions(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"enslsr {version('enslsr')}"


def test_deploy_configs_copies_the_host_templates_and_keeps_edited_ones(tmp_path, capsys):
    from pathlib import Path

    import enslsr.deploy

    src = Path(enslsr.deploy.__file__).parent / "hosts"
    out = tmp_path / "hosts"
    assert main(["deploy", "configs", "--out", str(out), "--json"]) == 0
    names = json.loads(capsys.readouterr().out)["files"]
    assert {"router-a.json5", "router-b.json5", "client.json5", "make-certs.sh"} <= set(names)
    for n in names:
        assert (out / n).read_bytes() == (src / n).read_bytes()
    assert (out / "make-certs.sh").stat().st_mode & 0o111  # runnable as the README says
    (out / "client.json5").write_text("edited")
    err = fails(capsys, "deploy", "configs", "--out", str(out))
    assert "--out:" in err and "client.json5" in err and "--force" in err
    assert (out / "client.json5").read_text() == "edited"  # nothing overwritten
    assert main(["deploy", "configs", "--out", str(out), "--force"]) == 0
    assert (out / "client.json5").read_bytes() == (src / "client.json5").read_bytes()


@pytest.mark.parametrize(
    "argv",
    [
        ["data", "--task", "stacking", "--out", "D"],
        ["train", "--data", "D", "--out", "M"],
        ["evaluate", "--data", "D", "--slsr", "S"],
        ["execute", "--task", "stacking", "--slsr", "S"],
        ["experiment", "q1", "--task", "stacking"],
    ],
    ids=["data", "train", "evaluate", "execute", "experiment"],
)
def test_seeds_past_32_bits_are_refused_before_any_work(capsys, tmp_path, monkeypatch, argv):
    """Seed s + 2**32 with member 0 would train seed s's member 1: refused, named."""
    monkeypatch.chdir(tmp_path)
    err = fails(capsys, *argv, "--seed", 2**32)
    assert "--seed must be an integer in [0, 4294967295] (seeds are 32-bit)" in err
    assert list(tmp_path.iterdir()) == []  # nothing written
    if argv[0] in ("evaluate", "experiment"):
        err = fails(capsys, *argv, "--holdout-seed", 2**32 + 1)
        assert "--holdout-seed must be an integer in [0, 4294967295]" in err


def test_build_rebuilds_the_slsr_of_a_member_trained_again(data, tmp_path, capsys):
    """The S-LSR carries its mapping module's manifest; a member trained again (here with
    another budget) no longer matches it, so build does not hand back the old roadmap."""
    import shutil

    from enslsr.worker import artifact

    out = tmp_path / "M"
    train = ["train", "--data", str(data), "--out", str(out), "--members", "1", "--quiet"]
    assert main([*train, "--steps", "2"]) == 0
    assert main(["build", "--models", str(out), "--cmax", "1", "--json"]) == 0
    capsys.readouterr()
    slsr = out / "slsr" / "m00-c1.slsr"
    first = artifact.read(slsr, "slsr")["manifest"]
    assert main(["build", "--models", str(out), "--cmax", "1"]) == 0  # unchanged: reused
    assert artifact.read(slsr, "slsr")["manifest"] == first
    shutil.rmtree(out / "member-00")
    assert main([*train, "--steps", "4"]) == 0
    assert main(["build", "--models", str(out), "--cmax", "1"]) == 0
    now = artifact.read(slsr, "slsr")["manifest"]
    mapping = artifact.read(out / "member-00" / "mapping.pt", "mapping")["manifest"]
    assert now["config"]["steps"] == mapping["config"]["steps"] != first["config"]["steps"]
    assert now["weights_sha256"] == mapping["weights_sha256"]


@pytest.mark.parametrize(
    "flags, named",
    [
        (["--connect", "tcp/127.0.0.1:1"], "--connect"),
        (["--quorum", "2", "--grace", "5"], "--quorum, --grace"),
        (["--deadline", "0.001"], "--deadline"),
        (["--config", "nowhere.json5"], "--config"),
        (["--ensemble", "other"], "--ensemble"),
    ],
    ids=["connect", "quorum-grace", "deadline", "config", "ensemble"],
)
def test_plan_in_process_refuses_the_zenoh_options(capsys, tmp_path, foreign_slsr, flags, named):
    """They would be ignored by --slsr (as execute refuses them too)."""
    img = tmp_path / "a.png"
    Image.fromarray(np.zeros((SIZE, SIZE, 3), np.uint8)).save(img)
    argv = ["plan", "--slsr", foreign_slsr, "--start", img, "--goal", img]
    err = fails(capsys, *argv, "--out", tmp_path / "p.png", *flags)
    assert f"{named} plan over Zenoh; --slsr plans in this process" in err
    assert not (tmp_path / "p.png").exists()


def test_build_on_data_without_action_tuples_says_so(capsys, tmp_path, models, data):
    """No action tuple, no node: the cause is named, not a node size no one can lower."""
    import shutil

    ds = D.load(data)
    ds.a[:] = 0
    ds.u[:] = 0
    ds.manifest["fingerprint"] = D.fingerprint(
        ds.name, ds.observations, ds.i, ds.j, ds.a, ds.u, ds.holdout
    )
    D.save(ds, tmp_path / "D0")
    shutil.copytree(models, tmp_path / "M", ignore=shutil.ignore_patterns("slsr"))
    err = fails(capsys, "build", "--models", tmp_path / "M", "--data", tmp_path / "D0")
    assert "--data:" in err and "holds no action tuple" in err
    assert not (tmp_path / "M" / "slsr").exists()


def test_harsh_lighting_without_harsh_images_is_refused(capsys, tmp_path):
    err = fails(
        capsys, "data", "--task", "stacking", "--out", tmp_path / "D", "--harsh-lighting", 3
    )
    assert "--harsh-lighting" in err and "give --harsh F" in err
    assert not (tmp_path / "D").exists()


def test_import_refuses_a_seed_nothing_uses(capsys, tmp_path, data):
    src = tmp_path / "own"
    assert (
        main(["data", "export", "--format", "folder", "--data", str(data), "--out", str(src)]) == 0
    )
    capsys.readouterr()
    err = fails(
        capsys, "data", "import", "--format", "folder", src, "--out", tmp_path / "I", "--seed", 5
    )
    assert "--seed seeds the --holdout draw and the --preview" in err
    assert not (tmp_path / "I").exists()


def test_two_builds_of_one_mapping_give_one_roadmap_digest(capsys, tmp_path, models):
    """Same mapping, same settings: the same roadmap_sha256; another c_max: another."""
    got = []
    for out in ("A", "B"):
        argv = ["build", "--models", str(models), "--cmax", "1", "5", "--out", str(tmp_path / out)]
        assert main([*argv, "--json"]) == 0
        got.append([r["roadmap_sha256"] for r in json.loads(capsys.readouterr().out)["slsrs"]])
    assert got[0] == got[1] and len(set(got[0])) == 2
    assert all(len(d) == 64 for d in got[0])
