"""Is the GPS telling the truth? Two pure checks on fixes that keep arriving but lie.

A receiver can keep sending valid, well-formed epochs every 100 ms while what they say is not
new: a frozen receiver (or a gateway replaying its last buffer) repeats one time and one
position; a receiver whose clock runs backwards, or jumps, stamps positions with times that
cannot be. The host's receive time says nothing about either: it is always fresh. So freshness
is judged by the **receiver's own clock** (:func:`clock_update`):

- every new epoch with a time (a refinement of an epoch already seen, ``revision`` > 0, is not
  a new epoch) is placed on a continuous time line: its time of day unwrapped at midnight from
  the epoch before, and its date, where it has one, must be the date that unwrapping implies
  (a date that changes without a midnight — a week-rollover, a wrong RMC — is a clock jump);
- its *offset*, receiver time minus host receive time, is the receiver's clock minus the host's
  less the epoch's latency (serial line, buffers, the host's scheduling). Over a healthy stream
  it is constant but for that latency. The *reference* is the largest offset seen (the epoch
  that came through fastest), following a slow drift of the two clocks (``DRIFT_PER_S``);
- the epoch is **fresh** when its time is later than the epoch before's by about the host's
  step (no more than ``[gps_checks] time_tolerance_s`` beyond it) and its offset is no more than
  the tolerance below the reference. A repeated time (*frozen*), an earlier one (*backwards*),
  a step far beyond the host's (*jumped forward*) or a date the time line does not give is not
  fresh, and the clock is no longer trusted; an offset further below the reference (*late*: the
  receiver's clock advanced less than the host's, the data is older than it claims, as from a
  slow clock or a replayed buffer) is not fresh either, while the clock stays trusted;
- an untrusted clock is trusted again once epochs have advanced in step with the host's clock
  (each step of the receiver's time within the tolerance of the host's step) for
  ``time_settle_s``; the reference is then the largest offset of that run (after a step back of
  the receiver's clock, its new time line). Until then no epoch is fresh.

The frame's ``gps_time`` input (:mod:`augv.core.frame`) is the age of the newest fresh epoch
against ``[limits] gps_timeout_s``: past it with the clock untrusted or its last epoch late,
``FAULT`` and the STOP says ``GPS_FROZEN``; past it for want of timed epochs, ``STALE``
(``STALE_GPS``). A fix that is not
fresh is not given to the estimator.

The absolute date is not compared with the host's calendar: the core has no wall clock, and the
vehicle's computer may have none it can trust (no network, no RTC battery); only the date's
progression is checked. A leap second (23:59:60, then 00:00:00) looks to this check like a clock
that stood for a second: a stop of about ``time_settle_s`` plus a second, once in years.

**Jumps** (:func:`jump_update`): the estimator refuses a fix farther from its estimate than its
``[estimator] relock_offset_m`` (no step of the receiver's wander can be that large) and, if such
fixes persist for ``relock_after_s``, restarts its position from them. Neither is a reason to
drive: from the first such fix the ``gps_jump`` input is ``FAULT`` and the STOP says
``GPS_JUMP``, until **fixes have been accepted by the estimator's gate, with none refused, for
``[gps_checks] jump_settle_s``** (counted from the first accepted one; fixes without a position
neither count nor interrupt). A jump that ends by itself (the fixes come back to the estimate)
clears after ``jump_settle_s``; one that persists is re-locked to by the estimator and then
clears ``jump_settle_s`` after the re-lock, when the new position has held: that is the rule by
which a receiver that re-converged elsewhere (a vehicle moved while off, a long outage) is
believed again.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field, replace

from augv.core.config import spec
from augv.core.protocols.nmea import GpsFix

DAY_S = 86_400.0
EPS_S = 1e-9  # host times are whole nanoseconds: sums of periods must not slip an epoch
DRIFT_PER_S = 1e-3
"""How fast the reference offset may fall: 1000 ppm, ten times a free-running crystal's error,
so a host clock without NTP never looks like a late receiver, while a frozen receiver (whose
offset falls at 1 s/s) is seen within the tolerance."""


@dataclass(frozen=True)
class GpsCheckConfig:
    """``[gps_checks]``: when the receiver's own clock and positions are believed."""

    time_tolerance_s: float = field(
        default=0.5,
        metadata=spec(
            min=0.02, max=10.0,
            doc="an epoch may come this much later (or earlier) than the receiver's clock says",
        ),
    )
    time_settle_s: float = field(
        default=1.0,
        metadata=spec(
            min=0.0, max=600.0,
            doc="a clock that stood, ran back or jumped: this long in step before it counts",
        ),
    )
    jump_settle_s: float = field(
        default=2.0,
        metadata=spec(
            min=0.0, max=600.0,
            doc="after a fix beyond the estimator's relock_offset_m: accepted fixes this long",
        ),
    )


