"""``augv campaign``: scenarios × seeds on a real Dask cluster, rows in Parquet, the report.

The cluster tests run real runs of small worlds (``campaign_worlds``) on a real
``LocalCluster`` of worker processes, or on a scheduler and two workers started here as their
own processes on 127.0.0.1; every process a test starts is ended, and checked gone.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import campaign_faults
import cloudpickle
import pyarrow.parquet as pq
import pytest
from campaign_worlds import alive, descendants, outcomes, write_worlds
from scipy.stats import binomtest

from augv.app.campaign import plan, runner
from augv.app.campaign.driver import Campaign, make_row, write_run_dir
from augv.app.campaign.report import by_family, markdown
from augv.app.campaign.rows import flatten, verdict
from augv.app.campaign.stats import share, wilson
from augv.app.campaign.store import read_rows, table, write_rows
from augv.app.campaign.worlds import describe
from augv.app.cli import main

ROOT = Path(__file__).resolve().parent.parent
# a bound on a hang, not a measurement: the cluster tests took one to five minutes each on a
# shared two-core machine
CLUSTER_TEST_BOUND_S = 900


def _quiet(*_: object) -> None:
    """A campaign display that shows nothing."""


# --- the statistics -----------------------------------------------------------------------------


def _textbook(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson (1927), as the textbooks write it: the roots in p of (p̂ - p)² = z² p(1-p)/n."""
    ph = k / n
    a = 1 + z * z / n
    b = -(2 * ph + z * z / n)
    c = ph * ph
    d = math.sqrt(b * b - 4 * a * c)
    return (-b - d) / (2 * a), (-b + d) / (2 * a)


@pytest.mark.parametrize("k,n", [(0, 1), (0, 10), (1, 10), (5, 10), (9, 10), (10, 10),
                                 (3, 37), (199, 200), (0, 2000), (1234, 5000)])
def test_wilson_interval_is_the_textbook_one_and_scipys(k: int, n: int) -> None:
    low, high = wilson(k, n)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert low == pytest.approx(ci.low, abs=1e-12)
    assert high == pytest.approx(ci.high, abs=1e-12)
    t_low, t_high = _textbook(k, n)
    assert low == pytest.approx(max(0.0, t_low), abs=1e-12)
    assert high == pytest.approx(min(1.0, t_high), abs=1e-12)


def test_wilson_known_values() -> None:
    # Newcombe (1998), Table I: 0/10 -> [0, 0.2775]; 1/29 -> [0.0061, 0.1718]; 81/263 ->
    # [0.2553, 0.3662]
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=5e-5)
    assert wilson(1, 29) == pytest.approx((0.0061, 0.1718), abs=5e-5)
    assert wilson(81, 263) == pytest.approx((0.2553, 0.3662), abs=5e-5)
    assert share(0, 0).text() == "–"
    assert share(7, 10).text() == "7/10 = 70.0 % [39.7, 89.2]"
    with pytest.raises(ValueError):
        wilson(3, 2)


# --- rows, Parquet, the report ------------------------------------------------------------------


def test_every_summary_key_becomes_a_column_and_rows_of_any_keys_share_a_file(
        tmp_path: Path) -> None:
    # keys nobody wrote code for: a new scalar, a nested table, a list, a number in one row and
    # text in another
    a = flatten({"ended": "collision", "collision": {"place_m": [3.0, 4.5], "part": "front"},
                 "stops": {"NO_PATH": 3}, "stuck_reason": None, "odd": 1})
    b = flatten({"ended": "stuck", "stuck_reason": "NO_PATH", "stops": {"STARTUP": 1},
                 "odd": "text", "nan": float("nan")})
    assert a["collision_place_m"] == "[3.0, 4.5]" and a["collision_part"] == "front"
    assert a["stops_NO_PATH"] == 3 and b["stops_STARTUP"] == 1 and b["nan"] is None
    path = tmp_path / "runs.parquet"
    write_rows(path, [a, b])
    back = read_rows(path)
    assert back[0]["collision_part"] == "front" and back[1]["stuck_reason"] == "NO_PATH"
    assert back[0]["stops_STARTUP"] is None and back[1]["stops_NO_PATH"] is None
    assert [r["odd"] for r in back] == ["1", '"text"']  # one type for the column: JSON text
    assert set(table([a, b]).column_names) == set(a) | set(b)  # type: ignore[attr-defined]


