"""Sector geometry: membership, areas, overlap area against numerical integrals, raised errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rhodec_mav.domains.sector_tracking import (
    Sector,
    SectorTrackingParams,
    clip_convex,
    overlap_area,
    overlap_fractions,
    polygon_area,
    raised,
    sector_fan,
    uniform_in_sector,
)

W = math.radians(15.0)


def test_membership_angle_and_range():
    s = Sector((0.0, 0.0), 0.0, W, 2.0)
    half = W / 2
    pts = np.array([
        [1.0, 0.0],                                        # on the axis
        [1.9 * math.cos(half * 0.99), 1.9 * math.sin(half * 0.99)],   # just inside the edge
        [1.0 * math.cos(half * 1.01), 1.0 * math.sin(half * 1.01)],   # just outside the edge
        [2.01, 0.0],                                       # beyond range
        [-1.0, 0.0],                                       # behind
        [0.0, 0.0],                                        # apex
    ])
    assert s.contains(pts).tolist() == [True, True, False, False, False, True]


def test_membership_wraps_around_pi():
    s = Sector((0.0, 0.0), math.pi, W, 1.0)  # pointing at −x: directions ±π must both work
    pts = np.array([[-0.5, 0.01], [-0.5, -0.01], [0.5, 0.0]])
    assert s.contains(pts).tolist() == [True, True, False]


def test_fan_middle_sector_points_at_anchor_neighbours_15_degrees():
    p = SectorTrackingParams()
    anchor = np.array([0.3, 1.4])
    for k in range(2):
        fan = sector_fan(p, k, anchor)
        o = np.array(p.observers[k])
        bearing = math.atan2(*(anchor - o)[::-1])
        assert fan[2].direction == pytest.approx(bearing)
        assert fan[2].contains(anchor)
        steps = np.diff([f.direction for f in fan])
        np.testing.assert_allclose(steps, W)
        assert [f.range for f in fan] == [p.ranges[k]] * 5
        # the anchor is in no other sector
        assert [bool(f.contains(anchor)) for f in fan] == [False, False, True, False, False]


def _grid_integral(s1: Sector, s2: Sector, n: int = 1000) -> float:
    """Midpoint-rule integral of 1[p ∈ s1 ∩ s2] over the bounding box of s1."""
    poly = s1.polygon(512)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    xs = np.linspace(lo[0], hi[0], n, endpoint=False) + (hi[0] - lo[0]) / (2 * n)
    ys = np.linspace(lo[1], hi[1], n, endpoint=False) + (hi[1] - lo[1]) / (2 * n)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.stack([X, Y], axis=-1)
    inside = s1.contains(P) & s2.contains(P)
    return float(inside.sum()) * (hi[0] - lo[0]) * (hi[1] - lo[1]) / n**2


def test_sector_area_matches_polygon_and_integral():
    s = Sector((-1.5, 0.0), 0.6, W, 2.5)
    assert s.area == pytest.approx(0.5 * 2.5**2 * W)
    assert polygon_area(s.polygon()) == pytest.approx(s.area, rel=1e-5)
    assert _grid_integral(s, s) == pytest.approx(s.area, rel=5e-3)


@pytest.mark.parametrize("a1,a2", [(2, 2), (0, 4), (1, 3), (3, 1), (2, 4), (4, 4)])
def test_overlap_area_against_numerical_integral(a1, a2):
    p = SectorTrackingParams()
    anchor = np.array([0.1, 1.3])
    s1, s2 = sector_fan(p, 0, anchor)[a1], sector_fan(p, 1, anchor)[a2]
    exact = overlap_area(s1, s2)
    numeric = _grid_integral(s1, s2)
    assert exact == pytest.approx(numeric, abs=2e-3 + 1e-2 * numeric)
    assert overlap_area(s2, s1) == pytest.approx(exact, rel=1e-9)


def test_overlap_of_disjoint_and_nested_sectors():
    a = Sector((0.0, 0.0), 0.0, W, 2.0)
    far = Sector((10.0, 0.0), math.pi, W, 2.0)
    assert overlap_area(a, far) == 0.0
    behind = Sector((0.0, 0.0), math.pi, W, 2.0)
    assert overlap_area(a, behind) == pytest.approx(0.0, abs=1e-12)
    inner = Sector((0.0, 0.0), 0.0, W, 1.0)
    assert overlap_area(a, inner) == pytest.approx(inner.area, rel=1e-5)


def test_clip_convex_squares():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    shifted = sq + 1.0
    assert polygon_area(clip_convex(sq, shifted)) == pytest.approx(1.0)
    assert polygon_area(clip_convex(sq, sq + 5.0)) == 0.0


def test_fractions_and_raised_probabilities():
    p = SectorTrackingParams()
    anchor = np.array(p.target_start)
    fans = [sector_fan(p, k, anchor) for k in range(2)]
    F = overlap_fractions(fans)
    assert F.shape == (2, 5, 5)
    assert np.all((F >= 0) & (F <= 1))
    assert F[0, 2, 2] > 0  # both middle sectors cross at the anchor
    # f_k = overlap / own sector area: the shorter sector has the larger fraction
    np.testing.assert_allclose(F[0] * fans[0][0].area, F[1] * fans[1][0].area, rtol=1e-9)
    assert raised(0.15, 0.0) == pytest.approx(0.15)
    assert raised(0.15, 1.0) == pytest.approx(0.5)
    assert raised(0.05, 0.5) == pytest.approx(0.05 + 0.5 * 0.45)


def test_uniform_in_sector_is_uniform_in_area():
    s = Sector((0.0, 0.0), 0.3, W, 2.0)
    rng = np.random.default_rng(1)
    pts = np.array([uniform_in_sector(s, rng.random(), rng.random()) for _ in range(4000)])
    assert s.contains(pts).all()
    r = np.hypot(pts[:, 0], pts[:, 1])
    # uniform in area: P(r ≤ R/2) = 1/4
    assert np.mean(r <= 1.0) == pytest.approx(0.25, abs=0.03)
