"""SIGINT and SIGTERM while a ``ccslam`` command runs (:class:`Signals`, used by :mod:`ccslam.cli`).

The command ends with exit code 130 (SIGINT) or 143 (SIGTERM) and one line, having removed
what it made: the signal is raised in its main thread as :class:`KeyboardInterrupt` (or
:class:`Terminated`), so every ``with`` block and ``finally`` runs. Should that cleanup hang,
a watchdog exits after :data:`CLEANUP_SECONDS`, removing the command's scratch folders
(named by :func:`scratch_prefix`) on its way out.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every ``with`` and ``finally`` cleans up."""


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux ``/proc``; none where there is no ``/proc``)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        kids = children.get(todo.pop(), [])
        found += kids
        todo += kids
    return found


#: how long the cleanup after a signal may take before the process exits without it
CLEANUP_SECONDS = 30.0

#: where mrjob's task wrapper script keeps its lock file, ``wrapper.lock.JOB_KEY`` (fixed)
WRAPPER_LOCKS = Path("/tmp")


def scratch_prefix() -> str:
    """The name of this process's scratch folders in ``TMPDIR`` begins so (its pid in it).

    ``ccslam run`` makes its scratch folder so and keeps mrjob's temporary folders in it
    (``--local-tmp-dir``), so that the watchdog can find all of them without the main
    thread's help.
    """
    return f"ccslam-run-{os.getpid()}-"


def remove_scratch() -> None:
    """Remove this process's scratch folders and the lock files of the mrjob jobs in them.

    The job folders of mrjob in a scratch folder's ``mrjob/`` are named by their job keys.
    """
    for scratch in Path(tempfile.gettempdir()).glob(f"{scratch_prefix()}*"):
        for job in scratch.glob("mrjob/*"):
            with contextlib.suppress(OSError):
                (WRAPPER_LOCKS / f"wrapper.lock.{job.name}").unlink()
        shutil.rmtree(scratch, ignore_errors=True)


def _give_up(said: str, code: int) -> None:
    """Exit now: the cleanup after a signal hung. What is left of the scratch folders is
    removed here; a half-written output folder is removed by the next run that writes it.
    Every process below this one gets SIGTERM, the pool's workers too (they unwind)."""
    for child in _descendants(os.getpid()):
        with contextlib.suppress(OSError):
            os.kill(child, signal.SIGTERM)
    remove_scratch()
    sys.stderr.write(f"{said} (cleanup did not finish in {CLEANUP_SECONDS:g} s)\n")
    sys.stderr.flush()
    os._exit(code)


def _cmdline(pid: int | str) -> bytes | None:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None


class Signals:
    """SIGINT and SIGTERM while a command runs: exit 130 or 143, one line, no traceback.

    The command's process sends SIGTERM to every process below it but its own forks (the
    tasks of mrjob's local runner, the ``hadoop`` client) and unwinds, so that its
    ``with`` blocks remove what the run made. A worker that mrjob's local runner forked
    must not be stopped while it reads from the pool's task queue or writes to its result
    queue (a half-read message, or a lock a dead worker held, hangs the pool's
    ``terminate()``): it ignores SIGINT (its task dies of it and the worker reports that)
    and, on SIGTERM, which the pool's ``terminate()`` sends once it holds the task queue,
    unwinds by ``SystemExit``, so that the result queue's lock is released on the way.
    """

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.stopping = False

    def __enter__(self) -> None:
        self.old = {n: signal.signal(n, self._on_signal) for n in (signal.SIGINT, signal.SIGTERM)}

    def __exit__(self, *exc: object) -> None:
        for n, handler in self.old.items():
            signal.signal(n, handler)

    def _on_signal(self, signum: int, frame: object) -> None:
        if os.getpid() != self.pid:  # a worker that mrjob's local runner forked
            if signum == signal.SIGTERM:
                # unwind, not die on the spot: a worker stopped inside the pool's
                # ``with outqueue._wlock`` (sending a result) would keep that lock held,
                # and ``terminate()`` would wait for it for ever
                signal.signal(signum, signal.SIG_DFL)  # a second one kills at once
                raise SystemExit(128 + signum)
            return
        if self.stopping:  # a second signal: let the first one's cleanup finish
            return
        self.stopping = True
        said, code = ("terminated", 143) if signum == signal.SIGTERM else ("interrupted", 130)
        watchdog = threading.Timer(CLEANUP_SECONDS, _give_up, (said, code))
        watchdog.daemon = True
        watchdog.start()
        me = _cmdline("self")
        for child in _descendants(self.pid):
            if _cmdline(child) != me:
                with contextlib.suppress(OSError):
                    os.kill(child, signal.SIGTERM)
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt
