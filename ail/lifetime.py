"""Child processes that do not outlive the process that started them.

``die_with_parent`` runs in a child (a ``preexec_fn`` before exec, or a worker pool's
initializer): Linux delivers SIGTERM to it when its parent dies, however the parent
dies, SIGKILL included. Elsewhere it does nothing (the parents' own handlers remain).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import ctypes.util
import functools
import os
import select
import shutil
import signal
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


@functools.cache
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)


def die_with_parent() -> None:
    """Ask the kernel for SIGTERM when this process's parent exits (Linux only). Call
    :func:`ready_to_die_with_parent` in the parent first when this is a ``preexec_fn``:
    finding libc may start ``ldconfig``, which a forked child of a threaded parent must
    not do; then the child only calls ``prctl``."""
    if not sys.platform.startswith("linux"):
        return
    _libc().prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def ready_to_die_with_parent() -> None:
    """Load libc in this (parent) process, for the ``preexec_fn`` of its children."""
    if sys.platform.startswith("linux"):
        _libc()


def worker_of_parent(
    root: str | None = None, owner: int | None = None, owner_tmp: str | None = None
) -> None:
    """A pool worker's start: it dies with its parent, and with ``owner`` (the process
    it works for, when a fork server is its parent: :func:`die_with`, which then also
    removes ``owner_tmp``, the owner's multiprocessing folder, where the fork server's
    socket is), and leaves a
    terminal's Ctrl-C (sent to the whole process group) to the parent, which stops the
    pool; so one Ctrl-C prints one line, not a traceback per worker. Its SIGTERM (the
    pool's ``terminate``, or its parent's death) removes its :func:`scratch` folder and
    ends it: an abandoned worker leaves nothing in the system's temporary directory.
    With ``root`` (the pool's folder, which its parent removes), the scratch folder is
    made there: one SIGKILLed is removed with it."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _end_on_term)
    # a stopped worker whose owner died is orphaned with its group: SIGHUP, then SIGCONT
    signal.signal(signal.SIGHUP, _end_on_term)
    _root[:] = [Path(root)] if root is not None else []
    if owner is not None and owner != os.getppid():
        die_with(owner, Path(owner_tmp) if owner_tmp is not None else None)


def die_with(pid: int, leftover: Path | None = None) -> None:
    """End this process as its SIGTERM would when process ``pid`` ends, removing
    ``leftover`` first: for a worker forked by a fork server, whose parent, the server,
    outlives a SIGKILLed owner for as long as any of its workers runs (each holds the
    server's "alive" pipe open). A thread waits on the process's pidfd (Linux 5.3+);
    where there is none (an older kernel, a seccomp profile that refuses the call,
    another system) it looks once a second."""
    pidfd_open = getattr(os, "pidfd_open", None)

    def end() -> None:
        if leftover is not None:
            shutil.rmtree(leftover, ignore_errors=True)
        _end_on_term(signal.SIGTERM, None)

    try:
        fd = pidfd_open(pid) if pidfd_open is not None else None
    except ProcessLookupError:  # gone before this worker started
        end()
        return
    except OSError:  # ENOSYS, EPERM: no pidfd here
        fd = None

    def watch() -> None:
        if fd is not None:
            select.select([fd], [], [])  # readable once the process has ended
        else:
            while _alive(pid):
                time.sleep(DIE_WITH_POLL_S)
        end()

    threading.Thread(target=watch, name=f"die-with-{pid}", daemon=True).start()


DIE_WITH_POLL_S = 1.0  # without a pidfd, how often a worker looks for the process it serves


_scratch: list[Path] = []  # this process's scratch folder, once made
_root: list[Path] = []  # where it is made (a pool's folder), else the system's


def scratch() -> Path:
    """This process's own temporary folder (made on first use, removed at its exit, and
    by a pool worker's SIGTERM): what a worker writes there cannot outlive it."""
    if not _scratch:
        # no SIGTERM between the folder's creation and its note: it would be left behind
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        try:
            where = str(_root[0]) if _root else None
            _scratch.append(Path(tempfile.mkdtemp(prefix="ail-worker-", dir=where)))
            atexit.register(shutil.rmtree, _scratch[0], ignore_errors=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    return _scratch[0]


def owned_tempdir(kind: str) -> tempfile.TemporaryDirectory[str]:
    """A temporary folder named after this process (``ail-<kind>-<pid>-*``), removed by
    ``cleanup``; first, such folders of this user whose process is gone (SIGKILLed before
    its cleanup: ``ail run --secure``'s passwords) are removed."""
    mine = os.getuid()
    for old in Path(tempfile.gettempdir()).glob(f"ail-{kind}-*-*"):
        pid = old.name.split("-")[2]
        with contextlib.suppress(OSError, ValueError):
            st = old.lstat()  # a symlink planted there is left alone
            if st.st_uid == mine and stat.S_ISDIR(st.st_mode) and not _alive(int(pid)):
                shutil.rmtree(old, ignore_errors=True)
    return tempfile.TemporaryDirectory(prefix=f"ail-{kind}-{os.getpid()}-")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _end_on_term(signum: int, frame: object) -> None:
    """The abandoned work is dropped at once (os._exit: no unwinding that a second
    signal could cut short), its folder first."""
    for folder in _scratch:
        shutil.rmtree(folder, ignore_errors=True)
    for root in _root:  # the pool's folder, once its last worker is gone (a dead parent's)
        with contextlib.suppress(OSError):
            root.rmdir()
    os._exit(128 + signum)


class Terminated(Exception):  # noqa: N818 (a signal, not an error)
    """A signal (SIGTERM, SIGHUP, ...), turned into an exception so that ``finally``
    blocks run: a results folder says ``interrupted``, a session is closed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.exit_code = 128 + signum


def raise_on_signals(*signals: signal.Signals, once: bool = False) -> None:
    """From now on each of ``signals`` raises :class:`Terminated` in the main thread;
    ``once``: the first one also sets them all to be ignored (a process stopping its
    children must not have that stop cut short by a second signal)."""

    def handler(signum: int, frame: object) -> None:
        if once:
            for sig in signals:
                signal.signal(sig, signal.SIG_IGN)
        raise Terminated(signum)

    for sig in signals:
        signal.signal(sig, handler)


@contextlib.contextmanager
def raising_on_signals(*signals: signal.Signals, once: bool = False) -> Iterator[None]:
    """:func:`raise_on_signals` for a block, the caller's handlers back after it (a
    caller on another thread than the main one, which cannot set handlers, gets none)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {sig: signal.getsignal(sig) for sig in signals}
    raise_on_signals(*signals, once=once)
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def signals_deferred(*signals: signal.Signals) -> Iterator[None]:
    """A block no signal of ``signals`` cuts short (the final summary a first signal left
    to write): one that comes is noted and, once the block is done, handled as the
    handler before it would have (``Terminated`` under :func:`raise_on_signals`). Only
    the main thread sets handlers: elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    before = {sig: signal.getsignal(sig) for sig in signals}
    for sig in signals:
        signal.signal(sig, lambda signum, frame: came.append(signum))
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
        if came and callable(handler := before[signal.Signals(came[0])]):
            handler(came[0], None)


@contextlib.contextmanager
def signals_ignored(*signals: signal.Signals) -> Iterator[None]:
    """A block in which ``signals`` are ignored: a process started in it inherits that
    across its exec, and Python then installs no handler of its own for SIGINT, so a
    terminal's Ctrl-C cannot cut its start short with a traceback (the fork server's
    import of the project). One that comes in the block itself is lost: keep it short.
    Only the main thread sets handlers: elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {sig: signal.signal(sig, signal.SIG_IGN) for sig in signals}
    try:
        yield
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


class WorkerLostError(RuntimeError):
    """A worker process of ``--jobs`` died before its run was done."""
