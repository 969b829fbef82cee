"""The recording's player page: viser's self-contained player with a side
panel that shows the scene's legend and the recorded time series, with a
cursor that follows the player's timeline.

viser's ``as_html()`` page is its web client with the recording embedded;
its playback bar holds a slider whose ``aria-valuenow`` is the player's
current time (s from the start of the part). :func:`player_html` adds to
that same page, before ``</body>``: a stylesheet that narrows the player to
leave room on the right, the panel (the legend as HTML, the plots as inline
SVG drawn from the embedded series), and a small script that reads the
slider each animation frame and moves the cursor. Nothing is fetched: the
page stays one file that opens from disk.
"""

from __future__ import annotations

import html as html_lib
import json
import math
from typing import List, NamedTuple, Optional, Sequence, Tuple

from .palette import hex_colour, tendon_hex, tendon_label
from .readouts import CLEARANCE_RANGE_MM

__all__ = ["SeriesRow", "player_html", "series_json", "PANEL_ID", "DATA_ID", "PANEL_PX"]

#: Width of the side panel (CSS px).
PANEL_PX = 360
#: The element ids the page's parts carry (tests and the script look them up).
PANEL_ID = "continuum-panel"
DATA_ID = "continuum-series"


class SeriesRow(NamedTuple):
    """One recorded tick as the player's plots show it: player time (s from
    the part's start), simulated t (s), tip error (mm), clearance (mm, None
    without obstacles), every tendon's length (mm; 3N for N segments, base
    segment first)."""

    tau: float
    t: float
    tip_error_mm: float
    clearance_mm: Optional[float]
    q_mm: Tuple[float, ...]


def _finite(x: Optional[float]) -> Optional[float]:
    return None if x is None or not math.isfinite(x) else round(float(x), 4)


def series_json(rows: Sequence[SeriesRow], margin_mm: float) -> str:
    """The series as the page's script reads them (JSON; ``</`` escaped so
    that it cannot end the script element): one tendon series per tendon of
    the first row's arm (rows of another arm: ValueError), with its colour
    and label (:mod:`app.palette`)."""
    tendons = len(rows[0].q_mm) if rows else 3
    if tendons == 0 or tendons % 3 or any(len(r.q_mm) != tendons for r in rows):
        raise ValueError("the player's rows must all hold the same 3N tendon lengths")
    n = tendons // 3
    data = {
        "tau": [round(r.tau, 6) for r in rows],
        "t": [round(r.t, 6) for r in rows],
        "tip_error_mm": [_finite(r.tip_error_mm) for r in rows],
        "clearance_mm": [_finite(r.clearance_mm) for r in rows],
        "q_mm": [[_finite(r.q_mm[j]) for r in rows] for j in range(tendons)],
        "margin_mm": float(margin_mm),
        "clearance_range_mm": list(CLEARANCE_RANGE_MM),
        "tendon_colours": [tendon_hex(i, k, n) for k in range(n) for i in range(3)],
        "tendon_labels": [tendon_label(i, k, n) for k in range(n) for i in range(3)],
    }
    return json.dumps(data, separators=(",", ":")).replace("</", "<\\/")


def _legend_html(legend: Sequence[Tuple[Sequence[int], str]]) -> str:
    items: List[str] = []
    for rgb, words in legend:
        items.append(
            f'<li><span class="swatch" style="background:{hex_colour(rgb)}"></span>{html_lib.escape(words)}</li>'
        )
    return '<ul class="legend">' + "".join(items) + "</ul>"


_STYLE = f"""
#root {{ position: fixed !important; left: 0; top: 0; bottom: 0; right: {PANEL_PX}px;
  width: auto !important; height: auto !important; }}
#{PANEL_ID} {{ position: fixed; top: 0; right: 0; bottom: 0; width: {PANEL_PX}px; overflow-y: auto;
  box-sizing: border-box; padding: 10px 12px; background: #fff; border-left: 1px solid #ddd;
  font: 13px/1.35 system-ui, sans-serif; color: #222; z-index: 10; }}
#{PANEL_ID} h2 {{ font-size: 14px; margin: 4px 0 6px; }}
#{PANEL_ID} .legend {{ list-style: none; padding: 0; margin: 0 0 8px; columns: 2; }}
#{PANEL_ID} .legend li {{ margin: 1px 0; }}
#{PANEL_ID} .swatch {{ display: inline-block; width: 11px; height: 11px; margin-right: 5px;
  vertical-align: -1px; border: 1px solid #0003; }}
#{PANEL_ID} svg {{ display: block; width: 100%; height: auto; margin-bottom: 4px; }}
#{PANEL_ID} .now {{ font-variant-numeric: tabular-nums; margin: 4px 0 8px; }}
"""

