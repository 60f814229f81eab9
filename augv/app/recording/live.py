"""``augv run --foxglove``: a live view of the run in the Foxglove app, through foxglove-sdk.

:class:`LiveSink` is a :class:`~augv.app.recording.recorder.Sink` of the run recorder: it starts the
SDK's WebSocket server (the Foxglove WebSocket protocol) on its own context and advertises the
recording's channels (:mod:`augv.app.recording.channels`), the same topics, schemas and encodings,
and logs every message the recorder's writer thread builds. It is read-only: no capability is
advertised (no client publishing, parameters or services). The SDK keeps a bounded backlog per
client and drops the oldest message when a client does not read (``backlog``), so a slow
viewer loses messages; the frame loop never waits for it, since only the writer thread logs.
Bound to 127.0.0.1 unless told otherwise: a viewer elsewhere on the vehicle's network is a
deliberate choice (``--foxglove 0.0.0.0:8765``).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

import foxglove

from augv.app.recording import channels as rc
from augv.core.errors import InputError
from augv.core.log import get_logger

log = get_logger(__name__)

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
STOP_WAIT_S = 1.0  # the server's stop waits on every client's close handshake: not for long


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``HOST`` or ``:PORT`` -> (host, port); the defaults fill what is left out
    (port 0: any free port)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, ""
    host = host.strip("[]") or DEFAULT_HOST
    if not port:
        return host, DEFAULT_PORT
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InputError(f"--foxglove {text!r}: expected HOST:PORT with a port from 0 to 65535")
    return host, int(port)


class LiveSink:
    """The Foxglove WebSocket server as a recorder sink (see the module docstring)."""

    def __init__(
        self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, backlog: int = 256
    ) -> None:
        self.host, self.port = host, port
        self.backlog = backlog
        self.context = foxglove.Context()
        self.server: foxglove.WebSocketServer | None = None
        self._channels: dict[str, foxglove.Channel | foxglove.BaseChannel] = {}
        self.messages = 0

    def open(self, channels: Mapping[str, rc.ChannelSpec]) -> None:
        try:
            self.server = foxglove.start_server(
                name="augv", host=self.host, port=self.port, context=self.context,
                capabilities=[], message_backlog_size=self.backlog,
            )
        except Exception as exc:  # the SDK raises its own error type for a port in use
            raise InputError(f"--foxglove {self.host}:{self.port}: cannot listen: {exc}") from exc
        self.port = self.server.port
        for topic, s in channels.items():
            if s.schema_name:
                schema = foxglove.Schema(name=s.schema_name, encoding=s.schema_encoding,
                                         data=s.schema_data)
                self._channels[topic] = foxglove.Channel(
                    topic, schema=schema, message_encoding=s.message_encoding,
                    context=self.context, metadata=dict(s.metadata) or None)
            else:
                # raw bytes have no schema, which foxglove.Channel does not take: the context's
                # own constructor does
                self._channels[topic] = self.context._create_channel(
                    topic, message_encoding=s.message_encoding, schema=None,
                    metadata=dict(s.metadata) or None)
        log.info("foxglove_server_listening", host=self.host, port=self.port,
                 channels=len(channels))

    def write(self, topic: str, log_ns: int, seq: int, data: bytes,
              publish_ns: int | None = None) -> None:
        # the SDK's log takes one time: the log time, in order on every channel
        self._channels[topic].log(data, log_time=log_ns)
        self.messages += 1

    def close(self, summary: Mapping[str, str]) -> None:
        for ch in self._channels.values():
            ch.close()
        server, self.server = self.server, None
        if server is None:
            return
        # the SDK's stop() waits for each client to answer its close, which a client that has
        # stopped reading never does (measured: 49 s); the process does not wait for that
        stopper = threading.Thread(target=server.stop, name="foxglove-stop", daemon=True)
        stopper.start()
        stopper.join(STOP_WAIT_S)
        if stopper.is_alive():
            log.warning("foxglove_server_stop_pending", waited_s=STOP_WAIT_S,
                        note="a client does not answer the close; the process goes on")
