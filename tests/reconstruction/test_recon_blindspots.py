"""Blind spots against closed-form shadows and FoV sectors.

Scene: a ground plane sampled on a fine grid everywhere the sensor can see, and a box.
The exact shadow of the box is computed in closed form (central projection from the
sensor) and the ground is left empty there; the detected neighbourhoods must cover it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from covis.errors import ReconstructionError
from covis.reconstruction import (
    SensorView,
    blind_spot_mask,
    elevation_map,
    find_blind_spots,
    shadow_mask,
)

BOX_MIN = np.array([2.0, -0.5, 0.0])
BOX_MAX = np.array([3.0, 0.5, 0.5])
BOUNDS = (-1.0, -3.0, 7.0, 3.0)
CELL = 0.1


def _polygon_area_centroid(poly: np.ndarray) -> tuple[float, np.ndarray]:
    """Shoelace area and centroid of a simple polygon (vertices in order)."""
    x, y = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    cx = ((x + xn) * cross).sum() / (6.0 * area)
    cy = ((y + yn) * cross).sum() / (6.0 * area)
    return abs(area), np.array([cx, cy])


def _inside_convex(poly: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points inside a counter-clockwise convex polygon."""
    inside = np.ones(len(xy), dtype=bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        inside &= (b[0] - a[0]) * (xy[:, 1] - a[1]) - (b[1] - a[1]) * (xy[:, 0] - a[0]) >= 0
    return inside


def _box_points() -> np.ndarray:
    g = np.arange(0.0125, 1.0, 0.025)
    u, v = np.meshgrid(g, g, indexing="ij")
    size = BOX_MAX - BOX_MIN
    top = np.column_stack((BOX_MIN[0] + u.ravel() * size[0], BOX_MIN[1] + v.ravel() * size[1],
                           np.full(u.size, BOX_MAX[2])))
    front = np.column_stack((np.full(u.size, BOX_MIN[0] + 0.01), BOX_MIN[1] + u.ravel() * size[1],
                             v.ravel() * size[2]))
    return np.vstack((top, front))


def _ground_grid() -> np.ndarray:
    xs = np.arange(BOUNDS[0] + 0.0125, BOUNDS[2], 0.025)
    ys = np.arange(BOUNDS[1] + 0.0125, BOUNDS[3], 0.025)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack((X.ravel(), Y.ravel()))


def _footprint() -> np.ndarray:
    return np.array([[BOX_MIN[0], BOX_MIN[1]], [BOX_MAX[0], BOX_MIN[1]],
                     [BOX_MAX[0], BOX_MAX[1]], [BOX_MIN[0], BOX_MAX[1]]])


def _scene(shadow_poly: np.ndarray) -> np.ndarray:
    """Ground everywhere except the shadow and the box footprint, plus the box."""
    ground = _ground_grid()
    keep = ~_inside_convex(shadow_poly, ground) & ~_inside_convex(_footprint(), ground)
    ground = ground[keep]
    return np.vstack((np.column_stack((ground, np.zeros(len(ground)))), _box_points()))


def test_finite_shadow_of_a_box_lower_than_the_sensor() -> None:
    # Sensor at height s = 1 above a box of height h = 0.5: the top corners project onto
    # the ground scaled by s / (s - h) = 2 from the sensor; the shadow is the convex hull
    # of the footprint and that projection, minus the footprint.
    s = 1.0
    fp = _footprint()
    proj = fp * s / (s - BOX_MAX[2])
    hull_pts = np.vstack((fp, proj))
    hull = hull_pts[ConvexHull(hull_pts).vertices]          # counter-clockwise
    a_hull, c_hull = _polygon_area_centroid(hull)
    a_box, c_box = _polygon_area_centroid(fp)
    area_true = a_hull - a_box
    centre_true = (a_hull * c_hull - a_box * c_box) / area_true

    emap = elevation_map(_scene(hull), cell_m=CELL, bounds_xy=BOUNDS)
    sensors = [SensorView(origin_xyz=np.array([0.0, 0.0, s]))]
    nbs = find_blind_spots(emap, sensors, min_area_m2=0.2, max_radius_m=None)
    assert len(nbs) == 1
    nb = nbs[0]
    assert nb.area_m2 == pytest.approx(area_true, rel=0.12)
    assert np.hypot(nb.x - centre_true[0], nb.y - centre_true[1]) < 2 * CELL
    # The disc covers every blind cell; nothing lies inside the box or near the sensor.
    assert np.all(np.hypot(nb.cells_xy[:, 0] - nb.x, nb.cells_xy[:, 1] - nb.y) <= nb.radius)
    assert not np.any(_inside_convex(fp, nb.cells_xy))
    assert np.hypot(nb.x, nb.y) > 3.0

    # The geometric shadow test alone agrees with the closed form cell by cell.
    X, Y = emap.cell_centers()
    centres = np.column_stack((X.ravel(), Y.ravel()))
    truth = (_inside_convex(hull, centres) & ~_inside_convex(fp, centres)).reshape(emap.shape)
    predicted = shadow_mask(emap, np.array([0.0, 0.0, s])) & ~emap.occupied
    disagree = np.count_nonzero(truth != predicted)
    assert disagree <= 0.1 * np.count_nonzero(truth)


def test_infinite_shadow_of_a_box_taller_than_the_sensor() -> None:
    # Sensor below the box top: the shadow is the wedge behind the box clipped by the map.
    # The extreme rays pass through the front corners (2, +-0.5): |y| <= x / 4.
    xmax = BOUNDS[2]
    wedge = np.array([[2.0, -0.5], [xmax, -xmax / 4], [xmax, xmax / 4], [2.0, 0.5]])
    a_w, c_w = _polygon_area_centroid(wedge)
    a_box, c_box = _polygon_area_centroid(_footprint())
    area_true = a_w - a_box
    centre_true = (a_w * c_w - a_box * c_box) / area_true

    emap = elevation_map(_scene(wedge), cell_m=CELL, bounds_xy=BOUNDS)
    nbs = find_blind_spots(emap, np.array([[0.0, 0.0, 0.3]]), max_radius_m=None)
    assert len(nbs) == 1
    assert nbs[0].area_m2 == pytest.approx(area_true, rel=0.08)
    assert np.hypot(nbs[0].x - centre_true[0], nbs[0].y - centre_true[1]) < 2 * CELL

    # Split for the MAV camera footprint: same cells, every disc within max_radius_m.
    parts = find_blind_spots(emap, np.array([[0.0, 0.0, 0.3]]), max_radius_m=1.0)
    assert len(parts) > 1
    assert all(p.radius <= 1.0 for p in parts)
    assert sum(p.n_cells for p in parts) == nbs[0].n_cells
    for p in parts:
        assert np.all(np.hypot(p.cells_xy[:, 0] - p.x, p.cells_xy[:, 1] - p.y) <= p.radius)


def test_no_blind_spot_when_everything_is_seen() -> None:
    ground = _ground_grid()
    pts = np.vstack((np.column_stack((ground, np.zeros(len(ground)))), _box_points()))
    emap = elevation_map(pts, cell_m=CELL, bounds_xy=BOUNDS)
    assert find_blind_spots(emap, np.array([[0.0, 0.0, 0.3]])) == []


def test_outside_the_fov_sweep_is_blind() -> None:
    # No obstacle; a 90 deg sensor looking along +x sees the ground only in |bearing| <= 45.
    bounds = (-4.0, -4.0, 4.0, 4.0)
    xs = np.arange(-4.0 + 0.0125, 4.0, 0.025)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    ground = np.column_stack((X.ravel(), Y.ravel()))
    in_sector = np.abs(np.arctan2(ground[:, 1], ground[:, 0])) <= np.pi / 4
    pts = np.column_stack((ground[in_sector], np.zeros(np.count_nonzero(in_sector))))
    emap = elevation_map(pts, cell_m=CELL, bounds_xy=bounds)
    view = SensorView(origin_xyz=np.array([0.0, 0.0, 0.5]), fov_h_rad=np.pi / 2)
    r_ex = 1.0
    nbs = find_blind_spots(emap, [view], exclude_radius_m=r_ex, max_radius_m=None,
                           within_observed_hull=False)
    # Outside the sector: the square minus the triangle |y| <= x, minus 3/4 of the disc.
    area_true = 64.0 - 16.0 - 0.75 * np.pi * r_ex**2
    assert len(nbs) == 1
    assert nbs[0].area_m2 == pytest.approx(area_true, rel=0.03)
    # Centroid: square (x=0) minus the triangle (x=8/3) minus the 270 deg disc sector whose
    # centroid lies 2 r sin(a) / (3 a) behind the sensor (half-angle a = 3 pi / 4).
    a = 3 * np.pi / 4
    sector_x = -2 * r_ex * np.sin(a) / (3 * a)
    x_true = (0.0 - 16.0 * 8.0 / 3.0 - 0.75 * np.pi * r_ex**2 * sector_x) / area_true
    assert np.hypot(nbs[0].x - x_true, nbs[0].y) < 2 * CELL

    # A full sweep would have seen those cells: unobserved there means sparse sampling.
    swept = SensorView(origin_xyz=view.origin_xyz, yaw_min_rad=-np.pi, yaw_max_rad=np.pi,
                       fov_h_rad=np.pi / 2)
    assert find_blind_spots(emap, [swept], exclude_radius_m=r_ex,
                            within_observed_hull=False) == []
    # A 180 deg sweep from -90 to +90 deg yaw covers everything but |bearing| > 135 deg.
    half = SensorView(origin_xyz=view.origin_xyz, yaw_min_rad=-np.pi / 2, yaw_max_rad=np.pi / 2,
                      fov_h_rad=np.pi / 2)
    mask = blind_spot_mask(emap, [half], exclude_radius_m=r_ex, within_observed_hull=False)
    Xc, Yc = emap.cell_centers()
    expected = ((np.abs(np.arctan2(Yc, Xc)) > 3 * np.pi / 4) & (np.hypot(Xc, Yc) > r_ex))
    assert np.count_nonzero(mask != expected) <= 0.03 * np.count_nonzero(expected)
    # By default only the surveyed area (hull of the observed ground) is a target: the
    # triangle seen by the sensor leaves nothing outside the sector.
    assert find_blind_spots(emap, [view], exclude_radius_m=r_ex) == []


def test_vertical_fov_near_field_ring() -> None:
    view = SensorView(origin_xyz=np.array([0.0, 0.0, 0.5]), fov_v_rad=np.deg2rad(25.1))
    r_hole = 0.5 / np.tan(np.deg2rad(12.55))
    assert view.near_blind_radius_m() == pytest.approx(r_hole)
    # Nothing observed: beyond the hole the ground is expected visible (sparse sampling),
    # inside it the vertical FoV misses the ground.
    emap = elevation_map(np.array([[10.0, 10.0, 0.0]]), cell_m=CELL, bounds_xy=(-4, -4, 4, 4))
    nbs = find_blind_spots(emap, [view], exclude_radius_m=1.0, max_radius_m=None,
                           within_observed_hull=False)
    assert len(nbs) == 1
    assert nbs[0].area_m2 == pytest.approx(np.pi * (r_hole**2 - 1.0), rel=0.05)
    assert np.hypot(nbs[0].x, nbs[0].y) < CELL
    # By default the exclusion disc (hole + 0.5 m) removes that ring: targets stay off the UGV.
    assert find_blind_spots(emap, [view], within_observed_hull=False) == []


def test_walled_room_box_interior_and_space_behind_walls() -> None:
    # A closed room (walls 2 m high, interior 6 x 4 m) seen from inside, a hollow box whose
    # four faces are seen but not its interior, and map bounds reaching beyond the walls.
    xs = np.arange(-0.9875, 6.0, 0.025)
    ys = np.arange(-1.9875, 2.0, 0.025)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    ground = np.column_stack((X.ravel(), Y.ravel(), np.zeros(X.size)))
    in_box = (ground[:, 0] > 3.0) & (ground[:, 0] < 4.0) & (np.abs(ground[:, 1]) < 0.5)
    h = np.linspace(0.0, 2.0, 20)
    walls = np.vstack([np.column_stack((np.full(h.size, x), np.full(h.size, y), h))
                       for x in np.arange(-1.05, 6.1, 0.05) for y in (-2.05, 2.05)]
                      + [np.column_stack((np.full(h.size, x), np.full(h.size, y), h))
                         for y in np.arange(-2.05, 2.1, 0.05) for x in (-1.05, 6.05)])
    g = np.arange(3.0, 4.0, 0.02)
    faces = np.vstack([np.column_stack((g, np.full(g.size, y), np.full(g.size, 0.6)))
                       for y in (-0.49, 0.49)]
                      + [np.column_stack((np.full(g.size, x), g - 3.5, np.full(g.size, 0.6)))
                         for x in (3.01, 3.99)])
    pts = np.vstack((ground[~in_box], walls, faces))
    emap = elevation_map(pts, cell_m=CELL, bounds_xy=(-2.0, -3.0, 7.0, 3.0))
    # Omnidirectional sensor above the box top: it sees all the ground except the box.
    sensors = np.array([[0.0, 0.0, 3.0]])
    assert find_blind_spots(emap, sensors) == []
    # Without the small-hole filling the box interior (1 m2) is blind; without the hull
    # limit the space behind the walls is blind too.
    interior = find_blind_spots(emap, sensors, fill_obstacles=False, max_radius_m=None)
    assert len(interior) == 1
    assert interior[0].area_m2 == pytest.approx(0.64, abs=0.3)     # cells strictly inside
    assert np.hypot(interior[0].x - 3.5, interior[0].y) < CELL
    outside = find_blind_spots(emap, sensors, within_observed_hull=False, max_radius_m=None)
    assert outside
    for nb in outside:      # a ring of cells behind the walls, none inside the room
        c = nb.cells_xy
        assert np.all((c[:, 0] < -1.0) | (c[:, 0] > 6.0) | (np.abs(c[:, 1]) > 2.0))


def test_bad_inputs() -> None:
    emap = elevation_map(np.zeros((1, 3)), cell_m=CELL, bounds_xy=(-1, -1, 1, 1))
    with pytest.raises(ReconstructionError):
        find_blind_spots(emap, [])
    with pytest.raises(ReconstructionError):
        find_blind_spots(emap, np.zeros((1, 3)), max_radius_m=0.05)
    with pytest.raises(ReconstructionError):
        SensorView(origin_xyz=np.zeros(2))