# --- the receiver's clock ----------------------------------------------------------------------


@dataclass(frozen=True)
class ClockState:
    """What :func:`clock_update` knows of the receiver's clock (immutable). Receiver times are
    seconds on one continuous line: the first epoch's time of day, then each epoch's step from
    the one before, unwrapped at midnight; ``date0`` is the date of that line's day 0."""

    last_s: float | None = None  # receiver time of the newest epoch on the time line
    last_tod_s: float | None = None  # its time of day
    date0: dt.date | None = None  # the date of day 0 of the time line (None: no date yet)
    last_host_s: float | None = None
    ref_offset_s: float | None = None  # the largest receiver - host offset (the fastest epoch)
    trusted: bool = True
    why: str = ""  # why the clock is not trusted, or why the last epoch was late
    settle_from_s: float | None = None  # host time the current in-step run began (untrusted)
    settle_ref_s: float = -math.inf  # the largest offset of that run
    fresh_s: float | None = None  # host time of the newest fresh epoch
    epochs: int = 0  # timed epochs seen
    refused: int = 0  # of which not fresh


@dataclass(frozen=True)
class ClockVerdict:
    fresh: bool
    why: str = ""  # why not


UNTIMED = ClockVerdict(True, "no time")  # an epoch without a time is not judged


def _on_time_line(state: ClockState, fix: GpsFix) -> tuple[float, dt.date | None, str]:
    """The epoch's receiver time on the state's time line, the line's day-0 date after it, and
    what is wrong with its date ("" when nothing). A date that disagrees with the line is taken
    as the line's from here on: the clock jumped once, and is judged in step again after it."""
    assert fix.time_us is not None
    tod = fix.time_us / 1e6
    if state.last_s is None or state.last_tod_s is None:
        t = tod
    else:
        t = state.last_s + (tod - state.last_tod_s + DAY_S / 2) % DAY_S - DAY_S / 2
    day = round((t - tod) / DAY_S)
    if fix.date is None:
        return t, state.date0, ""
    date0 = fix.date - dt.timedelta(days=day)
    if state.date0 is None or date0 == state.date0:
        return t, date0, ""
    expected = state.date0 + dt.timedelta(days=day)
    return t, date0, f"date {fix.date.isoformat()} where the time says {expected.isoformat()}"


