"""Recording format, replay plans, the recorder against a TCP device, and the two commands end to
end (``augv record --tcp``, ``augv replay-serial`` into a real pty)."""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from augv.app.cli import main
from augv.core.errors import InputError
from augv.core.protocols.records import decode_nmea as decode_stream
from drivers import recording
from drivers.lifecycle import Backoff
from drivers.transport import DeviceGone, SerialTransport, TcpTransport

ROOT = Path(__file__).resolve().parent.parent
GPS = ROOT / "tests" / "data" / "gps"




# --- format -------------------------------------------------------------------------------------


def test_recording_round_trip_and_truncation() -> None:
    buf = io.BytesIO()
    w = recording.RecordingWriter(buf, kind="serial", source="/dev/tty USB0", baud="9600")
    w.note(0.0, "open")
    w.write(0.01, b"$GPGGA,1\r\n")
    w.write(0.25, b"\x00\xff binary ok")
    data = buf.getvalue()
    assert data.startswith(b"#augv-raw v1 kind=serial source=%2Fdev%2Ftty%20USB0 baud=9600\n")
    header, records = recording.parse_recording(data)
    assert header == {"kind": "serial", "source": "/dev/tty USB0", "baud": "9600"}
    assert [(r.t, r.kind) for r in records] == [(0.0, 1), (0.01, 0), (0.25, 0)]
    assert recording.payload(data) == b"$GPGGA,1\r\n\x00\xff binary ok"
    # a recorder killed mid-record: the partial record is dropped, the rest kept
    _, cut = recording.parse_recording(data[:-3])
    assert len(cut) == 2
    with pytest.raises(InputError, match="corrupt"):
        recording.parse_recording(data[: data.index(b"\n") + 1] + b"\xff" * 20)


def test_plain_log_is_its_own_payload() -> None:
    raw = (GPS / "isync.log").read_bytes()
    assert recording.payload(raw) is raw


@pytest.mark.parametrize(
    ("name", "hz"),
    [
        ("ublox-lea-4h.log", 1.0),
        ("rst39.log", 10.0),
        ("quectel-l76k-nmea.log", 5.0),
        ("nmea-rtk.log", 10.0),
        ("bt451.log", 2.0),
        ("garmin-10x.log", 1.0),
    ],
)
def test_plain_log_cycles_keep_every_byte_and_the_receiver_rate(name: str, hz: float) -> None:
    """Rates as SOURCES.txt gives them; the cycles are the file minus its '#' lines."""
    raw = (GPS / name).read_bytes()
    schedule, inferred = recording.plan_plain_log(raw)
    assert inferred == pytest.approx(hz)
    no_comments = b"".join(
        line for line in raw.splitlines(keepends=True) if not line.startswith(b"#")
    )
    assert b"".join(c for _, c in schedule) == no_comments
    assert [t for t, _ in schedule] == pytest.approx([k / hz for k in range(len(schedule))])
    # leaving out the comment lines changes no fix
    assert decode_stream(no_comments)[0] == decode_stream(raw)[0]


def test_given_epoch_rate_overrides_inference() -> None:
    schedule, hz = recording.plan_plain_log((GPS / "ublox-lea-4h.log").read_bytes(), 4.0)
    assert hz == 4.0 and schedule[1][0] == 0.25


# --- recorder against a TCP device ---------------------------------------------------------------


