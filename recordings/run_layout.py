"""Names and version of the run-record layout shared by its writer and its reader (recordings/README.md, "Run
records")."""
import os
from pathlib import Path

#: Value of the root attribute ``format``; identifies a vtinsert run record.
FORMAT = "vtinsert.run_record"
#: Layout version; the reader refuses records of another version.
FORMAT_VERSION = 1
#: Per-tick arrays (shape (capacity, ...), only rows [0, committed.ticks) are data).
TICKS_GROUP = "ticks"
#: Per-tick ground truth of a simulated cell (``cell.scoring``): what the robot did NOT know.
GROUND_TRUTH_GROUP = "ground_truth"
#: One entry per policy query: a JSON record and the PNG of the image the policy saw.
QUERIES_GROUP = "queries"
#: Root attribute: {"ticks": n, "queries": m}, the complete rows of each group.
COMMITTED = "committed"
#: Root attribute ``status`` while the run is under way; a record still saying so after its process ended was cut
#: (SIGKILL, power loss): its committed rows are data, the ticks after them are lost.
RUNNING = "running"
#: Where run records go by default: ``<root>/<procedure>/<UTC time>-<seed>/``, in the project folder like every
#: default output; the environment variable moves it (the tests point it at a temporary folder).
RUNS_ROOT_ENV = "VTINSERT_RUNS_ROOT"
DEFAULT_RUNS_ROOT = Path(__file__).resolve().parent / "runs"


def runs_root() -> Path:
    """The folder below which run records go by default (``$VTINSERT_RUNS_ROOT``, else ``recordings/runs``)."""
    return Path(os.environ.get(RUNS_ROOT_ENV) or DEFAULT_RUNS_ROOT)
