"""A campaign's report: ``report.md`` and its pictures, from ``runs.parquet`` alone.

Per family and over all runs: the runs, the arrival rate among worlds that expect an arrival,
the clean-stop rate among worlds that expect a stop, the contact rate, each with its 95 % Wilson
score interval (:mod:`augv.app.campaign.stats`); the least clearance of the body to anything it
must not meet, as a histogram per family and as the shares of runs that kept the configured
lateral margin and half of it; and the worst runs (lowest clearance, contacts, stuck, failed
arrivals, errors, non-determinism), each with the command that reruns it.

Rows with an error (no result) count in ``runs`` and ``errors`` only. A world without
``expect`` counts in the contact rate and the clearance only. A run with nothing within reach
(least clearance null) kept every margin.
"""

from __future__ import annotations

import math
import shlex
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from augv.app.campaign.rows import arrived, clean_stop, contact
from augv.app.campaign.stats import Share, share
from augv.app.campaign.store import RUNS_FILE, read_rows
from augv.core.errors import AugvError

REPORT_FILE = "report.md"
CLEARANCE_PNG = "report-clearance.png"
RATES_PNG = "report-rates.png"
WORST = 10  # runs listed per kind
CLEARANCE_TOP_M = 5.0  # the histogram's last bin holds everything beyond

Row = Mapping[str, object]


@dataclass(frozen=True)
class Figures:
    """One family's (or all runs') figures."""

    name: str
    runs: int
    errors: int
    arrival: Share
    clean_stop: Share
    contact: Share
    keeps_margin: Share
    keeps_half_margin: Share
    clearances: tuple[float, ...]  # the finite least clearances
    nothing_near: int  # runs with nothing within reach
    margin_m: float | None  # the lateral margin most of the runs had


def _clearance(row: Row) -> float | None:
    v = row.get("min_clearance_m")
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def _keeps(row: Row, fraction: float) -> bool:
    c = _clearance(row)
    margin = row.get("lateral_margin_m")
    if c is None:
        return True
    return isinstance(margin, int | float) and c >= fraction * float(margin) - 1e-9


def figures(name: str, rows: Sequence[Row]) -> Figures:
    ok = [r for r in rows if not r.get("error")]
    arrive = [r for r in ok if r.get("expect") == "arrive"]
    stop = [r for r in ok if r.get("expect") == "stop"]
    clear = [c for r in ok if (c := _clearance(r)) is not None]
    return Figures(
        name=name, runs=len(rows), errors=len(rows) - len(ok),
        arrival=share(sum(arrived(r) for r in arrive), len(arrive)),
        clean_stop=share(sum(clean_stop(r) for r in stop), len(stop)),
        contact=share(sum(contact(r) for r in ok), len(ok)),
        keeps_margin=share(sum(_keeps(r, 1.0) for r in ok), len(ok)),
        keeps_half_margin=share(sum(_keeps(r, 0.5) for r in ok), len(ok)),
        clearances=tuple(clear), nothing_near=len(ok) - len(clear),
        margin_m=_most_common_margin(ok),
    )


def _most_common_margin(rows: Sequence[Row]) -> float | None:
    margins = [float(m) for r in rows if isinstance(m := r.get("lateral_margin_m"), int | float)]
    return max(set(margins), key=margins.count) if margins else None


def by_family(rows: Sequence[Row]) -> list[Figures]:
    """Each family's figures (by name), then all runs' (``all``)."""
    groups: dict[str, list[Row]] = defaultdict(list)
    for r in rows:
        groups[str(r.get("family") or "-")].append(r)
    return [figures(f, groups[f]) for f in sorted(groups)] + [figures("all", rows)]


def _rerun(folder: str, row: Row) -> str:
    return f"`augv campaign rerun {shlex.quote(folder)} {row.get('row')}`"


def _run_line(folder: str, row: Row, what: str) -> str:
    keep = f", run directory `{row['run_dir']}`" if row.get("run_dir") else ""
    return (f"- row {row.get('row')} `{row.get('run')}` ({row.get('family')}): {what}{keep}; "
            f"{_rerun(folder, row)}")


def worst_runs(folder: str, rows: Sequence[Row]) -> list[str]:
    """The worst runs, by kind, as Markdown lines."""
    ok = [r for r in rows if not r.get("error")]
    kinds: list[tuple[str, list[tuple[Row, str]]]] = []
    lowest = sorted((r for r in ok if _clearance(r) is not None),
                    key=lambda r: _clearance(r) or 0.0)
    kinds.append(("Lowest least clearance", [
        (r, f"least clearance {_clearance(r):.3f} m (margin {r.get('lateral_margin_m')} m)")
        for r in lowest[:WORST]]))
    kinds.append(("Contacts", [(r, f"{r.get('collisions')} collisions, least clearance "
                                f"{_clearance(r)} m") for r in ok if contact(r)]))
    kinds.append(("Stuck", [(r, f"stuck: {r.get('stuck_reason') or r.get('final_stop_reason')}")
                            for r in ok if r.get("ended") == "stuck"]))
    kinds.append(("Failed arrivals", [
        (r, f"expected to arrive; ended {r.get('ended')}, {r.get('waypoints_reached')}/"
            f"{r.get('waypoints_total')} waypoints, final stop {r.get('final_stop_reason')}")
        for r in ok if r.get("expect") == "arrive" and not arrived(r)]))
    kinds.append(("Failed stops", [
        (r, f"expected to stop; ended {r.get('ended')}, final stop {r.get('final_stop_reason')}")
        for r in ok if r.get("expect") == "stop" and not clean_stop(r)]))
    kinds.append(("Non-deterministic (the recorded rerun differed)", [
        (r, str(r.get("rerun_differences"))) for r in ok if r.get("rerun_matches") is False]))
    kinds.append(("Errors", [(r, str(r.get("error")).splitlines()[0])
                             for r in rows if r.get("error")]))
    out = []
    for title, items in kinds:
        out += [f"### {title} ({len(items)})", ""]
        out += [_run_line(folder, r, what) for r, what in items[:WORST]] or ["none"]
        if len(items) > WORST:
            out.append(f"- and {len(items) - WORST} more")
        out.append("")
    return out


