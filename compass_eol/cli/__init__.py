"""The command line: the only room that parses arguments, reads argv or maps outcomes to exit statuses."""


def main(argv: list[str] | None = None) -> int:
    """The ``compass-eol`` command (and ``python -m compass_eol``). Its stop signals (SIGINT, SIGTERM,
    SIGHUP) are held from before the commands are imported: ``run`` takes them as stop requests (exit 4,
    its fixture safe); any other command gets them back as usual once its arguments are parsed."""
    _standard_streams()
    from compass_eol.common.stop import StopRequest
    with StopRequest() as stop:
        from .entry import main as command
        return command(argv, stop)


def _standard_streams() -> None:
    """stdin, stdout and stderr open, whatever the caller closed (`>&-`): /dev/null in their place. Else the
    first file the command opens takes descriptor 1 or 2 (a print would write into it: a store, a log) and
    Python's own sys.stdout is None; with /dev/null the command runs as with its output thrown away."""
    import os
    import sys
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            setattr(sys, name, open(fd, mode, closefd=False))


__all__ = ["main"]
