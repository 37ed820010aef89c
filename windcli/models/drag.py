"""Drag model of paper 001 eq. 7, in body axes (FRD).

Sign convention (stated once, used everywhere in windcli): drag opposes the air-relative
velocity ``v_r = R^T (v - w)`` (body axes, m/s), and coefficients are reported so that a
positive value means opposing::

    f_d = d0 - (D1 v_r + D2 |v_r| v_r)                                           (eq. 7)

``D1`` (kg/s) is the linear and ``D2`` (kg/m) the quadratic coefficient matrix, each diagonal
or full (3, 3); ``d0`` (N) is an optional constant offset, an ordinary force (not negated).
The paper writes ``f_d = d0 + D1 v_r + D2 |v_r| v_r`` and reports positive D; our D is
the paper's with the opposing sign made explicit. Arrays of vectors are (n, 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from windcli.geometry import euler_to_rotmat  # noqa: F401  (re-exported: part of the models API)

FORMS = ("linear", "quadratic", "both")


def air_relative_velocity(R, v_ned, wind_ned) -> np.ndarray:
    """``v_r = R^T (v - w)`` in body axes (n, 3) from R (n, 3, 3), v and w (n, 3) in NED."""
    d = np.asarray(v_ned, dtype=np.float64) - np.asarray(wind_ned, dtype=np.float64)
    return np.einsum("nji,nj->ni", R, d)


def _basis(v_r, form: str) -> list[np.ndarray]:
    v_r = np.asarray(v_r, dtype=np.float64).reshape(-1, 3)
    out = []
    if form in ("linear", "both"):
        out.append(v_r)
    if form in ("quadratic", "both"):
        out.append(np.linalg.norm(v_r, axis=1, keepdims=True) * v_r)
    if not out:
        raise ValueError(f"drag form must be one of {FORMS}, got {form!r}")
    return out


@dataclass
class DragModel:
    """Eq. 7 with the opposing-positive convention (module docstring).

    Attributes
    ----------
    form : str
        ``linear``, ``quadratic`` or ``both``.
    D1, D2 : ndarray (3, 3) or None
        Linear (kg/s) and quadratic (kg/m) coefficients; None when the form has no such term.
    d0 : ndarray (3,)
        Offset force, N (zeros when not fitted).
    diagonal : bool
        The matrices are diagonal (the off-diagonal entries are zero by construction).
    """

    form: str
    D1: np.ndarray | None = None
    D2: np.ndarray | None = None
    d0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    diagonal: bool = True

    def __post_init__(self):
        if self.form not in FORMS:
            raise ValueError(f"drag form must be one of {FORMS}, got {self.form!r}")
        for name in ("D1", "D2"):
            m = getattr(self, name)
            if m is not None:
                m = np.asarray(m, dtype=np.float64)
                setattr(self, name, np.diag(m) if m.ndim == 1 else m.reshape(3, 3))
        self.d0 = np.asarray(self.d0, dtype=np.float64).reshape(3)
        if self.form in ("linear", "both") and self.D1 is None:
            raise ValueError(f"{self.form} drag needs D1")
        if self.form in ("quadratic", "both") and self.D2 is None:
            raise ValueError(f"{self.form} drag needs D2")

    def force(self, v_r) -> np.ndarray:
        """Drag force (n, 3), N, body axes, from ``v_r`` (n, 3) or (3,), m/s."""
        v = np.asarray(v_r, dtype=np.float64)
        one = v.ndim == 1
        v = v.reshape(-1, 3)
        f = np.broadcast_to(self.d0, v.shape).copy()
        if self.D1 is not None:
            f -= v @ self.D1.T
        if self.D2 is not None:
            f -= (np.linalg.norm(v, axis=1, keepdims=True) * v) @ self.D2.T
        return f[0] if one else f

    __call__ = force

    def to_dict(self) -> dict:
        d: dict = {
            "form": self.form,
            "sign": "f_d = d0 - (D1 v_r + D2 |v_r| v_r); positive coefficients oppose v_r",
            "diagonal": self.diagonal,
            "d0": [float(x) for x in self.d0],
        }
        for name in ("D1", "D2"):
            m = getattr(self, name)
            if m is not None:
                d[name] = [float(x) for x in np.diag(m)] if self.diagonal else m.tolist()
        return d

    @classmethod
    def from_dict(cls, d) -> DragModel:
        return cls(
            form=d["form"],
            D1=None if d.get("D1") is None else np.asarray(d["D1"], dtype=np.float64),
            D2=None if d.get("D2") is None else np.asarray(d["D2"], dtype=np.float64),
            d0=d.get("d0", [0.0, 0.0, 0.0]),
            diagonal=bool(d.get("diagonal", np.asarray(d.get("D1", d.get("D2"))).ndim == 1)),
        )


def drag_design(v_r, form: str, axis: int, diagonal: bool = True, offset: bool = False):
    """Design matrix and names for one body axis of eq. 7 (columns negated: opposing > 0).

    Parameters
    ----------
    v_r : array_like (n, 3)
        Air-relative velocity, body axes, m/s.
    form : str
        ``linear``, ``quadratic`` or ``both``.
    axis : int
        0, 1, 2 for body x, y, z.
    diagonal : bool
        Only the regressor of the same axis (diagonal matrices); else all three.
    offset : bool
        Add a column of ones for ``d0``.
    """
    cols, names = [], []
    if offset:
        cols.append(np.ones(np.asarray(v_r).reshape(-1, 3).shape[0]))
        names.append(f"d0_{'xyz'[axis]}")
    for b, label in zip(_basis(v_r, form), _labels(form), strict=True):
        ks = [axis] if diagonal else [0, 1, 2]
        for k in ks:
            cols.append(-b[:, k])
            names.append(f"{label}_{'xyz'[axis]}{'xyz'[k]}")
    return np.stack(cols, axis=-1), names


def _labels(form: str) -> list[str]:
    return {"linear": ["D1"], "quadratic": ["D2"], "both": ["D1", "D2"]}[form]


def fit_drag(v_r, f_d, form: str = "quadratic", diagonal: bool = True, offset: bool = False):
    """Least-squares fit of eq. 7 (eq. 36 of the paper), axis by axis.

    Parameters
    ----------
    v_r : array_like (n, 3)
        Air-relative velocity, body axes, m/s.
    f_d : array_like (n, 3)
        Measured drag force, body axes, N. A NaN in an axis drops that sample for that axis.
    form, diagonal, offset
        See :func:`drag_design`.

    Returns
    -------
    (DragModel, list of FitResult)
        The model and one fit per body axis (x, y, z).
    """
    from windcli.models.fit import least_squares

    f_d = np.asarray(f_d, dtype=np.float64).reshape(-1, 3)
    fits = []
    mats = {lab: np.zeros((3, 3)) for lab in _labels(form)}
    d0 = np.zeros(3)
    for ax in range(3):
        X, names = drag_design(v_r, form, ax, diagonal, offset)
        res = least_squares(X, f_d[:, ax], names)
        fits.append(res)
        for name, c in zip(names, res.coef, strict=True):
            if name.startswith("d0"):
                d0[ax] = c
            else:
                lab, ij = name.split("_")
                mats[lab][ax, "xyz".index(ij[1])] = c
    model = DragModel(form, mats.get("D1"), mats.get("D2"), d0, diagonal)
    return model, fits
