"""A self-contained HTML page of planning episodes: 3D view, step slider, coverage curve, images.

One file, no server and no network access: plotly.js (its `gl3d` partial bundle, MIT licence,
shipped in ``activehof/assets``) is inlined into the page, the episode data is a compact JSON
block (coordinates rounded to 0.5 mm, at most ``MAX_POINTS`` points per step, 96 px JPEG
thumbnails) and the page's own script draws it. Per planner and step it shows the true mesh
(toggle in the legend), the frustums of the views taken so far (the first one marked; click a
frustum for its image), the belief points P coloured by their mask confidence (the share of
the masks taken that hold each point: green where the silhouettes back the belief, red where
they contradict it), the covered and not-yet-covered voxels, the candidates of that step
coloured by their gain, and the true, own and (with a calibration) calibrated coverage curves
with the lower bound.
"""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from activehof.geometry.camera import Intrinsics, unproject
from activehof.io import atomic_write_bytes
from activehof.model.calibration import mask_confidence
from activehof.planning.episode import EpisodeRecord

ASSETS = Path(__file__).resolve().parents[1] / "assets"
PLOTLY_JS = ASSETS / "plotly-gl3d-4.1.1.min.js"
MAX_POINTS = 1500
"""Belief points kept per step (a seeded subsample)."""
MAX_FACES = 20000
"""Larger meshes are drawn as a surface sample instead of triangles."""
THUMBNAIL = 96


@dataclass
class PageEpisode:
    """One planner's episode on the page."""

    name: str
    record: EpisodeRecord


def _quantised(points: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(points, dtype=np.float64) * 2000) / 2000  # 0.5 mm


def _subset(n: int, limit: int | None, seed: int) -> np.ndarray | slice:
    """The rows of an (n, ...) array the page keeps: at most ``limit``, drawn by ``seed``."""
    if limit is None or n <= limit:
        return slice(None)
    return np.random.default_rng(seed).choice(n, limit, replace=False)


def _round(points: np.ndarray | None, limit: int | None = None, seed: int = 0) -> list:
    if points is None or len(points) == 0:
        return []
    points = np.asarray(points, dtype=np.float64)[_subset(len(points), limit, seed)]
    return _quantised(points).tolist()


def _confidence(points: np.ndarray, observations: list, limit: int, seed: int) -> list:
    """Per point kept on the page, the share of the images taken whose mask holds it
    (:func:`~activehof.model.calibration.mask_confidence`), two decimals."""
    kept = np.asarray(points)[_subset(len(points), limit, seed)]
    return np.round(mask_confidence(kept, observations), 2).tolist()


def _thumbnail(rgb: np.ndarray) -> str:
    from PIL import Image

    image = Image.fromarray(rgb)
    image.thumbnail((THUMBNAIL, THUMBNAIL))
    buf = io.BytesIO()
    image.save(buf, format="JPEG", quality=80)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode()


def frustum_lines(pose: np.ndarray, intrinsics: Intrinsics, depth: float) -> list:
    """Polyline (points, None-separated) of a camera's frustum to ``depth`` metres."""
    k = intrinsics
    uv = np.array([(0, 0), (k.width, 0), (k.width, k.height), (0, k.height)], dtype=float)
    corners = _quantised(unproject(uv, np.full(4, depth), pose, k)).tolist()
    centre = _quantised(pose[:3, 3]).tolist()
    lines = []
    for c in corners:
        lines += [centre, c, None]
    return lines + [*corners, corners[0], None]


def _mesh_data(mesh: trimesh.Trimesh) -> dict:
    if len(mesh.faces) <= MAX_FACES:
        return {"kind": "mesh", "vertices": _quantised(mesh.vertices).tolist(),
                "faces": mesh.faces.tolist()}
    points, _ = trimesh.sample.sample_surface(mesh, 6000, seed=0)
    return {"kind": "points", "vertices": _round(points)}


def episode_data(episodes: list[PageEpisode], mesh: trimesh.Trimesh | None,
                 intrinsics: Intrinsics, title: str) -> dict:
    """The page's JSON: the mesh and, per planner, every step's views, belief and coverage."""
    planners = []
    for ep in episodes:
        centre = ep.record.poses[:, :3, 3].mean(axis=0) if ep.record.views else np.zeros(3)
        steps = []
        for i, (step, obs) in enumerate(zip(ep.record.steps, ep.record.observations,
                                            strict=True)):
            snap = step.snapshot
            depth = 0.25 * float(np.linalg.norm(step.pose[:3, 3] - centre)) or 0.05
            steps.append({
                "frustum": frustum_lines(step.pose, intrinsics, depth),
                "image": _thumbnail(obs.rgb),
                "cov_true": step.coverage_true, "cov_pred": step.coverage_pred,
                "cov_est": step.coverage_estimate, "cov_bound": step.coverage_bound,
                "points": _round(snap.points, MAX_POINTS, i) if snap else [],
                "confidence": (_confidence(snap.points, ep.record.observations[:i + 1],
                                           MAX_POINTS, i) if snap and len(snap.points) else []),
                "covered": _round(snap.covered_voxels) if snap else [],
                "uncovered": _round(snap.uncovered_voxels) if snap else [],
                "candidates": _round(snap.candidates) if snap is not None else [],
                "gains": ([] if snap is None or snap.gains is None
                          else np.round(snap.gains, 4).tolist()),
            })
        planners.append({"name": ep.name, "alpha": ep.record.alpha, "steps": steps})
    return {"title": title, "mesh": None if mesh is None else _mesh_data(mesh),
            "planners": planners}


