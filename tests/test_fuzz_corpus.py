"""Every reproducer of tests/data/fuzz passes every entry point of its family: no exception, no
invariant break (the invariants of tools/fuzz.py; docs/decoding.md, "Plausibility")."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools import fuzz

CORPUS = Path(__file__).parent / "data" / "fuzz"
FILES = fuzz.corpus_files(CORPUS)


def test_the_corpus_covers_every_family() -> None:
    assert {family for family, _ in FILES} == set(fuzz.FAMILIES)


@pytest.fixture(scope="module")
def targets() -> dict[str, fuzz.Target]:
    return {family: fuzz.TARGETS[family]() for family in fuzz.FAMILIES}


@pytest.mark.parametrize(("family", "path"), FILES, ids=[f"{f}/{p.name}" for f, p in FILES])
def test_reproducer_passes(family: str, path: Path, targets: dict[str, fuzz.Target]) -> None:
    target = targets[family]
    assert target.check(target.from_file(path.read_bytes())) == []


def test_the_reproducers_are_turned_away() -> None:
    """What each reproducer says, worked out from how it was made (tests/data/fuzz/README.md):
    a rejected sentence or telegram, or beams without a range, never a message with the bad
    values."""
    from augv.core.protocols import records
    from augv.core.protocols.scan import BeamReason

    read = (CORPUS / "nmea" / "zda-ten-digit-month.nmea").read_bytes
    assert records.decode_nmea(read()) == ([], {"bad_field": 1})
    for name in ("cm-values-in-16m-mode.bin", "cm-values-in-32m-mode.bin"):
        recs, rejects = records.decode_lms2xx((CORPUS / "lms2xx" / name).read_bytes())
        assert [r["type"] for r in recs] == ["config_reply", "scan"] and rejects == {}
        assert recs[1]["ranges"] == [None] * 101
        assert recs[1]["reasons"] == [BeamReason.IMPLAUSIBLE] * 101
    blob = (CORPUS / "cola-b" / "dist-offset-69010000.bin").read_bytes()
    assert records.decode_cola_b(blob) == ([], {"scale": 1})
    blob = (CORPUS / "cola-a" / "dist-offset-69010000.raw").read_bytes()
    assert records.decode_cola_a(blob) == ([], {"scale": 1})
    target = fuzz.CanTarget()
    frames = target.from_file((CORPUS / "can" / "vcu-state-out-of-range.log").read_bytes())
    flagged = [target.codec.decode(i, d) for i, d in frames]
    assert [set(d.out_of_range) for d in flagged[:6] if d is not None] == [
        {"Speed", "YawRate", "SteeringAngle"}
    ] * 6
    assert flagged[6] is None  # one byte: not a VCU_State
