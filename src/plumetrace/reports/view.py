"""The interactive episode view: one self-contained HTML file (plotly, works offline) of one
episode, for ``plumetrace view`` and ``plumetrace simulate --html``.

    trace = EpisodeTrace(path=..., readings=..., found_steps=..., alive=..., belief=...)
    write_episode_view("episode.html", dataset, map_id, trace, title="bayes on map 0")

It draws, in one 3-D scene that turns and zooms: the map's plume as log-scaled isosurfaces of
the concentration, the sources (red, green once found), the wind as an arrow on the ground, the
no-fly cells (grey) where the map has them, each drone's whole path (faint) and its path so far
with its position now (a cross once it has failed), the puffs of a moving plume when given, and
the Bayesian planner's belief when given: its most probable cells at that step, sized and
coloured by P(source in the cell). Beside it, each drone's reading per step and, with a belief,
its largest cell probability and the mass of the cells drawn; dashed lines mark the found events
and failures. A slider and a play button step through the episode; a table below gives each
drone's cell, reading and state at that step.

To keep the file small, the page carries the paths as integers, readings and probabilities to a
few significant digits, and of the belief only the ``top_cells`` most probable cells of each step;
the drawing is done in the page (a restyle of the moving traces per step), not as one plotly
frame per step. The page exposes ``window.plumetraceView`` (``step()``, ``setStep(t)``,
``nSteps``) for tests and scripts.

This module holds the trace (EpisodeTrace, check_trace), the page's data (episode_data) and the
page (episode_html, write_episode_view); the plotly figures are built in reports.view_figure.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plumetrace.envs import render as draw
from plumetrace.errors import check
from plumetrace.reports.view_figure import episode_figure
from plumetrace.reports.view_page import page_html, plotly_modules, significant, write_page
from plumetrace.scenarios.dataset import MapDataset

TOP_CELLS = 48
"""Belief cells sent per step (the most probable)."""
BELIEF_FLOOR = 1e-4
"""Of those, the cells below this share of the step's largest P are left out (nothing to see)."""
MAX_PUFFS = 150
"""Puffs sent per step (the heaviest of those over the grid; the others are out of sight)."""


@dataclass(frozen=True)
class EpisodeTrace:
    """What the view draws of one episode, beside its map."""

    path: np.ndarray
    """(T+1, N, 3) int cells of every drone, the start first."""
    found_steps: np.ndarray | None = None
    """(M,) step at which each source was first found, -1 never (None: no found events)."""
    readings: np.ndarray | None = None
    """(T+1, N) each drone's sensor reading at its cell of that step (None: not recorded)."""
    alive: np.ndarray | None = None
    """(T+1, N) bool, which drones fly at each step (None: all, throughout)."""
    belief: list | None = None
    """Per step, the planner's (n_cells,) P(source at cell) (the Bayesian planner's
    ``belief_history``; steps past its end show the last one)."""
    puffs: list | None = None
    """Per step, the moving plume's live puffs as an (P_t, 4) array of x, y, z (metres) and grams."""
    policy: str = "policy"
    """The policy's name, for the title."""


def check_trace(dataset: MapDataset, map_id: int, trace: EpisodeTrace) -> EpisodeTrace:
    """The trace with its arrays checked against the map (one-line errors)."""
    map_id = dataset.check_map_id(map_id)
    path = np.asarray(trace.path)
    check(
        path.ndim == 3 and path.shape[2] == 3 and path.shape[0] >= 1 and path.shape[1] >= 1,
        f"path of shape {path.shape} must be (T+1, N, 3) cells",
    )
    check(
        bool(np.all((path >= 0) & (path < np.array(dataset.grid.shape)))), f"path leaves the grid {dataset.grid.shape}"
    )
    steps, n = path.shape[:2]
    for name in ("readings", "alive"):
        value = getattr(trace, name)
        if value is not None:
            shape = np.shape(value)
            check(shape == (steps, n), f"{name} of shape {shape} must be (T+1, N) = {(steps, n)}")
    if trace.readings is not None:
        check(bool(np.all(np.isfinite(trace.readings))), "readings must be finite")
    if trace.found_steps is not None:
        check(
            np.shape(trace.found_steps) == (dataset.n_sources,),
            f"found_steps {list(trace.found_steps)!r} must give one step per source ({dataset.n_sources})",
        )
    if trace.belief is not None:
        check(len(trace.belief) >= 1, "the belief history is empty")
        shapes = {np.shape(b) for b in trace.belief}
        check(
            shapes == {(dataset.grid.n_cells,)},
            f"belief steps of shapes {sorted(shapes)} must each be ({dataset.grid.n_cells},), one P per cell",
        )
    if trace.puffs is not None:
        check(len(trace.puffs) == steps, f"puffs for {len(trace.puffs)} steps; the path has {steps}")
        for p in trace.puffs:
            check(np.ndim(p) == 2 and np.shape(p)[1] == 4, f"puffs of shape {np.shape(p)} must be (P, 4)")
    return trace


