"""Typed JSON documents: a frozen dataclass is its own parser, encoder and JSON Schema.

A document type subclasses ``JsonDocument`` and is a ``@dataclass(frozen=True)`` whose field
annotations say the JSON shape; ``to_json`` writes the fields in declaration order (after the
``"type"`` tag and ``"v"`` when the class has a ``TYPE``), ``from_json`` validates and builds the
value (``DecodeError`` with a one-line reason naming the field), and ``json_schema`` is the JSON
Schema (draft 2020-12) of the same shape. Field types:

==========================  =====================================================
annotation                  JSON
==========================  =====================================================
``bool``, ``int``, ``str``  the same (an ``int`` is never a ``bool``)
``Literal["a", "b"]``       one of the strings
``float``                   a finite number (an integer stays an integer)
``T | None``                ``T`` or ``null``; left out when ``None`` (and absent reads
                            as ``None``) when the class sets ``OMIT_NULLS`` or the field
                            has ``OMIT_NONE`` metadata
``tuple[T, ...]``           an array of ``T``; ``tuple[A, B]`` a fixed-length array; with
                            ``wrapped(name)`` metadata each item is ``{name: item}``
``dict[int, T]``            an object keyed by decimal integers (``{"3": ...}``); with
                            ``entries(k, v)`` metadata an array ``[{k: 3, v: ...}]``
``dict[str, T]``            an object (or, with ``entries``, an array as above)
``JsonObject``              any JSON object, kept as it is
a ``JsonDocument`` type     a nested object
a ``NamedTuple`` type       an object of its fields (read back as the named tuple)
==========================  =====================================================

Fields with a default may be absent. Unknown fields are ignored (newer producers stay readable).

The JSON Schema keeps to what Foxglove's JSON-schema parser reads (``FOXGLOVE_RULES``): every
object has ``"type": "object"`` and ``properties``, every property one ``type``, and no array
holds arrays; documents recorded to MCAP set ``OMIT_NULLS`` (a viewer's schema has no null),
``entries`` and ``wrapped`` turn id-keyed objects and nested arrays into arrays of objects that
message paths reach (``balances[:]{robot==3}.amount``). Pure: no I/O.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any, ClassVar, Literal, Self, Union

from node.errors import DecodeError

JsonObject = dict[str, Any]
"""Any JSON object, stored as it is (``{"type": "object"}``)."""

OMIT_NONE: Mapping[str, Any] = {"omit_none": True}
"""Field metadata: leave the field out of ``to_json`` when it is ``None``."""


def entries(key: str, value: str) -> Mapping[str, Any]:
    """Field metadata of a ``dict`` written as an array ``[{key: k, value: v}, ...]``."""
    return {"entries": (key, value)}


def wrapped(name: str) -> Mapping[str, Any]:
    """Field metadata of a ``tuple`` of arrays written as ``[{name: [...]}, ...]``."""
    return {"wrapped": name}


MAX_DEPTH = 16


class JsonDocument:
    """Base of the typed documents (see the module docstring)."""

    TYPE: ClassVar[str | None] = None
    VERSION: ClassVar[int] = 1
    OMIT_NULLS: ClassVar[bool] = False
    """Leave every ``None`` field out of the JSON (a recorded document: see the module)."""

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the document."""
        out: dict[str, Any] = {}
        if self.TYPE is not None:
            out["type"] = self.TYPE
            out["v"] = self.VERSION
        for name, encode, omit_none in _encoders_of(type(self)):
            value = getattr(self, name)
            if value is None:
                if not omit_none:
                    out[name] = None
                continue
            out[name] = value if encode is None else encode(value)
        return out

    @classmethod
    def from_json(cls, data: Any) -> Self:
        """Validate ``data`` (a decoded JSON object) and build the document; ``DecodeError``."""
        name = cls.TYPE or cls.__name__
        return _decode_document(cls, data, name, 0)

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON Schema of the document's JSON object."""
        return _document_schema(cls)


def _fields(cls: type) -> tuple[tuple[dataclasses.Field[Any], Any], ...]:
    return _fields_of(cls)


