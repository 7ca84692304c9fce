"""Input caps: how much a payload on each key may weigh, and decoders that respect it.

Anyone on the bus can put anything on any key (unless the bus is locked, docs/reliability.md),
so every payload is bounded before it costs memory or CPU:

1. **bytes per key**, checked before decoding (`check_size`): `KEY_LIMITS` gives each key of the
   contract a class (`bulk` maps, `stream` sensor data, `state` small periodic messages,
   `command` user and control inputs) and a byte cap; a key outside the contract gets `DEFAULT`;
2. **MessagePack structure** (`unpack_msgpack`): before unpacking a payload of more than
   `SCAN_MIN_BYTES`, one pass over the bytes (no object is built; each header is read and each
   string or binary skipped by its length) bounds the nesting depth (`MAX_DEPTH`) and the total
   number of container entries (``max_items``: array items plus map pairs); then
   ``msgpack.unpackb`` runs with its own limits
   set (``max_str_len``, ``max_bin_len`` = the byte cap, ``max_array_len`` = ``max_map_len`` =
   ``max_items``, ``max_ext_len`` 0). The byte cap plays the part of msgpack's
   ``max_buffer_size`` (a streaming `Unpacker` option; ``unpackb`` has the whole buffer). So a
   payload allocates at most about 64 bytes of Python objects per entry allowed (``max_items``,
   or 2048 below `SCAN_MIN_BYTES`), however it is shaped: 2 MB of empty maps on a command key
   never reaches the unpacker, nor on a map key (which the pre-scan stops at 256 entries);
3. **JSON** (`loads_json`, for the user-facing messages): the depth is measured first by a loop
   over the brackets (strings skipped), never by recursion; integers of more than
   `MAX_INT_DIGITS` digits and floats written with more than `MAX_FLOAT_CHARS` characters are
   refused while parsing (``1e999``, ``NaN`` and ``Infinity`` parse to inf / nan, which the
   message's validation refuses naming the field).

Every refusal raises `PayloadError` (a ValueError) whose text says what was wrong and what the
limit is; `common.messages.decode` turns it into a MessageError, and the runtime drops the sample
with one rate-limited log line naming the key. Numbers: docs/reliability.md.
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass
from typing import Any

import msgpack

KIB = 1024
MIB = 1024 * KIB
MAX_DEPTH = 16
"""Deepest nesting of arrays/maps in any message (the contract's deepest is 3: Goal.via)."""
MAX_STR_BYTES = 16 * KIB
"""Longest string (ids, reasons, dtype names)."""
MAX_INT_DIGITS = 24
"""Longest JSON integer literal (an int64 has 19 digits)."""
MAX_FLOAT_CHARS = 64
"""Longest JSON float literal."""
SCAN_MIN_BYTES = 2 * KIB
"""MessagePack payloads up to this size skip the structure pass (it costs ~3 us on a 360-beam
scan, twice the unpacking): they cannot hold more than 2048 objects (~130 kB of Python objects
at worst), msgpack itself refuses nesting beyond 1024 levels, and its per-container limits still
apply."""


class PayloadError(ValueError):
    """A payload refused before or while decoding: too big, too deep, too many items, bad
    numbers. The text says which limit."""


@dataclass(frozen=True)
class Limit:
    """The caps of one key: `max_bytes` of payload, `max_items` container entries in total."""

    kind: str
    max_bytes: int
    max_items: int


BULK_GRID = Limit("bulk", 24 * MIB, 256)
"""OccupancyGrid: a 4096 x 4096 grid (16 MiB of cells, messages.MAX_ARRAY_ELEMENTS) plus slack."""
BULK_LIST = Limit("bulk", 2 * MIB, 65_536)
"""A list of small records (the landmark map)."""
STREAM_ARRAY = Limit("stream", 8 * MIB, 256)
"""One array and a few scalars (a scan, a path of up to ~500 000 points)."""
STREAM_LIST = Limit("stream", 256 * KIB, 16_384)
"""A list of small records at sensor rate (landmark observations, actors)."""
STATE = Limit("state", 16 * KIB, 64)
"""A small periodic message (clock, odom, pose, wheels, nav/status, controller/state)."""
COMMAND = Limit("command", 4 * KIB, 64)
"""A small input that moves the robot or a goal (cmd_vel, cancel, initialpose, behavior)."""
GOAL = Limit("command", 64 * KIB, 8_192)
"""A goal: room for `via` (up to 1024 waypoints, messages.NumbersSpec.max_items)."""
DEFAULT = Limit("other", 64 * KIB, 4_096)
"""A key outside the contract."""

KEY_LIMITS: dict[str, Limit] = {
    "map": BULK_GRID,
    "costmap": BULK_GRID,
    "landmark_map": BULK_LIST,
    "scan": STREAM_ARRAY,
    "path": STREAM_ARRAY,
    "controller/zones": STREAM_ARRAY,  # two outlines (navstack extension, 5 Hz)
    "planner/plan": STREAM_ARRAY,  # a PlanRequest asks, a Path (or a PlanFailure) answers
    "landmarks": STREAM_LIST,
    "sim/actors": STREAM_LIST,
    "clock": STATE,
    "odom": STATE,
    "pose": STATE,
    "wheels": STATE,
    "sim/truth": STATE,
    "sim/collision": STATE,
    "controller/state": STATE,
    "nav/status": STATE,
    "mapping/correction": STATE,
    "goal": GOAL,
    "goal/cancel": COMMAND,
    "initialpose": COMMAND,
    "cmd_vel": COMMAND,
    "controller/behavior": COMMAND,
    "planner/clear": COMMAND,
}
"""The caps of every key of the contract, by the key without its namespace chunk."""

KEY_DEPTHS: dict[str, int] = {
    "clock": 100,       # 100 Hz
    "odom": 100,        # 50 Hz; localization integrates each, so two seconds of it
    "wheels": 50,       # 50 Hz
    "pose": 50,         # 50 Hz (one per odometry step)
    "sim/truth": 50,    # 50 Hz
    "scan": 5,          # 5 Hz
    "landmarks": 10,    # 10 Hz
    "sim/actors": 10,   # 10 Hz
    "controller/zones": 5,  # 5 Hz
    "map": 1,           # latched: only the newest matters
    "costmap": 1,
    "landmark_map": 1,
}
"""How many messages of a stream may wait in a service's executor queue (ROS's KEEP_LAST
history depth, by the key after `<ns>/`): about one second of sim time at the rate the stack
publishes it, then the oldest waiting one is dropped for the newest. A key not named here keeps
every message (ROS's KEEP_ALL): the commands and events (goal, cancel, path, behavior,
initialpose, controller/state, nav/status, sim/collision), each of which changes what a service
does, and every key outside the contract. docs/reliability.md, "The executor queue"."""


def contract_key(key: str) -> str:
    """A key without its namespace chunk (``tb3/cmd_vel`` -> ``cmd_vel``), as the tables of
    this module name it."""
    return key.partition("/")[2]


def queue_depth(key: str) -> int | None:
    """How many messages of `key` (``tb3/pose``) may wait in an executor queue; None: all."""
    return KEY_DEPTHS.get(contract_key(key))


LARGEST = Limit("any", max(v.max_bytes for v in KEY_LIMITS.values()),
                max(v.max_items for v in KEY_LIMITS.values()))
"""What `decode` applies when no key is known (a tool decoding a file): the loosest caps."""


def for_key(key: str) -> Limit:
    """The caps of a key (``tb3/cmd_vel``): the namespace is the first chunk."""
    return KEY_LIMITS.get(contract_key(key), DEFAULT)


def check_size(key: str, size: int) -> Limit:
    """The caps of `key`; PayloadError when a payload of `size` bytes is over its byte cap."""
    limit = for_key(key)
    if size > limit.max_bytes:
        raise PayloadError(f"payload is {size} bytes, more than the {limit.max_bytes} a "
                           f"{limit.kind} key allows (not decoded)")
    return limit


# --------------------------------------------------------------------------------------------
# MessagePack
# --------------------------------------------------------------------------------------------

# For each first byte: (kind, n). kind 0: a scalar of n more bytes; 1: a string/bin/ext whose
# length takes n bytes (ext: one type byte more, kind 5); 2: a fixarray/fixmap header (count in
# the byte; n=1 array, n=2 map); 3: an array of count in n bytes; 4: a map of count in n bytes;
# -1: never used.
_HEAD: list[tuple[int, int]] = [(-1, 0)] * 256
for _b in range(0x00, 0x80):
    _HEAD[_b] = (0, 0)
for _b in range(0xE0, 0x100):
    _HEAD[_b] = (0, 0)
for _b in range(0x80, 0x90):
    _HEAD[_b] = (2, 2)
for _b in range(0x90, 0xA0):
    _HEAD[_b] = (2, 1)
for _b in range(0xA0, 0xC0):
    _HEAD[_b] = (6, 0)  # fixstr: length in the low 5 bits
for _b, _v in {0xC0: (0, 0), 0xC2: (0, 0), 0xC3: (0, 0), 0xC4: (1, 1), 0xC5: (1, 2),
               0xC6: (1, 4), 0xC7: (5, 1), 0xC8: (5, 2), 0xC9: (5, 4), 0xCA: (0, 4),
               0xCB: (0, 8), 0xCC: (0, 1), 0xCD: (0, 2), 0xCE: (0, 4), 0xCF: (0, 8),
               0xD0: (0, 1), 0xD1: (0, 2), 0xD2: (0, 4), 0xD3: (0, 8), 0xD4: (0, 2),
               0xD5: (0, 3), 0xD6: (0, 5), 0xD7: (0, 9), 0xD8: (0, 17), 0xD9: (1, 1),
               0xDA: (1, 2), 0xDB: (1, 4), 0xDC: (3, 2), 0xDD: (3, 4), 0xDE: (4, 2),
               0xDF: (4, 4)}.items():
    _HEAD[_b] = _v
_UINT = {1: struct.Struct(">B").unpack_from, 2: struct.Struct(">H").unpack_from,
         4: struct.Struct(">I").unpack_from}


def scan_msgpack(raw: bytes, max_items: int, max_depth: int = MAX_DEPTH) -> None:
    """Walk the MessagePack headers of `raw` without building anything; PayloadError when the
    nesting is deeper than `max_depth` or the containers hold more than `max_items` entries in
    all (array items + map pairs). Truncated or malformed input is left to the unpacker."""
    n = len(raw)
    pos = 0
    items = 0
    stack: list[int] = []  # objects still to read in each open container
    left = 1  # objects still to read at this level (the top level holds one)
    head = _HEAD
    while True:
        if left == 0:
            if not stack:
                return
            left = stack.pop()
            continue
        if pos >= n:
            return  # truncated: msgpack says so
        b = raw[pos]
        kind, size = head[b]
        pos += 1
        left -= 1
        if kind == 0:
            pos += size
            continue
        if kind == 6:
            pos += b & 0x1F
            continue
        if kind == 1 or kind == 5:
            if pos + size > n:
                return
            length = _UINT[size](raw, pos)[0]
            pos += size + length + (kind == 5)
            continue
        if kind == 2:
            count = (b & 0x0F) * size
        elif kind == 3 or kind == 4:
            if pos + size > n:
                return
            count = _UINT[size](raw, pos)[0] * (2 if kind == 4 else 1)
            pos += size
        else:
            return  # 0xc1: msgpack raises FormatError
        entries = count // 2 if kind == 4 or (kind == 2 and size == 2) else count
        items += entries
        if items > max_items:
            raise PayloadError(f"holds more than {max_items} array items / map entries in all")
        if count:
            if len(stack) + 1 > max_depth:
                raise PayloadError(f"nests deeper than {max_depth} levels")
            stack.append(left)
            left = count


def unpack_msgpack(raw: bytes, limit: Limit = LARGEST) -> Any:
    """``msgpack.unpackb`` within `limit` (and `MAX_DEPTH`); PayloadError on any failure."""
    if len(raw) > limit.max_bytes:
        raise PayloadError(f"is {len(raw)} bytes, more than the {limit.max_bytes} allowed")
    if len(raw) > SCAN_MIN_BYTES:
        scan_msgpack(raw, limit.max_items)
    try:
        return msgpack.unpackb(raw, raw=False, strict_map_key=True,
                               max_str_len=min(MAX_STR_BYTES, limit.max_bytes),
                               max_bin_len=limit.max_bytes, max_array_len=limit.max_items,
                               max_map_len=limit.max_items, max_ext_len=0)
    except Exception as exc:  # msgpack raises several unrelated types
        raise PayloadError(f"is not MessagePack ({type(exc).__name__}: {exc})") from None


# --------------------------------------------------------------------------------------------
# JSON
# --------------------------------------------------------------------------------------------

_JSON_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]')