def clock_update(
    state: ClockState, fix: GpsFix, cfg: GpsCheckConfig
) -> tuple[ClockState, ClockVerdict]:
    """One new epoch (never a refinement: ``revision`` 0) received at ``fix.host_time``."""
    if fix.time_us is None:
        return state, UNTIMED
    host = fix.host_time
    t, date0, why = _on_time_line(state, fix)
    offset = t - host
    tol = cfg.time_tolerance_s
    late = ""
    if state.last_s is not None and state.last_host_s is not None and not why:
        step, host_step = t - state.last_s, host - state.last_host_s
        if step == 0.0:
            why = "frozen: the receiver repeats its time"
        elif step < 0.0:
            why = f"backwards: the receiver's time went back {-step:.3f} s"
        elif step - host_step > tol:
            why = f"jumped forward {step:.3f} s in {host_step:.3f} s"
        elif state.trusted and state.ref_offset_s is not None:
            behind = state.ref_offset_s - offset
            if behind > tol:
                late = f"late: the receiver's clock is {behind:.3f} s behind the host's"
    in_step = not why and (state.last_host_s is None or state.last_s is None or abs(
        (t - state.last_s) - (host - state.last_host_s)) <= tol)
    base = replace(state, last_s=t, last_tod_s=fix.time_us / 1e6, date0=date0,
                   last_host_s=host, epochs=state.epochs + 1)
    if state.trusted and not why:
        if late:  # its data is older than it claims: not fresh, but the clock still runs
            return replace(base, why=late, refused=state.refused + 1), ClockVerdict(False, late)
        ref = offset
        if state.ref_offset_s is not None and state.last_host_s is not None:
            decayed = state.ref_offset_s - DRIFT_PER_S * max(0.0, host - state.last_host_s)
            ref = max(offset, decayed)
        return replace(base, ref_offset_s=ref, fresh_s=host, why=""), ClockVerdict(True)
    if state.trusted:  # stood, ran back or jumped: the clock is not trusted from here
        new = replace(base, trusted=False, why=why, settle_from_s=None,
                      settle_ref_s=-math.inf, refused=state.refused + 1)
        return new, ClockVerdict(False, why)
    # not trusted: trusted again once in step with the host for time_settle_s
    if not in_step:
        new = replace(base, why=why or state.why, settle_from_s=None, settle_ref_s=-math.inf,
                      refused=state.refused + 1)
        return new, ClockVerdict(False, new.why)
    start = state.settle_from_s if state.settle_from_s is not None else host
    run_ref = max(state.settle_ref_s, offset)
    if host - start >= cfg.time_settle_s - EPS_S:
        new = replace(base, trusted=True, why="", settle_from_s=None, settle_ref_s=-math.inf,
                      ref_offset_s=run_ref, fresh_s=host)
        return new, ClockVerdict(True)
    new = replace(base, settle_from_s=start, settle_ref_s=run_ref, refused=state.refused + 1)
    return new, ClockVerdict(False, f"{state.why}; in step again for {host - start:.1f} s of "
                                    f"{cfg.time_settle_s} s")


# --- jumps -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JumpState:
    """What :func:`jump_update` knows (immutable)."""

    active: bool = False
    since_s: float | None = None  # host time of the first fix of the jump
    accepted_since_s: float | None = None  # host time of the first of the accepted run after it
    offset_m: float = 0.0  # the largest offset of the jump
    jumps: int = 0

    def why(self, cfg: GpsCheckConfig) -> str:
        if not self.active:
            return ""
        return (f"a fix {self.offset_m:.0f} m from the estimate; it holds until fixes are "
                f"accepted for {cfg.jump_settle_s} s")


# the estimator's outcomes (augv.core.estimator.FixOutcome values) that place a fix
_ACCEPTED = "used"
_POSITION_OUTCOMES = frozenset({"used", "refused", "absorbed", "relocked"})


def jump_update(
    state: JumpState,
    outcome: str,
    offset_m: float | None,
    host_s: float,
    relock_offset_m: float,
    cfg: GpsCheckConfig,
) -> JumpState:
    """One fix the estimator placed: its outcome, its distance from the estimate (None where the
    estimator did not compare it) and its host receive time."""
    if outcome not in _POSITION_OUTCOMES:
        return state  # no position, late, a duplicate: says nothing either way
    if outcome in ("refused", "relocked") and offset_m is not None and offset_m > relock_offset_m:
        if not state.active:
            return JumpState(True, host_s, None, offset_m, state.jumps + 1)
        return replace(state, accepted_since_s=None, offset_m=max(state.offset_m, offset_m))
    if not state.active:
        return state
    if outcome != _ACCEPTED:
        return replace(state, accepted_since_s=None)
    start = state.accepted_since_s if state.accepted_since_s is not None else host_s
    if host_s - start >= cfg.jump_settle_s - EPS_S:
        return JumpState(jumps=state.jumps)
    return replace(state, accepted_since_s=start)
