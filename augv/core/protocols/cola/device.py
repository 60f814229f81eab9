"""What a CoLa scanner says about itself: the device status of every scan, its measuring state,
its identity, and the first number of an answer (a result, a state).
"""

from __future__ import annotations

from augv.core.protocols.cola.a import Tokens, parse_number
from augv.core.protocols.cola.telegram import BadScan, Telegram

# SetAccessMode levels and their well-known default passwords (hashes as SICK documents them).
ACCESS_AUTHORIZED_CLIENT = 0x03
PASSWORD_AUTHORIZED_CLIENT = 0xF4724744

DEVICE_STATUS: dict[int, tuple[str, str]] = {
    0: ("ok", "ok"),
    1: ("fault", "device error"),
    2: ("warning", "pollution warning"),
    3: ("fault", "pollution error"),
    4: ("fault", "pollution error"),
    5: ("fault", "pollution error with device error"),
}
"""The second device-status byte of ``LMDscandata`` -> (level, meaning). 0-3 as the telegram
listing and snark's packets.h give them; 4 and 5 are the LMS5xx pollution errors (Wireshark's
dissector names 5). Any other value is a status nobody documents: a fault, not a guess."""


def status_meaning(status: tuple[int, int]) -> tuple[str, str]:
    """(level, meaning) of the two device-status bytes: level ``ok``, ``warning`` or
    ``fault``. The first byte is not judged: the real LMS111 at hand sends 1 in it for its
    first seven scans after LMCstartmeas with ordinary ranges, and no reference documents it
    (snark calls it "always zero"); it is reported as it is."""
    level, meaning = DEVICE_STATUS.get(status[1], ("fault", f"unknown device status {status[1]}"))
    return level, meaning


SC_DEVICE_STATES = {0: "busy", 1: "ready", 2: "error"}
"""``sRA SCdevicestate``: 0 busy (warming up, or measuring not started), 1 ready, 2 error."""
STLMS_STATES = {
    0: "undefined",
    1: "initialisation",
    2: "configuration",
    3: "idle",
    4: "rotating",
    5: "in preparation",
    6: "ready",
    7: "ready for measurement",
}
"""``sRA STlms`` state (its first value): 7 is ready for measurement (clearpath LMS1xx waits for
7; snark's packets.h lists the same states)."""


def first_uint(tg: Telegram, width: int = 1) -> int | None:
    """The first argument of a telegram as an unsigned number: CoLa A's first token, CoLa B's
    first ``width`` bytes (big-endian); None when there is none."""
    if isinstance(tg.args, bytes):
        if len(tg.args) < width:
            return None
        return int.from_bytes(tg.args[:width], "big")
    return parse_number(tg.args[0]) if tg.args else None


def parse_device_ident(tg: Telegram) -> tuple[str, str] | None:
    """``sRA DeviceIdent`` -> (name, version), e.g. ("LMS1xx", "V1.80"): two length-prefixed
    strings (CoLa B: u16 length; CoLa A: a hex length token, the text may hold spaces). None
    when the answer does not have that shape."""
    if isinstance(tg.args, bytes):
        out: list[str] = []
        p, a = 0, tg.args
        for _ in range(2):
            if p + 2 > len(a):
                return None
            k = int.from_bytes(a[p : p + 2], "big")
            p += 2
            if p + k > len(a):
                return None
            out.append(a[p : p + k].decode("latin-1"))
            p += k
        return out[0], out[1]
    t = Tokens(tg.args)
    try:
        return t.string(), t.string()
    except BadScan:
        return None

