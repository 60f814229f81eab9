"""SICK CoLa A (ASCII) and CoLa B (binary): framing, telegrams, LMDscandata, the device's words.

Pure: bytes in, typed messages out; no I/O, no clock (the caller passes the host receive time).
One module a thing:

- :mod:`.a`, :mod:`.b`: each dialect's framer, parser and request writer;
- :mod:`.dialect`: the dialect a configuration names, as one object (:func:`dialect`);
- :mod:`.telegram`: what both parse into (:class:`Telegram`, :class:`ColaError`) and the
  arguments both write (:class:`Arg`);
- :mod:`.sopas`: the SOPAS error codes of ``sFA``;
- :mod:`.scandata`: the LMDscandata decoder and its scan message;
- :mod:`.device`: device status, measuring state, identity;
- :mod:`.encoder`: LMDscandata written (the simulated scanner, the benchmarks).

The records of ``augv decode cola-a|cola-b`` are made in :mod:`augv.core.protocols.records`.
The names below are the ones the rest of the project reads through this package.
"""

from augv.core.protocols.cola.a import FramerA, parse_a, parse_hex_run, parse_number
from augv.core.protocols.cola.b import B_MAGIC, FramerB, encode_b, parse_b, xor
from augv.core.protocols.cola.device import (
    ACCESS_AUTHORIZED_CLIENT,
    PASSWORD_AUTHORIZED_CLIENT,
    SC_DEVICE_STATES,
    STLMS_STATES,
    first_uint,
    parse_device_ident,
    status_meaning,
)
from augv.core.protocols.cola.dialect import (
    COLA_A,
    COLA_B,
    DIALECTS,
    Dialect,
    by_eihstcola,
    dialect,
)
from augv.core.protocols.cola.encoder import ScanLayout
from augv.core.protocols.cola.scandata import (
    DIST_SCALES,
    MAX_RANGE_M,
    ScanData,
    decode_telegram,
    is_scandata,
)
from augv.core.protocols.cola.sopas import SOPAS_ERRORS
from augv.core.protocols.cola.telegram import Arg, ColaError, Telegram, text, u8, u16, u32

__all__ = [
    "ACCESS_AUTHORIZED_CLIENT",
    "B_MAGIC",
    "COLA_A",
    "COLA_B",
    "DIALECTS",
    "DIST_SCALES",
    "MAX_RANGE_M",
    "PASSWORD_AUTHORIZED_CLIENT",
    "SC_DEVICE_STATES",
    "SOPAS_ERRORS",
    "STLMS_STATES",
    "Arg",
    "ColaError",
    "Dialect",
    "FramerA",
    "FramerB",
    "ScanData",
    "ScanLayout",
    "Telegram",
    "by_eihstcola",
    "decode_telegram",
    "dialect",
    "encode_b",
    "first_uint",
    "is_scandata",
    "parse_a",
    "parse_b",
    "parse_device_ident",
    "parse_hex_run",
    "parse_number",
    "status_meaning",
    "text",
    "u8",
    "u16",
    "u32",
    "xor",
]
