"""`swmrctl sweep` and `swmrctl tune`: many runs of `swmrctl track` on a Dask cluster, one row each.

    spec.py      the sweep spec (YAML), validated like the robot files, and its cross product of runs
    randoms.py   random robots and trajectories, reproducible from their seeds, written out as files
    feasible.py  the shortest duration a reference's wheels allow (a conservative estimate)
    worker.py    what a Dask worker does with one run's specification (the code of `swmrctl track`)
    engine.py    the Dask client: a local cluster or an existing scheduler, timeouts, resume, progress
    results.py   DIR/results.csv and DIR/results.parquet, written as runs finish
    report.py    `swmrctl sweep report DIR`: a table per axis, figures, the failed runs' commands
    tune.py      `swmrctl tune`: an Optuna study whose trials are sweeps
"""
