"""JSON documents read and written through one schema each (guidance configs, scenes, sessions,
wrist paths), with errors that name the file, the field path and the expected form.

A schema is a frozen dataclass whose field annotations say everything a reader checks: JSON
types (strict: no "1" for 1, no true for 1, an integer is a number), ranges (annotated_types
bounds on the aliases below), which strings (Literal), nested objects and lists. pydantic
validates a parsed document against it, refusing unknown keys; `read` turns pydantic's first
error into "<file>: <field path>: must be <form>, got <value>", the form rendered from the same
annotation (or from a `Form` placed on it). What a type cannot say (a range that depends on
another field, names that must be unique or refer to each other) is the dataclass's `check()`
method: it raises `FieldError` naming the field, and `read` calls it on every dataclass in the
value it read, inner ones first. `dump` writes a value back through the same schema.

Constructing a dataclass in code checks nothing (they stay plain frozen dataclasses); a writer
that must never write what its reader refuses validates its own document before writing.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin

from annotated_types import Ge, Gt, Le, MinLen
from pydantic import ConfigDict, Field, Strict, TypeAdapter, ValidationError
from pydantic.types import AllowInfNan
from pydantic_core import core_schema

T = TypeVar("T")


class ConfigError(ValueError):
    """A document that does not validate; the message names the file, the field and the form."""


NOTHING: Any = object()  # a FieldError with no value to show ("no such URDF ...")


class FieldError(ValueError):
    """Raised by a schema's check(): `where` is the field path below the checked object ("" for
    the object itself), `expected` the whole phrase ("must be ...", "needs ...")."""

    def __init__(self, where: str, expected: str, got: Any = NOTHING) -> None:
        super().__init__(_say(where, expected, got))
        self.where, self.expected, self.got = where, expected, got


@dataclasses.dataclass(frozen=True)
class Form:
    """Annotation metadata: how the expected form reads in an error ("[x, y, z] ..."). Errors
    anywhere inside a value so annotated are reported at the value, with this form."""

    text: str


@dataclasses.dataclass(frozen=True)
class OneOf:
    """Annotation metadata: a string from `options` (a Literal whose options live in a tuple)."""

    options: tuple[str, ...]

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> Any:
        return core_schema.literal_schema(list(self.options))


@dataclasses.dataclass(frozen=True)
class Keyed:
    """Annotation metadata on tuple[D, ...]: in the file, a JSON object keyed by D's `key` field
    ({"arm": {"barrier": 0.1}} for (GroupConfig("arm", 0.1),))."""

    key: str

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> Any:
        key = self.key

        def to_items(value: Any) -> Any:
            if not isinstance(value, dict) or any(
                isinstance(v, dict) and key in v for v in value.values()
            ):
                raise ValueError(f"must be a JSON object keyed by {key}")
            return [
                {key: k, **v} if isinstance(v, dict) and key not in v else v
                for k, v in value.items()
            ]

        def to_object(items: Any) -> dict[str, Any]:
            return {
                getattr(item, key): {
                    f.name: _plain(getattr(item, f.name))
                    for f in dataclasses.fields(item)
                    if f.name != key
                }
                for item in items
            }

        return core_schema.no_info_before_validator_function(
            to_items,
            handler(source),
            serialization=core_schema.plain_serializer_function_ser_schema(to_object),
        )


@dataclasses.dataclass(frozen=True)
class ReadAs:
    """Annotation metadata on a dataclass type: in the file it reads and writes as `schema`, a
    dataclass with the same fields and stricter types (see strict_copy), converted on reading."""

    schema: type

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> Any:
        def to_value(file_value: Any) -> Any:
            return source(
                **{f.name: getattr(file_value, f.name) for f in dataclasses.fields(source)}
            )

        def to_object(value: Any) -> dict[str, Any]:
            return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}

        return core_schema.no_info_after_validator_function(
            to_value,
            handler.generate_schema(self.schema),
            serialization=core_schema.plain_serializer_function_ser_schema(to_object),
        )


def _plain(value: Any) -> Any:
    return list(map(_plain, value)) if isinstance(value, tuple) else value


# The field types a schema is written in. Numbers are finite; integers are not booleans.
Number = Annotated[float, Strict(), AllowInfNan(False)]
Positive = Annotated[float, Strict(), AllowInfNan(False), Gt(0)]
NonNegative = Annotated[float, Strict(), AllowInfNan(False), Ge(0.0)]
Count = Annotated[int, Strict(), Ge(0)]
AtLeastOne = Annotated[int, Strict(), Ge(1)]
Flag = Annotated[bool, Strict()]
Text = Annotated[str, Strict(), MinLen(1)]
Vec3 = Annotated[
    tuple[Number, Number, Number], Form("[x, y, z], three finite numbers (metres)")
]  # [x, y, z] in metres
Tagged = Field(discriminator="kind")  # a union of dataclasses told apart by their `kind`
Range = Annotated[tuple[Number, Number], Form("[low, high]")]


def check_ordered(where: str, bounds: tuple[float, float]) -> None:
    """For a check(): a Range must have low <= high."""
    if bounds[1] < bounds[0]:
        raise FieldError(where, "must be [low, high] with low <= high", list(bounds))


_ANY_LENGTH = (Ellipsis,)


def _unwrap(annotation: Any) -> tuple[Any, list[Any]]:
    """(the type, its Annotated metadata, flattened)."""
    metadata: list[Any] = []
    while get_origin(annotation) is Annotated:
        annotation, *more = get_args(annotation)
        metadata = [*more, *metadata]
    flat: list[Any] = []
    for m in metadata:  # pydantic's Field(...) holds its constraints in .metadata
        flat.append(m)
        flat.extend(getattr(m, "metadata", None) or ())
        if isinstance(m, ReadAs):
            annotation = m.schema
    return annotation, flat


def _is_union(annotation: Any) -> bool:
    return get_origin(annotation) in (Union, types.UnionType)


def _is_schema(annotation: Any) -> bool:
    return isinstance(annotation, type) and dataclasses.is_dataclass(annotation)


@functools.cache
def fields_of(schema: type) -> dict[str, Any]:
    """A schema dataclass's field annotations, resolved, with their metadata."""
    return typing.get_type_hints(schema, include_extras=True)


