"""A session being recorded: the scene in parts, the time series streamed to disk.

What a :class:`Recording` holds in memory is bounded whatever its length:

- the **time series** goes to ``<base>.csv.part`` as ticks arrive (rows of
  :meth:`continuum.recorder.Recorder.csv_rows`, :data:`CHUNK_TICKS` at a time);
  :meth:`Recording.save` turns it into ``<base>.csv`` (one header, every row
  padded to the most obstacles seen) and ``<base>.npz`` read back from it;
- the **scene** (viser's scene serializer, which keeps every message it sees)
  is cut into parts of :data:`SCENE_PART_S` seconds: each finished part is
  written by a saver thread as ``<base>.viser`` + ``<base>.html`` (the first)
  or ``<base>.part<k>.viser`` + ``.html``, each playable on its own (a part
  starts from the whole scene as it was then).

So :meth:`Recording.save` (the Stop button, the duration cap, Ctrl-C or
SIGTERM) only has to compress the last part and finish the files, a few
seconds whatever the length. All methods but :meth:`save` run on the loop
thread.
"""

from __future__ import annotations

import base64
import csv
import logging
import math
import threading
from pathlib import Path
from typing import List, Optional, Tuple

import viser

from continuum.recorder import Recorder, read_csv

__all__ = ["Recording", "DEFAULT_MAX_RECORD_S", "SCENE_PART_S", "CHUNK_TICKS", "scene_files",
           "check_max_record_s"]

log = logging.getLogger("continuum.app")

#: The longest recording (s of simulated time) unless ``--max-record-s`` says otherwise.
DEFAULT_MAX_RECORD_S = 600.0
#: Seconds of scene per .viser/.html part.
SCENE_PART_S = 15.0
#: Ticks kept in memory before their rows are appended to the CSV.
CHUNK_TICKS = 40

#: Where viser's player page carries the recording (base64 of the .viser bytes).
_EMBED_MARK = 'window.__VISER_EMBED_DATA__="'

#: The fields of a CSV row before the per-obstacle ones, and their count per obstacle.
_OBSTACLE_FIELDS = ("x", "y", "z", "radius", "present")
_ABSENT = ("0.0", "0.0", "0.0", "0.0", "0")


