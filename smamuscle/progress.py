"""Progress on stderr for long work (Monte Carlo, calibration, campaigns): a tqdm bar
with the time left, shown only when stderr is a terminal, so logs and pipes stay clean."""
from __future__ import annotations

import sys

from tqdm import tqdm


class ProgressBar:
    """``total`` items of ``unit`` (runs, chunks, probes); a context manager."""

    def __init__(self, total: int, unit: str, enabled: bool = True, description: str | None = None):
        self.bar = tqdm(total=total, unit=unit, desc=description, file=sys.stderr, leave=False,
                        dynamic_ncols=True, disable=not (enabled and sys.stderr.isatty()))
        self.done = 0

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()

    def set_done(self, done: int) -> None:
        """``done`` items are finished."""
        self.bar.update(done - self.done)
        self.done = done

    def note(self, text: str) -> None:
        """A short status after the bar (e.g. ``cells 3/24``)."""
        self.bar.set_postfix_str(text)

    def retirements(self):
        """An observer of the closed loop that counts the runs of a batch as they retire."""
        return _Retirements(self)


class _Retirements:
    def __init__(self, bar: ProgressBar):
        self.bar, self.base = bar, bar.done
        self.size: int | None = None

    def __call__(self, step) -> None:
        size = self.size = step.active.size if self.size is None else self.size
        self.bar.set_done(self.base + size - step.active.size)
