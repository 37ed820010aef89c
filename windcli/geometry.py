"""Frames, geodesy and time helpers shared by every part of windcli.

Conventions: navigation frame NED, body frame FRD, quaternions Hamilton scalar-first
rotating body -> NED. Geodesy on WGS-84. All functions are vectorised over numpy arrays.
"""

from __future__ import annotations

import numpy as np

# WGS-84
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

GPS_EPOCH_UNIX = 315964800.0  # 1980-01-06T00:00:00Z
# (Unix time from which the offset applies, GPS - UTC in seconds)
_LEAP_SECONDS = [
    (315964800, 0),
    (362793600, 1),
    (394329600, 2),
    (425865600, 3),
    (489024000, 4),
    (567993600, 5),
    (631152000, 6),
    (662688000, 7),
    (709948800, 8),
    (741484800, 9),
    (773020800, 10),
    (820454400, 11),
    (867715200, 12),
    (915148800, 13),
    (1136073600, 14),
    (1230768000, 15),
    (1341100800, 16),
    (1435708800, 17),
    (1483228800, 18),
]


def gps_leap_seconds(unix_time: float) -> int:
    """GPS - UTC offset (s) in force at a Unix time (table up to the 2017 leap second)."""
    off = 0
    for start, n in _LEAP_SECONDS:
        if unix_time >= start:
            off = n
    return off


def gps_to_unix(week, seconds_of_week):
    """Unix time (UTC s) of a GPS week number and time of week (s), leap seconds removed."""
    gps = GPS_EPOCH_UNIX + np.asarray(week, dtype=np.float64) * 604800.0 + seconds_of_week
    approx = np.atleast_1d(gps)
    leaps = np.array([gps_leap_seconds(x) for x in approx.ravel()]).reshape(approx.shape)
    out = approx - leaps
    return out if np.ndim(gps) else float(out[0])


