"""The worker pools: order, streaming with bounded memory, workers that die with their
parent (even a SIGKILLed one) and ignore SIGINT."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from enginehealth.batching import batch_size, stream_batches
from enginehealth.parallel import (
    fork_call,
    fork_map,
    interrupts_held,
    map_with_runtime,
    worker_init,
)
from tests.procs import alive, children

ROOT = Path(__file__).resolve().parents[1]
LINUX = sys.platform.startswith("linux")


def _square(x: int) -> int:
    return x * x


def _add(runtime: int, x: int) -> int:
    return runtime + x


def _bad(x: int) -> int:
    if x == 3:
        raise ValueError("item 3")
    return x


def _sigint_ignored(_x: object) -> bool:
    return signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def _pid_and(x: object) -> tuple[int, object]:
    return os.getpid(), x


def test_fork_call_returns_the_result_from_another_process_and_raises_its_error(
        monkeypatch):
    # what report() uses for its crossings: the result comes back, whatever it is (None
    # and a tuple included), an exception is raised in the caller, check=False only waits
    for value in ({"a": [(1, 2.5)]}, None, (None,)):
        pid, got = fork_call(_pid_and, value)()
        assert got == value and (pid != os.getpid() or os.cpu_count() == 1)
    with pytest.raises(ValueError, match="item 3"):
        fork_call(_bad, 3)()
    assert fork_call(_bad, 3)(check=False) is None
    # on one core it runs inline, with the same contract
    monkeypatch.setattr("enginehealth.parallel.default_jobs", lambda n: 1)
    assert fork_call(_pid_and, 7)() == (os.getpid(), 7)


def test_fork_map_keeps_input_order_for_sequences_and_streams():
    expected = [x * x for x in range(-50, 50)]
    assert list(fork_map(_square, list(range(-50, 50)), jobs=2)) == expected
    assert list(fork_map(_square, (x for x in range(-50, 50)), jobs=2)) == expected


def test_fork_map_reads_a_stream_only_a_window_ahead():
    """An endless generator works: only ``window`` items are taken ahead of the
    consumer, so memory cannot grow with the stream."""
    taken = []

    def endless():
        k = 0
        while True:
            taken.append(k)
            yield k
            k += 1

    results = fork_map(_square, endless(), jobs=2, window=4)
    first = [next(results) for _ in range(10)]
    assert first == [k * k for k in range(10)]
    assert len(taken) <= 10 + 4
    results.close()


def test_map_with_runtime_streams_in_batches_in_order():
    n = 1000
    out = list(map_with_runtime(_add, (x for x in range(n)), 7, jobs=2, total=n))
    assert out == [x + 7 for x in range(n)]
    assert [len(b) for b in stream_batches(range(10), 4)] == [4, 4, 2]
    assert batch_size(8, 2) == 4            # short list: one batch per worker
    assert batch_size(1_000_000, 2) == 256  # long stream: bounded batches


def test_a_worker_exception_is_raised_at_its_item():
    got = []
    with pytest.raises(ValueError, match="item 3"):
        for v in fork_map(_bad, range(6), jobs=2):
            got.append(v)
    assert got == [0, 1, 2]


def test_worker_init_ignores_sigint_in_the_worker():
    # this process handles SIGINT during the test (whatever an earlier test left), and
    # the pool must leave it so: only the workers ignore it
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert all(fork_map(_sigint_ignored, range(4), jobs=2))
        assert callable(worker_init)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def _wait_for(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


SLEEPY_POOL = textwrap.dedent("""
    import sys, time
    from enginehealth.parallel import fork_map
    def nap(x):
        time.sleep(60)
        return x
    print("started", flush=True)
    for _ in fork_map(nap, range(8), jobs=2):
        pass
""")


@pytest.mark.skipif(not LINUX, reason="reads /proc")
@pytest.mark.parametrize("poll_only", [False, True])
def test_workers_die_when_the_parent_is_sigkilled(poll_only, tmp_path):
    """SIGKILL leaves the parent no chance to clean up: the workers must go by
    themselves (PR_SET_PDEATHSIG; with it disabled, the getppid poll)."""
    script = SLEEPY_POOL
    if poll_only:  # the fallback path: no prctl
        script = ("import enginehealth.parallel as p\n"
                  "p.die_with_parent = lambda parent: False\n") + script
    with subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(ROOT)},
                          stdout=subprocess.PIPE, text=True) as proc:
        try:
            assert proc.stdout.readline().strip() == "started"
            assert _wait_for(lambda: len(children(proc.pid)) >= 2, 20)
            workers = children(proc.pid)
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            assert _wait_for(lambda: not any(alive(w) for w in workers), 5), \
                f"workers {[w for w in workers if alive(w)]} outlived their parent"
        finally:
            if proc.poll() is None:
                proc.kill()


def test_interrupts_held_raise_the_handlers_exception_after_the_block():
    """A SIGINT inside the block reaches the handler only when the block ends (CasADi
    runs Python's signal check from CVODES's right-hand side: a raise there was a solver
    failure, issue 26 item 1); the handlers are restored and a SIGTERM handler too."""
    seen = []

    def handler(signum, _frame):
        seen.append(signum)
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, handler)
    try:
        with pytest.raises(KeyboardInterrupt):  # Python's default SIGINT handler
            with interrupts_held():
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(1000):  # Python code: the signal would run here
                    time.sleep(0)
                reached = True
        assert reached and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        with pytest.raises(KeyboardInterrupt):
            with interrupts_held():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)
                assert seen == []
        assert seen == [signal.SIGTERM] and signal.getsignal(signal.SIGTERM) is handler
    finally:
        signal.signal(signal.SIGTERM, before)
