"""The campaign tool itself: a short run of every family finds nothing, a planted bug is found
and minimised, a seeded run repeats exactly. The long campaign is a tool run (docs/decoding.md)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections import Counter

import numpy as np
import pytest

from augv.core.protocols import e2e
from augv.core.protocols.nmea import GpsFix
from augv.core.protocols.scan import Scan
from tools import fuzz


@pytest.mark.parametrize("family", fuzz.FAMILIES)
def test_a_short_campaign_finds_nothing(family: str) -> None:
    report = fuzz.campaign(family, 600, seed=7)
    assert report.inputs == 600
    assert report.findings == {}, [f.message for f in report.findings.values()]
    # the inputs reach past the framers: messages come out, and so do rejects of their contents
    kinds = set(report.outcomes)
    wanted = {
        "nmea": {"fix", "reject bad_field"},
        "lms2xx": {"scan", "reject count"},
        "cola-a": {"scan", "reject syntax"},
        "cola-b": {"scan", "reject angle"},
        "can": {"e2e ok", "decoded", "decoded out_of_range", "e2e crc_error"},
    }[family]
    assert wanted <= kinds, kinds


def test_a_planted_bug_is_found_and_minimised(monkeypatch: pytest.MonkeyPatch) -> None:
    real = e2e.check

    def buggy(frame: bytes, data_id: int, state: e2e.CheckState, params: e2e.E2EParams):
        if len(frame) == 8 and frame[1] & 0x0F == 9:  # a counter of 9, whatever the CRC
            raise IndexError("planted")
        return real(frame, data_id, state, params)

    monkeypatch.setattr(e2e, "check", buggy)
    report = fuzz.campaign("can", 300, seed=1)
    (finding,) = report.findings.values()
    assert finding.signature.startswith("exception IndexError at ")
    assert finding.count >= 1 and "planted" in finding.message
    # minimised from a stream of up to 32 frames to the one frame that matters
    ((frame_id, data),) = finding.data
    assert frame_id in (0x180, 0x200, 0x300) and len(data) == 8 and data[1] & 0x0F == 9


def test_a_seeded_run_repeats_exactly() -> None:
    a = fuzz.campaign("nmea", 300, seed=11)
    b = fuzz.campaign("nmea", 300, seed=11)
    assert a.outcomes == b.outcomes and a.outcomes


def test_the_invariants_catch_implausible_output() -> None:
    def scan(angles: list[float], ranges: list[float], reasons: list[int]) -> Scan:
        return Scan("x", 0.0, np.array(angles), np.array(ranges), np.array(reasons, np.uint8))

    field = (-math.pi / 2, math.pi / 2)
    assert fuzz.scan_problems(scan([-0.1, 0.1], [1.0, 2.0], [0, 0]), 80.0, field) == []
    bad = {
        "scan_ranges": scan([-0.1, 0.1], [1.0, 160.0], [0, 0]),  # beyond the family
        "scan_angles": scan([0.1, -0.1], [1.0, 2.0], [0, 0]),  # not increasing
        "scan_ranges ": scan([-0.1, 0.1], [1.0, math.nan], [0, 0]),  # NaN without a reason
        "scan_angles ": scan([-0.1, 2.0], [1.0, 2.0], [0, 0]),  # outside the field
    }
    for rule, s in bad.items():
        (problem,) = fuzz.scan_problems(s, 80.0, field)
        assert problem.startswith(rule.strip() + ":"), (rule, problem)
    good = GpsFix(0.0, 0, dt.date(2016, 4, 3), True, 3, lat=50.0, lon=8.6)
    assert fuzz.fix_problems(good) == []
    for change, rule in (
        ({"lat": 91.0}, "fix_lat"),
        ({"lon": -180.5}, "fix_lon"),
        ({"date": dt.date(2100, 1, 1)}, "fix_date"),
        ({"time_us": 86_401_000_000}, "fix_time"),
        ({"hdop": math.inf}, "fix_number"),
    ):
        (problem,) = fuzz.fix_problems(dataclasses.replace(good, **change))
        assert problem.startswith(rule + ":"), (change, problem)
    (problem,) = fuzz.record_problems([{"type": "x", "r": math.nan}], {}, Counter())
    assert problem.startswith("records_json:")
    # the XOR of "GPGSA,A,1" is 0x32
    assert fuzz.nmea_sentence_ok("$GPGSA,A,1*32") and not fuzz.nmea_sentence_ok("$GPGSA,A,1*33")
