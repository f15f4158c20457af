"""The paper's disturbances (section 3) and ocean currents, every part switchable and seeded.

Paper, section 3: "sinusoidal disturbances with 6-N amplitude and 0.13-Hz frequency, and constant
disturbances with 1-N amplitude [on] surge and sway motions as well as uniformly distributed random
signals with 8-N amplitude to surge, sway, and heave motions, and constant disturbance with 5-N
amplitude to heave motion".  Read here (``config/disturbances_paper.yaml``) as, in body-frame
generalised forces ``d = [dX, dY, dZ, dK, dM, dN]``:

* sinusoid ``6 sin(2 pi 0.13 t)`` N on surge and sway (phase 0, configurable per axis);
* constant ``+1`` N on surge and sway, ``+5`` N on heave (positive = forward, starboard, down);
* random: independent, uniform on ``[-8, 8]`` N on surge, sway and heave ("amplitude" = the
  half-range), sampled and held for ``hold_time`` (default: the simulation step), so that the
  signal keeps its meaning when ``dt`` changes.

The random value of hold interval ``k = floor(t / hold_time)`` is a pure function of
``(seed, k)`` (counter-based: block ``k // 1024`` is drawn from ``SeedSequence([seed, stream,
block])``), so a batch loop and a ROS lockstep loop that step the same times see bit-identical
values, in any order of evaluation.

Ocean current (hydrodynamics act on ``nu_r = nu - nu_c``, see :mod:`auv_sim.remus100`), NED:

* ``current_constant``: a constant NED velocity;
* ``current_gauss_markov``: uuv_simulator's first-order Gauss-Markov model of the current speed
  and its horizontal and vertical angles (``uuv_world_plugins/GaussMarkovProcess.cc``): each
  process starts at ``mean`` and updates every ``hold_time`` as ``x <- x - h mu (x - mean) +
  noise * w``, ``w`` uniform on ``[-0.5, 0.5]``, then clipped to ``[min, max]``.  (uuv_simulator
  writes ``(1 - h mu) x``, which reverts to 0 rather than to the mean; the two agree for
  ``mean = 0``.)  Velocity in NED: ``speed * [cos(va) cos(ha), cos(va) sin(ha), sin(va)]`` with
  ``ha`` the direction it flows to, clockwise from north, and ``va`` positive downwards.
  The current is held over each step (piecewise constant in NED).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from operator import add as _add
from pathlib import Path

import numpy as np

from auv_msgs_py.inputs import excerpt
from auv_msgs_py.yaml_files import load_yaml

__all__ = ['DisturbanceConfig', 'Disturbances', 'GaussMarkovProcessConfig', 'DisturbanceConfigError']

_BLOCK = 1024
_STREAM_RANDOM = 1
_STREAM_GM = 2


class DisturbanceConfigError(ValueError):
    """A disturbance file or mapping is invalid; the message names the key."""


def _vec(value, key: str, n: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise DisturbanceConfigError(f'disturbance config: {key} must be a list of {n} numbers, got {excerpt(value)}')
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise DisturbanceConfigError(f'disturbance config: {key}[{i}] must be a finite number, got {excerpt(x)}')
        out.append(float(x))
    return tuple(out)


def _num(value, key: str, minimum: float | None = None, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DisturbanceConfigError(f'disturbance config: {key} must be a finite number, got {excerpt(value)}')
    if minimum is not None and value < minimum:
        raise DisturbanceConfigError(f'disturbance config: {key} must be >= {minimum}, got {excerpt(value)}')
    return float(value)


def _section(d: Mapping, name: str, allowed: set[str]) -> dict:
    sec = d.get(name)
    if sec is None:
        return {}
    if not isinstance(sec, Mapping):
        raise DisturbanceConfigError(f'disturbance config: {name} must be a mapping, got {excerpt(sec)}')
    unknown = sorted(set(sec) - allowed)
    if unknown:
        raise DisturbanceConfigError(f'disturbance config: unknown key {name}.{unknown[0]}')
    return dict(sec)


def _enabled(sec: dict, key: str) -> bool:
    # A section that is present is on unless it says otherwise.
    val = sec.get('enabled', bool(sec))
    if not isinstance(val, bool):
        raise DisturbanceConfigError(f'disturbance config: {key}.enabled must be true or false, got {excerpt(val)}')
    return val


@dataclass(frozen=True)
class GaussMarkovProcessConfig:
    """uuv_simulator's ``GaussMarkovProcess`` parameters: ``mean, min, max, mu`` (1/s), ``noise``."""

    mean: float = 0.0
    min: float = 0.0
    max: float = 0.0
    mu: float = 0.0
    noise: float = 0.0

    @classmethod
    def from_dict(cls, d, key: str) -> GaussMarkovProcessConfig:
        if d is None:
            return cls()
        if not isinstance(d, Mapping):
            raise DisturbanceConfigError(f'disturbance config: {key} must be a mapping, got {excerpt(d)}')
        unknown = sorted(set(d) - {'mean', 'min', 'max', 'mu', 'noise'})
        if unknown:
            raise DisturbanceConfigError(f'disturbance config: unknown key {key}.{unknown[0]}')
        mean = _num(d.get('mean', 0.0), f'{key}.mean')
        lo = _num(d.get('min', mean), f'{key}.min')
        hi = _num(d.get('max', mean), f'{key}.max')
        if not lo <= mean <= hi:
            raise DisturbanceConfigError(f'disturbance config: {key} needs min <= mean <= max, got {lo}, {mean}, {hi}')
        return cls(mean=mean, min=lo, max=hi, mu=_num(d.get('mu', 0.0), f'{key}.mu', 0.0),
                   noise=_num(d.get('noise', 0.0), f'{key}.noise', 0.0))