@contextlib.asynccontextmanager
async def device_server(sessions: list[list[bytes]]):  # type: ignore[no-untyped-def]
    """Each connection gets the next session's chunks 20 ms apart, then the server hangs up."""
    queue = list(sessions)

    async def handle(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        chunks = queue.pop(0) if queue else []
        for c in chunks:
            w.write(c)
            await w.drain()
            await asyncio.sleep(0.02)
        w.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    try:
        yield server.sockets[0].getsockname()[1]
    finally:
        server.close()
        await asyncio.wait_for(server.wait_closed(), 5.0)


def test_recorder_keeps_bytes_and_times_across_a_reconnect(run) -> None:
    sessions = [[b"$GPGGA,a\r\n", b"$GPRMC,b\r\n"], [b"$GPGGA,c\r\n"]]

    async def body() -> bytes:
        async with device_server(sessions) as port:
            buf = io.BytesIO()
            w = recording.RecordingWriter(buf, kind="tcp", source=f"127.0.0.1:{port}")
            tr = TcpTransport("127.0.0.1", port, name="laser")
            recorder = recording.Recorder(tr, w, backoff=Backoff(0.02, 2.0, 0.05))
            await recording.record_for(recorder, duration_s=0.6)
            assert recorder.health.connects >= 2 and recorder.counts["device_gone"] >= 1
            assert not tr.is_open
            return buf.getvalue()

    data = run(body())
    _, records = recording.parse_recording(data)  # type: ignore[arg-type]
    assert recording.payload(data) == b"".join(c for s in sessions for c in s)
    notes = [r.data.decode() for r in records if r.kind == recording.NOTE]
    assert notes[0] == "open" and notes[1].startswith("gone:") and notes[2] == "open"
    ts = [r.t for r in records]
    assert ts == sorted(ts) and ts[-1] < 0.6


# --- the commands, end to end --------------------------------------------------------------------


async def _augv(*args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "augv",
        *args,
        cwd=ROOT,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )


async def _finish(proc: asyncio.subprocess.Process) -> tuple[int, bytes, bytes]:
    try:
        out, err = await asyncio.wait_for(proc.communicate(), 20.0)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise
    assert proc.returncode is not None
    return proc.returncode, out, err


async def _read_pty_until_gone(path: Path, timeout_s: float = 15.0) -> bytes:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not path.exists():
        assert loop.time() < deadline, "replay-serial did not create its link"
        await asyncio.sleep(0.02)
    tr = SerialTransport(str(path), 9600, name="replayed")
    await tr.open()
    got = bytearray()
    try:
        while True:
            got += await asyncio.wait_for(tr.read(), timeout_s)
    except DeviceGone:
        pass
    finally:
        await tr.close()
    return bytes(got)


@pytest.mark.slow
def test_replay_serial_plain_log_through_a_pty(run, tmp_path: Path) -> None:
    log = GPS / "ublox-lea-4h.log"
    link = tmp_path / "gps0"

    async def body() -> tuple[bytes, float, bytes]:
        proc = await _augv("replay-serial", str(log), "--rate", "20", "--link", str(link))
        try:
            t0 = time.monotonic()
            got = await _read_pty_until_gone(link)
            elapsed = time.monotonic() - t0
        finally:
            rc, out, err = await _finish(proc)
        assert rc == 0, err
        return got, elapsed, out

    got, elapsed, out = run(body())  # type: ignore[misc]
    assert b"1 Hz (inferred)" in out
    raw = log.read_bytes()
    assert decode_stream(got) == decode_stream(raw)
    # 15 cycles at 20x of 1 Hz: 14 gaps of 50 ms. Sleeps are never early, so a lower bound holds.
    assert elapsed >= 14 * 0.05 * 0.9
    assert not link.exists(), "the link is removed when the replay ends"


@pytest.mark.slow
def test_record_tcp_then_decode_and_replay_the_recording(run, tmp_path: Path) -> None:
    nmea = (GPS / "triton400.log").read_bytes()
    chunks = [nmea[i : i + 300] for i in range(0, len(nmea), 300)]
    out_file = tmp_path / "rec.raw"
    link = tmp_path / "replayed"

    async def body() -> bytes:
        async with device_server([chunks]) as port:
            proc = await _augv(
                "record", "--tcp", f"127.0.0.1:{port}", "--out", str(out_file), "--duration", "1"
            )
            rc, out, err = await _finish(proc)
        assert rc == 0, err
        assert f"{len(nmea)} bytes".encode() in out
        proc = await _augv("replay-serial", str(out_file), "--rate", "0", "--link", str(link))
        try:
            got = await _read_pty_until_gone(link)
        finally:
            rc, out, err = await _finish(proc)
        assert rc == 0, err
        assert b"recorded arrival times" in out
        return got

    got = run(body())
    data = out_file.read_bytes()
    assert recording.is_mcap(data)  # augv record writes MCAP
    header, _ = recording.read_device_recording(data)
    assert header["kind"] == "tcp" and header["source"].startswith("127.0.0.1:")
    assert recording.payload(data) == nmea == got

    # augv decode reads the recording as the device bytes it holds
    async def decode() -> tuple[int, bytes, bytes]:
        return await _finish(await _augv("decode", "nmea", str(out_file)))

    rc, out, _ = run(decode())  # type: ignore[misc]
    assert rc == 0
    lines = out.decode().splitlines()
    assert [json.loads(s) for s in lines[:-1]] == decode_stream(nmea)[0]


def test_record_bad_arguments(run, tmp_path: Path) -> None:
    async def body() -> tuple[int, bytes, bytes]:
        return await _finish(await _augv("record", "--tcp", "nohost", "--out", str(tmp_path / "x")))

    rc, _, err = run(body())  # type: ignore[misc]
    assert rc == 2 and b"HOST:PORT" in err and b"Traceback" not in err
    assert not os.path.exists(tmp_path / "x")


@pytest.mark.slow
def test_record_serial_from_a_pty(run, tmp_path: Path) -> None:
    from drivers.pty import PtyDevice

    out_file = tmp_path / "gps.raw"
    chunks = [b"$GPGGA,1*00\r\n", b"\x00garbage", b"$GPRMC,2*00\r\n"]

    async def body() -> None:
        dev = PtyDevice(link=tmp_path / "ttyGPS")
        try:
            proc = await _augv(
                "record", "--serial", dev.path, "--baud", "4800", "--out", str(out_file),
                "--duration", "1.5",
            )  # fmt: skip
            assert await recording.wait_listener(dev, timeout_s=10.0)
            for c in chunks:
                dev.write_nowait(c)
                await asyncio.sleep(0.1)
            rc, _, err = await _finish(proc)
        finally:
            dev.close()
        assert rc == 0, err

    run(body())
    header, records = recording.read_device_recording(out_file.read_bytes())
    assert header["kind"] == "serial" and header["baud"] == "4800"
    assert recording.payload(out_file.read_bytes()) == b"".join(chunks)
    times = [r.t for r in records if r.kind == recording.DATA]
    assert len(times) == 3 and times == sorted(times)


def test_wait_listener_gives_up_on_a_closed_device() -> None:
    """No timeout and a device already unplugged: returns False instead of polling EBADF."""
    from drivers.pty import PtyDevice

    async def body() -> bool:
        dev = PtyDevice()
        dev.close()
        return await asyncio.wait_for(recording.wait_listener(dev), 5.0)

    assert asyncio.run(body()) is False


def test_open_pty_pair_closes_the_master_when_setup_fails(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import tty

    from drivers import pty
    opened: list[int] = []
    real_openpty = os.openpty

    def spy_openpty() -> tuple[int, int]:
        m, s = real_openpty()
        opened.extend((m, s))
        return m, s

    def failing_setraw(fd: int, *a: object) -> None:
        raise OSError("setraw failed")

    monkeypatch.setattr(os, "openpty", spy_openpty)
    monkeypatch.setattr(tty, "setraw", failing_setraw)
    with pytest.raises(OSError, match="setraw"):
        pty.open_pty_pair()
    for fd in opened:
        with pytest.raises(OSError):
            os.fstat(fd)  # both ends closed again


def test_record_of_a_device_that_never_opens_fails_with_its_reason(tmp_path: Path) -> None:
    out = tmp_path / "x.raw"
    proc = subprocess.run(
        [sys.executable, "-m", "augv", "record", "--serial", str(tmp_path / "no-such-tty"),
         "--out", str(out), "--duration", "0.3"],
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "never opened" in proc.stderr and "no-such-tty" in proc.stderr
    assert "nothing was written" in proc.stderr
    assert not out.exists()  # the output is opened only once the device has


@pytest.mark.parametrize("fmt", ["mcap", "augv-raw"])
def test_an_existing_recording_is_kept_when_the_device_never_opens(
    tmp_path: Path, fmt: str, capsys: pytest.CaptureFixture[str]
) -> None:
    keep = tmp_path / "keep.mcap"
    keep.write_bytes(b"an earlier recording")
    argv = ["record", "--tcp", "127.0.0.1:1", "--out", str(keep), "--format", fmt,
            "--duration", "0.5"]
    assert main(argv) == 2  # refused before the device is tried
    err = capsys.readouterr().err
    assert f"--out {keep}: exists" in err and "--force" in err
    assert main([*argv, "--force"]) == 1  # forced, but the device never opened
    assert "never opened" in capsys.readouterr().err
    assert keep.read_bytes() == b"an earlier recording"


def test_record_in_the_augv_raw_format_still(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    import threading

    from drivers.pty import PtyDevice

    out = tmp_path / "x.raw"
    dev = PtyDevice()
    stop = threading.Event()

    def talk() -> None:  # a receiver sending a line every 50 ms
        while not stop.wait(0.05):
            dev.write_nowait(b"$GPGGA,1*00\r\n")

    talker = threading.Thread(target=talk)
    talker.start()
    try:
        code = main(["record", "--serial", dev.path, "--out", str(out), "--duration", "0.5",
                     "--format", "augv-raw"])
    finally:
        stop.set()
        talker.join()
        dev.close()
    assert code == 0, capsys.readouterr().err
    header, records = recording.parse_recording(out.read_bytes())
    assert header["kind"] == "serial"
    assert [r.data for r in records if r.kind != recording.DATA][:1] == [b"open"]
    data = b"".join(r.data for r in records if r.kind == recording.DATA)
    assert data and data.replace(b"$GPGGA,1*00\r\n", b"") == b""
