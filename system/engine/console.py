"""Terminal output shared by the commands: one progress bar, one text table.

Plain text on a stream (stderr for the bar); nothing here knows what is shown.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Sequence, TextIO

__all__ = ["ProgressBar", "text_table"]


class ProgressBar:
    """A one-line progress bar, ``[#####.....] text``, redrawn at most every ``interval`` seconds
    (and always at the end)."""

    def __init__(self, stream: TextIO | None = None, width: int = 30, interval: float = 0.1):
        self.stream = stream or sys.stderr
        self.width, self.interval = width, interval
        self._last = -float("inf")

    def show(self, fraction: float, text: str, final: bool = False) -> None:
        now = time.monotonic()
        if not final and now - self._last < self.interval:
            return
        self._last = now
        n = int(min(1.0, max(0.0, fraction)) * self.width)
        self.stream.write(f"\r[{'#' * n}{'.' * (self.width - n)}] {text}")
        self.stream.flush()

    def done(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def text_table(rows: Sequence[Sequence[Any]], align: str | None = None, gap: str = "  ",
               pad_last: bool = False) -> str:
    """``rows`` (the first one the header, cells turned to ``str``) as aligned text columns.

    ``align``: one character per column, ``<`` (left, the default) or ``>`` (right); the last
    column is not padded unless ``pad_last``."""
    cells = [[str(c) for c in r] for r in rows]
    n = max(len(r) for r in cells)
    align = (align or "<" * n).ljust(n, "<")
    widths = [max(len(r[i]) for r in cells if i < len(r)) for i in range(n)]
    lines = []
    for r in cells:
        out = []
        for i, c in enumerate(r):
            last = i == len(r) - 1 and not pad_last
            out.append(c if last and align[i] == "<" else f"{c:{align[i]}{widths[i]}}")
        lines.append(gap.join(out).rstrip() if not pad_last else gap.join(out))
    return "\n".join(lines)