def markdown(folder: str, rows: Sequence[Row], pictures: Sequence[str], note: str = "") -> str:
    figs = by_family(rows)
    versions = sorted({f"{r.get('augv_version')} ({r.get('git_commit') or 'no git commit'})"
                       for r in rows if r.get("augv_version")})
    lines = [f"# Campaign {folder}", "",
             f"{len(rows)} runs of {len({r.get('scenario_path') for r in rows})} worlds, augv "
             + (", ".join(versions) or "-") + ". Rates with their 95 % Wilson score interval "
             "in brackets; rows with an error count in runs and errors only.", "",
             "| family | runs | errors | arrived (expect arrive) | clean stop (expect stop) "
             "| contact | least clearance >= margin | >= half the margin |",
             "|---|---|---|---|---|---|---|---|"]
    for f in figs:
        name = "**all**" if f.name == "all" else f.name
        lines.append(f"| {name} | {f.runs} | {f.errors} | {f.arrival.text()} | "
                     f"{f.clean_stop.text()} | {f.contact.text()} | {f.keeps_margin.text()} | "
                     f"{f.keeps_half_margin.text()} |")
    lines += ["", "## Least clearance", "",
              "| family | runs | with something in reach | min (m) | median (m) |",
              "|---|---|---|---|---|"]
    for f in figs:
        c = sorted(f.clearances)
        lo = f"{c[0]:.3f}" if c else "–"
        med = f"{c[len(c) // 2]:.3f}" if c else "–"
        lines.append(f"| {f.name} | {f.runs - f.errors} | {len(c)} | {lo} | {med} |")
    lines.append("")
    lines += [f"![{p}]({p})" for p in pictures]
    if note:
        lines += ["", note]
    lines += ["", "## Worst runs", "", *worst_runs(folder, rows)]
    return "\n".join(lines) + "\n"


def draw(out: Path, figs: Sequence[Figures]) -> list[str]:
    """The clearance histograms and the rates with their intervals; the files' names."""
    from augv.app.views.render import _pyplot

    plt = _pyplot()
    fams = [f for f in figs if f.name != "all"] or list(figs)
    fig, axes = plt.subplots(len(fams), 1, figsize=(8, 1.0 + 2.2 * len(fams)), squeeze=False)
    bins = [i * 0.1 for i in range(int(CLEARANCE_TOP_M / 0.1) + 2)]
    for ax, f in zip(axes[:, 0], fams, strict=True):
        ax.hist([min(c, CLEARANCE_TOP_M + 0.05) for c in f.clearances], bins=bins,
                color="#1f77b4")
        ax.set_title(f"{f.name}: {len(f.clearances)} runs with something in reach, "
                     f"{f.nothing_near} without", fontsize=9)
        ax.set_ylabel("runs")
        ax.yaxis.get_major_locator().set_params(integer=True)
        if f.margin_m is not None:
            ax.axvline(f.margin_m, color="#d62728", ls="--", lw=1)
            ax.axvline(f.margin_m / 2, color="#ff7f0e", ls=":", lw=1)
    axes[-1, 0].set_xlabel(f"least clearance of the body (m; the last bin: beyond "
                           f"{CLEARANCE_TOP_M:g} m); dashed: the lateral margin, dotted: half")
    fig.tight_layout()
    fig.savefig(out / CLEARANCE_PNG, dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.45 * len(figs) * 3))
    labels, y = [], 0.0
    colours = {"arrived": "#2ca02c", "clean stop": "#1f77b4", "contact": "#d62728"}
    for f in figs:
        for what, s in (("arrived", f.arrival), ("clean stop", f.clean_stop),
                        ("contact", f.contact)):
            if not s.n:  # no world of the family expects it
                continue
            assert s.rate is not None and s.low is not None and s.high is not None
            ax.errorbar([100 * s.rate], [y], xerr=[[100 * (s.rate - s.low)],
                                                   [100 * (s.high - s.rate)]],
                        fmt="o", color=colours[what], capsize=3)
            labels.append(f"{f.name}: {what} ({s.k}/{s.n})")
            y += 1
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(-2, 102)
    ax.set_xlabel("% of runs, with the 95 % Wilson score interval")
    fig.tight_layout()
    fig.savefig(out / RATES_PNG, dpi=100)
    plt.close(fig)
    return [CLEARANCE_PNG, RATES_PNG]


def write_report(out: Path, label: str | None = None) -> Path:
    """Write ``report.md`` (and the pictures, where matplotlib is installed) into the campaign
    folder ``out``; returns the report's path."""
    rows = read_rows(out / RUNS_FILE)
    note = ""
    try:
        pictures = draw(out, by_family(rows)) if rows else []
    except AugvError as exc:  # matplotlib is the test extra's
        pictures, note = [], f"(no pictures: {exc})"
    path = out / REPORT_FILE
    path.write_text(markdown(label or str(out), rows, pictures, note))
    return path
