"""Checked access to a TOML document: every key typed and range-checked, unknown keys refused.

Used by recipes and station configs alike. Each error names the file and the
dotted key (``recipes/x.toml: calibration.poses[1].pitch_deg: -60.0 is outside
[-45.0, 45.0]``) and is raised as the caller's error class.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from compass_eol.common.fileio import InputError, check_readable
from compass_eol.common.errors import in_words


#: A station config, recipe or drive profile is a few kB; one far larger is not one.
MAX_TOML_BYTES = 1 << 20


def read_toml(path: str | Path, what: str, error: type[Exception]) -> tuple[dict, bytes]:
    """The parsed document and its bytes; every way a file can be unusable is one line naming it."""
    path = Path(path)
    try:
        real = check_readable(path, MAX_TOML_BYTES, what)     # /dev/zero, a directory: refused at once
        raw = real.read_bytes()
    except InputError as e:
        raise error(str(e)) from None
    except OSError as e:
        raise error(f"{path}: cannot read the {what}: {in_words(e, reading=True)}") from None
    try:
        return tomllib.loads(raw.decode("utf-8-sig")), raw     # -sig: a byte-order mark (Notepad) is no TOML
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise error(f"{path}: not valid TOML: nested too deeply") from None


class TomlTable:
    def __init__(self, path: str, where: str, data: dict, error: type[Exception] = ValueError):
        self.path, self.where, self.data, self.error = path, where, data, error
        self.used: set[str] = set()

    def err(self, key: str, msg: str) -> Exception:
        return self.error(f"{self.path}: {self.where + '.' if self.where else ''}{key}: {msg}")

    def _child(self, where: str, data: dict) -> TomlTable:
        return TomlTable(self.path, where, data, self.error)

    def numbers(self, key: str, default, lo: float, hi: float, min_len: int = 0) -> tuple[float, ...]:
        """A list of finite numbers, each within [lo, hi]."""
        v = self.get(key, list, default)
        ok = all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and lo <= x <= hi
                 for x in v)
        if not ok or len(v) < min_len:
            raise self.err(key, f"expected a list of {f'at least {min_len} ' if min_len else ''}finite numbers "
                           f"in [{lo:g}, {hi:g}]")
        return tuple(float(x) for x in v)

    def get(self, key: str, typ, default=..., *, lo=None, hi=None, choices=None, fallback: TomlTable | None = None):
        """The value of ``key`` (ints are accepted for floats); ``fallback`` is a table of defaults."""
        self.used.add(key)
        if key not in self.data:
            if fallback is not None and key in fallback.data:
                return fallback.get(key, typ, default, lo=lo, hi=hi, choices=choices)
            if default is ...:
                raise self.err(key, "missing")
            return default
        v = self.data[key]
        if typ is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, typ) or (isinstance(v, bool) and typ is not bool):
            names = " or ".join(t.__name__ for t in typ) if isinstance(typ, tuple) else typ.__name__
            raise self.err(key, f"expected {names}, got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise self.err(key, "must be finite")
        if choices is not None and v not in choices:
            raise self.err(key, f"{v!r} is not one of {', '.join(map(str, choices))}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.err(key, f"{v!r} is outside [{lo}, {hi}]")
        return v

    def table(self, key: str, required: bool = True) -> TomlTable | None:
        self.used.add(key)
        v = self.data.get(key)
        if v is None:
            if required:
                raise self.err(key, "missing table")
            return None
        if not isinstance(v, dict):
            raise self.err(key, "expected a table")
        return self._child(f"{self.where}.{key}" if self.where else key, v)

    def tables(self, key: str, required: bool = True) -> list[TomlTable]:
        """An array of tables (``[[key]]``)."""
        self.used.add(key)
        v = self.data.get(key)
        if v is None and not required:
            return []
        if not isinstance(v, list) or not v or not all(isinstance(x, dict) for x in v):
            raise self.err(key, "expected one or more tables ([[...]])")
        base = f"{self.where}.{key}" if self.where else key
        return [self._child(f"{base}[{i}]", x) for i, x in enumerate(v)]

    def done(self, known=()) -> None:
        """Refuse any key nobody asked for (a typo must not pass silently); ``known``: keys that may still be
        asked for (a check before the rest is read names a typo first, not the key it was meant to be)."""
        extra = sorted(set(self.data) - self.used - set(known))
        if extra:
            raise self.err(extra[0], "unknown key")
