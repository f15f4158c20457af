"""Monte-Carlo campaigns: a base scenario, axes swept or sampled, one closed-loop run per row.

A campaign file (YAML, top-level key ``campaign``) names a base scenario (``scenarios.py``) and the
axes to vary.  Axes under ``grid`` are crossed (every combination); axes under ``sample`` are drawn
``samples`` times from a seeded generator, and every draw is crossed with the whole grid (so the
variants of a grid meet the same random conditions: paired comparisons)::

    campaign:
      name: robustness
      description: ...
      scenario: paper                  # base scenario: a name or a file (relative: to this file)
      duration: 100.0                  # [s], optional: the scenario's otherwise
      samples: 200                     # draws of the `sample` axes (also without any: seeds 0..N-1)
      seed: 0                          # generator seed of the sampled axes
      success_threshold_m: 0.3         # a run succeeds when its mean hold error over the last 60 s <= this
      grid:
        variant: [full, no-observer]
      sample:
        disturbance_scale: {uniform: [0.5, 2.0]}
        model_scale: {uniform: [0.8, 1.2]}
        goal.xyz: {uniform: [[-20, 20], [-20, 20], [0, 10]]}

The axes (:data:`AXES`): ``seed`` (the disturbance seed), ``variant`` (``run_config.VARIANTS``),
``actuation``, ``disturbance_scale`` (every disturbance *force* amplitude times this: the sinusoid,
the constant and the random part; currents are left as they are), ``model_scale`` and
``model_seed`` (the controller's model mismatch, ``scenarios.py``'s ``model``), ``goal.xyz`` and
``goal.rpy_deg`` (3 numbers each), and ``controller.<setting>`` for any controller setting
(``auv_controller/settings.py`` names: ``controller.K0``, ``controller.k3``,
``controller.los.lookahead``, ...).  Without a ``seed`` axis, draw ``j`` of the sampled axes has
seed ``j`` (and without sampling every row has the scenario's seed).

Values: a grid axis is a list, ``{range: [start, stop]}`` / ``{range: [start, stop, step]}``
(integers, stop excluded) or ``{linspace: [a, b, n]}``; a sampled axis is ``{uniform: [lo, hi]}``
(``goal.*``: three ``[lo, hi]`` pairs, a box), ``{loguniform: [lo, hi]}``, ``{integers: [lo, hi]}``
(hi excluded) or ``{choice: [v, ...]}``.  Draw ``j`` of axis ``a`` comes from its own generator,
``SeedSequence([seed, crc32(a), j])``: any row can be computed alone, and adding an axis leaves the
values of the others as they were.

Row ``i`` (``i = j * G + k`` for draw ``j`` and grid combination ``k`` of ``G``, the first grid axis
varying slowest) carries its whole input: ``run``, ``scenario``, ``variant``, ``seed``, ``actuation``,
``duration``, ``disturbance_scale``, ``model_scale``, ``model_seed``, the goal and every swept
controller setting.  :meth:`Campaign.scenario_of` turns it into the :class:`~.scenarios.Scenario` that
``auv-mission --batch --scenario FILE --variant V`` runs: the same numbers, bit for bit
(``tests/test_campaign.py``).  Runs that share the start, the goal, the actuation and the planner
settings (with the variant's) share one plan (:meth:`Campaign.plan_key`).

Every bad value is a :class:`CampaignError` naming the file, the field and the value.  What a row gives
back (its result row, one run on the scalar path, the plan of a row) is in ``campaign_results``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from auv_msgs_py.inputs import excerpt
from auv_msgs_py.yaml_files import load_yaml

from .run_config import VARIANTS, controller_config
from .scenario_fields import ScenarioError, ScenarioPose
from .scenarios import Scenario, load_scenario

__all__ = ['Campaign', 'CampaignError', 'load_campaign', 'campaign_from_dict', 'AXES', 'scaled_disturbances']

FORMAT_VERSION = 1
_TOP_KEYS = ('name', 'description', 'scenario', 'duration', 'samples', 'seed', 'success_threshold_m', 'grid', 'sample',
             'worst')
AXES = ('seed', 'variant', 'actuation', 'disturbance_scale', 'model_scale', 'model_seed', 'goal.xyz', 'goal.rpy_deg')
_VECTOR_AXES = ('goal.xyz', 'goal.rpy_deg')
_MAX_ROWS = 10_000_000
_MAX_SEED = 2 ** 63 - 1


class CampaignError(ScenarioError):
    """A campaign file or value is invalid; the message names the file, the field and the value."""


# -- values -----------------------------------------------------------------------------------------------

def _is_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def _is_int(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int)


def _plain(v):
    """numpy scalars and arrays as plain Python (the row goes into YAML, JSON and Parquet)."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def _check_axis_value(axis: str, v, where: str, variants) -> object:
    """One value of an axis, validated as far as it can be without the scenario (returned plain)."""
    v = _plain(v)
    if axis in ('seed', 'model_seed'):
        if axis == 'model_seed' and v is None:
            return None
        if not _is_int(v) or not 0 <= v <= _MAX_SEED:
            raise CampaignError(f'{where}: {axis} must be an integer >= 0{" or null" if axis == "model_seed" else ""}, '
                                f'got {excerpt(v)}')
        return v
    if axis == 'variant':
        if v not in variants:
            raise CampaignError(f'{where}: unknown variant {excerpt(v)}; expected one of {", ".join(variants)}')
        return v
    if axis == 'actuation':
        if v not in ('underactuated', 'full'):
            raise CampaignError(f"{where}: actuation must be 'underactuated' or 'full', got {excerpt(v)}")
        return v
    if axis == 'disturbance_scale':
        if not _is_number(v) or v < 0:
            raise CampaignError(f'{where}: disturbance_scale must be a number >= 0, got {excerpt(v)}')
        return float(v)
    if axis == 'model_scale':
        if not _is_number(v) or v <= 0:
            raise CampaignError(f'{where}: model_scale must be a number > 0, got {excerpt(v)}')
        return float(v)
    if axis in _VECTOR_AXES:
        if not isinstance(v, list) or len(v) != 3 or not all(_is_number(x) for x in v):
            raise CampaignError(f'{where}: {axis} must be a list of 3 finite numbers, got {excerpt(v)}')
        return [float(x) for x in v]
    # controller.<setting>: checked against the controller's own validation by Campaign._check_controller
    if isinstance(v, float) and not math.isfinite(v):
        raise CampaignError(f'{where}: {axis} must be finite, got {excerpt(v)}')
    if isinstance(v, list) and not all(_is_number(x) for x in v):
        raise CampaignError(f'{where}: {axis} must be a number, a list of finite numbers, a string or a boolean, '
                            f'got {excerpt(v)}')
    if not (_is_number(v) or isinstance(v, (str, bool, list))):
        raise CampaignError(f'{where}: {axis} must be a number, a list of numbers, a string or a boolean, '
                            f'got {excerpt(v)}')
    return float(v) if _is_number(v) and not isinstance(v, int) else v


