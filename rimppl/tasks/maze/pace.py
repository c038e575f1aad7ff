"""The pace of a rejection sampler: candidates tried, the acceptance rate, and whether the
requested count can come within a time bound.

A sampler that keeps a fraction p of its candidates needs about n / p candidates for n
results, and p can be tiny, or zero (``min_path`` one below the free-cell bound: a shortest
path through every free cell, which no maze may have). After N candidates with k kept, p is
at most U(k) / N with confidence 1 - alpha, U(k) the upper limit of a Poisson mean that gave
k (U(0) = -ln alpha: "the rule of three" at alpha = 0.05). At the measured speed s (candidates
per second) the n mazes still wanted then take at least n N / (U(k) s) seconds; when even
that optimistic time, added to the time already spent, exceeds the bound, :meth:`Pace.record`
raises :class:`TooSlow`. alpha is 0.001 because the test is repeated after every chunk.

The clock starts when the first chunk arrives (worker start-up and the first chunk are not
speed) and the decision waits ``warmup`` seconds and ``WARMUP_CHUNKS`` more chunks. The clock
is injected, so tests decide without waiting:

>>> ticks = iter(range(100))
>>> pace = Pace(wanted=1000, max_seconds=60, what="mazes", clock=lambda: next(ticks))
>>> pace.record(tried=1000, kept=0)  # t=1: the first chunk starts the clock
>>> pace.record(tried=1000, kept=0)  # t=2: warming up
>>> pace.record(tried=1000, kept=0)  # t=3: 1000 candidates/s, p < 6.9/3000: 7 minutes at least
Traceback (most recent call last):
...
rimppl.tasks.maze.pace.TooSlow: no mazes kept among 3,000 candidates ...
>>> Pace(wanted=10, max_seconds=None, what="mazes").record(tried=1000, kept=0)  # no bound
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from rimppl.tasks.base import TaskError

CONFIDENCE = 0.999
Z = 3.090232306167813  # the standard normal quantile of CONFIDENCE
WARMUP_SECONDS = 2.0  # and WARMUP_CHUNKS after the first: a speed measured on one chunk is noise
WARMUP_CHUNKS = 2


class TooSlow(TaskError):
    """The requested count would take longer than the bound (``problem``: the numbers)."""

    def __init__(self, problem: str, fix: str) -> None:
        super().__init__(f"{problem}: {fix}")
        self.problem = problem


def poisson_upper(k: int) -> float:
    """An upper CONFIDENCE limit of a Poisson mean that gave k events (Wilson-Hilferty's cube
    root approximation of the chi-square quantile, exact -ln alpha at k = 0)."""
    if k == 0:
        return -math.log(1 - CONFIDENCE)
    m = k + 1
    return m * (1 - 1 / (9 * m) + Z / (3 * math.sqrt(m))) ** 3


def duration(seconds: float) -> str:
    """``90`` -> ``'1.5 minutes'``; seconds, minutes, hours, days or years."""
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("hours", 3600)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds / 60:.3g} minutes" if seconds >= 120 else f"{seconds:.3g} seconds"


def rate_text(kept: int, tried: int) -> str:
    """An acceptance rate for a progress bar: ``3.2e-05``, or ``<6.9e-06`` when none was kept.

    >>> rate_text(3, 100_000), rate_text(0, 1_000_000), rate_text(0, 0)
    ('3e-05', '<6.9e-06', '-')
    """
    if not tried:
        return "-"
    return f"{kept / tried:.2g}" if kept else f"<{poisson_upper(0) / tried:.2g}"


class Pace:
    """Counts of a rejection sampler making ``wanted`` results in all, and the time bound
    (``max_seconds``; None: none). ``what`` names the results, ``fix`` ends the message."""

    def __init__(
        self,
        wanted: int,
        max_seconds: float | None,
        what: str,
        *,
        fix: str = "ask for fewer, or allow more time",
        clock: Callable[[], float] = time.monotonic,
        warmup: float = WARMUP_SECONDS,
    ) -> None:
        self.wanted, self.max_seconds, self.what, self.fix = wanted, max_seconds, what, fix
        self.clock, self.warmup = clock, warmup
        self.began = clock()
        self.tried = self.kept = 0
        self.first: tuple[float, int] | None = None  # (time, candidates) at the first chunk
        self.chunks = 0

    def record(self, tried: int, kept: int) -> None:
        """Count one chunk; raise :class:`TooSlow` when the rest cannot come in time."""
        self.tried += tried
        self.kept += kept
        self.chunks += 1
        now = self.clock()
        if self.first is None:
            self.first = (now, self.tried)
        left = self.wanted - self.kept
        since, tried_since = now - self.first[0], self.tried - self.first[1]
        warm = since >= self.warmup and since > 0 and self.chunks > WARMUP_CHUNKS
        if self.max_seconds is None or left <= 0 or not warm:
            return
        speed = tried_since / since
        p_high = poisson_upper(self.kept) / self.tried
        spent = now - self.began
        at_least = spent + left / (p_high * speed)
        if at_least <= self.max_seconds:
            return
        count = f"{self.tried:,} candidates ({speed:,.0f} per second)"
        if self.kept == 0:
            seen = f"no {self.what} kept among {count}: the acceptance rate is below"
        else:
            seen = f"{self.kept:,} {self.what} kept among {count}: an acceptance rate of at most"
        estimate = "at least"
        if self.kept:
            estimate = (
                f"about {duration(spent + left * self.tried / (self.kept * speed))}, at least"
            )
        raise TooSlow(
            f"{seen} {p_high:.2g} ({CONFIDENCE:.1%} confidence), so all {self.wanted:,} would "
            f"take {estimate} {duration(at_least)}, over the bound of "
            f"{duration(self.max_seconds)}",
            self.fix,
        )


class Ticker:
    """Redraws a tqdm bar every ``interval`` seconds from a daemon thread, so its elapsed time
    and postfix (candidates tried) move while a chunk is computed and nothing is accepted."""

    def __init__(self, bar, interval: float = 1.0) -> None:
        self.bar, self.interval = bar, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="progress-ticker", daemon=True)
        if not getattr(bar, "disable", True):
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            self.bar.refresh()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
