"""Rectangle cover of grid cells against brute force: the maximal rectangles by exhaustive
enumeration, the cover's size against the exact minimum (an integer program over every
rectangle), and the obstacle boxes' coverage of the occupied cells."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import ndimage
from scipy.optimize import Bounds, LinearConstraint, milp

from covis.errors import ReconstructionError
from covis.reconstruction import ElevationMap, obstacles_from_map
from covis.reconstruction.rect_cover import maximal_rectangles, rectangle_cover


def _all_rectangles(allowed: np.ndarray) -> list[tuple[int, int, int, int]]:
    n, m = allowed.shape
    return [(i0, i1, j0, j1)
            for i0, i1 in itertools.combinations(range(n + 1), 2)
            for j0, j1 in itertools.combinations(range(m + 1), 2)
            if allowed[i0:i1, j0:j1].all()]


def _brute_maximal(allowed: np.ndarray) -> set[tuple[int, int, int, int]]:
    rects = set(_all_rectangles(allowed))

    def grows(r: tuple[int, int, int, int]) -> bool:
        i0, i1, j0, j1 = r
        return any(g in rects for g in ((i0 - 1, i1, j0, j1), (i0, i1 + 1, j0, j1),
                                        (i0, i1, j0 - 1, j1), (i0, i1, j0, j1 + 1)))
    return {r for r in rects if not grows(r)}


def _minimum_cover(target: np.ndarray, allowed: np.ndarray) -> int:
    """Exact minimum number of rectangles inside ``allowed`` covering ``target``."""
    return _milp_cover(target, _all_rectangles(allowed))


def _milp_cover(target: np.ndarray, rects: list[tuple[int, int, int, int]]) -> int:
    """Exact minimum number of the candidate ``rects`` (i0, i1, j0, j1) covering ``target``."""
    rects = [r for r in rects if target[r[0]:r[1], r[2]:r[3]].any()]
    cells = np.argwhere(target)
    A = np.array([[float(i0 <= i < i1 and j0 <= j < j1) for i0, i1, j0, j1 in rects]
                  for i, j in cells])
    res = milp(np.ones(len(rects)), constraints=LinearConstraint(A, lb=1.0),
               integrality=np.ones(len(rects)), bounds=Bounds(0, 1))
    assert res.success
    return round(res.fun)


def _check_cover(rects: np.ndarray, target: np.ndarray, allowed: np.ndarray) -> None:
    covered = np.zeros_like(target)
    for i0, i1, j0, j1 in rects:
        assert i0 < i1 and j0 < j1
        assert allowed[i0:i1, j0:j1].all()          # only allowed cells
        covered[i0:i1, j0:j1] = True
    assert np.all(covered[target])                  # every target cell


def test_maximal_rectangles_match_exhaustive_enumeration() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        a = rng.random((int(rng.integers(1, 7)), int(rng.integers(1, 7)))) < 0.7
        got = {tuple(int(v) for v in r) for r in maximal_rectangles(a)}
        assert got == _brute_maximal(a)


@pytest.mark.parametrize(("shape", "minimum"), [
    ("L", 2), ("plus", 2), ("ring", 4), ("block", 1),
])
def test_known_shapes_get_their_minimum(shape: str, minimum: int) -> None:
    t = np.zeros((7, 7), dtype=bool)
    if shape == "L":
        t[1:6, 1:3] = True
        t[4:6, 1:6] = True
    elif shape == "plus":
        t[3, :] = True
        t[:, 3] = True
    elif shape == "ring":
        t[1:6, 1:6] = True
        t[2:5, 2:5] = False
    else:
        t[2:5, 1:6] = True
    rects = rectangle_cover(t)
    _check_cover(rects, t, t)
    assert len(rects) == minimum == _minimum_cover(t, t)


def test_greedy_cover_against_the_exact_minimum() -> None:
    # Random 6 x 6 targets with random extra allowed cells: a valid cover every time,
    # within the greedy bound H(s) of the minimum, and equal to it on most maps.
    rng = np.random.default_rng(11)
    equal, n_maps = 0, 80
    for _ in range(n_maps):
        t = rng.random((6, 6)) < 0.45
        a = t | (rng.random((6, 6)) < 0.3)
        if not t.any():
            continue
        rects = rectangle_cover(t, a)
        _check_cover(rects, t, a)
        best = _minimum_cover(t, a)
        s = int(t.sum())
        harmonic = sum(1.0 / k for k in range(1, s + 1))
        assert best <= len(rects) <= harmonic * best
        equal += len(rects) == best
    assert equal >= 0.75 * n_maps


def _emap(occ: np.ndarray, height: np.ndarray) -> ElevationMap:
    return ElevationMap(origin_xy=np.array([-1.0, 2.0]), cell_m=0.1, shape=occ.shape,
                        height_m=np.where(occ, height, np.nan), count=occ.astype(np.int64),
                        ground_observed=~occ, occupied=occ)


def test_obstacle_boxes_cover_every_occupied_cell_of_a_doubly_seen_wall() -> None:
    # A wall seen twice, by two UGVs whose poses differ slightly: two sparse, jagged
    # lines of occupied cells 1-3 cells apart; a box and a speck in the room.
    rng = np.random.default_rng(5)
    n, m = 120, 40
    occ = np.zeros((n, m), dtype=bool)
    for i in range(n):
        occ[i, 2 + (i // 30) % 2] = rng.random() < 0.8
        occ[i, 5 + (i // 17) % 2] = rng.random() < 0.7
    occ[40:52, 20:28] = True                      # a box in the room
    occ[90, 30] = True                            # an isolated speck (noise)
    height = np.where(occ, rng.uniform(1.0, 2.5, occ.shape), np.nan)
    height[40:52, 20:28] = 0.8
    emap = _emap(occ, height)
    outside = np.zeros_like(occ)
    outside[:, :2] = True                         # behind the wall
    boxes = obstacles_from_map(emap, gap_cells=2, may_cover=outside)
    old_style = obstacles_from_map(emap)          # occupied cells only
    # every occupied cell but the speck lies inside a box: cell centres in box footprints
    X, Y = emap.cell_centers()
    covered = np.zeros_like(occ)
    top = np.full(occ.shape, -np.inf)
    for b in boxes:
        inside = ((X > b.min_xyz[0]) & (X < b.max_xyz[0]) & (Y > b.min_xyz[1])
                  & (Y < b.max_xyz[1]))
        covered |= inside
        top = np.where(inside, np.maximum(top, b.max_xyz[2]), top)
        assert b.min_xyz[2] == 0.0
    # noise: the 8-connected groups of one cell (the speck, and single wall cells)
    labels, _ = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
    speck = (np.bincount(labels.ravel())[labels] < 2) & occ
    assert speck[90, 30]
    assert np.all(covered[occ & ~speck]) and not covered[90, 30]
    assert np.all(top[occ & ~speck] >= height[occ & ~speck] - 1e-12)   # to the top
    # in the room (beyond the wall and its gaps) exactly the box is covered
    assert np.array_equal(covered[:, 9:], occ[:, 9:] & ~speck[:, 9:])
    assert np.all(top[40:52, 20:28] == pytest.approx(0.8))   # the box is not raised
    # the wall's gaps closed: far fewer boxes than the occupied cells alone need; at
    # most 1.5 times the exact minimum over the same allowed cells (integer program over
    # the maximal rectangles, which hold a minimum cover)
    target = occ & ~speck
    closed = ndimage.binary_closing(np.pad(target, 3), structure=np.ones((3, 3)),
                                    iterations=2)[3:-3, 3:-3]
    allowed = outside | closed | target
    best = _milp_cover(target, list(maximal_rectangles(allowed)))
    assert best <= len(boxes) <= 1.5 * best
    assert len(boxes) < len(old_style) / 2
    with pytest.raises(ReconstructionError):
        obstacles_from_map(emap, gap_cells=-1)


def test_height_aware_cover_never_raises_a_low_obstacle() -> None:
    occ = np.zeros((20, 20), dtype=bool)
    occ[:, 0:2] = True                            # a tall wall
    occ[5:10, 2:6] = True                         # a low box against it
    height = np.where(occ, 3.0, np.nan)
    height[5:10, 2:6] = 0.6
    emap = _emap(occ, height)
    merged = obstacles_from_map(emap)
    aware = obstacles_from_map(emap, height_tol_m=0.25)
    assert len(merged) == 2 and len(aware) == 2
    low = [b for b in aware if b.max_xyz[2] < 1.0]
    assert len(low) == 1 and low[0].max_xyz[2] == pytest.approx(0.6)
    # without the height split, the low box is either its own box or raised to the wall
    assert max(b.max_xyz[2] for b in merged) == pytest.approx(3.0)
