"""Temporary changes to this process's environment (e.g. what child processes inherit)."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager


@contextmanager
def environ(values: Mapping[str, str] | None = None, restore: Iterable[str] = ()) -> Iterator[None]:
    """Set ``values`` in the environment; on exit put them, and the variables named in ``restore``
    (which something else may set meanwhile), back as they were (unset if they were unset)."""
    values = dict(values or {})
    saved = {name: os.environ.get(name) for name in {*values, *restore}}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
