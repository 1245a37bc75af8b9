"""A small progress bar on stderr: redrawn in place on a terminal, a line per 10 % otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Counts finished games of a whole invocation."""

    def __init__(
        self, total: int, label: str, *, stream: TextIO | None = None, enabled: bool = True
    ) -> None:
        self.total = max(1, total)
        self.label = label
        self.done = 0
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = self.enabled and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_decile = -1
        self.status = ""

    def advance(self, n: int = 1, status: str = "") -> None:
        self.done += n
        self.status = status or self.status
        if not self.enabled:
            return
        frac = min(1.0, self.done / self.total)
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        if self.tty:
            width = 28
            bar = "█" * int(frac * width) + "░" * (width - int(frac * width))
            self.stream.write(
                f"\r{self.label} {bar} {self.done}/{self.total} games "
                f"{elapsed:5.1f}s eta {eta:5.1f}s {self.status:<28.28}"
            )
            self.stream.flush()
        else:
            decile = int(frac * 10)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(
                    f"{self.label}: {self.done}/{self.total} games ({elapsed:.1f}s) {self.status}\n"
                )
                self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