@cache
def _fields_of(cls: Any) -> tuple[tuple[dataclasses.Field[Any], Any], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f, hints[f.name]) for f in dataclasses.fields(cls))


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _optional(tp: Any) -> Any | None:
    """``T`` of ``T | None``, else ``None``."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _is_document(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, JsonDocument)


def _is_named_tuple(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, tuple) and hasattr(tp, "_fields")


@cache
def _row_fields(tp: Any) -> tuple[tuple[str, Any], ...]:
    hints = typing.get_type_hints(tp)
    return tuple((name, hints[name]) for name in tp._fields)


# -- encoding ---------------------------------------------------------------------------------


Encoder = Callable[[Any], Any]
"""Encodes one non-``None`` value of a field type; ``None`` stands for "the value as it is"."""


def _encode(tp: Any, value: Any) -> Any:
    if value is None:
        return None
    encode = _encoder(tp)
    return value if encode is None else encode(value)


def _encoders_of(cls: type) -> tuple[tuple[str, Encoder | None, bool], ...]:
    return _field_encoders(cls)


@cache
def _field_encoders(cls: Any) -> tuple[tuple[str, Encoder | None, bool], ...]:
    """``(name, encoder, omit_none)`` per field of a document class, in declaration order."""
    return tuple(
        (f.name, _field_encoder(f, tp), bool(cls.OMIT_NULLS or f.metadata.get("omit_none")))
        for f, tp in _fields(cls)
    )


def _field_encoder(f: dataclasses.Field[Any], tp: Any) -> Encoder | None:
    """``_encoder`` of the field's type, or the array form its ``entries``/``wrapped`` asks."""
    tp = _optional(tp) or tp
    if "entries" in f.metadata:
        k_name, v_name = f.metadata["entries"]
        _k, value_tp = typing.get_args(tp)
        enc = _encoder(value_tp)
        return lambda value: [
            {k_name: k, v_name: v if enc is None or v is None else enc(v)} for k, v in value.items()
        ]
    if "wrapped" in f.metadata:
        name = f.metadata["wrapped"]
        item = _encoder(typing.get_args(tp)[0])
        return lambda value: [{name: v if item is None else item(v)} for v in value]
    return _encoder(tp)


@cache
def _encoder(tp: Any) -> Encoder | None:
    """The encoder of field type ``tp`` (built once per type: documents are encoded often)."""
    inner = _optional(tp)
    if inner is not None:
        return _encoder(inner)  # callers pass None through
    if _is_document(tp):
        return _encode_document
    if _is_named_tuple(tp):
        row = tuple((name, _encoder(t)) for name, t in _row_fields(tp))
        return lambda value: {
            name: v if enc is None or v is None else enc(v)
            for (name, enc), v in zip(row, value, strict=True)
        }
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            item = _encoder(args[0])
            if item is None:
                return list
            each: Encoder = item
            return lambda value: [None if v is None else each(v) for v in value]
        return lambda value: [_encode(a, v) for a, v in zip(args, value, strict=True)]
    if origin is dict:
        _key_tp, value_tp = typing.get_args(tp)
        if value_tp is Any:
            return dict
        item = _encoder(value_tp)
        if item is None:
            return lambda value: {str(k): v for k, v in value.items()}
        every: Encoder = item
        return lambda value: {str(k): None if v is None else every(v) for k, v in value.items()}
    return None


def _encode_document(value: Any) -> Any:
    return value.to_json()


# -- decoding ---------------------------------------------------------------------------------


def _decode_document(cls: Any, data: Any, path: str, depth: int) -> Any:
    if not isinstance(data, dict):
        raise DecodeError(f"{path} must be a JSON object")
    if cls.TYPE is not None and depth == 0:
        if data.get("type") != cls.TYPE:
            raise DecodeError(f"{path}: type must be {cls.TYPE!r}")
        if data.get("v") != cls.VERSION:
            raise DecodeError(f"{path}: v must be {cls.VERSION}")
    values: dict[str, Any] = {}
    for f, tp in _fields(cls):
        where = f"{path}.{f.name}"
        if f.name not in data:
            if _has_default(f):
                continue
            if _omittable(cls, f, tp):
                values[f.name] = None
                continue
            raise DecodeError(f"{path}: missing field {f.name}")
        values[f.name] = _decode_field(f, tp, data[f.name], where, depth + 1)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise DecodeError(f"{path}: {exc}") from None


