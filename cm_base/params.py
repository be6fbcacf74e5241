"""One declarative parameter table per node (no ROS import here: the table is data).

Each node lists its parameters once, as ``Param`` entries of a ``ParameterTable``.
From the table come: the declaration with descriptors (ranges that
``ros2 param describe`` shows and ``ros2 param set`` enforces), the validation
with a reason, the ``--help`` text, the README's parameter tables
(``cm_sim params --write-readme``) and the launch files' defaults. Defaults are read
from the core's config dataclasses where a core has one, so they are written once.

``apply`` says when a value takes effect:

* ``live``: changeable at any time, applied at once (between two blocks/steps);
* ``configure``: changeable while the node is unconfigured (lifecycle), applied
  by the next ``configure``; refused with the reason otherwise;
* ``fixed``: read-only, set at start only (``--ros-args -p`` or ``--params-file``).

``guarded`` (the default) marks a value that decides what is detected or simulated
(thresholds, bands, baselines, faults, the run's settings): its changes are audited
(logged at WARN, old -> new, and counted in the status) and, with ``lock_detection``,
refused unless ``unlock_token`` comes in the same atomic set. Pacing and output rates
are not guarded. A ``command`` parameter (a bool) is a request, not a state: setting it
true runs it, and it always reads back false.
"""
import hashlib
import hmac
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

APPLY = ('live', 'configure', 'fixed')
ARRAY_TYPES = ('string_array', 'double_array')


class ParameterError(ValueError):
    """A parameter value (or combination) is impossible; the text says why."""


@dataclass(frozen=True)
class Param:
    """One parameter of a node: its default, description, unit, range and when it applies."""

    name: str
    default: object
    description: str
    unit: str = ''
    range: tuple[float, float] | None = None          # (low, high), inclusive, for numbers
    choices: tuple[str, ...] = ()          # allowed values of a string
    apply: str = 'configure'     # live | configure | fixed
    group: str = ''              # the node's setter that applies it (nodes with many setters)
    type: str = ''               # '' = from the default; 'string_array' / 'double_array'
    shown_default: str = ''      # text for a default computed at declaration (e.g. per planet)
    guarded: bool = True         # audited; locked by lock_detection (see the module text)
    command: bool = False        # a request: true runs it, never stored (reads back false)

    def __post_init__(self) -> None:
        """Check the declaration itself (programming errors, not user input)."""
        assert self.apply in APPLY, self.apply
        assert self.type in ('',) + ARRAY_TYPES, self.type
        assert not self.command or (self.default is False and self.apply == 'live'), self.name

    @property
    def kind(self) -> str:
        """ROS type name: from ``type`` if set, else from the default's Python type."""
        if self.type:
            return self.type
        for t, name in ((bool, 'bool'), (int, 'integer'), (float, 'double'), (str, 'string')):
            if isinstance(self.default, t):
                return name
        if isinstance(self.default, (list, tuple)):
            return 'string_array' if self.default and isinstance(self.default[0], str) \
                else 'double_array'
        raise TypeError(f'{self.name}: no type for default {self.default!r}')

    @property
    def live(self) -> bool:
        """Whether a change applies at once."""
        return self.apply == 'live'

    def default_text(self) -> str:
        """Return the default as the tables and ``--help`` show it."""
        if self.shown_default:
            return self.shown_default
        if self.default is None:
            return '(unset)'
        if isinstance(self.default, bool):
            return 'true' if self.default else 'false'
        if isinstance(self.default, str):
            return repr(self.default)
        if isinstance(self.default, (list, tuple)):
            return '[' + ', '.join(str(v) for v in self.default) + ']'
        return _num(self.default)

    def range_text(self) -> str:
        """Return the range (``lo .. hi``) or the choices as text; '' for neither."""
        if self.range is not None:
            lo, hi = self.range
            return f'{_num(lo)} .. {_num(hi)}'
        if self.choices:
            return ' | '.join(self.choices)
        return ''

    def check(self, value: object) -> None:
        """Raise ParameterError if ``value`` is outside the range or the choices."""
        if self.range is not None and value is not None and not isinstance(value, bool):
            lo, hi = self.range
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                raise ParameterError(f'{self.name} = {value!r} outside [{lo:g}, {hi:g}]'
                                     + (f' {self.unit}' if self.unit else ''))
        if self.choices and value not in self.choices:
            raise ParameterError(f'{self.name} = {value!r}: one of {", ".join(self.choices)}')


# every lifecycle node's first parameter
AUTOSTART = Param('autostart', True, 'configure and activate at start (a plain ros2 run streams '
                  'at once); false = stay unconfigured for a lifecycle manager', apply='fixed',
                  guarded=False)

# every lifecycle node's lock (README "Locking a deployment"): fixed at start, so neither a
# lifecycle cleanup nor a parameter call can lift it
LOCK_DETECTION = Param('lock_detection', False, 'refuse changes of guarded parameters (and '
                       'baseline resets) unless unlock_token comes in the same '
                       'set_parameters_atomically call', apply='fixed', guarded=False)
LOCK_TOKEN_SHA256 = Param('lock_token_sha256', '', "SHA-256 (hex) of the unlock secret; '' = "
                          'no unlocking: a locked node keeps its settings', apply='fixed',
                          guarded=False)
UNLOCK_TOKEN = Param('unlock_token', '', 'the unlock secret, given together with a locked '
                     'change; never stored (reads back empty)', apply='live', guarded=False)
