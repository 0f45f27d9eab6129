"""A small progress bar on stderr for long commands (design search, sweeps); no dependency.

>>> import io
>>> out = io.StringIO()
>>> bar = ProgressBar(4, 'runs', stream=out, enabled=True, width=8)
>>> bar.update(2, 'ok'); bar.close()
>>> out.getvalue().split('\\r')[-1].strip()
'runs [####----]   2/4  ok'
"""

from __future__ import annotations

import sys
from typing import TextIO


class ProgressBar:
    """``label [####----] done/total note``, redrawn in place.

    Args:
        total: number of steps (>= 1).
        label: text before the bar.
        stream: where to draw (default stderr).
        enabled: draw at all; default only when ``stream`` is a terminal, so pipes,
            logs and tests stay clean.
        width: characters of the bar.
    """

    def __init__(
        self, total: int, label: str, stream: TextIO | None = None, enabled: bool | None = None, width: int = 30
    ) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, 'isatty', None)
        self.enabled = bool(isatty and isatty()) if enabled is None else enabled
        self.width = width
        self.done = 0

    def update(self, done: int, note: str = '') -> None:
        """Show ``done`` of ``total`` steps and an optional note."""
        self.done = min(max(int(done), 0), self.total)
        if not self.enabled:
            return
        filled = round(self.width * self.done / self.total)
        digits = len(str(self.total))
        bar = '#' * filled + '-' * (self.width - filled)
        self.stream.write(f'\r{self.label} [{bar}] {self.done:>{digits + 2}}/{self.total}  {note}')
        self.stream.flush()

    def close(self) -> None:
        """End the line (nothing if disabled)."""
        if self.enabled:
            self.stream.write('\n')
            self.stream.flush()
