"""``augv decode FAMILY FILE``: decode a recorded device byte stream into JSON lines.

One line per decoded message, then one summary line with the reject counts by reason. The
file is raw device bytes, or an ``augv record`` recording (its device bytes are decoded). The
schema of every family is in docs/decoding.md. A file in which nothing decodes (empty, or not
that family's bytes) is an error, exit status 2: one line on stderr, with the reject counts and
the families it does decode as, if any, and nothing on stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
from collections.abc import Iterator

import structlog

from augv.app.commands import plain
from augv.app.files import read_input
from augv.core import families
from augv.core.errors import AugvError, InputError
from drivers import recording


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "decode",
        help="decode a recorded device stream (raw bytes) into JSON lines",
        description=plain(__doc__).splitlines()[0],
    )
    p.add_argument("family", choices=sorted(families.byte_families()), help="protocol family")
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


def load_decoder(family: str) -> families.DecodeStream:
    """The family's ``decode_stream``, or an AugvError saying which module is missing."""
    target = families.FAMILIES[family].records
    try:
        return families.FAMILIES[family].decoder()
    except ImportError as exc:
        raise AugvError(
            f"the {family} decoder is not available: {target} cannot be imported ({exc})"
        ) from None
    except AttributeError:
        raise AugvError(
            f"the {family} decoder is not available: {target} is not defined in its module"
        ) from None


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Info events off while the decoders run: the reject counts they log are in the summary
    line (or the error), and the other families' are not the user's."""
    saved = structlog.get_config()
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    try:
        yield
    finally:
        structlog.configure(**saved)


def _other_families(family: str, data: bytes) -> list[str]:
    """The other families that find messages in ``data``, as "nmea (12 messages)"."""
    found = []
    for other in sorted(families.byte_families()):
        if other == family:
            continue
        try:
            with _quiet():
                records, _ = families.FAMILIES[other].decoder()(data)
        except (ImportError, AttributeError):
            continue  # an unavailable decoder cannot hint
        if records:
            found.append(f"{other} ({len(records)} messages)")
    return found


def _nothing_decoded(name: str, family: str, data: bytes, rejects: dict[str, int]) -> InputError:
    counts = ", ".join(f"{k} {v}" for k, v in sorted(rejects.items())) or "none"
    hint = _other_families(family, data)
    advice = (
        f"it decodes as {' and '.join(hint)}" if hint else "no other family decodes it either"
    )
    return InputError(
        f"{name}: no {family} messages in {len(data)} bytes (rejected: {counts}); {advice}"
    )


def run(args: argparse.Namespace) -> int:
    decode_stream = load_decoder(args.family)
    name = "standard input" if args.file == "-" else args.file
    data = recording.payload(read_input(args.file, "recording"))
    if not data:
        raise InputError(f"{name}: empty, no bytes to decode")
    if args.lms2xx_mode is not None and args.family != "lms2xx":
        raise InputError(f"--lms2xx-mode applies to the lms2xx family, not {args.family}")
    with _quiet():
        if args.lms2xx_mode is not None:
            records, rejects = decode_stream(data, measuring_mode=args.lms2xx_mode)  # type: ignore[call-arg]
        else:
            records, rejects = decode_stream(data)
    if not records:  # the error alone: its line has the counts the summary would
        raise _nothing_decoded(name, args.family, data, rejects)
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
