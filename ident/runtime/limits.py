"""Bounds of the options by what the machine and the data allow, checked before anything is allocated.

One place knows the machine (:func:`available_memory`, :func:`ident.runtime.threads.cores`) and how large the big
allocations of a command are; every option that sizes one is checked here, so that a request
the machine cannot meet ends with one line saying what, how much, the limit and what to use
instead, rather than with a ``MemoryError``, the kernel's OOM killer or a hang:

* **memory** (:func:`require_memory`): an allocation may take at most :data:`MEMORY_SHARE` of
  the memory available to this process (the smallest of the system's available memory, the
  address-space limit ``ulimit -v`` leaves and the cgroup's memory limit): working copies,
  other arrays and other processes need the rest;
* **data** bounds: a resampling rate far above the log's own (:func:`check_resampling`), a
  min-speed guard longer than the log (:func:`check_guard`), multisine harmonics above the
  Nyquist frequency (:func:`ident.motion.trajectory.check_nyquist`), bootstrap draws beyond any use
  (:func:`check_draws`);
* **processes** (:func:`local_workers`): local worker processes are at most one per core, per
  task and per :data:`WORKER_BYTES` of available memory; more are clamped with a
  :class:`LimitWarning` (the result does not depend on their number).
"""

from __future__ import annotations

import math
import resource
import warnings
from pathlib import Path

from ident.errors import IdentWarning
from ident.runtime.threads import cores

#: Share of the available memory one allocation may take.
MEMORY_SHARE = 0.5
#: A fit's resampling rate may be at most this many times the log's own median rate: above it
#: the interpolated samples between two logged ones carry nothing new, and time and memory grow
#: with the rate.
MAX_UPSAMPLING = 10.0
#: Most bootstrap draws: the Monte-Carlo relative error of a σ from ``B`` draws is about
#: ``1/sqrt(2B)`` (0.22 % here), far below the σ's own uncertainty; more draws only take time
#: (the draws are made on one core, each costing more the more parameters a fit has).
MAX_DRAWS = 100_000
#: Memory counted per local Dask worker process (:func:`local_workers`): a forked worker of the
#: 2-DOF model held 89 MB resident in the middle of a fit (interpreter, numpy, scipy, casadi, dask,
#: the model; ``ps``), a larger model and the rows a worker keeps for second passes take more.
WORKER_BYTES = 400 * 2**20
#: Most starts of ``ident design``: each is an IPOPT solve of seconds to minutes.
MAX_STARTS = 1000
_CGROUP = Path("/sys/fs/cgroup")


class LimitError(ValueError):
    """An option asks for more than the machine or the data allow (one line: what, the limit, what to use)."""


class LimitWarning(IdentWarning):
    """An option was lowered to what the machine allows (the result is the same)."""


def available_memory() -> int:
    """Bytes this process may still allocate: the smallest of the system's available memory, what
    the address-space limit (``ulimit -v``) leaves and what the cgroup v2 limit leaves."""
    import psutil

    memory = psutil.virtual_memory().available
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        memory = min(memory, max(0, soft - psutil.Process().memory_info().vms))
    try:
        limit = (_CGROUP / "memory.max").read_text().strip()
        if limit != "max":
            memory = min(memory, max(0, int(limit) - int((_CGROUP / "memory.current").read_text())))
    except (OSError, ValueError):
        pass
    return int(memory)


def gigabytes(nbytes: float) -> str:
    """``nbytes`` as a short human-readable size (``'14.9 GB'``, ``'512 MB'``, ``'1.2 TB'``; binary units)."""
    for unit, size in (("TB", 2**40), ("GB", 2**30)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes / 2**20:.3g} MB"


def number(value: float) -> str:
    """An option's value as the user would type it: whole numbers in full, others in ``%g``."""
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e15 else f"{value:g}"


def require_memory(option: str, value: float, nbytes_per_unit: float, what: str, fixed: float = 0.0) -> None:
    """Refuse ``option value`` if ``fixed + value · nbytes_per_unit`` bytes exceed the share of
    the available memory one allocation may take.

    Parameters
    ----------
    option
        The option, as the user typed it (``"--samples"``).
    value
        Its value; the allocation grows linearly with it.
    nbytes_per_unit
        Bytes per unit of ``value``.
    what
        What is allocated (``"the stacked regressor"``).
    fixed
        Bytes that do not depend on ``value``.

    Raises
    ------
    LimitError
        The allocation does not fit; the message gives the largest value that does.
    """
    need = fixed + value * nbytes_per_unit
    memory = available_memory()
    allowed = MEMORY_SHARE * memory
    if need > allowed:
        most = max(0, math.floor((allowed - fixed) / nbytes_per_unit)) if nbytes_per_unit > 0 else 0
        raise LimitError(f"{option} {number(value)} needs about {gigabytes(need)} for {what}; this process has "
                         f"{gigabytes(memory)} of memory available (at most {MEMORY_SHARE:.0%} for one allocation): "
                         f"use at most {option} {most}")


