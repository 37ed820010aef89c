"""Geodesy, time and rotation helpers against independent values."""

from __future__ import annotations

import numpy as np
import pytest

from windcli import geometry as g


def test_gps_to_unix_known_dates():
    # 2017-01-01T00:00:00Z is GPS week 1930, tow 0 + 18 s (leap seconds by then)
    assert g.gps_to_unix(1930, 18.0) == pytest.approx(1483228800.0)
    # 2009-05-13T12:00:00Z: GPS - UTC was 15 s
    assert g.gps_to_unix(1531, 3 * 86400 + 12 * 3600 + 15.0) == pytest.approx(1242216000.0)
    out = g.gps_to_unix(np.array([1930, 1930]), np.array([18.0, 19.0]))
    assert out.tolist() == pytest.approx([1483228800.0, 1483228801.0])


@pytest.mark.parametrize(
    "lat,lon,alt", [(43.46, 1.27, 200.0), (-33.9, 151.2, 10.0), (78.2, 15.6, 0.0)]
)
def test_ecef_round_trip(lat, lon, alt):
    x, y, z = g.geodetic_to_ecef(lat, lon, alt)
    la, lo, h = g.ecef_to_geodetic(x, y, z)
    assert la == pytest.approx(lat, abs=1e-9)
    assert lo == pytest.approx(lon, abs=1e-9)
    assert h == pytest.approx(alt, abs=1e-4)


def test_ned_of_small_offsets():
    # 1e-4 deg of latitude is about 11.1 m north; 10 m up is -10 m down
    n, e, d = g.geodetic_to_ned(43.4601, 1.27, 210.0, 43.46, 1.27, 200.0)
    assert n == pytest.approx(11.11, abs=0.01)
    assert e == pytest.approx(0.0, abs=1e-6)
    assert d == pytest.approx(-10.0, abs=1e-3)
    n, e, d = g.geodetic_to_ned(43.46, 1.2701, 200.0, 43.46, 1.27, 200.0)
    assert e == pytest.approx(111319.49 * np.cos(np.radians(43.46)) * 1e-4, rel=3e-3)


def test_ned_to_geodetic_inverts_geodetic_to_ned():
    rng = np.random.default_rng(3)
    n, e, d = rng.uniform(-2000, 2000, (3, 50))
    lat, lon, h = g.ned_to_geodetic(n, e, d, 52.0, 4.37, 12.0)
    n2, e2, d2 = g.geodetic_to_ned(lat, lon, h, 52.0, 4.37, 12.0)
    assert np.allclose([n2, e2, d2], [n, e, d], atol=1e-6)


def test_utm_to_geodetic_against_forward_projection():
    # forward-projected with the standard Kruger series (independent implementation below)
    lat, lon = 48.858370, 2.294481
    e, n = _utm_forward(lat, lon, 31)
    la, lo = g.utm_to_geodetic(e, n, 31)
    assert la == pytest.approx(lat, abs=1e-8)
    assert lo == pytest.approx(lon, abs=1e-8)
    # textbook values: the equator on the zone's central meridian, and at 0 E in zone 31
    assert g.utm_to_geodetic(500000.0, 0.0, 31) == pytest.approx((0.0, 3.0), abs=1e-9)
    la, lo = g.utm_to_geodetic(166021.4431, 0.0, 31)
    assert (la, lo) == pytest.approx((0.0, 0.0), abs=1e-8)


def _utm_forward(lat_deg, lon_deg, zone):
    a, f, k0 = g.WGS84_A, g.WGS84_F, 0.9996
    n = f / (2 - f)
    A = a / (1 + n) * (1 + n**2 / 4 + n**4 / 64)
    alpha = [n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16, 13 * n**2 / 48 - 3 * n**3 / 5, 61 * n**3 / 240]
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    lon0 = np.radians((zone - 1) * 6 - 180 + 3)
    t = np.sinh(
        np.arctanh(np.sin(lat))
        - 2 * np.sqrt(n) / (1 + n) * np.arctanh(2 * np.sqrt(n) / (1 + n) * np.sin(lat))
    )
    xi_p = np.arctan(t / np.cos(lon - lon0))
    eta_p = np.arctanh(np.sin(lon - lon0) / np.sqrt(1 + t * t))
    xi, eta = xi_p, eta_p
    for j, al in enumerate(alpha, start=1):
        xi = xi + al * np.sin(2 * j * xi_p) * np.cosh(2 * j * eta_p)
        eta = eta + al * np.cos(2 * j * xi_p) * np.sinh(2 * j * eta_p)
    return 500000 + k0 * A * eta, k0 * A * xi


def test_euler_quaternion_round_trip():
    rng = np.random.default_rng(1)
    r, p, y = rng.uniform(-3, 3, 100), rng.uniform(-1.5, 1.5, 100), rng.uniform(-3, 3, 100)
    q = g.euler_to_quat(r, p, y)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    r2, p2, y2 = g.quat_to_euler(q)
    assert np.allclose(r2, r) and np.allclose(p2, p) and np.allclose(y2, y)


def test_wind_direction_convention():
    # a wind FROM the north (0 rad) blows TO the south: negative north component
    n, e = g.wind_from_speed_direction(5.0, 0.0)
    assert n == pytest.approx(-5.0) and e == pytest.approx(0.0, abs=1e-12)
    # from the west (270 deg) blows to the east
    n, e = g.wind_from_speed_direction(3.0, np.radians(270))
    assert e == pytest.approx(3.0)
    assert np.degrees(g.direction_from(n, e)) == pytest.approx(270.0)


def test_rotation_matrices_agree_and_are_orthonormal():
    rng = np.random.default_rng(4)
    r, p, y = rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)
    R = g.euler_to_rotmat(r, p, y)
    assert np.allclose(R, g.quat_to_rotmat(g.euler_to_quat(r, p, y)), atol=1e-12)
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-12)
    # body x of a vehicle yawed 90 deg points east
    assert np.allclose(g.euler_to_rotmat(0, 0, np.pi / 2)[0][:, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    "angles, unwrap, deg",
    [
        ([3.0, -3.0], True, np.degrees(2 * np.pi - 6.0)),  # across +-pi: the short way round
        ([3.0, -3.0], False, np.degrees(6.0)),  # taken as already unwrapped
        (np.linspace(0.0, 4 * np.pi, 400) % (2 * np.pi), True, 720.0),  # two turns
        ([0.1, np.nan, 0.5], True, np.degrees(0.4)),  # NaN left out
        ([np.nan], True, 0.0),
        ([], True, 0.0),
    ],
)
def test_angle_span_deg(angles, unwrap, deg):
    assert g.angle_span_deg(angles, unwrap=unwrap) == pytest.approx(deg, abs=1e-9)
