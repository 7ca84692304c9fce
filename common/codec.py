"""The MessagePack codec of the navstack messages (common/messages.py holds the types).

`encode(msg)` packs a message dataclass as a MessagePack map with string keys; `decode(cls,
payload)` unpacks and validates it in one generic place, driven by the dataclass's type hints:

* ``float`` fields accept a MessagePack float or int and must be finite (NaN and +-inf are never
  valid in a scalar);
* ``int`` / ``str`` fields must have exactly that type (a bool is not an int);
* ``X | None`` fields may be absent or nil;
* array fields (annotated ``Annotated[np.ndarray, ArraySpec(...)]``) travel as
  ``{"dtype": "<f4", "shape": [n, ...], "data": <bin>}``, little-endian; dtype, shape and byte
  count are checked, and every element must be finite unless the spec allows +inf
  (`LaserScan.ranges` only);
* short number lists (``Annotated[tuple, NumbersSpec(...)]``, a pose ``[x, y, theta]``) are
  checked for length and finiteness;
* nested messages (``list[LandmarkObservation]``) are validated recursively;
* fields with a fixed vocabulary (``field(metadata=choices(...))``) are checked against it;
* last, the dataclass's own ``__post_init__`` checks (a TypeError or ValueError there becomes a
  MessageError too).

Every problem raises `MessageError`, whose text names the message and field, for example
``LaserScan.ranges: expected array of float32, got str``. Decoded arrays are read-only views on
the payload; copy before mutating. Classes registered with `accept_json` also decode from a UTF-8
JSON object.

For each message class a straight-line decoder and encoder are generated (``exec``) from the
same field specs: the fast path takes the common, fully valid shape and hands anything else to
the generic path, which decides and words every error.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, Any, TypeVar

import msgpack
import numpy as np

from common import limits

MAX_ARRAY_ELEMENTS = 1 << 24
"""Largest array a message may carry (16 Mi elements): a 4096 x 4096 grid fits, garbage does not."""


class MessageError(ValueError):
    """A payload that does not decode into the expected message; the text names the field."""


@dataclass(frozen=True)
class ArraySpec:
    """How an array field travels: its dtype, its shape (None: any length on that axis)."""

    dtype: str
    shape: tuple[int | None, ...]
    allow_posinf: bool = False

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)


def choices(*values: str) -> dict[str, Any]:
    """Field metadata for a fixed vocabulary: ``field(metadata=choices("a", "b"))``."""
    return {"choices": frozenset(str(v) for v in values)}


@dataclass(frozen=True)
class NumbersSpec:
    """A short list of numbers on the wire (a pose ``[x, y, theta]``), decoded as a tuple.

    `lengths`: the lengths allowed; `nullable`: indices that may be nil (``[x, y, null]``: any
    heading); `nested`: the field is a list of such lists (waypoints).
    """

    lengths: tuple[int, ...]
    nullable: frozenset[int] = frozenset()
    nested: bool = False
    max_items: int = 1024
    """Most entries a nested list may hold (waypoints)."""


# --------------------------------------------------------------------------------------------
# The generic codec
# --------------------------------------------------------------------------------------------

_JSON_TYPES: set[type] = set()


def accept_json(*classes: type) -> None:
    """Let `decode` read these (user-facing) message types from a UTF-8 JSON object too."""
    _JSON_TYPES.update(classes)


_K_FLOAT, _K_INT, _K_STR, _K_ARRAY, _K_LIST, _K_MSG, _K_NUMBERS = range(7)


@dataclass(frozen=True)
class _Field:
    name: str
    kind: int
    optional: bool
    required: bool
    default: Any
    spec: ArraySpec | None = None
    item: type | None = None
    choices: frozenset[str] | None = None
    numbers: NumbersSpec | None = None
    wire: str = ""
    """The key on the wire (the field's name unless its metadata says "wire")."""


    @property
    def array(self) -> ArraySpec:
        assert self.spec is not None, self.name
        return self.spec

    @property
    def item_type(self) -> type:
        assert self.item is not None, self.name
        return self.item


_SPECS: dict[type, tuple[_Field, ...]] = {}
_SCALAR_KINDS: dict[Any, int] = {float: _K_FLOAT, int: _K_INT, str: _K_STR}


def _fields_of(cls: type) -> tuple[_Field, ...]:
    spec = _SPECS.get(cls)
    if spec is not None:
        return spec
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        optional = False
        if typing.get_origin(hint) in (typing.Union, getattr(__import__("types"), "UnionType")):
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            optional = len(args) < len(typing.get_args(hint))
            hint = args[0]
        has_default = f.default is not dataclasses.MISSING
        arr_spec: ArraySpec | None = None
        item: type | None = None
        numbers: NumbersSpec | None = None
        if typing.get_origin(hint) is Annotated:
            extras = typing.get_args(hint)[1:]
            numbers = next((a for a in extras if isinstance(a, NumbersSpec)), None)
            if numbers is not None:
                kind = _K_NUMBERS
            else:
                kind = _K_ARRAY
                arr_spec = next(a for a in extras if isinstance(a, ArraySpec))
        elif typing.get_origin(hint) is list:
            kind = _K_LIST
            item = typing.get_args(hint)[0]
        elif hint in _SCALAR_KINDS:
            kind = _SCALAR_KINDS[hint]
        elif dataclasses.is_dataclass(hint):
            kind = _K_MSG
            item = typing.cast(type, hint)
        else:  # pragma: no cover - a programming error in this module
            raise TypeError(f"{cls.__name__}.{f.name}: unsupported field type {hint!r}")
        out.append(_Field(name=f.name, kind=kind, optional=optional,
                          required=not (optional or has_default),
                          default=f.default if has_default else None, spec=arr_spec, item=item,
                          choices=f.metadata.get("choices"), numbers=numbers,
                          wire=f.metadata.get("wire", f.name)))
    _SPECS[cls] = spec = tuple(out)
    return spec


def _type_name(value: Any) -> str:
    if value is None:
        return "nil"
    if isinstance(value, (bytes, bytearray, memoryview)):
        return "bytes"
    if isinstance(value, dict):
        return "map"
    if isinstance(value, (list, tuple)):
        return "array"
    return type(value).__name__


def _to_plain(msg: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in _fields_of(type(msg)):
        value = getattr(msg, f.name)
        if value is None:
            if f.optional:
                continue
            raise MessageError(f"{type(msg).__name__}.{f.name}: missing")
        if f.kind == _K_ARRAY:
            arr = np.ascontiguousarray(value, dtype=f.array.np_dtype)
            value = {"dtype": f.array.dtype, "shape": list(arr.shape), "data": arr.tobytes()}
        elif f.kind == _K_LIST:
            value = [_to_plain(item) for item in value]
        elif f.kind == _K_MSG:
            value = _to_plain(value)
        elif f.kind == _K_NUMBERS:
            value = _numbers_to_plain(f, value)
        elif f.kind == _K_FLOAT:
            value = float(value)
        elif isinstance(value, StrEnum):
            value = value.value
        out[f.wire] = value
    return out


def _numbers_to_plain(f: _Field, value: Any) -> list[Any]:
    def one(seq: Any) -> list[float | None]:
        return [None if v is None else float(v) for v in seq]

    assert f.numbers is not None
    return [one(p) for p in value] if f.numbers.nested else one(value)


def encode(msg: Any) -> bytes:
    """Pack a message as MessagePack (string keys, arrays as dtype/shape/data maps)."""
    cls = type(msg)
    fast = _FAST_ENCODERS.get(cls) or _compile_fast(cls)[1]
    plain = fast(msg)
    if plain is None:  # something unusual (a None, a list of messages): the generic path
        plain = _to_plain(msg)
    return _packb(plain, use_bin_type=True)


def _jsonable(value: Any) -> Any:
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def to_dict(msg: Any) -> dict[str, Any]:
    """A JSON-friendly view of a message (arrays as nested lists, inf as the string "inf")."""
    out: dict[str, Any] = {}
    for f in _fields_of(type(msg)):
        value = getattr(msg, f.name)
        if f.kind == _K_ARRAY and value is not None:
            value = _jsonable(np.asarray(value).tolist())
        elif f.kind == _K_LIST:
            value = [to_dict(item) for item in value]
        elif f.kind == _K_MSG and value is not None:
            value = to_dict(value)
        elif f.kind == _K_NUMBERS and value is not None:
            value = _numbers_to_plain(f, value)
        out[f.wire] = value
    return out


def _check_array(where: str, spec: ArraySpec, value: Any) -> np.ndarray:
    if not isinstance(value, dict):
        raise MessageError(f"{where}: expected array of {spec.np_dtype.name}, got {_type_name(value)}")
    try:
        dtype_s, shape, data = value["dtype"], value["shape"], value["data"]
    except KeyError as exc:
        raise MessageError(f"{where}: array map misses {exc.args[0]!r}") from None
    try:
        ok_dtype = isinstance(dtype_s, str) and np.dtype(dtype_s) == spec.np_dtype
    except TypeError:
        ok_dtype = False
    if not ok_dtype:
        raise MessageError(f"{where}: expected dtype {spec.dtype}, got {dtype_s!r}")
    if (not isinstance(shape, list) or len(shape) != len(spec.shape)
            or not all(type(n) is int and n >= 0 for n in shape)):
        raise MessageError(f"{where}: expected a shape of {len(spec.shape)} non-negative ints, "
                           f"got {shape!r}")
    for n, want in zip(shape, spec.shape):
        if want is not None and n != want:
            raise MessageError(f"{where}: expected shape {list(spec.shape)}, got {shape}")
    count = math.prod(shape)
    if count > MAX_ARRAY_ELEMENTS:
        raise MessageError(f"{where}: array of {count} elements exceeds the limit of "
                           f"{MAX_ARRAY_ELEMENTS}")
    if not isinstance(data, bytes):
        raise MessageError(f"{where}: expected bin data, got {_type_name(data)}")
    if len(data) != count * spec.np_dtype.itemsize:
        raise MessageError(f"{where}: {len(data)} bytes of data do not fill shape {shape} "
                           f"of {spec.dtype}")
    arr = np.frombuffer(data, dtype=spec.np_dtype).reshape(shape)
    if arr.dtype.kind == "f":
        if spec.allow_posinf:
            bad = np.isnan(arr).any() or np.isneginf(arr).any()
        else:
            bad = not np.isfinite(arr).all()
        if bad:
            allowed = "NaN and -inf are" if spec.allow_posinf else "NaN and inf are"
            raise MessageError(f"{where}: {allowed} not valid")
    return arr


def _from_plain(cls: type, obj: Any, where: str) -> Any:
    if not isinstance(obj, dict):
        raise MessageError(f"{where}: expected a map, got {_type_name(obj)}")
    kwargs: dict[str, Any] = {}
    for f in _fields_of(cls):
        fw = f"{where}.{f.wire}"
        value = obj.get(f.wire)
        if value is None:
            if f.required:
                raise MessageError(f"{fw}: missing")
            kwargs[f.name] = f.default
            continue
        kind = f.kind
        if kind == _K_FLOAT:
            if type(value) is float:
                if not math.isfinite(value):
                    raise MessageError(f"{fw}: {value} is not valid (must be finite)")
            elif type(value) is int:
                value = float(value)
            else:
                raise MessageError(f"{fw}: expected float, got {_type_name(value)}")
        elif kind == _K_INT:
            if type(value) is not int:
                raise MessageError(f"{fw}: expected int, got {_type_name(value)}")
        elif kind == _K_STR:
            if type(value) is not str:
                raise MessageError(f"{fw}: expected str, got {_type_name(value)}")
            if f.choices is not None and value not in f.choices:
                raise MessageError(f"{fw}: expected one of {sorted(f.choices)}, got {value!r}")
        elif kind == _K_ARRAY:
            value = _check_array(fw, f.array, value)
        elif kind == _K_MSG:
            value = _from_plain(f.item_type, value, fw)
        elif kind == _K_NUMBERS:
            value = _check_numbers(fw, f, value)
        else:
            if not isinstance(value, list):
                raise MessageError(f"{fw}: expected array of {f.item_type.__name__}, "
                                   f"got {_type_name(value)}")
            value = [_from_plain(f.item_type, item, f"{fw}[{i}]") for i, item in enumerate(value)]
        kwargs[f.name] = value
    return cls(**kwargs)


def _check_numbers(where: str, f: _Field, value: Any) -> Any:
    spec = f.numbers
    assert spec is not None

    def one(w: str, seq: Any) -> tuple[float | None, ...]:
        if not isinstance(seq, list) or len(seq) not in spec.lengths:
            want = " or ".join(str(n) for n in spec.lengths)
            raise MessageError(f"{w}: expected a list of {want} numbers, got {_type_name(seq)}"
                               + (f" of {len(seq)}" if isinstance(seq, list) else ""))
        out: list[float | None] = []
        for i, v in enumerate(seq):
            if v is None and i in spec.nullable:
                out.append(None)
            elif type(v) in (int, float):
                fv = float(v)
                if not math.isfinite(fv):
                    raise MessageError(f"{w}[{i}]: {v} is not valid (must be finite)")
                out.append(fv)
            else:
                raise MessageError(f"{w}[{i}]: expected a number, got {_type_name(v)}")
        return tuple(out)

    if not spec.nested:
        return one(where, value)
    if not isinstance(value, list):
        raise MessageError(f"{where}: expected a list of points, got {_type_name(value)}")
    if len(value) > spec.max_items:
        raise MessageError(f"{where}: {len(value)} entries exceed the limit of {spec.max_items}")
    return [one(f"{where}[{i}]", p) for i, p in enumerate(value)]


# --------------------------------------------------------------------------------------------
# Fast paths. For each message class a straight-line decoder and encoder are generated from the
# same field specs. The decoder only accepts the common, fully valid shape of a message (floats
# as floats, exact dtypes) and returns _SLOW on anything else, so that the generic `_from_plain`
# above decides, and words, every error: the fast path can never accept what it would reject.
# --------------------------------------------------------------------------------------------

_SLOW = object()
_packb = msgpack.packb
_min_reduce = np.minimum.reduce
_FAST_DECODERS: dict[type, Any] = {}
_FAST_ENCODERS: dict[type, Any] = {}


def _f4_ok_posinf(arr: np.ndarray) -> bool:
    # np.minimum propagates NaN, and a -inf is the minimum when present: one cheap pass.
    if arr.size == 0:
        return True
    low = float(_min_reduce(arr, axis=None))
    return low == low and low != -math.inf


def _f4_ok_finite(arr: np.ndarray) -> bool:
    return math.isfinite(float(np.add.reduce(arr, axis=None, dtype=np.float64)))


def _f8_ok_finite(arr: np.ndarray) -> bool:
    return bool(np.isfinite(arr).all())


def _compile_fast(cls: type) -> tuple[Any, Any]:
    fields = _fields_of(cls)
    env: dict[str, Any] = {"_SLOW": _SLOW, "cls": cls, "frombuffer": np.frombuffer,
                           "MAX": MAX_ARRAY_ELEMENTS, "ndarray": np.ndarray,
                           "f4_posinf": _f4_ok_posinf, "f4_finite": _f4_ok_finite,
                           "f8_finite": _f8_ok_finite}
    dec = ["def fast_decode(obj):", "    g = obj.get"]
    enc = ["def fast_encode(msg):", "    out = {}"]
    for i, f in enumerate(fields):
        v = f"v{i}"
        if f.kind in (_K_LIST, _K_MSG, _K_NUMBERS):
            return _compile_generic(cls)
        dec.append(f"    {v} = g({f.wire!r})")
        enc.append(f"    x = msg.{f.name}")
        if f.optional or not f.required:
            dec.append(f"    if {v} is None:")
            dec.append(f"        {v} = {f.default!r}")
            dec.append("    else:")
            ind = "        "
            enc.append("    if x is not None:")
            eind = "        "
        else:
            ind = "    "
            eind = "    "
            enc.append("    if x is None: return None")
        if f.kind == _K_FLOAT:
            dec.append(f"{ind}if type({v}) is not float or {v} - {v} != 0.0: return _SLOW")
            enc.append(f"{eind}out[{f.wire!r}] = float(x)")
        elif f.kind in (_K_INT, _K_STR):
            t = "int" if f.kind == _K_INT else "str"
            dec.append(f"{ind}if type({v}) is not {t}: return _SLOW")
            if f.choices is not None:
                env[f"C{i}"] = f.choices
                dec.append(f"{ind}if {v} not in C{i}: return _SLOW")
            # a vocabulary field may hold a StrEnum member: it travels as its plain value
            enc.append(f"{eind}out[{f.wire!r}] = " + ("str(x)" if f.choices else "x"))
        elif f.kind == _K_LIST:
            return _compile_generic(cls)
        else:
            spec = f.array
            env[f"DT{i}"] = spec.np_dtype
            size = spec.np_dtype.itemsize
            nd = len(spec.shape)
            dec += [f"{ind}if type({v}) is not dict: return _SLOW",
                    f"{ind}sh = {v}.get('shape'); d = {v}.get('data')",
                    f"{ind}if {v}.get('dtype') != {spec.dtype!r} or type(d) is not bytes "
                    f"or type(sh) is not list or len(sh) != {nd}: return _SLOW"]
            count = "1"
            for k, want in enumerate(spec.shape):
                dec.append(f"{ind}n{k} = sh[{k}]")
                if want is None:
                    dec.append(f"{ind}if type(n{k}) is not int or n{k} < 0: return _SLOW")
                else:
                    dec.append(f"{ind}if type(n{k}) is not int or n{k} != {want}: return _SLOW")
                count += f" * n{k}"
            dec += [f"{ind}cnt = {count}",
                    f"{ind}if cnt > MAX or len(d) != cnt * {size}: return _SLOW",
                    f"{ind}{v} = frombuffer(d, dtype=DT{i})"]
            if nd != 1:
                dec.append(f"{ind}{v} = {v}.reshape(sh)")
            if spec.np_dtype.kind == "f":
                check = ("f4_posinf" if spec.allow_posinf else "f4_finite") if size == 4 \
                    else "f8_finite"
                if spec.allow_posinf and size != 4:  # pragma: no cover - no such field yet
                    return _compile_generic(cls)
                dec.append(f"{ind}if not {check}({v}): return _SLOW")
            enc += [f"{eind}if type(x) is not ndarray or x.dtype != DT{i} "
                    f"or not x.flags.c_contiguous: return None",
                    f"{eind}out[{f.wire!r}] = {{'dtype': {spec.dtype!r}, 'shape': list(x.shape), "
                    f"'data': x.tobytes()}}"]
    dec.append("    return cls(" + ", ".join(f"v{i}" for i in range(len(fields))) + ")")
    enc.append("    return out")
    exec("\n".join(dec), env)  # noqa: S102 - code generated from our own dataclass specs
    exec("\n".join(enc), env)  # noqa: S102
    _FAST_DECODERS[cls] = env["fast_decode"]
    _FAST_ENCODERS[cls] = env["fast_encode"]
    return env["fast_decode"], env["fast_encode"]


def _compile_generic(cls: type) -> tuple[Any, Any]:
    def fast_decode(obj: dict[str, Any]) -> Any:
        return _SLOW

    def fast_encode(msg: Any) -> None:
        return None

    _FAST_DECODERS[cls] = fast_decode
    _FAST_ENCODERS[cls] = fast_encode
    return fast_decode, fast_encode


M = TypeVar("M")


def decode(cls: type[M], payload: bytes | bytearray | memoryview,
           limit: limits.Limit = limits.LARGEST) -> M:
    """Decode and validate a payload into message type `cls`, or raise MessageError.

    For the types registered with `accept_json` (Goal, Cancel, Pose2D) a UTF-8 JSON object is
    accepted too. `limit`: the caps of the key it came on (common/limits.py; default the
    loosest).
    """
    name = cls.__name__
    raw = bytes(payload)
    try:
        if cls in _JSON_TYPES and raw.lstrip()[:1] == b"{":
            obj = limits.loads_json(raw, limit)
        else:
            obj = limits.unpack_msgpack(raw, limit)
    except limits.PayloadError as exc:
        raise MessageError(f"{name}: payload {exc}") from None
    try:
        if type(obj) is dict:
            fast = _FAST_DECODERS.get(cls) or _compile_fast(cls)[0]
            msg = fast(obj)
            if msg is not _SLOW:
                return msg
        return _from_plain(cls, obj, name)
    except MessageError:
        raise
    except (TypeError, ValueError) as exc:  # e.g. a __post_init__ consistency check
        raise MessageError(f"{name}: {exc}") from None
