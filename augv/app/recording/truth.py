"""The simulated world's truth in a run recording, beside the navigation's estimate.

A simulated run's ``run.mcap`` gets the truth channels of
:func:`augv.app.recording.channels.truth_channels` (docs/recording.md): at the start the scenario's
obstacles and trenches (``/truth/world``) and where the navigation's ``local`` plane lies in the
``world`` one (``/truth/tf``, again every second, so a viewer that seeks finds it); at every
frame the true front axle pose (``/truth/pose`` and ``world`` -> ``truth`` in ``/truth/tf``) and
the true footprint (``/truth/body``); at a contact its record (``/truth/contacts``) and its place
(``/truth/world``). :class:`TruthFeed` builds these messages the same way for both simulations:

- the fast mode hands each frame's true pose to its
  :class:`augv.app.recording.recorder.RunRecorder`, whose writer thread asks the feed for the
  messages, so they are written with the rest;
- the real-time ``augv sim`` cannot give them to ``augv run``, which records the run as it would
  on a vehicle: when the process has ended, :func:`add_truth` rewrites its ``run.mcap`` with
  the truth's messages merged in by log time, every record of the process's file kept, in its
  order (so ``augv replay`` reads the same run) and with its sequence numbers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from mcap.records import Attachment, Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from augv.app.recording import channels as rc
from augv.core.timestamps import to_ns
from augv.world.fast import FrameMap
from augv.world.runlog import Contact
from augv.world.world import World

LINK_PERIOD_S = 1.0  # world -> local again this often
TruthMessage = tuple[str, float, bytes]  # topic, the recording's time (s), data


class TruthFeed:
    """The truth channels' messages of one run in ``world``. ``nav_to_world`` maps the
    navigation's local plane into the world's; ``offset_s`` is added to the world's time to
    give the recording's (the real-time run's monotonic start; 0 in the fast mode)."""

    def __init__(self, world: World, nav_to_world: FrameMap, offset_s: float = 0.0) -> None:
        self.world = world
        self.offset_s = offset_s
        ox, oy = nav_to_world(0.0, 0.0)
        ex, ey = nav_to_world(1.0, 0.0)
        self.local = (ox, oy, math.atan2(ey - oy, ex - ox))  # the local plane's origin, turn
        self._next_link_s = -math.inf

    @staticmethod
    def channels() -> dict[str, rc.ChannelSpec]:
        return rc.truth_channels()

    def start(self, t: float = 0.0) -> list[TruthMessage]:
        """The world's scene and the local plane in it, at world time ``t``."""
        w = self.world
        s = w.scenario.spec
        crossable = w.vehicle.crossable_trench_width_m
        at = t + self.offset_s
        scene = rc.world_scene(
            at,
            [(o.name or f"obstacles[{i}]", o.outline(), o.height_m)
             for i, o in enumerate(s.obstacles)],
            [(tr.name or f"trenches[{i}]", tr.outline(), tr.depth_m, width > crossable + 1e-9)
             for i, (tr, width) in enumerate(zip(s.trenches, w.trench_widths, strict=True))],
        )
        return [(rc.TRUTH_WORLD, at, scene), *self._link(t)]

    def _link(self, t: float) -> list[TruthMessage]:
        at = t + self.offset_s
        self._next_link_s = t + LINK_PERIOD_S
        return [(rc.TRUTH_TF, at, rc.plane_transform(at, rc.WORLD, rc.LOCAL, *self.local))]

    def pose(self, t: float, x_m: float, y_m: float, yaw_rad: float) -> list[TruthMessage]:
        """The true front axle pose at world time ``t`` and the footprint there."""
        at = t + self.offset_s
        out = [
            (rc.TRUTH_POSE, at, rc.pose_in_frame(at, rc.WORLD, x_m, y_m, yaw_rad)),
            (rc.TRUTH_TF, at, rc.plane_transform(at, rc.WORLD, rc.TRUTH, x_m, y_m, yaw_rad)),
            (rc.TRUTH_BODY, at, rc.body_scene(at, self.world.outline(x_m, y_m, yaw_rad),
                                              yaw_rad)),
        ]
        if t >= self._next_link_s:
            out += self._link(t)
        return out

    def contact(self, contact: Contact) -> list[TruthMessage]:
        at = contact.t_s + self.offset_s
        return [(rc.TRUTH_CONTACTS, at, rc.contact_json(contact)),
                (rc.TRUTH_WORLD, at, rc.contact_scene(at, contact))]


def add_truth(path: Path, channels: Mapping[str, rc.ChannelSpec],
              messages: Iterable[TruthMessage]) -> int:
    """Rewrite the MCAP file ``path`` with ``messages`` on ``channels`` merged in: each one
    before the first of the file's messages logged after it; every record of the file
    (metadata, attachments, schemas, channels, messages with their sequence numbers) kept in
    its order. Written beside the file and renamed over it, so a failure leaves it as it was.
    Returns the messages added."""
    pending = sorted(messages, key=lambda m: m[1])
    tmp = path.with_name(path.name + ".tmp")
    added = 0
    try:
        with path.open("rb") as src, tmp.open("wb") as dst:
            writer = Writer(dst, compression=CompressionType.ZSTD)
            schemas: dict[int, int] = {}
            ids: dict[int, int] = {}
            truth: dict[str, int] = {}
            i = 0

            def flush(until_ns: int | None) -> None:
                nonlocal i
                while i < len(pending) and (until_ns is None
                                            or to_ns(pending[i][1]) <= until_ns):
                    topic, t, data = pending[i]
                    ns = to_ns(t)
                    writer.add_message(truth[topic], log_time=ns, data=data, publish_time=ns)
                    i += 1

            for record in StreamReader(src).records:
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    for topic, spec in channels.items():
                        sid = 0
                        if spec.schema_name:
                            sid = writer.register_schema(spec.schema_name, spec.schema_encoding,
                                                         spec.schema_data)
                        truth[topic] = writer.register_channel(topic, spec.message_encoding,
                                                               sid, dict(spec.metadata))
                elif isinstance(record, Schema) and record.id not in schemas:
                    schemas[record.id] = writer.register_schema(record.name, record.encoding,
                                                                record.data)
                elif isinstance(record, Channel) and record.id not in ids:
                    ids[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schemas.get(record.schema_id, 0),
                        dict(record.metadata))
                elif isinstance(record, Message):
                    flush(record.log_time)
                    writer.add_message(ids[record.channel_id], log_time=record.log_time,
                                       data=record.data, publish_time=record.publish_time,
                                       sequence=record.sequence)
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name,
                                          record.media_type, record.data)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, DataEnd):
                    break  # the summary section follows: the writer makes its own
            flush(None)
            added = i
            writer.finish()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return added
