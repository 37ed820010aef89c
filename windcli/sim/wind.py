"""Wind fields with known truth: constant mean, Dryden and von Karman turbulence, gusts, drift.

Conventions (those of :mod:`windcli.flight`): wind is the velocity of the air mass in NED, the
direction it blows TO, in m/s; ``wind_d`` positive down. Times in s, positions in m (NED).

Turbulence model
----------------
Frozen turbulence (Taylor's hypothesis): each of the three gust components is a stationary
Gaussian random function of ONE spatial coordinate ``xi`` (m), synthesised once per field by FFT
on a periodic grid and linearly interpolated where it is sampled. The vehicle sees it in one of
two ways:

``along_path``
    ``xi = s(t) = integral |v(t) - w_mean(t)| dt``, the distance flown through the air (paper
    002, Section 5: 1-D turbulence along the path). Components: by default ``frame="ned"``, as
    in paper 002 eq. 13 (which assumes the nominal motion due north): the longitudinal spectrum
    on north, the lateral ones on east and down. ``frame="path"`` puts the longitudinal
    component along the local horizontal air-relative track instead (physically right for a
    vehicle that turns).
``advected`` / ``tower``
    The field is frozen in the air mass moving with the mean wind ``w``: the value at ``p``
    and time ``t`` is ``u(xi)`` with ``xi = (p - w t) . e``, ``e = w / |w|``. A hovering
    vehicle and a tower at the same point therefore sample the same air, and a tower a
    distance ``D`` downwind sees the same series ``D / |w|`` later. Components: longitudinal
    along the horizontal mean-wind direction, lateral to its right, vertical down (the axes
    of a sonic anemometer rotated into the mean wind).

Spectra and their normalisation (derived, then checked by quadrature in the tests)
-----------------------------------------------------------------------------------
All spectra here are functions of the spatial frequency ``Omega`` (rad/m) and are ONE-SIDED:
``integral_0^inf Phi(Omega) dOmega = sigma^2``.

* Dryden (MIL-F-8785C): ``Phi_u = sigma^2 (2 L / pi) / (1 + (L Omega)^2)``,
  ``Phi_v = Phi_w = sigma^2 (L / pi) (1 + 3 (L Omega)^2) / (1 + (L Omega)^2)^2``.
  Both integrate to sigma^2 over [0, inf) (the integrals are pi / (2 L) and pi / L).
* von Karman, paper 002 eq. 13: ``Phi_11 = (L sigma^2 / pi) / (1 + (a Omega)^2)^(5/6)``,
  ``Phi_22 = Phi_33 = (L sigma^2 / (2 pi)) (1 + 8/3 (a Omega)^2) / (1 + (a Omega)^2)^(11/6)``,
  ``a = 1.339 L``. With ``integral_0^inf (1 + x^2)^(-5/6) dx = sqrt(pi) Gamma(1/3) /
  (2 Gamma(5/6)) = 2.1033`` one gets ``integral_0^inf Phi_11 = sigma^2 2.1033 / (1.339 pi) =
  0.49999 sigma^2`` (and the same for Phi_22): the paper's eq. 13 is the TWO-SIDED (even,
  over -inf..inf) spectrum, half the one-sided MIL-F-8785C form ``sigma^2 (2 L / pi) / ...``.
  (1.339 itself is ``sqrt(pi) Gamma(1/3) / (pi Gamma(5/6)) = 1.33899``, the constant
  that makes the two-sided integral exactly sigma^2.) We synthesise from the one-sided form,
  i.e. twice eq. 13, so that the generated variance is sigma^2 as the paper intends.

The discrete spectrum is rescaled so that its variance is exactly sigma^2 per component: the
parts below half the grid's fundamental and above its Nyquist frequency (measured with the
default grid: 1-2 % of sigma^2 for Dryden, 1.5-3.5 % for von Karman, whose Omega^(-5/3) tail
is heavier) are folded back as a uniform 1-3.5 % rise of the spectral level. So the ENSEMBLE
variance of every component is sigma^2 exactly; one realisation over a finite record
scatters about it (fewer independent eddies for larger L).

The paper's numbers are in feet: ``L = 20 ft``, ``sigma = 10 ft/s``; :data:`PAPER002_LENGTH`
and :data:`PAPER002_SIGMA` give them in SI and :func:`paper002_field` builds that field.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

FOOT = 0.3048  # m
PAPER002_LENGTH = 20.0 * FOOT  # m, paper 002 Section 5 (L = 20 ft)
PAPER002_SIGMA = 10.0 * FOOT  # m/s, paper 002 Section 5 (sigma = 10 ft/s)
VK_A = 1.339  # von Karman constant of paper 002 eq. 13 (exactly 1.33899...)

MODELS = ("dryden", "vonkarman", "none")


def psd(model: str, omega, sigma: float, length: float, component: int, sided: str = "one"):
    """Spatial power spectral density of one gust component.

    Parameters
    ----------
    model : {"dryden", "vonkarman"}
        Dryden (MIL-F-8785C) or von Karman (paper 002 eq. 13).
    omega : array_like
        Spatial frequency Omega, rad/m (>= 0).
    sigma : float
        Intensity, m/s.
    length : float
        Length scale L, m.
    component : {0, 1, 2}
        0 longitudinal (u, Phi_11), 1 lateral (v, Phi_22), 2 vertical (w, Phi_33).
    sided : {"one", "two"}
        ``"one"``: integral over [0, inf) is sigma^2 (MIL-F-8785C form, what we synthesise);
        ``"two"``: half of it, integral over (-inf, inf) is sigma^2 -- exactly paper 002
        eq. 13 as printed.

    Returns
    -------
    ndarray
        Phi(Omega), (m/s)^2 / (rad/m).
    """
    o = np.asarray(omega, dtype=np.float64)
    s2, L = float(sigma) ** 2, float(length)
    if model == "dryden":
        x2 = (L * o) ** 2
        if component == 0:
            out = s2 * (2.0 * L / np.pi) / (1.0 + x2)
        else:
            out = s2 * (L / np.pi) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2
    elif model == "vonkarman":
        x2 = (VK_A * L * o) ** 2
        if component == 0:
            out = s2 * (2.0 * L / np.pi) / (1.0 + x2) ** (5.0 / 6.0)  # 2 x eq. 13a
        else:
            # 2 x eq. 13b / 13c
            out = s2 * (L / np.pi) * (1.0 + 8.0 / 3.0 * x2) / (1.0 + x2) ** (11.0 / 6.0)
    else:
        raise ValueError(f"unknown turbulence model {model!r}; expected 'dryden' or 'vonkarman'")
    if sided == "two":
        return 0.5 * out
    if sided != "one":
        raise ValueError(f"sided must be 'one' or 'two', not {sided!r}")
    return out


def _per_component(value, name: str) -> np.ndarray:
    """Scalar or 3-sequence -> (3,) float array (u, v, w)."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite scalar or 3 values (u, v, w), got {value!r}")
    return a


