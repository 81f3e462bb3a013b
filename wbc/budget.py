"""A tick's time budget that holds: work is not started where it would pass the deadline.

A tick runs from one *checkpoint* to the next: after the build, before a direct answer, before each
cascade step, before a QP start and before each active-set step; the last stretch runs to the tick's
end. A checkpoint that only asked "is it past the deadline?" would let the tick overrun its budget by a
whole stretch (hundreds of µs for a Talos step). Here a checkpoint asks "would the work that follows pass
it?": the tick goes on only if

.. math:: t_{now} + \\hat w_{site} + \\hat w_{fallback} \\le t_{deadline},

``w_site`` the longest of the last :data:`WINDOW` stretches that followed this checkpoint (in this
controller's earlier ticks), ``w_fallback`` that of the fallback command. Otherwise the tick stops there
and returns the fallback (status ``deadline``). The tick then passes its budget only where a stretch is
longer than every one of the last :data:`WINDOW` after the same checkpoint, or the OS preempts the
process; ``benchmarks/bench_deadline.py`` measures how often and by how much.

The stretches are measured on every tick, with a budget or without (a budget set later finds them known).
A checkpoint never passed before has no estimate (0): a controller's first ticks only ask whether the
deadline has passed. Times are ``time.perf_counter()`` [s]; a tick without a budget has an infinite one.
"""

from __future__ import annotations

import time
from collections import deque

WINDOW = 64
"""the stretches after a checkpoint that its estimate remembers (the largest of them is the estimate)"""

FALLBACK = "fallback"
"""the site of the stretch from a checkpoint that stopped the tick to its end (the fallback command)"""


class WorkClock:
    """The estimates of a controller's stretches, by checkpoint (module docstring); :meth:`tick` starts a
    tick's clock."""

    def __init__(self) -> None:
        self._stretches: dict[str, deque[float]] = {}
        self._longest: dict[str, float] = {}

    def estimate(self, site: str) -> float:
        """The longest of the last :data:`WINDOW` stretches after checkpoint ``site`` [s] (0: none seen)."""
        return self._longest.get(site, 0.0)

    def record(self, site: str, stretch: float) -> None:
        """One stretch [s] that followed checkpoint ``site``."""
        seen = self._stretches.get(site)
        if seen is None:
            seen = self._stretches[site] = deque(maxlen=WINDOW)
        dropped = seen[0] if len(seen) == WINDOW else -1.0
        seen.append(stretch)
        longest = self._longest.get(site, 0.0)
        if stretch >= longest:
            self._longest[site] = stretch
        elif dropped >= longest:  # the longest left the window
            self._longest[site] = max(seen)

    def tick(self, start: float, budget: float) -> TickClock:
        """The clock of a tick that began at ``start`` with ``budget`` [s]."""
        return TickClock(self, start + budget, start)


class TickClock:
    """One tick's checkpoints against its ``deadline`` (an absolute ``time.perf_counter()`` time)."""

    __slots__ = ("_clock", "_since", "_site", "deadline")

    def __init__(self, clock: WorkClock, deadline: float, start: float) -> None:
        self._clock = clock
        self.deadline = deadline
        self._site = "start"
        self._since = start

    def go_on(self, site: str) -> bool:
        """At checkpoint ``site``: whether the work that follows it fits in the budget (then the stretch since
        the last checkpoint is recorded and ``site`` becomes the current one). False: stop now, the rest of
        the tick is the fallback."""
        now = time.perf_counter()
        clock = self._clock
        clock.record(self._site, now - self._since)
        self._since = now
        if now + clock.estimate(site) + clock.estimate(FALLBACK) > self.deadline:
            self._site = FALLBACK
            return False
        self._site = site
        return True

    def left(self) -> float:
        """The time left before the deadline [s] (negative once it has passed)."""
        return self.deadline - time.perf_counter()

    def finish(self) -> None:
        """The tick's end: the stretch since the last checkpoint is recorded."""
        self._clock.record(self._site, time.perf_counter() - self._since)