def check_max_record_s(value) -> float:
    """A recording cap in seconds: a positive finite number, else ValueError."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"the recording cap must be a number of seconds; got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"the recording cap must be a positive finite number of seconds; got {value!r}")
    return x


def scene_files(serializer: viser.infra.StateSerializer) -> Tuple[bytes, str]:
    """One compression of a scene serializer, as (.viser bytes, player HTML).

    ``as_html()`` serializes the scene and embeds the .viser bytes in the page
    as base64; they are taken back out of it here rather than compressing the
    whole scene a second time with ``serialize()`` (a serializer can be
    serialized only once anyway)."""
    html = serializer.as_html()
    start = html.find(_EMBED_MARK)
    if start < 0:
        raise RuntimeError("viser's player page no longer embeds the recording as expected")
    start += len(_EMBED_MARK)
    end = html.index('"', start)
    return base64.b64decode(html[start:end]), html


class Recording:
    """One recording to ``<base>.*`` of the scene of ``server`` and of the
    ticks given to :meth:`tick`, ``max_s`` s of them at most."""

    def __init__(self, server: viser.ViserServer, base: Path, max_s: float = DEFAULT_MAX_RECORD_S):
        self.base = Path(base)
        self.max_s = check_max_record_s(max_s)
        self._server = server
        self.ticks = 0
        self._elapsed = 0.0
        self._part_elapsed = 0.0
        self.n_obstacles = 0
        """The most obstacles present in any recorded tick (the CSV's obstacle columns)."""
        self._chunk = Recorder()
        self.rows_path = self.base.parent / (self.base.name + ".csv.part")
        self._rows = self.rows_path.open("w", newline="")
        self._writer = csv.writer(self._rows)
        self._n_fixed: Optional[int] = None  # fields of a row before the obstacles
        self._names: Optional[List[str]] = None
        self._part = 1
        self._scene: Optional[viser.infra.StateSerializer] = server.get_scene_serializer()
        self._saved: List[Path] = []
        self._saved_bytes = 0
        self._lock = threading.Lock()
        self._part_savers: List[threading.Thread] = []
        self._errors: List[BaseException] = []
        self._closed = False

    # ---- what the panel shows -----------------------------------------------------
    @property
    def duration(self) -> float:
        """Seconds recorded (simulated time: the sum of the ticks' dt)."""
        return self._elapsed

    @property
    def size(self) -> int:
        """Bytes written so far: the streamed rows and the finished scene parts."""
        with self._lock:
            saved = self._saved_bytes
        try:
            return saved + self.rows_path.stat().st_size
        except OSError:
            return saved

    @property
    def full(self) -> bool:
        """The recording has reached its cap."""
        return self.duration >= self.max_s - 1e-9

    @property
    def buffered_ticks(self) -> int:
        """Ticks of time series held in memory (at most :data:`CHUNK_TICKS`)."""
        return len(self._chunk)

    # ---- the loop thread ------------------------------------------------------------
    def tick(self, tick, dt: float) -> None:
        """Record one tick of ``dt`` s (after its scene updates were sent)."""
        if self._closed:
            raise RuntimeError("the recording is already saved")
        if self._scene is None:  # a new part: it starts from the scene as it is now
            self._scene = self._server.get_scene_serializer()
        self._scene.insert_sleep(dt)
        self._chunk.append(tick)
        self.ticks += 1
        self._elapsed += dt
        self._part_elapsed += dt
        if len(self._chunk) >= CHUNK_TICKS:
            self._write_chunk()
        if self._part_elapsed >= SCENE_PART_S - 1e-9:
            self._next_part()

    def _write_chunk(self) -> None:
        """Append the buffered ticks' CSV rows to the rows file."""
        if not len(self._chunk):
            return
        chunk, self._chunk = self._chunk, Recorder()
        names, rows = chunk.csv_rows()
        m = chunk.n_obstacles()
        if self._names is None:
            self._n_fixed = len(names) - len(_OBSTACLE_FIELDS) * m
            self._names = names[:self._n_fixed]
        self.n_obstacles = max(self.n_obstacles, m)
        self._writer.writerows(rows)
        self._rows.flush()

    def _part_base(self, k: int) -> Path:
        return self.base if k == 1 else self.base.parent / f"{self.base.name}.part{k}"

    def _next_part(self) -> None:
        """Hand the finished scene part to a saver thread; the next tick starts
        a fresh one (none is left registered with the server if none comes)."""
        scene, base = self._scene, self._part_base(self._part)
        self._scene = None
        self._part += 1
        self._part_elapsed = 0.0
        saver = threading.Thread(target=self._save_part, args=(scene, base), name="continuum-scene-part",
                                 daemon=True)
        self._part_savers.append(saver)
        saver.start()

    def _save_part(self, scene, base: Path) -> List[Path]:
        try:
            data, html = scene_files(scene)
            viser_path = base.parent / (base.name + ".viser")
            html_path = base.parent / (base.name + ".html")
            viser_path.write_bytes(data)
            html_path.write_text(html, encoding="utf-8")
            with self._lock:
                self._saved += [viser_path, html_path]
                self._saved_bytes += len(data) + html_path.stat().st_size
            return [viser_path, html_path]
        except Exception as exc:  # reported by save()
            log.exception("saving the scene part %s failed", base)
            with self._lock:
                self._errors.append(exc)
            return []

    # ---- the end ---------------------------------------------------------------------
    def save(self) -> List[Path]:
        """Finish every file; returns them (scene parts in order, .csv, .npz).
        Raises the first error met while writing (after writing what it could)."""
        if self._closed:
            raise RuntimeError("the recording is already saved")
        self._closed = True
        self._write_chunk()
        self._rows.close()
        if self._scene is not None:
            scene, self._scene = self._scene, None
            self._save_part(scene, self._part_base(self._part))
        for saver in self._part_savers:
            saver.join()
        paths = sorted(self._saved, key=lambda p: (self._part_number(p), p.suffix != ".viser"))
        if self.ticks:
            csv_path = self.base.parent / (self.base.name + ".csv")
            self._finish_csv(csv_path)
            npz_path = self.base.parent / (self.base.name + ".npz")
            self._write_npz(csv_path, npz_path)
            paths += [csv_path, npz_path]
        self.rows_path.unlink(missing_ok=True)
        if self._errors:
            raise self._errors[0]
        return paths

    def _part_number(self, path: Path) -> int:
        stem = path.name[len(self.base.name):]
        return int(stem.split(".")[1][4:]) if stem.startswith(".part") else 1

    def _finish_csv(self, path: Path) -> None:
        """The header for :attr:`n_obstacles` obstacles, then every streamed row
        padded with absent obstacles to that many."""
        m = self.n_obstacles
        header = list(self._names) + [f"obstacle_{j + 1}_{f}" for j in range(m) for f in _OBSTACLE_FIELDS]
        with self.rows_path.open(newline="") as src, path.open("w", newline="") as dst:
            writer = csv.writer(dst)
            writer.writerow(header)
            for row in csv.reader(src):
                missing = m - (len(row) - self._n_fixed) // len(_OBSTACLE_FIELDS)
                writer.writerow(row + list(_ABSENT) * missing if missing else row)

    @staticmethod
    def _write_npz(csv_path: Path, npz_path: Path) -> None:
        import numpy as np

        np.savez_compressed(npz_path, **read_csv(csv_path))
