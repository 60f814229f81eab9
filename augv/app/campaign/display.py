"""A campaign's progress as a person sees it: a bar on a terminal (rich), a line every ten
seconds elsewhere (done/total, failures so far, runs a minute)."""

from __future__ import annotations

import sys
import time
from typing import Any

from augv.app.campaign.driver import Progress

LINE_EVERY_S = 10.0


def summary_line(p: Progress) -> str:
    return (f"{p.done}/{p.total} runs, {p.failed} failed, {p.errors} errors, "
            f"{p.runs_per_minute():.1f} runs/min")


class Display:
    """Call it with the progress as often as you like; ``close`` at the end."""

    def __init__(self, title: str, total: int) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.title = title
        self.bar: Any = None
        self.next_line_s = time.monotonic() + LINE_EVERY_S
        if self.console.is_terminal:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                MofNCompleteColumn(), TextColumn("{task.fields[state]}"),
                                TimeElapsedColumn(), console=self.console)
            self.task = self.bar.add_task(title, total=max(1, total), state="starting")
            self.bar.start()

    def __call__(self, p: Progress) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=p.done,
                            state=f"{p.failed} failed, {p.errors} errors, "
                            f"{p.runs_per_minute():.1f} runs/min")
        elif time.monotonic() >= self.next_line_s:
            print(f"augv campaign: {summary_line(p)}", file=sys.stderr, flush=True)
            self.next_line_s = time.monotonic() + LINE_EVERY_S

    def close(self, p: Progress | None = None) -> None:
        if self.bar is not None:
            if p is not None:
                self(p)
            self.bar.stop()
            self.bar = None