def episode_data(dataset: MapDataset, map_id: int, trace: EpisodeTrace, top_cells: int = TOP_CELLS) -> dict:
    """The page's own data (JSON-ready): paths as integers, rounded readings, the belief's top
    cells per step, fail steps, found steps and puffs."""
    check(isinstance(top_cells, int) and top_cells >= 1, f"top_cells {top_cells!r} must be an integer >= 1")
    path = np.asarray(trace.path, dtype=np.int64)
    steps, n = path.shape[:2]
    count = int(dataset.source_counts[map_id])
    found = [-1] * count if trace.found_steps is None else [int(s) for s in np.asarray(trace.found_steps)[:count]]
    data = {
        "steps": steps - 1,
        "agents": n,
        "dx": float(dataset.grid.cell_size),
        "path": path.reshape(-1).tolist(),
        "found": found,
        "sources": dataset.cells[map_id][:count].tolist(),
        "colours": [draw.agent_colour(a) for a in range(n)],
        "readings": None if trace.readings is None else significant(np.asarray(trace.readings).reshape(-1)),
        "fail": _fail_steps(trace.alive, n),
        "belief": None,
        "puffs": None,
    }
    if trace.belief is not None:
        data["belief"] = _belief_data(trace.belief, min(top_cells, dataset.grid.n_cells), dataset.grid.shape)
    if trace.puffs is not None:
        dx = float(dataset.grid.cell_size)
        box = np.full(3, -0.5 * dx), (np.array(dataset.grid.shape) - 0.5) * dx
        data["puffs"] = [_puff_data(p, box) for p in trace.puffs]
        data["puffMax"] = max((max(p[3]) for p in data["puffs"] if p[3]), default=0.0) or 1.0  # sizes by it
    return data


def _fail_steps(alive, n: int) -> list[int]:
    """Per drone, the first step it no longer flies (-1: it flies to the end)."""
    if alive is None:
        return [-1] * n
    alive = np.asarray(alive, dtype=bool)
    down = ~alive
    return [int(np.argmax(down[:, a])) if down[:, a].any() else -1 for a in range(n)]


def _belief_data(belief, k: int, shape) -> dict:
    """Per step the ``k`` most probable cells (flat ids, most probable first) and their P."""
    cells, probs, peak, mass = [], [], [], []
    for b in belief:
        b = np.asarray(b, dtype=np.float64)
        top = np.argpartition(-b, k - 1)[:k] if k < b.size else np.arange(b.size)
        top = top[np.argsort(-b[top], kind="stable")]
        p = b[top]
        keep = p >= (p[0] if p.size else 0.0) * BELIEF_FLOOR
        keep &= p > 0
        cells.append(top[keep].tolist())
        probs.append(significant(p[keep], 3))
        peak.append(float(f"{float(p[0]) if p.size else 0.0:.4g}"))
        total = float(b.sum())
        mass.append(float(f"{(float(p.sum()) / total) if total > 0 else 0.0:.4g}"))
    return {"cells": cells, "p": probs, "peak": peak, "mass": mass, "shape": list(shape), "k": k}


def _puff_data(puffs, box) -> list:
    """A step's puffs over the grid (centres in ``box``, its (low, high) corners in metres: the
    cells and half a cell around), the heaviest MAX_PUFFS, as [x..., y..., z..., grams...] rounded."""
    p = np.asarray(puffs, dtype=np.float64).reshape(-1, 4)
    p = p[np.all((p[:, :3] >= box[0]) & (p[:, :3] <= box[1]), axis=1)]
    if len(p) > MAX_PUFFS:
        p = p[np.argsort(-p[:, 3], kind="stable")[:MAX_PUFFS]]
    return [significant(p[:, 0]), significant(p[:, 1]), significant(p[:, 2]), significant(p[:, 3], 3)]


CONTROLS = (
    '<button id="play" type="button">&#9654; play</button>'
    '<input id="step" type="range" min="0" max="{steps}" value="0" step="1" aria-label="step">'
    '<span id="steplabel">step 0 / {steps}</span>'
    '<label>speed <select id="speed"><option value="1">1 step</option><option value="5" selected>5 steps</option>'
    '<option value="20">20 steps</option></select> per frame</label>'
)

