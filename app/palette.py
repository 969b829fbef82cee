"""Colours the scene, the plots and the recording's player share (defined
once here; RGB 0-255). The scene's own colours and their legend are
:data:`app.scene.LEGEND`.

Tendon i has one colour family in every segment: the base segment's tendon
i is :data:`TENDON_COLOURS` [i], and the segments above it are lighter tints
of it, the tip segment's mixed :data:`TIP_TINT` of the way to white."""

from __future__ import annotations

from typing import Sequence, Tuple

__all__ = ["TENDON_COLOURS", "TIP_TINT", "hex_colour", "tendon_colour", "tendon_hex", "tendon_label"]

RGB = Tuple[int, int, int]

#: Tendon i's colour, in the scene and in the tendon-length plot.
TENDON_COLOURS: Tuple[RGB, RGB, RGB] = ((214, 39, 40), (44, 160, 44), (31, 119, 180))
#: How far the tip segment's tendon colours are mixed toward white (0: not at all).
TIP_TINT = 0.55


def hex_colour(rgb: Sequence[int]) -> str:
    """``#rrggbb`` of an RGB triple (0-255)."""
    r, g, b = (int(c) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def tendon_colour(i: int, segment: int = 0, n_segments: int = 1) -> RGB:
    """Tendon ``i`` (0-based, within its segment) of segment ``segment``
    (0-based, base first) of an arm of ``n_segments``: its TENDON_COLOURS
    entry mixed toward white by TIP_TINT * segment / (n_segments - 1)."""
    base = TENDON_COLOURS[i]
    tint = TIP_TINT * segment / (n_segments - 1) if n_segments > 1 else 0.0
    r, g, b = (int(round(c + tint * (255 - c))) for c in base)
    return (r, g, b)


def tendon_hex(i: int, segment: int = 0, n_segments: int = 1) -> str:
    """:func:`tendon_colour` as ``#rrggbb``."""
    return hex_colour(tendon_colour(i, segment, n_segments))


def tendon_label(i: int, segment: int = 0, n_segments: int = 1) -> str:
    """How plots name a tendon: ``l1`` .. ``l3`` for one segment, ``s2 l1``
    (segment 2's tendon 1, both 1-based) for several."""
    return f"l{i + 1}" if n_segments == 1 else f"s{segment + 1} l{i + 1}"