_STRICT: dict[Any, Any] = {float: Number, int: Count, bool: Flag, str: Text}


def strict_copy(cls: type, name: str, **types: Any) -> type:
    """A frozen dataclass with `cls`'s fields and defaults, read strictly (float: Number, int:
    Count, bool: Flag, str: Text), or as `types` says for the fields it names; for reading a
    dataclass whose module knows nothing of files (see ReadAs)."""
    hints = fields_of(cls)
    spec = []
    for f in dataclasses.fields(cls):
        annotation = types.get(f.name, _STRICT.get(hints[f.name], hints[f.name]))
        if f.default is not dataclasses.MISSING:
            spec.append((f.name, annotation, dataclasses.field(default=f.default)))
        elif f.default_factory is not dataclasses.MISSING:
            spec.append((f.name, annotation, dataclasses.field(default_factory=f.default_factory)))
        else:
            spec.append((f.name, annotation))
    return dataclasses.make_dataclass(name, spec, frozen=True)


def _discriminator(metadata: list[Any]) -> str | None:
    return next((m.discriminator for m in metadata if getattr(m, "discriminator", None)), None)


def _tags(union: Any, key: str) -> dict[str, Any]:
    out = {}
    for member in get_args(union):
        base, _ = _unwrap(fields_of(member)[key])
        out.update({tag: member for tag in get_args(base)})
    return out


def form_of(annotation: Any) -> str:
    """The expected form of a value of this type, as an error states it."""
    base, metadata = _unwrap(annotation)
    for m in metadata:
        if isinstance(m, Form):
            return m.text
    for m in metadata:
        if isinstance(m, OneOf):
            return f"one of {{{', '.join(m.options)}}}"
    bounds = "".join(
        f" > {m.gt}" if isinstance(m, Gt) else f" >= {m.ge}" if isinstance(m, Ge) else ""
        for m in metadata
    ) + "".join(f" <= {m.le}" for m in metadata if isinstance(m, Le))
    if _is_union(base):
        options = [a for a in get_args(base) if a is not type(None)]
        key = _discriminator(metadata)
        if key is not None:
            return f"an object with {key} one of {{{', '.join(_tags(base, key))}}}"
        either = " or ".join(form_of(a) for a in options)
        return f"null or {either}" if len(options) < len(get_args(base)) else either
    if get_origin(base) is Literal:
        return f"one of {{{', '.join(str(a) for a in get_args(base))}}}"
    if base is bool:
        return "true or false"
    if base is float:
        return "a finite number" + bounds
    if base is int:
        return "an integer" + bounds
    if base is str:
        return "a non-empty string" if any(isinstance(m, MinLen) for m in metadata) else "a string"
    if get_origin(base) is tuple:
        args = get_args(base)
        if args[1:] == _ANY_LENGTH:
            least = max((m.min_length for m in metadata if isinstance(m, MinLen)), default=0)
            each = f", each {form_of(args[0])}"
            return f"a list of at least {least} entries{each}" if least else f"a list{each}"
        return f"a list of {len(args)}: [{', '.join(form_of(a) for a in args)}]"
    if get_origin(base) is dict:
        return "a JSON object"
    if _is_schema(base):
        return "a JSON object"
    return getattr(base, "__name__", str(base))


