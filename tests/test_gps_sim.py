"""The simulated GPS: valid NMEA our decoder reads back, deterministic, with the error model of a
standalone receiver (CEP, wander, multipath jumps, outages)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from augv.core.protocols.nmea import NmeaDecoder, NmeaFramer
from drivers.sim.gps import GpsNoiseConfig, GpsSimConfig, GpsSimulator, straight_line

ORIGIN = (1.3000, 103.8000)


def test_sentences_decode_to_fixes_at_10_hz() -> None:
    sim = GpsSimulator(straight_line(*ORIGIN, 5.0, 30.0), seed=1)
    epochs = sim.epochs(3.0)
    data = b"".join(sim.nmea(e) for e in epochs)
    framer = NmeaFramer()
    sentences = framer.feed(data)
    assert len(sentences) == 4 * 30 and not framer.rejects
    assert {s[3:6] for s in sentences} == {"GGA", "GSA", "RMC", "VTG"}
    dec = NmeaDecoder()
    fixes = dec.feed(data, 0.0) + dec.flush()
    assert len(fixes) == 30 and not dec.rejects
    for e, f in zip(epochs, fixes, strict=True):
        assert f.valid == e.has_fix
        if f.valid:
            # 5 decimals of minutes: 1.9 cm
            assert abs(f.lat - e.lat) < 2e-7 and abs(f.lon - e.lon) < 2e-7
            assert abs(f.speed_mps - e.speed_mps) < 1e-3
    steps = np.diff([f.time_us for f in fixes])
    assert set(steps.tolist()) == {100_000}


def test_same_seed_same_bytes_other_seed_other_bytes() -> None:
    def run(seed: int) -> bytes:
        sim = GpsSimulator(straight_line(*ORIGIN, 3.0, 90.0), seed=seed)
        return b"".join(sim.nmea(e) for e in sim.epochs(5.0))

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_error_statistics_of_a_standalone_receiver() -> None:
    cfg = GpsSimConfig(rate_hz=1.0)
    sim = GpsSimulator(straight_line(*ORIGIN, 0.0, 0.0), cfg, seed=3)
    epochs = sim.epochs(40_000.0)
    err = np.array([(e.error_east_m, e.error_north_m) for e in epochs])
    cep = float(np.median(np.hypot(err[:, 0], err[:, 1])))
    assert 8.0 < cep < 12.0, cep
    # slowly wandering: successive errors are strongly correlated, not white noise
    c = np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]
    assert c > 0.9
    jumps = sum(e.jumping for e in epochs)
    outages = sum(not e.has_fix for e in epochs)
    assert 0.05 < jumps / len(epochs) < 0.3
    assert 0.002 < outages / len(epochs) < 0.05


def test_multipath_jumps_are_sudden_steps_of_jump_size() -> None:
    noise = GpsNoiseConfig(cep_m=10.0, jump_rate_hz=0.2, jump_m=5.0, outage_rate_hz=0.0)
    sim = GpsSimulator(straight_line(*ORIGIN, 0.0, 0.0), GpsSimConfig(noise=noise), seed=5)
    epochs = sim.epochs(300.0)
    err = np.array([(e.error_east_m, e.error_north_m) for e in epochs])
    step = np.hypot(*np.diff(err, axis=0).T)
    starts = [i for i in range(1, len(epochs)) if epochs[i].jumping and not epochs[i - 1].jumping]
    assert len(starts) > 5
    for i in starts:
        assert 3.5 < step[i - 1] < 6.5  # 5 m plus a 0.1 s step of the wander
    quiet = [
        step[i - 1] for i in range(1, len(epochs)) if epochs[i].jumping == epochs[i - 1].jumping
    ]
    assert np.percentile(quiet, 99) < 1.5


def test_outages_send_no_fix_sentences() -> None:
    noise = dataclasses.replace(GpsNoiseConfig(), outage_rate_hz=0.5, outage_duration_s=2.0)
    sim = GpsSimulator(straight_line(*ORIGIN, 1.0, 0.0), GpsSimConfig(noise=noise), seed=2)
    epochs = sim.epochs(20.0)
    assert any(not e.has_fix for e in epochs) and any(e.has_fix for e in epochs)
    dec = NmeaDecoder()
    fixes = dec.feed(b"".join(sim.nmea(e) for e in epochs), 0.0) + dec.flush()
    for e, f in zip(epochs, fixes, strict=True):
        assert f.valid == e.has_fix
        assert (f.lat is None) == (not e.has_fix)


def test_straight_line_track_moves_at_its_speed() -> None:
    from augv.core.geodesy import LocalFrame

    track = straight_line(*ORIGIN, 10.0, 45.0)
    frame = LocalFrame(*ORIGIN)
    lat, lon, _, _ = track(100.0)
    e, n, _ = frame.to_enu(lat, lon)
    assert abs(math.hypot(e, n) - 1000.0) < 1.0
    assert abs(math.degrees(math.atan2(e, n)) - 45.0) < 0.1


def test_gsa_has_twelve_satellite_fields_and_the_dops_decode() -> None:
    for sats in (0, 4, 8, 12, 20):
        cfg = GpsSimConfig(satellites=sats, hdop=1.5, noise=GpsNoiseConfig(outage_rate_hz=0.0))
        sim = GpsSimulator(straight_line(*ORIGIN, 5.0, 30.0), cfg, seed=1)
        epochs = sim.epochs(0.5)
        gsa = next(s for s in NmeaFramer().feed(sim.nmea(epochs[0])) if s[3:6] == "GSA")
        fields = gsa.split("*")[0].split(",")
        assert len(fields) == 18, gsa  # address, mode, fix type, 12 satellites, 3 DOPs
        assert sum(bool(f) for f in fields[3:15]) == min(sats, 12)
        dec = NmeaDecoder()
        fixes = dec.feed(b"".join(sim.nmea(e) for e in epochs), 0.0) + dec.flush()
        assert fixes and not dec.rejects
        for f in fixes:
            assert (f.pdop, f.hdop, f.vdop) == (2.4, 1.5, 2.0), gsa
            assert f.mode == 3


def test_course_and_speed_decode_as_sent() -> None:
    sim = GpsSimulator(straight_line(*ORIGIN, 5.0, 30.0), seed=9)
    epochs = [e for e in sim.epochs(3.0) if e.has_fix]
    dec = NmeaDecoder()
    fixes = dec.feed(b"".join(sim.nmea(e) for e in epochs), 0.0) + dec.flush()
    assert len(fixes) == len(epochs) > 20
    for e, f in zip(epochs, fixes, strict=True):
        assert f.course_deg is not None and abs(f.course_deg - e.course_deg) <= 0.005 + 1e-9
        assert abs(f.speed_mps - e.speed_mps) < 1e-3  # type: ignore[operator]
    assert abs(np.mean([e.course_deg for e in epochs]) - 30.0) < 1.0
