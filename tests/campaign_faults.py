"""What a campaign's workers run in the fault tests: the real run, except on chosen rows.

Each function has the signature of :data:`augv.app.campaign.runner.RunFn`; the tests hand one
to :class:`augv.app.campaign.driver.Campaign` (``run=``), and cloudpickle ships it to the
workers by value.
"""

from __future__ import annotations

import os
import time

from augv.app.campaign.plan import Task
from augv.app.campaign.runner import summary_of

DIE_ON_ROW = 1


def die_on_row(task: Task, deadline: float | None) -> tuple[dict[str, object], dict[str, object]]:
    """The worker process ends (as a segfault or the OOM killer would end it) on one row."""
    if task.row == DIE_ON_ROW:
        os._exit(3)
    return summary_of(task, deadline)


def hang_on_row(task: Task, deadline: float | None) -> tuple[dict[str, object], dict[str, object]]:
    """One row never comes back from inside a step: only the watchdog can end it."""
    if task.row == DIE_ON_ROW:
        time.sleep(3600)
    return summary_of(task, deadline)
