"""The services' configurations refuse bad values with a ConfigError naming the setting,
and the command line turns each into one line naming its flag."""

from __future__ import annotations

import pytest

from enslsr.aggregator.service import AggregatorConfig
from enslsr.cli import main
from enslsr.errors import ConfigError
from enslsr.runtime.transport import transport_settings
from enslsr.worker.service import WorkerConfig

WORKER_BAD = [
    ({"slsr": []}, "slsr", "at least one S-LSR"),
    ({"slsr": ["a", "b"], "member": "m"}, "member", "2 S-LSRs were given"),
    ({"slsr": ["a"], "member": "a/b"}, "member", "'a/b'"),
    ({"slsr": ["a"], "ensemble": "*"}, "ensemble", "'*'"),
    ({"slsr": ["a"], "queue_size": 0}, "queue_size", "queue_size must be an integer >= 1, got 0"),
    ({"slsr": ["a"], "lease_ms": 50}, "lease_ms", "lease_ms must be an integer >= 100, got 50"),
    ({"slsr": ["a"], "threads": 0}, "threads", "got 0"),
]


@pytest.mark.parametrize(
    "kw, field, shown", WORKER_BAD, ids=[f"{f}-{i}" for i, (_, f, _) in enumerate(WORKER_BAD)]
)
def test_worker_config_refuses(kw, field, shown):
    with pytest.raises(ConfigError) as e:
        WorkerConfig(**kw)
    assert e.value.field == field and shown in str(e.value)


AGG_BAD = [
    ({"workers": 0}, "workers", "workers must be an integer >= 1, got 0"),
    ({"queue_size": -1}, "queue_size", "got -1"),
    ({"workers": True}, "workers", "got True"),
    ({"ensemble": "a b"}, "ensemble", "'a b'"),
    ({"lease_ms": 10}, "lease_ms", "got 10"),
    ({"fingerprint": "nothex"}, "fingerprint", "got 'nothex'"),
    ({"fingerprint": ""}, "fingerprint", "32 lowercase hex digits"),
]


@pytest.mark.parametrize("kw, field, shown", AGG_BAD, ids=[str(k) for k, _, _ in AGG_BAD])
def test_aggregator_config_refuses(kw, field, shown):
    with pytest.raises(ConfigError) as e:
        AggregatorConfig(**kw)
    assert e.value.field == field and shown in str(e.value)


def test_unknown_zenoh_mode_is_refused():
    with pytest.raises(ConfigError, match="'broker'"):
        transport_settings("broker")


@pytest.mark.parametrize(
    "argv, shown",
    [
        (["aggregator", "--workers", "0"], "--workers must be an integer >= 1, got 0"),
        (["aggregator", "--ensemble", "a/b"], "--ensemble 'a/b' must match"),
        (["worker", "--slsr", "/nowhere.slsr"], "--slsr: no S-LSR file or folder at /nowhere"),
    ],
    ids=["workers=0", "ensemble=a/b", "missing-slsr"],
)
def test_service_commands_refuse_in_one_line(capsys, argv, shown):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and shown in err, err


@pytest.mark.parametrize("bad", [0, -1.0, 601, "3"])
def test_client_connect_timeout_is_checked_before_any_connection(bad):
    from enslsr.client.api import Client

    with pytest.raises(ConfigError) as e:
        Client("tcp/127.0.0.1:9", connect_timeout=bad)
    assert e.value.field == "connect_timeout" and repr(bad) in str(e.value)


def test_client_connect_timeout_reaches_the_zenoh_settings():
    assert transport_settings("client")["connect/timeout_ms"] == 3000
    assert transport_settings("client", connect_timeout_ms=30_000)["connect/timeout_ms"] == 30_000


