"""A progress bar for long work (rich), usable as a ``callable(fraction)``."""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def progress_bar(label: str, disable: bool = False):
    """Yields update(fraction in [0, 1]).  Draws on stderr only when it is a
    terminal, or when forced; otherwise it stays silent (logs, CI)."""
    if disable or not sys.stderr.isatty():
        yield lambda f: None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), TimeRemainingColumn(), transient=True) as p:
        task = p.add_task(label, total=1.0)
        yield lambda f: p.update(task, completed=f)
