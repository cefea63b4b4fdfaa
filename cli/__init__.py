"""The ``enslsr`` command line: thin commands over the project's library, by group.

Nothing imports this package: it sits on top of the import graph. Every command turns a
project error into one line on stderr and exit status 2; a configuration error names the
command's flag for the bad setting.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from enslsr.errors import ConfigError, EnslsrError


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("enslsr")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    from enslsr.cli import bench, data, demo, deploy, execute, planning, services

    p = argparse.ArgumentParser(
        prog="enslsr", description="ENS-LSR visual action planning over Eclipse Zenoh"
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True)
    for group in (data, planning, execute, services, deploy, bench, demo):
        group.register(sub)
    return p


def _os_message(e: OSError) -> str:
    """One line for a file-system error, naming the path."""
    name = e.filename if e.filename is not None else "a path"
    if isinstance(e, FileExistsError):
        return f"cannot create the folder {name}: a file of that name exists"
    if isinstance(e, IsADirectoryError):
        return f"{name} is a folder; name a file"
    if isinstance(e, NotADirectoryError):
        return f"cannot use {name}: part of the path is a file, not a folder"
    return f"cannot use {name}: {e.strerror or e}"


def _message(args, e: EnslsrError) -> str:
    text = " ".join(str(e).split())  # one line, whatever the library put in
    field = getattr(e, "field", None) if isinstance(e, ConfigError) else None
    if field and hasattr(args, field):  # the library names the setting, we name its flag
        flag = f"--{field.replace('_', '-')}"
        return flag + text[len(field) :] if text.startswith(field + " ") else f"{flag}: {text}"
    return text


def _check_seeds(args) -> None:
    """Every seed option, checked before the command starts any work (each named)."""
    from enslsr.seeding import check_seed

    for name in ("seed", "holdout_seed"):
        if getattr(args, name, None) is not None:
            check_seed(getattr(args, name), name)


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP, raised in the main thread so every ``with`` and ``finally`` on the
    way out runs: a benchmark's deployment is brought down, the demo's trainers stopped."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _interrupt(signum: int, frame) -> None:
    """Raise :class:`Interrupted`, except inside an import: an exception raised while a C
    extension initialises (torch's, through pybind11) aborts the process. There the signal
    is sent again 50 ms later, until the import is done."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            threading.Timer(0.05, os.kill, (os.getpid(), signum)).start()
            return
        frame = frame.f_back
    raise Interrupted(signum)


def _install_interrupts() -> dict:
    """SIGINT, SIGTERM and SIGHUP (a closed terminal; not under ``nohup``) raise
    :class:`Interrupted` until a service installs its own stop handler (their default
    action would end the process at once and leave what it started running); the handlers
    before, to put back. A process started for its parent's lifetime (a demo's service or
    trainer, a benchmark's) also stops when that parent exits."""
    if threading.current_thread() is not threading.main_thread():  # only there, in Python
        return {}
    from enslsr.runtime.signals import inherit_parent_death, stop_signals

    before = {sig: signal.signal(sig, _interrupt) for sig in stop_signals()}
    inherit_parent_death()
    return before


def main(argv: list[str] | None = None) -> int:
    before = _install_interrupts()
    try:
        return _run(argv)
    finally:
        for sig, handler in before.items():
            if signal.getsignal(sig) is _interrupt:  # a service's own handler stays
                signal.signal(sig, handler)


def _run(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt as e:  # Ctrl-C while the command's modules load
        print("enslsr: interrupted", file=sys.stderr)
        return 128 + getattr(e, "signum", signal.SIGINT)
    try:
        _check_seeds(args)
        return args.fn(args)
    except KeyboardInterrupt as e:  # any command, or a service before its own handler
        print(f"enslsr {args.command}: interrupted", file=sys.stderr)
        return 128 + getattr(e, "signum", signal.SIGINT)
    except EnslsrError as e:
        print(f"enslsr {args.command}: error: {_message(args, e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # whoever read the output stopped reading: nothing to say
        return 1
    except OSError as e:  # a path the command cannot read or write
        print(f"enslsr {args.command}: error: {_os_message(e)}", file=sys.stderr)
        return 2
