"""StopSignal: the handler sets a flag; once the service has stopped, late signals are
ignored instead of killing the exiting process with the default action."""

from __future__ import annotations

import os
import signal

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
