"""A check that a picture shows data. A PNG's size says nothing: a blank figure with axes,
grid and title is over 5000 bytes, has hundreds of grey levels (anti-aliased text) and 5 %
non-white pixels. Every picture of the report draws its data in colour (routes, SoC lines,
state bars, the congestion scale, the sites) and its frame in black and grey, so the check
counts coloured pixels."""

from __future__ import annotations

import pathlib

#: A pixel is coloured when its channels differ by more than this (grey ones do not).
CHROMA = 0.15


def coloured_share(path: pathlib.Path) -> float:
    """The share of coloured (not black, white or grey) pixels of the PNG at ``path``."""
    from matplotlib import image

    pixels = image.imread(path)[..., :3]
    return float(((pixels.max(axis=-1) - pixels.min(axis=-1)) > CHROMA).mean())


def assert_drawn(path: pathlib.Path, *, min_share: float = 0.001) -> None:
    """``path`` is a PNG showing data: at least ``min_share`` of its pixels coloured (a blank
    or frame-only figure has none)."""
    data = pathlib.Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    share = coloured_share(path)
    assert share >= min_share, f"{path}: {share:.4%} coloured pixels, a blank picture?"
