"""One validation layer for every config dataclass of prism-rl (plain Python, no torch).

Every config (``SimConfig``, the trainers' configs, ``EvaluateConfig``, ...) validates itself the
same way, as a whole, before anything is built or written:

1. **types**, read from the dataclass annotations (:meth:`Checker.types`): ``int`` fields take
   integers (an integral float such as Hydra's ``2e8`` becomes an int), ``float`` fields take finite
   numbers (NaN and infinities are refused everywhere), ``bool`` fields take ``true``/``false`` only,
   ``tuple[float, float]`` fields take a list of exactly two finite numbers, ``X | None`` takes null;
2. **ranges, choices, ordered pairs and cross-field rules**, written in each config's ``validate``
   with the :class:`Checker` helpers.

All problems of one phase are reported together in one :class:`ConfigError`; each line names the
field (with its dotted path, e.g. ``env.dt``), the value given and what is allowed.

Examples:
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Demo:
    ...     lr: float = 1e-3
    ...     steps: int = 10
    ...     span: tuple[float, float] = (0.0, 1.0)
    ...     def validate(self):
    ...         c = Checker(self, prefix="demo.")
    ...         c.types()
    ...         c.positive("lr", "steps")
    ...         c.ordered("span", lo=0.0)
    ...         c.done()
    >>> Demo(lr="abc").validate()
    Traceback (most recent call last):
    ...
    prism_rl.validation.ConfigError: demo.lr='abc' must be a finite number
    >>> Demo(span=[3, 1], steps=0).validate()
    Traceback (most recent call last):
    ...
    prism_rl.validation.ConfigError: 2 bad config values:
      demo.steps=0 must be an integer > 0
      demo.span=(3.0, 1.0) must be a pair (min, max) with min >= 0 and min <= max
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "ConfigError",
    "MissingFilesError",
    "MachineError",
    "UnknownFieldError",
    "Checker",
    "check_name",
    "coerce",
    "normalize",
    "from_mapping",
    "unknown_fields",
    "schema",
    "register_schema",
]


class ConfigError(ValueError):
    """Bad config values. ``problems`` holds one line per value, each starting with the field's name.

    A ``ValueError``, so callers that caught ``ValueError`` keep working.
    """

    def __init__(self, problems: str | Sequence[str]):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        if len(self.problems) == 1:
            text = self.problems[0]
        else:
            text = f"{len(self.problems)} bad config values:\n" + "\n".join(f"  {p}" for p in self.problems)
        super().__init__(text)

    def prefixed(self, prefix: str) -> "ConfigError":
        """The same error with every field name under ``prefix`` (``dt`` -> ``env.dt``)."""
        return type(self)([prefix + p for p in self.problems])


class MissingFilesError(ConfigError, FileNotFoundError):
    """Config values that name files missing on this machine, and nothing else wrong.

    Also a ``FileNotFoundError``: the pre-flight of a launcher that runs its jobs on other machines
    leaves such a config to the job, which checks the files where they are read.
    """


class UnknownFieldError(ConfigError, TypeError):
    """A config key that is not a field (also a ``TypeError``, like an unexpected keyword argument)."""


def unknown_fields(cls, values: Mapping[str, Any], prefix: str, what: str = "field") -> None:
    """Raise :class:`UnknownFieldError` if ``values`` has keys that are not fields of ``cls``.

    The message lists the unknown keys, the close matches and every known field.
    """
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(known), key=str)
    if unknown:
        import difflib

        close = list(dict.fromkeys(m for u in unknown for m in difflib.get_close_matches(str(u), known, n=2)))
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        where = prefix.rstrip(".") or cls.__name__
        raise UnknownFieldError(f"{where}: unknown {what}(s) {unknown}{hint}; known {what}s: {', '.join(known)}")


def from_mapping(cls, values: Mapping[str, Any] | None, prefix: str = "", what: str = "field"):
    """``cls(**values)`` after refusing unknown keys (:func:`unknown_fields`)."""
    values = dict(values or {})
    unknown_fields(cls, values, prefix, what)
    return cls(**values)


# ================================================================================= types
class _Bad(Exception):
    """Internal: a value does not fit its annotation (the text says what is allowed)."""


def _describe(tp) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is bool:
        return "true or false"
    if tp is int:
        return "an integer"
    if tp is float:
        return "a finite number"
    if tp is str:
        return "a string"
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        text = " or ".join(_describe(a) for a in inner)
        return f"null or {text}" if type(None) in args else text
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        if len(set(args)) == 1:
            return f"a list of {len(args)} {_plural(args[0])}"
        return f"a list [{', '.join(_describe(a) for a in args)}]"
    if tp in (dict, Mapping) or origin in (dict, Mapping):
        return "a mapping"
    if tp is list or origin is list:
        return "a list"
    return getattr(tp, "__name__", str(tp))


def _plural(tp) -> str:
    return {int: "integers", float: "finite numbers", str: "strings", bool: "booleans"}.get(tp, _describe(tp))


def _is_bool(value: Any) -> bool:
    """``bool`` or numpy's ``bool_`` (neither is a number here)."""
    return isinstance(value, bool) or type(value).__name__ == "bool_"


