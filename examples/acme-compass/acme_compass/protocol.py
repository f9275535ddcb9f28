"""The ACME S1 wire protocol: NMEA-0183-style ASCII sentences, ``$BODY*HH\\r\\n``, HH the XOR of BODY's bytes.

Host to unit ``PACMQ,CMD[,ARG...]``; unit to host ``PACMR,CMD,OK[,FIELD...]`` or ``PACMR,CMD,ERR,CODE``; the
stream ``PACMS,COUNTER,MX,MY,MZ,AX,AY,AZ,HEADING,PITCH,ROLL`` (uT, m/s^2, deg). Commands: ``ID``; ``START,RATE``
and ``STOP``; ``INFO`` (version, source F/W/C, parameter count, busy 0/1); ``READ`` (version and the 24
parameters: the magnetometer's A row by row and c, the accelerometer's A and c); ``WRITE,P1..P24`` (active at
once, a new version); ``SAVE,VERSION`` (stored in flash, answered when the write is done); ``RESTORE`` (the
factory block); ``RESET``. Numbers are decimal, 7 significant digits (``%.7g``).
"""

from __future__ import annotations

from dataclasses import dataclass

QUERY, REPLY, SAMPLE = "PACMQ", "PACMR", "PACMS"
N_PARAMS = 24
SOURCES = {"F": "factory", "W": "written, not committed", "C": "committed"}


def checksum(body: str) -> str:
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return f"{x:02X}"


def encode(*fields: object) -> bytes:
    body = ",".join(str(f) for f in fields)
    return f"${body}*{checksum(body)}\r\n".encode("ascii")


def number(value: float) -> str:
    """A parameter as the unit stores and returns it."""
    return f"{float(value):.7g}"


@dataclass(frozen=True)
class Sentence:
    fields: tuple[str, ...]

    @property
    def kind(self) -> str:
        return self.fields[0]


class SentenceParser:
    """Bytes in, whole sentences out; a sentence with a bad checksum or no ``$`` is counted and dropped."""

    def __init__(self) -> None:
        self._buf = b""
        self.bad = 0

    def feed(self, data: bytes) -> list[Sentence]:
        self._buf += data
        *lines, self._buf = self._buf.split(b"\n")
        if len(self._buf) > 4096:              # no newline in sight: noise, not a sentence
            self._buf, self.bad = b"", self.bad + 1
        out = []
        for raw in lines:
            s = parse(raw)
            if s is None:
                self.bad += bool(raw.strip())
            else:
                out.append(s)
        return out


def parse(raw: bytes) -> Sentence | None:
    text = raw.strip().decode("ascii", "replace")
    if not text.startswith("$") or "*" not in text:
        return None
    body, _, cs = text[1:].rpartition("*")
    if checksum(body) != cs.upper():
        return None
    return Sentence(tuple(body.split(",")))
