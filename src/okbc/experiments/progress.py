"""A command's progress: one bar over the work that is known, in episodes.

On a terminal it is a ``tqdm`` bar (episodes done of all the command's episodes, runs or units
done and steps per second beside it, and tqdm's ETA, which shows ``?`` until there is a rate
to go by); elsewhere (a log, a pipe) a plain line at most every ``log_every`` seconds; with
``stream=None`` (``--quiet``) nothing. Either way :meth:`Progress.close` ends with one line:
what was done and the wall time. Episodes differ in length (a first Mountain Car episode can
take 100 times the steps of a late one), so the ETA is a guess until many have finished; the
plain line says "ETA unknown" until a tenth of the episodes are done.
"""

from __future__ import annotations

import queue
import sys
import time

from tqdm import tqdm

from okbc._io import DisplayStream


class Progress:
    """Episodes of ``total_episodes`` done, over ``total_runs`` runs (or units) of ``name``;
    ``done_episodes`` and ``done_runs`` were finished by an earlier invocation (counted, not
    timed)."""

    def __init__(
        self,
        name: str,
        total_runs: int,
        total_episodes: int,
        stream=sys.stderr,
        *,
        done_runs: int = 0,
        done_episodes: int = 0,
        what: str = "runs",
        log_every: float = 10.0,
    ) -> None:
        self.name, self.total_runs, self.total_episodes = name, total_runs, total_episodes
        stream = None if stream is None else DisplayStream.of(stream)  # never fails the work
        self.stream, self.what, self.log_every = stream, what, log_every
        self.runs, self.episodes, self.steps = done_runs, done_episodes, 0
        self.done_before = done_episodes
        self.start = self.last_log = time.monotonic()
        if done_runs:
            say(stream, f"{name}: {what} {done_runs}/{total_runs} were finished earlier: kept")
        tty = stream is not None and hasattr(stream, "isatty") and stream.isatty()
        self.bar = (
            tqdm(
                total=total_episodes,
                initial=done_episodes,
                desc=name,
                unit="episode",
                file=stream,
                dynamic_ncols=True,
            )
            if tty
            else None
        )

    def update(self, episodes: int = 0, steps: int = 0, runs: int = 0) -> None:
        self.episodes += episodes
        self.steps += steps
        self.runs += runs
        now = time.monotonic()
        if self.bar is not None:
            self.bar.set_postfix_str(
                f"{self.what} {self.runs}/{self.total_runs}, {self._rate(now)}", refresh=False
            )
            self.bar.update(episodes)
        elif self.stream is not None and now - self.last_log >= self.log_every:
            self.last_log = now
            print(self._line(now), file=self.stream, flush=True)

    def _rate(self, now: float) -> str:
        elapsed = now - self.start
        return f"{self.steps / elapsed if elapsed > 0 else 0.0:,.0f} steps/s"

    def _line(self, now: float) -> str:
        share = (self.episodes - self.done_before) / max(self.total_episodes - self.done_before, 1)
        elapsed = now - self.start
        eta = f"ETA {clock(elapsed * (1 - share) / share)}" if share >= 0.1 else "ETA unknown"
        return (
            f"{self.name}: {self.what} {self.runs}/{self.total_runs} | episodes "
            f"{self.episodes}/{self.total_episodes} | {self._rate(now)} | {eta}"
        )

    def close(self) -> None:
        """End the bar, and say what was done and how long it took."""
        now = time.monotonic()
        if self.bar is not None:
            self.bar.close()
        if self.stream is not None:
            print(
                f"{self.name}: {self.what} {self.runs}/{self.total_runs}, episodes "
                f"{self.episodes}/{self.total_episodes}, {self.steps:,} steps in "
                f"{clock(now - self.start)} ({self._rate(now)})",
                file=self.stream,
                flush=True,
            )

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DirectReports:
    """The queue interface of ``learn_run``'s progress reports, in this process."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress

    def put(self, message) -> None:
        _, episodes, steps = message
        self.progress.update(episodes=episodes, steps=steps)


def drain(messages, progress) -> None:
    """Pass every progress report the workers queued on to ``progress``."""
    while True:
        try:
            _, episodes, steps = messages.get_nowait()
        except queue.Empty:
            return
        progress.update(episodes=episodes, steps=steps)


def clock(seconds: float) -> str:
    """``seconds`` as m:ss or h:mm:ss."""
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def say(stream, text: str) -> None:
    """One line of what a command is doing, unless it is quiet (``stream=None``)."""
    if stream is not None:
        print(text, file=DisplayStream.of(stream), flush=True)