def coerce(value: Any, tp: Any) -> Any:
    """``value`` converted to annotation ``tp`` (see the module docstring), or ``_Bad``.

    Unknown annotations (classes, ``Any``) pass the value through unchanged.
    """
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any or tp is object:
        return value
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _Bad(f"must be {_describe(tp)}")
    if tp is int:  # Python and numpy integers alike, and integral floats (Hydra's 2e8, numpy's 90.0)
        if _is_bool(value):
            raise _Bad("must be an integer")
        if isinstance(value, numbers.Integral):
            return int(value)
        if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
            return int(value)
        raise _Bad("must be an integer")
    if tp is float:
        if _is_bool(value) or not isinstance(value, numbers.Real):
            raise _Bad("must be a finite number")
        if not math.isfinite(value):
            raise _Bad("must be finite")
        return float(value)
    if tp is str:
        if isinstance(value, str):
            return value
        if isinstance(value, int) and not isinstance(value, bool):
            return str(value)
        raise _Bad("must be a string")
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        for a in inner:
            try:
                return coerce(value, a)
            except _Bad:
                continue
        raise _Bad(f"must be {_describe(tp)}")
    if origin is tuple:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
            raise _Bad(f"must be {_describe(tp)}")
        items = list(value)
        if len(args) == 2 and args[1] is Ellipsis:
            kinds = [args[0]] * len(items)
        else:
            if len(items) != len(args):
                raise _Bad(f"must be {_describe(tp)}")
            kinds = list(args)
        try:
            return tuple(coerce(v, k) for v, k in zip(items, kinds))
        except _Bad:
            raise _Bad(f"must be {_describe(tp)}") from None
    if tp in (dict, Mapping) or origin in (dict, Mapping):
        if isinstance(value, Mapping):
            return dict(value)
        raise _Bad("must be a mapping")
    if tp is list or origin is list:
        if isinstance(value, (list, tuple)):
            return list(value)
        raise _Bad("must be a list")
    return value


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls) -> dict[str, Any]:
    if cls not in _HINTS:
        try:
            _HINTS[cls] = typing.get_type_hints(cls)
        except Exception:  # an annotation that cannot be resolved at run time: no type check for it
            _HINTS[cls] = {}
    return _HINTS[cls]


# =============================================================================== checker
def _fmt_bound(v) -> str:
    """A bound in a message: ``0.0`` -> ``0``, ``1e-06`` -> ``1e-06``, strings quoted."""
    if isinstance(v, str):
        return repr(v)
    return f"{v:g}" if isinstance(v, float) else f"{v}"


