"""Child processes that do not outlive the process that started them.

``die_with_parent`` runs in a child (a ``preexec_fn`` before exec, or a worker pool's
initializer): Linux delivers SIGTERM to it when its parent dies, however the parent
dies, SIGKILL included. Elsewhere it does nothing (the parents' own handlers remain).
"""

from __future__ import annotations

import atexit
import ctypes
import ctypes.util
import os
import shutil
import signal
import sys
import tempfile
from pathlib import Path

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
    Ctrl-C prints one line, not a traceback per worker. Its SIGTERM (the pool's
    ``terminate``, or its parent's death) removes its :func:`scratch` folder and ends
    it: an abandoned worker leaves nothing in the system's temporary directory."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _end_on_term)


_scratch: list[Path] = []  # this process's scratch folder, once made


def scratch() -> Path:
    """This process's own temporary folder (made on first use, removed at its exit, and
    by a pool worker's SIGTERM): what a worker writes there cannot outlive it."""
    if not _scratch:
        # no SIGTERM between the folder's creation and its note: it would be left behind
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        try:
            _scratch.append(Path(tempfile.mkdtemp(prefix="ail-worker-")))
            atexit.register(shutil.rmtree, _scratch[0], ignore_errors=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    return _scratch[0]


def _end_on_term(signum: int, frame: object) -> None:
    """The abandoned work is dropped at once (os._exit: no unwinding that a second
    signal could cut short), its folder first."""
    for folder in _scratch:
        shutil.rmtree(folder, ignore_errors=True)
    os._exit(128 + signum)