def geodetic_to_ecef(lat_deg, lon_deg, alt):
    """WGS-84 latitude, longitude (deg) and ellipsoidal height (m) -> ECEF x, y, z (m)."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s = np.sin(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
    x = (n + alt) * np.cos(lat) * np.cos(lon)
    y = (n + alt) * np.cos(lat) * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + alt) * s
    return x, y, z


def ecef_to_geodetic(x, y, z):
    """ECEF (m) -> latitude, longitude (deg), ellipsoidal height (m), by fixed-point iteration."""
    x, y, z = (np.asarray(v, dtype=np.float64) for v in (x, y, z))
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    for _ in range(5):
        s = np.sin(lat)
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
        h = p / np.maximum(np.cos(lat), 1e-12) - n
        lat = np.arctan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    s = np.sin(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
    h = p / np.maximum(np.cos(lat), 1e-12) - n
    return np.degrees(lat), np.degrees(lon), h


def ecef_to_ned_matrix(lat0_deg: float, lon0_deg: float) -> np.ndarray:
    """Rotation matrix taking ECEF vectors to NED at the given origin."""
    la, lo = np.radians(lat0_deg), np.radians(lon0_deg)
    sl, cl, so, co = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
    return np.array(
        [
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]
    )


def geodetic_to_ned(lat_deg, lon_deg, alt, lat0_deg: float, lon0_deg: float, alt0: float):
    """Local NED position (m) of geodetic points relative to an origin (exact, via ECEF)."""
    x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt)
    x0, y0, z0 = geodetic_to_ecef(lat0_deg, lon0_deg, alt0)
    d = np.stack([np.asarray(x) - x0, np.asarray(y) - y0, np.asarray(z) - z0])
    ned = ecef_to_ned_matrix(lat0_deg, lon0_deg) @ d.reshape(3, -1)
    shape = np.shape(x)
    return ned[0].reshape(shape), ned[1].reshape(shape), ned[2].reshape(shape)


def ned_to_geodetic(n, e, d, lat0_deg: float, lon0_deg: float, alt0: float):
    """Inverse of :func:`geodetic_to_ned`: local NED (m) -> lat, lon (deg), height (m)."""
    ned = np.stack([np.asarray(n, dtype=np.float64), np.asarray(e), np.asarray(d)]).reshape(3, -1)
    dx = ecef_to_ned_matrix(lat0_deg, lon0_deg).T @ ned
    x0, y0, z0 = geodetic_to_ecef(lat0_deg, lon0_deg, alt0)
    lat, lon, h = ecef_to_geodetic(dx[0] + x0, dx[1] + y0, dx[2] + z0)
    shape = np.shape(n)
    return lat.reshape(shape), lon.reshape(shape), h.reshape(shape)


def utm_to_geodetic(east, north, zone, northern: bool = True):
    """UTM (m) on WGS-84 -> latitude, longitude (deg). Kruger series, sub-mm in the zone.

    Parameters
    ----------
    east, north
        UTM easting and northing (m), false easting 500 km included.
    zone
        UTM zone number(s) 1..60.
    northern
        Hemisphere; in the southern one the northing carries the 10 000 km false northing.
    """
    e = np.asarray(east, dtype=np.float64)
    nn = np.asarray(north, dtype=np.float64)
    if not northern:
        nn = nn - 10_000_000.0
    k0 = 0.9996
    f = WGS84_F
    n = f / (2.0 - f)
    a_ = WGS84_A / (1.0 + n) * (1.0 + n**2 / 4.0 + n**4 / 64.0)
    beta = [
        n / 2.0 - 2.0 * n**2 / 3.0 + 37.0 * n**3 / 96.0,
        n**2 / 48.0 + n**3 / 15.0,
        17.0 * n**3 / 480.0,
    ]
    delta = [
        2.0 * n - 2.0 * n**2 / 3.0 - 2.0 * n**3,
        7.0 * n**2 / 3.0 - 8.0 * n**3 / 5.0,
        56.0 * n**3 / 15.0,
    ]
    xi = nn / (k0 * a_)
    eta = (e - 500_000.0) / (k0 * a_)
    xi_p, eta_p = xi.copy(), eta.copy()
    for j, b in enumerate(beta, start=1):
        xi_p = xi_p - b * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
        eta_p = eta_p - b * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
    chi = np.arcsin(np.sin(xi_p) / np.cosh(eta_p))
    lat = chi.copy()
    for j, d in enumerate(delta, start=1):
        lat = lat + d * np.sin(2 * j * chi)
    lon0 = np.radians((np.asarray(zone, dtype=np.float64) - 1.0) * 6.0 - 180.0 + 3.0)
    lon = lon0 + np.arctan2(np.sinh(eta_p), np.cos(xi_p))
    return np.degrees(lat), np.degrees(lon)


def euler_to_quat(roll, pitch, yaw):
    """ZYX Euler angles (rad) -> Hamilton quaternion (w, x, y, z), body -> NED; arrays (..., 4)."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def quat_to_rotmat(q):
    """Hamilton quaternions (n, 4) (w, x, y, z) -> rotation matrices body -> NED (n, 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def euler_to_rotmat(roll, pitch, yaw) -> np.ndarray:
    """ZYX Euler angles (rad) -> rotation matrices body -> NED, shape (n, 3, 3)."""
    r = np.atleast_1d(np.asarray(roll, dtype=np.float64))
    p = np.atleast_1d(np.asarray(pitch, dtype=np.float64))
    y = np.atleast_1d(np.asarray(yaw, dtype=np.float64))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy], -1),
            np.stack([cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy], -1),
            np.stack([-sp, sr * cp, cr * cp], -1),
        ],
        -2,
    )


def quat_to_euler(q):
    """Hamilton quaternion(s) (w, x, y, z), body -> NED -> ZYX roll, pitch, yaw (rad)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def wind_from_speed_direction(speed, direction_from_rad):
    """Meteorological speed and FROM direction (rad, clockwise from north) -> blowing-to N, E."""
    s = np.asarray(speed, dtype=np.float64)
    d = np.asarray(direction_from_rad, dtype=np.float64)
    return -s * np.cos(d), -s * np.sin(d)


def direction_from(wind_n, wind_e):
    """Meteorological FROM direction (rad in [0, 2pi)) of a blowing-to wind vector."""
    return np.mod(np.arctan2(-np.asarray(wind_e), -np.asarray(wind_n)), 2 * np.pi)


# ----------------------------------------------------------------------------- SO(3), 3-vectors
def angle_span_deg(angles, unwrap: bool = True) -> float:
    """Degrees a sequence of angles (rad) covers: the range of its finite samples, unwrapped
    first (``unwrap=False``: already unwrapped over the series they were taken from); 0 when
    none is finite. A heading's or a course's span."""
    a = np.asarray(angles, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return 0.0
    return float(np.degrees(np.ptp(np.unwrap(a) if unwrap else a)))


def skew(a) -> np.ndarray:
    """S(a), the cross-product matrix: S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rotvec_to_rotmat(th) -> np.ndarray:
    """exp(S(th)) of a rotation vector th (rad), by Rodrigues' formula."""
    th = np.asarray(th, dtype=np.float64)
    a = float(np.linalg.norm(th))
    K = skew(th)
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a**2 * K @ K


def rotmat_to_rotvec(R) -> np.ndarray:
    """log(R) as a rotation vector (rad); robust near pi (scipy)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_rotvec()


def rotmat_to_quat(R) -> np.ndarray:
    """Rotation matrix (body -> NED) -> Hamilton quaternion (w, x, y, z)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return np.array([w, x, y, z])
