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

The work after a checkpoint that stopped the tick is not run, so not measured: each such tick makes the
checkpoint forget one stretch (:meth:`Stretches.forget`), a spike at once (a stretch more than :data:`SPIKE`
times the median of its window: the OS took the CPU, say), else the oldest. One spike then stops one tick, not
every tick after it; and a checkpoint whose work is too long for the budget measures it again after at most
:data:`WINDOW` stopped ticks (that tick may pass the budget: the work may have become shorter, a contact gone).

Where several stretches of one site's work run in one call (the compiled active-set steps), the checkpoint before
the call lets run as many as fit, ``n`` where ``t_now + n w_site + w_fallback`` does (:meth:`TickClock.steps`), and
the stretch to the next checkpoint is recorded as that many equal ones (:meth:`TickClock.ran`): the estimate is then
the longest of their means, and a call whose steps differ much can pass the budget by their difference.

The stretches are measured on the ticks with a budget only (a tick without one runs no checkpoint: on the
panda's tick the clock took 7 % of the tick). A checkpoint never passed under a budget has no estimate (0): the
first ticks of a controller, or of a budget set later, only ask whether the deadline has passed (a budget's first
ticks may pass it by a stretch). Times are ``time.perf_counter()`` [s].
"""

from __future__ import annotations

import time
from collections import deque

WINDOW = 64
"""the stretches after a checkpoint that its estimate remembers (the largest of them is the estimate)"""

SPIKE = 3.0
"""a stretch longer than this many times the median of its checkpoint's window is a spike, forgotten first"""

FALLBACK = "fallback"
"""the site of the stretch from a checkpoint that stopped the tick to its end (the fallback command)"""


class Stretches:
    """The last :data:`WINDOW` stretches after one checkpoint [s] and the longest of them (0: none seen)."""

    __slots__ = ("longest", "seen")

    def __init__(self) -> None:
        self.seen: deque[float] = deque(maxlen=WINDOW)
        self.longest = 0.0

    def add(self, stretch: float) -> None:
        """One more stretch [s]; the oldest leaves a full window."""
        seen = self.seen
        dropped = seen[0] if len(seen) == WINDOW else -1.0
        seen.append(stretch)
        if stretch >= self.longest:
            self.longest = stretch
        elif dropped >= self.longest:  # the longest left the window
            self.longest = max(seen)

    def forget(self) -> None:
        """A tick this checkpoint stopped (module docstring): the window forgets its longest stretch where it is a
        spike (more than :data:`SPIKE` times the window's median), else its oldest."""
        seen = self.seen
        if not seen:
            return
        if self.longest > SPIKE * sorted(seen)[len(seen) // 2]:
            seen.remove(self.longest)
        else:
            seen.popleft()
        self.longest = max(seen, default=0.0)


class WorkClock:
    """The estimates of a controller's stretches, by checkpoint (module docstring); :meth:`tick` starts a
    tick's clock."""

    def __init__(self) -> None:
        self._sites: dict[str, Stretches] = {}
        self.fallback = self.site(FALLBACK)
        self.start = self.site("start")
        """the stretches from a tick's start to its first checkpoint"""

    def site(self, name: str) -> Stretches:
        """The stretches after checkpoint ``name`` (none yet at first)."""
        stretches = self._sites.get(name)
        if stretches is None:
            stretches = self._sites[name] = Stretches()
        return stretches

    def estimate(self, site: str) -> float:
        """The longest of the last :data:`WINDOW` stretches after checkpoint ``site`` [s] (0: none seen)."""
        stretches = self._sites.get(site)
        return 0.0 if stretches is None else stretches.longest

    def record(self, site: str, stretch: float) -> None:
        """One stretch [s] that followed checkpoint ``site``."""
        self.site(site).add(stretch)

    def tick(self, start: float, budget: float) -> TickClock:
        """The clock of a tick that began at ``start`` with ``budget`` [s]."""
        return TickClock(self, start + budget, start)


class TickClock:
    """One tick's checkpoints against its ``deadline`` (an absolute ``time.perf_counter()`` time)."""

    __slots__ = ("_clock", "_count", "_since", "_site", "deadline")

    def __init__(self, clock: WorkClock, deadline: float, start: float) -> None:
        self._clock = clock
        self.deadline = deadline
        self._site = clock.start
        self._since = start
        self._count = 1

    def go_on(self, site: str) -> bool:
        """At checkpoint ``site``: whether the work that follows it fits in the budget (then the stretch since
        the last checkpoint is recorded and ``site`` becomes the current one). False: stop now, the rest of
        the tick is the fallback."""
        now = time.perf_counter()
        if self._count == 1:  # (:meth:`_record`'s one stretch, in place: a checkpoint is on every tick's path)
            self._site.add(now - self._since)
            self._since = now
        else:
            self._record(now)
        clock = self._clock
        following = clock._sites.get(site) or clock.site(site)
        if now + following.longest + clock.fallback.longest > self.deadline:
            self._stop(following)
            return False
        self._site = following
        return True

    def steps(self, site: str, most: int) -> int:
        """At checkpoint ``site`` before up to ``most`` stretches of its work in one call (the compiled
        active-set steps): how many fit in the budget, ``n`` where ``t_now + n w_site + w_fallback`` does (then
        as :meth:`go_on`'s True: :meth:`ran` then says how many ran); 0 as :meth:`go_on`'s False."""
        now = time.perf_counter()
        self._record(now)
        clock = self._clock
        following = clock.site(site)
        room = self.deadline - now - clock.fallback.longest
        if room < most * following.longest:  # (then longest > 0)
            most = int(room // following.longest) if room >= 0 else 0
        if most < 1:
            self._stop(following)
            return 0
        self._site = following
        return most

    def _stop(self, following: Stretches) -> None:
        """The tick stops before the work that follows: it is not run here, so not measured (its checkpoint forgets a
        stretch), and the rest of the tick is the fallback's."""
        following.forget()
        self._site = self._clock.fallback

    def ran(self, stretches: int) -> None:
        """The work since the last checkpoint was ``stretches`` of its site's (:meth:`steps`): the stretch to the
        next checkpoint is recorded as that many equal ones."""
        self._count = max(stretches, 1)

    def _record(self, now: float) -> None:
        """The stretch since the last checkpoint, in :meth:`ran`'s parts, to its site."""
        count, stretch = self._count, now - self._since
        if count == 1:
            self._site.add(stretch)
        else:
            for _ in range(count):
                self._site.add(stretch / count)
            self._count = 1
        self._since = now

    def left(self) -> float:
        """The time left before the deadline [s] (negative once it has passed)."""
        return self.deadline - time.perf_counter()

    def finish(self) -> None:
        """The tick's end: the stretch since the last checkpoint is recorded."""
        self._record(time.perf_counter())
