"""The scene in a real headless Chromium: gizmo-free screenshots and the
keyboard shortcuts. Waits count events with generous deadlines; no assertion
is about time."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.e2e


def pixels(path) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(path.read_bytes())).convert("RGB")).astype(int)


def changed(a: np.ndarray, b: np.ndarray) -> int:
    """How many pixels differ by more than a little between two images of one size."""
    return int(np.count_nonzero(np.abs(a - b).max(axis=-1) > 24))


def test_a_screenshot_without_gizmos_differs_from_one_with_them(page, app):
    app.set_param(paused=True)
    k = app.ticks
    page.wait(1.0)
    assert app.ticks <= k + 1  # paused: the scene stands still between the shots
    app.screenshot(page.client, timeout=90)  # a first render (a software renderer warms up)
    app.set_param(clean_screenshots=False)
    try:
        # a baseline of two shots with gizmos that agree: the browser may still be
        # settling the camera or the last scene update when the first ones are taken
        with_gizmos = pixels(app.screenshot(page.client, timeout=90))
        for _ in range(4):
            with_again = pixels(app.screenshot(page.client, timeout=90))
            if changed(with_gizmos, with_again) < 200:
                break
            with_gizmos = with_again
        app.set_param(clean_screenshots=True)
        clean = pixels(app.screenshot(page.client, timeout=90))
    finally:
        app.set_param(clean_screenshots=True, paused=False)
    assert app.scene.gizmos.visible  # restored after the renders
    same, differ = changed(with_gizmos, with_again), changed(clean, with_gizmos)
    print(f"\npixels changed: with vs with {same}, clean vs with gizmos {differ} of {clean[..., 0].size}")
    assert differ > 200 and differ > 5 * same


def test_the_space_key_pauses_and_runs(page, app):
    app.set_param(paused=False)
    page.wait_until(lambda: not app._applied.paused, 30, "the app to run")
    page.page.mouse.click(5, page.page.viewport_size["height"] - 5)  # focus the page, away from the panel
    page.page.keyboard.press("Space")
    page.wait_until(lambda: app.controls.settings.paused, 60, "space to pause")
    page.wait_until(lambda: app.gui.pause.value, 10, "the Pause box to show it")
    page.page.keyboard.press("Space")
    page.wait_until(lambda: not app.controls.settings.paused, 60, "space to run again")
