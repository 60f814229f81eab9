"""``augv decode FAMILY FILE``: decode a recorded device byte stream into JSON lines.

One line per decoded message, then one summary line with the reject counts by reason. The
file is raw device bytes, or an ``augv record`` recording (its device bytes are decoded). The
schema of every family is in docs/decoding.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from augv.core.errors import AugvError, InputError
from augv.core.protocols import records as families
from drivers import recording


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "decode",
        help="decode a recorded device stream (raw bytes) into JSON lines",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("family", choices=sorted(families.FAMILIES), help="protocol family")
    p.add_argument("file", help="raw bytes or an augv-raw recording ('-' for standard input)")
    p.add_argument(
        "--lms2xx-mode",
        type=int,
        choices=range(7),
        metavar="0..6",
        help="lms2xx measuring mode (0-2: 8 m, 13-bit ranges; 3-4: 16 m; 5-6: 32 m); default: "
        "from a 0xF4/0xF7 configuration reply in the stream, else the shared recordings' mode 4",
    )
    p.set_defaults(func=run)


def _read(path: str) -> bytes:
    if path == "-":
        return sys.stdin.buffer.read()
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a recording") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read: {exc.strerror}") from None


def load_decoder(family: str) -> families.DecodeStream:
    """The family's ``decode_stream``, or an AugvError saying which module is missing."""
    target = families.FAMILIES[family]
    try:
        return families.decoder(family)
    except ImportError as exc:
        raise AugvError(
            f"the {family} decoder is not available: {target} cannot be imported ({exc})"
        ) from None
    except AttributeError:
        raise AugvError(
            f"the {family} decoder is not available: {target} is not defined in its module"
        ) from None


def run(args: argparse.Namespace) -> int:
    decode_stream = load_decoder(args.family)
    data = recording.payload(_read(args.file))
    if args.lms2xx_mode is not None:
        if args.family != "lms2xx":
            raise InputError(f"--lms2xx-mode applies to the lms2xx family, not {args.family}")
        records, rejects = decode_stream(data, measuring_mode=args.lms2xx_mode)  # type: ignore[call-arg]
    else:
        records, rejects = decode_stream(data)
    out = sys.stdout
    for rec in records:
        out.write(json.dumps(rec, allow_nan=False) + "\n")
    summary = {
        "type": "summary",
        "family": args.family,
        "bytes": len(data),
        "messages": len(records),
        "rejects": dict(sorted(rejects.items())),
    }
    out.write(json.dumps(summary) + "\n")
    return 0
