"""What the long commands report as they go (each a callback; the command line draws it, tests record it)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

Say = Callable[[str], None]  # a line for the person at the terminal (a step, a warning)
SimulationProgress = Callable[[float, float], None]  # (simulated seconds done, in all)


class Progress(Protocol):
    """Jobs done of ``total``; ``finished``: the job that just finished (``""``: none named)."""

    def __call__(self, done: int, total: int, finished: str = "") -> None: ...
