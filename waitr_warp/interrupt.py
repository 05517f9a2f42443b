"""Ctrl-C (SIGINT) during a study: the study process alone handles it, its worker processes stay quiet.

A terminal sends SIGINT to every process of the foreground group, so each spawned worker would print
its own KeyboardInterrupt traceback. Workers are started with SIGINT ignored instead: a signal ignored
at ``exec`` stays ignored, and Python then installs no KeyboardInterrupt handler, so a worker ignores
Ctrl-C from its first instruction (its imports included). The study process gets the
KeyboardInterrupt, ends its workers (they also end when it is gone) and prints one line.
"""

from __future__ import annotations

import signal
import threading


class children_ignore_sigint:
    """Context manager: processes started meanwhile ignore SIGINT (this process's handler is back on exit).

    Only in the main thread (signal handlers can be set there only); elsewhere it does nothing."""

    def __enter__(self):
        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


def ignore_sigint() -> None:
    """In a worker process: ignore SIGINT (the parent study handles Ctrl-C)."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass
