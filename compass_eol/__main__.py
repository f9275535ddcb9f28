"""``python -m compass_eol``: the same as the ``compass-eol`` command."""

import sys

from compass_eol.cli import main

if __name__ == "__main__":
    sys.exit(main())
