"""``fw-iekf``: the invariant EKF of paper 002 (Ahmed & Woolsey), Sections 3-5.

Aerodynamic-model-free: state ``(X, R_IB, v_r, omega, V_w)`` (eqs. 1-3), inputs the specific
aerodynamic force f_A (accelerometer) and moment m_A (differentiated gyro with the vehicle
inertia), measurements GPS position, attitude, the 5-hole probe's v_r and the gyro (eq. 4).
Left-invariant errors under the SE(3) action of Props. 1-2 with the attitude error a NED
rotation vector on SO(3) (not the Euler angles of eq. 9)::

    X = X_hat + dX,  R = exp(S(th)) R_hat,  v_r = v_r_hat + R_hat^T dv,
    omega = omega_hat + R_hat^T dw,  V_w = V_w_hat + dV

and the invariant output error ``rho_gamma(x_hat)(y) - rho_gamma(x_hat)(h(x_hat))``. Eq. 11 as
derived (``I_v = R_hat v_r_hat``, ``M`` the Euler-term Jacobian)::

    dX_dot = -S(I_v) th + dv + dV,   th_dot = dw,   dv_dot = S(g e3) th + S(I_v) dw,
    dw_dot = R_hat (S(omega_hat) + M(omega_hat)) R_hat^T dw,   dV_dot = 0

with the constant H of eq. 12. The model, the derivation, the config (Section 5 defaults:
Q, R, P(0) = I; the MTD2 inertia of Appendix A) and the loop are shared with ``fw-ekf`` and
live in :mod:`windcli.filters.se3wind` (one compiled kernel; ``params[P_MODE]`` picks the
errors).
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

NAME = "fw-iekf"
VEHICLE = "fixedwing"
DESCRIPTION = (
    "invariant EKF of paper 002 (SE(3)-invariant, aerodynamic-model-free): f_A, m_A in, "
    "GPS/attitude/probe v_r/gyro"
)
MODE = _s.MODE_INVARIANT


def params_array(config: Config, inertia=None):
    """The kernel's parameter array (invariant errors)."""
    return _s.params_array(config, MODE, inertia)


def prepare(flight, calibration, config: Config) -> Prepared:
    """Inputs, measurements, x0, P0 and params (:func:`windcli.filters.se3wind.prepare`)."""
    return _s.prepare(flight, calibration, config, MODE)


def retract(xs, xi):
    """x_hat (+) xi: the inverse of the invariant error."""
    return _s.retract(xs, xi, MODE)


def innovation(k, xs, y):
    """The invariant output error of kind k."""
    return _s.innovation(k, xs, y, MODE)
