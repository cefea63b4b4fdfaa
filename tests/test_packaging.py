"""The installed package claims one top-level name, ``enslsr``, and carries its configs."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_installs_everything_under_enslsr(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation"]
        + ["--disable-pip-version-check", "-w", str(tmp_path), str(ROOT)],
        check=True,
        capture_output=True,
    )
    [wheel] = tmp_path.glob("enslsr-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"enslsr"}, tops
    for sub in ("tasks", "worker", "aggregator", "client", "deploy", "wire", "runtime", "cli"):
        assert f"enslsr/{sub}/__init__.py" in names, sub
    assert "enslsr/deploy/hosts/router-a.json5" in names  # configs travel with the library
    assert "enslsr/deploy/local/router.json5" in names
    info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
    assert f"{info}/licenses/LICENSE" in names  # the license text travels too
    meta = zipfile.ZipFile(wheel).read(f"{info}/METADATA").decode()
    assert "License-Expression: Apache-2.0" in meta


def test_the_package_imports_from_outside_the_checkout(tmp_path):
    """The folders resolve as enslsr.<folder> wherever the interpreter starts."""
    code = "import enslsr.cli, enslsr.tasks, enslsr.deploy.deployment; print('ok')"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "ok"
