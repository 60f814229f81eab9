"""The scenario's event timeline as conditions in force at a time.

Events (:class:`augv.world.scenario.EventSpec`) are intervals ``t_s <= t < until_s`` (a GPS
outage, a GPS jump, a laser cut or fault, VCU silence) or instants (e-stop pressed, released).
:meth:`Timeline.at` turns them into the :class:`Conditions` at time ``t``: the e-stop is a level,
pressed from a press until the next release. A simulation asks at every step and acts on what
changed (the fast mode, the real-time ``augv sim`` alike), so both read one timeline the same
way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from augv.world.scenario import EventSpec


@dataclass(frozen=True)
class Conditions:
    """What the timeline imposes at one time."""

    gps_outage: bool = False
    gps_offset_m: tuple[float, float] = (0.0, 0.0)  # east, north, added to the reported fix
    lasers_cut: frozenset[str] = frozenset()  # scanners sending nothing
    lasers_faulted: frozenset[str] = frozenset()  # scanners whose driver reports a fault
    vcu_silent: bool = False  # the VCU sends no VCU_State
    estop: bool = False  # the emergency stop is pressed

    @property
    def halting(self) -> bool:
        """Is an event in force that stops the vehicle by design (an outage of the GPS, a
        laser or the VCU's reports, or the e-stop)? A GPS jump moves the fix and stops
        nothing by itself."""
        return bool(self.gps_outage or self.lasers_cut or self.lasers_faulted or self.vcu_silent
                    or self.estop)


NOMINAL = Conditions()


class Timeline:
    def __init__(self, events: Sequence[EventSpec]) -> None:
        self.events = tuple(sorted(events, key=lambda e: (e.t_s, e.kind)))

    def at(self, t: float) -> Conditions:
        outage = silent = estop = False
        east = north = 0.0
        cut: set[str] = set()
        faulted: set[str] = set()
        for ev in self.events:
            if ev.t_s > t:
                break
            if ev.kind == "estop_press":
                estop = True
                continue
            if ev.kind == "estop_release":
                estop = False
                continue
            assert ev.until_s is not None  # an interval kind (checked when loaded)
            if t >= ev.until_s:
                continue
            if ev.kind == "gps_outage":
                outage = True
            elif ev.kind == "gps_jump":
                assert ev.offset_m is not None
                east += ev.offset_m[0]
                north += ev.offset_m[1]
            elif ev.kind == "laser_cut":
                cut.add(ev.scanner)
            elif ev.kind == "laser_fault":
                faulted.add(ev.scanner)
            elif ev.kind == "vcu_silence":
                silent = True
        if not (outage or silent or estop or cut or faulted or east or north):
            return NOMINAL
        return Conditions(outage, (east, north), frozenset(cut), frozenset(faulted), silent, estop)

    def changes(self) -> list[float]:
        """Every time at which the conditions may change, in order."""
        times = {ev.t_s for ev in self.events}
        times |= {ev.until_s for ev in self.events if ev.until_s is not None}
        return sorted(times)
