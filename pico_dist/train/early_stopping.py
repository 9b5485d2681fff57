"""Early stopping: stop after ``patience`` epochs without improvement of a monitored value."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass
class EarlyStopping:
    """``step(value, epoch)`` after each validation; ``should_stop`` once ``stale >= patience``.

    An improvement is ``value < best - min_delta`` (mode "min") or ``value > best + min_delta`` (mode "max").
    A non-finite value never improves.
    """

    patience: int = 10
    mode: str = "min"
    min_delta: float = 0.0
    best: float | None = None
    best_epoch: int = -1
    stale: int = 0
    stopped_epoch: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("min", "max"):
            raise ValueError(f"mode must be 'min' or 'max', got {self.mode!r}")
        if self.patience < 1:
            raise ValueError(f"patience must be >= 1, got {self.patience}")

    def improves(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.best is None:
            return True
        if self.mode == "min":
            return value < self.best - self.min_delta
        return value > self.best + self.min_delta

    def step(self, value: float, epoch: int) -> bool:
        """Record the epoch's value; True when it is a new best."""
        improved = self.improves(value)
        if improved:
            self.best, self.best_epoch, self.stale = float(value), epoch, 0
        else:
            self.stale += 1
            if self.stale >= self.patience and self.stopped_epoch is None:
                self.stopped_epoch = epoch
        return improved

    @property
    def should_stop(self) -> bool:
        return self.stale >= self.patience

    def state_dict(self) -> dict:
        return asdict(self)

    def load_state_dict(self, state: dict) -> None:
        for k, v in state.items():
            setattr(self, k, v)
