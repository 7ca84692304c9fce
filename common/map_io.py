"""ROS map_server maps (YAML + PGM/PNG): load into an `OccupancyGrid`, save one back.

The format is the one of ROS ``map_server`` / Nav2 ``nav2_map_server``: a flat YAML file ::

    image: map.pgm            # relative to the YAML file
    resolution: 0.05          # m/cell
    origin: [-10.0, -10.0, 0.0]   # world pose (x, y, yaw) of the image's lower-left pixel corner
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    mode: trinary             # optional: trinary (default), scale or raw

and a greyscale image. For each pixel the loader takes the mean of the colour channels ``c``
(alpha excluded), ``c <- 255 - c`` when ``negate``, and the occupancy probability
``p = (255 - c) / 255``. In ``trinary`` mode the cell is 100 (occupied) when
``p > occupied_thresh``, 0 (free) when ``p < free_thresh`` and -1 (unknown) otherwise; ``scale``
maps the band in between linearly onto 1..99 (unknown where the pixel is transparent); ``raw``
keeps the pixel value (values above 100 become -1). Image row 0 is the top of the map, so the
grid is the image flipped vertically: grid row 0 lies at ``origin_y`` (as map_server does).

No imaging or YAML library is needed: PGM (P5 binary, 8 or 16 bit, and P2 ASCII) and PNG
(8/16-bit grey, grey+alpha, RGB, RGBA; non-interlaced) are parsed here with the standard
library's zlib. Every problem raises `MapFormatError` naming the file.

`save_map_yaml(grid, path)` writes the YAML and a P5 PGM beside it with map_saver's standard
values: 0 for occupied (value >= 65), 254 for free (0 <= value <= 19), 205 for unknown, and
thresholds 0.65 / 0.196, so a saved map loads back to the same -1/0/100 cells.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np

from common.grid import make_grid
from common.messages import OccupancyGrid

DEFAULT_OCCUPIED_THRESH = 0.65
DEFAULT_FREE_THRESH = 0.196
PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN = 0, 254, 205
MODES = ("trinary", "scale", "raw")


class MapFormatError(ValueError):
    """A map YAML or image that cannot be read; the text names the file and the problem."""


# --------------------------------------------------------------------------------------------
# The flat map_server YAML
# --------------------------------------------------------------------------------------------

def _scalar(text: str) -> object:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _strip_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def parse_map_yaml(text: str, where: str = "map yaml") -> dict[str, object]:
    """Parse the flat ``key: value`` YAML of a map_server map (scalars and ``[a, b, c]`` lists)."""
    out: dict[str, object] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = _strip_comment(raw).strip()
        if not line or line == "---":
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise MapFormatError(f"{where}:{n}: expected 'key: value', got {raw!r}")
        value = value.strip()
        if value.startswith("["):
            if not value.endswith("]"):
                raise MapFormatError(f"{where}:{n}: unterminated list {value!r}")
            inner = value[1:-1].strip()
            out[key.strip()] = [_scalar(v) for v in inner.split(",")] if inner else []
        else:
            out[key.strip()] = _scalar(value)
    return out


def _number(meta: dict[str, object], key: str, where: str, default: float | None = None) -> float:
    value = meta.get(key, default)
    if value is None:
        raise MapFormatError(f"{where}: missing '{key}'")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapFormatError(f"{where}: '{key}' must be a finite number, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------------------------
# Images: PGM and PNG -> uint8/uint16 array [rows, cols, channels]
# --------------------------------------------------------------------------------------------

def _pgm_tokens(data: bytes, count: int, where: str) -> tuple[list[bytes], int]:
    """The first `count` whitespace-separated header tokens (comments skipped) and the offset
    just past the single whitespace byte that ends the last one."""
    tokens: list[bytes] = []
    i, n = 0, len(data)
    while len(tokens) < count:
        while i < n and data[i:i + 1].isspace():
            i += 1
        if i < n and data[i:i + 1] == b"#":
            while i < n and data[i:i + 1] not in (b"\n", b"\r"):
                i += 1
            continue
        start = i
        while i < n and not data[i:i + 1].isspace() and data[i:i + 1] != b"#":
            i += 1
        if start == i:
            raise MapFormatError(f"{where}: truncated PGM header")
        tokens.append(data[start:i])
    return tokens, i + 1


def read_pgm(data: bytes, where: str = "pgm") -> np.ndarray:
    """A P5 (binary, 8/16 bit) or P2 (ASCII) PGM as an array [rows, cols, 1] (8-bit scaled)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise MapFormatError(f"{where}: not a PGM file (magic {magic!r})")
    tokens, offset = _pgm_tokens(data, 4, where)
    try:
        width, height, maxval = (int(t) for t in tokens[1:4])
    except ValueError:
        raise MapFormatError(f"{where}: bad PGM header {tokens!r}") from None
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise MapFormatError(f"{where}: bad PGM size {width}x{height} maxval {maxval}")
    count = width * height
    if magic == b"P5":
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        body = data[offset:offset + count * dtype.itemsize]
        if len(body) != count * dtype.itemsize:
            raise MapFormatError(f"{where}: PGM data has {len(body)} bytes, expected "
                                 f"{count * dtype.itemsize}")
        values = np.frombuffer(body, dtype=dtype).astype(np.int64)
    else:
        words = _strip_pgm_comments(data[offset:]).split()
        if len(words) < count:
            raise MapFormatError(f"{where}: P2 data has {len(words)} values, expected {count}")
        try:
            values = np.array([int(w) for w in words[:count]], dtype=np.int64)
        except ValueError:
            raise MapFormatError(f"{where}: P2 data is not all integers") from None
    if values.max(initial=0) > maxval:
        raise MapFormatError(f"{where}: a pixel exceeds maxval {maxval}")
    if maxval != 255:
        values = np.rint(values * (255.0 / maxval)).astype(np.int64)
    return values.astype(np.uint8).reshape(height, width, 1)