def _row(family: str, expect: str | None, **summary: object) -> dict[str, object]:
    row: dict[str, object] = {"row": 0, "run": f"{family}-x", "family": family,
                              "expect": expect, "lateral_margin_m": 0.3, "error": None,
                              "collisions": 0, "ended": "arrived", "arrived": True,
                              "final_stop_reason": "ARRIVED", "min_clearance_m": 1.0}
    row.update(summary)
    row["verdict"], row["verdict_reason"] = verdict(row)
    return row


def test_verdicts() -> None:
    assert _row("a", "arrive")["verdict"] == "pass"
    assert _row("a", "arrive", ended="time_limit", arrived=False,
                final_stop_reason="NO_PATH")["verdict"] == "fail"
    assert _row("a", "arrive", collisions=1)["verdict_reason"].startswith("contact")
    assert _row("s", "stop", ended="stuck", arrived=False)["verdict"] == "pass"
    assert _row("s", "stop", ended="time_limit", arrived=False,
                final_stop_reason="NO_PATH")["verdict"] == "pass"
    assert _row("s", "stop")["verdict"] == "fail"  # it drove to the end
    assert _row("s", "stop", ended="time_limit", arrived=False,
                final_stop_reason="NONE")["verdict"] == "fail"  # still driving
    assert _row("n", None, ended="time_limit", arrived=False)["verdict"] == "pass"
    assert _row("n", None, error="timeout: past")["verdict"] == "error"


def test_report_states_each_rate_with_its_wilson_interval() -> None:
    rows = [_row("road", "arrive", row=i) for i in range(7)]
    rows += [_row("road", "arrive", row=7 + i, ended="time_limit", arrived=False,
                  final_stop_reason="NO_PATH", min_clearance_m=0.1 * (i + 1)) for i in range(3)]
    rows += [_row("wall", "stop", row=10 + i, ended="stuck", arrived=False,
                  final_stop_reason="NO_PATH", min_clearance_m=None) for i in range(4)]
    rows += [_row("wall", "stop", row=14, collisions=2, min_clearance_m=0.0)]
    rows += [_row("wall", "stop", row=15, error="worker died running it: KilledWorker")]
    figs = {f.name: f for f in by_family(rows)}
    assert (figs["road"].arrival.k, figs["road"].arrival.n) == (7, 10)
    assert (figs["wall"].clean_stop.k, figs["wall"].clean_stop.n) == (4, 5)
    assert (figs["all"].contact.k, figs["all"].contact.n) == (1, 15)
    # least clearance >= 0.3 m: 7 road runs at 1.0, 1 at 0.3, 4 with nothing near; >= 0.15 m:
    # and the one at 0.2
    assert figs["all"].keeps_margin.k == 12 and figs["all"].keeps_half_margin.k == 13
    text = markdown("out/c", rows, [])
    assert "| road | 10 | 0 | 7/10 = 70.0 % [39.7, 89.2] |" in text
    assert "4/5 = 80.0 % [37.6, 96.4]" in text  # wall's clean stops
    assert "1/15 = 6.7 % [1.2, 29.8]" in text  # all runs' contacts
    assert "`augv campaign rerun out/c 14`" in text  # the contact, with its rerun
    assert "### Errors (1)" in text and "KilledWorker" in text
    assert "### Failed arrivals (3)" in text


def test_a_world_with_a_generators_marks_loads_and_its_marks_become_columns(
        tmp_path: Path) -> None:
    clear, _, walled = write_worlds(tmp_path)
    w = describe(walled)
    assert (w.name, w.family, w.expect, w.time_limit_s) == ("walled", "wall", "stop", 12.0)
    cols = w.columns()
    assert cols["gen_index"] == 2 and cols["gen_length_m"] == 30.0 and cols["gen_seed"] == 7
    bad = tmp_path / "bad.toml"
    bad.write_text(clear.read_text().replace('expect = "arrive"', 'expect = "maybe"'))
    with pytest.raises(Exception, match=r"bad.toml: key 'expect' = 'maybe'"):
        describe(bad)
    bad.write_text(clear.read_text().replace("width_m = 7.0", "width_m = -7.0"))
    with pytest.raises(Exception, match=r"bad.toml.*width_m"):  # the file's own name
        describe(bad)