PRELUDE = r"""
const E = DATA, T = E.steps, N = E.agents, dx = E.dx, idx = E.traces;
const slider = document.getElementById('step'), label = document.getElementById('steplabel');
const playButton = document.getElementById('play'), speed = document.getElementById('speed');
const status = document.getElementById('status');
let current = 0, timer = null;
function cell(t, a, d) { return E.path[(t * N + a) * 3 + d]; }
function flies(a, t) { return E.fail[a] < 0 || t < E.fail[a]; }
function beliefAt(t) { return Math.min(t, E.belief.cells.length - 1); }
function fmt(v) { return v === 0 ? '0' : Number(v).toPrecision(3); }
function esc(s) { return String(s).replace(/[&<>]/g, c => ({'&': '&amp;', '<': '&lt;', '>': '&gt;'})[c]); }
function frame(t) {  // the moving 3-D traces at step t: their ids and per-trace attributes
  const ids = [], X = [], Y = [], Z = [], C = [], S = [], Sy = [], Tx = [];
  for (let a = 0; a < N; a++) {  // each drone's path so far
    const x = [], y = [], z = [];
    for (let s = 0; s <= t; s++) { x.push(cell(s, a, 0) * dx); y.push(cell(s, a, 1) * dx); z.push(cell(s, a, 2) * dx); }
    ids.push(idx.trails[a]); X.push(x); Y.push(y); Z.push(z);
    C.push(E.colours[a]); S.push(4); Sy.push('circle'); Tx.push('');
  }
  const hx = [], hy = [], hz = [], hc = [], hs = [], ht = [];
  for (let a = 0; a < N; a++) {
    hx.push(cell(t, a, 0) * dx); hy.push(cell(t, a, 1) * dx); hz.push(cell(t, a, 2) * dx);
    const up = flies(a, t);
    hc.push(up ? E.colours[a] : '#7f7f7f'); hs.push(up ? 'circle' : 'x');
    let text = 'drone ' + a + ' (' + cell(t, a, 0) + ', ' + cell(t, a, 1) + ', ' + cell(t, a, 2) + ')';
    if (E.readings) text += ' reading ' + fmt(E.readings[t * N + a]);
    ht.push(text + (up ? '' : ' failed'));
  }
  ids.push(idx.heads); X.push(hx); Y.push(hy); Z.push(hz); C.push(hc); S.push(7); Sy.push(hs); Tx.push(ht);
  const found = E.found.map(s => s >= 0 && s <= t);
  ids.push(idx.sources); X.push(E.sources.map(c => c[0] * dx)); Y.push(E.sources.map(c => c[1] * dx));
  Z.push(E.sources.map(c => c[2] * dx)); C.push(found.map(f => f ? '#2ca02c' : '#d62728')); S.push(9);
  Sy.push('diamond'); Tx.push(E.found.map((s, m) => 'source ' + m + (s >= 0 ? ' found at step ' + s : ' not found')));
  let beliefLine = '';
  if (E.belief) {
    const b = beliefAt(t), cells = E.belief.cells[b], p = E.belief.p[b];
    const [nx, ny, nz] = E.belief.shape, bx = [], by = [], bz = [], bs = [], bt = [];
    for (let i = 0; i < cells.length; i++) {
      const f = cells[i], k = f % nz, j = Math.floor(f / nz) % ny, c = Math.floor(f / (ny * nz));
      bx.push(c * dx); by.push(j * dx); bz.push(k * dx);
      bs.push(3 + 14 * Math.sqrt(p[i] / E.belief.cmax));
      bt.push('(' + c + ', ' + j + ', ' + k + ') P ' + p[i]);
    }
    ids.push(idx.belief); X.push(bx); Y.push(by); Z.push(bz); C.push(p); S.push(bs); Sy.push('square'); Tx.push(bt);
    beliefLine = 'belief (step ' + b + '): largest cell P ' + E.belief.peak[b] + ', top ' + cells.length +
      ' cells hold ' + (100 * E.belief.mass[b]).toFixed(1) + ' % of the mass';
  }
  if (E.puffs) {
    const q = E.puffs[t], ps = q[3].map(g => 3 + 7 * Math.sqrt(g / E.puffMax));
    ids.push(idx.puffs); X.push(q[0]); Y.push(q[1]); Z.push(q[2]); C.push('#1f77b4'); S.push(ps); Sy.push('circle');
    Tx.push(q[3].map(g => 'puff ' + g + ' g'));
  }
  return {ids: ids, update: {x: X, y: Y, z: Z, 'marker.color': C, 'marker.size': S, 'marker.symbol': Sy, text: Tx},
    found: found, beliefLine: beliefLine};
}
function draw(t, plotted) {
  t = Math.max(0, Math.min(T, Math.round(t)));
  current = t;
  const f = frame(t), found = f.found, beliefLine = f.beliefLine;
  if (plotted !== false) Plotly.restyle(gd, f.update, f.ids);
  if (plotted !== false && side !== null) {  // the side panels: one update, its own redraw
    const cursor = {};
    for (const i of E.cursors) { cursor['shapes[' + i + '].x0'] = t; cursor['shapes[' + i + '].x1'] = t; }
    if (idx.now !== undefined) {
      const ry = []; for (let a = 0; a < N; a++) ry.push(E.readings[t * N + a]);
      Plotly.update(side, {x: [new Array(N).fill(t)], y: [ry]}, cursor, [idx.now]);
    } else Plotly.relayout(side, cursor);
  }
  slider.value = t;
  label.textContent = 'step ' + t + ' / ' + T;
  let rows = '';
  for (let a = 0; a < N; a++) {
    const up = flies(a, t);
    rows += '<tr><td><span class="swatch" style="background:' + E.colours[a] + '"></span>drone ' + a + '</td><td>(' +
      cell(t, a, 0) + ', ' + cell(t, a, 1) + ', ' + cell(t, a, 2) + ')</td><td>' +
      (E.readings ? fmt(E.readings[t * N + a]) : '-') + '</td><td>' +
      (up ? 'flying' : 'failed at step ' + E.fail[a]) + '</td></tr>';
  }
  const events = E.found.map((s, m) => 'source ' + m + ': ' + (s >= 0 ? 'found at step ' + s : 'not found'));
  status.innerHTML = '<b>step ' + t + '</b>: found ' + found.filter(Boolean).length + ' / ' + found.length +
    ' sources. ' + esc(events.join('; ')) + '<table><tr><th>drone</th><th>cell (i, j, k)</th><th>reading (g/m^3)</th>' +
    '<th>state</th></tr>' + rows + '</table><div class="note">' + esc(beliefLine) + '</div>';
}
function stop() { if (timer !== null) { clearInterval(timer); timer = null; } playButton.innerHTML = '&#9654; play'; }
function play() {
  if (current >= T) draw(0);
  playButton.innerHTML = '&#10074;&#10074; pause';
  timer = setInterval(function () {
    const next = Math.min(T, current + Number(speed.value));
    draw(next);
    if (next >= T) stop();
  }, 120);
}
(function () {  // the figure at step 0 before it is first drawn: one drawing, not two
  const f = frame(0);
  f.ids.forEach(function (id, n) {
    for (const key in f.update) {
      const parts = key.split('.');
      let o = FIGURE.data[id];
      for (let i = 0; i < parts.length - 1; i++) { o[parts[i]] = o[parts[i]] || {}; o = o[parts[i]]; }
      o[parts[parts.length - 1]] = f.update[key][n];
    }
  });
})();
"""

