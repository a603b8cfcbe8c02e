"""A name -> factory table: the one implementation behind the localizer and the controller tables.

## Names
A name is a registered name ("gr", "pid") or a label ``MODULE:ATTRIBUTE`` ("mypkg.myloc:MyLocalizer"),
resolved as ``gym.make("MODULE:ENV_ID")`` resolves its module: the module is imported and the
attribute (a dotted path inside it is allowed) is the factory. The factory is then registered under
the label itself, not under the attribute's own name (which could shadow a table name): from then
on the label is a name like any other, listed by ``names()``, recorded as given in trial records, and
resolved again by the same import in any other process (a worker, a resumed study). Registering a
name with ':' by hand is refused: the colon marks a label that resolves itself. An unknown module
or a missing attribute raises ValueError naming it; a plain unknown name ValueError listing the
valid names.

## Parameters as text
`parse_params` types ``KEY=VALUE`` strings (a command line's) from the factory's signature: a
keyword's annotation, or without one the type of its default (str when that is None). Types: int,
float, bool (true/false, yes/no, on/off, 1/0), str, ``X | None`` (the text ``none``), ``Literal``,
and tuples "0.1,0.2" of such. A keyword whose type is a dataclass (``params: GRParams``) offers the
dataclass's fields as keys and gets the dataclass built from them; a factory taking ``**params``
offers the fields of the dataclass named by its ``params_type`` attribute (the tables' own factories,
e.g. "gr" -> `GRParams`, "pid" -> `PIDParams`, set it). The keywords the caller supplies itself (the
table's ``given``: a localizer's cart and lidar, a controller label's filter) are not keys.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from importlib import import_module
from typing import Any, Protocol

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def import_attribute(label: str, kind: str = "factory") -> Any:
    """The object a ``MODULE:ATTRIBUTE`` label names (its module imported); ValueError naming the
    module that cannot be imported or the attribute it lacks."""
    module_name, _, attribute = label.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"{kind} {label!r}: expected MODULE:ATTRIBUTE, e.g. mypackage.mymodule:MyFactory")
    try:
        obj = import_module(module_name)
    except ImportError as error:
        raise ValueError(f"{kind} {label!r}: cannot import module {module_name!r} ({error})") from error
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{kind} {label!r}: module {module_name!r} has no attribute {attribute!r}")
        obj = getattr(obj, part)
    return obj


class Names(tuple):
    """A table's names (a tuple); ``label in names`` also holds for a ``MODULE:ATTRIBUTE`` label that
    resolves (it is then registered), so every ``name in names()`` check accepts labels."""

    _registry: Registry

    def __new__(cls, registry: Registry, names: Iterable[str]):
        obj = super().__new__(cls, names)
        obj._registry = registry
        return obj

    def __contains__(self, name: object) -> bool:
        return tuple.__contains__(self, name) or self._registry.resolves(name)

    def __reduce__(self):
        return tuple, (tuple(self),)


class Registry:
    """Names of one ``kind`` ("localizer", "controller") mapped to ``factory(...)``; unknown names raise
    ValueError listing the valid ones. ``on_lookup`` (if given) runs before every lookup, e.g. to load
    plugins. ``given``: the keywords the table's callers pass to a factory themselves, never as text."""

    def __init__(self, kind: str, entries: Mapping[str, Callable[..., Any]] | None = None,
                 on_lookup: Callable[[], None] | None = None, given: tuple[str, ...] = ()):
        self.kind = kind
        self.given = tuple(given)
        self._entries: dict[str, Callable[..., Any]] = {}
        self._on_lookup = on_lookup
        for name, factory in (entries or {}).items():
            self.register(name, factory)

    def register(self, name: str, factory: Callable[..., Any], *, replace: bool = False) -> None:
        """Add ``name``; a taken name needs ``replace=True``. Names hold no spaces, no '+' (the
        study labels' filter separator) and no ':' (it marks a MODULE:ATTRIBUTE label)."""
        if not (isinstance(name, str) and name and name.strip() == name and not set(name) & set("+: ")):
            raise ValueError(f"a {self.kind} name must be a non-empty string without spaces, '+' or ':', "
                             f"got {name!r}")
        self._add(name, factory, replace)

    def _add(self, name: str, factory: Callable[..., Any], replace: bool) -> None:
        if not callable(factory):
            raise ValueError(f"the factory of {self.kind} {name!r} must be callable, got {type(factory).__name__}")
        if name in self._entries and self._entries[name] is not factory and not replace:
            raise ValueError(f"{self.kind} {name!r} is already registered; pass replace=True to override it")
        self._entries[name] = factory

    def unregister(self, name: str) -> None:
        self._entries.pop(name, None)

    def names(self) -> Names:
        if self._on_lookup is not None:
            self._on_lookup()
        return Names(self, self._entries)

    def factory(self, name: str) -> Callable[..., Any]:
        """The factory of ``name`` (a ``MODULE:ATTRIBUTE`` label is imported and registered); ValueError
        listing the valid names if there is none."""
        names = tuple(self.names())
        if name in self._entries:
            return self._entries[name]
        if isinstance(name, str) and ":" in name and " " not in name and "+" not in name:
            factory = import_attribute(name, self.kind)
            self._add(name, factory, replace=False)
            return factory
        raise ValueError(f"unknown {self.kind} {name!r}; valid: {', '.join(names)} (or MODULE:ATTRIBUTE)")

    def make(self, name: str, *args, **params) -> Any:
        """``factory(*args, **params)`` of ``name``; a keyword its signature lacks (unless it takes
        ``**params``) raises ValueError listing the valid ones."""
        factory = self.factory(name)
        signature = inspect.signature(factory).parameters
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.values()):
            unknown = sorted(set(params) - set(signature))
            if unknown:
                raise ValueError(f"unknown parameter(s) {unknown} for {self.kind} {name!r}; "
                                 f"valid: {', '.join(signature)}")
        return factory(*args, **params)

    def resolves(self, name: object) -> bool:
        """Whether ``name`` is registered or a label that resolves (and is then registered)."""
        try:
            self.factory(name)  # type: ignore[arg-type]
        except ValueError:
            return False
        return True

    def parse_params(self, factory_or_name: Callable[..., Any] | str, items: Iterable[str]) -> dict[str, Any]:
        """`parse_params` for a factory of this table, or the factory of ``name``."""
        if isinstance(factory_or_name, str):
            owner, factory = f"{self.kind} {factory_or_name!r}", self.factory(factory_or_name)
        else:
            owner, factory = f"{self.kind} {getattr(factory_or_name, '__name__', factory_or_name)!r}", factory_or_name
        return parse_params(factory, items, owner=owner, given=self.given)

    def __contains__(self, name: object) -> bool:
        return self.resolves(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


# ---------------------------------------------------------------------------------------- parameters
def parse_params(factory: Callable[..., Any], items: Iterable[str], *, owner: str = "factory",
                 given: Iterable[str] = ()) -> dict[str, Any]:
    """``["votes=6", "refine=false"]`` -> ``{"votes": 6, "refine": False}``, typed from ``factory``'s
    signature (module docstring), ready for ``factory(..., **params)``. An item that is not
    KEY=VALUE, an unknown or repeated key, or a value of the wrong type raises ValueError naming the
    key (and, for an unknown one, listing the valid keys); a dataclass keyword's fields are built
    into it here, so its own checks run too."""
    keys = param_keys(factory, given)
    valid = ", ".join(keys) or "(none)"
    flat: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    seen: set[str] = set()
    for item in items:
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{owner} parameter {item!r} is not KEY=VALUE; valid keys: {valid}")
        if key not in keys:
            raise ValueError(f"unknown {owner} parameter {key!r}; valid keys: {valid}")
        if key in seen:
            raise ValueError(f"{owner} parameter {key!r} is given twice")
        seen.add(key)
        kind, keyword = keys[key]
        try:
            value = _convert(text.strip(), kind)
        except ValueError as error:
            raise ValueError(f"{owner} parameter {key}={text!r}: {error}") from None
        if keyword is None:
            flat[key] = value
        else:
            nested.setdefault(keyword, {})[key] = value
    for keyword, values in nested.items():
        dataclass = _dataclass_of(param_types(factory)[keyword])
        assert dataclass is not None  # param_keys put the key under a dataclass keyword
        try:
            flat[keyword] = dataclass(**values)
        except TypeError as error:  # a field the dataclass does not take as a keyword (init=False)
            raise ValueError(f"{owner} parameter(s) {', '.join(values)}: {error}") from None
    return flat


class ParamsFactory(Protocol):
    """A factory taking ``**params`` whose keys are the fields of the dataclass ``params_type``
    (`param_keys` offers them); a table's own factory sets the attribute after its ``def``."""

    params_type: type

    def __call__(self, *args: Any, **kwargs: Any) -> Any: ...


def param_keys(factory: Callable[..., Any], given: Iterable[str] = ()) -> dict[str, tuple[Any, str | None]]:
    """Every key `parse_params` accepts for ``factory``: key -> (its type, the dataclass keyword it
    belongs to or None)."""
    given = set(given)
    hints = param_types(factory)
    keys: dict[str, tuple[Any, str | None]] = {}
    takes_kwargs = False
    for name, p in inspect.signature(factory).parameters.items():
        if p.kind is inspect.Parameter.VAR_KEYWORD:
            takes_kwargs = True
            continue
        if p.kind is inspect.Parameter.VAR_POSITIONAL or name in given:
            continue
        dataclass = _dataclass_of(hints[name])
        if dataclass is None:
            keys[name] = (hints[name], None)
        else:
            for field_name, kind in _field_types(dataclass).items():
                if field_name not in given:
                    keys.setdefault(field_name, (kind, name))
    params_type = getattr(factory, "params_type", None)
    if takes_kwargs and params_type is not None:
        for field_name, kind in _field_types(params_type).items():
            if field_name not in given:
                keys.setdefault(field_name, (kind, None))
    return keys


def param_types(factory: Callable[..., Any]) -> dict[str, Any]:
    """Each keyword of ``factory`` -> its annotation (resolved), or the type of its default (str for
    None or no default)."""
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # an annotation that does not resolve: fall back to the defaults
        hints = {}
    out = {}
    for name, p in inspect.signature(factory).parameters.items():
        if name in hints:
            out[name] = hints[name]
        elif p.default is not inspect.Parameter.empty and p.default is not None:
            out[name] = type(p.default)
        else:
            out[name] = str
    return out


def _field_types(dataclass: type) -> dict[str, Any]:
    try:
        hints = typing.get_type_hints(dataclass)
    except Exception:
        hints = {}
    return {f.name: hints.get(f.name, f.type if isinstance(f.type, type) else str)
            for f in dataclasses.fields(dataclass) if f.init}


def _dataclass_of(kind: Any) -> type | None:
    """The dataclass ``kind`` is (or ``kind | None`` holds), else None."""
    args = [a for a in typing.get_args(kind) if a is not type(None)] if _is_union(kind) else [kind]
    if len(args) == 1 and inspect.isclass(args[0]) and dataclasses.is_dataclass(args[0]):
        return args[0]
    return None


def _is_union(kind: Any) -> bool:
    return typing.get_origin(kind) is typing.Union or isinstance(kind, types.UnionType)


def _describe(kind: Any) -> str:
    return getattr(kind, "__name__", None) or str(kind).replace("typing.", "")


def _convert(text: str, kind: Any) -> Any:
    """``text`` as a value of type ``kind``; ValueError saying what was expected."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is Any or kind is str:
        return text
    if _is_union(kind):
        if type(None) in args and text.lower() == "none":
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(text, arg)
            except _UntypableError:
                pass
            except ValueError as error:
                errors.append(str(error))
        if not errors:
            raise _UntypableError(f"a {_describe(kind)} cannot be given as KEY=VALUE")
        raise ValueError(" or ".join(errors) + (" or none" if type(None) in args else ""))
    if origin is typing.Literal:
        for choice in args:
            if str(choice) == text:
                return choice
        raise ValueError(f"expected one of {', '.join(map(str, args))}")
    if kind is bool:
        if text.lower() in _TRUE + _FALSE:
            return text.lower() in _TRUE
        raise ValueError("expected a bool (true/false)")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError("expected an int") from None
    if kind is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError("expected a number") from None
    if kind is tuple or origin is tuple:
        parts = [p.strip() for p in text.split(",")] if text else []
        if not args or args[-1] is Ellipsis:
            element = args[0] if args else float
            return tuple(_convert(p, element) for p in parts)
        if len(parts) != len(args):
            raise ValueError(f"expected {len(args)} comma-separated values, e.g. "
                             f"{','.join('0.1' for _ in args)}")
        return tuple(_convert(p, a) for p, a in zip(parts, args, strict=True))
    raise _UntypableError(f"a {_describe(kind)} cannot be given as KEY=VALUE")


class _UntypableError(ValueError):
    """A type `_convert` cannot read from text."""