def json_depth(text: str) -> int:
    """The deepest nesting of `text`'s arrays and objects, by a loop (strings skipped)."""
    depth = deepest = 0
    for match in _JSON_TOKENS.finditer(text):
        c = match.group()
        if c == "[" or c == "{":
            depth += 1
            if depth > deepest:
                deepest = depth
        elif c == "]" or c == "}":
            depth -= 1
    return deepest


def _parse_int(s: str) -> int:
    digits = len(s) - (s[0] == "-")
    if digits > MAX_INT_DIGITS:
        raise PayloadError(f"has an integer of {digits} digits (at most {MAX_INT_DIGITS})")
    return int(s)


def _parse_float(s: str) -> float:
    if len(s) > MAX_FLOAT_CHARS:
        raise PayloadError(f"has a number written with {len(s)} characters "
                           f"(at most {MAX_FLOAT_CHARS})")
    return float(s)  # 1e999 is inf, NaN is nan: the message's validation names the field


def loads_json(raw: bytes, limit: Limit = LARGEST) -> Any:
    """``json.loads`` of UTF-8 `raw` within `limit`, `MAX_DEPTH`, and the number bounds."""
    if len(raw) > limit.max_bytes:
        raise PayloadError(f"is {len(raw)} bytes, more than the {limit.max_bytes} allowed")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise PayloadError(f"is not UTF-8 ({exc})") from None
    if json_depth(text) > MAX_DEPTH:
        raise PayloadError(f"nests deeper than {MAX_DEPTH} levels (JSON)")
    try:
        return json.loads(text, parse_int=_parse_int, parse_float=_parse_float)
    except PayloadError:
        raise
    except Exception as exc:  # JSONDecodeError, and anything else the parser may raise
        raise PayloadError(f"is not valid JSON ({exc})") from None


def describe(exc: BaseException) -> str:
    """One line for a decode failure: the text of a PayloadError or MessageError (ValueErrors
    that say what was wrong), the type and text of anything else (a RecursionError, ...)."""
    if isinstance(exc, ValueError) and type(exc) is not ValueError:
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
