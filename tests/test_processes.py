"""Processes under a user's hands: kill -9 of the owner leaves no worker behind, Ctrl-C stops
cleanly and at once, with one worker or two, for runs and sweeps."""

from __future__ import annotations

import ast
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import okbc
from okbc.experiments import _pool

OKBC = [sys.executable, "-m", "okbc.cli"]
LONG_RUN = ["run", "--task", "acrobot", "--basis", "kernel_clustering", "--episodes", "300",
            "--set", "max_steps=3000"]  # fmt: skip

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_for(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


def default_sigint():
    # A shell that starts jobs in the background (as CI may) ignores SIGINT in them, and a
    # Python started so keeps ignoring it: give the child the terminal's default, as a user has.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def start(tmp_path):
    """Start okbc in a subprocess; whatever happens in the test, it does not outlive it."""
    started = []

    def run(args):
        process = subprocess.Popen(
            [*OKBC, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, preexec_fn=default_sigint,
        )  # fmt: skip
        started.append(process)
        return process

    yield run
    for process in started:
        helpers = children(process.pid)
        if process.poll() is None:
            process.kill()
        process.communicate()
        for pid in helpers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_kill_9_of_the_owner_leaves_no_worker_and_no_write(tmp_path, start, command):
    out = tmp_path / "out"
    if command == "run":
        args = [*LONG_RUN, "--runs", "4", "--workers", "2", "--out", str(out)]
    else:
        sweep = tmp_path / "sweep.toml"
        sweep.write_text(
            'seeds = 2\n[base]\ntask = "acrobot"\nbasis = "kernel_clustering"\nepisodes = 300\n'
            "[base.settings]\nmax_steps = 3000\n[grid]\nsigma0 = [0.02, 0.03]\n"
        )
        args = ["sweep", str(sweep), "--workers", "2", "--out", str(out)]
    owner = start(args)
    assert wait_for(lambda: len(children(owner.pid)) >= 2, 60), owner.stderr.read()
    workers = children(owner.pid)
    os.kill(owner.pid, signal.SIGKILL)
    owner.wait()
    assert wait_for(lambda: not any(alive(p) for p in workers), 10), "workers outlived the owner"
    snapshot = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    time.sleep(1.0)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == snapshot  # nothing writes on


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_stops_at_once_with_a_clear_message(tmp_path, start, workers):
    out = tmp_path / "out"
    owner = start([*LONG_RUN, "--runs", "8", "--workers", workers, "--out", str(out)])
    assert wait_for(lambda: (out / "config.json").exists(), 60)
    time.sleep(3.0)  # into the runs: compiled code, for one worker
    helpers = children(owner.pid)
    sent = time.monotonic()
    owner.send_signal(signal.SIGINT)
    _, stderr = owner.communicate(timeout=30)
    took = time.monotonic() - sent
    assert owner.returncode == 130, stderr
    assert "interrupted; finished runs are saved" in stderr
    assert "Traceback" not in stderr and "SystemError" not in stderr
    assert took < 5.0, f"took {took:.1f} s to stop"
    assert wait_for(lambda: not any(alive(p) for p in helpers), 5)


@pytest.fixture
def ctrl_c_raises():
    """Python's own SIGINT handler (a process started in the background ignores SIGINT)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("attempt", range(3))
def test_ctrl_c_while_waiting_on_many_futures_leaves_none_locked(attempt, ctrl_c_raises):
    """``wait`` takes each future's lock in turn: waiting on thousands of them with no timeout,
    the loop spends nearly all its time taking locks, where a KeyboardInterrupt left one taken
    and the pool's shutdown hung on it. wait_any raises the Ctrl-C only once wait returned."""
    with ThreadPoolExecutor(1) as executor:
        gate = threading.Event()
        futures = [executor.submit(gate.wait) for _ in range(5000)]
        timer = threading.Timer(0.05 + 0.03 * attempt, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        try:
            with pytest.raises(KeyboardInterrupt):
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline:
                    assert not _pool.wait_any(futures, timeout=0.0)
        finally:
            timer.cancel()
            # Left taken by this thread (and released here, or the executor's shutdown hangs).
            stuck = [f for f in futures if f._condition._is_owned()]
            for future in stuck:
                future._condition.release()
            for future in futures:
                future.cancel()
            gate.set()
    assert not stuck, f"{len(stuck)} futures' locks left taken"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


def test_every_pool_loop_waits_through_wait_any():
    """A loop over futures that calls ``concurrent.futures.wait`` itself can be interrupted
    while holding a future's lock (above); only ``_pool.wait_any`` may call it."""
    package = Path(okbc.__file__).parent
    callers = []
    for path in sorted(package.rglob("*.py")):
        if path.name == "_pool.py" and path.parent.name == "experiments":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "concurrent.futures":
                if any(alias.name == "wait" for alias in node.names):
                    callers.append(str(path.relative_to(package)))
            elif isinstance(node, ast.Attribute) and node.attr == "wait":
                value = node.value
                if isinstance(value, ast.Attribute) and value.attr == "futures":
                    callers.append(str(path.relative_to(package)))
    assert callers == []
