"""A local process pool that never outlives its owner and stops at once when told to.

Workers ask the kernel to kill them when the process that owns them dies (Linux's
``PR_SET_PDEATHSIG``; elsewhere they check their parent at start), so a ``kill -9`` of
``okbc run`` or ``okbc sweep`` leaves no process behind to write into the results folder.
They ignore Ctrl-C, which is the owner's to handle: on any exception, ``KeyboardInterrupt``
included, the owner cancels the queued work and kills the workers at once, keeping what has
been written.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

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
