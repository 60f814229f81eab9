"""What a laser scanner says about itself, held in its device's health.

Both SICK families report a device status with every scan (and the LMS2xx with every reply):
ok, a warning (pollution of the front screen), or an error. :class:`StatusLatch` turns the
newest one into the health record the supervisor reads:

- an error is a **fault**: ``health.detail["fault"]`` holds its text (the process turns it into
  ``FrameInputs.faults["lasers.<name>"]``, and the frame stops), and the driver hands no scan
  on while it holds: a scanner that says it is broken does not get its beams fused as free
  space. The fault clears with the first scan whose status is no longer an error;
- a warning is shown (``health.detail["warning"]``) and logged; scans flow;
- ``health.detail["device_status"]`` is the newest status in words, whatever its level.

Each change of level or meaning is logged once (``<kind>_device_fault``,
``<kind>_device_warning``, ``<kind>_device_ok``), never once per scan.
"""

from __future__ import annotations

from augv.core.log import get_logger
from drivers.lifecycle import Health

log = get_logger(__name__)

LEVELS = ("ok", "warning", "fault")


class StatusLatch:
    """The device status of one scanner, kept in ``health``; ``kind`` prefixes the log
    events (``cola``, ``lms2xx``)."""

    def __init__(self, health: Health, kind: str) -> None:
        self.health = health
        self.kind = kind
        self._last: tuple[str, str] | None = None

    @property
    def faulted(self) -> bool:
        return bool(self.health.detail.get("fault"))

    def update(self, level: str, meaning: str, raw: object) -> bool:
        """Take the status of the newest telegram (``raw`` as the device sent it, for the log);
        True if a scan that carried it may be handed on."""
        if level not in LEVELS:
            raise ValueError(f"unknown status level {level!r}")
        detail = self.health.detail
        detail["device_status"] = meaning
        if level == "fault":
            detail["fault"] = f"device status: {meaning} ({raw})"
            detail.pop("warning", None)
        else:
            detail.pop("fault", None)
            if level == "warning":
                detail["warning"] = meaning
            else:
                detail.pop("warning", None)
        if self._last != (level, meaning):
            self._last = (level, meaning)
            event = f"{self.kind}_device_{level}"
            fields = {"device": self.health.name, "status": meaning, "raw": str(raw)}
            if level == "fault":
                log.error(event, **fields)
            elif level == "warning":
                log.warning(event, **fields)
            else:
                log.info(event, **fields)
        return level != "fault"

    def reset(self) -> None:
        """A new connection: what the last one said no longer holds (the first scan or reply
        of the new one says it again)."""
        self._last = None
        for key in ("fault", "warning", "device_status"):
            self.health.detail.pop(key, None)
