"""A minimal progress bar on stderr, shown only for work that lasts more than a second."""

from __future__ import annotations

import sys
import time
from typing import TextIO

SHOW_AFTER_S = 1.0
"""Work shorter than this shows no bar [s]."""

REDRAW_EVERY_S = 0.1
"""Least time between two redraws [s]."""

WIDTH = 30


class Progress:
    """``progress(done, total)`` callable; draws ``label [#####.....]  45%`` on a terminal (never
    with ``quiet``)."""

    def __init__(self, label: str, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.monotonic()
        self.last = 0.0
        self.drawn = False
        self.width = 0
        self.enabled = not quiet and bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int, note: str = "") -> None:
        """Draw ``done`` of ``total``, and ``note`` after the share (what the work counts so far)."""
        if not self.enabled or total <= 0:
            return
        now = time.monotonic()
        if now - self.start < SHOW_AFTER_S or now - self.last < REDRAW_EVERY_S:
            return
        self._draw(done, total, note, now)

    def stage(self, done: int, total: int, note: str) -> None:
        """Draw a stage of work at once (``note`` says which), however soon after the last."""
        if self.enabled and total > 0:
            self._draw(done, total, note, time.monotonic())

    def _draw(self, done: int, total: int, note: str, now: float) -> None:
        self.last = now
        frac = min(1.0, done / total)
        bar = "#" * int(frac * WIDTH) + "." * (WIDTH - int(frac * WIDTH))
        text = f"\r{self.label} [{bar}] {100 * frac:3.0f}%" + (f" {note}" if note else "")
        self.width = max(self.width, len(text))
        self.stream.write(text.ljust(self.width))
        self.stream.flush()
        self.drawn = True

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Clear the bar line, if one was drawn."""
        if self.drawn:
            self.stream.write("\r" + " " * max(len(self.label) + WIDTH + 8, self.width) + "\r")
            self.stream.flush()
            self.drawn = False