def _grid_values(axis: str, spec, where: str, variants) -> list:
    """The values of a grid axis: a list, ``{range: [...]}`` or ``{linspace: [a, b, n]}``."""
    if isinstance(spec, dict):
        if len(spec) != 1 or next(iter(spec)) not in ('range', 'linspace'):
            raise CampaignError(f'{where}: a grid axis is a list of values, {{range: [start, stop]}} or '
                                f'{{linspace: [a, b, n]}}, got {excerpt(spec)}')
        kind, args = next(iter(spec.items()))
        if kind == 'range':
            if (not isinstance(args, list) or len(args) not in (2, 3) or not all(_is_int(a) for a in args)
                    or (len(args) == 3 and args[2] == 0)):
                raise CampaignError(f'{where}: range must be [start, stop] or [start, stop, step] of integers '
                                    f'(step != 0), got {excerpt(args)}')
            if len(range(*args)) > _MAX_ROWS:          # before the list is made: a typo must not fill the memory
                raise CampaignError(f'{where}: range {excerpt(args)} has {len(range(*args))} values, '
                                    f'more than {_MAX_ROWS}')
            values = list(range(*args))
        else:
            if (not isinstance(args, list) or len(args) != 3 or not all(_is_number(a) for a in args[:2])
                    or not _is_int(args[2]) or args[2] < 1):
                raise CampaignError(f'{where}: linspace must be [a, b, n] with n an integer >= 1, got {excerpt(args)}')
            if args[2] > _MAX_ROWS:
                raise CampaignError(f'{where}: linspace {excerpt(args)} has {args[2]} values, more than {_MAX_ROWS}')
            values = np.linspace(float(args[0]), float(args[1]), args[2]).tolist()
    elif isinstance(spec, list):
        values = spec
    else:
        raise CampaignError(f'{where}: a grid axis is a list of values, {{range: [...]}} or {{linspace: [...]}}, '
                            f'got {excerpt(spec)}')
    if not values:
        raise CampaignError(f'{where}: no values (an empty axis would make an empty campaign)')
    return [_check_axis_value(axis, v, f'{where}[{i}]', variants) for i, v in enumerate(values)]


