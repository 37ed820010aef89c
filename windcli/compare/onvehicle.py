"""An anemometer riding on the vehicle, turned into earth-frame wind truth.

A sonic anemometer on a multirotor's mast (a TriSonica on a DJI hexacopter, say) measures
the air's velocity relative to itself, in its own axes. With the same flight's attitude,
ground velocity and body rate that becomes the wind in NED::

    u_body = M u_sensor                      (M: sensor axes -> body FRD, the mounting)
    u_body = R^T (w - v) - omega x r         (r: the sensor's lever arm from the GPS/IMU, body)
    w      = v + R (u_body + omega x r)

with ``R`` body -> NED from roll, pitch, yaw, ``v`` the GPS velocity (NED) and ``omega`` the
gyro (body). The lever-arm term needs the IMU; at 0.5 m and 30 deg/s of yaw it is 0.26 m/s.
The result is a ``wind_truth`` stream (blowing-to NED, m/s) at the anemometer's rows, with
``attrs["on_vehicle"] = True``; what it does not remove: the rotor wash at the sensor, and
the attitude and GPS velocity errors, which enter it one to one (1 deg of heading at 8 m/s
of airspeed is 0.14 m/s across the wind).
"""

from __future__ import annotations

import math

import numpy as np

from windcli.compare.align import interpolate
from windcli.errors import WindcliError
from windcli.flight import Flight, Stream
from windcli.geometry import euler_to_rotmat
from windcli.io.truth_common import wind_columns

#: the on-vehicle anemometer streams: name -> its three columns (sensor axes, m/s)
ANEMOMETER_STREAMS = {"anemometer": ("anem_x", "anem_y", "anem_z")}


def has_vehicle_anemometer(flight: Flight) -> bool:
    """The flight carries an on-vehicle anemometer stream with its three columns."""
    return any(
        name in flight and all(c in flight[name].columns for c in cols)
        for name, cols in ANEMOMETER_STREAMS.items()
    )


def mounting_matrix(mount_deg=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Sensor axes -> body FRD, from the sensor's roll, pitch, yaw relative to the body (deg,
    Z-Y-X as for the attitude: yaw 90 = the sensor's x axis points to the vehicle's right)."""
    r, p, y = (math.radians(float(a)) for a in mount_deg)
    return euler_to_rotmat(r, p, y)[0]


def vehicle_anemometer_truth(
    flight: Flight, mount_deg=(0.0, 0.0, 0.0), lever_arm=(0.0, 0.0, 0.0)
) -> Flight:
    """A Flight whose ``wind_truth`` is the on-vehicle anemometer's wind in NED (module
    docstring). ``mount_deg``: the sensor's roll, pitch, yaw on the body (deg);
    ``lever_arm``: its position from the IMU / GPS antenna in body axes FRD (m)."""
    src = flight.meta.source_path or "the flight"
    name = next((n for n in ANEMOMETER_STREAMS if n in flight), None)
    if name is None or not has_vehicle_anemometer(flight):
        raise WindcliError(f"{src}: no on-vehicle anemometer stream (anem_x, anem_y, anem_z)")
    for need in ("attitude", "gps"):
        if need not in flight:
            raise WindcliError(
                f"{src}: an on-vehicle anemometer needs the vehicle's {need} to give earth-frame "
                "wind (the flight has: " + ", ".join(flight.streams) + ")"
            )
    gps, att, an = flight["gps"], flight["attitude"], flight[name]
    if not all(f"vel_{c}" in gps.columns for c in "ned"):
        raise WindcliError(f"{src}: an on-vehicle anemometer needs the GPS velocity (vel_n/e/d)")
    t = np.asarray(an.t, float)
    u = np.stack([np.asarray(an[c], float) for c in ANEMOMETER_STREAMS[name]], -1)
    u = u @ mounting_matrix(mount_deg).T
    r = np.asarray(lever_arm, float).reshape(3)
    if np.any(r != 0.0):
        if "imu" not in flight or "gyro_x" not in flight["imu"].columns:
            raise WindcliError(f"{src}: the anemometer's lever arm needs the gyro (imu stream)")
        imu = flight["imu"]
        w = np.stack([interpolate(imu.t, imu[f"gyro_{c}"], t) for c in "xyz"], -1)
        u = u + np.cross(w, r)
    ang = {
        c: interpolate(att.t, np.unwrap(np.asarray(att[c], float)), t)
        for c in ("roll", "pitch", "yaw")
    }
    R = euler_to_rotmat(ang["roll"], ang["pitch"], ang["yaw"])
    v = np.stack([interpolate(gps.t, gps[f"vel_{c}"], t) for c in "ned"], -1)
    wind = v + np.einsum("nij,nj->ni", R, u)
    cols = {"t": t, **wind_columns(wind[:, 0], wind[:, 1], wind[:, 2])}
    units = {"t": "s", "wind_n": "m/s", "wind_e": "m/s", "wind_d": "m/s", "speed": "m/s",
             "direction_from": "rad"}  # fmt: skip
    attrs = {
        "on_vehicle": True,
        "label": "on-vehicle anemometer",
        "mount_deg": [float(x) for x in mount_deg],
        "lever_arm": [float(x) for x in r],
        "source_stream": name,
    }
    out = Flight(meta=flight.meta)
    out.add(Stream("wind_truth", cols, units=units, attrs=attrs))
    return out
