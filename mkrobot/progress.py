"""Progress bars on stderr (tqdm): shown on a terminal, silent otherwise or when quiet; and
notes of long steps, silent unless a caller asks for them.

``with quiet(): ...`` turns every bar and note off inside the block (the CLI's ``--quiet``);
``with reporting(fn): ...`` hands the library's notes (:func:`report`, e.g. "generating C
for these parameters") to ``fn`` (the CLI's progress lines on stderr).
"""
from __future__ import annotations

import contextlib
import contextvars
import sys

from tqdm import tqdm

_QUIET = contextvars.ContextVar("mkrobot_quiet", default=False)
_REPORT = contextvars.ContextVar("mkrobot_report", default=None)


@contextlib.contextmanager
def quiet(enabled: bool = True):
    """Silence progress bars inside the block when ``enabled``."""
    token = _QUIET.set(enabled or _QUIET.get())
    try:
        yield
    finally:
        _QUIET.reset(token)


def silenced() -> bool:
    """Whether inside :func:`quiet` (the CLI's ``--quiet``)."""
    return _QUIET.get()


def is_quiet() -> bool:
    """Whether progress is off: inside :func:`quiet`, or stderr is not a terminal."""
    return _QUIET.get() or not sys.stderr.isatty()


def bar(iterable=None, *, total: int | None = None, desc: str = "", unit: str = "it"):
    """A tqdm bar on stderr, disabled when :func:`is_quiet`."""
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr,
                disable=is_quiet(), leave=False, dynamic_ncols=True)


@contextlib.contextmanager
def reporting(fn):
    """Hand every :func:`report` inside the block to ``fn(message)``."""
    token = _REPORT.set(fn)
    try:
        yield
    finally:
        _REPORT.reset(token)


def report(message: str) -> None:
    """A note of a long step for whoever asked (:func:`reporting`); nothing when quiet or
    when nobody asked."""
    fn = _REPORT.get()
    if fn is not None and not _QUIET.get():
        fn(message)
