"""`swmrctl report`: the paper's figures and Table II from run folders (summary.json, log.csv), nothing else."""

from .document import FORMATS, make_report
from .run import Run, RunFolderError, load_run

__all__ = ["FORMATS", "Run", "RunFolderError", "load_run", "make_report"]
