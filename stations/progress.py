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
        if self.live:
            self.stream.write("\r" + line.ljust(len(self._last)))
        else:
            self.stream.write(line + "\n")
        self._last = line
        self.stream.flush()

    def end(self) -> None:
        if self.live and self._last:
            self.stream.write("\n")
            self._last = ""


def _mmss(s: float) -> str:
    return f"{int(s) // 60}:{int(s) % 60:02d}"
