"""Progress of a long run: a rich progress bar on stderr, or a callback.

``Progress(True, n, label)`` shows a bar with the count, the rate and the time left (rich's, on stderr;
on a terminal it redraws in place, elsewhere it prints its final state once); ``Progress(callback, n)``
calls ``callback(k, n)`` about every 1 % of the run; ``None`` or ``False`` show nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from wbc.errors import ConfigurationError

ProgressCallback = Callable[[int, int], object]


class Progress:
    """Reports ``k`` of ``n`` steps done (see the module docstring); :meth:`close` ends the bar."""

    def __init__(self, progress: bool | ProgressCallback | None, n: int, label: str, unit: str = "ticks") -> None:
        self.n = n
        self.callback: ProgressCallback | None = None
        self.every = n + 1
        self._bar: Any = None
        if callable(progress):
            self.callback, self.every = progress, max(1, n // 100)
        elif progress is True:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
            from rich.progress import Progress as Bar

            self._bar = Bar(TextColumn(f"{label}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
                            TimeRemainingColumn(), console=Console(stderr=True), transient=False)
            self._task = self._bar.add_task(label, total=n)
            self._bar.start()
            self.every = max(1, n // 200)
        elif progress is not None and progress is not False:
            raise ConfigurationError(f"progress must be True, False, None or a callable (k, n), got {progress!r}")

    def __call__(self, k: int, t: float = 0.0) -> None:
        """``k`` steps are done (``t``, the plant time, is not shown)."""
        if k % self.every and k != self.n:
            return
        if self.callback is not None:
            self.callback(k, self.n)
        elif self._bar is not None:
            self._bar.update(self._task, completed=k)

    def note(self, text: str) -> None:
        """A line above the bar (nothing without a bar)."""
        if self._bar is not None:
            self._bar.console.print(text, highlight=False, markup=False)

    def advance(self) -> None:
        """One more step done."""
        self.done = getattr(self, "done", 0) + 1
        self(self.done)

    def close(self) -> None:
        """End the bar (idempotent)."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
