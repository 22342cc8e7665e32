"""The replay page: one self-contained HTML file to watch recorded episodes in a browser.

``rise-formation evaluate ... --json RUN.json --record`` stores, beside the
metrics, what the page needs under the key ``"recording"`` (layout below);
``rise-formation replay RUN.json --out replay.html`` (:func:`write_replay`)
turns it into one HTML file: inline CSS and JavaScript, the data embedded as
JSON, no network access at view time. The page has a time slider, play/pause,
a playback speed, a seed selector, per-robot toggles, a follow/whole-path
camera and the error plots (``L_d - L`` and ``Psi_d - Psi`` per follower, with
a cursor at the current time), drawn on plain ``<canvas>`` elements.

Recording layout (:func:`record_episodes`; every episode is sampled at
``rate_hz``, :data:`DEFAULT_RECORD_RATE_HZ` by default: the recorded sample
nearest to ``t_0 + k / rate_hz``; floats rounded to :data:`DIGITS` decimals,
``null`` for undefined values):

=====================  =========================================================
key                    content
=====================  =========================================================
``format``             ``"rise-formation-recording/1"``
``rate_hz``            samples per simulated second
``scenario``           scenario name
``robots``             recorded robot names (n); ``followers``: the F followers
``links``              ``[child, leader]`` index pairs into ``robots``
``body_radius``        disc radius, m
``circle_radius``      (M,) obstacle radii, m; ``walls``: (W, 4) rectangles
``episodes``           one object per seed: ``seed``, ``ended``, ``diverged``,
                       ``divergence_time_s``, ``t`` (K,), ``pose`` (K, n, 3)
                       front points, ``center`` (K, n, 2) disc centres,
                       ``desired`` (K, n, 2) desired front points of eq. (5)
                       (``null`` for the root), ``reference`` (K, 3) virtual
                       reference pose or ``null``, ``separation_error`` and
                       ``bearing_error`` (K, F), ``collision`` (K, n) 0/1,
                       ``circles`` (K, M, 2) obstacle centres
=====================  =========================================================
"""

from __future__ import annotations

import html
import json
import math
import os
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["RECORDING_KEY", "RECORDING_FORMAT", "DEFAULT_RECORD_RATE_HZ", "DIGITS", "record_episodes",
           "replay_html", "write_replay"]

#: key of the recording in the ``evaluate --json`` result.
RECORDING_KEY = "recording"
RECORDING_FORMAT = "rise-formation-recording/1"
#: samples per simulated second kept by ``evaluate --record``.
DEFAULT_RECORD_RATE_HZ = 25.0
#: decimals kept in the recording (0.1 mm, 0.1 mrad).
DIGITS = 4


def _rounded(a: np.ndarray) -> Any:
    """Nested lists of ``a`` rounded to :data:`DIGITS`, ``None`` for non-finite entries."""
    a = np.asarray(a, dtype=float)
    r = np.round(a, DIGITS)
    if a.ndim == 0:
        return float(r) if math.isfinite(r) else None
    obj = r.astype(object)
    obj[~np.isfinite(r)] = None
    return obj.tolist()