def _has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _omittable(cls: Any, f: dataclasses.Field[Any], tp: Any) -> bool:
    """True when the field is left out of the JSON when ``None``."""
    return _optional(tp) is not None and bool(cls.OMIT_NULLS or f.metadata.get("omit_none"))


def _decode_field(f: dataclasses.Field[Any], tp: Any, value: Any, path: str, depth: int) -> Any:
    inner = _optional(tp)
    if inner is not None and value is None:
        return None
    tp = inner or tp
    if "entries" in f.metadata:
        k_name, v_name = f.metadata["entries"]
        key_tp, value_tp = typing.get_args(tp)
        if not isinstance(value, list):
            raise DecodeError(f"{path} must be an array")
        out: dict[Any, Any] = {}
        for i, entry in enumerate(value):
            if not isinstance(entry, dict) or k_name not in entry or v_name not in entry:
                raise DecodeError(f"{path}[{i}] must be an object with {k_name} and {v_name}")
            key = _decode(key_tp, entry[k_name], f"{path}[{i}].{k_name}", depth + 1)
            if key in out:
                raise DecodeError(f"{path}: {k_name} {key!r:.20} twice")
            out[key] = _decode(value_tp, entry[v_name], f"{path}[{i}].{v_name}", depth + 1)
        return out
    if "wrapped" in f.metadata:
        name = f.metadata["wrapped"]
        (item_tp,) = typing.get_args(tp)[:1]
        if not isinstance(value, list):
            raise DecodeError(f"{path} must be an array")
        items = []
        for i, entry in enumerate(value):
            if not isinstance(entry, dict) or name not in entry:
                raise DecodeError(f"{path}[{i}] must be an object with {name}")
            items.append(_decode(item_tp, entry[name], f"{path}[{i}].{name}", depth + 1))
        return tuple(items)
    return _decode(tp, value, path, depth)


