"""Checksummed, weights-only artifact files for mapping modules and S-LSRs.

Layout: a magic line, the SHA-256 of the payload, then a ``torch.save`` payload made of
tensors, numbers, strings, lists and dicts only, read back with ``weights_only=True`` so a
file can never run code. A changed byte fails the checksum with a clear error.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import torch

from enslsr.errors import ArtifactError
from enslsr.files import write_bytes

MAGIC = b"ENSLSR-ARTIFACT/1\n"
KINDS = ("mapping", "slsr", "checkpoint")


def write(path: str | Path, kind: str, payload: dict) -> Path:
    """Write ``payload`` atomically (temp file + rename) as an artifact of ``kind``."""
    if kind not in KINDS:
        raise ArtifactError(f"unknown artifact kind {kind!r}; expected one of {KINDS}")
    buf = io.BytesIO()
    torch.save({"kind": kind, **payload}, buf)
    body = buf.getvalue()
    # a temporary name of this writer's own: two processes building the same artifact (q4
    # shards) each rename a whole file into place; an interrupted write leaves nothing
    return write_bytes(path, MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)


def read(path: str | Path, kind: str) -> dict:
    """Read an artifact of ``kind``; corrupt, foreign or mismatched files raise ArtifactError."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ArtifactError(f"cannot read artifact {path}: {e.strerror or e}") from e
    if not raw.startswith(MAGIC):
        raise ArtifactError(f"{path} is not an ENS-LSR artifact (bad header)")
    digest, _, body = raw[len(MAGIC) :].partition(b"\n")
    if hashlib.sha256(body).hexdigest().encode() != digest:
        raise ArtifactError(f"{path} is corrupt: its checksum does not match its content")
    try:
        data = torch.load(io.BytesIO(body), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        raise ArtifactError(f"{path} could not be loaded safely: {e}") from e
    if not isinstance(data, dict) or data.get("kind") != kind:
        got = data.get("kind") if isinstance(data, dict) else type(data).__name__
        raise ArtifactError(f"{path} holds a {got!r} artifact, expected {kind!r}")
    return data
