"""gpsd's side of the status socket, pure: the ``WATCH`` keys gpsd's clients send, the
``DEVICES`` object, and the ``TPV`` and ``SKY`` reports of one ``FRAME`` (docs/status.md,
"gpsd's clients").

gpspipe, cgps and the Python ``gps`` module speak gpsd's JSON protocol: they send
``?WATCH={"enable":true,"json":true}`` and read ``TPV`` (time, position, velocity) and ``SKY``
(the receiver's satellites and dilution) reports. A client whose ``WATCH`` names one of gpsd's
keys gets those reports instead of augv's ``FRAME``: a ``TPV`` of the navigation estimate (the
device ``augv:estimate``) every frame, a ``SKY`` of the GPS receiver where it told its
satellites or HDOP. The fields and their order are gpsd's (``gpsd_json(5)``, and the ``.chk``
files of gpsd's regression logs); what augv cannot serve (NMEA, raw data, PPS, timing, AIS) is
accepted, ignored and echoed as off, as gpsd echoes the policy in force.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from drivers.transport import TransportConfig

ESTIMATE_PATH = "augv:estimate"

AUGV_WATCH_KEYS = ("enable",)
# gpsd's ?WATCH keys (gpsd's json_watch_read; the Python client sends the booleans, "raw" and
# "device"), and "class", which gpsd checks is "WATCH" if it is there.
GPSD_WATCH_KEYS = ("class", "device", "enable", "json", "nmea", "pps", "raw", "remote",
                   "scaled", "split24", "timing")
_BOOLEANS = ("enable", "json", "nmea", "pps", "scaled", "split24", "timing")

# gpsd's TPV "status": 6 GNSS with dead reckoning (what the estimate is: the receiver's fixes
# fused with the vehicle's speed and yaw rate), 5 dead reckoning alone (no valid fix now).
STATUS_DR, STATUS_GNSSDR = 5, 6


class WatchError(ValueError):
    """A ``?WATCH`` argument gpsd's rules refuse; the message names what is wrong."""


@dataclass(frozen=True)
class Device:
    """One entry of ``DEVICES``, as gpsd lists a device."""

    path: str
    driver: str
    subtype: str | None = None
    bps: int | None = None
    cycle_s: float | None = None

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"class": "DEVICE", "path": self.path, "driver": self.driver}
        if self.subtype is not None:
            out["subtype"] = self.subtype
        out["flags"] = 1  # gpsd's SEEN_GPS: a source of positions
        if self.bps is not None:  # a serial line
            out.update(native=0, bps=self.bps, parity="N", stopbits=1)
        if self.cycle_s is not None:
            out["cycle"] = self.cycle_s
        return out


def receiver_device(transport: TransportConfig) -> Device:
    """The GPS receiver as gpsd would list it: its serial port (or ``tcp://host:port``)."""
    if transport.kind == "tcp":
        return Device(f"tcp://{transport.host}:{transport.tcp_port}", "NMEA0183")
    return Device(transport.port, "NMEA0183", bps=transport.baudrate)


def estimate_device(frame_period_s: float) -> Device:
    """The navigation estimate as a device: one TPV per frame."""
    return Device(ESTIMATE_PATH, "augv", subtype="navigation estimate", cycle_s=frame_period_s)


def devices_object(devices: Sequence[Device]) -> dict[str, Any]:
    return {"class": "DEVICES", "devices": [d.as_json() for d in devices]}


@dataclass(frozen=True)
class WatchPolicy:
    """One client's subscription. ``gpsd``: it named one of gpsd's keys, so it gets TPV and SKY
    (while ``json``) instead of FRAME; it stays so for the connection, as gpsd keeps a key a
    later WATCH leaves out."""

    enable: bool = False
    gpsd: bool = False
    json: bool = False
    scaled: bool = False
    split24: bool = False
    device: str | None = None

    def wants(self, device: str) -> bool:
        return self.json and (self.device is None or self.device == device)