_DISTRIBUTIONS = ('uniform', 'loguniform', 'integers', 'choice')


@dataclass(frozen=True)
class _Sampled:
    """A sampled axis: ``kind`` (one of :data:`_DISTRIBUTIONS`) and its arguments."""

    axis: str
    kind: str
    args: tuple

    def draw(self, campaign_seed: int, j: int):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
            [campaign_seed, zlib.crc32(self.axis.encode()), j])))
        if self.kind == 'uniform':
            if self.axis in _VECTOR_AXES:
                return [float(rng.uniform(lo, hi)) for lo, hi in self.args]
            return float(rng.uniform(*self.args))
        if self.kind == 'loguniform':
            lo, hi = self.args
            return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        if self.kind == 'integers':
            return int(rng.integers(*self.args))
        return _plain(self.args[int(rng.integers(len(self.args)))])

    def to_spec(self):
        return {self.kind: [list(a) if isinstance(a, tuple) else a for a in self.args]}


def _sampled(axis: str, spec, where: str, variants) -> _Sampled:
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in _DISTRIBUTIONS:
        raise CampaignError(f'{where}: a sampled axis is one of {{uniform: [lo, hi]}}, {{loguniform: [lo, hi]}}, '
                            f'{{integers: [lo, hi]}}, {{choice: [...]}}; got {excerpt(spec)}')
    kind, args = next(iter(spec.items()))
    if kind == 'choice':
        if not isinstance(args, list) or not args:
            raise CampaignError(f'{where}: choice needs a non-empty list of values, got {excerpt(args)}')
        return _Sampled(axis, kind, tuple(_check_axis_value(axis, v, f'{where}.choice[{i}]', variants)
                                          for i, v in enumerate(args)))
    if axis in _VECTOR_AXES:
        if kind != 'uniform':
            raise CampaignError(f'{where}: {axis} is sampled from a box, {{uniform: [[lo, hi], [lo, hi], [lo, hi]]}} '
                                f'(or {{choice: [...]}}), got {excerpt(spec)}')
        if (not isinstance(args, list) or len(args) != 3
                or not all(isinstance(p, list) and len(p) == 2 and all(_is_number(x) for x in p) and p[0] <= p[1]
                           for p in args)):
            raise CampaignError(f'{where}: uniform box must be three [lo, hi] pairs of numbers with lo <= hi, '
                                f'got {excerpt(args)}')
        return _Sampled(axis, kind, tuple((float(p[0]), float(p[1])) for p in args))
    if not isinstance(args, list) or len(args) != 2:
        raise CampaignError(f'{where}: {kind} needs [lo, hi], got {excerpt(args)}')
    if kind == 'integers':
        if not all(_is_int(a) for a in args) or args[0] >= args[1]:
            raise CampaignError(f'{where}: integers needs [lo, hi] integers with lo < hi (hi excluded), '
                                f'got {excerpt(args)}')
        _check_axis_value(axis, args[0], f'{where}.integers[0]', variants)
        _check_axis_value(axis, args[1] - 1, f'{where}.integers[1]', variants)
        return _Sampled(axis, kind, (args[0], args[1]))
    if axis in ('seed', 'model_seed', 'variant', 'actuation'):
        raise CampaignError(f'{where}: {axis} takes integers or choice, not {kind}')
    if not all(_is_number(a) for a in args) or args[0] > args[1]:
        raise CampaignError(f'{where}: {kind} needs [lo, hi] numbers with lo <= hi, got {excerpt(args)}')
    if kind == 'loguniform' and args[0] <= 0:
        raise CampaignError(f'{where}: loguniform needs lo > 0, got {excerpt(args)}')
    lo = _check_axis_value(axis, args[0], f'{where}.{kind}[0]', variants)
    hi = _check_axis_value(axis, args[1], f'{where}.{kind}[1]', variants)
    return _Sampled(axis, kind, (float(lo), float(hi)))


