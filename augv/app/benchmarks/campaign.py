"""``augv bench campaign``: how a campaign's throughput grows with its workers.

A minute (20 s with ``--quick``) of campaign on a local cluster of one worker process, then of
two, on a fixed set of short runs (the shipped ``paper-fig8``, ``estop``, ``narrow-road`` and
``dead-end``, each cut to 15 simulated seconds, seeds from 1 on): runs a minute for each and
the ratio of two workers' to one's; and runs a minute of the workers' own CPU time, which
depends less on what else the machine is doing. Each cluster is started and every worker has
loaded the Numba kernels (one short run each) before the clock starts; the runs still in
flight when the minute is up are finished and counted, over the time they took. On a machine
with two cores shared with other work the ratio is the share of a second core the campaign
got.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from augv.app.benchmarks import Progress, silent
from augv.app.campaign import cluster, plan
from augv.app.campaign.driver import Campaign
from augv.app.campaign.runner import execute
from augv.app.campaign.worlds import describe
from augv.world.scenario import scenario_path

TARGET = "campaign"
SCENARIOS = ("paper-fig8", "estop", "narrow-road", "dead-end")
TIME_LIMIT_S = 15.0
SEEDS = 1000  # more than a minute can run


def _nothing(*_: object) -> None:
    """A display that shows nothing."""


def _warm(client: object) -> None:
    """One short run on every worker: each loads (or compiles) the kernels before the clock."""
    world = describe(scenario_path(SCENARIOS[0]))
    task = plan.tasks([world], 1, 1, None, 2.0, None)[0]
    futures = [client.submit(execute, task, workers=[w], allow_other_workers=False,  # type: ignore[attr-defined]
                             pure=False) for w in client.nthreads()]  # type: ignore[attr-defined]
    for f in futures:
        f.result()


def rate(workers: int, seconds: float, progress: Progress) -> dict[str, object]:
    worlds = {str(w.path): w for w in (describe(scenario_path(n)) for n in SCENARIOS)}
    tasks = plan.tasks(list(worlds.values()), SEEDS, 1, None, TIME_LIMIT_S, None)
    # interleaved: every scenario in turn, seed by seed
    order = sorted(tasks, key=lambda t: (t.seed, t.scenario_path))
    with tempfile.TemporaryDirectory(prefix="augv-bench-campaign-") as tmp, \
            cluster.connect(workers, None) as client:
        progress(f"{workers} worker(s): loading the kernels in each")
        _warm(client)
        progress(f"{workers} worker(s): {seconds:.0f} s of runs")
        c = Campaign(out=Path(tmp), tasks=order, worlds=worlds, workers=workers,
                     record_failed=False)
        t0 = time.monotonic()
        c.submit_until = t0 + seconds
        done = c.run_on(client, _nothing, order)
        took = time.monotonic() - t0
        cpu = sum(float(r.get("cpu_s") or 0.0) for r in c.rows.values())  # type: ignore[arg-type]
    return {"name": f"campaign, {workers} local worker(s)", "workers": workers,
            "runs": done.done, "errors": done.errors, "seconds": round(took, 1),
            "runs_per_minute": 60.0 * done.done / took,
            "runs_per_worker_cpu_minute": 60.0 * done.done / cpu if cpu else None}


def run(quick: bool, progress: Progress = silent) -> Iterator[dict[str, object]]:
    seconds = 20.0 if quick else 60.0
    one = rate(1, seconds, progress)
    yield one
    two = rate(2, seconds, progress)
    yield two
    yield {"name": "campaign: 2 workers against 1", "ratio":
           float(two["runs_per_minute"]) / float(one["runs_per_minute"])}  # type: ignore[arg-type]
