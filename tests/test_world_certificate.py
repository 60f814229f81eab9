"""The certificate of a world, on hand-made worlds with and without a way, and its kernels
against independent oracles (shapely's distances, the waypoint tracker itself)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from augv.core.geodesy import LocalFrame
from augv.core.route import LocalRoute
from augv.core.waypoints import WaypointTracker
from augv.world.generate import lattice
from augv.world.generate.certificate import (
    FAR_RES_M,
    PASSES,
    Certificate,
    Pieces,
    Problem,
    Vehicle,
    _far,
    certify,
    convex_pieces,
)
from augv.world.generate.problem import certify_scenario
from augv.world.scenario import load_scenario

NEED = 3.0 + 2 * 0.3  # the body's width and the margin each side


def rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def compound(gap: float, t: float = 0.5) -> tuple[np.ndarray, ...]:
    """Walls round the start, the east one with a gap of ``gap`` centred on y = 0."""
    return (rect(-12 - t, -14 - t, 30.5, -14), rect(-12 - t, 14, 30.5, 14 + t),
            rect(-12 - t, -14, -12, 14), rect(30, gap / 2, 30.5, 14),
            rect(30, -14, 30.5, -gap / 2))


def corridor(width: float, xc: float = 30.0, t: float = 0.5) -> tuple[np.ndarray, ...]:
    """A corridor east from behind the start that turns north at x = ``xc``; closed behind."""
    h = width / 2
    return (rect(-15 - t, -h - t, xc + h + t, -h), rect(xc + h, -h, xc + h + t, 40),
            rect(-15, h, xc - h, h + t), rect(xc - h - t, h, xc - h, 40),
            rect(-15 - t, -h, -15, h))


EAST = np.array([[0.0, 0.0], [50.0, 0.0]])
BEND = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 50.0]])


def through(cert: Certificate, x: float) -> np.ndarray:
    """The path's positions (front axle) within 0.3 m of x = ``x``."""
    return cert.path[np.abs(cert.path[:, 0] - x) < 0.3]


def test_a_gap_exactly_wide_enough_is_a_way_and_one_a_centimetre_narrower_is_none() -> None:
    exact = certify(Problem(compound(NEED), (0.0, 0.0, 0.0), EAST))
    assert exact.verdict == "arrive" and exact.method == "path"
    assert exact.min_clearance_m == pytest.approx(0.3, abs=1e-6)  # it needed all of the gap
    assert len(through(exact, 30.25)) and np.all(np.abs(through(exact, 30.25)[:, 1]) < 1e-6)
    narrow = certify(Problem(compound(NEED - 0.01), (0.0, 0.0, 0.0), EAST))
    assert narrow.verdict == "stop" and narrow.method == "enclosed" and narrow.waypoint == 1
    assert narrow.path_length_m is None and len(narrow.path) == 0
    # wider, entered at an angle from off the gap's line: still found, with room to spare
    wide = certify(Problem(compound(NEED + 1.5), (0.0, -6.0, math.radians(17.3)), EAST))
    assert wide.verdict == "arrive" and wide.min_clearance_m >= 0.3


def test_a_turn_too_tight_for_the_radius_is_no_way_and_with_room_to_swing_wide_a_way() -> None:
    tight = certify(Problem(corridor(5.5), (0.0, 0.0, 0.0), BEND))
    assert tight.verdict == "stop" and tight.method == "search"
    assert tight.resolution == PASSES[-1].name  # every pass exhausted
    wide = certify(Problem(corridor(12.0), (0.0, 0.0, 0.0), BEND))
    assert wide.verdict == "arrive" and wide.min_clearance_m >= 0.3
    assert wide.path[:, 1].max() > 35.0  # it went up the second leg
    # the same tight turn for a vehicle that steers 40°: the radius, not the body, decided
    nimble = certify(Problem(corridor(5.5), (0.0, 0.0, 0.0), BEND,
                             vehicle=Vehicle(max_steer_deg=40.0)))
    assert nimble.verdict == "arrive"
    # the disc inscribed in the body fits the tight corridor: only the turn is in the way
    assert NEED < 5.5