def scaled_disturbances(disturbances, scale: float):
    """A scenario's ``disturbances`` with every force amplitude times ``scale`` (a mapping in
    ``auv_sim.disturbances`` format; ``scale == 1`` returns it unchanged, ``'none'`` stays ``'none'``)."""
    if scale == 1.0 or disturbances == 'none':
        return disturbances
    d = copy.deepcopy(disturbances if isinstance(disturbances, dict) else _preset_mapping(disturbances))
    for section, key in (('sinusoid', 'amplitude'), ('constant', 'value'), ('random', 'amplitude')):
        sec = d.get(section)
        if isinstance(sec, dict) and isinstance(sec.get(key), list):
            sec[key] = [float(a) * scale for a in sec[key]]
    return d


_PRESETS: dict = {}


def _preset_mapping(name: str) -> dict:
    """The mapping of a disturbance preset file (``auv_sim/config/disturbances_<name>.yaml``), read once."""
    if name not in _PRESETS:
        from auv_msgs_py.paths import config_file
        doc = load_yaml(config_file('auv_sim', f'disturbances_{name}.yaml'), 'disturbance file', CampaignError)
        _PRESETS[name] = doc['disturbances']
    return _PRESETS[name]


def _merge_controller(base: dict, extra: dict) -> dict:
    """Two controller override mappings (``as_config_overrides`` form), ``extra`` winning, laws merged."""
    out = {k: (copy.deepcopy(v) if k == 'guidance_params' else v) for k, v in base.items()}
    for k, v in extra.items():
        if k == 'guidance_params':
            gp = out.setdefault('guidance_params', {})
            for law, params in v.items():
                gp.setdefault(law, {}).update(params)
        else:
            out[k] = v
    return out


# -- the campaign -----------------------------------------------------------------------------------------

