"""The command line: the only room that parses arguments, reads argv or maps outcomes to exit statuses."""

from .entry import main

__all__ = ["main"]
