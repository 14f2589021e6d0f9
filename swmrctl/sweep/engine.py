"""The engine: runs RunSpecs on a Dask cluster, a local one (one worker process per core, every server of it on
127.0.0.1 at a free port) or an existing one (`--scheduler ADDRESS`), and hands every result to a callback as it
comes.

At most as many runs are in flight as the cluster has worker threads. A run's timeout counts from the moment its
worker reports that its control loop starts (after the build of its controller, which for a new robot on a busy
machine may take minutes; the build itself has BUILD_TIMEOUT). A run that exceeds it becomes an error row and its worker is restarted
(a local worker's process is killed, its nanny starts another; the run cannot be stopped otherwise); one that kills its worker is an error row (on the local cluster the
scheduler gives a task no second worker to kill); the sweep goes on. Ctrl-C stops it: what has finished has been
handed over already.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..errors import BadInput
from .plan import RunSpec

ENV_PREFIX = "SWMRCTL"  # environment variables the local workers are given
BUILD_TIMEOUT = 1800.0  # s from submission to the start of a run's loop (its controller's build, a queue)


@dataclass(frozen=True)
class EngineOptions:
    workers: int | None = None  # local cluster: worker processes (default: one per core); 0: in this process
    scheduler: str | None = None  # an existing cluster's scheduler address
    run_timeout: float | None = None  # s; None: 10 x the reference's duration + 60 s
    progress: bool = True
    label: str = "sweep"

    def timeout(self, spec: RunSpec) -> float:
        return self.run_timeout if self.run_timeout is not None else 10.0 * spec.duration + 60.0


def check_options(opts: EngineOptions) -> None:
    if opts.workers is not None and opts.scheduler is not None:
        raise BadInput("--workers sets the size of the local cluster; with --scheduler the cluster's own workers run")
    if opts.workers is not None and not 0 <= opts.workers <= 1024:
        raise BadInput(f"--workers must be in 0..1024 (0: in this process, no cluster), got {opts.workers}")
    if opts.run_timeout is not None and not (opts.run_timeout > 0 and opts.run_timeout < 1e7):
        raise BadInput(f"--run-timeout must be a number of seconds > 0, got {opts.run_timeout}")


@contextmanager
def dask_client(opts: EngineOptions):
    """A distributed Client of a local cluster (closed afterwards) or of the scheduler at opts.scheduler."""
    import dask
    from distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    if opts.scheduler is not None:
        try:
            client = Client(opts.scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise BadInput(f"--scheduler {opts.scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()
        return
    env = {k: v for k, v in os.environ.items() if k.startswith(ENV_PREFIX)}
    # worker-saturation 1: a worker is given no second run while one runs (a timed-out run's restart would kill it)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0,
                          "distributed.worker.daemon": False,
                          "distributed.admin.system-monitor.gil.enabled": False}):
        cluster = LocalCluster(n_workers=opts.workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0", worker_dashboard_address=None,
                               silence_logs=logging.ERROR, env=env)
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close(timeout=15)
            cluster.close(timeout=15)  # after Ctrl-C a worker may be in the middle of a run


def _progress(opts: EngineOptions, total: int):
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(TextColumn(f"[bold]{opts.label}"), BarColumn(),
                    TextColumn("{task.completed}/{task.total} done, {task.fields[failed]} failed, "
                               "{task.fields[running]} running"), TimeElapsedColumn(), TextColumn("left"),
                    TimeRemainingColumn(), console=Console(stderr=True), disable=not opts.progress, transient=False)


def _stop_workers(client, addresses: list[str], pids: dict[str, int]) -> None:
    """Stop the workers running a timed-out run: a local one's process is killed (its nanny starts a new one; a
    nanny's own restart may time out on a loaded machine and leave no worker), another cluster's restarted."""
    import signal

    others = []
    for address in addresses:
        if address in pids:
            try:
                os.kill(pids.pop(address), signal.SIGKILL)
            except ProcessLookupError:
                pass
        else:
            others.append(address)
    if others:
        client.restart_workers(workers=others, raise_for_error=False, timeout=10)


def _error_row(spec: RunSpec, error: str, worker: str = "", wall: float | None = None) -> dict:
    from .worker import _row

    row = _row(spec, None)
    row.update({"error": error, "worker": worker, "wall_s": wall, "ok": False})
    return row


def run_specs(specs: list[RunSpec], opts: EngineOptions, on_result: Callable[[RunSpec, dict], None],
              failed: Callable[[dict], bool] = lambda row: not row.get("ok"), client=None,
              folder_of: Callable[[RunSpec], Path] | None = None) -> None:
    """Run every spec on the cluster (`client`'s, or one of `opts` for these runs); on_result(spec, {"row": ...,
    "files": ..., "failure": ...}) in the order they finish. KeyboardInterrupt propagates (after the cluster is
    closed), every finished result handed over. With opts.workers 0 the runs are made here, one after another,
    each into folder_of(spec) (then "files" is empty); an interrupted one raises Interrupted."""
    check_options(opts)
    if opts.workers == 0 and opts.scheduler is None and client is None:
        from .worker import run_task

        with _progress(opts, len(specs)) as bar:
            task = bar.add_task(opts.label, total=len(specs), failed=0, running=1)
            failures = 0
            for spec in specs:
                result = run_task(spec, folder_of(spec) if folder_of is not None else None)
                failures += failed(result["row"])
                on_result(spec, result)
                bar.update(task, advance=1, failed=failures)
        return None
    if client is None:
        with dask_client(opts) as own:
            return _run(specs, opts, on_result, failed, own)
    return _run(specs, opts, on_result, failed, client)


class _CtrlC:
    """Ctrl-C as a flag the loop asks between waits: a KeyboardInterrupt raised wherever SIGINT lands could land in
    a callback of Dask's (its GC diagnosis), where Python prints and drops it and the sweep would go on."""

    def __init__(self):
        self.asked = False
        self._previous = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._ask)
        return self

    def _ask(self, signum, frame) -> None:
        self.asked = True

    def __exit__(self, *exc) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _run(specs, opts: EngineOptions, on_result, failed, client) -> None:
    from distributed import wait

    from .worker import run_task

    from .worker import START_TOPIC

    started_at: dict[str, float] = {}  # run_id -> when its loop started (the worker's event)
    client.subscribe_topic(START_TOPIC, lambda event: started_at.setdefault(event[1]["run_id"], time.monotonic()))
    with _progress(opts, len(specs)) as bar, _CtrlC() as ctrl_c:
        task = bar.add_task(opts.label, total=len(specs), failed=0, running=0)
        pending = list(reversed(specs))
        running: dict = {}  # future -> (spec, started)
        failures = 0
        slots, slots_at = 0, 0.0
        pids: dict[str, int] = {}  # a local worker's process, by address (a timed-out run's worker is killed)
        try:
            while pending or running:
                if ctrl_c.asked:
                    raise KeyboardInterrupt
                if time.monotonic() - slots_at > 2.0:
                    threads = client.nthreads()
                    slots, slots_at = sum(threads.values()), time.monotonic()
                    new = [address for address in threads if address not in pids]
                    if new and opts.scheduler is None:
                        pids.update(client.run(os.getpid, workers=new))
                while pending and len(running) < max(slots, 0):
                    spec = pending.pop()
                    future = client.submit(run_task, spec, pure=False, key=f"run-{spec.run_id}-{time.time_ns()}")
                    running[future] = (spec, time.monotonic())
                if not running:
                    time.sleep(0.5)  # no worker yet
                    continue
                try:
                    done, _ = wait(list(running), timeout=0.5, return_when="FIRST_COMPLETED")
                except TimeoutError:  # none finished in that time
                    done = set()
                for future in done:
                    spec, started = running.pop(future)
                    started_at.pop(spec.run_id, None)
                    try:
                        result = future.result()
                    except Exception as exc:  # KilledWorker: the process running it died
                        name = type(exc).__name__
                        why = ("its worker process died while running it (KilledWorker)" if name == "KilledWorker"
                               else f"{name}: {str(exc).splitlines()[0] if str(exc) else ''}")
                        result = {"row": _error_row(spec, why, wall=time.monotonic() - started), "files": {},
                                  "failure": why}
                    failures += failed(result["row"])
                    on_result(spec, result)
                    bar.update(task, advance=1, failed=failures)
                now = time.monotonic()
                late = [(f, s, t) for f, (s, t) in running.items()
                        if (now - started_at[s.run_id] > opts.timeout(s) if s.run_id in started_at
                            else now - t > BUILD_TIMEOUT)]
                if late:
                    processing = client.processing()
                    for future, spec, started in late:
                        holders = [w for w, keys in processing.items() if future.key in keys]
                        future.cancel()
                        running.pop(future)
                        _stop_workers(client, holders, pids)
                        why = (f"timed out after {opts.timeout(spec):.0f} s (--run-timeout); its worker was restarted"
                               if spec.run_id in started_at else f"its loop had not started {BUILD_TIMEOUT:.0f} s "
                               "after it was submitted (the build of its controller); its worker was restarted")
                        result = {"row": _error_row(spec, why, ",".join(holders), now - started), "files": {},
                                  "failure": why}
                        failures += 1
                        on_result(spec, result)
                        bar.update(task, advance=1, failed=failures)
                bar.update(task, running=len(running))
        except KeyboardInterrupt:
            for future in running:
                future.cancel()
            raise
