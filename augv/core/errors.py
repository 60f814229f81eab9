"""The project's one error tree: what can go wrong, and what each layer does about it.

::

    AugvError                 an operator-readable message; a CLI exit of 1 (the environment)
    ├── ConfigError           a configuration, scenario or route file is wrong: names the key,
    │                         the value and what is allowed; exit 2
    ├── InputError            an argument or input file is invalid (cost array, goal, a file
    │                         that is not what its name says); exit 2
    │   └── DecodeError       a recorded file whose container is corrupt (not device bytes:
    │                         decoders never raise on those, they count rejects by reason)
    ├── EncodeError           a value the wire format does not allow (a CAN signal out of its
    │                         DBC range): refused at the sender, nothing is sent. In the frame
    │                         loop it is an internal error that ends in a STOP, not an exit code
    └── DeviceError           a device failed; the device lifecycle (:mod:`drivers.lifecycle`)
        │                     counts it by kind, closes the transport, backs off and reopens
        ├── DeviceGone        the transport is gone: EOF, zero-byte reads, EIO, reset, bus-off
        ├── DeviceTimeout     a step of the device's session got no answer in time
        └── DeviceRefused     the device answered with an error (CoLa ``sFA``, a refused mode)

The CLI (:mod:`augv.app.cli`) prints an :class:`AugvError`'s message and exits with its
``exit_code``; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class AugvError(Exception):
    """An error with a message fit for an operator; the CLI prints it and exits non-zero."""

    exit_code = 1


class ConfigError(AugvError):
    """A configuration or scenario file is malformed: names key, value and what is allowed."""

    exit_code = 2


class InputError(AugvError):
    """An argument to a core function (cost array, goal, start) or an input file is invalid."""

    exit_code = 2


class DecodeError(InputError):
    """A recorded file's container (not its device bytes) is corrupt or of another format."""


class EncodeError(AugvError):
    """A value the wire format does not allow; raised at the sender before anything is sent."""


class DeviceError(AugvError):
    """A device failed. The lifecycle counts it under :attr:`kind`, logs it as
    ``<device>_<event>`` and reconnects."""

    kind = "device_errors"
    event = "device_error"


class DeviceGone(DeviceError):
    """The device vanished: EOF, zero-byte reads, I/O error, socket reset, bus-off."""

    kind = "device_gone"
    event = "device_gone"


class DeviceTimeout(DeviceError):
    """A step of the device session got no answer in time (the step is the message)."""

    kind = "timeouts"
    event = "timeout"


class DeviceRefused(DeviceError):
    """The device answered a request with an error code."""

    kind = "device_errors"

    def __init__(self, step: str, code: int | None, meaning: str) -> None:
        super().__init__(f"{step}: {meaning}" + ("" if code is None else f" (code {code})"))
        self.step = step
        self.code = code
        self.meaning = meaning