_MISSING: Any = object()


@dataclasses.dataclass
class _Level:
    where: str
    annotation: Any
    value: Any
    schema: bool  # a dataclass: forms above it do not speak for its fields


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where and key else where or key


def _item(value: Any, index: Any) -> Any:
    if isinstance(value, dict):
        return value.get(index, _MISSING)
    if isinstance(value, (list, tuple)) and isinstance(index, int) and 0 <= index < len(value):
        return value[index]
    return _MISSING


def _walk(schema: Any, data: Any, loc: tuple[Any, ...]) -> list[_Level]:
    """The levels from the document down to pydantic's error location, as the file names them."""
    levels = [_Level("", schema, data, _is_schema(schema))]
    steps = list(loc)
    while steps:
        here = levels[-1]
        base, metadata = _unwrap(here.annotation)
        step = steps.pop(0)
        keyed = next((m for m in metadata if isinstance(m, Keyed)), None)
        if _is_union(base):
            key = _discriminator(metadata)
            options = [a for a in get_args(base) if a is not type(None)]
            if key is not None and step in _tags(base, key):
                levels.append(_Level(here.where, _tags(base, key)[step], here.value, True))
            elif len(options) == 1:  # X | None: no step of its own
                steps.insert(0, step)
                member = options[0]
                levels.append(_Level(here.where, member, here.value, _is_schema(member)))
            else:
                break  # a member's label: the union's form speaks for it
        elif keyed is not None and isinstance(step, int):
            items = list(here.value.items()) if isinstance(here.value, dict) else []
            name, value = items[step] if step < len(items) else (str(step), _MISSING)
            element = get_args(base)[0]
            if steps and steps[0] == keyed.key:  # the key itself is bad
                levels.append(
                    _Level(_join(here.where, name), fields_of(element)[keyed.key], name, False)
                )
                break
            levels.append(_Level(_join(here.where, name), element, value, True))
        elif _is_schema(base) and isinstance(step, str):
            known = fields_of(base)
            levels.append(
                _Level(_join(here.where, step), known.get(step), _item(here.value, step), False)
            )
            if step not in known:
                break
            levels[-1].schema = _is_schema(_unwrap(known[step])[0])
        elif get_origin(base) is tuple and isinstance(step, int):
            args = get_args(base)
            element = args[0] if args[1:] == _ANY_LENGTH else args[min(step, len(args) - 1)]
            levels.append(_Level(f"{here.where}[{step}]", element, _item(here.value, step), False))
            levels[-1].schema = _is_schema(_unwrap(element)[0])
        elif get_origin(base) is dict and isinstance(step, str):
            key_type, value_type = get_args(base)
            if steps and steps[0] == "[key]":
                levels.append(_Level(_join(here.where, step), key_type, step, False))
                break
            levels.append(
                _Level(_join(here.where, step), value_type, _item(here.value, step), False)
            )
            levels[-1].schema = _is_schema(_unwrap(value_type)[0])
        else:
            break
    return levels


def _message(schema: Any, data: Any, error: Any, also_known: tuple[str, ...] = ()) -> str:
    levels = _walk(schema, data, tuple(error["loc"]))
    leaf = levels[-1]
    kind = error["type"]
    if leaf.annotation is None:  # a key the schema does not have
        parent, _ = _unwrap(levels[-2].annotation)
        names = {*fields_of(parent), *(also_known if len(levels) == 2 else ())}
        known = ", ".join(sorted(names))
        return _say(leaf.where, f"is not a known field (known: {known})", leaf.value)
    if kind == "missing" and leaf.value is _MISSING and len(levels) > 1 and levels[-2].schema:
        return f"{leaf.where}: is required"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        base, metadata = _unwrap(leaf.annotation)
        key = _discriminator(metadata) or "kind"
        if kind == "union_tag_not_found":
            return f"{_join(leaf.where, key)}: is required"
        form = f"one of {{{', '.join(_tags(base, key))}}}"
        return _say(_join(leaf.where, key), f"must be {form}", _item(leaf.value, key))
    has_form = any(isinstance(m, (Form, OneOf)) for m in _unwrap(leaf.annotation)[1])
    if kind == "value_error" and not has_form:  # a dataclass's own __post_init__ refused it
        return (
            f"{leaf.where}: {error['ctx']['error']}" if leaf.where else str(error["ctx"]["error"])
        )
    if leaf.schema:  # not an object where one belongs
        return _say(leaf.where, f"must be {form_of(leaf.annotation)}", leaf.value)
    inner = max((i for i, lv in enumerate(levels[:-1]) if lv.schema), default=-1)
    formed = [
        lv
        for lv in levels[inner + 1 :]
        if any(isinstance(m, (Form, OneOf)) for m in _unwrap(lv.annotation)[1])
    ]
    at = formed[-1] if formed else leaf
    value = at.value if at.value is not _MISSING else error.get("input")
    return _say(at.where, f"must be {form_of(at.annotation)}", value)


