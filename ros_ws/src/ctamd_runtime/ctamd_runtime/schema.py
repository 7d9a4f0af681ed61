"""Declarative node parameters: one table per node, everything else generated from it.

A node lists its parameters once::

    from ctamd_runtime.schema import SHARED, ConfigError, Param, Schema

    def _check(cfg):                      # cross-field rules; cfg is the flat typed dict
        if cfg['window.end'] <= cfg['window.start']:
            raise ConfigError('window.end must exceed window.start')

    SCHEMA = Schema('driver', (
        SHARED,                           # model_file, model.*, control_rate_hz, use_sim_time
        Param('method', 'nelder_mead', 'trajectory kind', choices=('nelder_mead', 'baseline')),
        Param('gains.kp', 1.0, 'position gain', unit='1/s', lo=0.0, live=True),
        Param('valves', [''], "valve names ([''] = all)"),
        Param('window.start', 90.0, 'window start', unit='deg', lo=0.0, hi=720.0),
        Param('window.end', 270.0, 'window end', unit='deg', lo=0.0, hi=720.0),
    ), check=_check)

and from that one table come:

- ``SCHEMA.resolve(user)``: a nested (``{'gains': {'kp': 2}}``) or dotted
  (``{'gains.kp': 2}``) mapping overlaid on the defaults, validated, returned
  as a flat ``{dotted name: typed value}`` dict.  Unknown keys, wrong types,
  values out of range or not among the choices and failed cross-field checks
  raise :class:`ConfigError` with the key and the rule in one line.
- ``ctamd_runtime.run.declare_schema(node, SCHEMA)``: one ROS parameter per key
  with a ParameterDescriptor (type, description with unit, range, read-only);
  ``watch_schema(node, SCHEMA, apply)`` applies the ``live=True`` ones.
- ``SCHEMA.to_yaml(node_name)``: the node's params-file section with every
  default and a comment per key; ``SCHEMA.to_markdown()``: the README table.
  ``python -m ctamd_runtime.gen_params`` writes both for every node in
  :data:`ctamd_runtime.gen_params.NODES` and a test keeps them in sync.

In the node (rclpy only there)::

    cfg = declare_schema(self, SCHEMA)       # a bad value: ConfigError, run_node exits 2
    suite = load_suite(cfg['model_file'], model_overrides(cfg))   # the one model rule
    watch_schema(self, SCHEMA, self._apply)  # after declare_schema; _apply(name, value)

Other helpers: ``SCHEMA.resolve(user, base=cfg)`` re-validates a change
against a current config, ``SCHEMA.check_value(name, v)`` checks one value,
``SCHEMA.defaults()``, ``SCHEMA.live``, ``SCHEMA[name]`` (the Param);
:func:`flatten` / :func:`nest` convert dotted ↔ nested;
:func:`params_file_section` gives what a node gets from a parsed params file.

Types follow the default: bool, int, float, str, or a non-empty list of int,
float or str.  A float parameter accepts an integer value (converted) in a
Python mapping; a ROS params file must still write 20000.0 (rclpy types the
value first).  An int parameter rejects 2.5.  Ranges (``lo``/``hi``, inclusive) apply to numbers and
to each element of a numeric list.  ROS cannot type an empty list, so a string
list spells "empty" as ``['']``: the resolved value drops the '' entries.
A default of ``None`` (with ``type=``) is an optional parameter: unset unless
given, resolved to ``None`` (the model overrides in :data:`SHARED` use it).

``live=False`` (the default) means read-only in ROS: the node reads it once at
start-up.  Mark a parameter ``live=True`` only when the node really applies a
new value while running.

Plain Python (no rclpy), so cores and tests can use it without ROS.
"""
from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

