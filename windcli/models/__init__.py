"""Physics of multirotor wind estimation (paper 001): thrust, drag, static tilt map, fitting.

* :mod:`windcli.models.thrust`: projection thrust (eqs. 31-33) and the polynomial of eq. 34;
* :mod:`windcli.models.drag`: eq. 7 in body axes, positive coefficients oppose ``v_r``;
* :mod:`windcli.models.tilt`: wind speed from the tilt, direction from the tilt azimuth;
* :mod:`windcli.models.fit`: least squares with standard errors, R^2, RMS, condition number.
"""

from windcli.models.drag import DragModel, air_relative_velocity, euler_to_rotmat, fit_drag
from windcli.models.fit import FitResult, kfold_rmse, least_squares
from windcli.models.thrust import (
    G,
    PolynomialThrust,
    ProjectionThrust,
    ThrustNormalisation,
    fit_polynomial,
    projection_thrust,
    thrust_from_dict,
)
from windcli.models.tilt import TiltMap, fit_tilt_map, tilt_angle, tilt_azimuth

__all__ = [
    "G",
    "DragModel",
    "FitResult",
    "PolynomialThrust",
    "ProjectionThrust",
    "ThrustNormalisation",
    "TiltMap",
    "air_relative_velocity",
    "euler_to_rotmat",
    "fit_drag",
    "fit_polynomial",
    "fit_tilt_map",
    "kfold_rmse",
    "least_squares",
    "projection_thrust",
    "thrust_from_dict",
    "tilt_angle",
    "tilt_azimuth",
]