def record_episodes(histories: Sequence[Any], seeds: Sequence[int], scenario: Any,
                    rate_hz: float = DEFAULT_RECORD_RATE_HZ) -> dict[str, Any]:
    """The ``"recording"`` object of recorded episodes (layout in the module docstring).

    Args:
        histories: :class:`~rise_formation_env.bench.metrics.EpisodeHistory` per seed (same robots).
        seeds: the seed of each history.
        scenario: the scenario they were recorded on (name, ``ScenarioConfig``, env or
            :class:`~rise_formation_env.report.rendering.AnimationScene`).
        rate_hz: samples kept per simulated second, > 0.
    """
    from .rendering import sample_episode, scene_of

    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) or not (math.isfinite(rate_hz)
                                                                                 and rate_hz > 0):
        raise ValueError(f"rate_hz: a positive number of samples per second, got {rate_hz!r}")
    if len(histories) != len(seeds):
        raise ValueError(f"seeds: one per history, got {len(seeds)} seeds for {len(histories)} histories")
    if not histories:
        raise ValueError("histories: at least one recorded episode")
    scene = scene_of(scenario)
    episodes = []
    first = None
    for h, seed in zip(histories, seeds):
        t = np.asarray(h.t, float)
        k = int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
        fr = sample_episode(h, scene, t[0] + np.arange(k) / rate_hz)
        if first is None:
            first = fr
        episodes.append({
            "seed": int(seed),
            "ended": h.ended,
            "diverged": bool(h.diverged),
            "divergence_time_s": None if h.divergence_time is None else float(h.divergence_time),
            "t": _rounded(fr.t),
            "pose": _rounded(fr.pose),
            "center": _rounded(fr.body_center),
            "desired": [[None if p[0] is None else p for p in row] for row in _rounded(fr.desired)],
            "reference": None if fr.reference is None else _rounded(fr.reference),
            "separation_error": _rounded(fr.separation_error),
            "bearing_error": _rounded(fr.bearing_error),
            "collision": fr.collision.astype(int).tolist(),
            "circles": _rounded(fr.circles),
        })
    walls = np.asarray(first.walls, float).reshape(-1, 4)
    return {
        "format": RECORDING_FORMAT,
        "rate_hz": float(rate_hz),
        "robots": list(first.robots),
        "followers": list(first.followers),
        "links": [list(p) for p in first.links],
        "body_radius": float(first.body_radius),
        "circle_radius": _rounded(first.circle_radius),
        "walls": _rounded(np.clip(walls, -1e6, 1e6)),
        "episodes": episodes,
    }


def _title(run: Mapping[str, Any]) -> str:
    ctrl = run.get("controller", "?")
    var = run.get("variant")
    return f"{ctrl}" + (f" [{var}]" if var else "") + f" on {run.get('scenario', '?')}"


def replay_html(run: Mapping[str, Any], title: str | None = None) -> str:
    """The replay page of an ``evaluate --json ... --record`` result (a parsed JSON object).

    Raises:
        ValueError: the result has no ``"recording"`` (run ``evaluate`` with ``--record``).
    """
    rec = run.get(RECORDING_KEY)
    if not isinstance(rec, Mapping) or rec.get("format") != RECORDING_FORMAT:
        raise ValueError(f"{RECORDING_KEY}: the result has no recording of format {RECORDING_FORMAT!r}; "
                         "write it with: rise-formation evaluate ... --json RUN.json --record")
    title = title or _title(run)
    payload = {
        "title": title,
        "scenario": run.get("scenario"),
        "controller": run.get("controller"),
        "variant": run.get("variant"),
        "recording": rec,
    }
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False)
    # safe inside <script>: no "</" can close the element, no "<!--" can open a comment
    data = data.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    return (_TEMPLATE.replace("__TITLE__", html.escape(title))
            .replace("__DATA__", data))


def write_replay(run_json: str | os.PathLike, out: str | os.PathLike, title: str | None = None) -> str:
    """Read ``run_json`` (``evaluate --json ... --record``) and write the page to ``out``; returns ``out``."""
    with open(run_json, encoding="utf-8") as fh:
        run = json.load(fh)
    text = replay_html(run, title=title)
    parent = os.path.dirname(os.path.abspath(out))
    os.makedirs(parent, exist_ok=True)
    with open(out, "w", encoding="utf-8") as fh:
        fh.write(text)
    return os.fspath(out)


