"""The station's log: the standard logging module, to a rotating file, to the journal, to stderr.

Loggers are named by module; a line names it by its room (``fixture.modbus.axis``,
``stations.controller``, ..., without the package's ``compass_eol.``): device traffic at
DEBUG, phases and verdicts at INFO (each line with the serial and run id), faults at WARNING and ERROR.
The operator's progress and verdict lines are not log lines: they are printed as before, whatever the
log level. Without ``--log-file`` warnings and errors go to stderr; under systemd (JOURNAL_STREAM set)
each line carries its syslog priority (``<4>`` ...) so journald files it at the right level.
"""

from __future__ import annotations

import logging
import logging.handlers
import os
import sys
from pathlib import Path

from compass_eol.common.fileio import InputError, check_output
from compass_eol.common.errors import in_words

LEVELS = ("debug", "info", "warning", "error")
#: A log file is rotated at this size, keeping this many old ones (docs/deploy.md).
MAX_BYTES = 10 << 20
BACKUPS = 5
FILE_FORMAT = "%(asctime)s %(levelname)s %(room)s: %(message)s"
PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3, logging.CRITICAL: 2}


PACKAGE = "compass_eol."


class RoomFormatter(logging.Formatter):
    """``%(room)s``: the logger's name without the package prefix (``stations.controller``)."""

    def format(self, record: logging.LogRecord) -> str:
        record.room = record.name.removeprefix(PACKAGE)
        return super().format(record)


class JournalFormatter(RoomFormatter):
    """``<priority>logger: message``: journald reads the prefix and stamps the time itself."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return f"<{PRIORITY.get(record.levelno, 6)}>{record.room}: {text}"


class StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a line is logged, not the one set up: a command run in
    process (a test, the panel's harness) swaps stderr and closes its copy afterwards."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


class LogFile(logging.handlers.RotatingFileHandler):
    """The rotating log file. A write that fails once it is open (the disk filled up) is one line on
    stderr, once, and the file is left alone from then on: not a traceback per record."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, maxBytes=MAX_BYTES, backupCount=BACKUPS, encoding="utf-8")
        self.failed = False

    def emit(self, record: logging.LogRecord) -> None:
        if not self.failed:
            super().emit(record)

    def handleError(self, record: logging.LogRecord) -> None:
        e = sys.exc_info()[1]
        if not isinstance(e, OSError):
            super().handleError(record)         # a record that cannot be formatted: logging's own report
            return
        self.failed = True
        try:
            sys.stderr.write(f"compass-eol: error: log file {self.baseFilename}: cannot write "
                             f"({in_words(e)}); nothing more is logged to it\n")
        except (OSError, ValueError):
            pass


def open_log_file(path: Path) -> LogFile:
    """The log file's handler, or an InputError naming the file if it cannot be one (a directory, a
    device, a folder that cannot be written): said at start, before anything runs."""
    check_output(path, "log file")
    real = Path(os.path.realpath(path))         # a rotation renames files: the link's target's, never the link
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        return LogFile(real)
    except OSError as e:
        raise InputError(f"{path}: cannot write the log file: {in_words(e)}") from None


#: Libraries whose own debug and info lines say nothing about the station (matplotlib's font search).
QUIET_LIBRARIES = ("matplotlib", "PIL")


def setup(level: str | None, log_file: Path | None) -> None:
    """Configure the root logger once, for a command's process (the library never configures logging).
    InputError, the logging left as it was, if ``log_file`` cannot be written."""
    fh = open_log_file(log_file) if log_file is not None else None
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    chosen = getattr(logging, (level or ("info" if log_file else "warning")).upper())
    root.setLevel(chosen)
    if fh is not None:
        fh.setFormatter(RoomFormatter(FILE_FORMAT))
        root.addHandler(fh)
    err = StderrHandler()
    if os.environ.get("JOURNAL_STREAM"):
        err.setFormatter(JournalFormatter("%(message)s"))
    else:
        err.setFormatter(RoomFormatter("compass-eol: %(levelname)s: %(room)s: %(message)s"))
        if log_file is not None:
            err.setLevel(logging.WARNING)       # the file has the rest; the terminal keeps the operator's lines
    root.addHandler(err)
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)     # its own words; ours name the device
    for plotting in QUIET_LIBRARIES:    # a report's plots: their debug lines were a third of a run's debug log
        logging.getLogger(plotting).setLevel(max(chosen, logging.WARNING))


def to_files(level: int, text: str) -> None:
    """``text`` into every log file and nowhere else (the terminal has been told already): the line a
    command ended on (a refusal, a device's error), so that its log says why it stopped."""
    record = logging.LogRecord(f"{PACKAGE}cli", level, __file__, 0, text, None, None)
    for h in log_files():
        h.handle(record)


def log_files() -> list[LogFile]:
    """The log files the root logger writes to (none without --log-file, or once one failed): where a
    command's internal error puts its traceback (cli/entry.py)."""
    return [h for h in logging.getLogger().handlers if isinstance(h, LogFile) and not h.failed]
