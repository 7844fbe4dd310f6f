"""ident's own worker threads: compiled batch evaluation, filtering, closed-chain solves.

How many threads a pool may use: ``IDENT_THREADS`` when set (``ident fit --workers N`` sets it
in its local worker processes to the cores per worker, so that ``N`` processes do not
oversubscribe the machine), else the CPUs this process may run on (its affinity mask, not
every CPU of the machine).

Pools are shared per process by name and size, created on first use. A process forked from
one that had pools starts with none (a forked child inherits the executor objects but not
their threads: work handed to them would never run).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

#: Environment variable overriding the number of threads.
ENV = "IDENT_THREADS"

_POOLS: dict[tuple[str, int], ThreadPoolExecutor] = {}


def cores() -> int:
    """CPU cores this process may run on (its affinity mask, not every core of the machine)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def count(cap: int | None = None) -> int:
    """Threads ident's pools may use (at most ``cap``).

    Raises
    ------
    ValueError
        ``IDENT_THREADS`` is set but not a whole number ≥ 1.
    """
    value = os.environ.get(ENV, "").strip()
    if value:
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"environment variable {ENV}={value!r}: give a whole number of threads ≥ 1, or unset it")
        n = int(value)
    else:
        n = cores()
    return max(1, min(n, cap) if cap is not None else n)


def pool(name: str, threads: int) -> ThreadPoolExecutor:
    """This process's pool ``name`` of ``threads`` threads (created on first use)."""
    key = (name, threads)
    if key not in _POOLS:
        _POOLS[key] = ThreadPoolExecutor(threads, thread_name_prefix=f"ident-{name}")
    return _POOLS[key]


def _forget_after_fork() -> None:
    _POOLS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)
