"""Every recorded GPS log decodes, and agrees with gpsd's own decoding (the ``.chk`` files).

How gpsd's output is read (see docs/gps.md, "Checked against gpsd"):

- The ``.chk`` file echoes each NMEA sentence, then the JSON reports gpsd made after it. gpsd
  reports a TPV after many sentences of a cycle, not once per cycle, so one epoch (one TPV
  ``time``) has several TPVs. Their positions agree; ``speed`` does not always: after a sentence
  without speed (GGA) gpsd fills in a speed of its own from successive positions. A receiver's
  speed and track are compared only on TPVs made after that cycle's RMC or VTG.
- A TPV without ``time`` cannot be tied to an epoch and is not compared.
- After a no-fix sentence whose time gpsd does not take (RMC status V, GSA, empty-time GGA),
  gpsd reports mode 1 under the *previous* epoch's time. Such a mode-1 TPV shares its time with a
  mode >= 2 TPV; the test checks that the sentence before it is indeed of another time (or
  carries none) rather than skipping it blindly.
- gpsd moves dates it believes precede a GPS week rollover forward by 1024 weeks (rst39: the
  receiver says 2014-02-19, gpsd 2033-10-05); a date that differs by a multiple of 1024 weeks is
  the same epoch.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from augv.core.protocols.records import decode_nmea

DATA = Path(__file__).parent / "data" / "gps"
LOGS = sorted(p.name for p in DATA.glob("*.log"))
ROLLOVER = dt.timedelta(weeks=1024)


def test_test_data_is_the_recorded_data() -> None:
    assert len(LOGS) == 11, "expected the eleven gpsd logs of the project's recorded data"
    for line in (DATA / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split()
        assert hashlib.sha256((DATA / name).read_bytes()).hexdigest() == digest, name


@dataclass
class Tpv:
    report: dict[str, object]
    previous: str  # the NMEA sentence gpsd had just read
    after_speed_sentence: bool  # this epoch's RMC (with a speed) or VTG came before it


def _time_field(sentence: str) -> str | None:
    """The UTC time field of a sentence, '' if empty, None for kinds without one."""
    f = sentence.split("*")[0].split(",")
    idx = {"GGA": 1, "RMC": 1, "GST": 1, "ZDA": 1, "GLL": 5}.get(f[0][3:])
    if idx is None:
        return None
    return f[idx] if idx < len(f) else ""


def _ms_of_field(t: str) -> int | None:
    try:
        return (int(t[0:2]) * 3600 + int(t[2:4]) * 60) * 1000 + round(float(t[4:]) * 1000)
    except ValueError:
        return None


def _ms_of_iso(t: str) -> int:
    hh, mm, ss = t[11:-1].split(":")
    return (int(hh) * 3600 + int(mm) * 60) * 1000 + round(float(ss) * 1000)


def read_chk(path: Path) -> list[Tpv]:
    out: list[Tpv] = []
    previous = ""
    cycle_ms: int | None = None
    speed_ms: int | None = None
    for line in path.read_bytes().decode("ascii", "replace").splitlines():
        if line.startswith('{"class":"TPV"'):
            rep = json.loads(line)
            after = "time" in rep and speed_ms is not None and _ms_of_iso(rep["time"]) == speed_ms
            out.append(Tpv(rep, previous, after))
        elif line.startswith("$"):
            previous = line
            t = _time_field(line)
            if t:
                cycle_ms = _ms_of_field(t)
            f = line.split(",")
            if (f[0][3:] == "RMC" and len(f) > 7 and f[7]) or f[0][3:] == "VTG":
                speed_ms = cycle_ms
    return out


def _utc(iso: str) -> dt.datetime:
    return dt.datetime.fromisoformat(iso.replace("Z", "+00:00"))


@pytest.mark.parametrize("name", LOGS)
def test_log_decodes_and_matches_gpsd(name: str) -> None:
    records, rejects = decode_nmea((DATA / name).read_bytes())
    assert records, f"{name}: no fix records at all"
    assert all(isinstance(v, int) and v > 0 for v in rejects.values())
    ours: dict[dt.datetime, dict[str, object]] = {}
    for r in records:  # a refined fix of the same epoch supersedes the earlier one
        t = r["time"]
        if isinstance(t, str) and "T" in t:
            ours[_utc(t)] = r

    def lookup(iso: str) -> dict[str, object] | None:
        t = _utc(iso)
        for k in range(4):
            if (r := ours.get(t - k * ROLLOVER)) is not None:
                return r
        return None

    tpvs = read_chk(DATA / f"{name}.chk")
    fixed = {t.report["time"] for t in tpvs if "time" in t.report and t.report["mode"] >= 2}
    compared = speeds = no_fix = stale = 0
    for tpv in tpvs:
        rep = tpv.report
        if "time" not in rep:
            continue
        iso = str(rep["time"])
        r = lookup(iso)
        if rep["mode"] >= 2:
            assert r is not None, f"{name} {iso}: gpsd has a fix, we have no epoch"
            assert r["valid"], f"{name} {iso}: gpsd has a fix, ours is invalid: {r}"
            assert abs(r["lat"] - rep["lat"]) <= 1e-6, (name, iso, r["lat"], rep["lat"])
            assert abs(r["lon"] - rep["lon"]) <= 1e-6, (name, iso, r["lon"], rep["lon"])
            compared += 1
            if tpv.after_speed_sentence and "speed" in rep:
                # gpsd prints 3 decimals of m/s and 4 of degrees
                assert abs(r["speed_mps"] - rep["speed"]) <= 1e-3, (name, iso, r, rep)
                speeds += 1
                if "track" in rep:
                    assert abs(r["course_deg"] - rep["track"]) <= 1e-3, (name, iso, r, rep)
        elif iso in fixed:
            # mode 1 reported under a stale time: the sentence that caused it is of another epoch
            t = _time_field(tpv.previous)
            assert t is None or t == "" or _ms_of_field(t) != _ms_of_iso(iso), (name, iso, tpv)
            stale += 1
        else:
            assert r is None or not r["valid"], f"{name} {iso}: gpsd says no fix, we have {r}"
            assert r is None or "lat" not in r
            no_fix += 1
    assert compared > 0
    print(f"{name}: {compared} fixes, {speeds} speeds, {no_fix} no-fix, {stale} stale TPVs")


EXPECTED_REJECTS = {
    # gp-320fw: the log's header lists NULs, truncated and concatenated sentences, bad checksums
    "gp-320fw-2019-04-07-coldboot.log": {"nul_byte", "bad_checksum", "no_checksum", "truncated"},
    "isync.log": {"truncated"},  # a sentence injected into a GSV
    "triton400.log": {"truncated"},  # an unterminated GGA run into a GLL
}


@pytest.mark.parametrize("name", LOGS)
def test_rejects_are_the_documented_traps(name: str) -> None:
    _, rejects = decode_nmea((DATA / name).read_bytes())
    expected = EXPECTED_REJECTS.get(name, set())
    assert expected <= set(rejects), (name, rejects)
    if not expected:
        assert rejects == {}, (name, rejects)


def test_no_fix_periods_give_no_position() -> None:
    records, _ = decode_nmea((DATA / "garmin-10x.log").read_bytes())
    reasons = {r.get("invalid_reason") for r in records if not r["valid"]}
    assert "gga_quality_6" in reasons  # estimated (dead reckoning) is not a fix
    assert "gga_quality_0" in reasons
    assert all("lat" not in r and r["mode"] == 1 for r in records if not r["valid"])


def test_nmea41_nav_status_v_is_not_invalid() -> None:
    """Quectel L76K sends RMC status A with navigational status V (= not provided)."""
    records, _ = decode_nmea((DATA / "quectel-l76k-nmea.log").read_bytes())
    assert sum(r["valid"] for r in records) >= 150


# Our valid fixes at epochs where gpsd reported no fix, the exact set, so that a new spurious
# fix fails. gpsd reports a cycle at its learnt end sentence; a cycle that never reaches it (the
# last of a log or of a segment spliced into one, or cut at its start) gives no TPV there, while
# we emit every cycle whose sentences say it is valid.
EXTRA_VALID = {
    "bt451.log": {
        "2009-12-09T15:25:04.500Z",  # GLL+ZDA, the tail of a cycle cut at the log's start
        "2009-12-09T15:25:08.500Z",  # RMC..GSA, last cycle before a splice ("# Moving in car")
        "2009-12-09T14:33:08.500Z",  # RMC+VTG, the log's last cycle
    },
    "isync.log": {"2016-02-03T13:15:30.000Z"},  # the log's last cycle
    "quectel-l76k-nmea.log": {"2026-08-05T05:53:04.000Z"},  # the log's last cycle
    "rst39.log": {"2014-02-19T20:41:32.100Z"},  # first GGA: gpsd answers it with SKY only
    "ublox-lea-4h.log": {"2006-08-10T03:15:18.000Z"},  # the log's last cycle
    "gp-320fw-2019-04-07-coldboot.log": {"DATELESS"},  # 00:03:43.03, before any date is seen
}


@pytest.mark.parametrize("name", LOGS)
def test_no_valid_fix_where_gpsd_has_none(name: str) -> None:
    records, _ = decode_nmea((DATA / name).read_bytes())
    gpsd: set[dt.datetime] = set()
    for tpv in read_chk(DATA / f"{name}.chk"):
        if "time" in tpv.report and tpv.report["mode"] >= 2:
            t = _utc(str(tpv.report["time"]))
            gpsd.update(t - k * ROLLOVER for k in range(-3, 4))
    extra = set()
    for r in records:
        if not r["valid"]:
            continue
        t = r["time"]
        if not (isinstance(t, str) and "T" in t):
            extra.add("DATELESS")
        elif _utc(t) not in gpsd:
            extra.add(t)
    assert extra == EXTRA_VALID.get(name, set()), name


def test_rx210_untimed_gsas_close_their_own_cycle() -> None:
    """rx210: GNRMC,184101.00,V / GNGGA,184101.00,...,0,04,28.64 then two GNGSA,A,1 with HDOP
    28.64, then the valid GNRMC,184102.00,A / GNGGA,184102.00,...,1,05,3.62. The GSAs carry
    cycle 184101's HDOP: given to 184102, their fix type 1 refused the fix gpsd reports."""
    records, _ = decode_nmea((DATA / "rx210.log").read_bytes())
    by_time: dict[str, list[dict[str, object]]] = {}
    for r in records:
        by_time.setdefault(str(r["time"]), []).append(r)
    (fix,) = by_time["2016-04-03T18:41:02.000Z"]
    gpsd = next(
        t.report
        for t in read_chk(DATA / "rx210.log.chk")
        if t.report.get("time") == "2016-04-03T18:41:02.000Z"
    )
    assert gpsd["mode"] == 3 and fix["valid"] and fix["mode"] == 3
    assert abs(fix["lat"] - gpsd["lat"]) <= 1e-6 and abs(fix["lon"] - gpsd["lon"]) <= 1e-6
    assert fix["sentences"] == ["RMC", "GGA"] and fix["hdop"] == 3.62
    # the GSAs refine the cycle they close, which stays without a fix
    first, refined = by_time["2016-04-03T18:41:01.000Z"]
    assert first["sentences"] == ["RMC", "GGA"] and "revision" not in first
    assert refined["sentences"] == ["RMC", "GGA", "GSA", "GSA"] and refined["revision"] == 1
    assert not refined["valid"] and refined["pdop"] == 53.32 and refined["hdop"] == 28.64