_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>__TITLE__ - rise-formation-env replay</title>
<style>
  body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 12px; color: #222;
         background: #fafafa; }
  h1 { font-size: 17px; margin: 0 0 8px 0; font-weight: 600; }
  #layout { display: flex; flex-wrap: wrap; gap: 10px; align-items: flex-start; }
  canvas { background: #fff; border: 1px solid #ddd; }
  #plots { display: flex; flex-direction: column; gap: 8px; }
  #controls { margin: 8px 0; display: flex; flex-wrap: wrap; gap: 12px; align-items: center; font-size: 14px; }
  #slider { width: 420px; }
  #time { font-family: ui-monospace, monospace; min-width: 9em; display: inline-block; }
  #robots label { margin-right: 10px; white-space: nowrap; }
  .swatch { display: inline-block; width: 10px; height: 10px; border-radius: 5px; margin-right: 3px;
            vertical-align: middle; }
  #status { font-size: 13px; color: #555; }
  button { min-width: 5em; }
</style>
</head>
<body>
<h1 id="title">__TITLE__</h1>
<div id="controls">
  <button id="play" type="button">Play</button>
  <input id="slider" type="range" min="0" max="0" value="0" step="1" aria-label="time">
  <span id="time">t = 0.00 s</span>
  <label>speed <select id="speed">
    <option value="0.25">0.25x</option><option value="0.5">0.5x</option>
    <option value="1" selected>1x</option><option value="2">2x</option><option value="4">4x</option>
  </select></label>
  <label>seed <select id="seed"></select></label>
  <label><input id="follow" type="checkbox"> follow the formation</label>
</div>
<div id="robots"></div>
<div id="status"></div>
<div id="layout">
  <canvas id="world" width="820" height="520"></canvas>
  <div id="plots">
    <canvas id="sep" width="420" height="250"></canvas>
    <canvas id="brg" width="420" height="250"></canvas>
  </div>
</div>
<script id="replay-data" type="application/json">__DATA__</script>
<script>
"use strict";
(function () {
  const DATA = JSON.parse(document.getElementById("replay-data").textContent);
  const REC = DATA.recording;
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf"];
  const robots = REC.robots, followers = REC.followers;
  const folIdx = followers.map(function (f) { return robots.indexOf(f); });
  const color = function (i) { return COLORS[i % COLORS.length]; };
  const state = { ep: 0, k: 0, playing: false, speed: 1, follow: false,
                  visible: robots.map(function () { return true; }), drawn: null, frames: 0 };
  const $ = function (id) { return document.getElementById(id); };
  const world = $("world"), wctx = world.getContext("2d");

  function episode() { return REC.episodes[state.ep]; }
  function finite(v) { return typeof v === "number" && isFinite(v); }

  // ------------------------------------------------------------------ controls
  REC.episodes.forEach(function (e, i) {
    const o = document.createElement("option");
    o.value = String(i);
    o.textContent = e.seed + (e.diverged ? " (diverged)" : "");
    $("seed").appendChild(o);
  });
  robots.forEach(function (name, i) {
    const lab = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox"; box.checked = true; box.id = "robot-" + name; box.dataset.index = String(i);
    box.addEventListener("change", function () { state.visible[i] = box.checked; draw(); });
    const sw = document.createElement("span");
    sw.className = "swatch"; sw.style.background = color(i);
    lab.appendChild(box); lab.appendChild(sw); lab.appendChild(document.createTextNode(name));
    $("robots").appendChild(lab);
  });
  $("slider").addEventListener("input", function () { state.k = parseInt($("slider").value, 10); draw(); });
  $("play").addEventListener("click", function () { state.playing ? pause() : play(); });
  $("speed").addEventListener("change", function () { state.speed = parseFloat($("speed").value); });
  $("follow").addEventListener("change", function () { state.follow = $("follow").checked; draw(); });
  $("seed").addEventListener("change", function () { selectEpisode(parseInt($("seed").value, 10)); });

  // ------------------------------------------------------------------ view
  let pathBox = null, followRadius = 8;
  function computeViews() {
    const e = episode();
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    const grow = function (p) {
      if (!p || !finite(p[0]) || !finite(p[1]) || Math.abs(p[0]) > 1e5 || Math.abs(p[1]) > 1e5) return;
      x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]); y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]);
    };
    e.center.forEach(function (row) { row.forEach(grow); });
    if (e.reference) e.reference.forEach(grow);
    if (!isFinite(x0)) { x0 = -10; x1 = 10; y0 = -10; y1 = 10; }
    const m = 2 + REC.body_radius;
    pathBox = [x0 - m, x1 + m, y0 - m, y1 + m];
    const spread = [];
    e.center.forEach(function (row) {
      const pts = row.filter(function (p) { return p && finite(p[0]) && finite(p[1]); });
      if (!pts.length) return;
      let mx = 0, my = 0;
      pts.forEach(function (p) { mx += p[0]; my += p[1]; });
      mx /= pts.length; my /= pts.length;
      let r = 0;
      pts.forEach(function (p) { r = Math.max(r, Math.hypot(p[0] - mx, p[1] - my)); });
      spread.push(r);
    });
    spread.sort(function (a, b) { return a - b; });
    followRadius = spread.length ? 1.6 * spread[Math.floor(spread.length / 2)] + 2 * REC.body_radius + 1 : 8;
  }
  function viewBox(k) {
    const W = world.width, H = world.height, asp = H / W;
    let cx, cy, hx;
    if (state.follow) {
      const row = episode().center[k];
      let n = 0; cx = 0; cy = 0;
      row.forEach(function (p, i) {
        if (state.visible[i] && p && finite(p[0]) && finite(p[1])) { cx += p[0]; cy += p[1]; n += 1; }
      });
      if (n) { cx /= n; cy /= n; } else { cx = 0; cy = 0; }
      hx = followRadius;
    } else {
      const b = pathBox;
      cx = 0.5 * (b[0] + b[1]); cy = 0.5 * (b[2] + b[3]);
      hx = Math.max(0.5 * (b[1] - b[0]), 0.5 * (b[3] - b[2]) / asp);
    }
    const s = W / (2 * hx);
    return { x0: cx - hx, y1: cy + hx * asp, s: s, hx: hx, hy: hx * asp, cx: cx, cy: cy };
  }

  // ------------------------------------------------------------------ drawing
  function drawWorld(k) {
    const e = episode(), v = viewBox(k), W = world.width, H = world.height, c = wctx;
    const X = function (x) { return (x - v.x0) * v.s; }, Y = function (y) { return (v.y1 - y) * v.s; };
    c.clearRect(0, 0, W, H);
    // grid
    const raw = 2 * v.hx / 10;
    const step = [0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500].find(function (s) { return s >= raw; }) || raw;
    c.strokeStyle = "#ececec"; c.lineWidth = 1; c.beginPath();
    for (let x = Math.ceil(v.x0 / step) * step; x <= v.x0 + 2 * v.hx; x += step) { c.moveTo(X(x), 0); c.lineTo(X(x), H); }
    for (let y = Math.ceil((v.y1 - 2 * v.hy) / step) * step; y <= v.y1; y += step) { c.moveTo(0, Y(y)); c.lineTo(W, Y(y)); }
    c.stroke();
    c.fillStyle = "#999"; c.font = "11px sans-serif"; c.fillText("grid " + step + " m", W - 70, H - 8);
    // walls
    c.fillStyle = "#505050";
    (REC.walls || []).forEach(function (w) {
      if (w.some(function (q) { return q === null; })) return;
      const xa = Math.max(X(w[0]), -10), xb = Math.min(X(w[1]), W + 10);
      const ya = Math.max(Y(w[3]), -10), yb = Math.min(Y(w[2]), H + 10);
      if (xb > xa && yb > ya) c.fillRect(xa, ya, xb - xa, yb - ya);
    });
    // obstacles (moving ones move)
    (e.circles[k] || []).forEach(function (p, j) {
      if (!p || !finite(p[0])) return;
      c.beginPath(); c.arc(X(p[0]), Y(p[1]), Math.max(REC.circle_radius[j] * v.s, 1), 0, 2 * Math.PI);
      c.fillStyle = "#808080"; c.fill(); c.strokeStyle = "#404040"; c.lineWidth = 1; c.stroke();
    });
    const t = e.t[k];
    const lo = state.follow ? firstIndexAfter(t - 3.0) : 0;
    // reference path and marker
    if (e.reference) {
      c.setLineDash([6, 4]); c.strokeStyle = "rgba(0,0,0,0.45)"; c.lineWidth = 1; c.beginPath();
      for (let j = lo; j <= k; j++) { const r = e.reference[j]; if (r && finite(r[0])) (j === lo ? c.moveTo : c.lineTo).call(c, X(r[0]), Y(r[1])); }
      c.stroke(); c.setLineDash([]);
    }
    // trails
    robots.forEach(function (name, i) {
      if (!state.visible[i]) return;
      c.strokeStyle = color(i); c.globalAlpha = 0.6; c.lineWidth = 1.5; c.beginPath();
      let started = false;
      for (let j = lo; j <= k; j++) {
        const p = e.pose[j][i];
        if (!p || !finite(p[0])) { started = false; continue; }
        if (!started) { c.moveTo(X(p[0]), Y(p[1])); started = true; } else { c.lineTo(X(p[0]), Y(p[1])); }
      }
      c.stroke(); c.globalAlpha = 1;
    });
    // formation links
    c.setLineDash([2, 3]); c.strokeStyle = "#888"; c.lineWidth = 1;
    REC.links.forEach(function (l) {
      const a = e.pose[k][l[0]], b = e.pose[k][l[1]];
      if (!state.visible[l[0]] || !state.visible[l[1]] || !a || !b || !finite(a[0]) || !finite(b[0])) return;
      c.beginPath(); c.moveTo(X(a[0]), Y(a[1])); c.lineTo(X(b[0]), Y(b[1])); c.stroke();
    });
    c.setLineDash([]);
    // robots
    const drawn = {};
    const rpx = Math.max(REC.body_radius * v.s, 3);
    robots.forEach(function (name, i) {
      const p = e.pose[k][i], q = e.center[k][i];
      if (!state.visible[i] || !p || !q || !finite(q[0]) || !finite(q[1])) return;
      const px = X(q[0]), py = Y(q[1]);
      const hit = e.collision[k][i] === 1;
      c.beginPath(); c.arc(px, py, rpx, 0, 2 * Math.PI);
      c.fillStyle = color(i); c.globalAlpha = 0.85; c.fill(); c.globalAlpha = 1;
      c.strokeStyle = hit ? "#ff0000" : "#000"; c.lineWidth = hit ? 3 : 1; c.stroke();
      c.beginPath(); c.moveTo(px, py);
      c.lineTo(px + 1.25 * rpx * Math.cos(p[2]), py - 1.25 * rpx * Math.sin(p[2]));
      c.strokeStyle = "#000"; c.lineWidth = 1.5; c.stroke();
      c.beginPath(); c.arc(X(p[0]), Y(p[1]), 2.2, 0, 2 * Math.PI); c.fillStyle = "#000"; c.fill();
      c.fillStyle = "#111"; c.font = "11px sans-serif"; c.fillText(name, px + 0.8 * rpx, py - 0.8 * rpx);
      drawn[name] = { x: p[0], y: p[1], theta: p[2], px: px, py: py };
    });
    // desired slots (ghost markers)
    robots.forEach(function (name, i) {
      const d = e.desired[k][i];
      if (!state.visible[i] || !d || !finite(d[0])) return;
      c.beginPath(); c.arc(X(d[0]), Y(d[1]), 5, 0, 2 * Math.PI);
      c.strokeStyle = color(i); c.lineWidth = 1.5; c.stroke();
    });
    if (e.reference && e.reference[k] && finite(e.reference[k][0])) {
      const r = e.reference[k], px = X(r[0]), py = Y(r[1]), a = r[2];
      c.beginPath();
      c.moveTo(px + 7 * Math.cos(a), py - 7 * Math.sin(a));
      c.lineTo(px + 5 * Math.cos(a + 2.4), py - 5 * Math.sin(a + 2.4));
      c.lineTo(px + 5 * Math.cos(a - 2.4), py - 5 * Math.sin(a - 2.4));
      c.closePath(); c.strokeStyle = "#000"; c.lineWidth = 1.2; c.stroke();
    }
    // clock
    c.fillStyle = "rgba(255,255,255,0.85)"; c.fillRect(6, 6, 210, 22);
    c.fillStyle = "#000"; c.font = "14px ui-monospace, monospace";
    const ncol = e.collision[k].reduce(function (a, b) { return a + b; }, 0);
    c.fillText("t = " + t.toFixed(2) + " s" + (ncol ? "  collisions: " + ncol : ""), 10, 22);
    return { frame: k, t: t, robots: drawn, view: v };
  }

  function firstIndexAfter(t) {
    const ts = episode().t;
    let lo = 0, hi = ts.length - 1;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (ts[mid] < t) lo = mid + 1; else hi = mid; }
    return lo;
  }

  function drawPlot(canvas, key, label, k) {
    const e = episode(), c = canvas.getContext("2d"), W = canvas.width, H = canvas.height;
    const L = 46, R = 8, T = 20, B = 24, pw = W - L - R, ph = H - T - B;
    const ts = e.t, vals = e[key];
    let lim = 0;
    vals.forEach(function (row) { row.forEach(function (v) { if (finite(v)) lim = Math.max(lim, Math.abs(v)); }); });
    lim = Math.max(lim * 1.1, 1e-3);
    const t0 = ts[0], t1 = Math.max(ts[ts.length - 1], t0 + 1e-3);
    const X = function (t) { return L + (t - t0) / (t1 - t0) * pw; };
    const Y = function (v) { return T + (lim - v) / (2 * lim) * ph; };
    c.clearRect(0, 0, W, H);
    c.fillStyle = "#222"; c.font = "12px sans-serif"; c.fillText(label, L, 14);
    c.strokeStyle = "#ccc"; c.lineWidth = 1; c.strokeRect(L, T, pw, ph);
    c.beginPath(); c.moveTo(L, Y(0)); c.lineTo(L + pw, Y(0)); c.stroke();
    c.fillStyle = "#555"; c.font = "10px sans-serif";
    c.fillText(lim.toPrecision(2), 2, T + 8); c.fillText("0", 30, Y(0) + 3); c.fillText((-lim).toPrecision(2), 2, T + ph);
    const dig = t1 - t0 < 10 ? 1 : 0;
    c.fillText(t0.toFixed(dig) + " s", L, H - 6); c.fillText(t1.toFixed(dig) + " s", L + pw - 30, H - 6);
    const current = {};
    folIdx.forEach(function (ri, f) {
      if (!state.visible[ri]) return;
      c.strokeStyle = color(ri); c.lineWidth = 1.2; c.beginPath();
      let started = false;
      for (let j = 0; j < ts.length; j++) {
        const v = vals[j][f];
        if (!finite(v)) { started = false; continue; }
        if (!started) { c.moveTo(X(ts[j]), Y(v)); started = true; } else { c.lineTo(X(ts[j]), Y(v)); }
      }
      c.stroke();
      const v = vals[k][f];
      if (finite(v)) {
        c.beginPath(); c.arc(X(ts[k]), Y(v), 3, 0, 2 * Math.PI); c.fillStyle = color(ri); c.fill();
      }
      current[followers[f]] = v;
    });
    c.strokeStyle = "#000"; c.lineWidth = 1; c.beginPath(); c.moveTo(X(ts[k]), T); c.lineTo(X(ts[k]), T + ph); c.stroke();
    return current;
  }

  function draw() {
    const e = episode();
    state.k = Math.max(0, Math.min(state.k, e.t.length - 1));
    const k = state.k;
    $("slider").value = String(k);
    $("time").textContent = "t = " + e.t[k].toFixed(2) + " s";
    const d = drawWorld(k);
    d.separation_error = drawPlot($("sep"), "separation_error", "L_d - L (m) per follower", k);
    d.bearing_error = drawPlot($("brg"), "bearing_error", "Psi_d - Psi (rad) per follower", k);
    state.drawn = d;
    state.frames += 1;
  }

  function selectEpisode(i) {
    state.ep = i;
    const e = episode();
    $("slider").max = String(e.t.length - 1);
    state.k = Math.min(state.k, e.t.length - 1);
    $("status").textContent = e.t.length + " samples at " + REC.rate_hz + " Hz, ended: " + e.ended +
      (e.diverged ? " (diverged at " + e.divergence_time_s + " s)" : "");
    computeViews();
    draw();
  }

  // ------------------------------------------------------------------ playback
  let last = null, acc = 0;
  function tick(now) {
    if (!state.playing) return;
    if (last !== null) {
      acc += (now - last) / 1000 * REC.rate_hz * state.speed;
      const adv = Math.floor(acc);
      if (adv > 0) {
        acc -= adv;
        state.k += adv;
        if (state.k >= episode().t.length - 1) { state.k = episode().t.length - 1; draw(); pause(); return; }
        draw();
      }
    }
    last = now;
    window.requestAnimationFrame(tick);
  }
  function play() {
    if (state.k >= episode().t.length - 1) state.k = 0;
    state.playing = true; last = null; acc = 0; $("play").textContent = "Pause";
    window.requestAnimationFrame(tick);
  }
  function pause() { state.playing = false; $("play").textContent = "Play"; }

  window.replay = {
    data: DATA, state: state,
    setFrame: function (k) { state.k = k; draw(); return state.drawn; },
    drawn: function () { return state.drawn; },
    play: play, pause: pause,
  };
  selectEpisode(0);
})();
</script>
</body>
</html>
"""
