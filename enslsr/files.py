"""Files written whole or not at all: every cache a rerun trusts goes through here.

A file is written under a temporary name of its writer's own (``NAME.PID.TID.tmp``: two
processes building the same file each rename a whole one into place), flushed to disk and
renamed over ``NAME``. An exception (Ctrl-C included) removes the temporary file; one left
by a killed writer is removed by the next write into the same folder, once its PID is gone.
"""

from __future__ import annotations

import os
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TEMP = re.compile(r"^.+?\.(\d+)(?:\.\d+)?\.tmp$")  # NAME.PID.TID.tmp (or NAME.PID.tmp)


def temp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def sweep_temps(folder: str | Path) -> list[Path]:
    """Remove the temporary files that writers now gone left in ``folder``; returns them."""
    gone = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return gone
    for p in entries:
        m = TEMP.match(p.name)
        if m and not _alive(int(m.group(1))):
            try:
                p.unlink()
                gone.append(p)
            except OSError:
                pass  # a read-only folder keeps it; nothing reads temporary files
    return gone


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path to write ``path``'s new content to; on a clean exit it is flushed
    and renamed over ``path``, on any exception removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_temps(path.parent)
    tmp = temp_name(path)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    with replacing(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    with replacing(path) as tmp:
        tmp.write_text(text)
    return Path(path)
