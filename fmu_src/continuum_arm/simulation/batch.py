"""Many simulations at once: the one batch layer of the identification and the sweeps.

`run_many(jobs, client)` runs picklable jobs (callables without arguments, such as `SimulationJob`) and
returns their results in order:

- ``client=None``: in local worker processes (`concurrent.futures.ProcessPoolExecutor`, started once with
  the "spawn" method, the safe one for the compiled model, and kept for later batches);
- a `dask.distributed.Client`, or a scheduler address such as ``"tcp://10.0.0.5:8786"``: on that Dask
  cluster (``client.map`` then ``client.gather``);
- any `concurrent.futures.Executor`.

The simulation is deterministic (fixed-order compiled code, no threads inside), so a job gives bitwise the
same result wherever it runs; tests/end_to_end/test_batch.py checks that for a local pool, a Dask `LocalCluster`
with threaded workers, a thread pool and this process.
A job builds its `ContinuumArm` in the worker from plain data (a parameter dict), so nothing compiled or
unpicklable travels; each thread of a worker keeps the arms of its last few parameter sets
(`cached_arm`): an arm serves one thread at a time (`kernel.binding`), and threads that share a worker
(a Dask worker runs one per core) would otherwise share one. An arm per thread costs a build per
thread and parameter set (about 20 ms, under 1 MB); one arm shared behind a lock would cost none but
run the jobs of a parameter set one after the other (`python -m continuum_arm.tools.bench_threads` times both).
"""
from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from tqdm import tqdm

from .integration import DEFAULT_ATOL, DEFAULT_RTOL

__all__ = ["BatchError", "SimulationJob", "cached_arm", "connected", "run_many", "shutdown_local"]

START_METHOD = "spawn"  # worker processes start from a fresh interpreter: no forked ctypes/CVODE state
PARENT_POLL = 1.0       # s, how often a local worker checks that the process that started it still runs

ARMS_PER_THREAD = 8    # parameter sets whose arms a thread keeps (`cached_arm`)

_local: dict[int, ProcessPoolExecutor] = {}  # the local pools, by number of workers, reused across batches
_local_lock = threading.Lock()               # guards _local: batches may start from several threads
_arms = threading.local()                    # .cache: the calling thread's arms (`cached_arm`)


class BatchError(RuntimeError):
    """A job failed; ``index`` is its position in the batch, the cause is chained."""

    def __init__(self, index: int, job: Any, err: BaseException):
        self.index = index
        super().__init__(f"job {index} of the batch ({job!r:.200}) failed: {type(err).__name__}: {err}")


def cached_arm(params_json: str, order: int):
    """The ContinuumArm of a parameter set for the calling thread, built once per thread and parameter
    set (its last ARMS_PER_THREAD sets are kept): no two threads ever share one."""
    cache = getattr(_arms, "cache", None)
    if cache is None:
        cache = _arms.cache = lru_cache(maxsize=ARMS_PER_THREAD)(_build_arm)
    return cache(params_json, order)


def _build_arm(params_json: str, order: int):
    import json

    from ..model.arm import ContinuumArm
    from ..model.parameters import ArmParameters

    return ContinuumArm(ArmParameters.from_dict(json.loads(params_json)), order=order, progress=False)


@dataclass(frozen=True)
class SimulationJob:
    """One `simulation.simulate` run from plain data: parameters as a JSON string of
    `ArmParameters.to_dict`, the sample times, the start pose and the held input samples (`simulate`:
    tau, p, and tip_forces (n_t, N, 3) or None)."""

    params_json: str
    t_eval: np.ndarray
    q0: np.ndarray
    tau: np.ndarray
    p: np.ndarray
    tip_forces: np.ndarray | None = None
    order: int = 11
    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    label: str = field(default="", compare=False)  # shown in error messages

    def __repr__(self) -> str:
        return f"SimulationJob({self.label or 'unlabelled'}, {self.t_eval.size} samples)"

    def __call__(self):
        return self.run(cached_arm(self.params_json, self.order))

    def run(self, arm):
        """The simulation on `arm` (an arm of `params_json`, used by this thread only)."""
        from .integration import simulate

        return simulate(arm, self.t_eval, self.q0, np.zeros_like(self.q0), tau=self.tau, p=self.p,
                        tip_forces=self.tip_forces, rtol=self.rtol, atol=self.atol)


def _call(job: Callable[[], Any]) -> Any:
    return job()


def _exit_with(parent: int) -> None:
    """Worker initializer: leave when the parent is gone. A parent that ends without running its exit
    handlers (os._exit, as the test session does, or a kill) would otherwise leave idle workers behind."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _local_pool(max_workers: int | None) -> ProcessPoolExecutor:
    n = max_workers or os.cpu_count() or 1
    with _local_lock:
        if n not in _local:
            _local[n] = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context(START_METHOD),
                                            initializer=_exit_with, initargs=(os.getpid(),))
        return _local[n]


def _drop_local(pool: ProcessPoolExecutor) -> None:
    """Forget a local pool (and stop what is left of it)."""
    with _local_lock:
        for n, cached in list(_local.items()):
            if cached is pool:
                del _local[n]
    pool.shutdown(wait=False, cancel_futures=True)


def shutdown_local() -> None:
    """Stop the local worker processes (they are started again on demand)."""
    with _local_lock:
        pools = list(_local.values())
        _local.clear()
    for pool in pools:
        pool.shutdown()


atexit.register(shutdown_local)


@contextlib.contextmanager
def connected(client: Any) -> Iterator[Any]:
    """`client` for a series of batches: a scheduler address is connected to once (and closed after),
    anything else is passed through."""
    if not isinstance(client, str):
        yield client
        return
    from dask.distributed import Client

    with Client(client) as dask_client:
        yield dask_client


def _dask_client(client: Any) -> bool:
    from dask.distributed import Client

    return isinstance(client, Client)


def run_many(jobs: Sequence[Callable[[], Any]], client: Any = None, max_workers: int | None = None,
             progress: bool = False, desc: str = "simulations") -> list[Any]:
    """Results of `jobs` in their order, run in parallel (engines in the module docstring).

    client: None (local worker processes, `max_workers` of them, default one per CPU), a Dask `Client`,
    a Dask scheduler address (str), or a `concurrent.futures.Executor`. A failing job raises
    `BatchError` naming it, its exception chained.
    """
    jobs = list(jobs)
    if not jobs:
        return []
    if isinstance(client, str):
        with connected(client) as dask_client:
            return run_many(jobs, dask_client, progress=progress, desc=desc)
    local = client is None
    if local:
        client = _local_pool(max_workers)
    if isinstance(client, Executor):
        submitted = list(enumerate(client.submit(_call, job) for job in jobs))
    elif _dask_client(client):
        # pure=False: a job is never merged with an equal one from an earlier batch (each result is fresh)
        submitted = list(enumerate(client.map(_call, jobs, pure=False)))
    else:
        raise TypeError(f"client: expected None, a dask.distributed.Client, a scheduler address or a "
                        f"concurrent.futures.Executor, got {type(client).__name__}")
    results = []
    for index, future in tqdm(submitted, desc=desc, disable=not progress, leave=False):
        try:
            results.append(future.result())
        except Exception as err:
            for _, other in submitted:
                other.cancel()
            if local and isinstance(err, BrokenProcessPool):   # a worker died (a crash, a kill): the pool is
                _drop_local(client)                             # broken for good; the next batch starts anew
            raise BatchError(index, jobs[index], err) from err
    return results
