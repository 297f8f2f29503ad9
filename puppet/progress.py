"""The one progress display for long work (reading, fitting, rendering, exporting, recording).

A :func:`progress` block shows a rich bar on stderr when asked to (and a terminal is there to see it), and
costs nothing otherwise, so library code can report progress without knowing who is watching.
"""

from __future__ import annotations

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
) -> Iterator[Progress]:
    """A progress bar over ``total`` steps named ``label`` (``verb`` before it, ``unit`` after the count), on
    stderr unless a rich ``console`` is given; with ``enabled`` False, an inert :class:`Progress`. With
    ``complete`` the bar shows the job done when the block ends normally (stages never count their last)."""
    if not enabled:
        yield Progress()
        return
    from rich.console import Console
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