def _say(where: str, expected: str, got: Any = NOTHING) -> str:
    said = expected if got is NOTHING else f"{expected}, got {got!r}"
    return f"{where}: {said}" if where else said


@functools.cache
def _adapter(schema: Any) -> TypeAdapter[Any]:
    # A one-tuple around the schema carries the config (pydantic takes none for a bare dataclass)
    return TypeAdapter(tuple[schema], config=ConfigDict(extra="forbid"))


def forget_schemas() -> None:
    """Forgets every schema read so far: for a schema whose annotations name a module global
    that was remade (energies.config's union of the registered term kinds)."""
    fields_of.cache_clear()
    _adapter.cache_clear()


def _run_checks(value: Any, where: str) -> None:
    """Every check() in `value`, inner objects first; a FieldError comes back with its path."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            _run_checks(getattr(value, f.name), _join(where, f.name))
        check = getattr(value, "check", None)
        if callable(check):
            try:
                check()
            except FieldError as error:
                raise FieldError(_join(where, error.where), error.expected, error.got) from None
    elif (
        isinstance(value, tuple)
        and value
        and (dataclasses.is_dataclass(value[0]) or isinstance(value[0], tuple))
    ):  # a list of objects, or of lists of them
        for i, item in enumerate(value):
            _run_checks(item, f"{where}[{i}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            _run_checks(item, _join(where, str(key)))


def read(schema: type[T], data: Any, source: str, also_known: tuple[str, ...] = ()) -> T:
    """`data` (parsed JSON) as a `schema` value; a ConfigError naming `source`, the field path
    and the expected form if it does not validate or a check() refuses it. `also_known`: the
    top-level keys read before (the envelope's), listed among the known fields."""
    try:
        (value,) = _adapter(schema).validate_python((data,))
        _run_checks(value, "")
    except ValidationError as error:
        first = error.errors(include_url=False)[0]
        first = {**first, "loc": tuple(first["loc"])[1:]}
        try:
            message = _message(schema, data, first, also_known)
        except Exception:  # never let the report of a bad document fail itself
            message = f"{'.'.join(map(str, first['loc']))}: {first['msg']}"
        raise ConfigError(f"{source}: {message}") from None
    except FieldError as error:
        raise ConfigError(f"{source}: {_say(error.where, error.expected, error.got)}") from None
    return value


def dump(schema: type[T], value: T, omit_null: bool = False, omit_defaults: bool = False) -> Any:
    """`value` as JSON data (lists, dicts, numbers, strings) through `schema`; `omit_null`
    leaves out the fields that are None rather than writing null, `omit_defaults` those that
    equal their default."""
    adapter = _adapter(schema)
    document = adapter.dump_python(
        (value,),
        mode="json",
        warnings=False,
        exclude_none=omit_null,
        exclude_defaults=omit_defaults,
    )
    return document[0]


def read_envelope(
    data: Any, source: str, format: str, versions: tuple[int, ...]
) -> tuple[int, dict[str, Any]]:
    """(the version, the document without "format" and "version") of a versioned document."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: must be a JSON object, got {data!r}")
    if data.get("format") != format:
        raise ConfigError(f"{source}: format: must be {format!r}, got {data.get('format')!r}")
    version = data.get("version")
    (version_one, *_) = versions
    if not isinstance(version, int) or isinstance(version, bool) or version not in versions:
        reads = f"versions {list(versions)}" if len(versions) > 1 else f"version {version_one}"
        raise ConfigError(f"{source}: version: this build reads {reads}, got {version!r}")
    return version, {k: v for k, v in data.items() if k not in ("format", "version")}


def envelope(format: str, version: int, body: dict[str, Any]) -> dict[str, Any]:
    return {"format": format, "version": version, **body}


def read_json_file(path: str | os.PathLike[str]) -> Any:
    """Parses a JSON file; unreadable files and syntax errors become a ConfigError naming it."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"{source}: cannot read ({error.strerror})") from error
    except UnicodeDecodeError as error:
        raise ConfigError(f"{source}: not UTF-8 text (byte {error.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        where = f"line {error.lineno}, column {error.colno}"
        raise ConfigError(f"{source}: not valid JSON ({where}: {error.msg})") from error
