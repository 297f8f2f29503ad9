"""The one progress display for long work (reading, fitting, rendering, exporting, recording).

A :func:`progress` block shows a rich bar on stderr when asked to (and a terminal is there to see it), and
costs nothing otherwise, so library code can report progress without knowing who is watching. A long job may ask
for plain lines instead when stderr is a file or a pipe (``log_every``): a log then shows it advancing too.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class Progress:
    """A handle on one running bar: ``advance(n)``, ``update(completed)`` and ``stage(label)``; all no-ops
    when the bar is off."""

    def __init__(self, bar: object | None = None, task: object | None = None) -> None:
        self._bar, self._task = bar, task

    @property
    def shown(self) -> bool:
        return self._bar is not None

    def advance(self, n: float = 1) -> None:
        if self._bar is not None:
            self._bar.advance(self._task, n)

    def update(self, completed: float) -> None:
        if self._bar is not None:
            self._bar.update(self._task, completed=completed)

    def stage(self, label: str) -> None:
        """Relabel the bar (a new stage of the same job)."""
        if self._bar is not None:
            self._bar.update(self._task, description=label)


class _PlainProgress(Progress):
    """A bar for no terminal: one plain line (count, percentage, time left) at most every ``every`` seconds,
    the first once a second has passed (so the time left has a rate to go by: the steps since the first)."""

    FIRST = 1.0

    def __init__(self, console: object, total: float, label: str, verb: str, unit: str, every: float) -> None:
        super().__init__()
        self._con, self._total, self._label, self._verb, self._unit = console, total, label, verb, unit
        self._every, self._done = float(every), 0.0
        self._start = time.monotonic()
        self._next = self._start + min(self.FIRST, self._every)
        self._first: tuple[float, float] | None = None  # (time, count) of the first step: the rate is from there

    @property
    def shown(self) -> bool:
        return True

    def advance(self, n: float = 1) -> None:
        self.update(self._done + n)

    def update(self, completed: float) -> None:
        self._done = float(completed)
        now = time.monotonic()
        if self._first is None:
            self._first = (now, self._done)  # the first step's warm-up (compiling, allocating) is not the rate
            return
        if now >= self._next and self._done < self._total:
            self._next = now + self._every
            self._say(now)

    def stage(self, label: str) -> None:
        self._label = label

    def _say(self, now: float, end: str = "") -> None:
        elapsed = now - self._start
        head = f"{self._verb} {self._label}" if self._verb else self._label
        count = f"{self._done:g}/{self._total:g}" + (f" {self._unit}" if self._unit else "")
        pct = 100.0 * self._done / self._total if self._total else 100.0
        if end:
            tail = f"{end} in {_clock(elapsed)}"
        elif self._first is not None and self._done > self._first[1] and now > self._first[0]:
            rate = (self._done - self._first[1]) / (now - self._first[0])
            tail = f"{_clock(elapsed)} elapsed, {_clock((self._total - self._done) / rate)} left"
        else:
            tail = f"{_clock(elapsed)} elapsed"
        self._con.print(f"{head}: {count} ({pct:.0f}%), {tail}", markup=False, highlight=False, soft_wrap=True)

    def finish(self) -> None:
        self._done = self._total
        self._say(time.monotonic(), end="done")


def _clock(seconds: float) -> str:
    """``H:MM:SS``, as rich's columns write a time."""
    s = int(round(max(seconds, 0.0)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


@contextmanager
def progress(
    total: float,
    label: str,
    *,
    enabled: bool = True,
    verb: str = "",
    unit: str = "",
    transient: bool = False,
    console: object | None = None,
    complete: bool = True,
    log_every: float | None = None,
) -> Iterator[Progress]:
    """A progress bar over ``total`` steps named ``label`` (``verb`` before it, ``unit`` after the count), on
    stderr unless a rich ``console`` is given; with ``enabled`` False, an inert :class:`Progress`. With
    ``complete`` the bar shows the job done when the block ends normally (stages never count their last).

    With ``log_every`` (seconds) and no terminal to draw the bar on (stderr is a file or a pipe), plain lines
    instead: ``rendering x.mp4: 45/3256 frames (1%), 0:00:03 elapsed, 0:03:40 left`` after the first second,
    then at most one every ``log_every`` seconds, and a last ``... done in 0:04:01`` when the block ends
    normally (none when it ends on an error or Ctrl+C: the caller says what happened)."""
    if not enabled:
        yield Progress()
        return
    from rich.console import Console

    if log_every is not None:
        con = console or Console(stderr=True)
        if not con.is_terminal:
            plain = _PlainProgress(con, total, label, verb, unit, log_every)
            yield plain
            if complete:
                plain.finish()
            return
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    from rich.progress import Progress as RichProgress

    head = f"[bold]{verb}[/] {{task.description}}" if verb else "{task.description}"
    columns = [TextColumn(head), BarColumn(), MofNCompleteColumn()]
    if unit:
        columns.append(TextColumn(unit))
    columns += [TimeElapsedColumn(), TimeRemainingColumn()]
    with RichProgress(*columns, console=console or Console(stderr=True), transient=transient) as bar:
        task = bar.add_task(label, total=total)
        yield Progress(bar, task)
        if complete:
            bar.update(task, completed=total)
