"""The run plumbing: the control loop (loop), what it keeps of each step (steps), summary.json and its result
(summary), the run folder and log.csv (folder), the columns and keys both the run and the report know (log_schema),
the table printed after a run (table).

Nothing is imported here: the report reads run folders through `swmrctl.run.log_schema` alone, without the loop.
"""
