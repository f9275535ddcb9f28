"""What a fit worker process holds before its first job.

The forkserver imports this once and every worker forks from it: the fit,
and matplotlib with a figure already drawn (its fonts and renderers
loaded), so neither a unit's first fit nor its first report pays for
imports. Eight reports on two workers took 4.4 s without it.
"""

import io

from compass_eol.results import report  # noqa: F401
from compass_eol.stations import fitjob  # noqa: F401


def _warm() -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    ax.set_title("warm")
    ax.plot([0.0, 1.0])
    fig.savefig(io.StringIO(), format="svg")
    plt.close(fig)


_warm()