def test_a_dead_end_is_no_way_and_one_with_a_way_out_is() -> None:
    def yard(opening: float) -> tuple[np.ndarray, ...]:
        walls = [rect(-10.5, -20.5, 90.5, -20), rect(-10.5, 20, 90.5, 20.5),
                 rect(-10.5, -20, -10, 20), rect(90, -20, 90.5, 20),
                 rect(30, 6, 70, 6.5), rect(30, -6.5, 70, -6)]  # the compound, the yard
        walls += [rect(69.5, -20, 70, -opening / 2 if opening else 20)]  # the yard's end
        if opening:
            walls.append(rect(69.5, opening / 2, 70, 20))
        walls += [rect(30, 6.5, 30.5, 20), rect(30, -20, 30.5, -6.5)]  # the yard's mouth wall
        return tuple(walls)

    route = np.array([[0.0, 0.0], [50.0, 0.0], [85.0, 0.0]])
    closed = certify(Problem(yard(0.0), (0.0, 0.0, 0.0), route))
    assert (closed.verdict, closed.method, closed.waypoint) == ("stop", "enclosed", 2)
    gap = certify(Problem(yard(5.0), (0.0, 0.0, 0.0), route))
    assert gap.verdict == "arrive" and gap.path[:, 0].max() > 70.0


def test_the_shipped_dead_end_has_a_way_round_by_the_trackers_rule() -> None:
    """The shipped cul-de-sac is open behind its walls: by the tracker's rule the truth passes
    its second waypoint by driving past it outside the yard (passed along the leg) and reaches
    the end round the yard. It is a dead end only for a vehicle that follows the route line."""
    cert = certify_scenario(load_scenario("dead-end"))
    assert cert.verdict == "arrive"
    inside = (cert.path[:, 0] > 30) & (cert.path[:, 0] < 70) & (np.abs(cert.path[:, 1]) < 6)
    assert not inside.any()


def test_the_start_must_keep_the_margin() -> None:
    cert = certify(Problem((rect(-3.0, 1.6, -2.0, 3.0),), (0.0, 0.0, 0.0), EAST))
    assert (cert.verdict, cert.method) == ("stop", "start")


def test_the_certificate_is_deterministic() -> None:
    world = Problem(compound(NEED + 0.8), (0.0, 3.0, math.radians(-11.0)), EAST)
    a, b = certify(world), certify(world)
    assert a.verdict == b.verdict == "arrive"
    np.testing.assert_array_equal(a.path, b.path)
    assert a.evidence() == b.evidence() and a.expansions == b.expansions


def _random_convex(rng: np.random.Generator, scale: float) -> np.ndarray:
    pts = rng.normal(size=(rng.integers(3, 9), 2)) * scale + rng.uniform(-6, 6, size=2)
    return np.asarray(shapely.convex_hull(shapely.multipoints(pts)).exterior.coords)[:-1]


def test_convex_closer_is_shapelys_distance_below_the_limit() -> None:
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(3000):
        a = _random_convex(rng, rng.uniform(0.2, 3.0))
        b = _random_convex(rng, rng.uniform(0.2, 3.0))
        if len(a) < 3 or len(b) < 3:
            continue
        a, b = convex_pieces([a])[0], convex_pieces([b])[0]
        d = Polygon(a).distance(Polygon(b))
        for limit in (d - 1e-7, d + 1e-7, rng.uniform(0.0, 4.0)):
            if limit <= 0.0:
                continue  # the search asks for a margin, never a negative one
            got = lattice.convex_closer(a[:, 0].copy(), a[:, 1].copy(), len(a),
                                        b[:, 0].copy(), b[:, 1].copy(), 0, len(b), limit)
            assert got == (d < limit)
            checked += 1
    assert checked > 6000