def test_a_rerun_that_differs_is_reported_as_non_determinism(tmp_path: Path) -> None:
    row = {"run": "x-seed1", "summary_json": json.dumps(
        {"arrived": True, "collisions": 0, "frame_ms": {"median": 3.0}})}
    write_run_dir(tmp_path, row, {"summary": {"arrived": True, "collisions": 0,
                                              "frame_ms": {"median": 9.0}},
                                  "files": {"summary.json": b"{}"}})
    assert row["rerun_matches"] is True  # the frame step's wall time is not compared
    write_run_dir(tmp_path, row, {"summary": {"arrived": False, "collisions": 0},
                                  "files": {"summary.json": b"{}"}})
    assert row["rerun_matches"] is False
    assert row["rerun_differences"] == "arrived: True -> False"
    assert (tmp_path / "runs" / "x-seed1" / "summary.json").is_file()


def test_a_folder_with_files_in_it_is_refused_without_resume_or_force(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "c"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    assert main(["campaign", "paper-fig8", "--out", str(out)]) == 2
    assert "is not empty: give --resume" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine\n"


def test_family_needs_the_generator(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["campaign", "--family", "no-such-family", "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert code == 2 and "--family" in err and "Traceback" not in err
    try:
        from augv.world.generate import FAMILIES
    except ImportError:
        assert "augv.world.generate" in err and "not in this install" in err
    else:
        assert "no such family" in err and all(name in err for name in FAMILIES)


# --- on a local cluster -------------------------------------------------------------------------


def _rows(out: Path) -> list[dict[str, object]]:
    return sorted(read_rows(out / "runs.parquet"), key=lambda r: int(r["row"]))  # type: ignore[call-overload]


@pytest.mark.timeout(CLUSTER_TEST_BOUND_S)
def test_a_local_campaign_resumes_and_reruns(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    worlds = write_worlds(tmp_path / "worlds")
    # a world whose expectation is wrong: it arrives where it should stop, so its runs fail and
    # keep their run directories
    wrong = tmp_path / "worlds" / "wrong.toml"
    wrong.write_text(worlds[0].read_text().replace('name = "clear"', 'name = "wrong"')
                     .replace('expect = "arrive"', 'expect = "stop"'))
    out = tmp_path / "c"
    argv = ["campaign", str(tmp_path / "worlds"), "--seeds", "2", "--out", str(out),
            "--workers", "2"]
    before = descendants(os.getpid())
    assert main(argv) == 1  # the wrong world's runs failed
    # the local cluster is gone
    assert alive(descendants(os.getpid()) - before, tracker=False) == []
    rows = _rows(out)
    assert [r["run"] for r in rows] == [
        "beside-seed1", "beside-seed2", "clear-seed1", "clear-seed2", "walled-seed1",
        "walled-seed2", "wrong-seed1", "wrong-seed2"]
    verdicts = {r["run"]: r["verdict"] for r in rows}
    assert verdicts == {**{r["run"]: "pass" for r in rows[:6]}, "wrong-seed1": "fail",
                        "wrong-seed2": "fail"}, [(r["run"], r["verdict_reason"]) for r in rows]
    for r in rows:
        assert r["error"] is None and r["augv_version"] and r["worker"].startswith("tcp://")
        assert r["expect"] in ("arrive", "stop") and r["gen_version"] == 1
        assert r["family"] in ("road", "wall") and isinstance(r["wall_s"], float)
    walled = next(r for r in rows if r["run"] == "walled-seed1")
    assert walled["ended"] == "time_limit" and walled["final_stop_reason"] == "NO_PATH"
    assert walled["collisions"] == 0 and walled["min_clearance_m"] > 0.3
    for r in rows[6:]:  # the failed runs, recorded again: the same summary
        assert r["run_dir"] == f"runs/{r['run']}" and r["rerun_matches"] is True
        folder = out / str(r["run_dir"])
        names = {p.name for p in folder.iterdir()}
        assert {"summary.json", "run.mcap", f"wrong-seed{r['seed']}-world.png",
                f"wrong-seed{r['seed']}-timeline.png"} <= names
    report = (out / "report.md").read_text()
    assert "| **all** | 8 | 0 |" in report and "### Failed stops (2)" in report
    assert (out / "report-clearance.png").stat().st_size > 1000

    # an interrupted campaign: two rows lost; --resume runs those two and no other
    keep = [r for r in rows if r["run"] not in ("clear-seed2", "walled-seed1")]
    write_rows(out / "runs.parquet", keep)
    capsys.readouterr()
    assert main(["campaign", "--resume", "--out", str(out), "--workers", "1"]) == 1
    assert "2 runs to do" in capsys.readouterr().err
    again = _rows(out)
    assert [r["run"] for r in again] == [r["run"] for r in rows]
    for old, new in zip(rows, again, strict=True):
        same = ("worker", "wall_s", "summary_json")
        if old["run"] in ("clear-seed2", "walled-seed1"):
            assert new["wall_s"] != old["wall_s"]  # run again
            assert outcomes([new]) == outcomes([old])
        else:
            assert {k: new[k] for k in same} == {k: old[k] for k in same}

    # a rerun of one row from the Parquet file alone
    capsys.readouterr()
    assert main(["campaign", "rerun", str(out), "4"]) == 0
    said = capsys.readouterr().out
    assert "row 4 reproduced" in said and (out / "runs" / "walled-seed1" / "run.mcap").is_file()
    assert main(["campaign", "--rerun", "beside-seed2", "--out", str(out)]) == 0
    assert main(["campaign", "report", str(out)]) == 0


def _faulty_campaign(tmp_path: Path, worlds: int, seeds: int, workers: int,
                     run: runner.RunFn, changes: dict[int, dict[str, float]],
                     ) -> list[dict[str, object]]:
    """A campaign whose workers run ``run``, with ``changes`` made to the tasks of some rows."""
    files = write_worlds(tmp_path / "w", limit=6.0)[:worlds]
    described = {str(w.path): w for w in map(describe, files)}
    tasks = plan.tasks(list(described.values()), seeds, 1, None, None, None)
    for row, change in changes.items():
        tasks[row] = dataclasses.replace(tasks[row], **change)
    cloudpickle.register_pickle_by_value(campaign_faults)
    (tmp_path / "c").mkdir()
    c = Campaign(out=tmp_path / "c", tasks=tasks, worlds=described, workers=workers, run=run)
    assert c.run_all(_quiet).done == len(tasks)
    rows = _rows(tmp_path / "c")
    assert len(rows) == len(tasks)
    return rows


@pytest.mark.timeout(CLUSTER_TEST_BOUND_S)
def test_dead_workers_and_runs_past_their_cap_become_error_rows(tmp_path: Path) -> None:
    # row 1: the worker process dies, every time; row 3: a run past its 0.05 s cap (the run,
    # its kernels loaded by the worker's warm-up before its clock, takes over half a second of
    # CPU)
    rows = _faulty_campaign(tmp_path, 3, 2, 2, campaign_faults.die_on_row,
                            {3: {"timeout_s": 0.05}})
    assert str(rows[1]["error"]).startswith("worker died running it (KilledWorker)")
    assert str(rows[3]["error"]).startswith("timeout: past its wall-clock cap of 0.05 s")
    assert rows[1]["verdict"] == rows[3]["verdict"] == "error"
    for i in (0, 2, 4, 5):
        assert rows[i]["error"] is None and rows[i]["summary_json"], rows[i]["error"]


@pytest.mark.timeout(CLUSTER_TEST_BOUND_S)
def test_a_run_stuck_inside_a_step_is_ended_by_the_watchdog(tmp_path: Path) -> None:
    rows = _faulty_campaign(tmp_path, 2, 1, 1, campaign_faults.hang_on_row,
                            {1: {"hard_cap_s": 3.0}})
    assert rows[0]["error"] is None
    assert str(rows[1]["error"]).startswith("worker died running it (KilledWorker)")


@pytest.mark.timeout(CLUSTER_TEST_BOUND_S)
@pytest.mark.parametrize(("sig", "to_group", "code"), [
    (signal.SIGINT, True, 130),  # a terminal's Ctrl-C reaches the whole group
    (signal.SIGTERM, False, 143),  # kill, timeout(1): the campaign's process alone
])
def test_ctrl_c_leaves_no_process_and_the_rows_so_far(tmp_path: Path, sig: int, to_group: bool,
                                                      code: int) -> None:
    write_worlds(tmp_path / "w")
    out = tmp_path / "c"
    proc = subprocess.Popen(
        [sys.executable, "-m", "augv", "campaign", str(tmp_path / "w"), "--seeds", "20",
         "--out", str(out), "--workers", "2"],
        cwd=ROOT, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    children: set[int] = set()
    try:
        deadline = time.monotonic() + 240
        while not (out / "runs.parquet").exists() and time.monotonic() < deadline:
            children |= descendants(proc.pid)
            time.sleep(0.2)
        children |= descendants(proc.pid)
        assert (out / "runs.parquet").exists(), "no row within 240 s"
        assert len(children) >= 2  # the two workers (and whatever multiprocessing adds)
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        # that it ends is the point, not how soon: the workers' runs and the cluster's shutdown
        # took over 60 s on this machine under a load of 10
        _, err = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == code, err
    assert "interrupted" in err and "--resume goes on" in err and "Traceback" not in err
    time.sleep(0.5)
    assert alive(children) == []
    table_ = pq.read_table(out / "runs.parquet")
    assert 1 <= table_.num_rows < 60
    assert all(r["summary_json"] for r in table_.to_pylist())


# --- on a cluster started by hand ---------------------------------------------------------------


def _start(argv: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


@pytest.mark.slow
@pytest.mark.timeout(2 * CLUSTER_TEST_BOUND_S)
def test_a_scheduler_and_two_workers_give_the_local_outcomes(tmp_path: Path) -> None:
    write_worlds(tmp_path / "w")
    # the dask command through this interpreter: a venv that reuses another's packages has no
    # dask script of its own beside its python
    dask = [sys.executable, "-m", "dask"]
    env = {**os.environ, "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR",
                                                           str(ROOT / ".numba_cache"))}
    sched_file = tmp_path / "scheduler.json"
    procs = [_start([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(sched_file)], env)]
    started: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(_start([*dask, "worker", "--scheduler-file", str(sched_file),
                                 "--nthreads", "1", "--no-dashboard", "--name", f"w{i}",
                                 "--host", "127.0.0.1"], env))
        remote, local = tmp_path / "remote", tmp_path / "local"
        common = [str(tmp_path / "w"), "--seeds", "7", "--seed", "1"]
        cp = subprocess.run([sys.executable, "-m", "augv", "campaign", *common, "--out",
                             str(remote), "--scheduler", address], cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=900)
        for p in procs:
            started |= {p.pid} | descendants(p.pid)
        assert cp.returncode == 0, cp.stderr
        assert main(["campaign", *common, "--out", str(local), "--workers", "2"]) == 0
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    time.sleep(0.5)
    assert alive(started) == []
    remote_rows, local_rows = _rows(remote), _rows(local)
    assert len(remote_rows) == 21
    workers = {r["worker"] for r in remote_rows}
    assert len(workers) == 2, workers  # both workers ran some
    assert outcomes(remote_rows) == outcomes(local_rows)


def test_a_row_carries_the_world_the_run_and_every_summary_key(tmp_path: Path) -> None:
    world = describe(write_worlds(tmp_path)[1])
    task = plan.tasks([world], 1, 5, None, None, None)[0]
    summary = {"scenario": "beside", "seed": 5, "ended": "stuck", "stuck_reason": "NO_PATH",
               "collisions": 0, "arrived": False, "final_stop_reason": "NO_PATH",
               "collision": {"part": None}, "frame_ms": {"median": 2.0}}
    row = make_row(task, world, {"summary": summary, "error": None, "worker": "tcp://w:1",
                                 "wall_s": 1.5, "augv_version": "0.1.0", "git_commit": "abc",
                                 "time_limit_s": 12.0, "lateral_margin_m": 0.3})
    assert (row["run"], row["seed"], row["family"], row["expect"]) == (
        "beside-seed5", 5, "road", "arrive")
    assert row["stuck_reason"] == "NO_PATH" and row["collision_part"] is None
    assert row["frame_ms_median"] == 2.0 and row["gen_length_m"] == 20.0
    assert json.loads(str(row["summary_json"])) == summary
    assert row["verdict"] == "fail" and "did not arrive: ended stuck" in str(row["verdict_reason"])
    assert task.timeout_s == 120.0 + 12.0 and task.hard_cap_s == 2 * 132.0 + 60.0


KERNEL_MODULES = ("augv.core.costmap", "augv.core.estimator", "augv.core.fusion",
                  "augv.core.guidance", "augv.core.mdt", "augv.core.mounts", "augv.core.odometry",
                  "augv.core.planner", "augv.core.frame", "augv.world.raycast")


def _overloads() -> dict[str, int]:
    """How many typed versions each Numba kernel holds: one more is a compilation or a load
    from the cache."""
    import importlib

    out: dict[str, int] = {}
    for name in KERNEL_MODULES:
        for attr, value in vars(importlib.import_module(name)).items():
            if hasattr(value, "overloads") and hasattr(value, "py_func"):
                out[f"{name}.{attr}"] = len(value.overloads)
    return out


def test_a_workers_warm_up_comes_before_its_first_runs_clock(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker's first run starts its clock after the warm-up, and compiles or loads no
    kernel itself; a warm-up that fails is left to the run to report, and tried again."""
    world = describe(write_worlds(tmp_path, limit=6.0)[1])
    task = plan.tasks([world], 1, 1, None, None, None)[0]
    monkeypatch.setattr(runner, "_warmed", False)
    gone = runner.execute(dataclasses.replace(task, scenario_path=str(tmp_path / "gone.toml")))
    assert "gone.toml" in str(gone["error"]) and runner._warmed is False
    seen: list[tuple[bool, dict[str, int]]] = []

    def run(t: plan.Task, deadline: float | None) -> tuple[dict[str, object],
                                                           dict[str, object]]:
        seen.append((runner._warmed, _overloads()))
        return runner.summary_of(t, deadline)

    result = runner.execute(task, run)
    assert result["error"] is None and result["summary"]
    warmed, before = seen[0]
    assert warmed, "the run's clock started before the warm-up"
    assert sum(before.values()) > 10  # the kernels are found
    grew = {k: (before.get(k, 0), v) for k, v in _overloads().items() if v != before.get(k, 0)}
    assert grew == {}, f"kernels first run inside the timed run: {grew}"


def test_generated_families_are_written_into_the_campaign_and_planned(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Against the generator's interface (FAMILIES, generate(family, count, seed, out_dir)),
    with a stand-in generator: the files land in the campaign's worlds/ and their marks in the
    plan."""
    import types

    from campaign_worlds import SHORT

    def generate(family: str, count: int, seed: int, out_dir: Path) -> list[Path]:
        out = []
        for i in range(count):
            p = out_dir / f"{family}-s{seed}-{i:04d}.toml"
            p.write_text(SHORT.format(name=p.stem, expect="arrive", limit=9.0, obstacle="",
                                      family=family, index=i, length=10.0 + i))
            out.append(p)
        return out

    fake = types.ModuleType("augv.world.generate")
    fake.FAMILIES = {"lanes": types.SimpleNamespace(name="lanes", description="x")}  # type: ignore[attr-defined]
    fake.generate = generate  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "augv.world.generate", fake)
    with pytest.raises(Exception, match="--family ruts: no such family: allowed is one of lanes"):
        plan.check_families(["ruts"])
    files = plan.generated_files(["lanes"], 3, 42, tmp_path / "c" / plan.WORLDS_FOLDER)
    assert [f.name for f in files] == [f"lanes-s42-000{i}.toml" for i in range(3)]
    worlds = [describe(f) for f in files]
    tasks = plan.tasks(worlds, 2, None, None, None, None)
    assert [t.run for t in tasks[:3]] == ["lanes-s42-0000-seed1", "lanes-s42-0000-seed2",
                                          "lanes-s42-0001-seed1"]
    assert {w.family for w in worlds} == {"lanes"}
    assert [w.columns()["gen_length_m"] for w in worlds] == [10.0, 11.0, 12.0]
