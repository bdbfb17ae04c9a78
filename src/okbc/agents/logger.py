"""Logs of learning as callbacks: a CSV with Stable-Baselines3's ``progress.csv`` columns, and
TensorBoard's event files when a writer package is installed."""

from __future__ import annotations

import collections
import csv
import os
import time
from pathlib import Path

import numpy as np

# SB3's means are over the latest 100 episodes (its ep_info_buffer).
WINDOW = 100
COLUMNS = (
    "time/episodes",
    "time/total_timesteps",
    "time/time_elapsed",
    "time/fps",
    "rollout/ep_rew_mean",
    "rollout/ep_len_mean",
    "train/basis_size",
    "train/mean_abs_td_error",
)


class _Window:
    """SB3's rolling means over the latest :data:`WINDOW` episodes, and the running totals."""

    def __init__(self) -> None:
        self.returns: collections.deque = collections.deque(maxlen=WINDOW)
        self.lengths: collections.deque = collections.deque(maxlen=WINDOW)
        self.episodes = self.steps = 0

    def add(self, record: dict) -> dict[str, float]:
        self.episodes += 1
        self.steps += int(record["steps"])
        self.returns.append(float(record["return"]))
        self.lengths.append(int(record["steps"]))
        return {
            "rollout/ep_rew_mean": float(np.mean(self.returns)),
            "rollout/ep_len_mean": float(np.mean(self.lengths)),
            "train/basis_size": float(record["basis_size"]),
            "train/mean_abs_td_error": float(record["mean_abs_td_error"]),
        }


class CSVLogger:
    """``callback=CSVLogger("logs/progress.csv")``: one row per learning episode, flushed as
    it is written (a killed run keeps every finished episode's row).

    The columns are Stable-Baselines3's where they apply (``time/...`` and
    ``rollout/ep_rew_mean``, ``rollout/ep_len_mean``: means over the latest 100 episodes, as
    SB3's), then okbc's own (``train/basis_size``, ``train/mean_abs_td_error``). The file is
    written anew by the first episode of a logger; pass a new logger (or path) to start another.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._file = None
        self._window = _Window()
        self._start = time.perf_counter()

    def __call__(self, record: dict, agent) -> None:
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "w", newline="")  # closed by close()
            self._writer = csv.writer(self._file)
            self._writer.writerow(COLUMNS)
            self._start = time.perf_counter()
        means = self._window.add(record)
        steps, elapsed = self._window.steps, time.perf_counter() - self._start
        self._writer.writerow([
            self._window.episodes,
            steps,
            f"{elapsed:.3f}",
            int(steps / elapsed) if elapsed > 0 else 0,
            repr(means["rollout/ep_rew_mean"]),
            repr(means["rollout/ep_len_mean"]),
            record["basis_size"],
            repr(means["train/mean_abs_td_error"]),
        ])  # fmt: skip
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __del__(self) -> None:
        self.close()


class TensorBoardLogger:
    """``callback=TensorBoardLogger("runs/x")``: TensorBoard scalars per episode (the columns of
    :class:`CSVLogger`, at the total step count), written by ``torch.utils.tensorboard`` or,
    without PyTorch, ``tensorboardX`` (``pip install tensorboardX``); refused at once, naming
    both, when neither is installed."""

    def __init__(self, log_dir: str | os.PathLike) -> None:
        self.log_dir = Path(log_dir)
        self._writer = _summary_writer()(log_dir=str(self.log_dir))
        self._window = _Window()

    def __call__(self, record: dict, agent) -> None:
        means = self._window.add(record)
        for tag, value in means.items():
            self._writer.add_scalar(tag, value, self._window.steps)
        self._writer.add_scalar("time/episodes", self._window.episodes, self._window.steps)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


def _summary_writer():
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            raise ImportError(
                "TensorBoardLogger needs torch (torch.utils.tensorboard) or tensorboardX: "
                "pip install tensorboardX"
            ) from None
    return SummaryWriter
