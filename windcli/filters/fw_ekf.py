"""``fw-ekf``: the conventional EKF that paper 002 compares with (Section 5), on the same model,
inputs, measurements, Q, R and P(0) as ``fw-iekf``.

Errors: additive on the vectors, a body-frame rotation vector on the attitude (windcli's usual
EKF; the paper's EKF works on Euler angles, eq. 9)::

    X = X_hat + dX,  R = R_hat exp(S(th)),  v_r = v_r_hat + dv,  omega = omega_hat + dw,
    V_w = V_w_hat + dV

Linearised error dynamics (derived in :mod:`windcli.filters.se3wind`, checked against finite
differences in ``tests/test_fw_invariant.py``)::

    dX_dot = -R_hat S(v_r_hat) th + R_hat dv + dV
    th_dot = -S(omega_hat) th + dw
    dv_dot = S(R_hat^T g e3) th - S(omega_hat) dv + S(v_r_hat) dw
    dw_dot = M(omega_hat) dw,   dV_dot = 0

Unlike the invariant one, this A depends on the attitude estimate (``R_hat``) and on the body
rates and velocity estimates separately. Innovations are plain residuals (``log(R_hat^T y_R)``
for the attitude); H is the selection of eq. 12 as for the IEKF.
"""

from __future__ import annotations

from windcli.filters import se3wind as _s
from windcli.filters.runner import Prepared
from windcli.filters.se3wind import (  # noqa: F401 (the shared model, re-exported for tests)
    HEALTH_HINTS,
    INPUTS,
    MEAS_DIMS,
    MEASUREMENTS,
    NE,
    NEEDS,
    NX,
    PAPER_INITIAL,
    STATE_UNITS,
    STATES,
    Config,
    derivatives,
    error_jacobian,
    initial_state,
    kernel,
    meas_jacobian,
    meas_model,
)

NAME = "fw-ekf"
VEHICLE = "fixedwing"
DESCRIPTION = (
    "EKF of paper 002 (conventional errors, body-frame attitude error), same model and "
    "sensors as fw-iekf"
)
MODE = _s.MODE_MULTIPLICATIVE


def params_array(config: Config, inertia=None):
    """The kernel's parameter array (conventional errors)."""
    return _s.params_array(config, MODE, inertia)


def prepare(flight, calibration, config: Config) -> Prepared:
    """Inputs, measurements, x0, P0 and params (:func:`windcli.filters.se3wind.prepare`)."""
    return _s.prepare(flight, calibration, config, MODE)


def retract(xs, xi):
    """x_hat (+) xi: the inverse of the conventional error."""
    return _s.retract(xs, xi, MODE)


def innovation(k, xs, y):
    """The conventional output error (residual) of kind k."""
    return _s.innovation(k, xs, y, MODE)
