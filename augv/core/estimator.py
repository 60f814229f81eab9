"""Position and heading of the vehicle in the route's local frame: an extended Kalman filter that
dead-reckons from the VCU's speed and yaw rate and is corrected by a standalone GPS.

Conventions. Positions are east/north metres in a :class:`~augv.core.geodesy.LocalFrame` (the
route's tangent plane) of the vehicle frame's origin, the front axle centre. The heading is the
direction of the vehicle's x axis (forward) in that frame, in radians **counter-clockwise from
east**, wrapped to [-pi, pi): 0 drives east, pi/2 north. GPS course over ground (degrees
clockwise from true north) converts as ``heading = pi/2 - radians(course)``. The VCU's yaw rate is
degrees per second, positive counter-clockwise (to the left); its speed is metres per second,
negative when reversing, the rear axle's: the body turns about the rear axle
(``rear_axle_x_m``, which does not slip sideways), so on a turn the origin moves sideways at the
yaw rate times the wheelbase, and the course over ground (the antenna's direction of travel)
points out of the heading by that speed's angle. Time is seconds on the caller's clock (the
host's monotonic clock that stamps :attr:`GpsFix.host_time`); nothing here reads a clock.

State ``[east, north, heading, speed, yaw-rate bias, GPS bias east, GPS bias north, VCU speed
scale error]``:

- **The GPS error is a state, not white noise.** A receiver without differential correction
  wanders: about 10 m CEP with a time constant of minutes, so successive fixes share nearly all
  their error. Treated as independent 10 Hz measurements they would average the wander away on
  paper and leave a covariance a hundred times too small (and then a gate that refuses honest
  fixes). Instead the wander is a first-order Gauss-Markov bias per axis (stationary spread from
  ``gps_cep_m``, time constant ``gps_bias_time_constant_s``); a fix measures position + bias +
  a small white part (``gps_white_sigma_m``, grown with HDOP). The position's covariance
  therefore stays of the size of the wander, which no filter can remove without a second
  reference, while the sum position + bias, what the next fix will say, is known to decimetres:
  that sum is what the gate tests. The position estimate follows the wander only as far as the
  bias's slow return to zero says it must (early on it takes about half of each change of the
  fixes, less as fixes accumulate), and dead reckoning carries its shape between fixes.
- **Gate** on the squared Mahalanobis distance of the innovation (chi-square, 2 degrees of
  freedom, ``gate_chi2``). A multipath jump of 5 m is many sigmas of that sum, and a fix outside
  the gate is never used as it stands. The rule that re-accepts is a persistent-innovation
  rule: once fixes have been outside the gate for ``jump_absorb_s`` (0 by default: the first
  such fix), the offset is taken as a step of the GPS error: the bias covariance grows by the
  step (its outer product) and the fix is then used, so the update puts the step into the bias
  and the position moves by centimetres; the step back at the end of the jump is treated the
  same way. (A positive ``jump_absorb_s`` also drops single wild fixes, at the price of the
  information of the fixes it holds back.) While fixes are refused, the gate keeps the
  innovation covariance of the first refused fix, so a step cannot slip in through the growth of
  the covariance, half into the position. An offset beyond ``relock_offset_m`` is no step of the
  wander (a receiver that re-converged elsewhere, a vehicle moved while off): it is refused for
  ``relock_after_s``, and if it persists the position restarts from the fix (*relock*).
- **Heading** comes from the yaw rate integrated (its bias estimated) and, only while the
  vehicle moves forward faster than ``course_min_speed_mps`` by both the receiver and the
  estimate, from the course over ground, which is noise at a standstill; a turn on the spot
  (tracks) is followed by the yaw rate alone. The course has its own gate; refused for
  ``course_relock_after_s`` it resets the heading. Until a course (or
  :meth:`PoseEstimator.set_heading`) has given a heading the filter holds none
  (``heading_known`` False): the position is then not propagated along an unknown direction,
  only its uncertainty grows with the distance driven.
- **Speed** is corrected by every VCU sample, read through a scale error state (tyre or sprocket
  radius) that the receiver's Doppler speed calibrates while moving; the receiver's speed alone
  serves while the VCU is silent (``vcu_timeout_s``).
- **Initialisation** by the first fix with a position; fixes without one (``valid`` False) are
  counted and ignored. During an outage the prediction goes on and the covariance grows. A fix
  older than the state (it waited in a buffer, fixes arrive irregularly) is compensated for its
  lag along the current velocity, up to ``max_fix_lag_s``; older ones are dropped. A refinement
  of an epoch already used (same UTC time) contributes only what it adds. NaN, infinite or
  implausible inputs are ignored (counted in ``stats``), never raised; time going backwards is
  ignored.

Why numpy rather than ``filterpy``: the filter is eight states, and what it needs beyond the
textbook equations (angle wrapping in residuals, the gate and its re-acceptance rules, lag
compensation, the heading-unknown mode, partial updates) would all be written around filterpy's
``ExtendedKalmanFilter`` anyway; the remaining predict/update is a dozen lines of numpy, in
Joseph form for a covariance that stays symmetric and positive.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import NDArray

from augv.core.config import spec
from augv.core.geodesy import LocalFrame
from augv.core.log import get_logger
from augv.core.protocols.nmea import GpsFix

log = get_logger(__name__)

E, N, PSI, V, BR, BE, BN, KS = range(8)
NX = 8
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))  # median radius of a circular 2-D Gaussian
MAX_SUBSTEPS = 1000
UNKNOWN_HEADING_VAR = math.pi**2


# The covariance algebra in two small kernels: with 8 states and 1 or 2 measurements NumPy's
# per-call overhead (a dozen 8x8 products per update) costs far more than the arithmetic. Plain
# loops, because Numba's matrix product needs a BLAS the process does not otherwise depend on.


@njit(cache=True, boundscheck=False, nogil=True)
def _propagate(P: NDArray[np.float64], F: NDArray[np.float64], q: NDArray[np.float64]) -> None:
    """``P <- F P F^T + diag(q)`` in place."""
    n = P.shape[0]
    FP = np.zeros((n, n))
    for i in range(n):
        for k in range(n):
            f = F[i, k]
            if f != 0.0:
                for j in range(n):
                    FP[i, j] += f * P[k, j]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += FP[i, k] * F[j, k]
            P[i, j] = acc
        P[i, i] += q[i]


@njit(cache=True, boundscheck=False, nogil=True)
def _joseph(
    P: NDArray[np.float64],
    x: NDArray[np.float64],
    H: NDArray[np.float64],
    R: NDArray[np.float64],
    nu: NDArray[np.float64],
    gate: float,
) -> tuple[int, float]:
    """The Joseph-form update of ``x`` and ``P`` in place, for 1 or 2 measurements. Returns
    (0 applied | 1 outside ``gate`` (< 0: no gate) | 2 singular, squared Mahalanobis distance);
    nothing is changed unless applied."""
    n, m = P.shape[0], H.shape[0]
    PHt = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += P[i, k] * H[j, k]
            PHt[i, j] = acc
    S = R.copy()
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for k in range(n):
                acc += H[i, k] * PHt[k, j]
            S[i, j] += acc
    Si = np.empty((m, m))
    if m == 1:
        if S[0, 0] == 0.0 or not np.isfinite(S[0, 0]):
            return 2, np.inf
        Si[0, 0] = 1.0 / S[0, 0]
    else:
        det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        if det == 0.0 or not np.isfinite(det):
            return 2, np.inf
        Si[0, 0], Si[0, 1] = S[1, 1] / det, -S[0, 1] / det
        Si[1, 0], Si[1, 1] = -S[1, 0] / det, S[0, 0] / det
    d2 = 0.0
    for i in range(m):
        for j in range(m):
            d2 += nu[i] * Si[i, j] * nu[j]
    if not (np.isfinite(d2) and np.all(np.isfinite(Si))):
        return 2, np.inf
    if gate >= 0.0 and d2 > gate:
        return 1, d2
    K = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            for k in range(m):
                K[i, j] += PHt[i, k] * Si[k, j]
    for i in range(n):
        for j in range(m):
            x[i] += K[i, j] * nu[j]
    ikh = np.eye(n)
    for i in range(n):
        for j in range(n):
            for k in range(m):
                ikh[i, j] -= K[i, k] * H[k, j]
    A = np.zeros((n, n))  # (I - KH) P
    for i in range(n):
        for k in range(n):
            a = ikh[i, k]
            if a != 0.0:
                for j in range(n):
                    A[i, j] += a * P[k, j]
    KR = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            for k in range(m):
                KR[i, j] += K[i, k] * R[k, j]
    new = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += A[i, k] * ikh[j, k]
            for k in range(m):
                acc += KR[i, k] * K[j, k]
            new[i, j] = acc
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (new[i, j] + new[j, i])
    return 0, d2


def _mahalanobis2(nu: NDArray[np.float64], S: NDArray[np.float64]) -> float:
    if S.shape == (2, 2):  # a position fix: in closed form (np.linalg.solve costs 30 us)
        a, b, c, d = float(S[0, 0]), float(S[0, 1]), float(S[1, 0]), float(S[1, 1])
        det = a * d - b * c
        if det == 0.0 or not math.isfinite(det):
            return math.inf
        x, y = float(nu[0]), float(nu[1])
        d2 = (x * (d * x - b * y) + y * (a * y - c * x)) / det
        return d2 if math.isfinite(d2) else math.inf
    try:
        d2 = float(nu @ np.linalg.solve(S, nu))
    except np.linalg.LinAlgError:
        return math.inf
    return d2 if math.isfinite(d2) else math.inf


def wrap_angle(a: float) -> float:
    """``a`` in radians wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def course_to_heading(course_deg: float) -> float:
    """GPS course over ground (degrees clockwise from north) -> heading (radians
    counter-clockwise from east, [-pi, pi))."""
    return wrap_angle(math.pi / 2.0 - math.radians(course_deg))


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise model and rules of :class:`PoseEstimator` (defaults: a standalone receiver of 10 m
    CEP and a 3 m wide truck at up to 8 m/s with a VCU yaw-rate sensor)."""

    gps_cep_m: float = field(
        default=10.0,
        metadata=spec(min=0.1, max=500.0, doc="CEP of the receiver's slow wander (1.18 sigma)"),
    )
    gps_bias_time_constant_s: float = field(
        default=120.0, metadata=spec(min=1.0, max=1e5, doc="correlation time of the wander")
    )
    gps_white_sigma_m: float = field(
        default=0.5,
        metadata=spec(min=0.01, max=100.0, doc="fix-to-fix jitter per axis at nominal HDOP"),
    )
    nominal_hdop: float = field(
        default=1.5,
        metadata=spec(min=0.5, max=50.0, doc="the white part grows with HDOP above this"),
    )
    gate_chi2: float = field(
        default=11.8,
        metadata=spec(min=1.0, max=1000.0, doc="position gate, chi-square with 2 dof (3 sigma)"),
    )
    course_gate_chi2: float = field(
        default=9.0,
        metadata=spec(min=1.0, max=1000.0, doc="course gate, chi-square with 1 dof (3 sigma)"),
    )
    jump_absorb_s: float = field(
        default=0.0,
        metadata=spec(
            min=0.0, max=600.0, doc="fixes refused this long: the offset is a step of the GPS error"
        ),
    )
    relock_offset_m: float = field(
        default=40.0,
        metadata=spec(
            min=1.0, max=10_000.0, doc="an offset larger than this is no step of the GPS error"
        ),
    )
    relock_after_s: float = field(
        default=3.0,
        metadata=spec(
            min=0.1, max=3600.0, doc="such an offset refused this long: restart from the fix"
        ),
    )
    course_relock_after_s: float = field(
        default=5.0,
        metadata=spec(
            min=0.1, max=3600.0, doc="courses refused this long: the heading restarts from one"
        ),
    )
    max_fix_lag_s: float = field(
        default=0.5,
        metadata=spec(min=0.0, max=10.0, doc="a fix older than the state by more is dropped"),
    )
    course_min_speed_mps: float = field(
        default=2.0, metadata=spec(min=0.1, max=30.0, doc="course over ground counts above this")
    )
    course_sigma_deg: float = field(
        default=2.0, metadata=spec(min=0.01, max=90.0, doc="course over ground noise, moving")
    )
    gps_speed_sigma_mps: float = field(
        default=0.2, metadata=spec(min=0.01, max=10.0, doc="the receiver's Doppler speed")
    )
    speed_scale_sigma: float = field(
        default=0.03,
        metadata=spec(min=0.0, max=0.5, doc="initial uncertainty of the VCU speed's scale error"),
    )
    speed_scale_walk_per_sqrt_s: float = field(
        default=1e-4, metadata=spec(min=0.0, max=0.1, doc="drift of that scale error")
    )
    vcu_timeout_s: float = field(
        default=0.5,
        metadata=spec(min=0.01, max=60.0, doc="no VCU input this long: its last values lapse"),
    )
    speed_sigma_mps: float = field(
        default=0.1, metadata=spec(min=0.001, max=10.0, doc="VCU speed measurement noise")
    )
    speed_walk_mps_per_sqrt_s: float = field(
        default=1.0, metadata=spec(min=0.0, max=100.0, doc="change of the true speed")
    )
    position_walk_m_per_sqrt_s: float = field(
        default=0.05, metadata=spec(min=0.0, max=100.0, doc="slip, lateral creep")
    )
    heading_walk_deg_per_sqrt_s: float = field(
        default=0.3, metadata=spec(min=0.0, max=100.0, doc="yaw-rate white noise, integrated")
    )
    yaw_rate_scale_sigma: float = field(
        default=0.02, metadata=spec(min=0.0, max=1.0, doc="relative error of the yaw rate")
    )
    yaw_rate_bias_sigma_dps: float = field(
        default=1.0, metadata=spec(min=0.0, max=100.0, doc="initial uncertainty of the bias")
    )
    yaw_rate_bias_walk_dps_per_sqrt_s: float = field(
        default=0.005, metadata=spec(min=0.0, max=10.0, doc="drift of the yaw-rate bias")
    )
    yaw_rate_missing_dps: float = field(
        default=30.0,
        metadata=spec(min=0.0, max=360.0, doc="heading noise per second with no yaw rate"),
    )
    max_speed_mps: float = field(
        default=30.0, metadata=spec(min=1.0, max=200.0, doc="larger speeds are input errors")
    )
    max_yaw_rate_dps: float = field(
        default=180.0, metadata=spec(min=1.0, max=3600.0, doc="larger yaw rates are input errors")
    )
    antenna_x_m: float = field(
        default=0.0, metadata=spec(min=-50.0, max=50.0, doc="GPS antenna, forward of the origin")
    )
    antenna_y_m: float = field(
        default=0.0, metadata=spec(min=-50.0, max=50.0, doc="GPS antenna, left of the origin")
    )
    rear_axle_x_m: float = field(
        default=0.0,
        metadata=spec(min=-20.0, max=0.0,
                      doc="the rear axle (no sideways slip), forward of the origin: -wheelbase"),
    )
    max_step_s: float = field(
        default=0.1, metadata=spec(min=0.001, max=10.0, doc="longest integration sub-step")
    )

    @property
    def gps_bias_sigma_m(self) -> float:
        """Stationary standard deviation of the wander per axis."""
        return self.gps_cep_m / CEP_PER_SIGMA


class FixOutcome(enum.Enum):
    """What :meth:`PoseEstimator.update_gps` did with a fix."""

    INITIALISED = "initialised"  # the first position
    USED = "used"
    REFUSED = "refused"  # outside the gate
    ABSORBED = "absorbed"  # refused for jump_absorb_s: taken as a step of the GPS error
    RELOCKED = "relocked"  # refused and too far off for that: the position restarts here
    NO_POSITION = "no_position"
    LATE = "late"  # older than max_fix_lag_s
    DUPLICATE = "duplicate"  # an epoch already used, nothing new in it
    BAD_TIME = "bad_time"


@dataclass(frozen=True)
class Pose:
    """The estimate at ``t_s``. ``heading_rad`` is counter-clockwise from east, [-pi, pi)."""

    t_s: float
    east_m: float
    north_m: float
    heading_rad: float
    speed_mps: float
    position_cov_m2: tuple[tuple[float, float], tuple[float, float]]
    heading_sigma_rad: float
    yaw_rate_bias_dps: float
    initialised: bool  # a fix has given the position
    heading_known: bool  # a course (or set_heading) has given the heading
    last_fix_s: float | None  # host time of the last fix used

    @property
    def position_sigma_m(self) -> float:
        """Root mean square of the two axes' standard deviations."""
        (a, _), (_, d) = self.position_cov_m2
        return math.sqrt(max(0.0, 0.5 * (a + d)))


