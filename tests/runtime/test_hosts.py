"""The multi-host configs of deploy/hosts on loopback: two routers linked by mutual TLS,
each role logged in with its own user and password, the role access control of
deploy/roles.py; a wrong password and a certificate of another CA are refused."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh
from PIL import Image

from enslsr.cli import main as cli_main
from enslsr.client.api import Client
from enslsr.deploy.process import free_port, wait_port, wait_until
from enslsr.deploy.roles import ROLES, access_control
from enslsr.errors import Code, RemoteError, TransportError
from enslsr.runtime.transport import MAX_MESSAGE_BYTES, request_filter, zenoh_config
from tests.runtime.conftest import UP_S, pairs

HOSTS = Path(__file__).resolve().parents[2] / "deploy" / "hosts"
needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")


def normalised(section: str, value) -> object:
    """``value`` as Zenoh reads it back (Zenoh fills in the fields left out)."""
    cfg = zenoh.Config()
    cfg.insert_json5(section, json.dumps(value))
    return json.loads(cfg.get_json(section))


@pytest.mark.parametrize("router", ["router-a", "router-b"])
def test_router_configs_carry_the_role_rules_and_the_size_limits(router):
    cfg = zenoh.Config.from_file(str(HOSTS / f"{router}.json5"))
    acl = json.loads(cfg.get_json("access_control"))
    assert acl == normalised("access_control", access_control(["router-a", "router-b"]))
    assert json.loads(cfg.get_json("low_pass_filter")) == normalised(
        "low_pass_filter", request_filter()
    )
    assert json.loads(cfg.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_the_local_router_config_carries_the_size_limits():
    cfg = zenoh.Config.from_file(str(HOSTS.parent / "local" / "router.json5"))
    assert json.loads(cfg.get_json("low_pass_filter")) == normalised(
        "low_pass_filter", request_filter()
    )
    assert json.loads(cfg.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_BYTES
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False


@pytest.mark.parametrize("role", ROLES)
def test_each_role_has_its_own_client_config(role):
    cfg = zenoh.Config.from_file(str(HOSTS / f"{role}.json5"))
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == role
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False
    users = (HOSTS / "users.txt.example").read_text().split()
    assert any(u.startswith(f"{role}:") for u in users)


def tls_session(port: int, certs: Path, name: str, ca: Path):
    """A client-mode session straight to a router's TLS port, presenting ``name``'s
    certificate and trusting ``ca``; the user and password of router-b."""
    cfg = zenoh_config("client", connect=[f"tls/127.0.0.1:{port}"], lease_ms=None)
    tls = {
        "root_ca_certificate": str(ca),
        "connect_certificate": str(certs / f"{name}.pem"),
        "connect_private_key": str(certs / f"{name}.key"),
        "enable_mtls": True,
    }
    cfg.insert_json5("transport/link/tls", json.dumps(tls))
    auth = {"user": "router-b", "password": "CHANGE-ME-router-b"}
    cfg.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    return zenoh.open(cfg)


@needs_openssl
def test_two_hosts_with_tls_roles_and_access_control(ensemble, tmp_path):
    ds, folder = ensemble
    slsr = sorted(folder.glob("*.slsr"))[0]
    make_certs = [HOSTS / "make-certs.sh", "certs", "router-a=127.0.0.1", "router-b=127.0.0.1"]
    subprocess.run(make_certs, cwd=tmp_path, check=True)
    other_ca = [HOSTS / "make-certs.sh", "other", "router-b=127.0.0.1"]  # same name, other CA
    subprocess.run(other_ca, cwd=tmp_path, check=True)
    shutil.copy(HOSTS / "users.txt.example", tmp_path / "users.txt")
    pa, pt, pb = free_port(), free_port(), free_port()
    cfg = {role: str(HOSTS / f"{role}.json5") for role in ROLES}
    cmds = {
        "router-a": ["router", "--config", HOSTS / "router-a.json5"]
        + ["--listen", f"tcp/127.0.0.1:{pa}", "--listen", f"tls/127.0.0.1:{pt}"],
        "router-b": ["router", "--config", HOSTS / "router-b.json5"]
        + ["--listen", f"tcp/127.0.0.1:{pb}", "--connect", f"tls/127.0.0.1:{pt}"],
        "aggregator": ["aggregator", "--config", cfg["aggregator"]]
        + ["--connect", f"tcp/127.0.0.1:{pa}"],
        "worker": ["worker", "--config", cfg["worker"], "--connect", f"tcp/127.0.0.1:{pb}"]
        + ["--slsr", slsr],
    }
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name, argv in cmds.items():
            with open(tmp_path / f"{name}.log", "wb") as log:
                procs[name] = subprocess.Popen(
                    [sys.executable, "-m", "enslsr.cli", *map(str, argv)],
                    cwd=tmp_path,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            if name.startswith("router"):
                assert wait_port(pa if name == "router-a" else pb, 20)
        # a client on host B reaches the aggregator on host A through both routers
        with Client(f"tcp/127.0.0.1:{pb}", config_file=cfg["client"], connect_timeout=UP_S) as c:

            def member_live():
                try:
                    return c.status(timeout=1.0).members
                except (RemoteError, TransportError):
                    return None

            assert wait_until(member_live, 60, interval=0.2), "the member never joined"
            s, g = pairs(ds, 1)[0]
            assert c.plan(s, g).answered == [slsr.stem]
            Image.fromarray(s).save(tmp_path / "s.png")
            Image.fromarray(g).save(tmp_path / "g.png")
            files = ["--start", tmp_path / "s.png", "--goal", tmp_path / "g.png"]
            argv = ["plan", "--config", cfg["client"], "--connect", f"tcp/127.0.0.1:{pb}", *files]
            assert cli_main([str(a) for a in argv + ["--out", tmp_path / "p.png"]]) == 0

        # passwords: the right one opens a session (the positive control), a wrong one not
        with Client(f"tcp/127.0.0.1:{pa}", config_file=cfg["client"], connect_timeout=UP_S) as c:
            assert [i.member for i in c.status().members] == [slsr.stem]
        wrong = tmp_path / "wrong.json5"
        wrong.write_text(
            (HOSTS / "client.json5").read_text().replace("CHANGE-ME-client", "not-the-password")
        )
        for bad in (wrong, None):  # a wrong password, and none at all
            with pytest.raises(TransportError) as e:
                Client(f"tcp/127.0.0.1:{pa}", config_file=str(bad) if bad else None)
            assert e.value.code == Code.NO_AGGREGATOR

        # certificates: one of the routers' CA opens a TLS session (the positive control),
        # one of another CA with the same common name does not
        with tls_session(pt, tmp_path / "certs", "router-b", tmp_path / "certs" / "ca.pem"):
            pass
        with pytest.raises(zenoh.ZError):
            tls_session(pt, tmp_path / "other", "router-b", tmp_path / "certs" / "ca.pem")
    finally:
        for name in reversed(list(procs)):
            p = procs[name]
            p.terminate()
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(15)
