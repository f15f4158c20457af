"""The REMUS 100 vehicle model: ``M nu' = -C(nu) nu - D(nu) nu - g(eta) + tau + d`` (paper (5)).

The single home of the vehicle dynamics: the simulator, the planner (inverse dynamics) and the
controller (observer, outer loop) all import this module, each with its own
:class:`Remus100Params` instance (a perturbed copy models a model mismatch).

Model (``docs/REMUS100.md``): Prestero (2001), origin at the centre of buoyancy, body
axes FRD, ``nu = [u, v, w, p, q, r]``, ``tau = [X, Y, Z, K, M, N]``, SI units.

* ``M = M_RB + M_A`` with the rigid-body ``m z_G`` couplings and ``M_A = -[Xudot ...]``.
* ``C(nu) = C_RB(nu) + C_A(nu)``, both skew-symmetric: ``C_RB`` in the parametrisation that is
  independent of the linear velocity (Fossen 2011, (3.57)), ``C_A`` from ``M_A`` (Fossen 2011,
  (6.43)).
* ``D(nu)``: everything else in Prestero's summed force equations (quadratic drag and lift),
  defined as ``D(nu) = -H(nu) - C_A(nu)`` where ``H(nu) nu`` is the sum of Prestero's lumped
  hydrodynamic terms (e.g. ``Muw = Munk moment + lift``; the Munk moment is the ``C_A`` part).
  Each lumped product ``a * b`` of ``H`` sits in the column of its second factor (see :meth:`H`).
  The split therefore reproduces Prestero's sum exactly (tested to 1e-12).
* ``g(eta)`` from the rotation matrix (no Euler angles): the world down axis in the body frame
  is ``k = R^T e3``, ``g = -[(W - B) k; (W r_G - B r_B) x k]``.

Ocean current (Fossen 2011, ch. 10): hydrodynamic terms act on ``nu_r = nu - nu_c``.  The current
is irrotational and constant in NED (within a step), so ``nu_c = [R^T v_c, 0]`` and
``nu_c' = [-omega x v_c_body, 0]``.  Rigid-body terms act on ``nu`` (``M_RB nu' + C_RB(nu) nu``),
added mass and damping on ``nu_r`` (``M_A nu_r' + C_A(nu_r) nu_r + D(nu_r) nu_r``).  With
``C_RB`` independent of the linear velocity, Fossen's Property 10.1 gives the equivalent form used
here: ``M nu_r' = tau + d + N0(nu_r, R)``, i.e. ``N(nu, R, nu_c) = N0(nu_r, R) + M nu_c'``.  Both
forms are tested to agree.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from auv_msgs_py.inputs import excerpt
from auv_msgs_py.se3 import skew
from auv_msgs_py.yaml_files import load_yaml

__all__ = ['Remus100Params', 'Remus100', 'ParameterError', 'HYDRO_FIELDS', 'ADDED_MASS_FIELDS']


class ParameterError(ValueError):
    """A vehicle parameter file or value is missing or invalid; the message names the key."""


MASS_FIELDS = ('W', 'B', 'm', 'x_G', 'y_G', 'z_G', 'x_B', 'y_B', 'z_B', 'Ixx', 'Iyy', 'Izz', 'L', 'd')
ADDED_MASS_FIELDS = ('Xudot', 'Yvdot', 'Zwdot', 'Kpdot', 'Mqdot', 'Nrdot', 'Yrdot', 'Nvdot', 'Zqdot', 'Mwdot')
HYDRO_FIELDS = ('Xuu', 'Yvv', 'Zww', 'Kpp', 'Mww', 'Mqq', 'Nvv', 'Nrr', 'Yrr', 'Zqq', 'Yuv', 'Zuw', 'Yur', 'Zuq',
                'Muw', 'Nuv', 'Muq', 'Nur', 'Xwq', 'Xvr', 'Xqq', 'Xrr', 'Ywp', 'Zvp', 'Ypq', 'Zrp', 'Mrp', 'Npq',
                'Mvp', 'Nwp')
ACTUATOR_FIELDS = ('X_max', 'Muu_ds', 'Nuu_dr', 'Yuu_dr', 'Zuu_ds', 'fin_max', 'u_ref', 'M_max', 'N_max', 'Y_max',
                   'Z_max', 'K_max')
_POSITIVE = ('W', 'B', 'm', 'Ixx', 'Iyy', 'Izz', 'L', 'd', 'fin_max', 'u_ref')
_NON_NEGATIVE = ('X_max', 'M_max', 'N_max', 'Y_max', 'Z_max', 'K_max')
# Scaled by Remus100Params.scaled (model mismatch): inertia and hydrodynamics, not statics.
_SCALED_FIELDS = ('m', 'Ixx', 'Iyy', 'Izz') + ADDED_MASS_FIELDS + HYDRO_FIELDS


@dataclass(frozen=True)
class Remus100Params:
    """REMUS 100 parameters (Prestero 2001); SI units, radians; see ``config/remus100.yaml``.

    Mass properties (origin at the CB): ``W``, ``B`` (N), ``m`` (kg), CG ``x_G, y_G, z_G`` and CB
    ``x_B, y_B, z_B`` (m), ``Ixx, Iyy, Izz`` (kg m^2, about the origin), ``L``, ``d`` (m).
    Added mass ``Xudot ... Mwdot``; lumped hydrodynamic coefficients ``Xuu ... Nwp``; actuator
    limits ``X_max``, ``Y_max``, ``Z_max`` (N), ``K_max``, ``M_max``, ``N_max`` (N m) and the fin
    data they are derived from.
    """

    W: float
    B: float
    m: float
    x_G: float
    y_G: float
    z_G: float
    x_B: float
    y_B: float
    z_B: float
    Ixx: float
    Iyy: float
    Izz: float
    L: float
    d: float
    Xudot: float
    Yvdot: float
    Zwdot: float
    Kpdot: float
    Mqdot: float
    Nrdot: float
    Yrdot: float
    Nvdot: float
    Zqdot: float
    Mwdot: float
    Xuu: float
    Yvv: float
    Zww: float
    Kpp: float
    Mww: float
    Mqq: float
    Nvv: float
    Nrr: float
    Yrr: float
    Zqq: float
    Yuv: float
    Zuw: float
    Yur: float
    Zuq: float
    Muw: float
    Nuv: float
    Muq: float
    Nur: float
    Xwq: float
    Xvr: float
    Xqq: float
    Xrr: float
    Ywp: float
    Zvp: float
    Ypq: float
    Zrp: float
    Mrp: float
    Npq: float
    Mvp: float
    Nwp: float
    X_max: float
    Muu_ds: float
    Nuu_dr: float
    Yuu_dr: float
    Zuu_ds: float
    fin_max: float
    u_ref: float
    M_max: float
    N_max: float
    Y_max: float
    Z_max: float
    K_max: float

    def __post_init__(self):
        for f in fields(self):
            raw = getattr(self, f.name)
            if isinstance(raw, bool) or not isinstance(raw, (int, float, np.floating, np.integer)):
                raise ParameterError(f'vehicle parameter {excerpt(f.name)} must be a number, got {excerpt(raw)}')
            value = float(raw)
            if not math.isfinite(value):
                raise ParameterError(f'vehicle parameter {excerpt(f.name)} must be finite, got {excerpt(raw)}')
            if f.name in _POSITIVE and value <= 0.0:
                raise ParameterError(f'vehicle parameter {excerpt(f.name)} must be > 0, got {excerpt(value)}')
            if f.name in _NON_NEGATIVE and value < 0.0:
                raise ParameterError(f'vehicle parameter {excerpt(f.name)} must be >= 0, got {excerpt(value)}')
            object.__setattr__(self, f.name, value)

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, entries: Mapping, origin: str = 'parameters') -> Remus100Params:
        """Build from ``{name: number}`` or ``{name: {value: number, ...}}``; every key required."""
        if not isinstance(entries, Mapping):
            raise ParameterError(f'{origin}: expected a mapping of parameters, got {type(entries).__name__}')
        names = cls.field_names()
        unknown = sorted(set(entries) - set(names))
        if unknown:
            raise ParameterError(f'{origin}: unknown parameter {excerpt(unknown[0])}')
        values = {}
        for name in names:
            if name not in entries:
                raise ParameterError(f'{origin}: missing parameter {excerpt(name)}')
            entry = entries[name]
            if isinstance(entry, Mapping):
                if 'value' not in entry:
                    raise ParameterError(f'{origin}: parameter {excerpt(name)} has no "value"')
                entry = entry['value']
            values[name] = entry
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path | None = None) -> Remus100Params:
        """Load a vehicle file (default: the shipped ``config/remus100.yaml``)."""
        if path is None:
            from auv_msgs_py.paths import config_file
            path = config_file('auv_sim', 'remus100.yaml')
        path = Path(path)
        doc = load_yaml(path, 'vehicle file', ParameterError)
        if not isinstance(doc, Mapping) or 'parameters' not in doc:
            raise ParameterError(f'{path}: missing top-level key "parameters"')
        return cls.from_dict(doc['parameters'], origin=str(path))

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    def replace(self, **changes) -> Remus100Params:
        """A copy with some entries changed (validated; an unknown name raises ParameterError)."""
        names = set(self.field_names())
        for key in changes:
            if key not in names:
                raise ParameterError(f'unknown vehicle parameter {excerpt(key)}')
        return dataclasses.replace(self, **changes)

    def scaled(self, factor: float, rng: np.random.Generator | None = None) -> Remus100Params:
        """A mismatched copy for robustness tests.

        Scales the inertia (``m``, ``Ixx, Iyy, Izz``), added-mass and hydrodynamic coefficients;
        statics (``W``, ``B``, CG, CB), geometry and actuator limits are kept.  Without ``rng``
        every scaled entry is multiplied by ``factor``; with ``rng`` each entry by its own factor
        drawn uniformly from ``[1 - |factor - 1|, 1 + |factor - 1|]`` (``factor = 1.2``: +-20 %).
        """
        factor = float(factor)
        if not math.isfinite(factor) or factor <= 0.0:
            raise ParameterError(f'scale factor must be a positive number, got {excerpt(factor)}')
        if rng is None:
            mult = np.full(len(_SCALED_FIELDS), factor)
        else:
            spread = abs(factor - 1.0)
            mult = 1.0 + rng.uniform(-spread, spread, len(_SCALED_FIELDS))
        changes = {k: getattr(self, k) * float(f) for k, f in zip(_SCALED_FIELDS, mult)}
        # The symmetric pairs of M_A share a factor, so that M stays symmetric.
        changes['Nvdot'] = self.Nvdot * changes['Yrdot'] / self.Yrdot if self.Yrdot else self.Nvdot
        changes['Mwdot'] = self.Mwdot * changes['Zqdot'] / self.Zqdot if self.Zqdot else self.Mwdot
        return dataclasses.replace(self, **changes)

    @property
    def r_G(self) -> np.ndarray:
        return np.array([self.x_G, self.y_G, self.z_G])

    @property
    def r_B(self) -> np.ndarray:
        return np.array([self.x_B, self.y_B, self.z_B])




def _check(name: str, a, tail: tuple[int, ...]) -> np.ndarray:
    """As float array with trailing shape ``tail``, finite; else a ValueError naming ``name``."""
    try:
        a = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a numeric array, got {excerpt(a)}') from None
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail):] != tail:
        raise ValueError(f'{name} must have shape (..., {", ".join(map(str, tail))}), got {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} contains a non-finite value: {excerpt(a)}')
    return a


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


class Remus100:
    """REMUS 100 dynamics (paper (5)-(6)) for a parameter set; vectorised over leading axes.

    Attributes: ``params``, ``M`` (6, 6) = ``M_RB + M_A`` (symmetric positive definite),
    ``M_inv``, ``M_RB``, ``M_A``.  Methods take ``nu`` (..., 6) in m/s and rad/s, ``R`` (..., 3, 3)
    body-to-NED, ``tau``/``d`` (..., 6) in N and N m, ``nu_c`` (..., 6) the body-frame current
    twist (angular part zero).
    """

    def __init__(self, params: Remus100Params | None = None):
        if params is None:
            params = Remus100Params.from_yaml()
        if not isinstance(params, Remus100Params):
            raise TypeError(f'params must be a Remus100Params, got {type(params).__name__}')
        self.params = p = params
        m = p.m
        rG = p.r_G
        M_RB = np.zeros((6, 6))
        M_RB[:3, :3] = m * np.eye(3)
        M_RB[:3, 3:] = -m * skew(rG)
        M_RB[3:, :3] = m * skew(rG)
        M_RB[3:, 3:] = np.diag([p.Ixx, p.Iyy, p.Izz])
        M_A = -np.diag([p.Xudot, p.Yvdot, p.Zwdot, p.Kpdot, p.Mqdot, p.Nrdot])
        M_A[1, 5], M_A[5, 1] = -p.Yrdot, -p.Nvdot
        M_A[2, 4], M_A[4, 2] = -p.Zqdot, -p.Mwdot
        M = M_RB + M_A
        if not np.allclose(M, M.T, rtol=0.0, atol=1e-12):
            raise ParameterError(f'mass matrix M is not symmetric: Yrdot={p.Yrdot} vs Nvdot={p.Nvdot}, '
                                 f'Zqdot={p.Zqdot} vs Mwdot={p.Mwdot}')
        eig = np.linalg.eigvalsh(M)
        if eig[0] <= 0.0:
            raise ParameterError(f'mass matrix M is not positive definite (smallest eigenvalue {eig[0]:.3g})')
        for a in (M_RB, M_A, M):
            a.setflags(write=False)
        self.M_RB, self.M_A, self.M = M_RB, M_A, M
        lon, lat = [0, 2, 4], [1, 3, 5]
        # With x_G = y_G = 0 (REMUS) M decouples into longitudinal (u, w, q) and lateral (v, p, r)
        # blocks; inverting them separately keeps the cross entries of M^-1 exactly zero.
        self._decoupled = not np.any(M[np.ix_(lon, lat)])
        if self._decoupled:
            M_inv = np.zeros((6, 6))
            M_inv[np.ix_(lon, lon)] = np.linalg.inv(M[np.ix_(lon, lon)])
            M_inv[np.ix_(lat, lat)] = np.linalg.inv(M[np.ix_(lat, lat)])
            self.M_inv = M_inv
        else:
            self.M_inv = np.linalg.inv(M)
        self.M_inv.setflags(write=False)
        # Flat float tuples for the single-state path (Python floats beat numpy on 6-vectors).
        self._Mi = tuple(float(x) for x in self.M_inv.ravel())
        self._hydro = tuple(getattr(p, k) for k in HYDRO_FIELDS)
        # Prestero's form when it applies (x_G = y_G = 0, origin at the CB), else the general one.
        prestero_form = p.x_G == 0.0 and p.y_G == 0.0 and p.x_B == 0.0 and p.y_B == 0.0 and p.z_B == 0.0
        mzg = m * p.z_G
        self._prestero = (p.W - p.B, p.Xuu, p.Xwq - m, p.Xqq, p.Xvr + m, p.Xrr, mzg,
                          p.Yvv, p.Yrr, p.Yuv, p.Ywp + m, p.Yur - m, p.Ypq,
                          p.Zww, p.Zqq, p.Zuw, p.Zuq + m, p.Zvp - m, p.Zrp,
                          -p.z_G * p.W, p.Kpp, -(p.Izz - p.Iyy),
                          p.z_G * p.W, p.Mww, p.Mqq, p.Mrp - (p.Ixx - p.Izz), p.Muq, p.Muw, p.Mvp,
                          p.Nvv, p.Nrr, p.Nuv, p.Npq - (p.Iyy - p.Ixx), p.Nwp, p.Nur)
        self._N0 = self._N0_prestero if prestero_form else self._N0_general
        # The plant's inner loop: N0 and the block M^-1 product fused (REMUS: Prestero's form, M decoupled).
        # Not for subclasses: one that overrides the dynamics must be integrated through its own methods.
        self._nu_dot_fast = (self._make_nu_dot_fast() if prestero_form and self._decoupled and type(self) is Remus100
                             else None)
        self._rigid = (m, p.x_G, p.y_G, p.z_G, p.Ixx, p.Iyy, p.Izz,
                       p.W - p.B, p.W * p.x_G - p.B * p.x_B, p.W * p.y_G - p.B * p.y_B,
                       p.W * p.z_G - p.B * p.z_B)

    def __reduce__(self):
        # Pickled as its parameters (the fused closure of the inner loop is rebuilt): a plan, which holds
        # its model, can then go to another process (a campaign's Dask workers).
        return type(self), (self.params,)

    # -- the split of paper (5) --------------------------------------------------------------------
    def C_RB(self, nu) -> np.ndarray:
        """Rigid-body Coriolis-centripetal matrix (Fossen 2011 (3.57)); (..., 6) -> (..., 6, 6)."""
        nu = _check('nu', nu, (6,))
        p = self.params
        W = skew(nu[..., 3:])
        S_rG = skew(p.r_G)
        I0w = nu[..., 3:] * np.array([p.Ixx, p.Iyy, p.Izz])
        out = np.zeros(nu.shape[:-1] + (6, 6))
        out[..., :3, :3] = p.m * W
        out[..., :3, 3:] = -p.m * W @ S_rG
        out[..., 3:, :3] = p.m * S_rG @ W
        out[..., 3:, 3:] = -skew(I0w)
        return out

    def C_A(self, nu) -> np.ndarray:
        """Added-mass Coriolis-centripetal matrix from ``M_A`` (Fossen 2011 (6.43)); skew-symmetric."""
        nu = _check('nu', nu, (6,))
        a = np.einsum('ij,...j->...i', self.M_A, nu)
        S1, S2 = skew(a[..., :3]), skew(a[..., 3:])
        out = np.zeros(nu.shape[:-1] + (6, 6))
        out[..., :3, 3:] = -S1
        out[..., 3:, :3] = -S1
        out[..., 3:, 3:] = -S2
        return out

    def C(self, nu) -> np.ndarray:
        """``C(nu) = C_RB(nu) + C_A(nu)`` (paper (5)), skew-symmetric; (..., 6) -> (..., 6, 6)."""
        return self.C_RB(nu) + self.C_A(nu)

    def H(self, nu) -> np.ndarray:
        """Prestero's lumped hydrodynamic terms as a matrix: ``H(nu) nu`` = their sum; (..., 6, 6).

        Each product sits in the column of its second factor: ``Xwq w q`` at (X, q), ``Yuv u v`` at
        (Y, v), ``Mrp r p`` at (M, p), quadratic drag ``Xuu u|u|`` at (X, u), and so on.
        """
        nu = _check('nu', nu, (6,))
        c = self.params
        u, v, w, p, q, r = (nu[..., i] for i in range(6))
        H = np.zeros(nu.shape[:-1] + (6, 6))
        H[..., 0, 0] = c.Xuu * np.abs(u)
        H[..., 0, 4] = c.Xwq * w + c.Xqq * q
        H[..., 0, 5] = c.Xvr * v + c.Xrr * r
        H[..., 1, 1] = c.Yvv * np.abs(v) + c.Yuv * u
        H[..., 1, 3] = c.Ywp * w + c.Ypq * q
        H[..., 1, 5] = c.Yrr * np.abs(r) + c.Yur * u
        H[..., 2, 2] = c.Zww * np.abs(w) + c.Zuw * u
        H[..., 2, 3] = c.Zvp * v + c.Zrp * r
        H[..., 2, 4] = c.Zqq * np.abs(q) + c.Zuq * u
        H[..., 3, 3] = c.Kpp * np.abs(p)
        H[..., 4, 2] = c.Mww * np.abs(w) + c.Muw * u
        H[..., 4, 3] = c.Mrp * r + c.Mvp * v
        H[..., 4, 4] = c.Mqq * np.abs(q) + c.Muq * u
        H[..., 5, 1] = c.Nvv * np.abs(v) + c.Nuv * u
        H[..., 5, 3] = c.Npq * q + c.Nwp * w
        H[..., 5, 5] = c.Nrr * np.abs(r) + c.Nur * u
        return H

    def D(self, nu) -> np.ndarray:
        """Damping and lift ``D(nu) = -H(nu) - C_A(nu)`` (paper (5)); (..., 6) -> (..., 6, 6).

        With Prestero's values the added-mass cross terms of ``H`` cancel ``C_A`` except for
        ``Yur, Zuq, Muw, Nuv, Muq, Nur`` (fin and body lift) and the 0.05 remainder of ``Mrp, Npq``.
        """
        return -self.H(nu) - self.C_A(nu)

    def g(self, R) -> np.ndarray:
        """Restoring forces ``g(eta)`` from ``R`` (..., 3, 3) -> (..., 6) (paper (5)).

        ``k = R^T e3`` (world down in the body frame); ``g = -[(W - B) k; (W r_G - B r_B) x k]``.
        """
        R = _check('R', R, (3, 3))
        p = self.params
        k = R[..., 2, :]
        lever = np.array([p.W * p.x_G - p.B * p.x_B, p.W * p.y_G - p.B * p.y_B, p.W * p.z_G - p.B * p.z_B])
        return -np.concatenate([(p.W - p.B) * k, _cross(np.broadcast_to(lever, k.shape), k)], axis=-1)

    # -- summed form -------------------------------------------------------------------------------
    def _N0_general(self, u, v, w, p, q, r, k1, k2, k3, absf=abs):
        """``N(nu) = -C nu - D nu - g`` summed term by term (floats or arrays alike; no current)."""
        (Xuu, Yvv, Zww, Kpp, Mww, Mqq, Nvv, Nrr, Yrr, Zqq, Yuv, Zuw, Yur, Zuq, Muw, Nuv, Muq, Nur,
         Xwq, Xvr, Xqq, Xrr, Ywp, Zvp, Ypq, Zrp, Mrp, Npq, Mvp, Nwp) = self._hydro
        m, xg, yg, zg, Ix, Iy, Iz, WmB, lx, ly, lz = self._rigid
        au, av, aw, ap, aq, ar = absf(u), absf(v), absf(w), absf(p), absf(q), absf(r)
        # Rigid body, -C_RB(nu) nu = -m w x v + m w x (r_G x w) - m r_G x (w x v) - w x (I0 w).
        cx, cy, cz = q * w - r * v, r * u - p * w, p * v - q * u          # omega x v
        gx, gy, gz = q * zg - r * yg, r * xg - p * zg, p * yg - q * xg      # omega x r_G
        # omega x (r_G x omega) = -(omega x (omega x r_G))
        ox, oy, oz = -(q * gz - r * gy), -(r * gx - p * gz), -(p * gy - q * gx)
        X = (WmB * k1 + Xuu * u * au + Xwq * w * q + Xqq * q * q + Xvr * v * r + Xrr * r * r
             - m * cx + m * ox)
        Y = (WmB * k2 + Yvv * v * av + Yrr * r * ar + Yuv * u * v + Ywp * w * p + Yur * u * r + Ypq * p * q
             - m * cy + m * oy)
        Z = (WmB * k3 + Zww * w * aw + Zqq * q * aq + Zuw * u * w + Zuq * u * q + Zvp * v * p + Zrp * r * p
             - m * cz + m * oz)
        K = (ly * k3 - lz * k2 + Kpp * p * ap
             - m * (yg * cz - zg * cy) - (Iz - Iy) * q * r)
        M = (lz * k1 - lx * k3 + Mww * w * aw + Mqq * q * aq + Mrp * r * p + Muq * u * q + Muw * u * w + Mvp * v * p
             - m * (zg * cx - xg * cz) - (Ix - Iz) * r * p)
        N = (lx * k2 - ly * k1 + Nvv * v * av + Nrr * r * ar + Nuv * u * v + Npq * p * q + Nwp * w * p + Nur * u * r
             - m * (xg * cy - yg * cx) - (Iy - Ix) * p * q)
        return X, Y, Z, K, M, N

    def _N0_prestero(self, u, v, w, p, q, r, k1, k2, k3, absf=abs):
        """:meth:`_N0_general` for ``x_G = y_G = 0`` and the origin at the CB: Prestero's form with the
        coefficients pre-combined (REMUS100.md), about 40 % fewer operations."""
        (WmB, Xuu, Xwq_m, Xqq, Xvr_m, Xrr, mzg, Yvv, Yrr, Yuv, Ywp_m, Yur_m, Ypq, Zww, Zqq, Zuw, Zuq_m, Zvp_m, Zrp,
         Kg, Kpp, Kqr, Mg, Mww, Mqq, Mrp_I, Muq, Muw, Mvp, Nvv, Nrr, Nuv, Npq_I, Nwp, Nur) = self._prestero
        X = WmB * k1 + Xuu * u * absf(u) + Xwq_m * w * q + Xqq * q * q + Xvr_m * v * r + Xrr * r * r - mzg * p * r
        Y = (WmB * k2 + Yvv * v * absf(v) + Yrr * r * absf(r) + Yuv * u * v + Ywp_m * w * p + Yur_m * u * r
             - mzg * q * r + Ypq * p * q)
        Z = (WmB * k3 + Zww * w * absf(w) + Zqq * q * absf(q) + Zuw * u * w + Zuq_m * u * q + Zvp_m * v * p
             + mzg * (p * p + q * q) + Zrp * r * p)
        K = Kg * k2 + Kpp * p * absf(p) + Kqr * q * r + mzg * (u * r - w * p)
        M = (Mg * k1 + Mww * w * absf(w) + Mqq * q * absf(q) + Mrp_I * r * p + mzg * (v * r - w * q) + Muq * u * q
             + Muw * u * w + Mvp * v * p)
        N = Nvv * v * absf(v) + Nrr * r * absf(r) + Nuv * u * v + Npq_I * p * q + Nwp * w * p + Nur * u * r
        return X, Y, Z, K, M, N

    def _make_nu_dot_fast(self):
        """``nu' = M^-1 (f + N0(nu, k))`` without current as one closure of 15 floats
        ``(u, v, w, p, q, r, k1, k2, k3, f0, ..., f5) -> list of 6``: :meth:`_N0_prestero` and the
        decoupled branch of :meth:`nu_dot_single` inlined, the same operations in the same order, so
        the same bits (tested), without the per-call tuple unpacking of ~70 coefficients."""
        (WmB, Xuu, Xwq_m, Xqq, Xvr_m, Xrr, mzg, Yvv, Yrr, Yuv, Ywp_m, Yur_m, Ypq, Zww, Zqq, Zuw, Zuq_m, Zvp_m, Zrp,
         Kg, Kpp, Kqr, Mg, Mww, Mqq, Mrp_I, Muq, Muw, Mvp, Nvv, Nrr, Nuv, Npq_I, Nwp, Nur) = self._prestero
        (m00, _, m02, _, m04, _, _, m11, _, m13, _, m15, m20, _, m22, _, m24, _,
         _, m31, _, m33, _, m35, m40, _, m42, _, m44, _, _, m51, _, m53, _, m55) = self._Mi

        def nu_dot(u, v, w, p, q, r, k1, k2, k3, f0, f1, f2, f3, f4, f5):
            av, aw, aq, ar = abs(v), abs(w), abs(q), abs(r)
            a0 = f0 + (WmB * k1 + Xuu * u * abs(u) + Xwq_m * w * q + Xqq * q * q + Xvr_m * v * r + Xrr * r * r
                       - mzg * p * r)
            a1 = f1 + (WmB * k2 + Yvv * v * av + Yrr * r * ar + Yuv * u * v + Ywp_m * w * p + Yur_m * u * r
                       - mzg * q * r + Ypq * p * q)
            a2 = f2 + (WmB * k3 + Zww * w * aw + Zqq * q * aq + Zuw * u * w + Zuq_m * u * q + Zvp_m * v * p
                       + mzg * (p * p + q * q) + Zrp * r * p)
            a3 = f3 + (Kg * k2 + Kpp * p * abs(p) + Kqr * q * r + mzg * (u * r - w * p))
            a4 = f4 + (Mg * k1 + Mww * w * aw + Mqq * q * aq + Mrp_I * r * p + mzg * (v * r - w * q)
                       + Muq * u * q + Muw * u * w + Mvp * v * p)
            a5 = f5 + (Nvv * v * av + Nrr * r * ar + Nuv * u * v + Npq_I * p * q + Nwp * w * p + Nur * u * r)
            return [m00 * a0 + m02 * a2 + m04 * a4, m11 * a1 + m13 * a3 + m15 * a5, m20 * a0 + m22 * a2 + m24 * a4,
                    m31 * a1 + m33 * a3 + m35 * a5, m40 * a0 + m42 * a2 + m44 * a4, m51 * a1 + m53 * a3 + m55 * a5]

        return nu_dot

    def N(self, nu, R, nu_c=None) -> np.ndarray:
        """``N(nu, eta) = -C(nu) nu - D(nu) nu - g(eta)`` (paper (6)); (..., 6), (..., 3, 3) -> (..., 6).

        With a current ``nu_c`` (body frame, angular part zero), the hydrodynamic terms act on
        ``nu_r = nu - nu_c`` and ``N = N0(nu_r, R) + M nu_c'`` with ``nu_c' = [-omega x v_c, 0]``
        (see the module docstring), so that ``M nu' = tau + d + N`` holds for ``nu`` itself.
        """
        nu = _check('nu', nu, (6,))
        R = _check('R', R, (3, 3))
        nu_r = nu
        if nu_c is not None:
            nu_c = _check('nu_c', nu_c, (6,))
            if np.any(nu_c[..., 3:] != 0.0):
                raise ValueError(f'nu_c must be irrotational (angular part zero), got {excerpt(nu_c)}')
            nu_r = nu - nu_c
        k = R[..., 2, :]
        if nu_r.ndim == 1 and k.ndim == 1:
            # One state: Python floats are ~20x faster than numpy on 6-vectors.
            out = np.array(self._N0(*nu_r.tolist(), *k.tolist()))
        else:
            out = np.stack(np.broadcast_arrays(*self._N0(*(nu_r[..., i] for i in range(6)),
                                                         k[..., 0], k[..., 1], k[..., 2])), axis=-1)
        if nu_c is not None:
            nu_c_dot = np.concatenate([-_cross(nu[..., 3:], nu_c[..., :3]), np.zeros(nu_c.shape[:-1] + (3,))],
                                      axis=-1)
            out = out + np.einsum('ij,...j->...i', self.M, nu_c_dot)
        return out

    def nu_dot(self, nu, R, tau, d=None, nu_c=None) -> np.ndarray:
        """Forward dynamics ``nu' = M^-1 (tau + d + N(nu, eta))`` (paper (6)); (..., 6) in m/s^2, rad/s^2."""
        f = _check('tau', tau, (6,))
        if d is not None:
            f = f + _check('d', d, (6,))
        return np.einsum('ij,...j->...i', self.M_inv, f + self.N(nu, R, nu_c))

    def tau_required(self, nu, nu_dot, R, nu_c=None) -> np.ndarray:
        """Inverse dynamics ``tau = M nu' - N(nu, eta)`` (paper (14)); (..., 6) in N and N m."""
        nu_dot = _check('nu_dot', nu_dot, (6,))
        return np.einsum('ij,...j->...i', self.M, nu_dot) - self.N(nu, R, nu_c)

    # -- the lean single-state path ------------------------------------------------------------------
    def N_terms(self, u, v, w, p, q, r, k1, k2, k3, absf=abs) -> tuple:
        """``N(nu, eta)`` (paper (6)) summed term by term on any arithmetic: floats, numpy arrays or
        symbols (CasADi ``SX``: the planner's dynamic stage differentiates this very sum).  ``k = R^T e3``;
        no current.  The same operations as :meth:`N_single`; ``absf`` replaces ``|x|`` in the quadratic
        drag terms ``x |x|`` (a smooth stand-in for a derivative-based solver)."""
        return self._N0(u, v, w, p, q, r, k1, k2, k3, absf)

    def N_single(self, nu, k, v_c=None) -> tuple[float, ...]:
        """:meth:`N` for one state with Python floats (no input checks): ``nu`` 6 floats, ``k`` the 3
        floats ``R^T e3`` (row 2 of ``R``), ``v_c`` None or the body-frame current velocity (3)."""
        u, v, w, p, q, r = nu
        if v_c is None:
            return self._N0(u, v, w, p, q, r, k[0], k[1], k[2])
        c0, c1, c2 = v_c
        n0 = self._N0(u - c0, v - c1, w - c2, p, q, r, k[0], k[1], k[2])
        cd = (-(q * c2 - r * c1), -(r * c0 - p * c2), -(p * c1 - q * c0), 0.0, 0.0, 0.0)
        Mx = self.M
        return tuple(n0[i] + float(Mx[i, 0] * cd[0] + Mx[i, 1] * cd[1] + Mx[i, 2] * cd[2]) for i in range(6))

    def nu_dot_single(self, nu, k, f, v_c=None) -> tuple[float, ...]:
        """``nu'`` for one state with Python floats (the plant's inner loop; no input checks).

        ``nu``: 6 floats; ``k``: the 3 floats ``R^T e3`` (row 2 of ``R``); ``f``: 6 floats
        ``tau + d``; ``v_c``: None or the 3 body-frame current velocity components.
        Equal to :meth:`nu_dot` to round-off (tested).
        """
        u, v, w, p, q, r = nu
        if v_c is None:
            fast = self._nu_dot_fast
            if fast is not None:
                return fast(u, v, w, p, q, r, k[0], k[1], k[2], f[0], f[1], f[2], f[3], f[4], f[5])
            n0 = self._N0(u, v, w, p, q, r, k[0], k[1], k[2])
            a = [f[i] + n0[i] for i in range(6)]
            cd = None
        else:
            c0, c1, c2 = v_c
            n0 = self._N0(u - c0, v - c1, w - c2, p, q, r, k[0], k[1], k[2])
            a = [f[i] + n0[i] for i in range(6)]
            cd = (-(q * c2 - r * c1), -(r * c0 - p * c2), -(p * c1 - q * c0))
        a0, a1, a2, a3, a4, a5 = a
        if self._decoupled:
            (m00, _, m02, _, m04, _, _, m11, _, m13, _, m15, m20, _, m22, _, m24, _,
             _, m31, _, m33, _, m35, m40, _, m42, _, m44, _, _, m51, _, m53, _, m55) = self._Mi
            out = [m00 * a0 + m02 * a2 + m04 * a4, m11 * a1 + m13 * a3 + m15 * a5, m20 * a0 + m22 * a2 + m24 * a4,
                   m31 * a1 + m33 * a3 + m35 * a5, m40 * a0 + m42 * a2 + m44 * a4, m51 * a1 + m53 * a3 + m55 * a5]
            if cd is not None:
                out[0] += cd[0]
                out[1] += cd[1]
                out[2] += cd[2]
            return out
        (m00, m01, m02, m03, m04, m05, m10, m11, m12, m13, m14, m15, m20, m21, m22, m23, m24, m25,
         m30, m31, m32, m33, m34, m35, m40, m41, m42, m43, m44, m45, m50, m51, m52, m53, m54, m55) = self._Mi
        out0 = m00 * a0 + m01 * a1 + m02 * a2 + m03 * a3 + m04 * a4 + m05 * a5
        out1 = m10 * a0 + m11 * a1 + m12 * a2 + m13 * a3 + m14 * a4 + m15 * a5
        out2 = m20 * a0 + m21 * a1 + m22 * a2 + m23 * a3 + m24 * a4 + m25 * a5
        out3 = m30 * a0 + m31 * a1 + m32 * a2 + m33 * a3 + m34 * a4 + m35 * a5
        out4 = m40 * a0 + m41 * a1 + m42 * a2 + m43 * a3 + m44 * a4 + m45 * a5
        out5 = m50 * a0 + m51 * a1 + m52 * a2 + m53 * a3 + m54 * a4 + m55 * a5
        if cd is not None:
            out0 += cd[0]
            out1 += cd[1]
            out2 += cd[2]
        return out0, out1, out2, out3, out4, out5

    def fin_limits(self) -> dict[str, float]:
        """Fin-derived force/moment capacity at ``u_ref`` and ``fin_max`` (the basis of M_max, N_max)."""
        p = self.params
        s = p.u_ref ** 2 * p.fin_max
        return {'Y': abs(p.Yuu_dr) * s, 'Z': abs(p.Zuu_ds) * s, 'M': abs(p.Muu_ds) * s, 'N': abs(p.Nuu_dr) * s}
