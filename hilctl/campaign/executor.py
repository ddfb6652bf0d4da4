"""Where a campaign's points run: a local process pool, or a Dask distributed cluster.

Both run the same ``run_point`` on the same values and hand results back as they finish; lock-step
points are deterministic, so where a point ran changes nothing but wall time.

- local: ``ProcessPoolExecutor`` (spawned workers, ``jobs`` of them, default: the CPUs this process
  may use).
- ``cluster="local"``: a two-worker Dask ``LocalCluster`` on loopback, started for the run and
  stopped after.
- ``cluster=ADDRESS``: an existing Dask scheduler (``tcp://host:8786``); its workers must have
  hilctl installed and see ``out_dir`` (a shared path).

Dask worker processes are daemonic by default and a daemonic process may not start children; every
deployment starts its recorder as a child process, so workers must run with
``distributed.worker.daemon: false`` (set here for the local cluster; see docs/sweeps.md).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from hilctl.campaign.points import Point, PointResult, run_point
from hilctl.exceptions import CampaignError
from hilctl.stop_signals import stop_on_signals

LOCAL_CLUSTER_WORKERS = 2
#: how long a stopped campaign's running points get to end on SIGTERM before SIGKILL
STOP_GRACE_S = 0.3
OnResult = Callable[[PointResult], None]


def default_jobs() -> int:
    """Workers of the local pool: the CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def execute(
    points: Sequence[Point],
    out_dir: str,
    jobs: int | None = None,
    cluster: str | None = None,
    on_result: OnResult | None = None,
) -> list[PointResult]:
    """Run every point; results in the order of ``points``; ``on_result`` sees each as it finishes."""
    if not points:
        return []
    if cluster is None:
        done = _pool(points, out_dir, jobs or default_jobs(), on_result)
    else:
        done = _dask(points, out_dir, cluster, on_result)
    return [done[p.key] for p in points]


def _pool(points: Sequence[Point], out_dir: str, jobs: int, on_result: OnResult | None) -> dict[str, PointResult]:
    """Warm spawned workers (imports, compiled core once each); SIGINT/SIGTERM stop it within 2 s.

    On a stop signal the finished points have been handed to ``on_result`` already (a sweep has
    saved them, so a rerun resumes); queued points are cancelled, running ones get SIGTERM (their
    deployment ends at the next cycle) and SIGKILL after ``STOP_GRACE_S``; then ``Interrupted``.
    """
    done: dict[str, PointResult] = {}
    ctx = multiprocessing.get_context("spawn")
    stop = threading.Event()
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(points)), mp_context=ctx, initializer=_ignore_sigint)
    try:
        with stop_on_signals(stop):
            futures = [pool.submit(run_point, p, out_dir) for p in points]
            pending = set(futures)
            while pending and not stop.is_set():
                finished, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
                for fut in finished:
                    result = fut.result()
                    done[result.key] = result
                    if on_result is not None:
                        on_result(result)
        if stop.is_set():
            raise Interrupted(f"stopped by a signal: {len(done)} of {len(points)} points finished and kept")
    finally:
        if stop.is_set():
            _stop_workers(pool)
        pool.shutdown(wait=True, cancel_futures=True)
    return done


class Interrupted(KeyboardInterrupt):
    """A campaign stopped by SIGINT/SIGTERM (exit 130, like Ctrl-C); its finished points are kept."""


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which stops them (a terminal sends it to the whole group)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel the queue, SIGTERM the workers, SIGKILL whoever is left after ``STOP_GRACE_S``."""
    pool.shutdown(wait=False, cancel_futures=True)
    workers = multiprocessing.active_children()  # this process's children: the pool's workers
    for proc in workers:
        proc.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for proc in workers:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)


def _dask(points: Sequence[Point], out_dir: str, cluster: str, on_result: OnResult | None) -> dict[str, PointResult]:
    try:
        import dask
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise CampaignError("--cluster needs Dask: pip install 'hilctl[cluster]'") from None
    done: dict[str, PointResult] = {}
    with dask.config.set({"distributed.worker.daemon": False}), _client(Client, cluster) as client:
        futures = [client.submit(run_point, p, out_dir, key=f"hilctl-{p.key}", pure=False) for p in points]
        for fut in dask_completed(futures):
            result: PointResult = fut.result()
            done[result.key] = result
            if on_result is not None:
                on_result(result)
    return done


@contextmanager
def _client(client_type: Any, cluster: str) -> Iterator[Any]:
    """A client of the named cluster, or of a two-worker loopback cluster that lives as long as it."""
    if cluster != "local":
        try:
            client = client_type(cluster, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"cannot reach the Dask scheduler at {cluster}: {exc}") from None
        with client:
            yield client
        return
    from distributed import LocalCluster

    with (
        LocalCluster(
            host="127.0.0.1",
            n_workers=LOCAL_CLUSTER_WORKERS,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        ) as local,
        client_type(local) as client,
    ):
        yield client