class Campaign:
    """A validated campaign (module docstring).  ``rows()`` yields every row, ``row(i)`` one;
    ``scenario_of(row)`` the scenario it runs; ``plan_key(row)`` what its plan depends on."""

    def __init__(self, spec: dict, base: Scenario, base_ref: str, source: str, grid: dict, sampled: dict,
                 samples: int, seed: int, duration: float, threshold: float, worst: int):
        self.spec = spec
        self.base = base
        self.base_ref = base_ref
        self.source = source
        self.name = spec['name']
        self.description = spec.get('description', '')
        self.grid = grid                        # axis -> list of values (in file order)
        self.sampled = sampled                  # axis -> _Sampled
        self.samples = samples
        self.seed = seed
        self.duration = duration
        self.success_threshold_m = threshold
        self.worst = worst
        self.variants = tuple(VARIANTS)
        self._grid_axes = list(grid)
        self._radix = [len(grid[a]) for a in self._grid_axes]
        self.grid_size = int(np.prod(self._radix)) if self._radix else 1
        self.n_rows = self.samples * self.grid_size
        self._mean_force = None                 # the base scenario's expected disturbance (plan_key), on demand
        self.controller_axes = sorted(a for a in itertools.chain(grid, sampled) if a.startswith('controller.'))

    # -- identity ------------------------------------------------------------------------------------
    def definition(self) -> dict:
        """What the rows depend on (name and description excluded), as plain JSON."""
        return {'format': FORMAT_VERSION, 'scenario': self.base.to_dict(), 'duration': self.duration,
                'samples': self.samples, 'seed': self.seed, 'grid': self.grid,
                'sample': {a: s.to_spec() for a, s in self.sampled.items()}}

    @property
    def fingerprint(self) -> str:
        """sha256 of :meth:`definition`: a results folder belongs to exactly one campaign definition."""
        text = json.dumps(self.definition(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # -- rows ----------------------------------------------------------------------------------------
    def row(self, i: int) -> dict:
        """Row ``i`` (0 <= i < n_rows) with its full inputs (module docstring)."""
        if not 0 <= i < self.n_rows:
            raise IndexError(f'campaign {self.name}: run {i} out of range (0..{self.n_rows - 1})')
        j, k = divmod(i, self.grid_size)
        values = {}
        for axis, radix in zip(reversed(self._grid_axes), reversed(self._radix)):
            k, r = divmod(k, radix)
            values[axis] = self.grid[axis][r]
        for axis, s in self.sampled.items():
            values[axis] = s.draw(self.seed, j)
        b = self.base
        if 'seed' in values:
            seed = values['seed']
        else:
            seed = j if (self.sampled or self.samples > 1) else b.seed
        row = {'run': i, 'scenario': b.name, 'variant': values.get('variant', 'full'), 'seed': int(seed),
               'actuation': values.get('actuation', b.actuation), 'duration': self.duration,
               'disturbance_scale': float(values.get('disturbance_scale', 1.0)),
               'model_scale': float(values.get('model_scale', b.model_scale)),
               'model_seed': values.get('model_seed', b.model_seed),
               'goal_xyz': [float(x) for x in values.get('goal.xyz', b.goal.xyz)],
               'goal_rpy_deg': [float(x) for x in values.get('goal.rpy_deg', b.goal.rpy_deg)],
               'controller': {a[len('controller.'):]: values[a] for a in self.controller_axes}}
        return row

    def rows(self, start: int = 0):
        """Every row from ``start`` on, one at a time (nothing is held: a campaign may have millions)."""
        for i in range(start, self.n_rows):
            yield self.row(i)

    # -- what a row runs -----------------------------------------------------------------------------
    def scenario_of(self, row: dict) -> Scenario:
        """The :class:`Scenario` of a row (name kept: the base scenario's), validated.

        Validation reads the controller's, vehicle's and disturbances' files (~40 ms): it runs once per
        distinct row up to the seed (memoised, bounded), the seed is checked and set alone."""
        seed = row['seed']
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f'{self.source}: run {row.get("run")}: seed must be an integer >= 0, '
                                f'got {excerpt(seed)}')
        key = json.dumps([row[k] for k in ('duration', 'actuation', 'model_scale', 'model_seed', 'goal_xyz',
                                           'goal_rpy_deg', 'disturbance_scale', 'controller')],
                         sort_keys=True, default=repr)
        memo = self.__dict__.setdefault('_scenarios', {})
        sc = memo.get(key)
        if sc is None:
            if len(memo) >= 64:
                memo.pop(next(iter(memo)))
            sc = memo[key] = self._validated_scenario(row)
        # fresh mappings per row, as the unmemoised path gives (nothing downstream can alter the memo)
        return replace(sc, seed=seed, controller=copy.deepcopy(sc.controller), planner=copy.deepcopy(sc.planner),
                       disturbances=copy.deepcopy(sc.disturbances))

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop('_scenarios', None)          # a memo: not shipped to the workers
        return state

    def _validated_scenario(self, row: dict) -> Scenario:
        from auv_controller.settings import as_config_overrides
        b = self.base
        changes = {'seed': row['seed'], 'duration': row['duration'], 'actuation': row['actuation'],
                   'model_scale': row['model_scale'], 'model_seed': row['model_seed']}
        if list(row['goal_xyz']) != list(b.goal.xyz) or list(row['goal_rpy_deg']) != list(b.goal.rpy_deg):
            changes['goal'] = ScenarioPose(tuple(row['goal_xyz']), tuple(row['goal_rpy_deg']))
        if row['disturbance_scale'] != 1.0:
            changes['disturbances'] = scaled_disturbances(b.disturbances, row['disturbance_scale'])
        if row['controller']:
            extra = as_config_overrides(row['controller'], f'{self.source}: controller axes')
            changes['controller'] = _merge_controller(b.controller, extra)
        return b.with_changes(**changes)

    def plan_key(self, row: dict) -> str:
        """What the row's plan depends on beyond the campaign's constants (start, planner settings,
        vehicle): the goal, the actuation, the variant's planner settings and the steady disturbance the
        dynamic stage plans for (``planner.steady_disturbance: expected`` follows the row's disturbance scale)."""
        pl = VARIANTS[row['variant']]['planner']
        steady = None
        if pl.get('stage', self.base.planner['stage']) == 'dynamic':
            steady = pl.get('steady_disturbance', self.base.planner['steady_disturbance'])
            if steady == 'expected' and self._base_mean_force().any():
                steady = ['expected', row['disturbance_scale']]     # scaled_disturbances scales the mean with it
        return json.dumps([row['goal_xyz'], row['goal_rpy_deg'], row['actuation'], pl, steady], sort_keys=True)

    def _base_mean_force(self):
        if self._mean_force is None:
            self._mean_force = np.asarray(self.base.disturbance_config().mean_force, dtype=float)
        return self._mean_force

    def varies_only_by_seed(self, row: dict) -> bool:
        """True when the row's scenario is the base scenario up to seed, duration and variant (then
        ``auv-mission --batch --scenario <base>`` with ``--seed/--duration/--variant`` reproduces it)."""
        b = self.base
        return (row['actuation'] == b.actuation and row['disturbance_scale'] == 1.0
                and row['model_scale'] == b.model_scale and row['model_seed'] == b.model_seed
                and list(row['goal_xyz']) == list(b.goal.xyz) and list(row['goal_rpy_deg']) == list(b.goal.rpy_deg)
                and not row['controller'])

    def command_of(self, row: dict, scenario_file: str | None = None) -> str:
        """The ``auv-mission --batch`` command that reproduces the row (``scenario_file``: where the
        row's scenario was written, needed unless :meth:`varies_only_by_seed`)."""
        ref = self.base_ref if scenario_file is None else scenario_file
        if scenario_file is None and not self.varies_only_by_seed(row):
            raise ValueError(f'run {row["run"]} changes more than the seed: write its scenario file first')
        return (f'auv-mission --batch --scenario {_shell_quote(ref)} --variant {row["variant"]} --seed {row["seed"]} '
                f'--duration {row["duration"]:g} --json')

    def scenario_yaml(self, row: dict) -> str:
        """The row's scenario as a scenario file (what ``auv-mission --batch --scenario FILE`` reads)."""
        import yaml
        sc = self.scenario_of(row)
        d = sc.to_dict()
        d['description'] = (f'run {row["run"]} of campaign {self.name} ({self.source}): variant {row["variant"]}, '
                            f'seed {row["seed"]}')
        head = (f'# Run {row["run"]} of campaign {self.name!r} ({self.source}).\n'
                f'# Reproduce: auv-mission --batch --scenario THIS_FILE --variant {row["variant"]} --json\n')
        return head + yaml.safe_dump({'scenario': d}, sort_keys=False, default_flow_style=None, width=120)

    # -- validation against the scenario and the controller -----------------------------------------
    def _check_rows(self) -> None:
        """Every grid value and every sampled bound applied to the base scenario (the controller's own
        checks included): a bad value is an error now, not a failed row per run."""
        from auv_controller.settings import settings_from_config
        probe = self.row(0)
        for axis in itertools.chain(self.grid, self.sampled):
            where = f'{self.source}: {"grid" if axis in self.grid else "sample"}.{axis}'
            if axis in self.grid:
                values = self.grid[axis]
                if axis in ('seed', 'model_seed') and len(values) > 2:
                    # each value is checked already (an integer >= 0) and no setting depends on it: the
                    # extremes stand for the rest (a 100,000-seed grid would take minutes value by value)
                    ints = [v for v in values if v is not None]
                    values = [min(ints), max(ints)] + ([None] if None in values else [])
            else:
                s = self.sampled[axis]
                if s.kind == 'choice':
                    values = list(s.args)
                elif s.kind == 'integers':
                    values = [s.args[0], s.args[1] - 1]
                elif axis in _VECTOR_AXES:
                    values = [[p[0] for p in s.args], [p[1] for p in s.args]]
                else:
                    values = list(s.args)
            for v in values:
                row = dict(probe, controller=dict(probe['controller']))
                key = {'goal.xyz': 'goal_xyz', 'goal.rpy_deg': 'goal_rpy_deg'}.get(axis, axis)
                if axis.startswith('controller.'):
                    row['controller'][axis[len('controller.'):]] = v
                else:
                    row[key] = v
                try:
                    sc = self.scenario_of(row)
                    variants = self.grid.get('variant') or (self.sampled['variant'].args if 'variant' in self.sampled
                                                            else (row['variant'],))
                    for var in variants:
                        settings_from_config(controller_config(sc, var), 'controller')   # the typed ranges
                except (ScenarioError, ValueError) as exc:
                    msg = str(exc).splitlines()[0]
                    raise CampaignError(f'{where}: value {excerpt(v)}: {msg}') from None


def _shell_quote(s: str) -> str:
    import shlex
    return shlex.quote(str(s))


def campaign_from_dict(d, source: str = 'campaign', base_dir: Path | None = None) -> Campaign:
    """Validate a campaign mapping (the content under the file's ``campaign:`` key)."""
    variants = tuple(VARIANTS)
    if not isinstance(d, dict):
        raise CampaignError(f'{source}: a campaign must be a mapping, got {type(d).__name__}')
    unknown = [k for k in d if k not in _TOP_KEYS]
    if unknown:
        raise CampaignError(f'{source}: unknown campaign key {excerpt(unknown[0])} (expected {", ".join(_TOP_KEYS)})')
    name = d.get('name')
    if not isinstance(name, str) or not name or any(c in name for c in '/\\\n'):
        raise CampaignError(f'{source}: name must be a non-empty string without slashes, got {excerpt(name)}')
    ref = d.get('scenario')
    if not isinstance(ref, str) or not ref:
        raise CampaignError(f'{source}: scenario must name a base scenario (a name or a file), got {excerpt(ref)}')
    base_ref = ref
    if base_dir is not None and not Path(ref).is_absolute() and (base_dir / ref).is_file():
        base_ref = str((base_dir / ref).resolve())
    elif Path(ref).is_file():
        base_ref = str(Path(ref).resolve())
    try:
        base = load_scenario(base_ref)
    except ScenarioError as exc:
        raise CampaignError(f'{source}: scenario: {str(exc).splitlines()[0]}') from None
    duration = d.get('duration', base.duration)
    if not _is_number(duration) or duration <= 0:
        raise CampaignError(f'{source}: duration must be a positive number of seconds, got {excerpt(duration)}')
    seed = d.get('seed', 0)
    if not _is_int(seed) or not 0 <= seed <= _MAX_SEED:
        raise CampaignError(f'{source}: seed must be an integer >= 0, got {excerpt(seed)}')
    threshold = d.get('success_threshold_m', 0.3)
    if not _is_number(threshold) or threshold <= 0:
        raise CampaignError(f'{source}: success_threshold_m must be a number > 0, got {excerpt(threshold)}')
    worst = d.get('worst', 10)
    if not _is_int(worst) or worst < 0:
        raise CampaignError(f'{source}: worst must be an integer >= 0 (runs listed in the summary), '
                            f'got {excerpt(worst)}')
    grid_spec = d.get('grid') or {}
    sample_spec = d.get('sample') or {}
    for key, spec in (('grid', grid_spec), ('sample', sample_spec)):
        if not isinstance(spec, dict):
            raise CampaignError(f'{source}: {key} must be a mapping of axes, got {excerpt(spec)}')
        for axis in spec:
            if not isinstance(axis, str) or not (axis in AXES or (axis.startswith('controller.')
                                                                   and len(axis) > len('controller.'))):
                raise CampaignError(f'{source}: {key}: unknown axis {excerpt(axis)} (expected {", ".join(AXES)} or '
                                    f'controller.<setting>)')
            if axis == 'controller.dt':
                raise CampaignError(f'{source}: {key}: controller.dt is the scenario\'s control_dt, not an axis')
    both = sorted(set(grid_spec) & set(sample_spec))
    if both:
        raise CampaignError(f'{source}: axis {excerpt(both[0])} is both in grid and in sample')
    grid = {a: _grid_values(a, s, f'{source}: grid.{a}', variants) for a, s in grid_spec.items()}
    sampled = {a: _sampled(a, s, f'{source}: sample.{a}', variants) for a, s in sample_spec.items()}
    samples = d.get('samples', 1)
    if not _is_int(samples) or samples < 1:
        raise CampaignError(f'{source}: samples must be an integer >= 1, got {excerpt(samples)}')
    if samples > 1 and not sampled and 'seed' in grid:
        raise CampaignError(f'{source}: samples = {samples} with no sampled axis and a seed grid repeats every run '
                            f'{samples} times; drop samples or sample an axis')
    for axis, values in grid.items():
        if axis.startswith('controller.'):
            kinds = {('list' if isinstance(v, list) else 'str' if isinstance(v, str) else
                      'bool' if isinstance(v, bool) else 'number') for v in values}
            if len(kinds) > 1:
                raise CampaignError(f'{source}: grid.{axis}: values must all be numbers, all lists, all strings or all '
                                    f'booleans (one column type), got {excerpt(values)}')
    spec = dict(d)
    c = Campaign(spec, base, base_ref, source, grid, sampled, samples, seed, float(duration), float(threshold), worst)
    if c.n_rows > _MAX_ROWS:
        raise CampaignError(f'{source}: {c.n_rows} runs (samples {samples} x grid {c.grid_size}) is more than '
                            f'{_MAX_ROWS}')
    c._check_rows()
    return c


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (module docstring)."""
    path = Path(path)
    doc = load_yaml(path, 'campaign file', CampaignError)
    if not isinstance(doc, dict) or 'campaign' not in doc:
        raise CampaignError(f'{path}: missing top-level key "campaign"')
    return campaign_from_dict(doc['campaign'], source=str(path), base_dir=path.resolve().parent)
