"""A local process pool that never outlives its owner and stops at once when told to.

Workers ask the kernel to kill them when the process that owns them dies (Linux's
``PR_SET_PDEATHSIG``; elsewhere they check their parent at start), so a ``kill -9`` of
``okbc run`` or ``okbc sweep`` leaves no process behind to write into the results folder.
They ignore Ctrl-C, which is the owner's to handle: on any exception, ``KeyboardInterrupt``
included, the owner cancels the queued work and kills the workers at once, keeping what has
been written. The owner waits for its work through :func:`wait_any`, where a Ctrl-C cannot
leave a future's lock taken (and the pool's shutdown waiting for it forever).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

PR_SET_PDEATHSIG = 1  # from <sys/prctl.h>
# The progress queue of a worker process, set by its initializer (a queue cannot be an argument
# of a task, only inherited).
progress_queue = None


def _die_with(owner: int, queue) -> None:
    global progress_queue
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != owner:  # the owner died before the request took effect
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    progress_queue = queue


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A ``ProcessPoolExecutor`` of ``workers`` processes that die with this one; its
    ``progress_queue`` (a ``multiprocessing`` queue) is each worker's :data:`progress_queue`,
    where work reports its progress while it runs."""
    context = multiprocessing.get_context()
    queue = context.Queue()
    pool = ProcessPoolExecutor(
        workers, mp_context=context, initializer=_die_with, initargs=(os.getpid(), queue)
    )
    pool.progress_queue = queue
    try:
        yield pool
    except BaseException:
        processes = list((pool._processes or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.kill()
        raise
    pool.shutdown(wait=True)


def wait_any(futures: Iterable[Future], timeout: float) -> set[Future]:
    """The futures done within ``timeout`` seconds (``concurrent.futures.wait``, the first
    completed), with a Ctrl-C held until it returns and raised then. ``wait`` takes every
    future's lock in turn, and a KeyboardInterrupt between two left one taken: the pool's
    shutdown then blocked on it, and ``okbc benchmark`` (21,000 futures, so mostly taking locks)
    hung after printing that it was interrupted. Ctrl-C arrives at most ``timeout`` late."""
    # Signals reach Python in the main thread only, and a handler installed outside Python
    # (getsignal: None) could not be put back.
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is None
    ):
        return wait(futures, timeout=timeout, return_when=FIRST_COMPLETED).done
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        done = wait(futures, timeout=timeout, return_when=FIRST_COMPLETED).done
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        signal.raise_signal(signal.SIGINT)  # to the handler that was there: KeyboardInterrupt
    return done
