"""The common scan message, counter unwrapping, framer chunking and the driver config sections."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from augv.core.config import load_section
from augv.core.errors import ConfigError
from augv.core.protocols import cola as C
from augv.core.protocols import lms2xx as L
from augv.core.protocols import records as R
from augv.core.protocols.scan import BeamReason, CounterUnwrapper, Scan
from drivers.cola import ColaConfig
from drivers.lms2xx import Lms2xxConfig
from drivers.sim.cola import ColaSim

DATA = Path(__file__).parent / "data" / "sick"


def test_counter_unwrapper_wraps_and_resets() -> None:
    u = CounterUnwrapper(16)
    assert [u.update(v) for v in (65534, 65535, 0, 1, 1, 5)] == [
        65534,
        65535,
        65536,
        65537,
        65537,
        65541,
    ]
    assert u.wraps == 1
    # a large step back is a device restart, not a wrap
    assert u.update(3) == 3 and u.resets == 1
    us = CounterUnwrapper(32)
    t = [0xFFFFFF00, 0x00000100]  # across the 71.6-minute wrap of the µs clock
    assert [us.update(v) for v in t] == [0xFFFFFF00, 0x1_0000_0100]


def test_scan_record_is_json_with_null_for_invalid_beams() -> None:
    scan = Scan(
        source="lms2xx",
        host_time=1.5,
        angles=np.array([-0.1, 0.0, 0.1]),
        ranges=np.array([1.25, math.nan, 3.0]),
        reasons=np.array([0, BeamReason.DAZZLE, 0], np.uint8),
    )
    rec = json.loads(json.dumps(R.scan_record(scan)))
    assert rec["ranges"] == [1.25, None, 3.0]
    assert rec["reasons"] == [0, 2, 0]
    assert rec["angles"] == [-0.1, 0.0, 0.1] and rec["n_beams"] == 3


def _events(framer_feed, data: bytes, cuts: list[int]) -> list[object]:
    out: list[object] = []
    prev = 0
    for c in [*sorted(set(cuts)), len(data)]:
        out += framer_feed(data[prev:c])
        prev = c
    return out


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 36600), max_size=40))
def test_lms2xx_framer_result_does_not_depend_on_read_sizes(cuts: list[int]) -> None:
    data = (DATA / "lms2xx_atlas_b0_stream50.bin").read_bytes()
    f = L.Framer()
    events = _events(f.feed, data, [c for c in cuts if c <= len(data)])
    assert [e.raw for e in events if isinstance(e, L.Telegram)] == [
        data[i : i + 732] for i in range(0, len(data), 732)
    ]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 24651), max_size=40))
def test_cola_b_framer_result_does_not_depend_on_read_sizes(cuts: list[int]) -> None:
    data = (DATA / "colab_lms111_session_first120frames.bin").read_bytes()
    whole = C.FramerB().feed(data)
    f = C.FramerB()
    assert _events(f.feed, data, cuts) == whole and len(whole) == 120
    assert dict(f.rejects) == {}


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 3967), max_size=40))
def test_cola_a_framer_result_does_not_depend_on_read_sizes(cuts: list[int]) -> None:
    data = (DATA / "colaa_tim55x_sRA_271pts_dist_rssi.raw").read_bytes() + (
        DATA / "colaa_tim55x_sSN_271pts_dist_rssi.raw"
    ).read_bytes()
    f = C.FramerA()
    frames = _events(f.feed, data, cuts)
    assert len(frames) == 2 and frames[0].startswith(b"sRA") and frames[1].startswith(b"sSN")


def test_config_sections_load_and_name_the_bad_key() -> None:
    cfg = load_section(
        Lms2xxConfig,
        {"port": "/dev/ttyS1", "angle_deg": 100, "resolution_cdeg": 25},
        "augv.toml [lasers.front]",
    )
    assert cfg.port == "/dev/ttyS1" and cfg.line_baudrate == 38400  # RS-232 unless told
    with pytest.raises(ConfigError, match="angle_deg = 180 with resolution_cdeg = 25"):
        load_section(Lms2xxConfig, {"resolution_cdeg": 25}, "augv.toml [lasers.front]")
    with pytest.raises(ConfigError, match="'baudrate' = 115200"):
        load_section(Lms2xxConfig, {"baudrate": 115200}, "augv.toml [lasers.front]")
    cola = load_section(ColaConfig, {"host": "192.168.0.2", "protocol": "a", "port": 2111}, "x")
    assert cola.protocol == "a" and cola.password == 0xF4724744
    with pytest.raises(ConfigError, match="'protocol' = 'c'"):
        load_section(ColaConfig, {"protocol": "c"}, "x")


@pytest.mark.parametrize("protocol", ["a", "b"])
def test_cola_sim_answers_a_poll_and_refuses_unknown_requests(protocol: str) -> None:
    async def main() -> list[bytes]:
        sim = ColaSim(protocol)
        await sim.start()
        try:
            reader, writer = await asyncio.open_connection("127.0.0.1", sim.port)
            dialect = C.dialect(protocol)
            writer.write(dialect.request("sRN", "LMDscandata"))
            writer.write(dialect.request("sRN", "NoSuchVariable"))
            framer = dialect.framer()
            frames: list[bytes] = []
            async with asyncio.timeout(5):
                while len(frames) < 2:
                    frames += framer.feed(await reader.read(65536))
            writer.close()
            await writer.wait_closed()
            return frames
        finally:
            await sim.stop()

    poll, err = asyncio.run(main())
    parse = C.dialect(protocol).parse
    tg = parse(poll)
    assert isinstance(tg, C.Telegram) and tg.kind == "sRA" and C.is_scandata(tg)
    scan = C.decode_telegram(tg).to_scan(0.0)
    assert scan is not None and scan.n_beams == 541
    assert np.allclose(scan.ranges, 5.0)
    e = parse(err)
    assert isinstance(e, C.ColaError) and e.code == 3