def _parse_gusts(gust) -> list[tuple[float, float, np.ndarray]]:
    """``None``, one gust or a list of them -> [(t0 s, duration s, amplitude (3,) m/s NED)].

    A gust is a mapping ``{"t0": s, "duration": s, "amplitude": (n, e, d) m/s}`` or a tuple
    ``(t0, duration, amplitude)``; a scalar amplitude is taken along the mean wind.
    """
    if gust is None:
        return []
    if isinstance(gust, Mapping) or (
        isinstance(gust, Sequence) and len(gust) == 3 and np.ndim(gust[0]) == 0
    ):
        gust = [gust]
    out = []
    for g in gust:
        if isinstance(g, Mapping):
            t0, dur, amp = g["t0"], g["duration"], g["amplitude"]
        else:
            t0, dur, amp = g
        if not dur > 0:
            raise ValueError(f"gust duration must be > 0 s, got {dur!r}")
        out.append((float(t0), float(dur), amp))
    return out


class WindField:
    """A seeded wind field: mean wind + optional gusts and direction drift + frozen turbulence.

    Parameters
    ----------
    mean : (3,) array_like
        Mean wind, NED blowing-to, m/s (the value at t = 0 when it drifts).
    sigma : float or (3,) array_like
        Turbulence intensity, m/s, per component (u longitudinal, v lateral, w vertical).
    length : float or (3,) array_like
        Turbulence length scale L, m, per component.
    model : {"vonkarman", "dryden", "none"}
        Spectrum (see :func:`psd`); ``"none"`` (or sigma = 0) gives no turbulence.
    seed : int or numpy.random.Generator or SeedSequence
        Everything random is drawn from ``numpy.random.default_rng(seed)``: same seed, same
        field.
    extent : float
        Length (m) of the turbulence coordinate the field must cover without repeating (the
        air path of the flight, or |w| x duration for advected sampling). The grid period is
        ``max(extent, 100 max(L))`` (the latter keeps the missing low-frequency variance
        below about 1 %); sampling beyond one period wraps around and warns.
    gust : mapping, tuple or list of them, optional
        1-cosine gusts added to the mean, ``{"t0": s, "duration": s, "amplitude": (n, e, d)}``:
        ``w_g(t) = A / 2 (1 - cos(2 pi (t - t0) / duration))`` for ``t0 <= t <= t0 +
        duration``. A scalar amplitude points along the mean wind. A gust is a function of
        time only (it hits a tower and a vehicle at once) and does not advect the turbulence.
    drift_deg_per_s : float
        Rate (deg/s) at which the horizontal mean wind turns, positive clockwise seen from
        above (north towards east), about the down axis; the speed is kept.
    resolution : float, optional (keyword)
        Largest grid spacing, m (default 0.25 m, or L/40 if smaller): fine enough for a
        vehicle at 25 m/s through the air sampled at 100 Hz.

    Notes
    -----
    The grid is synthesised lazily on the first turbulent sample (about 1-10 ms).
    """

    def __init__(
        self,
        mean=(0, 0, 0),
        sigma=0.0,
        length=200.0,
        model="vonkarman",
        seed=0,
        extent=5000.0,
        gust=None,
        drift_deg_per_s=0.0,
        *,
        resolution: float | None = None,
    ):
        self.mean = np.asarray(mean, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(self.mean)):
            raise ValueError(f"mean wind must be finite, got {mean!r}")
        self.sigma = _per_component(sigma, "sigma")
        self.length = _per_component(length, "length")
        if np.any(self.sigma < 0) or np.any(self.length <= 0):
            raise ValueError("sigma must be >= 0 and length > 0")
        if model not in MODELS:
            raise ValueError(f"unknown turbulence model {model!r}; expected one of {MODELS}")
        self.model = model
        self.seed = seed
        self.extent = float(extent)
        self.drift = np.radians(float(drift_deg_per_s))  # rad/s
        speed = float(np.linalg.norm(self.mean))
        gusts = []
        for t0, dur, amp in _parse_gusts(gust):
            if np.ndim(amp) == 0:
                e = self.mean / speed if speed > 0 else np.array([1.0, 0.0, 0.0])
                amp = float(amp) * e
            gusts.append((t0, dur, np.asarray(amp, dtype=np.float64).reshape(3)))
        self.gusts = gusts
        self.turbulent = model != "none" and bool(np.any(self.sigma > 0))
        res = 0.25 if resolution is None else float(resolution)
        self.dx = min(res, float(self.length.min()) / 40.0)  # grid spacing, m
        from scipy.fft import next_fast_len

        period = max(self.extent, 100.0 * float(self.length.max()))
        self.n_grid = int(next_fast_len(int(np.ceil(period / self.dx))))
        self.period = self.n_grid * self.dx  # m
        self._grid: np.ndarray | None = None

    # ------------------------------------------------------------------ synthesis
    @property
    def grid(self) -> np.ndarray:
        """The turbulence on its periodic grid, (3, n_grid) m/s (u, v, w), built once."""
        if self._grid is None:
            self._grid = self._synthesise()
        return self._grid

    def _synthesise(self) -> np.ndarray:
        """FFT synthesis of the three independent components on the spatial grid.

        With ``c_k = (N / 2) sqrt(Phi(Omega_k) dOmega) (a_k - i b_k)``, ``a, b ~ N(0, 1)``,
        ``irfft`` gives ``sum_k sqrt(Phi_k dOmega) (a_k cos + b_k sin)(Omega_k x)``: a Gaussian
        process whose variance is ``sum_k Phi_k dOmega`` (the Riemann sum of the one-sided
        spectrum), rescaled here to exactly sigma^2.
        """
        from scipy.fft import irfft

        n = self.n_grid
        rng = np.random.default_rng(self.seed)
        if not self.turbulent:
            return np.zeros((3, n))
        k = np.arange(n // 2 + 1)
        d_omega = 2.0 * np.pi / self.period  # rad/m
        omega = k * d_omega
        out = np.empty((3, n))
        for c in range(3):
            # always draw, so component c's numbers do not depend on the other sigmas
            ab = rng.standard_normal((2, k.size))
            if self.sigma[c] == 0:
                out[c] = 0.0
                continue
            var_k = psd(self.model, omega, 1.0, self.length[c], c) * d_omega
            var_k[0] = 0.0  # zero mean: the mean wind is given separately
            if n % 2 == 0:
                var_k[-1] = 0.0  # the Nyquist term has no sine partner; leave it out
            var_k *= self.sigma[c] ** 2 / var_k.sum()
            coef = 0.5 * n * np.sqrt(var_k) * (ab[0] - 1j * ab[1])
            out[c] = irfft(coef, n)
        return out

    def turbulence(self, xi) -> np.ndarray:
        """The gust components at turbulence coordinates ``xi``.

        Parameters
        ----------
        xi : (n,) array_like
            Coordinate along the frozen field, m (periodic with :attr:`period`).

        Returns
        -------
        (3, n) ndarray
            u, v, w gust components, m/s (in the frame of the sampling mode).
        """
        xi = np.asarray(xi, dtype=np.float64)
        if not self.turbulent:
            return np.zeros((3, xi.size))
        if xi.size and np.ptp(xi) > self.period:
            warnings.warn(
                f"turbulence coordinate spans {np.ptp(xi):.0f} m, more than the field's period "
                f"{self.period:.0f} m: the turbulence repeats; pass a larger extent",
                stacklevel=3,
            )
        g = self.grid
        u = np.mod(xi / self.dx, self.n_grid)
        i0 = np.floor(u).astype(np.intp)
        f = u - i0
        i0 %= self.n_grid  # u can round up to n_grid exactly
        i1 = (i0 + 1) % self.n_grid
        return g[:, i0] * (1.0 - f) + g[:, i1] * f

    # ------------------------------------------------------------------ mean
    def _base_mean(self, t: np.ndarray) -> np.ndarray:
        """Mean wind without gusts, turned by the drift, (3, n) m/s."""
        m = np.repeat(self.mean[:, None], t.size, axis=1)
        if self.drift:
            a = self.drift * t
            c, s = np.cos(a), np.sin(a)
            m[0] = c * self.mean[0] - s * self.mean[1]
            m[1] = s * self.mean[0] + c * self.mean[1]
        return m

    def mean_wind(self, t) -> np.ndarray:
        """The slowly varying mean at times ``t`` (s): drifted mean + gusts, (3, n) m/s NED."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        m = self._base_mean(t)
        for t0, dur, amp in self.gusts:
            x = (t - t0) / dur
            shape = np.where((x >= 0) & (x <= 1), 0.5 * (1.0 - np.cos(2.0 * np.pi * x)), 0.0)
            m += amp[:, None] * shape
        return m

    # ------------------------------------------------------------------ samplers
    def along_path(self, t, pos_ned, vel_ned, frame: str = "ned") -> np.ndarray:
        """Wind at a vehicle flying through the frozen field (paper 002 Section 5).

        Parameters
        ----------
        t : (n,) array_like
            Sample times, s, increasing.
        pos_ned : (3, n) array_like
            Vehicle position, m (not used by the 1-D field; kept for a common signature).
        vel_ned : (3, n) array_like
            Vehicle inertial velocity, m/s.
        frame : {"ned", "path"}
            Axes of the gust components: ``"ned"`` u -> north, v -> east, w -> down, as paper
            002 eq. 13 (nominal motion due north); ``"path"`` u along the local horizontal
            air-relative track, v to its right, w down.

        Returns
        -------
        (3, n) ndarray
            Wind NED blowing-to, m/s: mean (with gusts and drift) + turbulence at
            ``s(t) = integral_0^t |v - w_mean| dt`` (trapezoidal on the given samples,
            s(t[0]) = 0).
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        vel = np.asarray(vel_ned, dtype=np.float64).reshape(3, -1)
        if vel.shape[1] != t.size or np.asarray(pos_ned).reshape(3, -1).shape[1] != t.size:
            raise ValueError("t (n,), pos_ned (3, n) and vel_ned (3, n) must agree in n")
        m = self.mean_wind(t)
        if not self.turbulent:
            return m
        rel = vel - m
        speed = np.linalg.norm(rel, axis=0)
        s = np.zeros(t.size)
        if t.size > 1:
            s[1:] = np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))
        g = self.turbulence(s)
        if frame == "ned":
            return m + g
        if frame != "path":
            raise ValueError(f"frame must be 'ned' or 'path', not {frame!r}")
        psi = np.arctan2(rel[1], rel[0])
        return m + self._rotate(g, psi)

    @staticmethod
    def _rotate(g: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """(u, v, w) in axes turned by ``psi`` about down -> (n, e, d)."""
        c, s = np.cos(psi), np.sin(psi)
        return np.stack([c * g[0] - s * g[1], s * g[0] + c * g[1], g[2]])

    def _advection(self, t: np.ndarray) -> tuple[np.ndarray, float]:
        """Unit mean-wind direction e(t) (3, n) and the advection speed |w| (m/s)."""
        speed = float(np.linalg.norm(self.mean))
        if speed == 0.0:
            # still air: nothing moves the frozen field; any direction gives a constant sample
            return np.repeat(np.array([[1.0], [0.0], [0.0]]), t.size, axis=1), 0.0
        return self._base_mean(t) / speed, speed

    def advected(self, t, pos_ned) -> np.ndarray:
        """Wind at points ``pos_ned`` at times ``t`` in turbulence frozen in the moving air.

        Parameters
        ----------
        t : (n,) array_like
            Times, s.
        pos_ned : (3, n) or (3,) array_like
            Positions, m NED (a (3,) point is held fixed).

        Returns
        -------
        (3, n) ndarray
            Wind NED blowing-to, m/s: mean (with gusts and drift) + turbulence at
            ``xi = p . e(t) - |w| t`` (= ``(p - w t) . e`` for a steady mean), the gust
            components in the axes of the horizontal mean-wind direction.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        p = np.asarray(pos_ned, dtype=np.float64)
        p = np.broadcast_to(p.reshape(3, 1) if p.size == 3 else p.reshape(3, -1), (3, t.size))
        m = self.mean_wind(t)
        if not self.turbulent:
            return m
        e, speed = self._advection(t)
        xi = np.einsum("in,in->n", p, e) - speed * t
        psi = np.arctan2(e[1], e[0])  # 0 (north) for a purely vertical mean
        return m + self._rotate(self.turbulence(xi), psi)

    def tower(self, t, point_ned=(0, 0, 0)) -> np.ndarray:
        """The field at a fixed point (a mast-mounted sonic), (3, n) m/s NED blowing-to.

        Parameters
        ----------
        t : (n,) array_like
            Times, s (e.g. ``np.arange(0, T, 0.1)`` for 10 Hz).
        point_ned : (3,) array_like
            The sensor's position, m NED (its height is ``-point_ned[2]``).
        """
        return self.advected(t, np.asarray(point_ned, dtype=np.float64).reshape(3))

    def tower_record(
        self, duration: float, rate_hz: float = 10.0, point_ned=(0, 0, 0), t0: float = 0.0
    ) -> dict[str, np.ndarray]:
        """A tower series as columns: ``t`` (s) and ``wind_n``, ``wind_e``, ``wind_d`` (m/s)."""
        t = t0 + np.arange(int(round(duration * rate_hz))) / float(rate_hz)
        w = self.tower(t, point_ned)
        return {"t": t, "wind_n": w[0], "wind_e": w[1], "wind_d": w[2]}

    def describe(self) -> dict[str, Any]:
        """The parameters, for a scenario's description / truth metadata."""
        seed = self.seed
        if not isinstance(seed, int | np.integer):
            seed = " ".join(repr(seed).split())  # a Generator / SeedSequence, on one line
        return {
            "mean": self.mean.tolist(),
            "sigma": self.sigma.tolist(),
            "length": self.length.tolist(),
            "model": self.model if self.turbulent else "none",
            "seed": seed if isinstance(seed, str) else int(seed),
            "period_m": self.period,
            "dx_m": self.dx,
            "gusts": [
                {"t0": t0, "duration": d, "amplitude": a.tolist()} for t0, d, a in self.gusts
            ],
            "drift_deg_per_s": float(np.degrees(self.drift)),
        }


def paper002_field(mean=(0, 0, 0), seed=0, extent=5000.0, **kwargs) -> WindField:
    """The von Karman field of paper 002 Section 5 in SI: L = 20 ft, sigma = 10 ft/s."""
    return WindField(
        mean=mean,
        sigma=PAPER002_SIGMA,
        length=PAPER002_LENGTH,
        model="vonkarman",
        seed=seed,
        extent=extent,
        **kwargs,
    )