SCALARS = (bool, int, float, str)
_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$')
_YAML_BOOL_WORDS = {'y', 'n', 'yes', 'no', 'on', 'off', 'true', 'false'}   # YAML 1.1 reads these keys as bools


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type, out of range or inconsistent."""


@dataclass(frozen=True)
class Param:
    """One parameter: dotted name, default (its type is the parameter's type), description.

    ``unit``: SI-style unit text shown in descriptions, YAML comments and the README;
    ``lo``/``hi``: inclusive numeric range; ``choices``: the allowed values;
    ``live``: the node applies changes while running (else read-only);
    ``type``: only for an optional parameter (``default=None``).
    """

    name: str
    default: object
    description: str
    unit: str = ''
    lo: float | None = None
    hi: float | None = None
    choices: tuple = ()
    live: bool = False
    type: type | None = None

    def __post_init__(self):
        if not _NAME.match(self.name):
            raise ValueError(f'parameter name {self.name!r}: dotted identifiers only')
        if _YAML_BOOL_WORDS & {part.lower() for part in self.name.split('.')}:
            raise ValueError(f'parameter name {self.name!r}: YAML reads y/n/yes/no/on/off/true/false as bools')
        d = self.default
        if d is None:
            if self.type not in SCALARS:
                raise TypeError(f'{self.name}: an optional parameter (default None) needs type= one of {SCALARS}')
        elif isinstance(d, list):
            if not d or type(d[0]) not in (int, float, str) or any(type(x) is not type(d[0]) for x in d):
                raise TypeError(f"{self.name}: a list default must be a non-empty list of one type "
                                f"(int, float or str; [''] for an empty string list), got {d!r}")
        elif type(d) not in SCALARS:
            raise TypeError(f'{self.name}: default {d!r} is not bool, int, float, str or a list')
        if self.type is not None and d is not None:
            raise TypeError(f'{self.name}: type= is only for default None (the type follows the default)')
        object.__setattr__(self, 'choices', tuple(self.choices))
        if self.lo is not None and self.hi is not None and self.lo > self.hi:
            raise ValueError(f'{self.name}: lo {self.lo} > hi {self.hi}')
        if (self.lo is not None or self.hi is not None) and self.scalar_type not in (int, float):
            raise TypeError(f'{self.name}: a range needs a numeric parameter')
        if d is not None:
            self.check(d)     # the default itself must pass its own rules

    # -- type ---------------------------------------------------------------
    @property
    def is_list(self) -> bool:
        return isinstance(self.default, list)

    @property
    def scalar_type(self) -> type:
        """bool, int, float or str: the type of the value, or of each list element."""
        if self.default is None:
            return self.type
        return type(self.default[0]) if self.is_list else type(self.default)

    @property
    def type_name(self) -> str:
        """'bool', 'int', 'float', 'str', or 'int[]', 'float[]', 'str[]'."""
        return self.scalar_type.__name__ + ('[]' if self.is_list else '')

    @property
    def optional(self) -> bool:
        return self.default is None

    @property
    def text(self) -> str:
        """The description with the unit, as ROS and the YAML comments show it."""
        return self.description + (f' [{self.unit}]' if self.unit else '')

    @property
    def rule(self) -> str:
        """The range or the choices in words ('' if neither)."""
        if self.choices:
            return 'one of ' + ', '.join(_show(c) for c in self.choices)
        if self.lo is not None and self.hi is not None:
            return f'{_show(self.lo)} … {_show(self.hi)}'
        if self.lo is not None:
            return f'≥ {_show(self.lo)}'
        if self.hi is not None:
            return f'≤ {_show(self.hi)}'
        return ''

    def fresh_default(self):
        """The default (a copy for lists), as given (the [''] spelling kept)."""
        return list(self.default) if self.is_list else self.default

    # -- validation ---------------------------------------------------------
    def check(self, v, where: str = ''):
        """``v`` converted to this parameter's type, or ConfigError naming the key and the rule."""
        where = where or self.name
        if v is None and self.optional:
            return None
        if self.is_list:
            if isinstance(v, (str, bytes, dict)) or not hasattr(v, '__iter__'):
                raise ConfigError(f'{where}: expected a list of {self.scalar_type.__name__}, got {v!r}')
            out = [self._scalar(x, where) for x in v]
            return [x for x in out if x != ''] if self.scalar_type is str else out
        return self._scalar(v, where)

    def _scalar(self, v, where):
        t = self.scalar_type
        if t is bool:
            if not isinstance(v, bool):
                raise ConfigError(f'{where}: expected true/false, got {v!r}')
        elif t is int:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or int(v) != v:
                raise ConfigError(f'{where}: expected an integer, got {v!r}')
            v = int(v)
        elif t is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f'{where}: expected a finite number, got {v!r}')
            v = float(v)
        elif not isinstance(v, str):
            raise ConfigError(f'{where}: expected a string, got {v!r}')
        if self.choices and v not in self.choices and not (self.is_list and v == ''):
            raise ConfigError(f'{where}: must be one of {self.choices}, got {v!r}')
        if self.lo is not None and v < self.lo:
            raise ConfigError(f'{where}: {v} is below the minimum {self.lo}')
        if self.hi is not None and v > self.hi:
            raise ConfigError(f'{where}: {v} is above the maximum {self.hi}')
        return v


