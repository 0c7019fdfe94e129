"""Progress of long work on stderr: shown only when stderr is a terminal, never in a pipe or a log.

The CLI calls :func:`configure` once (``--quiet`` silences it); the stages wrap their long loops in
:func:`iterate`. A bar appears only after ``DELAY_S`` seconds, so short work prints nothing.
"""
from __future__ import annotations

import sys
from typing import Iterable, Iterator, TextIO, TypeVar

T = TypeVar("T")

DELAY_S = 2.0  # work shorter than this shows no bar

_settings = {"quiet": True, "stream": None, "delay": DELAY_S}  # silent until the CLI configures it


def configure(quiet: bool = False, stream: TextIO | None = None, delay: float = DELAY_S) -> None:
    """Enable progress on ``stream`` (default: stderr) unless ``quiet``."""
    _settings.update(quiet=quiet, stream=stream, delay=delay)


def enabled() -> bool:
    """True when progress is wanted and its stream is a terminal."""
    stream = _settings["stream"] or sys.stderr
    if _settings["quiet"]:
        return False
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def iterate(items: Iterable[T], desc: str, total: int | None = None, unit: str = "it") -> Iterator[T]:
    """``items``, with a bar on the terminal when :func:`enabled` (tqdm, shown after DELAY_S)."""
    if not enabled():
        yield from items
        return
    from tqdm import tqdm

    yield from tqdm(items, desc=desc, total=total, unit=unit, file=_settings["stream"] or sys.stderr,
                    delay=_settings["delay"], leave=False, dynamic_ncols=True)


class Counter:
    """A bar for work that reports how much is done (``update(done, total)``), e.g. results that
    come back from a cluster out of order; silent unless :func:`enabled`."""

    def __init__(self, total: int, desc: str, unit: str = "it") -> None:
        self._bar = None
        if enabled():
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, file=_settings["stream"] or sys.stderr,
                             delay=_settings["delay"], dynamic_ncols=True)

    def update(self, done: int, _total: int | None = None) -> None:
        if self._bar is not None:
            self._bar.update(done - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def counter(total: int, desc: str, unit: str = "it") -> Counter:
    """A :class:`Counter` of ``total`` units."""
    return Counter(total, desc, unit)
