"""Child processes that do not outlive the process that started them.

``die_with_parent`` runs in a child (a ``preexec_fn`` before exec, or a worker pool's
initializer): Linux delivers SIGTERM to it when its parent dies, however the parent
dies, SIGKILL included. Elsewhere it does nothing (the parents' own handlers remain).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import signal
import sys

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent() -> None:
    """Ask the kernel for SIGTERM when this process's parent exits (Linux only)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def worker_of_parent() -> None:
    """A pool worker's start: it dies with its parent and leaves a terminal's Ctrl-C
    (sent to the whole process group) to the parent, which stops the pool; so one
    Ctrl-C prints one line, not a traceback per worker."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
