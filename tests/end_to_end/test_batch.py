"""The batch layer (continuum_arm.simulation.batch.run_many): local worker processes, a Dask cluster (of single-threaded
and of threaded workers) and a thread pool give bitwise the same results as running the jobs in this
process, in job order; failures name the job; the fit of `identify` is the same on every engine."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from continuum_arm.tools import identify_demo
from continuum_arm.identification import tunable
from continuum_arm.simulation import batch
from continuum_arm.identification.identify import identify
from continuum_arm.model.parameters import ArmParameters
from continuum_arm.identification.stepdata import read_step_data

distributed = pytest.importorskip("dask.distributed")

RESULT_FIELDS = ("t", "q", "dq", "tips", "p_limited")


pytestmark = pytest.mark.usefixtures("local_workers")   # conftest: stops this module's local workers


@pytest.fixture(scope="module")
def cluster():
    """A Dask cluster of two single-threaded worker processes, started and closed by this module."""
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            yield c, client


@pytest.fixture(scope="module")
def threaded_cluster():
    """A Dask cluster of one worker process running four threads (as `dask worker` runs one per core)."""
    with distributed.LocalCluster(n_workers=1, processes=True, threads_per_worker=4, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            yield c, client


def _jobs(duration: float = 1.0, actuators=(0, 4, 8, 3)) -> list[batch.SimulationJob]:
    """Pressure steps (at a tenth of `duration`) on some actuators of the prototype, and a tau step on a
    one-section arm."""
    t = np.linspace(0.0, duration, 31)
    jobs = []
    proto = json.dumps(ArmParameters.prototype().to_dict())
    for k in actuators:
        p = np.zeros((t.size, 9))
        p[t >= 0.1 * duration, k] = 4.0
        jobs.append(batch.SimulationJob(proto, t, np.zeros(9), np.zeros((t.size, 9)), p, label=f"p[{k + 1}]"))
    tau = np.zeros((t.size, 3))
    tau[:, 0] = 90.0
    one = json.dumps(ArmParameters.uniform(1).to_dict())
    jobs.append(batch.SimulationJob(one, t, np.zeros(3), tau, np.zeros((t.size, 3)), label="tau[1]"))
    return jobs


def _assert_identical(results, reference):
    assert len(results) == len(reference)
    for r, ref in zip(results, reference):
        for name in RESULT_FIELDS:
            assert np.array_equal(getattr(r, name), getattr(ref, name)), name
        assert r.stats == ref.stats


def test_local_and_dask_give_bitwise_the_results_of_this_process(cluster):
    c, client = cluster
    jobs = _jobs()
    reference = [job() for job in jobs]  # in this process, one after the other
    assert len({r.tips[-1, -1, 0] for r in reference}) == len(jobs)  # the jobs differ, so order is tested
    _assert_identical(batch.run_many(jobs), reference)
    _assert_identical(batch.run_many(jobs, client), reference)
    _assert_identical(batch.run_many(jobs, c.scheduler_address), reference)  # --scheduler tcp://...


def test_threads_give_bitwise_the_results_of_this_process(threaded_cluster):
    """Threads that share a worker process (one Dask worker of four threads, a thread pool of four) each
    simulate on an arm of their own: the results of one thread after another, bit for bit."""
    c, client = threaded_cluster
    jobs = _jobs(duration=0.2, actuators=range(8))   # two parameter sets: each thread keeps arms of both
    reference = [job() for job in jobs]
    assert len({r.tips[-1, -1, 0] for r in reference}) == len(jobs)
    _assert_identical(batch.run_many(jobs), reference)           # the local worker processes
    _assert_identical(batch.run_many(jobs, client), reference)
    with ThreadPoolExecutor(4) as pool:
        _assert_identical(batch.run_many(jobs, pool), reference)


def test_threads_never_share_an_arm():
    """cached_arm gives each thread its own arm of a parameter set, and the same one on every call."""
    params_json = json.dumps(ArmParameters.uniform(1).to_dict())
    arms: dict[str, list] = {}
    start = threading.Barrier(3)

    def collect():
        start.wait()   # all three threads alive at once: none can reuse another's identity
        arms[threading.current_thread().name] = [batch.cached_arm(params_json, 11) for _ in range(2)]

    threads = [threading.Thread(target=collect, name=f"t{k}") for k in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert all(first is second for first, second in arms.values())
    assert len({id(first) for first, _ in arms.values()}) == 3


def test_a_failing_job_is_named(cluster):
    _, client = cluster
    jobs = _jobs()
    bad = batch.SimulationJob(jobs[0].params_json, jobs[0].t_eval, np.zeros(9), np.zeros((3, 9)),
                              jobs[0].p, label="wrong tau shape")
    for engine in (None, client):
        with pytest.raises(batch.BatchError, match=r"job 1 of the batch \(SimulationJob\(wrong tau shape") as err:
            batch.run_many([jobs[0], bad], engine)
        assert err.value.index == 1
        assert "tau: expected an array of shape (31, 9), got (3, 9)" in str(err.value)


def _die():
    """A job whose worker process dies (as on a crash or a kill)."""
    os._exit(3)


def test_a_dead_worker_fails_its_batch_and_the_next_batch_runs():
    with pytest.raises(batch.BatchError, match=r"job 0 of the batch .* failed: BrokenProcessPool"):
        batch.run_many([_die], max_workers=1)
    jobs = _jobs()[:1]
    _assert_identical(batch.run_many(jobs, max_workers=1), [jobs[0]()])


def test_an_unknown_engine_is_refused():
    with pytest.raises(TypeError, match="client: expected None, a dask.distributed.Client"):
        batch.run_many(_jobs()[:1], client=42)
    assert batch.run_many([], client=42) == []


def test_the_fit_is_the_same_on_dask(cluster, threaded_cluster, tmp_path):
    """identify's batches (data files x Jacobian columns) through Dask, on single-threaded and on threaded
    workers: the same estimates, bit for bit."""
    base = ArmParameters.uniform(1)
    hidden = tunable.with_values(base, {"section[1].Kmin": 2000.0, "section[1].D": 70.0})
    data = [read_step_data(identify_demo.step_experiment(hidden, k, tmp_path / f"p{k}.csv", steps=((0.1, 4.0),),
                                                         duration=1.0, seed=k)) for k in (1, 2)]
    local = identify(data, "Kmin,D", base=base, progress=False)
    c, client = cluster
    for engine in (client, c.scheduler_address, threaded_cluster[0].scheduler_address):  # Client, --scheduler
        on_dask = identify(data, "Kmin,D", base=base, client=engine, progress=False)
        assert np.array_equal(local.estimate, on_dask.estimate)
        assert np.array_equal(local.std_error, on_dask.std_error)
        assert local.n_simulations == on_dask.n_simulations


def test_local_workers_leave_when_their_parent_ends_abruptly():
    """A process that ends with os._exit (as the test session does) runs no exit handler; its local
    workers notice within batch.PARENT_POLL and leave instead of idling on."""
    script = ("import os, sys\n"
              "from continuum_arm.simulation import batch\n"
              "pids = set(batch.run_many([os.getpid] * 8, max_workers=2))\n"
              "print(' '.join(map(str, sorted(pids))), flush=True)\n"
              "os._exit(0)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}, timeout=60).stdout
    workers = [int(pid) for pid in out.split()]
    assert workers and os.getpid() not in workers
    deadline = time.monotonic() + 10 * batch.PARENT_POLL

    def alive(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True

    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in workers)
