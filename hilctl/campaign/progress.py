"""A progress bar over a campaign's points, on stderr when it is a terminal (rich)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from hilctl.campaign.points import PointResult


@contextmanager
def progress_bar(total: int, description: str, enabled: bool = True) -> Iterator[Callable[[PointResult], None]]:
    """Yields the callback that advances the bar by one finished point; silent off a terminal."""
    if not enabled or not sys.stderr.isatty():
        yield lambda _result: None
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task(description, total=total)

        def advance(result: PointResult) -> None:
            bar.update(task, advance=1, description=f"{description} ({result.key})")

        yield advance
