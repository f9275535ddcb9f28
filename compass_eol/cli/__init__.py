"""The command line: the only room that parses arguments, reads argv or maps outcomes to exit statuses."""


def main(argv: list[str] | None = None) -> int:
    """The ``compass-eol`` command (and ``python -m compass_eol``). Its stop signals (SIGINT, SIGTERM,
    SIGHUP) are held from before the commands are imported: ``run`` takes them as stop requests (exit 4,
    its fixture safe); any other command gets them back as usual once its arguments are parsed."""
    from compass_eol.common.stop import StopRequest
    with StopRequest() as stop:
        from .entry import main as command
        return command(argv, stop)


__all__ = ["main"]
