"""``ekf``: the conventional EKF of paper 001 (the comparison filter of Section IV), on the same
model, inputs, measurements and noise as the ``iekf``.

State ``X = (x, v_r, R, d, b_w, b_a)`` as :mod:`windcli.filters.iekf`; the model is in
:mod:`windcli.filters.quadrotor`. Errors: additive on the vector states, multiplicative on the
attitude with the rotation error in body axes (the usual MEKF choice)::

    x = x_hat + dx,  v_r = v_r_hat + dv,  R = R_hat exp(S(th)),  d = d_hat + dd,
    b_w = b_w_hat + dbw,  b_a = b_a_hat + dba

Linearised error dynamics (derived here, checked against finite differences of the model in
``tests/test_full_state_filters.py``), ``omega_hat = gyro - b_w_hat``, ``J`` the drag
Jacobian, ``u = g e3 - A d_hat``::

    dx_dot  = R_hat dv - R_hat S(v_r_hat) th + dd
    dv_dot  = (-S(omega_hat) + J / m) dv + S(R_hat^T u) th - R_hat^T A dd - S(v_r_hat) dbw
    th_dot  = -S(omega_hat) th - dbw
    dd_dot  = A dd,   dbw_dot = dba_dot = 0

Gyro noise ``n_g`` (``omega = gyro - b_w - n_g``) enters as ``th_dot = -n_g`` and
``dv_dot = -S(v_r_hat) n_g``. Innovations are plain residuals ``z = y - h(X_hat)``, with H:

* ``gps_pos``: ``H = [I 0 0 0 0 0]``.
* ``accel``: ``H = [0 J/m 0 0 0 I]`` (body frame, noise ``diag(accel_std^2)``).
* ``mag``: ``y = R^T b``; ``H = [0 0 S(R_hat^T b) 0 0 0]``.

Unlike the invariant errors, ``F`` and ``H`` here depend on the attitude and velocity
estimates (``R_hat``, ``v_r_hat``, ``omega_hat`` appear in ``F``), which is what makes the
EKF's transient worse when the initial estimate is far off (paper 001 Sections III-B, IV-E).
Update: ``xi = K z`` then ``q <- q_hat (x) exp(th)`` and additive corrections; Joseph form,
chi-square gate, NIS recorded; biases frozen by default as in the IEKF.
"""

from __future__ import annotations

from windcli.filters import quadrotor as _q
from windcli.filters.quadrotor import (  # noqa: F401 (the shared model, re-exported for tests)
    INPUTS,
    MEAS_DIMS,
    MEASUREMENTS,
    NE,
    NEEDS,
    NX,
    STATE_UNITS,
    STATES,
    Config,
    G,
    derivatives,
    error_jacobian,
    initial_state,
    kernel,
    meas_jacobian,
    meas_model,
    needs,
    quat_rot,
)
from windcli.filters.runner import Prepared

NAME = "ekf"
VEHICLE = "multirotor"
DESCRIPTION = "EKF of paper 001 (multiplicative attitude error), same model and sensors as iekf"
MODE = _q.MODE_MULTIPLICATIVE


def params_array(calibration, config: Config, b_ref=(0.0, 0.0, 1.0)):
    """The kernel's parameter array (multiplicative errors)."""
    return _q.params_array(calibration, config, b_ref, MODE)


def prepare(flight, calibration, config: Config) -> Prepared:
    """Inputs, measurements, x0, P0 and params (:func:`windcli.filters.quadrotor.prepare`)."""
    return _q.prepare(flight, calibration, config, MODE)


def retract(xs, xi):
    """X_hat (+) xi: the inverse of the error definition above."""
    return _q.retract(xs, xi, MODE)
