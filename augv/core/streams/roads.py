"""The road-detection module's datagrams (docs/road-centroids.md), as the road driver publishes
them: each accepted one; a refused one is counted (``refused``) and given as its
:class:`~augv.core.roads.RoadRejection`, whose reason the driver logs."""

from __future__ import annotations

from augv.core.roads import RoadCentroids, parse_road_centroids
from augv.core.streams.base import Event, StreamDecoder


class RoadStream(StreamDecoder):
    family = "roads"
    message = RoadCentroids

    def feed(self, data: bytes, t: float) -> list[Event]:
        got = parse_road_centroids(data, t)
        if type(got) is not RoadCentroids:
            self._rejects["refused"] += 1
        return [got]