def apply_watch(policy: WatchPolicy, settings: Mapping[str, Any],
                device_paths: Sequence[str]) -> WatchPolicy:
    """The policy after ``?WATCH=<settings>``; :class:`WatchError` names a bad key or value."""
    unknown = sorted(set(settings) - set(GPSD_WATCH_KEYS))
    if unknown:
        raise WatchError(
            f"unknown key {unknown[0]!r}: allowed keys are {', '.join(AUGV_WATCH_KEYS)} "
            f"(augv's FRAME stream) and gpsd's {', '.join(GPSD_WATCH_KEYS)}"
        )
    for key in _BOOLEANS:
        if key in settings and not isinstance(settings[key], bool):
            raise WatchError(f"{key!r} must be true or false, got {json.dumps(settings[key])}")
    if "class" in settings and settings["class"] != "WATCH":
        raise WatchError(f"'class' must be \"WATCH\", got {json.dumps(settings['class'])}")
    raw = settings.get("raw", 0)
    if isinstance(raw, bool) or raw not in (0, 1, 2):
        raise WatchError(f"'raw' must be 0, 1 or 2, got {json.dumps(raw)}")
    for key in ("device", "remote"):
        if key in settings and not isinstance(settings[key], str):
            raise WatchError(f"{key!r} must be a string, got {json.dumps(settings[key])}")
    named_gpsd = bool(set(settings) - {"class", *AUGV_WATCH_KEYS})
    if not named_gpsd:  # augv's WATCH: only what it names changes
        return replace(policy, enable=settings.get("enable", policy.enable))
    # gpsd's rules: "enable" is true unless given; "json" keeps its value unless given; the
    # other flags and the device are as given or off
    device = settings.get("device") or None  # an empty path: every device
    if device is not None and device not in device_paths:
        raise WatchError(f"no such device as {device!r}: the devices are "
                         + ", ".join(device_paths))
    return WatchPolicy(
        enable=settings.get("enable", True),
        gpsd=True,
        json=settings.get("json", policy.json),
        scaled=settings.get("scaled", False),
        split24=settings.get("split24", False),
        device=device,
    )


def watch_echo(policy: WatchPolicy) -> dict[str, Any]:
    """The ``WATCH`` reply: augv's ``{"class":"WATCH","enable":...}``, or for a gpsd watch every
    field of gpsd's reply as it is in force (no NMEA, raw, timing or PPS output exists here)."""
    if not policy.gpsd:
        return {"class": "WATCH", "enable": policy.enable}
    out: dict[str, Any] = {
        "class": "WATCH", "enable": policy.enable, "json": policy.json, "nmea": False,
        "raw": 0, "scaled": policy.scaled, "timing": False, "split24": policy.split24,
        "pps": False,
    }
    if policy.device is not None:
        out["device"] = policy.device
    return out


def tpv(frame: Mapping[str, Any]) -> dict[str, Any]:
    """gpsd's ``TPV`` of the navigation estimate in a ``FRAME`` (docs/status.md): mode 1 before
    the estimate has a position, 2 with one, 3 where the receiver's latest fix gives an
    altitude; the position is the estimate's (``pose.lat``/``lon``), the altitude the
    receiver's (the estimate has none), track the estimate's heading clockwise from true
    north, ``epx``/``epy`` its one-sigma position error and ``eph`` the two combined."""
    out: dict[str, Any] = {"class": "TPV", "device": ESTIMATE_PATH}
    pose = frame.get("pose") or {}
    fix = frame.get("fix") or {}
    lat, lon = pose.get("lat"), pose.get("lon")
    if lat is None or lon is None:
        out["mode"] = 1
        out["time"] = frame.get("utc")
        return out
    alt = fix.get("alt_m") if fix.get("valid") and fix.get("mode") == 3 else None
    out["status"] = STATUS_GNSSDR if fix.get("valid") else STATUS_DR
    out["mode"] = 3 if alt is not None else 2
    out["time"] = frame.get("utc")
    out["lat"], out["lon"] = lat, lon
    if alt is not None:
        out["altMSL"] = out["alt"] = alt
    sigma = pose.get("std_m")
    if sigma is not None:
        out["epx"] = out["epy"] = sigma
    heading = pose.get("heading_deg")
    if heading is not None:  # counter-clockwise from east -> clockwise from north
        out["track"] = round((90.0 - heading) % 360.0, 1)
    if pose.get("speed_mps") is not None:
        out["speed"] = pose["speed_mps"]
    if sigma is not None:
        out["eph"] = round(sigma * 2**0.5, 2)
    return out


def sky(frame: Mapping[str, Any], receiver: str) -> dict[str, Any] | None:
    """gpsd's ``SKY`` of the GPS receiver: its HDOP and the satellites its fix used, where the
    latest fix gave them; None where it gave neither."""
    fix = frame.get("fix") or {}
    hdop, used = fix.get("hdop"), fix.get("satellites")
    if hdop is None and used is None:
        return None
    out: dict[str, Any] = {"class": "SKY", "device": receiver}
    if hdop is not None:
        out["hdop"] = hdop
    if used is not None:
        out["uSat"] = used
    return out
