"""Files written whole or not at all: every cache a rerun trusts goes through here.

A file is written under a temporary name of its writer's own (``NAME.PID.TID.tmp``: two
processes building the same file each rename a whole one into place), flushed to disk and
renamed over ``NAME``. An exception (Ctrl-C included) removes the temporary file; one left
by a killed writer is removed by a later write into the same folder, once no process of
that PID runs here and the file has not changed for :data:`STALE_S` (a writer in another
PID namespace or on another host sharing the folder may carry a PID that is free here).
"""

from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TEMP = re.compile(r"^.+?\.(\d+)\.\d+\.tmp$")  # NAME.PID.TID.tmp
STALE_S = 15 * 60.0  # a temporary file unchanged this long, of a PID not running, is left over


def temp_name(path: Path) -> Path:
    return path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


def _alive(pid: int) -> bool:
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
    now = time.time()
    for p in entries:
        m = TEMP.match(p.name)
        if not m or _alive(int(m.group(1))):
            continue
        try:
            if now - p.stat().st_mtime < STALE_S:
                continue
            p.unlink()
            gone.append(p)
        except OSError:
            pass  # gone meanwhile, or a read-only folder: nothing reads temporary files
    return gone


def writable_folder(folder: Path) -> Path:
    """Create ``folder`` if need be and check that files can be written into it (an OSError
    naming it otherwise), before the work whose results go there."""
    folder.mkdir(parents=True, exist_ok=True)
    probe = temp_name(folder / ".write-check")
    try:
        probe.write_bytes(b"")
    finally:
        probe.unlink(missing_ok=True)
    return folder


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` itself (another holder: wait), so two processes
    rewriting one folder's files do it one after the other, not interleaved. The lock is
    the kernel's on the open folder: no lock file, and none left behind."""
    import fcntl

    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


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