class Schema:
    """A node's parameters: an ordered table of :class:`Param` (and included Schemas) plus checks.

    ``params`` may hold other Schemas (e.g. :data:`SHARED`): their parameters
    and their checks are included in place; a Param included twice (the same
    definition, e.g. ``SHARED['model_file']`` in a sub-schema) counts once.  ``check(cfg)`` gets the whole
    resolved flat dict and raises ConfigError for a cross-field rule.
    """

    def __init__(self, name: str, params: Iterable['Param | Schema'],
                 check: Callable[[dict], None] | None = None):
        self.name = name
        flat, checks = [], []
        for p in params:
            if isinstance(p, Schema):
                flat.extend(p.params)
                checks.extend(p.checks)
            elif isinstance(p, Param):
                flat.append(p)
            else:
                raise TypeError(f'schema {name}: {p!r} is neither a Param nor a Schema')
        if check is not None:
            checks.append(check)
        self.by_name: dict[str, Param] = {}
        for p in flat:
            if p.name in self.by_name and self.by_name[p.name] != p:
                raise ValueError(f'schema {name}: {p.name} declared twice, differently')
            self.by_name.setdefault(p.name, p)       # the same Param included twice counts once
        self.params: tuple[Param, ...] = tuple(self.by_name.values())
        self.checks: tuple[Callable[[dict], None], ...] = tuple(dict.fromkeys(checks))
        for p in self.params:   # a YAML key cannot be both a value and a section
            head = p.name.rsplit('.', 1)[0] if '.' in p.name else None
            while head:
                if head in self.by_name:
                    raise ValueError(f'schema {name}: {head} is a parameter and a section of {p.name}')
                head = head.rsplit('.', 1)[0] if '.' in head else None

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params)

    def __len__(self) -> int:
        return len(self.params)

    def __contains__(self, name) -> bool:
        return name in self.by_name

    def __getitem__(self, name: str) -> Param:
        return self.by_name[name]

    def __repr__(self) -> str:
        return f'Schema({self.name!r}, {len(self.params)} params)'

    @property
    def live(self) -> tuple[str, ...]:
        """Names of the parameters the node applies while running."""
        return tuple(p.name for p in self.params if p.live)

    # -- values ---------------------------------------------------------------
    def defaults(self) -> dict:
        """Flat {name: default} as written (lists copied, the [''] spelling kept)."""
        return {p.name: p.fresh_default() for p in self.params}

    def param(self, name: str) -> Param:
        """The Param called ``name``, or ConfigError suggesting the nearest names."""
        try:
            return self.by_name[name]
        except KeyError:
            near = difflib.get_close_matches(name, self.by_name, n=3)
            hint = f'; did you mean {", ".join(near)}?' if near else f'; known: {sorted(self.by_name)}'
            raise ConfigError(f'{self.name} config: unknown key {name!r}{hint}') from None

    def check_value(self, name: str, value):
        """One value validated and typed (ConfigError on an unknown key or a bad value)."""
        return self.param(name).check(value, f'{self.name} config {name}')

    def resolve(self, user: dict | None = None, base: dict | None = None) -> dict:
        """``base`` (default: the defaults) overlaid with ``user`` (nested or dotted), validated.

        Returns a flat {dotted name: typed value} dict with every parameter;
        the cross-field checks run on it.  ConfigError on any bad input.
        """
        merged = self.defaults() if base is None else {**self.defaults(), **flatten(base)}
        merged.update(flatten(user))
        cfg = {k: self.check_value(k, v) for k, v in merged.items()}
        self.check_all(cfg)
        return cfg

    def check_all(self, cfg: dict):
        """Run the cross-field checks (ConfigError prefixed with the schema name)."""
        for c in self.checks:
            try:
                c(cfg)
            except ConfigError as e:
                msg = str(e)
                raise ConfigError(msg if msg.startswith(f'{self.name} config') else
                                  f'{self.name} config: {msg}') from None

    # -- generated files --------------------------------------------------------
    def to_yaml(self, node_name: str | None = None, header: str = '') -> str:
        """The ROS params-file section ``node_name: ros__parameters:`` with every default and a
        comment per key.  A section of only optional parameters (``model``) becomes one comment
        line: they have no default to write."""
        node_name = node_name or self.name
        lines = [f'# {ln}'.rstrip() for ln in header.splitlines()]
        lines += [f'{node_name}:', '  ros__parameters:']
        rows = []                                   # (indent, text, comment)
        opened: list[str] = []
        skipped = set()
        for p in self.params:
            parts = p.name.split('.')
            if p.optional and len(parts) > 1:
                sect = parts[0]
                members = [q for q in self.params if q.name.startswith(sect + '.')]
                if all(q.optional for q in members):
                    if sect not in skipped:
                        skipped.add(sect)
                        rows.append((0, f'# {sect}.*: {len(members)} optional keys, unset by default '
                                        '(listed in the README table)', ''))
                    continue
            common = 0
            while common < min(len(opened), len(parts) - 1) and opened[common] == parts[common]:
                common += 1
            opened = opened[:common]
            for depth in range(common, len(parts) - 1):
                rows.append((depth, f'{parts[depth]}:', ''))
                opened.append(parts[depth])
            leaf = f'# {parts[-1]}: (unset)' if p.optional else f'{parts[-1]}: {_yaml_value(p.default)}'
            rows.append((len(parts) - 1, leaf, _comment(p)))
        width = min(max(4 + 2 * d + len(t) for d, t, c in rows if c) + 2, 44)
        for d, text, comment in rows:
            s = ' ' * (4 + 2 * d) + text
            lines.append((s.ljust(width) if len(s) < width - 1 else s + '  ') + f'# {comment}' if comment else s)
        return '\n'.join(lines) + '\n'

    def to_markdown(self, exclude: 'Schema | None' = None) -> str:
        """The README table: name, type, default, unit, range/choices, live or read-only, description.

        ``exclude``: leave out the parameters of that schema (e.g. :data:`SHARED`, documented once).
        """
        out = ['| name | type | default | unit | range / choices | set at run time | description |',
               '|---|---|---|---|---|---|---|']
        for p in self.params:
            if exclude is not None and exclude.by_name.get(p.name) == p:
                continue
            default = 'unset' if p.optional else f'`{_yaml_value(p.default)}`'
            cells = [f'`{p.name}`', p.type_name, default, p.unit, p.rule,
                     'live' if p.live else 'read-only', p.description]
            out.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
        return '\n'.join(out) + '\n'


