"""Exit statuses of every command (README: Exit status); one definition, common/errors.py's."""

from compass_eol.common.errors import (  # noqa: F401
    EXIT_ABORTED,
    EXIT_BAD_INPUT,
    EXIT_BUG,
    EXIT_DEVICE,
    EXIT_FAIL,
    EXIT_INTERRUPTED,
    EXIT_OK,
)
