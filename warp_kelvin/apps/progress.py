"""Progress of a long command: a rich bar on a terminal, plain ``<unit> n/N`` lines in a pipe (what
farm log parsers read), nothing when quiet."""

import sys
from typing import Any, Self


class Progress:
    """``progress(done, total)`` after each unit of work; use it as a context manager.

    Args:
        quiet: print nothing.
        label: the bar's title on a terminal.
        unit: the word of the plain lines (``frame 3/48``); a repeated ``done`` is not printed again.
    """

    def __init__(self, *, quiet: bool, label: str, unit: str) -> None:
        self.quiet, self.label, self.unit = quiet, label, unit
        self.last: int | None = None
        self.bar: Any = None  # a rich Progress
        self.task: Any = None

    def __enter__(self) -> Self:
        if not self.quiet and sys.stderr.isatty():
            from rich.progress import Progress as Bar

            self.bar = Bar(transient=True)
            self.bar.start()
        return self

    def __call__(self, done: int, total: int) -> None:
        if self.quiet or done == self.last:
            return
        self.last = done
        if self.bar is not None:
            if self.task is None:
                self.task = self.bar.add_task(self.label, total=total)
            self.bar.update(self.task, completed=done)
        else:
            print(f"{self.unit} {done}/{total}", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()
