"""Exit statuses of every command (README: Exit status)."""

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_DEVICE, EXIT_ABORTED, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
