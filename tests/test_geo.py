"""fdm.geo: the geodetic <-> local ENU pair."""

import numpy as np
import pytest

from fdm.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu


@pytest.mark.parametrize("lat0, lon0, h0", [(47.3977, 8.5456, 408.0), (-33.9, 151.2, 0.0), (0.0, 179.99, 10.0), (64.1, -21.9, 30.0)])
def test_round_trip_enu_geodetic_enu(lat0, lon0, h0):
    origin = GeoOrigin(lat0, lon0, h0)
    rng = np.random.default_rng(1)
    e = rng.uniform(-5000.0, 5000.0, 200)
    n = rng.uniform(-5000.0, 5000.0, 200)
    u = rng.uniform(0.0, 500.0, 200)
    lat, lon, h = enu_to_geodetic(e, n, u, origin)
    e2, n2, u2 = geodetic_to_enu(lat, lon, h, origin)
    np.testing.assert_allclose(e2, e, atol=1e-6)
    np.testing.assert_allclose(n2, n, atol=1e-6)
    np.testing.assert_allclose(u2, u, atol=1e-9)


def test_round_trip_geodetic_enu_geodetic():
    origin = GeoOrigin(47.0, 8.0, 0.0)
    lat = np.array([47.0, 47.01, 46.98, 47.03])
    lon = np.array([8.0, 8.02, 7.97, 8.001])
    h = np.array([100.0, 120.0, 80.0, 0.0])
    e, n, u = geodetic_to_enu(lat, lon, h, origin)
    lat2, lon2, h2 = enu_to_geodetic(e, n, u, origin)
    np.testing.assert_allclose(lat2, lat, atol=1e-11)
    np.testing.assert_allclose(lon2, lon, atol=1e-11)
    np.testing.assert_allclose(h2, h, atol=1e-9)


def test_origin_maps_to_zero_and_axes_point_east_north_up():
    origin = GeoOrigin(47.0, 8.0, 400.0)
    e, n, u = geodetic_to_enu(47.0, 8.0, 400.0, origin)
    assert (float(e), float(n), float(u)) == (0.0, 0.0, 0.0)
    e, n, _ = geodetic_to_enu(47.0, 8.001, 400.0, origin)
    assert e > 0 and n == 0
    e, n, _ = geodetic_to_enu(47.001, 8.0, 400.0, origin)
    assert n > 0 and e == 0
    _, _, u = geodetic_to_enu(47.0, 8.0, 450.0, origin)
    assert u == pytest.approx(50.0)


def test_scale_matches_wgs84_degree_lengths():
    # WGS-84 length of one degree at 45 deg latitude: about 111 132 m of
    # latitude and 78 847 m of longitude
    origin = GeoOrigin(45.0, 0.0)
    _, n, _ = geodetic_to_enu(45.0 + 1e-3, 0.0, 0.0, origin)
    e, _, _ = geodetic_to_enu(45.0, 1e-3, 0.0, origin)
    assert float(n) * 1e3 == pytest.approx(111132.0, rel=2e-4)
    assert float(e) * 1e3 == pytest.approx(78847.0, rel=2e-4)


def test_longitude_wraps_across_the_antimeridian():
    origin = GeoOrigin(10.0, 179.999)
    e, _, _ = geodetic_to_enu(10.0, -179.999, 0.0, origin)
    assert 200.0 < float(e) < 240.0  # 0.002 deg of longitude at 10 deg N, east
    lat, lon, _ = enu_to_geodetic(e, 0.0, 0.0, origin)
    assert float(lon) == pytest.approx(-179.999, abs=1e-9)
