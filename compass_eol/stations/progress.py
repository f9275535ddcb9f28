"""Live progress for the operator: phase, pose, percent, elapsed and remaining time.

The terminal gets one line per step (or one line rewritten in place). A
subclass (the panel's) can follow the same run in structure: ``at_pose`` when
a pose starts, ``recording`` when a stream recorder starts and stops (the live
heading error is read from it), ``fraction``/``left_s`` for the bar. A detail
may be a :class:`Step`: the terminal prints its English text, the panel says it
in the page's language from its key and parameters.
"""

from __future__ import annotations

import sys
import time


class Step(str):
    """A progress detail as text (the terminal's line) with its catalogue key and parameters (the panel's,
    in the operator's language: ``step.static`` {n, of}, ``step.turn`` {rate}, ...)."""

    key: str
    params: dict

    def __new__(cls, key: str, text: str, **params) -> Step:
        step = super().__new__(cls, text)
        step.key, step.params = key, params
        return step

    def within(self, prefix: str) -> Step:
        """The same step, its text after ``prefix`` (the terminal names the pose; the panel shows it apart)."""
        return Step(self.key, prefix + self, **self.params)

    def to_json(self) -> dict:
        return {"key": self.key, **self.params}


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

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.t0

    @property
    def fraction(self) -> float:
        """An estimate from the recipe's planned time, held below 1 until the run ends."""
        return min(self.elapsed_s / self.total, 0.99)

    @property
    def left_s(self) -> float:
        return max(self.total - self.elapsed_s, 0.0)

    def at_pose(self, phase: str, index: int, count: int, name: str) -> None:
        """Pose ``index`` (from 0) of ``count`` of ``phase`` starts."""

    def recording(self, phase: str, recorder) -> None:
        """A stream recorder starts logging ``phase`` (``recorder`` None: it stopped)."""

    def slot_recording(self, phase: str, slot, recorder, clock) -> None:
        """The unit in ``slot`` (its FixtureConfig slot) records ``phase`` beside the sync slot's ``clock``."""

    def enter(self, phase: str, slots_in: list[int]) -> None:
        """``phase`` starts for the units of these slots (a slot of the cycle missing from it is out)."""

    def say(self, phase: str, detail: str = "") -> None:
        self.phase = phase
        el, frac, left = self.elapsed_s, self.fraction, self.left_s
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