def check_resampling(source: str, rate_hz: float, log_rate_hz: float) -> None:
    """Refuse a resampling rate above :data:`MAX_UPSAMPLING` times the log's own rate.

    Raises
    ------
    LimitError
        ``rate_hz`` is too high for this log.
    """
    if rate_hz > MAX_UPSAMPLING * log_rate_hz:
        raise LimitError(f"--rate {number(rate_hz)}: {source} is sampled at {log_rate_hz:g} Hz; resampling at more than "
                         f"{MAX_UPSAMPLING:g} times that adds no information: use at most --rate "
                         f"{MAX_UPSAMPLING * log_rate_hz:g} (default: the log's own rate)")


def check_guard(source: str, guard: float, guard_samples: int, samples: int, rate_hz: float) -> None:
    """Refuse a min-speed guard (``guard`` cut-off periods, ``guard_samples`` on each side of a
    slow row) longer than the log (``samples`` at ``rate_hz``): one slow row would exclude the
    joint's every row.

    Raises
    ------
    LimitError
        The guard is longer than the log; the message gives the longest one that is not.
    """
    if guard_samples >= samples:
        most = guard * (samples - 1) / guard_samples
        raise LimitError(f"--min-speed-guard {number(guard)}: {guard_samples / rate_hz:.3g} s on each side of a slow row is "
                         f"longer than {source} ({(samples - 1) / rate_hz:.3g} s): one slow row would exclude all of the "
                         f"joint's rows; use at most --min-speed-guard {most:.3g}")


def check_harmonics(harmonics: int, samples: int, dof: int) -> None:
    """Refuse multisine ``harmonics`` whose evaluation over ``samples`` (four ``samples ×
    harmonics`` arrays, and the ``dof × harmonics`` coefficients) does not fit memory; the
    Nyquist bound is :func:`ident.motion.trajectory.check_nyquist`'s.

    Raises
    ------
    LimitError
        Too many harmonics for the memory.
    """
    require_memory("--harmonics", harmonics, 8 * (4 * samples + 2 * dof), f"a multisine evaluated at {samples} samples")


def check_draws(draws: int) -> None:
    """Refuse more than :data:`MAX_DRAWS` bootstrap draws.

    Raises
    ------
    LimitError
        ``draws`` > :data:`MAX_DRAWS`.
    """
    if draws > MAX_DRAWS:
        raise LimitError(f"--draws {draws}: at most {MAX_DRAWS} bootstrap draws (their Monte-Carlo error on a σ is "
                         f"then {100 / math.sqrt(2 * MAX_DRAWS):.2g} %, more draws only take longer; 200 is the default)")


def check_starts(starts: int) -> None:
    """Refuse more than :data:`MAX_STARTS` design starts.

    Raises
    ------
    LimitError
        ``starts`` > :data:`MAX_STARTS`.
    """
    if starts > MAX_STARTS:
        raise LimitError(f"--starts {starts}: at most {MAX_STARTS} starts (each is an IPOPT solve of seconds to "
                         "minutes; a few seeded starts usually find the best design)")


def local_workers(option: str, requested: int, tasks: int, what: str = "logs") -> int:
    """The number of local worker processes to start for ``requested``: at most one per core, per
    task (``tasks`` ``what``: logs, fleet rows, design starts) and per :data:`WORKER_BYTES` of
    available memory, with a :class:`LimitWarning` when it is lowered.

    Raises
    ------
    LimitError
        ``requested`` < 1, or not even one worker fits in memory.
    """
    if requested < 1:
        raise LimitError(f"{option} {requested}: need at least 1 worker process")
    memory = available_memory()
    by_memory = int(MEMORY_SHARE * memory // WORKER_BYTES)
    if by_memory < 1:
        raise LimitError(f"{option} {requested}: a worker process needs about {gigabytes(WORKER_BYTES)}, this process has "
                         f"{gigabytes(memory)} of memory available; run without {option}")
    bounds = {"cores": cores(), "tasks": max(1, tasks), "memory": by_memory}
    chosen = min(requested, *bounds.values())
    if chosen < requested:
        why = {"cores": f"{bounds['cores']} CPU cores", "tasks": f"{bounds['tasks']} {what}",
               "memory": f"{gigabytes(memory)} of memory available (about {gigabytes(WORKER_BYTES)} per worker)"}
        reason = "; ".join(why[k] for k, v in bounds.items() if v == chosen)
        warnings.warn(f"{option} {requested}: starting {chosen} worker process(es) ({reason}); the result is the same",
                      LimitWarning, stacklevel=2)
    return chosen
