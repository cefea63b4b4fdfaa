"""The two-host configs of deploy/hosts on loopback: two routers linked by mutual TLS, user
and password for local processes, access control with default deny."""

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
from enslsr.errors import Code, RemoteError, TransportError
from enslsr.runtime.transport import zenoh_config
from tests.runtime.conftest import pairs

HOSTS = Path(__file__).resolve().parents[2] / "deploy" / "hosts"
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")


def test_two_hosts_with_tls_passwords_and_access_control(ensemble, tmp_path):
    ds, folder = ensemble
    slsr = sorted(folder.glob("*.slsr"))[0]
    subprocess.run(
        [HOSTS / "make-certs.sh", "certs", "router-a=127.0.0.1", "router-b=127.0.0.1"],
        cwd=tmp_path,
        check=True,
    )
    shutil.copy(HOSTS / "users.txt.example", tmp_path / "users.txt")
    pa, pt, pb = free_port(), free_port(), free_port()
    client_cfg = str(HOSTS / "client.json5")
    cmds = {
        "router-a": ["router", "--config", HOSTS / "router-a.json5"]
        + ["--listen", f"tcp/127.0.0.1:{pa}", "--listen", f"tls/127.0.0.1:{pt}"],
        "router-b": ["router", "--config", HOSTS / "router-b.json5"]
        + ["--listen", f"tcp/127.0.0.1:{pb}", "--connect", f"tls/127.0.0.1:{pt}"],
        "aggregator": ["aggregator", "--config", client_cfg, "--connect", f"tcp/127.0.0.1:{pa}"],
        "worker": ["worker", "--config", client_cfg, "--connect", f"tcp/127.0.0.1:{pb}"]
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
        with Client(f"tcp/127.0.0.1:{pb}", config_file=client_cfg) as c:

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
            argv = ["plan", "--config", client_cfg, "--connect", f"tcp/127.0.0.1:{pb}", *files]
            assert cli_main([str(a) for a in argv + ["--out", tmp_path / "p.png"]]) == 0
            # access control: nothing outside enslsr/** passes the routers. The positive
            # control first: a put on an allowed key gets through both routers.
            sub = c.session.declare_subscriber("other/topic", zenoh.handlers.FifoChannel(8))
            ok = c.session.declare_subscriber("enslsr/probe", zenoh.handlers.FifoChannel(64))
            cfg = zenoh_config("client", connect=[f"tcp/127.0.0.1:{pa}"])
            cfg.insert_json5("transport/auth/usrpwd/user", json.dumps("enslsr"))
            cfg.insert_json5("transport/auth/usrpwd/password", json.dumps("CHANGE-ME"))
            with zenoh.open(cfg) as other:

                def delivered(marker: bytes):
                    other.put("enslsr/probe", marker)
                    while (sample := ok.handler.try_recv()) is not None:
                        if sample.payload.to_bytes() == marker:
                            return True
                    return False

                assert wait_until(lambda: delivered(b"before"), 20, interval=0.1)
                other.put("other/topic", b"x")  # forbidden, sent between two allowed puts
                assert wait_until(lambda: delivered(b"after"), 20, interval=0.1)
            assert sub.handler.try_recv() is None  # it would have arrived before "after"
        # without the password, no session at all
        with pytest.raises(TransportError) as e:
            Client(f"tcp/127.0.0.1:{pb}")
        assert e.value.code == Code.NO_AGGREGATOR
    finally:
        for name in reversed(list(procs)):
            p = procs[name]
            p.terminate()
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(15)
