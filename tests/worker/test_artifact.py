"""Checksummed weights-only artifacts: round trip, corruption, foreign files, no code run."""

from __future__ import annotations

import hashlib
import io

import pytest
import torch

from enslsr.errors import ArtifactError
from enslsr.worker import artifact

CALLS: list[str] = []


def _mark(what: str) -> str:
    """What a malicious pickle would run; records the call so a test can see it."""
    CALLS.append(what)
    return what


class Payload:
    """An arbitrary Python object: unpickling it calls ``_mark``."""

    def __reduce__(self):
        return (_mark, ("code ran",))


def payload() -> dict:
    return {
        "state_dict": {
            "w": torch.arange(6, dtype=torch.float32).reshape(2, 3),
            "b": torch.tensor([1, 2], dtype=torch.int64),
        },
        "manifest": {
            "member": 3,
            "name": "m03",
            "ratio": 0.25,
            "ok": True,
            "none": None,
            "nested": {"list": [1, 2.5, "x", [3, {"deep": "yes"}]]},
        },
        "history": [{"epoch": 1, "loss": 1.5}, {"epoch": 2, "loss": float("inf")}],
    }


def raw_artifact(body: bytes) -> bytes:
    """An artifact file around ``body`` with a correct header and checksum."""
    return artifact.MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body


def assert_same(got, want) -> None:
    if isinstance(want, torch.Tensor):
        assert isinstance(got, torch.Tensor) and got.dtype == want.dtype
        assert torch.equal(got, want)
    elif isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want)
        for k in want:
            assert_same(got[k], want[k])
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            assert_same(g, w)
    else:
        assert type(got) is type(want) and got == want


@pytest.fixture
def written(tmp_path):
    return artifact.write(tmp_path / "sub" / "a.pt", "mapping", payload())


@pytest.mark.parametrize("kind", artifact.KINDS)
def test_round_trip_keeps_tensors_and_nested_dicts(tmp_path, kind):
    path = artifact.write(tmp_path / f"{kind}.pt", kind, payload())
    data = artifact.read(path, kind)
    assert data.pop("kind") == kind
    assert_same(data, payload())


def test_write_is_atomic_and_starts_with_the_header(written):
    raw = written.read_bytes()
    assert raw.startswith(artifact.MAGIC)
    digest, _, body = raw[len(artifact.MAGIC) :].partition(b"\n")
    assert digest == hashlib.sha256(body).hexdigest().encode()
    assert [p.name for p in written.parent.iterdir()] == ["a.pt"]  # no temp file left


@pytest.mark.parametrize("where", [0.5, 0.99, -1], ids=["middle", "near-end", "last"])
def test_a_flipped_byte_in_the_body_is_corrupt(written, where):
    raw = bytearray(written.read_bytes())
    start = raw.index(b"\n", len(artifact.MAGIC)) + 1
    k = start + int(where * (len(raw) - start)) if where >= 0 else len(raw) - 1
    raw[k] ^= 0x40
    written.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match="corrupt"):
        artifact.read(written, "mapping")


def test_a_changed_checksum_is_corrupt(written):
    raw = bytearray(written.read_bytes())
    k = len(artifact.MAGIC)
    raw[k] = ord("0") if raw[k] != ord("0") else ord("1")
    written.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match="corrupt"):
        artifact.read(written, "mapping")


@pytest.mark.parametrize(
    "keep", [0, 5, 30, 100, -1], ids=["empty", "in-magic", "in-digest", "in-body", "last-byte"]
)
def test_a_truncated_file_is_refused(written, keep):
    raw = written.read_bytes()
    written.write_bytes(raw[:keep] if keep >= 0 else raw[:-1])
    with pytest.raises(ArtifactError, match="bad header|corrupt"):
        artifact.read(written, "mapping")


@pytest.mark.parametrize(
    "content",
    [
        b"hello, world\n",
        b"\x89PNG\r\n\x1a\n" + bytes(64),
    ],
    ids=["text", "png"],
)
def test_a_non_artifact_file_is_refused(tmp_path, content):
    path = tmp_path / "x.pt"
    path.write_bytes(content)
    with pytest.raises(ArtifactError, match="not an ENS-LSR artifact"):
        artifact.read(path, "mapping")


def test_a_plain_torch_save_file_is_refused(tmp_path):
    path = tmp_path / "plain.pt"
    torch.save({"kind": "mapping", "state_dict": {}}, path)
    with pytest.raises(ArtifactError, match="not an ENS-LSR artifact"):
        artifact.read(path, "mapping")


def test_a_missing_file_is_an_artifact_error(tmp_path):
    with pytest.raises(ArtifactError, match="cannot read"):
        artifact.read(tmp_path / "missing.pt", "mapping")


@pytest.mark.parametrize(
    "wrote, asked", [("mapping", "slsr"), ("checkpoint", "mapping"), ("slsr", "checkpoint")]
)
def test_wrong_kind_is_refused(tmp_path, wrote, asked):
    path = artifact.write(tmp_path / "a.pt", wrote, payload())
    with pytest.raises(ArtifactError, match=f"'{wrote}' artifact, expected '{asked}'"):
        artifact.read(path, asked)


def test_unknown_kind_is_refused_on_write(tmp_path):
    with pytest.raises(ArtifactError, match="'weights'"):
        artifact.write(tmp_path / "a.pt", "weights", payload())
    assert not list(tmp_path.iterdir())


def test_a_payload_that_is_not_a_dict_is_refused(tmp_path):
    buf = io.BytesIO()
    torch.save([1, 2, 3], buf)
    path = tmp_path / "list.pt"
    path.write_bytes(raw_artifact(buf.getvalue()))
    with pytest.raises(ArtifactError, match="'list' artifact"):
        artifact.read(path, "mapping")


def test_a_pickled_python_object_is_refused_without_running_code(tmp_path):
    buf = io.BytesIO()
    torch.save({"kind": "mapping", "manifest": {"x": Payload()}, "state_dict": {}}, buf)
    body = buf.getvalue()
    # the crafted body really does run code when loaded the unsafe way
    CALLS.clear()
    unsafe = torch.load(io.BytesIO(body), weights_only=False)
    assert unsafe["manifest"]["x"] == "code ran" and CALLS == ["code ran"]
    CALLS.clear()
    path = tmp_path / "evil.pt"
    path.write_bytes(raw_artifact(body))  # checksum correct: only the loader can stop it
    with pytest.raises(ArtifactError, match="could not be loaded safely"):
        artifact.read(path, "mapping")
    assert CALLS == []