# The script: draws the three plots from the embedded series, then follows the
# player's time (its playback slider's aria-valuenow) with a cursor.
_SCRIPT = r"""
(function () {
  var D = JSON.parse(document.getElementById("%(data_id)s").textContent);
  var W = 330, H = 132, L = 46, R = 8, T = 20, B = 20, NS = "http://www.w3.org/2000/svg";
  var t0 = D.t.length ? D.t[0] : 0, t1 = D.t.length ? D.t[D.t.length - 1] : 1;
  if (t1 <= t0) t1 = t0 + 1;
  function el(name, attrs, parent) {
    var e = document.createElementNS(NS, name);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function fmt(v) { return Math.abs(v) >= 100 ? v.toFixed(0) : Math.abs(v) >= 10 ? v.toFixed(1) : v.toFixed(2); }
  function plot(id, title, lines, range) {
    var lo = Infinity, hi = -Infinity;
    lines.forEach(function (ln) {
      ln.y.forEach(function (v) { if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); } });
    });
    if (range) { lo = range[0]; hi = range[1]; }
    if (!(hi > lo)) { lo = (isFinite(lo) ? lo : 0) - 1; hi = lo + 2; }
    var svg = el("svg", {id: id, viewBox: "0 0 " + W + " " + H, "data-title": title});
    el("text", {x: L, y: 4, "font-size": 11, "dominant-baseline": "hanging"}, svg).textContent = title;
    function X(t) { return L + (t - t0) / (t1 - t0) * (W - L - R); }
    function Y(v) { return T + (1 - (Math.min(Math.max(v, lo), hi) - lo) / (hi - lo)) * (H - T - B); }
    el("rect", {x: L, y: T, width: W - L - R, height: H - T - B, fill: "none", stroke: "#bbb"}, svg);
    [lo, (lo + hi) / 2, hi].forEach(function (v) {
      var at = {x: L - 4, y: Y(v), "font-size": 10, "text-anchor": "end", "dominant-baseline": "middle"};
      el("text", at, svg).textContent = fmt(v);
    });
    [t0, t1].forEach(function (t, i) {
      var at = {x: X(t), y: H - 4, "font-size": 10, "text-anchor": i ? "end" : "start"};
      el("text", at, svg).textContent = t.toFixed(1) + " s";
    });
    lines.forEach(function (ln) {
      var d = "", pen = false;
      for (var i = 0; i < D.t.length; i++) {
        var v = ln.y[i];
        if (v === null) { pen = false; continue; }
        d += (pen ? "L" : "M") + X(D.t[i]).toFixed(1) + " " + Y(v).toFixed(1);
        pen = true;
      }
      el("path", {d: d, fill: "none", stroke: ln.colour, "stroke-width": ln.width || 1.5,
                  "stroke-dasharray": ln.dash || "", "class": "series", "data-label": ln.label}, svg);
    });
    var at = {x1: L, x2: L, y1: T, y2: H - B, stroke: "#000", "stroke-width": 1, "class": "cursor"};
    var cursor = el("line", at, svg);
    document.getElementById("%(plots_id)s").appendChild(svg);
    return function (t) { var x = X(t); cursor.setAttribute("x1", x); cursor.setAttribute("x2", x); };
  }
  function flat(v) { return D.t.map(function () { return v; }); }
  var movers = [plot("plot-tip-error", "tip estimation error (mm)",
                     [{y: D.tip_error_mm, colour: "#d62728", label: "error"}])];
  if (D.clearance_mm.some(function (v) { return v !== null; })) {
    movers.push(plot("plot-clearance", "clearance (mm)", [
      {y: flat(0), colour: "#000", width: 1, label: "contact"},
      {y: flat(D.margin_mm), colour: "#e377c2", width: 1, dash: "5 4", label: "safety margin"},
      {y: D.clearance_mm, colour: "#1f77b4", label: "clearance"}], D.clearance_range_mm));
  } else {
    var note = document.createElement("p");
    note.id = "no-clearance"; note.textContent = "No obstacles: no clearance to plot.";
    document.getElementById("%(plots_id)s").appendChild(note);
  }
  movers.push(plot("plot-tendons", "tendon lengths (mm)", D.q_mm.map(function (y, i) {
    return {y: y, colour: D.tendon_colours[i], label: D.tendon_labels[i]}; })));
  var now = document.getElementById("%(now_id)s");
  function rowAt(tau) {
    var lo = 0, hi = D.tau.length - 1;
    if (hi < 0) return -1;
    while (lo < hi) { var m = (lo + hi + 1) >> 1; if (D.tau[m] <= tau) lo = m; else hi = m - 1; }
    return lo;
  }
  window.continuumCursor = {moves: 0, tau: null};
  var last = null;
  function follow() {
    var s = document.querySelector('[role="slider"][aria-valuenow]');
    var tau = s ? parseFloat(s.getAttribute("aria-valuenow")) : NaN;
    if (isFinite(tau) && tau !== last) {
      last = tau;
      var i = rowAt(tau);
      var t = i < 0 ? t0 : D.t[i];
      movers.forEach(function (m) { m(t); });
      window.continuumCursor.moves += 1;
      window.continuumCursor.tau = tau;
      if (i >= 0) {
        var c = D.clearance_mm[i];
        var e = D.tip_error_mm[i];
        now.textContent = "t = " + t.toFixed(2) + " s · tip error " + (e === null ? "–" : e.toFixed(2)) +
          " mm · clearance " + (c === null ? "–" : c.toFixed(1) + " mm");
      }
    }
    window.requestAnimationFrame(follow);
  }
  window.requestAnimationFrame(follow);
})();
"""


def player_html(
    page: str,
    rows: Sequence[SeriesRow],
    legend: Sequence[Tuple[Sequence[int], str]],
    margin_mm: float,
    title: str = "continuum recording",
) -> str:
    """viser's player ``page`` with the side panel (:mod:`app.player`)
    inserted before its ``</body>``; ValueError if it has none."""
    end = page.rfind("</body>")
    if end < 0:
        raise ValueError("the player page has no </body> to add the panel to")
    ids = {"data_id": DATA_ID, "plots_id": "continuum-plots", "now_id": "continuum-now"}
    panel = (
        f"<style>{_STYLE}</style>"
        f'<aside id="{PANEL_ID}"><h2>{html_lib.escape(title)}</h2>'
        f"{_legend_html(legend)}"
        f'<div id="{ids["now_id"]}" class="now">drag or play the timeline</div>'
        f'<div id="{ids["plots_id"]}"></div></aside>'
        f'<script type="application/json" id="{DATA_ID}">{series_json(rows, margin_mm)}</script>'
        f"<script>{_SCRIPT % ids}</script>"
    )
    return page[:end] + panel + page[end:]