# (json.dumps escapes U+2028/2029 itself, as it does every non-ASCII character.)
_SCRIPT_ESCAPES = str.maketrans({"<": "\\u003c", ">": "\\u003e", "&": "\\u0026",
                                 "\u2028": "\\u2028", "\u2029": "\\u2029"})


def script_json(obj: object) -> str:
    """JSON to embed in a ``<script>`` element: ``<``, ``>``, ``&`` and the JavaScript line
    separators U+2028/2029 as ``\\uXXXX`` escapes (the same string to JSON.parse), so that no
    user string (a file named ``</script><img onerror=...>``) can close the element."""
    text = json.dumps(obj, separators=(",", ":"))
    return text.translate(_SCRIPT_ESCAPES)


def write_episode_page(path: str | Path, episodes: list[PageEpisode],
                       mesh: trimesh.Trimesh | None, intrinsics: Intrinsics,
                       title: str = "activehof episode") -> int:
    """Write the page (atomically); returns its size in bytes."""
    if not episodes:
        raise ValueError("an episode page needs at least one episode")
    data = script_json(episode_data(episodes, mesh, intrinsics, title))
    # The title (a mesh's file name, a planner's name) is user text: escaped, as in the data.
    page = (_TEMPLATE.replace("__TITLE__", html.escape(title))
            .replace("__PLOTLY__", PLOTLY_JS.read_text())
            .replace("__DATA__", data))
    blob = page.encode()
    atomic_write_bytes(path, blob)
    return len(blob)


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body{font-family:system-ui,sans-serif;margin:0;display:flex;flex-direction:column;height:100vh}
header{padding:6px 12px;background:#f3f3f3;display:flex;gap:12px;align-items:center;flex-wrap:wrap}
main{flex:1;display:flex;min-height:0}
#view{flex:3;min-width:0}
aside{flex:1.2;display:flex;flex-direction:column;border-left:1px solid #ddd;min-width:260px}
#curve{height:300px}
#image{margin:8px;max-width:calc(100% - 16px);image-rendering:pixelated;border:1px solid #ccc}
button.on{background:#333;color:#fff}
</style></head><body>
<header><b>__TITLE__</b><span id="planners"></span>
<label>step <input id="step" type="range" min="0" max="0" value="0"></label>
<span id="status"></span></header>
<main><div id="view"></div><aside><div id="curve"></div>
<img id="image" alt="the selected view's image"><div id="caption" style="margin:0 8px"></div>
</aside></main>
<script>__PLOTLY__</script>
<script id="data" type="application/json">__DATA__</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("data").textContent);
let planner = 0, step = 0;
const col = (a, i) => a.map(p => p === null ? null : p[i]);
function xyz(points, extra) {
  return Object.assign({x: col(points, 0), y: col(points, 1), z: col(points, 2)}, extra);
}
function meshTrace() {
  if (!D.mesh) return [];
  const v = D.mesh.vertices;
  if (D.mesh.kind === "mesh") {
    const f = D.mesh.faces;
    return [xyz(v, {type: "mesh3d", i: col(f, 0), j: col(f, 1), k: col(f, 2),
      color: "#bbbbbb", opacity: 0.35, name: "true mesh", showlegend: true,
      hoverinfo: "skip"})];
  }
  return [xyz(v, {type: "scatter3d", mode: "markers", marker: {size: 1.5, color: "#aaaaaa"},
    name: "true surface (sampled)", hoverinfo: "skip"})];
}
function traces() {
  const steps = D.planners[planner].steps, s = steps[step];
  const out = meshTrace();
  steps.slice(0, step + 1).forEach((t, i) => out.push(xyz(t.frustum, {
    type: "scatter3d", mode: "lines", name: i === 0 ? "first view" : "view " + (i + 1),
    line: {color: i === 0 ? "#d62728" : (i === step ? "#1f77b4" : "#7f7f7f"),
           width: i === step ? 6 : 3},
    customdata: t.frustum.map(() => i), hovertemplate: "view " + (i + 1) + "<extra></extra>",
    showlegend: i === 0})));
  if (s.points.length) out.push(xyz(s.points, {type: "scatter3d", mode: "markers",
    name: "belief P (mask confidence)", marker: {size: 2, opacity: 0.7,
    color: s.confidence.length ? s.confidence : "#9467bd", colorscale: "RdYlGn", cmin: 0,
    cmax: 1}, text: s.confidence.map(c => "inside " + Math.round(100 * c) +
    " % of the masks that see it"), hoverinfo: s.confidence.length ? "text" : "skip"}));
  if (s.covered.length) out.push(xyz(s.covered, {type: "scatter3d", mode: "markers",
    name: "covered voxels", marker: {size: 4, symbol: "square", color: "#2ca02c",
    opacity: 0.5}, hoverinfo: "skip"}));
  if (s.uncovered.length) out.push(xyz(s.uncovered, {type: "scatter3d", mode: "markers",
    name: "not yet covered", marker: {size: 4, symbol: "square", color: "#ff7f0e",
    opacity: 0.8}, hoverinfo: "skip"}));
  if (s.candidates.length) out.push(xyz(s.candidates, {type: "scatter3d", mode: "markers",
    name: "candidates (gain)", marker: {size: 4, color: s.gains.length ? s.gains : "#17becf",
    colorscale: "Viridis", showscale: s.gains.length > 0, colorbar: {title: "gain", len: 0.5}},
    text: s.gains.map(g => "gain " + g), hoverinfo: "text"}));
  return out;
}
function curve() {
  const steps = D.planners[planner].steps, k = steps.map((_, i) => i + 1);
  const out = [{x: k, y: steps.map(s => s.cov_true), name: "true", mode: "lines+markers"}];
  if (steps.some(s => s.cov_pred !== null))
    out.push({x: k, y: steps.map(s => s.cov_pred), name: "own estimate",
              mode: "lines+markers", line: {dash: "dot"}});
  if (steps.some(s => s.cov_est !== null)) {
    out.push({x: k, y: steps.map(s => s.cov_est), name: "calibrated estimate",
              mode: "lines+markers", line: {dash: "dash"}});
    out.push({x: k, y: steps.map(s => s.cov_bound), name: "lower bound",
              mode: "lines", line: {dash: "dashdot"}});
  }
  return out;
}
function showImage(i) {
  const s = D.planners[planner].steps[i];
  document.getElementById("image").src = s.image;
  const f = v => v === null ? "-" : (100 * v).toFixed(1) + " %";
  document.getElementById("caption").textContent =
    "view " + (i + 1) + ": true coverage " + f(s.cov_true) + ", own " + f(s.cov_pred) +
    (s.cov_bound === null ? "" : ", calibrated " + f(s.cov_est) + " (at least " +
     f(s.cov_bound) + ")");
}
function draw() {
  const steps = D.planners[planner].steps, alpha = D.planners[planner].alpha;
  Plotly.react("view", traces(), {uirevision: "keep", margin: {l: 0, r: 0, t: 0, b: 0},
    legend: {x: 0, y: 1}, scene: {aspectmode: "data"}});
  Plotly.react("curve", curve(), {uirevision: "keep", margin: {l: 40, r: 10, t: 30, b: 40},
    title: {text: "coverage vs views", font: {size: 13}}, xaxis: {title: {text: "views"},
    dtick: 1}, yaxis: {range: [0, 1.02]}, legend: {x: 0.5, y: 0.05},
    shapes: [{type: "line", x0: step + 1, x1: step + 1, y0: 0, y1: 1, line: {color: "#999"}},
             {type: "line", x0: 1, x1: steps.length, y0: alpha, y1: alpha,
              line: {color: "#d62728", dash: "dash"}}]});
  showImage(step);
  document.getElementById("status").textContent =
    D.planners[planner].name + ": view " + (step + 1) + " of " + steps.length;
}
function choose(p) {
  planner = p;
  const slider = document.getElementById("step");
  slider.max = D.planners[p].steps.length - 1;
  step = Math.min(step, +slider.max);
  slider.value = step;
  document.querySelectorAll("#planners button").forEach((b, i) =>
    b.classList.toggle("on", i === p));
  draw();
}
D.planners.forEach((p, i) => {
  const b = document.createElement("button");
  b.textContent = p.name;
  b.onclick = () => choose(i);
  document.getElementById("planners").appendChild(b);
});
document.getElementById("step").addEventListener("input", e => { step = +e.target.value; draw(); });
Plotly.newPlot("view", [], {}).then(() => {
  document.getElementById("view").on("plotly_click", ev => {
    const i = ev.points[0].customdata;
    if (i !== undefined) showImage(i);
  });
});
choose(0);
</script></body></html>
"""