LOCK_PARAMS = [LOCK_DETECTION, LOCK_TOKEN_SHA256, UNLOCK_TOKEN]


def token_matches(token: str, sha256_hex: str) -> bool:
    """Tell whether ``token`` is the secret whose SHA-256 hex digest is ``sha256_hex``.

    Compared in constant time; an empty digest matches nothing.
    """
    if not sha256_hex or not token:
        return False
    digest = hashlib.sha256(token.encode()).hexdigest()
    return hmac.compare_digest(digest, sha256_hex.strip().lower())


def check_lock(values: Mapping[str, Any]) -> None:
    """Apply the lock parameters' own rule: a digest is 64 hex digits (ParameterError)."""
    digest = values.get('lock_token_sha256', '')
    if digest and not (len(digest) == 64
                       and all(c in '0123456789abcdef' for c in digest.lower())):
        raise ParameterError('lock_token_sha256 must be 64 hex digits (sha256sum of the secret)')


def _num(v: object) -> str:
    """Show a number as a table shows it: ints as they are, floats with their point (short)."""
    if isinstance(v, bool) or not isinstance(v, float):
        return str(v)
    text = repr(v)
    return text if len(text) <= 8 else f'{v:g}'


def dataclass_defaults(cls: type) -> dict[str, Any]:
    """Return {field: default} of a dataclass: how a table reads its defaults from the core."""
    return {f.name: f.default for f in fields(cls)}


@dataclass
class ParameterTable:
    """The parameters of one node (``node``: its executable), in declaration order.

    ``check(values)`` raises ParameterError for combinations no single range catches
    (e.g. warn below error); it runs on every change and at configure. ``config(values)``
    maps the values onto the node's typed configuration (a frozen dataclass of the
    core, whose construction validates it: ValueError naming the field).
    """

    node: str
    params: list[Param]
    check: Callable[[Mapping[str, Any]], None] | None = None
    summary: str = ''
    config: Callable[[Mapping[str, Any]], Any] | None = None
    _by_name: dict[str, Param] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Index the parameters by name (each name once)."""
        self._by_name = {p.name: p for p in self.params}
        assert len(self._by_name) == len(self.params), f'{self.node}: a name twice'

    def __iter__(self) -> Iterator[Param]:
        """Iterate over the parameters in declaration order."""
        return iter(self.params)

    def __contains__(self, name: object) -> bool:
        """Tell whether the node has a parameter ``name``."""
        return name in self._by_name

    def __getitem__(self, name: str) -> Param:
        """Return the parameter ``name`` (KeyError if there is none)."""
        return self._by_name[name]

    @property
    def lockable(self) -> bool:
        """Whether this node has the lock parameters."""
        return 'lock_detection' in self._by_name

    def names(self, apply: str | None = None) -> list[str]:
        """Return the names, in order, of every parameter or of those with this ``apply``."""
        return [p.name for p in self.params if apply is None or p.apply == apply]

    def defaults(self) -> dict[str, Any]:
        """Return {name: default} of every parameter."""
        return {p.name: p.default for p in self.params}

    def typed(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """Return ``values`` with whole numbers given for double parameters made floats.

        A YAML or command-line ``hop_s=2`` is an integer, which ROS refuses for a double.
        """
        out = dict(values)
        for name, v in values.items():
            kind = self[name].kind if name in self else None
            if kind == 'double' and isinstance(v, int) and not isinstance(v, bool):
                out[name] = float(v)
            elif kind == 'double_array' and isinstance(v, (list, tuple)):
                out[name] = [float(x) if isinstance(x, int) and not isinstance(x, bool) else x
                             for x in v]
        return out

    def validate(self, values: Mapping[str, Any]) -> None:
        """Check every value and the combinations; ParameterError with the reason."""
        for p in self.params:
            if p.name in values:
                p.check(values[p.name])
        check_lock(values)
        if self.check is not None:
            self.check(values)

    # -- text -----------------------------------------------------------------
    def help_text(self) -> str:
        """Return the parameter list of the executable's ``--help``."""
        lines = [f'Parameters of {self.node} (* = live: ros2 param set applies it at once;',
                 '+ = applied at configure: settable while unconfigured; others read-only;',
                 'all settable at start: --ros-args -p name:=value or --params-file FILE):']
        for p in self.params:
            mark = {'live': '*', 'configure': '+', 'fixed': ''}[p.apply]
            rng = f'  [{p.range_text()}]' if p.range_text() else ''
            unit = f' {p.unit}' if p.unit else ''
            lines.append(f'  {p.name}{mark} = {p.default_text()}{unit}{rng}\n      {p.description}')
        return '\n'.join(lines)

    def markdown(self) -> str:
        """Return a Markdown table of the parameters (the README's, generated)."""
        rows = [f'#### `{self.node}`', '']
        if self.summary:
            rows += [self.summary, '']
        rows += ['| parameter | type | default | unit | range / choices | applied | description |',
                 '| --- | --- | --- | --- | --- | --- | --- |']
        for p in self.params:
            text = p.description.replace('|', '\\|')
            rows.append(f'| `{p.name}` | {p.kind} | {p.default_text()} | {p.unit} | '
                        f'{p.range_text().replace("|", "/")} | {p.apply} | {text} |')
        return '\n'.join(rows)

    def launch_default(self, name: str) -> str:
        """Return the default as a launch argument's text (YAML, as launch_ros parses it)."""
        p = self[name]
        if isinstance(p.default, bool):
            return 'true' if p.default else 'false'
        if isinstance(p.default, str):
            return p.default
        return repr(p.default)
