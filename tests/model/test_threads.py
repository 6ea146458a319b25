"""A ContinuumArm used from two threads at once: the second thread is refused with an error naming the arm,
the thread inside and what to do (binding.ConcurrentUseError), never given numbers from a workspace that
the other thread is writing; one thread after another is fine. (The batch layer gives each thread an arm
of its own: tests/end_to_end/test_batch.py.)"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from continuum_arm.kernel.binding import ConcurrentUseError
from continuum_arm.simulation.integration import simulate

DEADLINE = 20.0   # s, at most this long for two threads to meet inside the arm


@pytest.fixture
def arm(make_arm, arm_params):
    """An arm of its own for each test (the tests hold it from several threads)."""
    return make_arm(arm_params("identical", 2))


def _poses(arm, count: int = 2, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = arm.params.per_actuator("lmin"), arm.params.per_actuator("lmax")
    return [rng.uniform(0.5 * lo, 0.5 * hi) for _ in range(count)]


def _step_response(arm, duration: float = 0.3):
    t = np.linspace(0.0, duration, 10)
    p = np.zeros((t.size, arm.n_dof))
    p[1:, 0] = 4.0
    return simulate(arm, t, np.zeros(arm.n_dof), np.zeros(arm.n_dof), tau=np.zeros_like(p), p=p)


def _assert_same_run(result, reference):
    for name in ("q", "dq", "tips"):
        assert np.array_equal(getattr(result, name), getattr(reference, name)), name


def test_a_second_thread_is_refused_with_the_holder_named(arm):
    """While a thread is inside the arm's compiled model, every way in (the dynamics, the kinematics, the
    CVODE solver of simulate) refuses another thread, naming both threads and the fix; after it, the
    arm works again and gives the values it gave before."""
    q, dq, tau = _poses(arm, 3)
    before = arm.forward_dynamics(q, dq, tau), arm.tip_positions(q)
    inside, leave = threading.Event(), threading.Event()

    def hold():   # stands for a long compiled call of the holder thread
        inside.set()
        leave.wait(DEADLINE)

    holder = threading.Thread(target=arm.kernel.run, args=(hold,), name="holder-thread")
    holder.start()
    try:
        assert inside.wait(DEADLINE)
        calls = {"forward_dynamics": lambda: arm.forward_dynamics(q, dq, tau),
                 "tip_positions": lambda: arm.tip_positions(q),
                 "mass_matrix": lambda: arm.mass_matrix(q),
                 "state_jacobian": lambda: arm.state_jacobian(q, dq, tau),
                 "simulate": lambda: _step_response(arm)}
        for name, call in calls.items():
            with pytest.raises(ConcurrentUseError) as err:
                call()
            message = str(err.value)
            assert repr(arm) in message, name
            assert "'holder-thread'" in message and f"{threading.current_thread().name!r}" in message, name
            assert "one thread at a time" in message and "an arm of its own" in message, name
    finally:
        leave.set()
        holder.join()
    after = arm.forward_dynamics(q, dq, tau), arm.tip_positions(q)
    assert all(np.array_equal(b, a) for b, a in zip(before, after))


def test_the_guard_is_let_go_when_a_call_fails(arm):
    def fail():
        raise np.linalg.LinAlgError("inside")

    with pytest.raises(np.linalg.LinAlgError, match="inside"):
        arm.kernel.run(fail)
    q, dq, tau = _poses(arm, 3)
    assert np.all(np.isfinite(arm.forward_dynamics(q, dq, tau)))


def test_two_threads_at_once_get_the_error_never_wrong_numbers(arm):
    """Two threads really at once on one arm, one simulating (CVODE in the compiled model), one evaluating
    the dynamics at alternating poses: they meet inside the arm, and the one that comes second gets
    ConcurrentUseError; every result that either of them did get is bitwise the one of a lone thread.
    (Without the guard they share the kernel's workspace: CVODE fails or the numbers are wrong.)"""
    poses = _poses(arm, 2)
    dq, tau = _poses(arm, 2, seed=1)
    expected = [arm.forward_dynamics(q, dq, tau) for q in poses]
    reference = _step_response(arm)
    refused: list[ConcurrentUseError] = []
    runs: list = []
    deadline, stop = time.monotonic() + DEADLINE, threading.Event()

    def simulating():
        while not refused and not stop.is_set() and time.monotonic() < deadline:
            try:
                runs.append(_step_response(arm))
            except ConcurrentUseError as err:
                refused.append(err)

    thread = threading.Thread(target=simulating, name="simulating")
    thread.start()
    evaluations = 0
    try:
        while not refused and time.monotonic() < deadline:
            k = evaluations % 2
            try:
                ddq = arm.forward_dynamics(poses[k], dq, tau)
            except ConcurrentUseError as err:
                refused.append(err)
                break
            assert np.array_equal(ddq, expected[k]), f"evaluation {evaluations}: wrong numbers"
            evaluations += 1
    finally:
        stop.set()
        thread.join()
    assert refused, f"the threads never met in {DEADLINE} s ({len(runs)} runs, {evaluations} evaluations)"
    assert repr(arm) in str(refused[0])
    for run in runs:
        _assert_same_run(run, reference)


def test_one_thread_after_another_is_fine(arm):
    """The guard refuses only threads at once: an arm handed from thread to thread gives the same runs."""
    reference = _step_response(arm)
    runs = []
    for k in range(3):
        thread = threading.Thread(target=lambda: runs.append(_step_response(arm)), name=f"turn-{k}")
        thread.start()
        thread.join()
    assert len(runs) == 3
    for run in runs:
        _assert_same_run(run, reference)
