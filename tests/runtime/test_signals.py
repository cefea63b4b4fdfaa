"""StopSignal: the handler sets a flag; once the service has stopped, late signals are
ignored instead of killing the exiting process with the default action."""

from __future__ import annotations

import os
import signal
import time

import pytest

from enslsr.runtime.signals import StopSignal


def test_signals_set_the_flag_while_serving_and_are_ignored_after():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with StopSignal() as stop:
            assert not stop.is_set()
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGINT)
            assert stop.is_set()
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGINT)  # ignored: no KeyboardInterrupt here
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


@pytest.mark.parametrize("after_s", [0.3, 1.0, 2.5])
def test_ctrl_c_while_a_worker_starts_ends_it_without_a_traceback(ensemble, cluster, after_s):
    """SIGINT during imports and loading (before the service's own handler), or after it:
    the process ends with one line or a clean stop, never a traceback."""
    _, folder = ensemble
    path = sorted(folder.glob("*.slsr"))[0]
    proc = cluster.start("early", ["worker", "--slsr", str(path), "--connect", cluster.endpoint])
    time.sleep(after_s)  # when the signal lands, not how long anything takes
    proc.send(signal.SIGINT)
    rc = proc.wait(60)
    cluster.procs.pop("early")
    log = cluster.log("early")
    # 130, or death by SIGINT: Python ends so when a KeyboardInterrupt reached its top
    # level during start-up, which is how a shell should see an interrupted command
    assert rc in (0, 130, -signal.SIGINT) and "Traceback" not in log, (rc, log)
    assert rc == 0 or "interrupted" in log
