"""Progress bars on stderr (tqdm): shown on a terminal, silent otherwise or when quiet.

``with quiet(): ...`` turns every bar off inside the block (the CLI's ``--quiet``).
"""
from __future__ import annotations

import contextlib
import contextvars
import sys

from tqdm import tqdm

_QUIET = contextvars.ContextVar("mkrobot_quiet", default=False)


@contextlib.contextmanager
def quiet(enabled: bool = True):
    """Silence progress bars inside the block when ``enabled``."""
    token = _QUIET.set(enabled or _QUIET.get())
    try:
        yield
    finally:
        _QUIET.reset(token)


def is_quiet() -> bool:
    """Whether progress is off: inside :func:`quiet`, or stderr is not a terminal."""
    return _QUIET.get() or not sys.stderr.isatty()


def bar(iterable=None, *, total: int | None = None, desc: str = "", unit: str = "it"):
    """A tqdm bar on stderr, disabled when :func:`is_quiet`."""
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr,
                disable=is_quiet(), leave=False, dynamic_ncols=True)
