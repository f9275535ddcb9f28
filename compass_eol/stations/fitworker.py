"""What a fit worker process holds before its first job.

The forkserver imports this once and every worker forks from it: the fit and
the report (whose figures are SVG written directly, results/svgfigure.py), so
a unit's first fit does not pay for imports.
"""

from compass_eol.results import report  # noqa: F401
from compass_eol.stations import fitjob  # noqa: F401