SCRIPT = r"""
playButton.addEventListener('click', function () { if (timer === null) play(); else stop(); });
slider.addEventListener('input', function () { stop(); draw(Number(slider.value)); });
window.plumetraceView = {nSteps: T, step: function () { return current; }, setStep: function (t) { stop(); draw(t); },
  traces: idx};
draw(0, false);  // the figure was drawn at step 0 (PRELUDE): the table and labels only
"""


def episode_html(
    dataset: MapDataset, map_id: int, trace: EpisodeTrace, title: str | None = None, top_cells: int = TOP_CELLS
) -> str:
    """The episode view's page text (see the module docstring)."""
    plotly_modules("the episode view")
    map_id = dataset.check_map_id(map_id)
    trace = check_trace(dataset, map_id, trace)
    data = episode_data(dataset, map_id, trace, top_cells)
    figure, side = episode_figure(dataset, map_id, trace, data)
    steps, n = np.shape(trace.path)[:2]
    found = sum(1 for s in data["found"] if s >= 0)
    subtitle = (
        f"map {map_id}, {dataset.grid.shape[0]} x {dataset.grid.shape[1]} x {dataset.grid.shape[2]} cells of "
        f"{dataset.grid.cell_size:g} m, {n} drones, {steps - 1} steps, {found} / {len(data['found'])} sources found, "
        f"{draw.wind_label(dataset.config.wind_direction)}. Drag to turn the scene; the slider steps through "
        "the episode."
    )
    return page_html(
        title or f"{trace.policy} on map {map_id}",
        figure,
        side=side,
        data=data,
        script=SCRIPT,
        prelude=PRELUDE,
        controls=CONTROLS.format(steps=steps - 1),
        subtitle=subtitle,
        needed_by="the episode view",
    )


def write_episode_view(
    out: str | Path,
    dataset: MapDataset,
    map_id: int,
    trace: EpisodeTrace,
    title: str | None = None,
    top_cells: int = TOP_CELLS,
) -> Path:
    """Write the episode view to ``out`` (.html, atomically); returns its Path."""
    return write_page(out, episode_html(dataset, map_id, trace, title, top_cells))


def describe(path: str | Path) -> str:
    """A one-line note of a written view, for the command line."""
    path = Path(path)
    return f"{path} ({path.stat().st_size / 1e6:.1f} MB)"
