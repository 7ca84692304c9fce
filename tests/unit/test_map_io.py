"""common.map_io: map_server YAML + PGM/PNG load and save, against hand-made images and the
reference turtlebot3_world map."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from common.grid import make_grid
from common.map_io import (MapFormatError, load_map_yaml, parse_map_yaml, read_pgm, read_png,
                           save_map_yaml)
from tests.support import SHARED_DATA

TB3_MAP = SHARED_DATA / "maps" / "turtlebot3_world" / "map.yaml"


def _png(pixels: np.ndarray, color_type: int, filters: list[int], depth: int = 8) -> bytes:
    """A PNG encoder for the tests, applying the given filter type to each row."""
    h = pixels.shape[0]
    raw_rows = pixels.reshape(h, -1)
    if depth == 16:
        raw_rows = raw_rows.astype(">u2").view(np.uint8).reshape(h, -1)
    raw_rows = raw_rows.astype(np.int64)
    channels = {0: 1, 2: 3, 4: 2, 6: 4}[color_type]
    bpp = channels * depth // 8
    out = bytearray()
    prev = np.zeros(raw_rows.shape[1], dtype=np.int64)
    for r in range(h):
        line, ftype = raw_rows[r], filters[r % len(filters)]
        left = np.concatenate([np.zeros(bpp, np.int64), line[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int64), prev[:-bpp]])
        if ftype == 0:
            enc = line
        elif ftype == 1:
            enc = line - left
        elif ftype == 2:
            enc = line - prev
        elif ftype == 3:
            enc = line - (left + prev) // 2
        else:
            p = left + prev - upleft
            pa, pb, pc = abs(p - left), abs(p - prev), abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, upleft))
            enc = line - pred
        out.append(ftype)
        out += bytes((enc % 256).astype(np.uint8))
        prev = line

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    w = pixels.shape[1]
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth,
                                                               color_type, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(out))) + chunk(b"IEND", b""))


def _write_map(tmp: Path, image_name: str, image_bytes: bytes, **meta: object) -> Path:
    (tmp / image_name).write_bytes(image_bytes)
    fields = {"image": image_name, "resolution": 0.1, "origin": "[1.5, -2.0, 0.0]", "negate": 0,
              "occupied_thresh": 0.65, "free_thresh": 0.196}
    fields.update(meta)
    yaml = tmp / "m.yaml"
    yaml.write_text("".join(f"{k}: {v}\n" for k, v in fields.items()))
    return yaml


def test_parse_flat_yaml_matches_pyyaml() -> None:
    yaml = pytest.importorskip("yaml")
    text = ("image: 'my map.pgm'  # a comment\nresolution: 0.050000\n"
            "origin: [-10.000000, -10.000000, 0.000000]\nnegate: 0\n"
            "occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n")
    assert parse_map_yaml(text) == yaml.safe_load(text)


def test_pgm_p5_flip_and_thresholds(tmp_path: Path) -> None:
    # 2 rows x 4 cols; top image row is the far (high-y) row of the map.
    img = np.array([[0, 254, 205, 100], [254, 254, 0, 170]], dtype=np.uint8)
    pgm = b"P5\n# comment\n4 2\n255\n" + img.tobytes()
    grid = load_map_yaml(_write_map(tmp_path, "m.pgm", pgm))
    assert (grid.width, grid.height, grid.resolution) == (4, 2, 0.1)
    assert (grid.origin_x, grid.origin_y) == (1.5, -2.0)
    # p = (255 - v) / 255: 0 -> 1.0 occ, 254 -> 0.004 free, 205 -> 0.196078 unknown,
    # 100 -> 0.608 unknown, 170 -> 0.333 unknown.
    assert grid.data.tolist() == [[0, 0, 100, -1], [100, 0, -1, -1]]


def test_negate_and_custom_thresholds(tmp_path: Path) -> None:
    img = np.array([[0, 254, 128, 60]], dtype=np.uint8)
    pgm = b"P5 4 1 255\n" + img.tobytes()
    grid = load_map_yaml(_write_map(tmp_path, "m.pgm", pgm, negate=1, occupied_thresh=0.7,
                                    free_thresh=0.3))
    # negate: c -> 255 - c, so p = c / 255: 0 -> 0 free, 254 -> 0.996 occupied, 128 -> 0.502
    # unknown, 60 -> 0.235 free.
    assert grid.data.tolist() == [[0, 100, -1, 0]]


def test_pgm_p2_and_16_bit(tmp_path: Path) -> None:
    p2 = b"P2\n3 1\n# max\n15\n0 15 # trailing\n 8\n"
    assert read_pgm(p2)[..., 0].tolist() == [[0, 255, 136]]
    p5_16 = b"P5\n2 1\n65535\n" + np.array([0, 65535], dtype=">u2").tobytes()
    assert read_pgm(p5_16)[..., 0].tolist() == [[0, 255]]


@pytest.mark.parametrize("color_type,channels", [(0, 1), (4, 2), (2, 3), (6, 4)])
def test_png_every_filter_and_colour_type(color_type: int, channels: int) -> None:
    rng = np.random.default_rng(7)
    pixels = rng.integers(0, 256, size=(10, 9, channels), dtype=np.uint8)
    data = _png(pixels, color_type, filters=[0, 1, 2, 3, 4])
    assert np.array_equal(read_png(data), pixels)


def test_png_16_bit_grey() -> None:
    pixels = np.array([[[0], [65535], [0x8000]]], dtype=np.uint16)
    data = _png(pixels, 0, filters=[4], depth=16)
    assert read_png(data)[..., 0].tolist() == [[0, 255, 128]]


def test_png_rgb_map_averages_channels(tmp_path: Path) -> None:
    # An RGBA image: the mean of R, G, B decides; alpha is ignored in trinary mode.
    px = np.array([[[0, 0, 0, 255], [254, 254, 254, 0], [255, 0, 0, 255]]], dtype=np.uint8)
    grid = load_map_yaml(_write_map(tmp_path, "m.png", _png(px, 6, filters=[1])))
    # mean of (255, 0, 0) = 85 -> p = 0.667 > 0.65: occupied
    assert grid.data.tolist() == [[100, 0, 100]]


def test_bad_files_raise_map_format_error(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match="missing 'image'"):
        load_map_yaml(_write_map(tmp_path, "m.pgm", b"P5 1 1 255\n\x00", image="''"))
    with pytest.raises(MapFormatError, match="resolution"):
        load_map_yaml(_write_map(tmp_path, "m.pgm", b"P5 1 1 255\n\x00", resolution=-1))
    with pytest.raises(MapFormatError, match="PGM data"):
        load_map_yaml(_write_map(tmp_path, "m.pgm", b"P5 3 3 255\n\x00"))
    with pytest.raises(MapFormatError, match="unsupported image"):
        load_map_yaml(_write_map(tmp_path, "m.pgm", b"GIF89a"))
    with pytest.raises(MapFormatError, match="cannot read"):
        load_map_yaml(tmp_path / "absent.yaml")
    with pytest.raises(MapFormatError, match="rotated origin"):
        load_map_yaml(_write_map(tmp_path, "m.pgm", b"P5 1 1 255\n\x00",
                                 origin="[0.0, 0.0, 0.5]"))


def test_save_then_load_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    data = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(17, 23))
    grid = make_grid(data, 0.05, -3.25, 4.5)
    img_path = save_map_yaml(grid, tmp_path / "saved.yaml")
    assert img_path.name == "saved.pgm"
    raw = img_path.read_bytes()
    assert raw.startswith(b"P5")
    back = load_map_yaml(tmp_path / "saved.yaml")
    assert (back.width, back.height, back.resolution) == (23, 17, 0.05)
    assert (back.origin_x, back.origin_y) == (-3.25, 4.5)
    assert np.array_equal(back.data, data)
    # and the pixel values are map_saver's: top image row is the last grid row
    pixels = read_pgm(raw)[..., 0]
    expect = {-1: 205, 0: 254, 100: 0}
    assert pixels[0].tolist() == [expect[int(v)] for v in data[-1]]


def test_save_uses_thresholds_for_intermediate_values(tmp_path: Path) -> None:
    grid = make_grid(np.array([[10, 19, 20, 64, 65, 99]], dtype=np.int8), 0.1, 0.0, 0.0)
    save_map_yaml(grid, tmp_path / "t.yaml")
    assert load_map_yaml(tmp_path / "t.yaml").data.tolist() == [[0, 0, -1, -1, 100, 100]]


@pytest.mark.skipif(not TB3_MAP.exists(), reason=f"reference map absent: {TB3_MAP} "
                    "(../shared/data is not beside this checkout)")
def test_turtlebot3_world_map_counts_match_direct_threshold() -> None:
    grid = load_map_yaml(TB3_MAP)
    data = TB3_MAP.with_name("map.pgm").read_bytes()
    # Direct threshold of the image, independent of the loader's parsing: the header is the
    # four tokens P5, width, height, maxval.
    header_end = data.index(b"255\n") + 4
    img = np.frombuffer(data[header_end:], dtype=np.uint8).reshape(384, 384)
    p = (255.0 - img) / 255.0
    occupied, free = int((p > 0.65).sum()), int((p < 0.196).sum())
    unknown = img.size - occupied - free
    assert (grid.width, grid.height, grid.resolution) == (384, 384, 0.05)
    assert (grid.origin_x, grid.origin_y) == (-10.0, -10.0)
    assert int((grid.data == 100).sum()) == occupied
    assert int((grid.data == 0).sum()) == free
    assert int((grid.data == -1).sum()) == unknown
    assert (occupied, free) == (795, 7939)  # the values of the published map.pgm
    assert np.array_equal(grid.data, np.flipud(np.where(p > 0.65, 100,
                                                        np.where(p < 0.196, 0, -1))))