@pytest.mark.parametrize("text", [None, "{ mode: 12, "], ids=["missing", "malformed"])
def test_a_bad_zenoh_config_file_is_one_line_without_zenoh_source_paths(capsys, tmp_path, text):
    path = tmp_path / "zenoh.json5"
    if text is not None:
        path.write_text(text)
    assert main(["aggregator", "--config", str(path), "--connect", "tcp/127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot read Zenoh config {path}" in err, err
    assert " at /" not in err and ".rs:" not in err, err


def test_endpoints_stay_explicit_with_a_config_file(tmp_path):
    """A router whose file names no listen endpoint listens on loopback (Zenoh's own
    default is every interface); a client takes its file's router, and a file that names
    none is refused; endpoints given in the call replace the file's."""
    from enslsr.defaults import DEFAULT_ENDPOINT
    from enslsr.runtime.transport import config_endpoints, zenoh_config

    bare = tmp_path / "bare.json5"
    bare.write_text('{ mode: "router" }')
    router = zenoh_config("router", config_file=str(bare))
    assert config_endpoints(router, "listen", "router") == [DEFAULT_ENDPOINT]
    commented = tmp_path / "commented.json5"
    commented.write_text(
        '{\n  // listen: { endpoints: ["tcp/0.0.0.0:1"] }\n  /* listen: */ mode: "router"\n}'
    )
    cfg = zenoh_config("router", config_file=str(commented))
    assert config_endpoints(cfg, "listen", "router") == [DEFAULT_ENDPOINT]
    own = tmp_path / "own.json5"
    own.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:17447"] } }')
    router = zenoh_config("router", config_file=str(own))
    assert config_endpoints(router, "listen", "router") == ["tcp/127.0.0.1:17447"]
    for i, nowhere in enumerate(("[]", "{ router: [] }", '{ peer: ["tcp/127.0.0.1:0"] }')):
        f = tmp_path / f"nowhere-{i}.json5"
        f.write_text(f"{{ listen: {{ endpoints: {nowhere} }} }}")  # would listen nowhere
        cfg = zenoh_config("router", config_file=str(f))
        assert config_endpoints(cfg, "listen", "router") == [DEFAULT_ENDPOINT], nowhere
    given = zenoh_config("router", listen=["tcp/127.0.0.1:9"], config_file=str(own))
    assert config_endpoints(given, "listen", "router") == ["tcp/127.0.0.1:9"]

    client = tmp_path / "client.json5"
    client.write_text('{ connect: { endpoints: ["tcp/127.0.0.1:17447"] } }')
    cfg = zenoh_config("client", config_file=str(client))
    assert config_endpoints(cfg, "connect", "client") == ["tcp/127.0.0.1:17447"]
    per_mode = tmp_path / "per-mode.json5"
    per_mode.write_text('{ connect: { endpoints: { client: ["tcp/127.0.0.1:17448"] } } }')
    cfg = zenoh_config("client", config_file=str(per_mode))
    assert config_endpoints(cfg, "connect", "client") == ["tcp/127.0.0.1:17448"]
    with pytest.raises(ConfigError, match="names no router to connect to") as e:
        zenoh_config("client", config_file=str(bare))
    assert e.value.field == "connect"
    assert json_multicast(zenoh_config("client", config_file=str(client))) is False
    group = tmp_path / "group.json5"
    group.write_text(
        '{ connect: { endpoints: [{ strategy: "oneOf", locators: ["tcp/127.0.0.1:1"] }] } }'
    )
    cfg = zenoh_config("client", config_file=str(group))
    assert config_endpoints(cfg, "connect", "client") == ["tcp/127.0.0.1:1"]


def test_a_client_with_no_endpoint_and_no_file_is_refused():
    from enslsr.client.api import Client

    with pytest.raises(ConfigError, match="no router to connect to") as e:
        Client([])
    assert e.value.field == "connect"


def test_the_shipped_router_configs_keep_their_listen_endpoints():
    """The multi-host templates name their endpoints, between comments and key
    expressions that look like comments (``"enslsr/*/plan"``); none is replaced."""
    from pathlib import Path

    import enslsr.deploy
    from enslsr.runtime.transport import _without_comments, config_endpoints, zenoh_config

    hosts = Path(enslsr.deploy.__file__).parent / "hosts"
    for name, want in (
        ("router-a", ["tcp/127.0.0.1:7447", "tls/0.0.0.0:7448"]),
        ("router-b", ["tcp/127.0.0.1:7447"]),
    ):
        cfg = zenoh_config("router", config_file=str(hosts / f"{name}.json5"))
        assert config_endpoints(cfg, "listen", "router") == want, name
    text = '// a comment with enslsr/** in it\n{ a: "x/*/y", /* gone */ b: "*/", c: 1 } // end'
    assert _without_comments(text) == '\n{ a: "x/*/y",  b: "*/", c: 1 } '


def json_multicast(cfg) -> bool:
    import json

    return json.loads(cfg.get_json("scouting/multicast/enabled"))
