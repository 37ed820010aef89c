"""What every simulated scenario returns: sensor streams AND the truth behind them.

A scenario (``windcli.sim.quad``, ``windcli.sim.fixedwing`` ...) is a function
``simulate(seed=..., duration=..., **options) -> SimResult``. Its sensor streams use exactly
the stream and column names of :mod:`windcli.flight` (``imu``: gyro_x.. accel_z; ``gps``:
lat, lon, alt, vel_n/e/d; ``attitude``; ``motors``; ``battery``; ``airspeed``;
``air_angles``; ``mag``; ``baro``), on the vehicle's clock (s since boot), so that
:meth:`SimResult.to_flight` gives a :class:`Flight` the filters take exactly like a real one,
and the writers (:mod:`windcli.sim.writers`) turn it into the real log formats.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from windcli.flight import Flight, FlightMeta, Stream

#: truth columns (at the IMU rate); a scenario provides those that apply to its vehicle
TRUTH_COLUMNS = {
    "t": "s",
    **{f"pos_{a}": "m" for a in "ned"},  # NED position relative to the origin
    **{f"vel_{a}": "m/s" for a in "ned"},  # inertial velocity, NED
    **{f"q{a}": "1" for a in "wxyz"},  # attitude, Hamilton scalar-first, body FRD -> NED
    "roll": "rad",
    "pitch": "rad",
    "yaw": "rad",
    **{f"omega_{a}": "rad/s" for a in "xyz"},  # true body rates
    **{f"gyro_bias_{a}": "rad/s" for a in "xyz"},
    **{f"accel_bias_{a}": "m/s^2" for a in "xyz"},
    **{f"wind_{a}": "m/s" for a in "ned"},  # wind at the vehicle, blowing-to NED
    **{f"v_r_{a}": "m/s" for a in "xyz"},  # air-relative velocity in body axes R^T (v - w)
    "airspeed": "m/s",
    "alpha": "rad",
    "beta": "rad",
    "thrust": "N",  # multirotor: total rotor thrust along -body z
    "voltage": "V",  # battery voltage (no sensor noise)
    **{f"drag_{a}": "N" for a in "xyz"},  # multirotor: aerodynamic force in body axes
}


@dataclass
class SimResult:
    """A simulated flight.

    Attributes
    ----------
    scenario : str
        Scenario name (``quad-hover`` ...).
    streams : dict
        Sensor stream name -> {column: array}, Flight conventions, ``t`` in s since boot.
    truth : dict
        Column -> array at the IMU rate (see :data:`TRUTH_COLUMNS`).
    params : dict
        Autopilot parameters to log (MOT_PWM_MIN ...).
    anemometer : dict or None
        Ground-truth instrument samples: {"kind": "trisonica"|"tower", "t": UTC s or boot s,
        columns...}; the writers turn them into the instrument's file.
    meta : dict
        Vehicle type, origin {"lat","lon","alt"}, utc_epoch of t = 0, seed, a description.
    """

    scenario: str
    streams: dict[str, dict[str, np.ndarray]]
    truth: dict[str, np.ndarray]
    params: dict[str, float] = field(default_factory=dict)
    anemometer: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def to_flight(self) -> Flight:
        """The sensor streams as a Flight, as a reader would give them (no file written)."""
        m = FlightMeta(
            source_path=f"<simulated {self.scenario} seed {self.meta.get('seed')}>",
            format="simulated",
            vehicle_type=self.meta.get("vehicle_type"),
            parameters=dict(self.params),
            utc_epoch=self.meta.get("utc_epoch"),
            origin=self.meta.get("origin"),
            info={"scenario": self.scenario, "seed": self.meta.get("seed")},
        )
        f = Flight(meta=m)
        for name, cols in self.streams.items():
            f.add(Stream(name, cols, attrs={"primary": True, "source": "simulator"}))
        return f

    def truth_stream(self) -> Stream:
        """The truth as a Stream (units from :data:`TRUTH_COLUMNS`)."""
        units = {k: TRUTH_COLUMNS.get(k, "") for k in self.truth}
        return Stream("truth", self.truth, units=units, attrs={"scenario": self.scenario})
