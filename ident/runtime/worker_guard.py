"""Local Dask worker processes never outlive the ``ident`` command that started them.

:func:`ident.estimation.dask_fit.connect` names this module as the workers' Dask preload
(``distributed.worker.preload``) and puts its own process id in :data:`PARENT_ENV`; Dask then
calls :func:`dask_setup` in every worker process it starts (forked or spawned, and every
replacement of a worker that died). There:

* a daemon thread checks every :data:`POLL_S` seconds that the worker's parent is still the
  process it started under (the command, or the forkserver with ``IDENT_DASK_START=forkserver``)
  and that the command still exists, and ends the worker at once (``os._exit``) when not: a command killed with
  SIGKILL (or by the kernel's OOM killer) cannot shut its cluster down, and Dask's own
  parent-alive pipe does not notice, because forked siblings inherit each other's ends of it
  (measured: after ``kill -9`` of ``ident fit --workers 6`` the workers were still running two
  minutes later);
* SIGINT is ignored (Ctrl-C reaches the whole process group; the command shuts its cluster down
  in order) and SIGTERM and SIGHUP end the worker silently, not through the handler a forked
  worker inherits from ``cli.py`` (each worker printed its own traceback). A forked worker is
  set so at once after the fork (a SIGTERM to the process group may come before Dask runs the
  preload), a spawned one by the preload.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from typing import Any

#: Environment variable holding the process id of the command that started the local cluster.
PARENT_ENV = "IDENT_CLUSTER_PARENT"
#: Seconds between two checks that the parent is alive: a worker ends within about this long
#: (plus the longest call that holds the GIL) after its command was killed.
POLL_S = 0.25
#: Exit status of a worker that ended because its command was gone.
ORPHANED = 3


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        return True
    return True


def _watch(parent: int, command: int) -> None:
    """End the worker once its parent process changes or the command is gone. The parent is the
    command for forked and spawned workers, the forkserver under ``forkserver`` starts."""
    while os.getppid() == parent and _alive(command):
        time.sleep(POLL_S)
    os._exit(ORPHANED)


def _worker_signals() -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)


def dask_setup(worker: Any) -> None:  # noqa: ARG001 - Dask's preload interface
    """Dask preload hook, run in each local worker process as it starts (module docstring)."""
    value = os.environ.get(PARENT_ENV, "")
    if not value.isdigit():
        return
    _worker_signals()
    threading.Thread(target=_watch, args=(os.getppid(), int(value)), name="ident-parent-watch", daemon=True).start()


#: Signals that end a command (``cli.py``): blocked in the forking thread while a worker is forked.
_ENDING = {signal.SIGTERM, signal.SIGHUP, signal.SIGINT}
_masks = threading.local()


def _before_fork() -> None:
    """A local cluster's nanny forks a worker (it has set the workers' environment here): block the
    ending signals, so that the child handles none with the parent's handler before its own are set."""
    if os.environ.get(PARENT_ENV) == str(os.getpid()):
        _masks.saved = signal.pthread_sigmask(signal.SIG_BLOCK, _ENDING)


def _after_fork_in_parent() -> None:
    saved = getattr(_masks, "saved", None)
    if saved is not None:
        _masks.saved = None
        signal.pthread_sigmask(signal.SIG_SETMASK, saved)


def _after_fork_in_child() -> None:
    saved = getattr(_masks, "saved", None)
    if saved is not None:  # a worker: its own handlers first, then whatever signal came meanwhile
        _masks.saved = None
        _worker_signals()
        signal.pthread_sigmask(signal.SIG_SETMASK, saved)


if hasattr(os, "register_at_fork") and hasattr(signal, "pthread_sigmask"):
    os.register_at_fork(before=_before_fork, after_in_parent=_after_fork_in_parent, after_in_child=_after_fork_in_child)