class PoseEstimator:
    """The filter (module docstring). One instance per route frame; pure and deterministic:
    the same calls with the same arguments give the same estimates, bit for bit."""

    def __init__(self, frame: LocalFrame, cfg: EstimatorConfig | None = None) -> None:
        self.frame = frame
        self.cfg = cfg or EstimatorConfig()
        c = self.cfg
        self.x: NDArray[np.float64] = np.zeros(NX)
        self.P: NDArray[np.float64] = np.diag(
            [1e6, 1e6, UNKNOWN_HEADING_VAR, 100.0, math.radians(c.yaw_rate_bias_sigma_dps) ** 2,
             c.gps_bias_sigma_m**2, c.gps_bias_sigma_m**2, c.speed_scale_sigma**2]
        )
        self.t: float | None = None
        self.initialised = False
        self.heading_known = False
        self.stats: Counter[str] = Counter()
        self._rate: float | None = None  # last measured yaw rate, rad/s
        self._blind_m = 0.0  # distance driven while no heading was known
        self._rate_t = -math.inf
        self._speed_t = -math.inf
        self._refused_since: float | None = None  # host time of the first fix of a refused run
        self._refused_S: NDArray[np.float64] | None = None  # its innovation covariance
        self._course_refused_since: float | None = None
        self._last_fix_t: float | None = None
        self._epoch_key: tuple[object, int] | None = None  # (date, UTC time) of the last fix
        self._epoch_parts: set[str] = set()  # what that epoch has already contributed
        # the last fix's distance from where the estimate expected it (None: not compared);
        # beyond relock_offset_m it is a jump (augv.core.gps_checks)
        self.last_offset_m: float | None = None

    # --- inputs ---------------------------------------------------------------------------

    def advance(self, t_s: float) -> None:
        """Predict to ``t_s`` with the inputs held (the yaw rate lapses after vcu_timeout_s)."""
        if not math.isfinite(t_s):
            self.stats["bad_time"] += 1
            return
        if self.t is None:
            self.t = t_s
            return
        if t_s < self.t:
            self.stats["time_backwards"] += 1
            return
        self._predict(t_s - self.t, t_s)
        self.t = t_s

    def update_vcu(self, t_s: float, speed_mps: float, yaw_rate_dps: float) -> None:
        """A VCU sample at ``t_s``: the yaw rate drives the prediction since the last input, the
        speed corrects the speed state. Unusable values are ignored, never raised."""
        c = self.cfg
        if not math.isfinite(t_s) or (self.t is not None and t_s < self.t):
            self.stats["bad_time" if not math.isfinite(t_s) else "time_backwards"] += 1
            return
        rate_ok = math.isfinite(yaw_rate_dps) and abs(yaw_rate_dps) <= c.max_yaw_rate_dps
        if rate_ok:
            self._rate = math.radians(yaw_rate_dps)
            self._rate_t = t_s
        else:
            self.stats["bad_yaw_rate"] += 1
        self.advance(t_s)
        if math.isfinite(speed_mps) and abs(speed_mps) <= c.max_speed_mps:
            self._speed_t = t_s
            # The VCU reads the speed through its wheel or sprocket radius: v * (1 + scale).
            v, k = float(self.x[V]), float(self.x[KS])
            H = np.zeros((1, NX))
            H[0, V], H[0, KS] = 1.0 + k, v
            nu = np.array([speed_mps - v * (1.0 + k)])
            self._update(nu, H, np.array([[c.speed_sigma_mps**2]]), None)
        else:
            self.stats["bad_speed"] += 1

    def set_heading(self, heading_rad: float, sigma_rad: float) -> None:
        """An external heading (an operator, a compass): counter-clockwise from east, with its
        standard deviation (0 < sigma <= pi)."""
        if not (math.isfinite(heading_rad) and 0.0 < sigma_rad <= math.pi):
            self.stats["bad_heading"] += 1
            return
        self._reset_heading(heading_rad, sigma_rad**2)

    def update_position_component(
        self, t_s: float, direction: tuple[float, float], value_m: float, sigma_m: float,
        gate_chi2: float,
    ) -> tuple[bool, float, float]:
        """One axis of a position fix at ``t_s``: ``direction . (east, north) = value_m``
        (``direction`` a unit vector of the local frame) with standard deviation ``sigma_m``,
        such as the vehicle's offset across a road the camera sees (:mod:`augv.core.roadfix`).
        The state is first predicted to ``t_s``. It says nothing along the perpendicular: H has
        the direction's two components and nothing else, so the state moves along the
        perpendicular only as far as the covariance correlates it with this axis. Refused, the
        state untouched, before the first fix, for a time before the state's (counted as for
        the other inputs), on bad values, or when the squared Mahalanobis distance exceeds
        ``gate_chi2`` (chi-square, 1 degree of freedom). Returns (used, innovation in metres,
        squared distance)."""
        de, dn = direction
        if not (
            self.initialised and math.isfinite(value_m) and math.isfinite(de)
            and math.isfinite(dn) and abs(math.hypot(de, dn) - 1.0) < 1e-6 and sigma_m > 0.0
        ):
            return False, math.nan, math.inf
        if not math.isfinite(t_s) or (self.t is not None and t_s < self.t):
            self.stats["bad_time" if not math.isfinite(t_s) else "time_backwards"] += 1
            return False, math.nan, math.inf
        self.advance(t_s)
        H = np.zeros((1, NX))
        H[0, E], H[0, N] = de, dn
        nu = value_m - (de * float(self.x[E]) + dn * float(self.x[N]))
        used, d2 = self._update(np.array([nu]), H, np.array([[sigma_m * sigma_m]]), gate_chi2)
        return used, nu, d2

    def update_gps(self, fix: GpsFix) -> FixOutcome:
        """Correct with one receiver epoch, stamped with its ``host_time``."""
        t_fix = fix.host_time
        self.last_offset_m = None
        if not math.isfinite(t_fix):
            self.stats["bad_time"] += 1
            return FixOutcome.BAD_TIME
        if self.t is None or t_fix > self.t:
            self.advance(t_fix)
        assert self.t is not None
        lag = self.t - t_fix
        if lag > self.cfg.max_fix_lag_s:
            self.stats["fix_late"] += 1
            return FixOutcome.LATE
        position = self._fix_position(fix)
        if position is None:
            self.stats["fix_no_position"] += 1
            return FixOutcome.NO_POSITION
        key = (fix.date, fix.time_us) if fix.time_us is not None else None
        if key is not None and key == self._epoch_key:
            parts = self._epoch_parts
        else:
            parts = set()
            self._epoch_key = key
            self._epoch_parts = parts
        outcome = FixOutcome.DUPLICATE
        if "position" not in parts:
            parts.add("position")
            outcome = self._position_update(position, fix, lag, t_fix)
        if "course" not in parts and self._course_update(fix, lag, t_fix):
            parts.add("course")
        if "speed" not in parts and self._speed_from_gps(fix):
            parts.add("speed")
        if outcome is FixOutcome.DUPLICATE:
            self.stats["fix_duplicate"] += 1
        return outcome

    # --- output ---------------------------------------------------------------------------

    def pose(self) -> Pose:
        x, P = self.x, self.P
        return Pose(
            t_s=self.t if self.t is not None else math.nan,
            east_m=float(x[E]),
            north_m=float(x[N]),
            heading_rad=wrap_angle(float(x[PSI])),
            speed_mps=float(x[V]),
            position_cov_m2=(
                (float(P[E, E]), float(P[E, N])),
                (float(P[N, E]), float(P[N, N])),
            ),
            heading_sigma_rad=math.sqrt(max(0.0, float(P[PSI, PSI]))),
            yaw_rate_bias_dps=math.degrees(float(x[BR])),
            initialised=self.initialised,
            heading_known=self.heading_known,
            last_fix_s=self._last_fix_t,
        )

    # --- prediction -----------------------------------------------------------------------

    def _vcu_silent(self) -> bool:
        return self.t is None or self.t - self._speed_t > self.cfg.vcu_timeout_s

    def _predict(self, dt: float, t_end: float) -> None:
        if dt <= 0.0:
            return
        c = self.cfg
        n = min(MAX_SUBSTEPS, max(1, math.ceil(dt / c.max_step_s - 1e-9)))
        h = dt / n
        rate = self._rate if t_end - self._rate_t <= c.vcu_timeout_s else None
        for _ in range(n):
            self._predict_step(h, rate)

    def _predict_step(self, dt: float, rate: float | None) -> None:
        c = self.cfg
        x, P = self.x, self.P
        v, psi, br = x[V], x[PSI], x[BR]
        F = np.eye(NX)
        q = np.zeros(NX)
        if rate is not None:
            r = rate - br
            F[PSI, BR] = -dt
            q[PSI] = math.radians(c.heading_walk_deg_per_sqrt_s) ** 2 * dt + (
                c.yaw_rate_scale_sigma * rate * dt
            ) ** 2
        else:
            r = 0.0
            q[PSI] = (math.radians(c.yaw_rate_missing_dps) * dt) ** 2
        if self.heading_known:
            mid = psi + 0.5 * r * dt
            cm, sm = math.cos(mid), math.sin(mid)
            # the origin (the front axle) moves at the rear axle's speed forward and at the yaw
            # rate times the wheelbase sideways: the rear axle does not slip, the body turns
            # about it (a 90 degree turn moves the front axle ~wheelbase * pi/2 sideways of a
            # point driven along the heading)
            lat = -r * c.rear_axle_x_m
            x[E] += (v * cm - lat * sm) * dt
            x[N] += (v * sm + lat * cm) * dt
            F[E, PSI], F[E, V] = -(v * sm + lat * cm) * dt, cm * dt
            F[N, PSI], F[N, V] = (v * cm - lat * sm) * dt, sm * dt
            if rate is not None:
                F[E, BR] = 0.5 * (v * sm + lat * cm) * dt * dt - c.rear_axle_x_m * sm * dt
                F[N, BR] = -0.5 * (v * cm - lat * sm) * dt * dt + c.rear_axle_x_m * cm * dt
            q[E] = q[N] = c.position_walk_m_per_sqrt_s**2 * dt
        else:
            # No heading to drive along: the position stays, and its uncertainty grows as the
            # distance d driven since (in a direction not known, so d^2 / 2 per axis: a
            # straight drive, not a random walk of steps).
            step = (abs(v) + math.sqrt(max(0.0, P[V, V]))) * dt
            reach = ((self._blind_m + step) ** 2 - self._blind_m**2) / 2.0
            self._blind_m += step
            q[E] = q[N] = c.position_walk_m_per_sqrt_s**2 * dt + reach
        x[PSI] = wrap_angle(psi + r * dt)
        phi = math.exp(-dt / c.gps_bias_time_constant_s)
        x[BE] *= phi
        x[BN] *= phi
        F[BE, BE] = F[BN, BN] = phi
        q[V] = c.speed_walk_mps_per_sqrt_s**2 * dt
        q[BR] = math.radians(c.yaw_rate_bias_walk_dps_per_sqrt_s) ** 2 * dt
        q[KS] = c.speed_scale_walk_per_sqrt_s**2 * dt
        q[BE] = q[BN] = c.gps_bias_sigma_m**2 * (1.0 - phi * phi)
        _propagate(P, F, q)
        if not self.heading_known:
            self._decouple_heading()

    # --- corrections ----------------------------------------------------------------------

    def _update(
        self,
        innovation: NDArray[np.float64],
        H: NDArray[np.float64],
        R: NDArray[np.float64],
        gate: float | None,
    ) -> tuple[bool, float]:
        """Joseph-form EKF update; refused (state untouched) when the squared Mahalanobis
        distance exceeds ``gate``. Returns (accepted, distance squared)."""
        code, d2 = _joseph(self.P, self.x, H, R, innovation, -1.0 if gate is None else gate)
        if code == 2:
            self.stats["singular_update"] += 1
            return False, math.inf
        if code == 1:
            return False, d2
        self.x[PSI] = wrap_angle(float(self.x[PSI]))
        if not self.heading_known:
            self._decouple_heading()
        return True, d2

    def _fix_position(self, fix: GpsFix) -> tuple[float, float] | None:
        if not fix.valid or fix.lat is None or fix.lon is None:
            return None
        lat, lon = fix.lat, fix.lon
        if not (math.isfinite(lat) and math.isfinite(lon)):
            return None
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0):
            return None
        e, n, _ = self.frame.to_enu(lat, lon)
        return float(e), float(n)

    def _white_var(self, fix: GpsFix) -> float:
        c = self.cfg
        hdop = fix.hdop if fix.hdop is not None and math.isfinite(fix.hdop) else c.nominal_hdop
        scale = max(1.0, hdop / c.nominal_hdop)
        return (c.gps_white_sigma_m * scale) ** 2

    def _lever(self) -> tuple[float, float]:
        """The antenna's offset from the origin in the local frame."""
        c, s = math.cos(self.x[PSI]), math.sin(self.x[PSI])
        ax, ay = self.cfg.antenna_x_m, self.cfg.antenna_y_m
        return c * ax - s * ay, s * ax + c * ay

    def _position_update(
        self, z: tuple[float, float], fix: GpsFix, lag: float, t_fix: float
    ) -> FixOutcome:
        white = self._white_var(fix)
        if not self.initialised:
            self._restart_position(z, white)
            self.initialised = True
            self._last_fix_t = t_fix
            self.stats["fix_initialised"] += 1
            log.info("estimator_initialised", east_m=round(z[0], 2), north_m=round(z[1], 2))
            return FixOutcome.INITIALISED
        x = self.x
        psi, v = float(x[PSI]), float(x[V])
        c, s = math.cos(psi), math.sin(psi)
        H = np.zeros((2, NX))
        H[0, E] = H[0, BE] = H[1, N] = H[1, BN] = 1.0
        r_var = white
        if self.heading_known:
            lx, ly = self._lever()
            ax, ay = self.cfg.antenna_x_m, self.cfg.antenna_y_m
            h = np.array(
                [x[E] + x[BE] + lx - lag * v * c, x[N] + x[BN] + ly - lag * v * s]
            )
            H[0, PSI] = -s * ax - c * ay + lag * v * s
            H[1, PSI] = c * ax - s * ay - lag * v * c
            H[0, V], H[1, V] = -lag * c, -lag * s
        else:
            # Lever arm and lag displacement in an unknown direction: noise of their size.
            h = np.array([x[E] + x[BE], x[N] + x[BN]])
            r_var += (math.hypot(self.cfg.antenna_x_m, self.cfg.antenna_y_m) + abs(v) * lag) ** 2
        nu = np.array([z[0], z[1]]) - h
        self.last_offset_m = math.hypot(nu[0], nu[1])
        R = np.eye(2) * r_var
        S = H @ self.P @ H.T + R
        # Within a run of refused fixes the gate keeps the innovation covariance of the run's
        # first fix: the covariance grows by itself while nothing is accepted, and a step must
        # not slip in through that growth half into the position; it ends by the GPS coming
        # back, or by being taken as a step of the GPS error (below).
        gate_S = S if self._refused_S is None else self._refused_S
        d2 = _mahalanobis2(nu, gate_S)
        if d2 <= self.cfg.gate_chi2 and self._update(nu, H, R, None)[0]:
            if self._refused_since is not None:
                log.info("gps_fix_accepted_again", refused_s=round(t_fix - self._refused_since, 2))
            self._end_refusal(t_fix)
            self.stats["fix_used"] += 1
            return FixOutcome.USED
        if self._refused_since is None:
            self._refused_since = t_fix
            self._refused_S = S
            log.info("gps_fix_refused", mahalanobis2=round(d2, 1), innovation_m=round(
                math.hypot(nu[0], nu[1]), 2))
        refused_s = t_fix - self._refused_since
        offset = math.hypot(nu[0], nu[1])
        if offset > self.cfg.relock_offset_m:
            # Too far off to be a step of the GPS error: refused until it has persisted for
            # relock_after_s, then the position restarts from the fix.
            if refused_s < self.cfg.relock_after_s:
                self.stats["fix_refused"] += 1
                return FixOutcome.REFUSED
            log.warning(
                "estimator_relock", refused_s=round(refused_s, 2), offset_m=round(offset, 2)
            )
            self._end_refusal(t_fix)
            self._restart_position(z, white)
            self.stats["fix_relocked"] += 1
            return FixOutcome.RELOCKED
        if refused_s < self.cfg.jump_absorb_s:
            self.stats["fix_refused"] += 1
            return FixOutcome.REFUSED
        # A step that persists while dead reckoning is sure of the motion is a step of the GPS
        # error: the bias becomes as uncertain as the step (in its direction), so the update
        # puts it there; the position follows only through the bias's slow return to zero,
        # that is if the step stays for minutes.
        log.info("gps_step_absorbed", refused_s=round(refused_s, 2), offset_m=round(offset, 2))
        self._end_refusal(t_fix)
        self.P[np.ix_([BE, BN], [BE, BN])] += np.outer(nu, nu)
        self._update(nu, H, R, None)
        self.stats["fix_absorbed"] += 1
        return FixOutcome.ABSORBED

    def _end_refusal(self, t_fix: float) -> None:
        self._refused_since = None
        self._refused_S = None
        self._last_fix_t = t_fix

    def _restart_position(self, z: tuple[float, float], white: float) -> None:
        """Position from one fix: position + bias = fix (to the white noise), bias unknown to
        its stationary spread; no correlation with the other states."""
        sb2 = self.cfg.gps_bias_sigma_m**2
        lx, ly = self._lever() if self.heading_known else (0.0, 0.0)
        extra = 0.0 if self.heading_known else self.cfg.antenna_x_m**2 + self.cfg.antenna_y_m**2
        self.x[E], self.x[N] = z[0] - lx, z[1] - ly
        self.x[BE] = self.x[BN] = 0.0
        self._blind_m = 0.0
        idx = [E, N, BE, BN]
        self.P[idx, :] = 0.0
        self.P[:, idx] = 0.0
        for p, b in ((E, BE), (N, BN)):
            self.P[p, p] = sb2 + white + extra
            self.P[b, b] = sb2
            self.P[p, b] = self.P[b, p] = -sb2

    def _course_update(self, fix: GpsFix, lag: float, t_fix: float) -> bool:
        """Course over ground as a heading measurement, only when moving forward fast enough by
        both the GPS and the estimate. Returns whether the course was usable at all."""
        c = self.cfg
        sp, course = fix.speed_mps, fix.course_deg
        if sp is None or course is None or not (0.0 <= course <= 360.0):
            return False
        if not (sp >= c.course_min_speed_mps and self.x[V] >= c.course_min_speed_mps):
            return False  # NaN speeds fail this too
        z = course_to_heading(course)
        var = math.radians(c.course_sigma_deg) ** 2
        if not self.heading_known:
            self._reset_heading(z, var)
            self.stats["course_initialised"] += 1
            log.info("estimator_heading_from_course", heading_deg=round(math.degrees(z), 1))
            return True
        rate = self._rate if self._rate is not None else 0.0
        omega = rate - float(self.x[BR])
        # the course is the antenna's direction of travel: on a turn it points out of the
        # heading by the angle of the antenna's sideways speed (the yaw rate times its distance
        # ahead of the rear axle, which does not slip) to its forward speed
        ahead, left = c.antenna_x_m - c.rear_axle_x_m, c.antenna_y_m
        side, fwd = omega * ahead, float(self.x[V]) - omega * left
        sq = side * side + fwd * fwd
        h = float(self.x[PSI]) - omega * lag + math.atan2(side, fwd)
        H = np.zeros((1, NX))
        H[0, PSI] = 1.0
        H[0, BR] = lag - (ahead * fwd + left * side) / sq
        H[0, V] = -side / sq
        nu = np.array([wrap_angle(z - h)])
        ok, _ = self._update(nu, H, np.array([[var]]), c.course_gate_chi2)
        if ok:
            self._course_refused_since = None
            self.stats["course_used"] += 1
            return True
        if self._course_refused_since is None:
            self._course_refused_since = t_fix
        if t_fix - self._course_refused_since >= c.course_relock_after_s:
            log.warning("estimator_heading_relock", heading_deg=round(math.degrees(z), 1))
            self._reset_heading(z, var)
            self.stats["course_relocked"] += 1
        else:
            self.stats["course_refused"] += 1
        return True

    def _speed_from_gps(self, fix: GpsFix) -> bool:
        """The receiver's speed (Doppler, no sign): used while moving forward faster than
        course_min_speed_mps, which calibrates the VCU's speed scale, and at any speed while
        the VCU is silent (its sign taken from the estimate)."""
        c = self.cfg
        sp = fix.speed_mps
        if sp is None or not (0.0 <= sp <= c.max_speed_mps):
            return False
        silent = self._vcu_silent()
        if not silent and (sp < c.course_min_speed_mps or self.x[V] < c.course_min_speed_mps):
            return False
        signed = -sp if self.x[V] < 0 else sp
        H = np.zeros((1, NX))
        H[0, V] = 1.0
        nu = np.array([signed - float(self.x[V])])
        ok, _ = self._update(nu, H, np.array([[c.gps_speed_sigma_mps**2]]), c.course_gate_chi2)
        self.stats["gps_speed_used" if ok else "gps_speed_refused"] += 1
        return True

    def _reset_heading(self, heading: float, var: float) -> None:
        self.x[PSI] = wrap_angle(heading)
        self.P[PSI, :] = 0.0
        self.P[:, PSI] = 0.0
        self.P[PSI, PSI] = var
        self.heading_known = True
        self._course_refused_since = None

    def _decouple_heading(self) -> None:
        """While no heading is known it is no state to correlate with: a heading of unknown
        value must not be "corrected" through the position's cross-covariance."""
        self.P[PSI, :] = 0.0
        self.P[:, PSI] = 0.0
        self.P[PSI, PSI] = UNKNOWN_HEADING_VAR