@dataclass(frozen=True)
class DisturbanceConfig:
    """All disturbance parts; vectors are body-frame ``[X, Y, Z, K, M, N]`` in N and N m."""

    sinusoid_enabled: bool = False
    sinusoid_amplitude: tuple[float, ...] = (0.0,) * 6
    sinusoid_frequency_hz: float = 0.0
    sinusoid_phase_rad: tuple[float, ...] = (0.0,) * 6
    constant_enabled: bool = False
    constant_value: tuple[float, ...] = (0.0,) * 6
    random_enabled: bool = False
    random_amplitude: tuple[float, ...] = (0.0,) * 6
    random_hold_time: float | None = None
    current_constant_enabled: bool = False
    current_velocity_ned: tuple[float, ...] = (0.0,) * 3
    current_gm_enabled: bool = False
    current_gm_hold_time: float | None = None
    current_gm_speed: GaussMarkovProcessConfig = field(default_factory=GaussMarkovProcessConfig)
    current_gm_horizontal_angle: GaussMarkovProcessConfig = field(default_factory=GaussMarkovProcessConfig)
    current_gm_vertical_angle: GaussMarkovProcessConfig = field(default_factory=GaussMarkovProcessConfig)
    name: str = 'custom'

    @classmethod
    def preset(cls, name: str) -> DisturbanceConfig:
        """``'paper'`` (``config/disturbances_paper.yaml``) or ``'none'`` (everything off)."""
        if name == 'none':
            return cls(name='none')
        if name == 'paper':
            from auv_msgs_py.paths import config_file
            return cls.from_yaml(config_file('auv_sim', 'disturbances_paper.yaml'), name='paper')
        raise DisturbanceConfigError(f"disturbance preset must be 'paper' or 'none', got {excerpt(name)}")

    @classmethod
    def from_yaml(cls, path: str | Path, name: str | None = None) -> DisturbanceConfig:
        """Read a file whose top level is ``disturbances:`` (a scenario file) or the mapping itself."""
        path = Path(path)
        doc = load_yaml(path, 'disturbance file', DisturbanceConfigError)
        if isinstance(doc, Mapping) and 'disturbances' in doc:
            doc = doc['disturbances']
        try:
            return cls.from_dict(doc if doc is not None else {}, name=name or path.stem)
        except DisturbanceConfigError as exc:
            raise DisturbanceConfigError(f'{path}: {exc}') from None

    @classmethod
    def from_dict(cls, d: Mapping, name: str = 'custom') -> DisturbanceConfig:
        """Sections ``sinusoid, constant, random, current_constant, current_gauss_markov``; absent = off."""
        if not isinstance(d, Mapping):
            raise DisturbanceConfigError(f'disturbance config must be a mapping, got {excerpt(d)}')
        known = {'sinusoid', 'constant', 'random', 'current_constant', 'current_gauss_markov'}
        unknown = sorted(set(d) - known)
        if unknown:
            raise DisturbanceConfigError(f'disturbance config: unknown section {excerpt(unknown[0])} '
                                         f'(expected {sorted(known)})')
        s = _section(d, 'sinusoid', {'enabled', 'amplitude', 'frequency_hz', 'phase_rad'})
        c = _section(d, 'constant', {'enabled', 'value'})
        r = _section(d, 'random', {'enabled', 'amplitude', 'hold_time', 'distribution'})
        cc = _section(d, 'current_constant', {'enabled', 'velocity_ned'})
        gm = _section(d, 'current_gauss_markov', {'enabled', 'hold_time', 'speed', 'horizontal_angle',
                                                  'vertical_angle'})
        if r.get('distribution', 'uniform') != 'uniform':
            raise DisturbanceConfigError(f"disturbance config: random.distribution must be 'uniform', "
                                         f"got {excerpt(r['distribution'])}")
        hold = _num(r.get('hold_time'), 'random.hold_time', allow_none=True)
        if hold is not None and hold <= 0:
            raise DisturbanceConfigError(f'disturbance config: random.hold_time must be > 0, got {hold}')
        gm_hold = _num(gm.get('hold_time'), 'current_gauss_markov.hold_time', allow_none=True)
        if gm_hold is not None and gm_hold <= 0:
            raise DisturbanceConfigError(f'disturbance config: current_gauss_markov.hold_time must be > 0, '
                                         f'got {gm_hold}')
        return cls(
            sinusoid_enabled=_enabled(s, 'sinusoid'),
            sinusoid_amplitude=_vec(s.get('amplitude', [0.0] * 6), 'sinusoid.amplitude', 6),
            sinusoid_frequency_hz=_num(s.get('frequency_hz', 0.0), 'sinusoid.frequency_hz', 0.0),
            sinusoid_phase_rad=_vec(s.get('phase_rad', [0.0] * 6), 'sinusoid.phase_rad', 6),
            constant_enabled=_enabled(c, 'constant'),
            constant_value=_vec(c.get('value', [0.0] * 6), 'constant.value', 6),
            random_enabled=_enabled(r, 'random'),
            random_amplitude=tuple(_num(a, f'random.amplitude[{i}]', 0.0) for i, a in
                                   enumerate(_vec(r.get('amplitude', [0.0] * 6), 'random.amplitude', 6))),
            random_hold_time=hold,
            current_constant_enabled=_enabled(cc, 'current_constant'),
            current_velocity_ned=_vec(cc.get('velocity_ned', [0.0] * 3), 'current_constant.velocity_ned', 3),
            current_gm_enabled=_enabled(gm, 'current_gauss_markov'),
            current_gm_hold_time=gm_hold,
            current_gm_speed=GaussMarkovProcessConfig.from_dict(gm.get('speed'), 'current_gauss_markov.speed'),
            current_gm_horizontal_angle=GaussMarkovProcessConfig.from_dict(
                gm.get('horizontal_angle'), 'current_gauss_markov.horizontal_angle'),
            current_gm_vertical_angle=GaussMarkovProcessConfig.from_dict(
                gm.get('vertical_angle'), 'current_gauss_markov.vertical_angle'),
            name=name)

    @property
    def has_current(self) -> bool:
        return self.current_constant_enabled or self.current_gm_enabled

    @property
    def mean_force(self) -> tuple[float, ...]:
        """The expected value of the force ``d`` (6,): the constant part (the random part is zero-mean,
        the sinusoid too unless its frequency is 0, when it is the constant ``a sin(phase)``)."""
        out = list(self.constant_value) if self.constant_enabled else [0.0] * 6
        if self.sinusoid_enabled and self.sinusoid_frequency_hz == 0.0:
            out = [x + a * math.sin(ph) for x, a, ph in zip(out, self.sinusoid_amplitude, self.sinusoid_phase_rad)]
        return tuple(out)


