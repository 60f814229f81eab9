"""``augv can-decode LOG [--json]``: the decoded signals of every frame of a CAN log."""

from __future__ import annotations

import argparse
import json
import math
from collections import Counter
from pathlib import Path

import can

from augv.app.config import anchor_paths
from augv.app.recording.can_logs import frames
from augv.core.config import load_section, read_toml
from augv.core.errors import InputError
from augv.core.protocols.can import PROTECTED, CanCodec, ProtectedReceiver
from drivers.can_bus import CanConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "can-decode",
        help="decode a CAN log (candump .log, .asc, .blf, .csv...) with the DBC, checking E2E",
    )
    p.add_argument("log", help="log file; the format follows its suffix (candump: .log)")
    p.add_argument("--json", action="store_true", help="one JSON object per frame")
    p.add_argument("--config", help="TOML file whose [can] table gives the DBC and data IDs")
    p.add_argument("--dbc", help="DBC file (default: [can] dbc, else config/augv.dbc)")
    p.set_defaults(func=run)


def _can_config(path: str | None) -> CanConfig:
    if path is None:
        return CanConfig()
    table = anchor_paths(read_toml(path), Path(path).parent).get("can", {})
    return load_section(CanConfig, table, f"{path} [can]")  # type: ignore[arg-type]


def _fmt(v: float | int | str) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def run(args: argparse.Namespace) -> int:
    path = Path(args.log)
    if not path.is_file():  # said before the DBC is parsed
        what = "is a directory, not a CAN log" if path.is_dir() else "no such file"
        raise InputError(f"{path}: {what}")
    cfg = _can_config(args.config)
    codec = CanCodec(args.dbc or cfg.dbc or None)
    ids = cfg.data_ids()
    receivers = {
        codec.frame_id(name): ProtectedReceiver(
            name, ids[name], cfg.e2e_params(), _timeout(codec, name)
        )
        for name in PROTECTED
    }
    totals: Counter[str] = Counter()
    for msg in frames(path):  # refuses a file not in its suffix's format, or with no frames
        totals["frames"] += 1
        record = _record(msg, codec, receivers)
        totals[str(record.get("e2e") or record["kind"])] += 1
        if args.json:
            print(json.dumps(record))
        else:
            print(_text(record))
    for rx in receivers.values():
        if rx.counts["timeout"]:
            totals[f"{rx.name}_timeouts"] = rx.counts["timeout"]
    if not args.json:
        print("# " + " ".join(f"{k}={v}" for k, v in sorted(totals.items())))
    return 0


def _timeout(codec: CanCodec, name: str) -> float:
    """Three cycle times of the message (the DBC's GenMsgCycleTime) count as a gap."""
    cycle_ms = codec.db.get_message_by_name(name).cycle_time or 100
    return 3 * cycle_ms / 1000.0


def _record(
    msg: can.Message, codec: CanCodec, receivers: dict[int, ProtectedReceiver]
) -> dict[str, object]:
    data = bytes(msg.data)
    record: dict[str, object] = {
        "t": msg.timestamp,
        "channel": None if msg.channel is None else str(msg.channel),
        "id": f"0x{msg.arbitration_id:03X}",
        "data": data.hex(),
    }
    if msg.is_error_frame:
        record["kind"] = "error_frame"
        return record
    decoded = None if msg.is_extended_id else codec.decode(msg.arbitration_id, data)
    if decoded is None:
        record["kind"] = "unknown"
        return record
    record["kind"] = "frame"
    record["name"] = decoded.name
    record["signals"] = {
        k: (v if not isinstance(v, float) or math.isfinite(v) else str(v))
        for k, v in decoded.signals.items()
    }
    rx = receivers.get(msg.arbitration_id)
    if rx is not None:
        record["e2e"] = rx.on_frame(data, msg.timestamp).value
    record["out_of_range"] = list(decoded.out_of_range)
    return record


def _text(r: dict[str, object]) -> str:
    head = f"({float(r['t']):.6f}) {r['channel'] or '-'} {r['id']}"  # type: ignore[arg-type]
    if r["kind"] != "frame":
        return f"{head} {r['kind']} {r['data']}"
    signals = r["signals"]
    assert isinstance(signals, dict)
    parts = [head, str(r["name"])]
    parts += [f"{k}={_fmt(v)}" for k, v in signals.items()]
    if "e2e" in r:
        parts.append(f"e2e={r['e2e']}")
    if r["out_of_range"]:
        parts.append("out_of_range=" + ",".join(r["out_of_range"]))  # type: ignore[arg-type]
    return " ".join(parts)
