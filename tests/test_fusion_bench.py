"""The fusion benchmark measures what it says it does (figures are not asserted)."""

from __future__ import annotations

from augv.app.benchmarks import fusion as bench
from augv.core.fusion import FusionConfig, ScanStatus, fusion_update, new_fusion_state
from augv.core.mounts import default_scanners


def test_benchmark_scans_are_the_described_scene() -> None:
    scans = bench.bench_scans(10.0)
    assert scans["front"].n_beams == 361 and scans["terrain"].n_beams == 541
    state = new_fusion_state(FusionConfig())
    state, report = fusion_update(state, scans, speed_mps=5.0, yaw_rate_rps=0.05, now_s=10.0,
                                  cfg=FusionConfig(), scanners=default_scanners())
    front, terrain = report.scans["front"], report.scans["terrain"]
    assert front.status is ScanStatus.USED and terrain.status is ScanStatus.USED
    # the wall (and the box in front of it) over -14.5..14.5 degrees, no return elsewhere
    assert front.counts.obstacle == 59 and front.counts.no_return == 361 - 59
    # flat ground within 20 m over -72.5..72.5 degrees (2 m / (cos 72.5 sin 20) = 19.4 m), the
    # hole over -59.5..-20.5, nothing behind
    assert terrain.counts.below_ground == 79 and terrain.counts.ground == 291 - 79
    assert terrain.counts.no_return == 541 - 291


def test_benchmark_rows() -> None:
    rows = bench.measure_rows(5)
    assert [r["name"] for r in rows] == [
        "fusion_update (361 + 541 beams, ray clearing)",
        "sample_grid (75 x 75)",
        "frame core: fusion + sample + cost map + MDT",
        "reference: busy loop as long as the frame core's median",
    ]
    for r in rows:
        assert isinstance(r["median_ms"], float) and r["median_ms"] > 0
        assert r["p99_ms"] >= r["median_ms"] and r["calls"] == 5
        assert r["cpu_p99_ms"] >= 0
