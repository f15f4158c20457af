"""Declared, described and validated node parameters (CONVENTIONS.md, "Parameters").

A node lists its parameters as :class:`ParamSpec` entries (type, description, range, choices,
array length, read-only).  The *defaults* live in the package's ``config/<node>.yaml`` in the
usual ``--params-file`` layout (``<node_name>: ros__parameters: {...}``), so that one file is the
single source of defaults for ``ros2 run``, the embedded mission and the tests.  Nested mappings
there are parameter namespaces, as rcl reads them: ``los: {lookahead: 1.5}`` is the parameter
``los.lookahead`` (:func:`flatten_parameters`, :func:`nest_parameters`).

:func:`declare_parameters` declares every spec with a ``ParameterDescriptor`` (description,
range, read-only) and installs one on-set callback that rejects a bad value with a reason that
names the parameter and the value.  The same check runs at start (an invalid ``--params-file``
value refuses to start the node with that reason) and on every later set (the node keeps
running with its previous value).  The callback never raises: the node's ``on_change`` may
refuse a change by raising (its message becomes the reason), and an unexpected exception is a
refusal that names it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from auv_msgs_py.inputs import excerpt
from auv_msgs_py.yaml_files import load_yaml

__all__ = ['ParamSpec', 'ParameterError', 'load_defaults', 'validate_value', 'declare_parameters',
           'flatten_parameters', 'nest_parameters']


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the parameter and the value."""


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter.

    ``kind`` is one of ``'double'``, ``'int'``, ``'bool'``, ``'string'``, ``'double_array'``,
    ``'string_array'``.  ``low``/``high`` bound numbers (and every element of a double array),
    inclusive (``low_open``: ``low`` itself is refused too).  ``length`` fixes an array's length.
    ``check`` is an extra validator returning an error message or ``None``.
    """

    name: str
    kind: str
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None
    read_only: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)
    low_open: bool = False


_KINDS = ('double', 'int', 'bool', 'string', 'double_array', 'string_array')


def flatten_parameters(values: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mappings as dotted parameter names (``{'los': {'lookahead': 1.5}}`` -> ``{'los.lookahead': 1.5}``)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten_parameters(value, name + '.'))
        else:
            out[name] = value
    return out


def nest_parameters(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted parameter names as nested mappings, the params-file layout (inverse of :func:`flatten_parameters`)."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        *spaces, leaf = str(name).split('.')
        level = out
        for space in spaces:
            level = level.setdefault(space, {})
            if not isinstance(level, dict):
                raise ParameterError(f'{name}: {excerpt(space)} is both a parameter and a namespace')
        level[leaf] = value
    return out


def load_defaults(path: str | Path, node_name: str) -> dict[str, Any]:
    """Read ``<node_name>.ros__parameters`` (or ``/**.ros__parameters``) from a params file, flattened
    (:func:`flatten_parameters`)."""
    path = Path(path)
    data = load_yaml(path, 'parameters file', ParameterError)
    if not isinstance(data, dict):
        raise ParameterError(f'{path}: expected a mapping of node names, got {type(data).__name__}')
    for key in (node_name, '/' + node_name, '/**', '**'):
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            return flatten_parameters(section['ros__parameters'])
    raise ParameterError(f'{path}: no "{node_name}: ros__parameters:" section')


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` normalised to the spec's kind, or raise :class:`ParameterError`."""
    name = spec.name
    if spec.kind not in _KINDS:
        raise ParameterError(f'{name}: unknown parameter kind {excerpt(spec.kind)}')
    if spec.kind == 'bool':
        if not isinstance(value, bool):
            raise ParameterError(f'{name}: expected true or false, got {excerpt(value)}')
        out: Any = value
    elif spec.kind == 'string':
        if not isinstance(value, str):
            raise ParameterError(f'{name}: expected a string, got {excerpt(value)}')
        out = value
    elif spec.kind in ('double', 'int'):
        if not _is_number(value) or (spec.kind == 'int' and not float(value).is_integer()):
            raise ParameterError(f'{name}: expected {"an integer" if spec.kind == "int" else "a number"}, '
                                 f'got {excerpt(value)}')
        if not math.isfinite(float(value)):
            raise ParameterError(f'{name}: must be finite, got {excerpt(value)}')
        out = int(value) if spec.kind == 'int' else float(value)
        _check_range(spec, out, name)
    else:
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) and not hasattr(value, 'tolist'):
            raise ParameterError(f'{name}: expected a list, got {excerpt(value)}')
        items = list(value.tolist() if hasattr(value, 'tolist') else value)
        if spec.length is not None and len(items) != spec.length:
            raise ParameterError(f'{name}: expected {spec.length} values, got {len(items)}: {excerpt(items)}')
        if spec.kind == 'string_array':
            if not all(isinstance(s, str) for s in items):
                raise ParameterError(f'{name}: expected a list of strings, got {excerpt(items)}')
            out = items
        else:
            for i, x in enumerate(items):
                if not _is_number(x) or not math.isfinite(float(x)):
                    raise ParameterError(f'{name}[{i}]: expected a finite number, got {excerpt(x)}')
                _check_range(spec, float(x), f'{name}[{i}]')
            out = [float(x) for x in items]
    if spec.choices is not None:
        bad = [v for v in (out if isinstance(out, list) else [out]) if v not in spec.choices]
        if bad:
            raise ParameterError(f'{name}: {excerpt(bad[0])} is not one of {", ".join(spec.choices)}')
    if spec.check is not None:
        msg = spec.check(out)
        if msg:
            raise ParameterError(f'{name}: {msg} (got {excerpt(out)})')
    return out


def _check_range(spec: ParamSpec, x: float, label: str) -> None:
    if spec.low is not None and spec.low_open and x <= spec.low:
        raise ParameterError(f'{label}: {excerpt(x)} must be above {excerpt(spec.low)}')
    if spec.low is not None and x < spec.low:
        raise ParameterError(f'{label}: {excerpt(x)} is below the minimum {excerpt(spec.low)}')
    if spec.high is not None and x > spec.high:
        raise ParameterError(f'{label}: {excerpt(x)} is above the maximum {excerpt(spec.high)}')


def _descriptor(spec: ParamSpec):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    types = {'double': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
             'bool': ParameterType.PARAMETER_BOOL, 'string': ParameterType.PARAMETER_STRING,
             'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
             'string_array': ParameterType.PARAMETER_STRING_ARRAY}
    constraints = []
    if spec.low is not None or spec.high is not None:
        constraints.append(f'range {"(" if spec.low_open else "["}{spec.low}, {spec.high}]')
    if spec.choices:
        constraints.append('one of ' + ', '.join(spec.choices))
    if spec.length:
        constraints.append(f'{spec.length} values')
    d = ParameterDescriptor(name=spec.name, type=types[spec.kind], description=spec.description,
                            additional_constraints='; '.join(constraints), read_only=spec.read_only)
    # rclpy enforces scalar ranges itself; array elements are checked in validate_value.
    if spec.kind == 'double' and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                     step=0.0)]
    elif spec.kind == 'int' and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
    return d


def declare_parameters(node, specs: Sequence[ParamSpec], defaults: Mapping[str, Any],
                       on_change: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` with ``defaults``; return the validated values by name.

    Raises :class:`ParameterError` if a default or a ``--params-file`` override is invalid (the
    node must not start).  Later sets are validated by the installed callback; accepted changes
    are passed to ``on_change`` (a dict of the changed names and their new values).
    """
    from rcl_interfaces.msg import SetParametersResult

    defaults = flatten_parameters(defaults)
    by_name = {s.name: s for s in specs}
    missing = [s.name for s in specs if s.name not in defaults]
    if missing:
        raise ParameterError(f'no default for parameter(s) {", ".join(missing)}')
    unknown = sorted(set(defaults) - set(by_name) - {'use_sim_time'})
    if unknown:
        raise ParameterError(f'unknown parameter(s) in defaults: {", ".join(unknown)}')

    def check_and_apply(params) -> str | None:
        changed = {}
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            changed[p.name] = validate_value(spec, p.value)
        if changed and on_change is not None and started:
            on_change(changed)
        return None

    def on_set(params) -> SetParametersResult:
        # Never raises: rclpy would pass the exception to the caller of set_parameters (or kill the
        # node's parameter service); a refusal with the reason keeps the node running as it was.
        try:
            check_and_apply(params)
        except ValueError as exc:             # ParameterError, or the node's own refusal
            return SetParametersResult(successful=False, reason=str(exc).splitlines()[0] if str(exc) else
                                       type(exc).__name__)
        except Exception as exc:  # noqa: BLE001 - any failure is a refusal, never a crash
            names = ', '.join(p.name for p in params)
            return SetParametersResult(successful=False,
                                       reason=f'{names}: refused, unexpected {type(exc).__name__}: {exc}')
        return SetParametersResult(successful=True)

    started = False
    node.add_on_set_parameters_callback(on_set)
    values = {}
    for spec in specs:
        default = validate_value(spec, defaults[spec.name])
        try:
            param = node.declare_parameter(spec.name, default, _descriptor(spec))
        except Exception as exc:  # rclpy raises InvalidParameterValueException and friends
            raise ParameterError(f'{spec.name}: rejected at start: {exc}') from None
        values[spec.name] = validate_value(spec, param.value)
    started = True
    return values
