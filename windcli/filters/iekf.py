"""``iekf``: the invariant EKF of paper 001 Section III (eqs. 18-28, Algorithm 1).

State ``X = (x, v_r, R, d, b_w, b_a)``: NED position, air-relative velocity in body axes (FRD),
attitude (Hamilton quaternion, scalar first, body -> NED, kept unit), wind ``d`` (``C = I``,
``A`` from the config, default 0), gyro and accelerometer biases (body).

Model (eq. 3 with windcli's drag sign, ``f_d = d0 - D1 v_r - D2 |v_r| v_r`` opposing ``v_r``;
``omega = gyro - b_w``)::

    x_dot   = R v_r + d
    v_r_dot = v_r x omega + R^T (g e3 - A d) + (-f_c e3 + f_d(v_r)) / m
    R_dot   = R S(omega),  d_dot = A d,  b_w_dot = b_a_dot = 0

The ``- R^T A d`` term is the ``R^T v_w_dot`` of eq. 1 that eq. 3 drops; it vanishes at the
default ``A = 0`` and keeps the invariance (it transforms like ``R^T g``).

Invariant errors (eq. 25, with the rotation error as a rotation vector instead of the
quaternion ``q q_hat^-1``): ``R = exp(S(th)) R_hat``, ``x = x_hat + dx``,
``v_r = v_r_hat + R_hat^T dv``, ``d = d_hat + dd``, ``b = b_hat + R_hat^T db``; error vector
``(dx, dv, th, dd, dbw, dba)`` (18). Linearised error dynamics (derived here; the printed eq. 27
does not follow this state order and carries quaternion half-angle factors), with
``I_v = R_hat v_r_hat``, ``I_w = R_hat omega_hat``, ``J`` the drag Jacobian::

    dx_dot  = dv - S(I_v) th + dd
    dv_dot  = R_hat J R_hat^T / m dv + S(g e3 - A d_hat) th - A dd - S(I_v) dbw
    th_dot  = -dbw
    dd_dot  = A dd
    db_dot  = S(I_w) db                     (both biases)

Measurements, with the invariant innovation ``z = T (y - h(X_hat))`` of eqs. 20-21 (``T`` =
identity for GPS, ``R_hat`` for the body-frame ones) and ``H`` (eq. 28, our order):

* ``gps_pos``: ``y = x``; ``H = [I 0 0 0 0 0]``.
* ``accel``: ``y = (-f_c e3 + f_d(v_r)) / m + b_a`` (eq. 5); ``H = [0 R J R^T/m 0 0 0 I]``.
* ``mag``: unit field direction ``y = R^T b``; ``H = [0 0 S(b) 0 0 0]``.

Noise is rotated to the invariant frame (``R_rot = T R T^T``, ``Q_rot = N Q N^T``, Section
III-B). Update (Algorithm 1, line 14, on the group): ``xi = K z`` then the retraction above.
Joseph form, chi-square gate, NIS recorded. Biases are frozen at the config values by default
(unobservable at hover, Section III-C; the paper pre-calibrates them).

The model, the measurements, the config and the loop are shared with ``ekf`` and live in
:mod:`windcli.filters.quadrotor` (one compiled kernel; ``params[P_MODE]`` picks the errors).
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
    rotmat_to_rotvec,
    rotvec_to_rotmat,
)
from windcli.filters.runner import Prepared

NAME = "iekf"
VEHICLE = "multirotor"
DESCRIPTION = "invariant EKF of paper 001 (Section III): gyro + thrust model in, GPS/accel/mag"
MODE = _q.MODE_INVARIANT


def params_array(calibration, config: Config, b_ref=(0.0, 0.0, 1.0)):
    """The kernel's parameter array (invariant errors)."""
    return _q.params_array(calibration, config, b_ref, MODE)


def prepare(flight, calibration, config: Config) -> Prepared:
    """Inputs, measurements, x0, P0 and params (:func:`windcli.filters.quadrotor.prepare`)."""
    return _q.prepare(flight, calibration, config, MODE)


def retract(xs, xi):
    """X_hat (+) xi: the inverse of the invariant error (eq. 25)."""
    return _q.retract(xs, xi, MODE)