def _decode(tp: Any, value: Any, path: str, depth: int) -> Any:
    if depth > MAX_DEPTH:
        raise DecodeError(f"{path}: nested too deeply")
    inner = _optional(tp)
    if inner is not None:
        return None if value is None else _decode(inner, value, path, depth)
    if _is_document(tp):
        return _decode_document(tp, value, path, depth)
    if _is_named_tuple(tp):
        if not isinstance(value, dict):
            raise DecodeError(f"{path} must be a JSON object")
        missing = [name for name, _ in _row_fields(tp) if name not in value]
        if missing:
            raise DecodeError(f"{path}: missing field {missing[0]}")
        return tp(*(_decode(t, value[n], f"{path}.{n}", depth + 1) for n, t in _row_fields(tp)))
    if typing.get_origin(tp) is Literal:
        if value not in typing.get_args(tp) or not isinstance(value, str):
            raise DecodeError(f"{path} must be one of {', '.join(typing.get_args(tp))}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise DecodeError(f"{path} must be true or false")
        return value
    if tp is int:
        if not _is_int(value):
            raise DecodeError(f"{path} must be an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise DecodeError(f"{path} must be a number")
        try:
            finite = math.isfinite(value)
        except OverflowError:
            finite = False
        if not finite:
            raise DecodeError(f"{path} must be finite")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise DecodeError(f"{path} must be a string")
        return value
    origin = typing.get_origin(tp)
    if origin is tuple:
        if not isinstance(value, list):
            raise DecodeError(f"{path} must be an array")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _decode(args[0], v, f"{path}[{i}]", depth + 1) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise DecodeError(f"{path} must be an array of {len(args)}")
        return tuple(
            _decode(a, v, f"{path}[{i}]", depth + 1)
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise DecodeError(f"{path} must be a JSON object")
        key_tp, value_tp = typing.get_args(tp)
        if value_tp is Any:
            return dict(value)
        out: dict[Any, Any] = {}
        for k, v in value.items():
            if key_tp is int:
                if not (isinstance(k, str) and k.isdigit() and len(k) <= 18):
                    raise DecodeError(f"{path}: key {k!r:.20} must be a decimal integer")
                key: Any = int(k)
            else:
                key = k
            out[key] = _decode(value_tp, v, f"{path}.{k}", depth + 1)
        return out
    raise TypeError(f"unsupported document field type {tp!r}")  # a programming error


# -- JSON Schema ------------------------------------------------------------------------------


def _document_schema(cls: Any) -> dict[str, Any]:
    props: dict[str, Any] = {}
    required: list[str] = []
    if cls.TYPE is not None:
        props["type"] = {"type": "string", "const": cls.TYPE}
        props["v"] = {"type": "integer", "const": cls.VERSION}
        required += ["type", "v"]
    for f, tp in _fields(cls):
        props[f.name] = _field_schema(cls, f, tp)
        if not _has_default(f) and not _omittable(cls, f, tp):
            required.append(f.name)
    schema: dict[str, Any] = {"type": "object", "title": cls.TYPE or cls.__name__}
    if cls.__doc__:
        schema["description"] = " ".join(cls.__doc__.split())
    schema["properties"] = props
    schema["required"] = required
    return schema


def _field_schema(cls: Any, f: dataclasses.Field[Any], tp: Any) -> dict[str, Any]:
    inner = _optional(tp)
    if inner is not None and _omittable(cls, f, tp):
        tp, inner = inner, None  # absent, never null
    nullable = inner is not None
    tp = inner or tp
    if "entries" in f.metadata:
        k_name, v_name = f.metadata["entries"]
        key_tp, value_tp = typing.get_args(tp)
        item = {
            "type": "object",
            "properties": {k_name: schema_of(key_tp), v_name: schema_of(value_tp)},
            "required": [k_name, v_name],
        }
        schema: dict[str, Any] = {"type": "array", "items": item}
    elif "wrapped" in f.metadata:
        (item_tp,) = typing.get_args(tp)[:1]
        name = f.metadata["wrapped"]
        item = {"type": "object", "properties": {name: schema_of(item_tp)}, "required": [name]}
        schema = {"type": "array", "items": item}
    else:
        schema = schema_of(tp)
    if nullable:
        schema = {**schema, "type": [schema["type"], "null"]}
    return schema


def schema_of(tp: Any) -> dict[str, Any]:
    """The JSON Schema of values of the annotation ``tp`` (the table in the module docstring)."""
    return _schema(tp)


def _schema(tp: Any) -> dict[str, Any]:
    inner = _optional(tp)
    if inner is not None:
        schema = _schema(inner)
        return {**schema, "type": [schema["type"], "null"]}
    if _is_document(tp):
        return _document_schema(tp)
    if _is_named_tuple(tp):
        fields = _row_fields(tp)
        return {
            "type": "object",
            "properties": {name: _schema(t) for name, t in fields},
            "required": [name for name, _ in fields],
        }
    if typing.get_origin(tp) is Literal:
        return {"type": "string", "enum": list(typing.get_args(tp))}
    simple = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if tp in simple:
        return {"type": simple[tp]}
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema(args[0])}
        if len(set(args)) == 1:  # (x, y, theta): an array of one item type
            n = len(args)
            return {"type": "array", "items": _schema(args[0]), "minItems": n, "maxItems": n}
        return {
            "type": "array",
            "prefixItems": [_schema(a) for a in args],
            "items": False,
            "minItems": len(args),
        }
    if origin is dict:
        key_tp, value_tp = typing.get_args(tp)
        schema = {"type": "object", "properties": {}}
        if value_tp is not Any:
            schema["additionalProperties"] = _schema(value_tp)
        if key_tp is int:
            schema["propertyNames"] = {"pattern": "^[0-9]+$"}
        return schema
    raise TypeError(f"unsupported document field type {tp!r}")
