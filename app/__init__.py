"""The browser app ``continuum-app``: viser scene, GUI and the live loop thread.

Holds only the user interface and the loop; everything numeric is in
:mod:`continuum` (geometry for drawing in :mod:`continuum.viz`).
"""

from .main import main

__all__ = ["main"]