def _strip_pgm_comments(body: bytes) -> bytes:
    return b"\n".join(line.split(b"#", 1)[0] for line in body.splitlines())


_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    if pa <= pb and pa <= pc:
        return a
    return b if pb <= pc else c


def _unfilter(raw: bytes, height: int, stride: int, bpp: int, where: str) -> np.ndarray:
    """Undo PNG's per-row filters (RFC 2083 section 6); returns bytes as [height, stride]."""
    if len(raw) != height * (stride + 1):
        raise MapFormatError(f"{where}: PNG data has {len(raw)} bytes, expected "
                             f"{height * (stride + 1)}")
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, stride + 1)
    out = np.zeros((height, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for r in range(height):
        ftype, line = int(rows[r, 0]), rows[r, 1:]
        if ftype == 0:
            cur = line.copy()
        elif ftype == 2:  # Up
            cur = line + prev
        elif ftype == 1:  # Sub: a running sum per byte lane, modulo 256
            lanes = np.zeros(stride + (-stride) % bpp, dtype=np.int64)
            lanes[:stride] = line
            cur = (np.cumsum(lanes.reshape(-1, bpp), axis=0).reshape(-1)[:stride] % 256
                   ).astype(np.uint8)
        elif ftype in (3, 4):  # Average, Paeth: sequential by nature
            cur_l = bytearray(stride)
            line_l, prev_l = line.tolist(), prev.tolist()
            for i in range(stride):
                a = cur_l[i - bpp] if i >= bpp else 0
                b = prev_l[i]
                if ftype == 3:
                    pred = (a + b) >> 1
                else:
                    pred = _paeth(a, b, prev_l[i - bpp] if i >= bpp else 0)
                cur_l[i] = (line_l[i] + pred) & 0xFF
            cur = np.frombuffer(bytes(cur_l), dtype=np.uint8)
        else:
            raise MapFormatError(f"{where}: bad PNG filter type {ftype} in row {r}")
        out[r] = cur
        prev = out[r]
    return out


def read_png(data: bytes, where: str = "png") -> np.ndarray:
    """An 8/16-bit grey, grey+alpha, RGB or RGBA PNG as uint8 array [rows, cols, channels]."""
    if not data.startswith(_PNG_MAGIC):
        raise MapFormatError(f"{where}: not a PNG file")
    pos, header, idat = len(_PNG_MAGIC), None, []
    while pos + 8 <= len(data):
        length, ctype = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length:
            raise MapFormatError(f"{where}: truncated PNG chunk {ctype!r}")
        pos += 12 + length
        if ctype == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif ctype == b"IDAT":
            idat.append(body)
        elif ctype == b"IEND":
            break
    if header is None:
        raise MapFormatError(f"{where}: PNG has no IHDR chunk")
    width, height, depth, color, _comp, _filt, interlace = header
    if color not in _PNG_CHANNELS:
        raise MapFormatError(f"{where}: PNG colour type {color} (palette) is not supported; "
                             "save the map as greyscale")
    if depth not in (8, 16):
        raise MapFormatError(f"{where}: PNG bit depth {depth} is not supported (8 or 16)")
    if interlace:
        raise MapFormatError(f"{where}: interlaced PNG is not supported")
    channels = _PNG_CHANNELS[color]
    bpp = channels * depth // 8
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as exc:
        raise MapFormatError(f"{where}: PNG data does not decompress ({exc})") from None
    rows = _unfilter(raw, height, width * bpp, bpp, where)
    if depth == 16:
        wide = rows.reshape(height, width * channels, 2).astype(np.uint16)
        rows = ((wide[..., 0] << 8 | wide[..., 1]) >> 8).astype(np.uint8)
    return rows.reshape(height, width, channels)


def read_image(path: Path) -> np.ndarray:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MapFormatError(f"{path}: cannot read ({exc.strerror})") from None
    if data.startswith(_PNG_MAGIC):
        return read_png(data, str(path))
    if data[:2] in (b"P5", b"P2"):
        return read_pgm(data, str(path))
    raise MapFormatError(f"{path}: unsupported image format (PGM P5/P2 or PNG expected)")


# --------------------------------------------------------------------------------------------
# Load and save
# --------------------------------------------------------------------------------------------

def image_to_cells(img: np.ndarray, occupied_thresh: float, free_thresh: float,
                   negate: bool = False, mode: str = "trinary") -> np.ndarray:
    """map_server's pixel rule: uint8 image [rows, cols, channels] -> int8 cells, same layout
    (not yet flipped)."""
    channels = img.shape[2]
    has_alpha = channels in (2, 4)
    colour = img[..., : channels - 1] if has_alpha else img
    if mode == "raw":
        value = colour.astype(np.int64).sum(axis=2) // colour.shape[2]
        return np.where(value > 100, -1, value).astype(np.int8)
    avg = colour.astype(np.float64).mean(axis=2)
    if negate:
        avg = 255.0 - avg
    occ = (255.0 - avg) / 255.0
    cells = np.full(avg.shape, -1, dtype=np.int8)
    if mode == "scale":
        band = (occ - free_thresh) / (occupied_thresh - free_thresh)
        scaled = np.clip(np.rint(1 + 98 * band), 1, 99).astype(np.int8)
        opaque = img[..., -1] == 255 if has_alpha else np.ones(avg.shape, dtype=bool)
        cells = np.where(opaque, scaled, np.int8(-1)).astype(np.int8)
    cells[occ > occupied_thresh] = 100
    cells[occ < free_thresh] = 0
    return cells


def load_map_yaml(path: str | Path) -> OccupancyGrid:
    """Load a map_server map: the YAML file and the image it names (relative to the YAML)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MapFormatError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MapFormatError(f"{path}: not a UTF-8 text file") from None
    where = str(path)
    meta = parse_map_yaml(text, where)
    image = meta.get("image")
    if not isinstance(image, str) or not image:
        raise MapFormatError(f"{where}: missing 'image'")
    resolution = _number(meta, "resolution", where)
    if resolution <= 0:
        raise MapFormatError(f"{where}: 'resolution' must be > 0, got {resolution}")
    origin = meta.get("origin")
    if (not isinstance(origin, list) or len(origin) not in (2, 3)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in origin)):
        raise MapFormatError(f"{where}: 'origin' must be [x, y, yaw], got {origin!r}")
    if len(origin) == 3 and abs(float(origin[2])) > 1e-9:
        raise MapFormatError(f"{where}: a rotated origin (yaw {origin[2]}) is not supported")
    occ_th = _number(meta, "occupied_thresh", where, DEFAULT_OCCUPIED_THRESH)
    free_th = _number(meta, "free_thresh", where, DEFAULT_FREE_THRESH)
    if not 0.0 <= free_th <= occ_th <= 1.0:
        raise MapFormatError(f"{where}: need 0 <= free_thresh <= occupied_thresh <= 1, got "
                             f"{free_th} and {occ_th}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise MapFormatError(f"{where}: 'negate' must be 0 or 1, got {negate!r}")
    mode = str(meta.get("mode", "trinary")).lower()
    if mode not in MODES:
        raise MapFormatError(f"{where}: 'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    img_path = Path(image) if Path(image).is_absolute() else path.parent / image
    img = read_image(img_path)
    cells = image_to_cells(img, occ_th, free_th, bool(negate), mode)
    return make_grid(np.flipud(cells), resolution, float(origin[0]), float(origin[1]))


def grid_to_pgm_values(data: np.ndarray, occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
                       free_thresh: float = DEFAULT_FREE_THRESH) -> np.ndarray:
    """Cells -> map_saver pixel values: 0 occupied, 254 free, 205 unknown or in between."""
    data = np.asarray(data, dtype=np.int16)
    out = np.full(data.shape, PGM_UNKNOWN, dtype=np.uint8)
    out[(data >= 0) & (data <= math.floor(free_thresh * 100))] = PGM_FREE
    out[data >= math.ceil(occupied_thresh * 100)] = PGM_OCCUPIED
    return out


def save_map_yaml(grid: OccupancyGrid, path_yaml: str | Path) -> Path:
    """Write `grid` as a map_server map: ``path_yaml`` and a P5 PGM of the same stem beside it.

    Returns the image path. The image is the grid flipped vertically (row 0 at the top).
    """
    path_yaml = Path(path_yaml)
    img_path = path_yaml.with_suffix(".pgm")
    pixels = np.flipud(grid_to_pgm_values(grid.data))
    header = (f"P5\n# CREATOR: navstack map_io {grid.resolution:.3f} m/pix\n"
              f"{grid.width} {grid.height}\n255\n").encode("ascii")
    img_path.write_bytes(header + np.ascontiguousarray(pixels).tobytes())
    path_yaml.write_text(
        f"image: {img_path.name}\n"
        f"mode: trinary\n"
        f"resolution: {grid.resolution!r}\n"
        f"origin: [{grid.origin_x!r}, {grid.origin_y!r}, 0.0]\n"
        f"negate: 0\n"
        f"occupied_thresh: {DEFAULT_OCCUPIED_THRESH}\n"
        f"free_thresh: {DEFAULT_FREE_THRESH}\n", encoding="utf-8")
    return img_path
