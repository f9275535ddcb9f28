"""Live progress for the operator: phase, pose, percent, elapsed and remaining time."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, stream=None, live: bool | None = None):
        self.stream = stream or sys.stdout
        self.live = self.stream.isatty() if live is None else live
        self.t0 = time.monotonic()
        self.total = 1.0
        self.phase = ""
        self._last = ""

    def plan(self, total_wall_s: float) -> None:
        self.total = max(total_wall_s, 1e-6)
        self.t0 = time.monotonic()

    def say(self, phase: str, detail: str = "") -> None:
        self.phase = phase
        el = time.monotonic() - self.t0
        frac = min(el / self.total, 0.99)      # an estimate from the recipe's planned time
        left = max(self.total - el, 0.0)
        line = f"[{100 * frac:3.0f}% {_mmss(el)} elapsed, {_mmss(left)} left] {phase}{': ' + detail if detail else ''}"
        self._write("\r" + line.ljust(len(self._last)) if self.live else line + "\n")
        self._last = line

    def note(self, text: str) -> None:
        """A line of its own, between progress lines."""
        self._write(("\n" if self.live and self._last else "") + text + "\n")
        self._last = ""

    def end(self) -> None:
        if self.live and self._last:
            self._write("\n")
            self._last = ""

    def _write(self, text: str) -> None:
        # a lost terminal (SIGHUP) must not turn into a station error: progress is only for the operator
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            pass


def _mmss(s: float) -> str:
    return f"{int(s) // 60}:{int(s) % 60:02d}"
