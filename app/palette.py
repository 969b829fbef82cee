"""Colours the scene, the plots and the recording's player share (defined
once here; RGB 0-255). The scene's own colours and their legend are
:data:`app.scene.LEGEND`."""

from __future__ import annotations

from typing import Sequence, Tuple

__all__ = ["TENDON_COLOURS", "hex_colour", "tendon_hex"]

RGB = Tuple[int, int, int]

#: Tendon i's colour, in the scene and in the tendon-length plot.
TENDON_COLOURS: Tuple[RGB, RGB, RGB] = ((214, 39, 40), (44, 160, 44), (31, 119, 180))


def hex_colour(rgb: Sequence[int]) -> str:
    """``#rrggbb`` of an RGB triple (0-255)."""
    r, g, b = (int(c) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


def tendon_hex(i: int) -> str:
    """Tendon ``i``'s colour (0-based) as ``#rrggbb``."""
    return hex_colour(TENDON_COLOURS[i])