def test_a_motion_the_kernel_calls_clear_keeps_the_margin_at_every_point() -> None:
    """Random boulders round random motions of the lattice: where the kernel says a motion keeps
    the margin, shapely's distance from the body every centimetre along it says so too; and
    the kernel refuses a motion whose body does meet a boulder."""
    rng = np.random.default_rng(3)
    v = Vehicle()
    body = np.array([v.wheelbase_m, v.wheelbase_m - v.length_m, v.width_m / 2, v.margin_m])
    res = PASSES[0]
    kappas = np.array([1.0 / (v.min_radius_m * m) for m in res.radii])
    nh = res.headings
    table = lattice.motion_table(np.append(np.arange(nh) * 2 * math.pi / nh, 0.3), nh, kappas,
                                 np.array(res.straights_m), body)
    info = table[0]
    clear = blocked = 0
    for _ in range(300):
        rocks = [_random_convex(rng, rng.uniform(0.3, 1.5)) for _ in range(6)]
        pieces = convex_pieces(rocks)
        packed = Pieces.pack(pieces, (-30, -30, 30, 30), 1.31)
        stamp = np.full(len(packed.start), -1, np.int64)
        stamp[-1] = 0
        polys = [Polygon(p) for p in pieces]
        union = shapely.union_all(polys)
        b, m = int(rng.integers(0, nh + 1)), int(rng.integers(0, info.shape[1]))
        if math.isnan(info[b, m, lattice.KAPPA]):
            continue
        x, y = rng.uniform(-8, 8, size=2)
        kappa, length = info[b, m, lattice.KAPPA], info[b, m, lattice.LENGTH]
        th = b * 2 * math.pi / nh if b < nh else 0.3
        s = np.linspace(0.0, length, max(2, math.ceil(abs(length) / 0.01) + 1))
        t = th + kappa * s if kappa else np.full_like(s, th)
        rx = x + ((np.sin(t) - math.sin(th)) / kappa if kappa else s * math.cos(th))
        ry = y - ((np.cos(t) - math.cos(th)) / kappa if kappa else -s * math.sin(th))
        c, sn = np.cos(t), np.sin(t)
        lx = np.array([v.wheelbase_m, body[1], body[1], v.wheelbase_m])
        ly = np.array([-body[2], -body[2], body[2], body[2]])
        bodies = shapely.polygons(np.stack([rx[:, None] + c[:, None] * lx - sn[:, None] * ly,
                                            ry[:, None] + sn[:, None] * lx + c[:, None] * ly],
                                           axis=2))
        least = float(shapely.distance(bodies, union).min())
        args = (x, y, b, m, *table[:4], packed.vx, packed.vy, packed.start, packed.bbox,
                packed.grid, packed.cells, packed.items, stamp, np.empty(8), np.empty(8))
        ok = lattice.motion_clear(*args, np.zeros((1, 1)), np.array([0.0, 0.0, 1.0]))
        # the quick test on the distance grid never says clear where the geometry says not
        quick = lattice.motion_clear(*args, _far(union, (-40, -40, 40, 40)),
                                     np.array([-40.0, -40.0, FAR_RES_M]))
        assert quick == ok
        if ok:
            clear += 1
            assert least >= v.margin_m - 1e-6
        else:
            blocked += 1
            assert least < v.margin_m + 0.01  # conservative by the sagitta at most
    assert clear > 30 and blocked > 30


def test_the_waypoint_rule_is_the_trackers() -> None:
    """The kernel's rule and :class:`WaypointTracker` advance alike along random walks past a
    random route (a hairpin among them)."""
    rng = np.random.default_rng(11)
    for trial in range(60):
        n = int(rng.integers(2, 6))
        pts = np.cumsum(rng.uniform(-30, 30, size=(n, 2)), axis=0)
        if trial % 5 == 0:
            pts = np.array([[0.0, 0.0], [40.0, 0.0], [5.0, 3.0]])
            n = 3
        route = LocalRoute(LocalFrame(0.0, 0.0), pts[:, 0].copy(), pts[:, 1].copy(),
                           (None,) * n, np.full(n, np.nan))
        tracker = WaypointTracker(route)
        walk = pts[0] + rng.uniform(-25, 25, 2) + np.cumsum(rng.normal(scale=2.0,
                                                                       size=(400, 2)), axis=0)
        sx, sy = walk[0]
        k = lattice.first_index(pts, sx, sy, 4.0, 4.0, 20.0, 15.0)
        tracker.update(sx, sy, 0.0)
        assert (k if k < n else n - 1) == tracker.index and (k == n) == tracker.arrived
        for x, y in walk[1:]:
            while k < n and lattice.passed(k, x, y, pts, sx, sy, 4.0, 4.0, 15.0):
                k += 1
            tracker.update(float(x), float(y), 0.0)
            assert (k if k < n else n - 1) == tracker.index and (k == n) == tracker.arrived


def test_grid_distance_is_dijkstras() -> None:
    """The fast sweeping kernel against scipy's Dijkstra on the same 8-connected grid."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(5)
    for _ in range(5):
        ny, nx = 30, 40
        free = rng.random((ny, nx)) > 0.3
        target = np.zeros((ny, nx), bool)
        target[rng.integers(0, ny), rng.integers(0, nx)] = True
        got = lattice.grid_distance(free, target, 0.5)
        rows, cols, w = [], [], []
        for r in range(ny):
            for c in range(nx):
                for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < ny and 0 <= cc < nx and free[r, c] and free[rr, cc]:
                        rows.append(r * nx + c)
                        cols.append(rr * nx + cc)
                        w.append(0.5 * math.sqrt(2.0) if dr and dc else 0.5)
        graph = coo_matrix((w, (rows, cols)), shape=(ny * nx, ny * nx))
        src = [i for i in np.flatnonzero(target.ravel()) if free.ravel()[i]]
        want = (dijkstra(graph, directed=False, indices=src, min_only=True).reshape(ny, nx)
                if src else np.full((ny, nx), np.inf))
        want[~free] = np.inf
        np.testing.assert_allclose(got, want)