def flatten(d: dict | None, prefix: str = '') -> dict:
    """{'a': {'b': 1}} → {'a.b': 1}; dotted keys pass through."""
    out = {}
    for k, v in (d or {}).items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def nest(flat: dict) -> dict:
    """{'a.b': 1} → {'a': {'b': 1}} (the inverse of :func:`flatten`)."""
    out: dict = {}
    for k, v in flat.items():
        *heads, leaf = k.split('.')
        d = out
        for h in heads:
            d = d.setdefault(h, {})
        d[leaf] = v
    return out


def params_file_section(doc: dict, *node_names: str) -> dict:
    """The flat parameters a node gets from a parsed ROS params file: ``/**`` overlaid with the
    sections named ``node_names`` (with or without a leading '/'), in that order."""
    merged = {}
    for sect in ['/**'] + [p + nm.lstrip('/') for nm in node_names for p in ('', '/')]:
        merged.update(flatten(((doc or {}).get(sect) or {}).get('ros__parameters') or {}))
    return merged


def _show(v) -> str:
    return repr(v) if isinstance(v, str) else _yaml_value(v)


def _yaml_value(v) -> str:
    """A value as YAML that both PyYAML and rcl read back with the same type."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        s = repr(v)
        if 'e' in s and '.' not in s.split('e')[0]:
            m, e = s.split('e')
            s = f'{m}.0e{e}'        # PyYAML reads 5e-05 as a string, 5.0e-05 as a float
        return s
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"
    if isinstance(v, list):
        return '[' + ', '.join(_yaml_value(x) for x in v) + ']'
    raise TypeError(f'no YAML form for {v!r}')


def _comment(p: Param) -> str:
    bits = [p.text]
    if p.rule:
        bits.append(f'({p.rule})')
    if p.optional:
        bits.append(f'({p.type_name}, unset by default)')
    if p.live:
        bits.append('(live)')
    return ' '.join(bits)


# -- the suite-wide /** keys --------------------------------------------------------------------
# The engine model the nodes share: `model_file` names a ctamd_model YAML (or a ROS params file
# whose /** section holds `model`), and `model.<section>.<key>` overrides one value of it.  The
# overrides are optional (unset = the model file's value); ctamd_model validates the physics.
_MODEL_KEYS = (
    ('actuator.J', float, 'rotor inertia', 'kg·m²'),
    ('actuator.m', float, 'valve mass', 'kg'),
    ('actuator.r', float, 'excenter arm radius', 'm'),
    ('actuator.poles', int, 'magnetic poles', ''),
    ('actuator.Kt', float, 'electrical torque constant', 'N·m/A'),
    ('actuator.Kc', float, 'cogging torque constant', 'N·m'),
    ('actuator.R', float, 'winding resistance', 'Ω'),
    ('actuator.L', float, 'winding inductance', 'H'),
    ('actuator.hump_e_deg', float, 'unstable cogging points bounding the stroke, ±', 'deg el'),
    ('actuator.stop_margin_e_deg', float, 'seat and open stop this far beyond the humps', 'deg el'),
    ('drive.bus_voltage', float, 'bus voltage', 'V'),
    ('drive.current_limit', float, 'peak current limit', 'A'),
    ('drive.topology', str, 'drive topology', ''),
    ('drive.current_sign', int, 'the current sign one-sign topologies carry', ''),
    ('drive.clamp_voltage', float, 'single-switch turn-off clamp', 'V'),
    ('limits.ref_rpm', float, 'reference engine speed of the time limit', 'rpm'),
    ('limits.t_5_95_at_ref', float, '5–95 % lift time allowed at ref_rpm (scales with 1/rpm)', 's'),
    ('limits.max_total_crank_deg', float, 'crank angle allowed for a whole transition', 'deg'),
    ('limits.landing_velocity_max', float, 'largest landing velocity', 'm/s'),
    ('limits.min_lift', float, 'smallest full lift', 'm'),
)
_MODEL_CHOICES = {'drive.topology': ('h_bridge', 'asymmetric_half_bridge', 'single_switch'),
                  'drive.current_sign': (1, -1)}

SHARED = Schema('shared', (
    Param('use_sim_time', False, 'follow /clock (the suite runs on simulated time; the engine YAML sets '
          'it in /**)'),
    Param('control_rate_hz', 20000.0, 'control (lock-step) rate of the suite', unit='Hz', lo=1.0, hi=1e6),
    Param('model_file', '', "engine model: a ctamd_model YAML or a ROS params file with a /** `model` "
          "section ('' = ctamd_model's config/actuator.yaml)"),
    *(Param(f'model.{k}', None, f'model override: {text}', unit=unit, type=t, choices=_MODEL_CHOICES.get(k, ()))
      for k, t, text, unit in _MODEL_KEYS),
))
"""The keys every node reads the same way, normally from the engine YAML's ``/**`` section."""

SHARED_ON_SIM_TIME = Schema('shared_on_sim_time', (
    Param('use_sim_time', True, 'follow /clock (true by default: this node runs in the suite\'s simulated '
          'time; false runs it on wall time)'),
    *(p for p in SHARED if p.name != 'use_sim_time'),
))
"""SHARED for the nodes that must follow /clock even when started on their own (driver, recorder,
speed_profile): with rclpy's wall-time default they would run their timers and stamps on wall time."""


def model_overrides(cfg: dict) -> dict:
    """The ``model.*`` values that were given, nested (``{'drive': {'bus_voltage': 36.0}}``):
    the ``overrides`` argument of ctamd_model's loader."""
    return nest({k[len('model.'):]: v for k, v in cfg.items() if k.startswith('model.') and v is not None})