def _block_uniform(seed: int, stream: int, block: int, width: int) -> np.ndarray:
    """Uniform [-1, 1) samples of one block: a pure function of (seed, stream, block)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, stream, block])))
    return rng.uniform(-1.0, 1.0, (_BLOCK, width))


class Disturbances:
    """Disturbance signals of a config for one seed (see the module docstring).

    ``force(t)`` -> ``d`` (6,) body frame, N and N m; ``smooth(t)`` -> the sinusoid + constant part
    (6,); ``random(t)`` -> the held random part (6,); ``current_ned(t)`` -> (3,) m/s;
    ``current(t, R)`` -> ``nu_c = [R^T v_c, 0, 0, 0]`` (6,).  ``t >= 0`` in seconds.
    """

    def __init__(self, config: DisturbanceConfig | None = None, seed: int = 0, dt: float = 0.01):
        if config is None:
            config = DisturbanceConfig.preset('none')
        if not isinstance(config, DisturbanceConfig):
            raise TypeError(f'config must be a DisturbanceConfig, got {type(config).__name__}')
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f'seed must be an integer >= 0, got {excerpt(seed)}')
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f'dt must be a positive number, got {excerpt(dt)}')
        self.config = c = config
        self.seed = int(seed)
        self.dt = float(dt)
        self.random_hold_time = c.random_hold_time if c.random_hold_time is not None else self.dt
        self.gm_hold_time = c.current_gm_hold_time if c.current_gm_hold_time is not None else self.dt
        self._omega = 2.0 * math.pi * c.sinusoid_frequency_hz
        self._sin = ([(i, c.sinusoid_amplitude[i], c.sinusoid_phase_rad[i]) for i in range(6)
                      if c.sinusoid_amplitude[i] != 0.0] if c.sinusoid_enabled else [])
        # The same sinusoids grouped by phase: axes that share one (the paper's surge and sway) share
        # one sin evaluation (the same value, so the same bits).
        groups: dict[float, list] = {}
        for i, a, ph in self._sin:
            groups.setdefault(ph, []).append((i, a))
        self._sin_groups = tuple((ph, tuple(axes)) for ph, axes in groups.items())
        self._const = tuple(c.constant_value) if c.constant_enabled else (0.0,) * 6
        self._amp = np.array(c.random_amplitude) if c.random_enabled else np.zeros(6)
        self._random_on = bool(c.random_enabled and np.any(self._amp > 0))
        self._blocks: dict[int, np.ndarray] = {}
        self.has_current = c.has_current
        self._vc_const = np.array(c.current_velocity_ned) if c.current_constant_enabled else np.zeros(3)
        self._gm_values: list[tuple[float, float, float]] = []   # (speed, ha, va) per hold interval
        self._gm_block = -1
        self._gm_noise = None

    # -- time to sample index -----------------------------------------------------------------------
    @staticmethod
    def _index(t: float, hold: float) -> int:
        if not t >= 0.0:
            raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
        # The 1e-9 guard keeps t = k * hold (accumulated in floating point) in interval k.
        return int(math.floor(t / hold + 1e-9))

    def sample_index(self, t: float) -> int:
        """Index ``k`` of the random hold interval containing ``t``."""
        return self._index(t, self.random_hold_time)

    # -- the force -------------------------------------------------------------------------------
    def smooth_tuple(self, t: float) -> list[float]:
        out = list(self._const)
        omega = self._omega
        for ph, axes in self._sin_groups:
            s = math.sin(omega * t + ph)
            for i, a in axes:
                out[i] += a * s
        return out

    def random_tuple(self, t: float) -> list[float]:
        if not self._random_on:
            return [0.0] * 6
        k = self.sample_index(t)
        b, j = divmod(k, _BLOCK)
        blk = self._blocks.get(b)
        if blk is None:
            blk = self._random_block(b)
        return list(blk[j])

    def _random_block(self, b: int) -> list:
        """Block ``b`` of the held random part (1024 rows of 6 floats), kept in a small cache."""
        if len(self._blocks) > 4:
            self._blocks.clear()
        blk = self._blocks[b] = (_block_uniform(self.seed, _STREAM_RANDOM, b, 6) * self._amp).tolist()
        return blk

    def force_tuple(self, t: float) -> list[float]:
        """:meth:`force` as 6 Python floats (the plant's inner loop)."""
        # smooth_tuple + random_tuple, inlined (the same operations: the plant calls this every step).
        s = list(self._const)
        omega = self._omega
        for ph, axes in self._sin_groups:
            sn = math.sin(omega * t + ph)
            for i, a in axes:
                s[i] += a * sn
        if not self._random_on:
            return s
        if not t >= 0.0:
            raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
        b, j = divmod(int(math.floor(t / self.random_hold_time + 1e-9)), _BLOCK)     # _index
        blk = self._blocks.get(b)
        if blk is None:
            blk = self._random_block(b)
        return list(map(_add, s, blk[j]))

    def smooth(self, t: float) -> np.ndarray:
        """Sinusoid + constant part at ``t`` (6,): the deterministic, smooth part of ``d``."""
        if not t >= 0.0:
            raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
        return np.array(self.smooth_tuple(t))

    def random(self, t: float) -> np.ndarray:
        """Held uniform random part at ``t`` (6,)."""
        return np.array(self.random_tuple(t))

    def force(self, t: float) -> np.ndarray:
        """Total disturbance ``d(t)`` (6,), body frame [N, N, N, N m, N m, N m]."""
        return np.array(self.force_tuple(t))

    # -- the current -------------------------------------------------------------------------------
    def _gm_extend(self, k: int) -> None:
        c = self.config
        procs = (c.current_gm_speed, c.current_gm_horizontal_angle, c.current_gm_vertical_angle)
        vals = self._gm_values
        if not vals:
            vals.append(tuple(p.mean for p in procs))
        h = self.gm_hold_time
        while len(vals) <= k:
            n = len(vals)                      # computing value n from value n - 1 with noise n - 1
            b, j = divmod(n - 1, _BLOCK)
            if b != self._gm_block:
                self._gm_noise = 0.5 * _block_uniform(self.seed, _STREAM_GM, b, 3)
                self._gm_block = b
            w = self._gm_noise[j]
            prev = vals[-1]
            nxt = []
            for i, p in enumerate(procs):
                x = prev[i] - h * p.mu * (prev[i] - p.mean) + p.noise * w[i]
                nxt.append(min(max(x, p.min), p.max))
            vals.append(tuple(nxt))

    def gauss_markov_state(self, t: float) -> tuple[float, float, float]:
        """(speed m/s, horizontal angle rad, vertical angle rad) of the Gauss-Markov current at ``t``."""
        k = self._index(t, self.gm_hold_time)
        self._gm_extend(k)
        return self._gm_values[k]

    def current_ned(self, t: float) -> np.ndarray:
        """Current velocity in NED at ``t`` (3,), m/s (constant + Gauss-Markov parts)."""
        if not t >= 0.0:
            raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
        v = self._vc_const.copy()
        if self.config.current_gm_enabled:
            s, ha, va = self.gauss_markov_state(t)
            v += s * np.array([math.cos(va) * math.cos(ha), math.cos(va) * math.sin(ha), math.sin(va)])
        return v

    def current(self, t: float, R) -> np.ndarray:
        """Body-frame current twist ``nu_c = [R^T v_c(t), 0, 0, 0]`` (6,) for attitude ``R`` (3, 3)."""
        R = np.asarray(R, dtype=float)
        if R.shape != (3, 3):
            raise ValueError(f'R must have shape (3, 3), got {R.shape}')
        return np.concatenate([R.T @ self.current_ned(t), np.zeros(3)])