class Checker:
    """Collects the problems of one config object; :meth:`done` raises them as one :class:`ConfigError`.

    Args:
        obj: the dataclass instance to check (the type phase writes converted values back to it).
        prefix: dotted path of ``obj`` in the user's config (``"env."``, ``"ppo."``), used in messages.
    """

    def __init__(self, obj: Any, prefix: str = ""):
        self.obj = obj
        self.prefix = prefix
        self.problems: list[str] = []
        self._bad: set[str] = set()
        self._missing: set[str] = set()  # the problems that are a file missing on this machine

    # ------------------------------------------------------------------ basics
    def value(self, name: str) -> Any:
        return getattr(self.obj, name)

    def fail(self, name: str, allowed: str, value: Any = dataclasses.MISSING) -> None:
        """Record ``<prefix><name>=<value> <allowed>`` (once per field)."""
        if name in self._bad:
            return
        self._bad.add(name)
        value = self.value(name) if value is dataclasses.MISSING else value
        sep = "" if allowed[:1] in (":", ",", ";") else " "
        self.problems.append(f"{self.prefix}{name}={value!r}{sep}{allowed}")

    def require(self, cond: bool, name: str, allowed: str) -> bool:
        """``fail(name, allowed)`` unless ``cond`` (skipped when ``name`` already failed)."""
        if name in self._bad:
            return False
        if not cond:
            self.fail(name, allowed)
        return bool(cond)

    def missing_file(self, name: str, value: Any = dataclasses.MISSING) -> None:
        """Record ``<prefix><name>=<value>: no such file``, a problem of this machine's files (see
        :class:`MissingFilesError`)."""
        before = len(self.problems)
        self.fail(name, ": no such file", value)
        self._missing.update(self.problems[before:])

    def note(self, problem: str, missing_file: bool = False) -> None:
        """Record a problem written in full (``<field>=<value> ...``); ``missing_file``: it is a file
        missing on this machine (see :class:`MissingFilesError`)."""
        self.problems.append(problem)
        if missing_file:
            self._missing.add(problem)

    def add(self, error: ConfigError, prefix: str = "") -> None:
        """Take over the problems of a nested config's error (their names get ``prefix``)."""
        taken = [self.prefix + prefix + p for p in error.problems]
        self.problems.extend(taken)
        if isinstance(error, MissingFilesError):
            self._missing.update(taken)

    def nested(self, name: str) -> None:
        """Validate the dataclass in field ``name`` (its ``validate(prefix=...)``), collecting its problems."""
        sub = self.value(name)
        try:
            sub.validate(prefix=f"{self.prefix}{name}.")
        except ConfigError as err:
            self.problems.extend(err.problems)
            if isinstance(err, MissingFilesError):
                self._missing.update(err.problems)
            self._bad.add(name)

    def ok(self, *names: str) -> bool:
        """No problem recorded yet for any of ``names``."""
        return not any(n in self._bad for n in names)

    def done(self) -> None:
        """Raise every recorded problem at once."""
        if self.problems:
            missing = all(p in self._missing for p in self.problems)
            raise (MissingFilesError if missing else ConfigError)(self.problems)

    # ------------------------------------------------------------------- types
    def types(self, skip: Iterable[str] = (), write: bool = True) -> "Checker":
        """Check every field against its annotation; raises at once on any problem, so the range
        rules that follow always see well-typed values.

        ``write=True`` also stores the converted values (an integral float becomes an int, a list a
        tuple): the construction-time use. ``write=False`` checks without touching the object
        (a config's ``validate`` that must not change what it checks: :func:`normalize` converted
        the values when the object was built)."""
        skip = set(skip)
        hints = _hints(type(self.obj))
        for f in dataclasses.fields(self.obj):
            if f.name in skip or f.name not in hints:
                continue
            try:
                value = coerce(getattr(self.obj, f.name), hints[f.name])
            except _Bad as bad:
                self.fail(f.name, str(bad))
            else:
                if write:
                    setattr(self.obj, f.name, value)
        self.done()
        return self

    # ------------------------------------------------------------------- rules
    @staticmethod
    def _kind(v) -> str:
        return "an integer " if isinstance(v, int) and not isinstance(v, bool) else ""

    def positive(self, *names: str) -> None:
        for n in names:
            v = self.value(n)
            self.require(v > 0, n, f"must be {self._kind(v)}> 0")

    def nonnegative(self, *names: str) -> None:
        for n in names:
            v = self.value(n)
            self.require(v >= 0, n, f"must be {self._kind(v)}>= 0")

    def at_least(self, name: str, lo: float) -> None:
        v = self.value(name)
        self.require(v >= lo, name, f"must be {self._kind(v)}>= {_fmt_bound(lo)}")

    def in_range(self, name: str, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False) -> None:
        v = self.value(name)
        ok = (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
        self.require(ok, name, f"must be in {'(' if lo_open else '['}{_fmt_bound(lo)}, {_fmt_bound(hi)}"
                               f"{')' if hi_open else ']'}")

    def one_of(self, name: str, choices: Sequence[Any]) -> None:
        self.require(self.value(name) in choices, name,
                     f"unknown; allowed: {', '.join(_fmt_bound(c) if not isinstance(c, str) else c for c in choices)}")

    def ordered(self, name: str, *, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, strict: bool = False, what: tuple[str, str] = ("min", "max")) -> None:
        """A pair ``(a, b)`` with ``a <= b`` (``a < b`` if ``strict``) and both within ``[lo, hi]``
        (``(lo, hi]`` if ``lo_open``); ``what`` names the two entries in the message."""
        a, b = self.value(name)
        first, second = what
        ok = a < b if strict else a <= b
        parts = []
        if lo is not None:
            ok = ok and (a > lo if lo_open else a >= lo)
            parts.append(f"{first} {'>' if lo_open else '>='} {_fmt_bound(lo)}")
        if hi is not None:
            ok = ok and b <= hi
            parts.append(f"{second} <= {_fmt_bound(hi)}")
        parts.append(f"{first} {'<' if strict else '<='} {second}")
        self.require(ok, name, f"must be a pair ({first}, {second}) with {' and '.join(parts)}")

    def name(self, name: str) -> None:
        """A file or directory name: non-empty, no path separator, not ``.`` or ``..``."""
        v = self.value(name)
        problem = check_name(v)
        if problem:
            self.fail(name, problem)


def normalize(obj: Any, prefix: str = "", skip: Iterable[str] = ()) -> Any:
    """Convert every field of the dataclass ``obj`` to its annotation (:func:`coerce`), in place, when
    ``obj`` is built (its ``__post_init__`` or a ``from_dict``); returns ``obj``.

    Raises:
        ConfigError: listing every field whose value does not fit its annotation.
    """
    Checker(obj, prefix).types(skip=skip, write=True)
    return obj


# ============================================================================ Hydra schemas
def schema(cls, name: str | None = None, skip: Iterable[str] = (), nested: Mapping[str, type] | None = None,
           extra: Mapping[str, Any] | None = None):
    """A Hydra / OmegaConf structured-config schema of the config dataclass ``cls``: the same field
    names and defaults (read from ``cls``, so each default lives in one place), every leaf typed
    ``Any`` so the values reach the config's own checks (:class:`Checker`: ``2e8`` for an int, ``yes``
    refused for a bool, messages naming the field) instead of OmegaConf's conversions. Mapping fields
    stay open mappings (``Dict[str, Any]``); fields holding a config dataclass (or named in ``nested``)
    get that dataclass's schema (a ``nested`` value that is already a schema is used as it is). ``skip``
    leaves fields out; ``extra`` adds fields (name -> default) that the YAML layout holds beside the
    dataclass's (``data.build_if_missing`` of ``prism-train-encoder``).

    With the schema at the top of a YAML file's defaults list, every field can be overridden without
    ``+``, an unknown key is refused by Hydra (naming it), and ``--cfg job`` shows every field.
    """
    import copy

    key = (cls, name, tuple(skip), tuple(sorted((nested or {}).items(), key=lambda kv: kv[0])),
           tuple(sorted((extra or {}).items())))
    if key in _SCHEMAS:  # one class per config: a nested schema merges into the one its parent names
        return _SCHEMAS[key]
    nested = dict(nested or {})
    hints = _hints(cls)
    fields = []
    for f in dataclasses.fields(cls):
        if f.name in set(skip) or not f.init:
            continue
        if f.default is not dataclasses.MISSING:
            value = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            value = f.default_factory()  # type: ignore[misc]
        else:
            raise TypeError(f"{cls.__name__}.{f.name} has no default: a schema needs one")
        sub = nested.get(f.name)
        if sub is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
            sub = type(value)
        if sub is None and isinstance(hints.get(f.name), type) and dataclasses.is_dataclass(hints[f.name]):
            sub = hints[f.name]
        if sub is not None:
            node = sub if sub in _SCHEMAS.values() else schema(sub)
            fields.append((f.name, node, dataclasses.field(default_factory=node)))
        elif isinstance(value, Mapping):
            fields.append((f.name, typing.Dict[str, Any],
                           dataclasses.field(default_factory=lambda v=dict(value): copy.deepcopy(v))))
        elif isinstance(value, (list, tuple)):
            fields.append((f.name, Any, dataclasses.field(default_factory=lambda v=list(value): copy.deepcopy(v))))
        else:
            fields.append((f.name, Any, dataclasses.field(default=value)))
    fields += [(k, Any, dataclasses.field(default=v)) for k, v in (extra or {}).items()]
    _SCHEMAS[key] = dataclasses.make_dataclass(name or f"{cls.__name__}Schema", fields)
    return _SCHEMAS[key]


_SCHEMAS: dict[tuple, type] = {}


def register_schema(name: str, cls, group: str | None = None, **kwargs) -> None:
    """Store :func:`schema` of ``cls`` in Hydra's ``ConfigStore`` as ``name`` (in ``group``), so a YAML
    file names it first in its defaults list (``defaults: [<name>, ...]``). Idempotent."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=name, group=group, node=schema(cls, **kwargs), provider="prism_rl")


_BAD_NAME = re.compile(r"[/\\\x00]")


def check_name(value: Any) -> str | None:
    """Why ``value`` is not a safe single path component (``None`` when it is)."""
    if not isinstance(value, str) or not value.strip():
        return "must be a non-empty name"
    if value in (".", "..") or _BAD_NAME.search(value):
        return "must be a plain name (no '/', '\\', and not '.' or '..')"
    return None


class MachineError(RuntimeError):
    """The machine that runs a job cannot run it (no CUDA for ``device=cuda``, ...): checked in the
    job, on that machine, and reported as one line ``<command>: error: ...`` (exit 1)."""


def check_device(device: str, field: str = "device") -> None:
    """Raise :class:`MachineError` when ``device`` names CUDA and this machine has none (or not that index)."""
    import torch

    device = str(device)
    if not device.startswith("cuda"):
        return
    if not torch.cuda.is_available():
        raise MachineError(f"{field}={device!r} but this machine has no CUDA device (torch.cuda.is_available() is "
                           f"False); run it where CUDA is available, or pass {field}=cpu")
    index = int(device.split(":")[1]) if ":" in device else 0
    if index >= torch.cuda.device_count():
        raise MachineError(f"{field}={device!r} but this machine has {torch.cuda.device_count()} CUDA device(s) "
                           f"(indices 0 to {torch.cuda.device_count() - 1})")
