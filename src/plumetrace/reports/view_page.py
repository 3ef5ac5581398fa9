"""One self-contained HTML page around a plotly figure: plotly.js is embedded (the page opens
offline, from a file, with no network), the figure and the page's own data go in as JSON, and a
small script of the page's own drives it. The episode view (reports.view) and the results view
(reports.view_results) are built on it.

Which plotly.js: a page whose traces are all of plotly.js's gl3d partial bundle (GL3D_TRACES:
the episode views) embeds that bundle, vendored beside this module (vendor/README.md says which
release and how to refresh it), a third of the full library and the larger part of the time a
page takes to open; any other page embeds the full plotly.js of the installed plotly package.

    html = page_html(title, figure, data=..., script=..., controls=..., subtitle=...)
    write_page(path, html)

plotly (the [view] extra) is imported only here and only when a page is made.
"""

from __future__ import annotations

import html as _html
import json
from pathlib import Path

from plumetrace.errors import check
from plumetrace.extras import require

GL3D_BUNDLE = Path(__file__).with_name("vendor") / "plotly-gl3d.min.js"
GL3D_TRACES = frozenset({"cone", "isosurface", "mesh3d", "scatter", "scatter3d", "streamtube", "surface", "volume"})
HEADLESS_CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""Chromium's flags to open these pages headless (the tests, benchmarks/view_size.py): software
WebGL, and nothing of the browser's own on the network (on a closed network its background
requests fail, many at a time)."""

STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0; color: #222; background: #fff; }
header { padding: 10px 16px 4px; }
h1 { font-size: 18px; margin: 0 0 2px; }
.sub { color: #555; font-size: 13px; }
#controls { display: flex; align-items: center; gap: 10px; padding: 6px 16px; font-size: 14px; }
#controls input[type=range] { flex: 1; }
#controls button { min-width: 80px; }
#plots { display: flex; width: 100%; }
#view { flex: 1 1 62%; min-width: 0; }
#side { flex: 1 1 38%; min-width: 0; }
#before { padding: 0 16px; }
#status { padding: 4px 16px 16px; font-size: 13px; }
table { border-collapse: collapse; margin: 6px 0; font-size: 13px; }
th, td { border-bottom: 1px solid #ddd; padding: 3px 10px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
.swatch { display: inline-block; width: 10px; height: 10px; margin-right: 5px; border-radius: 2px; }
.note { color: #666; font-size: 12px; }
"""


def plotly_modules(needed_by: str):
    """(plotly.graph_objects, plotly.io), or the one-line error naming the [view] extra."""
    require("plotly", "view", needed_by)
    go = require("plotly.graph_objects", "view", needed_by, package="plotly")
    pio = require("plotly.io", "view", needed_by, package="plotly")
    return go, pio


def plotly_js(*figures) -> str:
    """The plotly.js to embed for ``figures`` (None skipped): the gl3d partial bundle when every
    trace is one of GL3D_TRACES, otherwise the installed plotly package's full plotly.js."""
    types = {trace.type for figure in figures if figure is not None for trace in figure.data}
    if types <= GL3D_TRACES:
        return GL3D_BUNDLE.read_text(encoding="utf-8")
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def _script_json(value) -> str:
    """JSON that is safe inside a <script> element."""
    return value.replace("</", "<\\/")


def page_html(
    title: str,
    figure,
    side=None,
    data: dict | None = None,
    script: str = "",
    prelude: str = "",
    controls: str = "",
    subtitle: str = "",
    before: str = "",
    after: str = "",
    height: int = 720,
    needed_by: str = "the HTML view",
) -> str:
    """The page's text: a header, ``controls`` and ``before`` (HTML), the figure in
    ``<div id="view">`` (``height`` pixels; ``side``, a second figure, beside it in ``<div
    id="side">``), a ``<div id="status">`` and ``after`` (HTML).
    ``data`` is given to the scripts as the constant DATA; ``prelude`` runs before the figure is
    drawn (it may change FIGURE), ``script`` once it is (with ``gd``, the plot's element);
    ``window.plumetraceReady`` is true from then on. The page marks ``plumetrace:start``,
    ``:plot``, ``:plotted`` and ``:ready`` on the performance timeline."""
    _, pio = plotly_modules(needed_by)
    figure_json = pio.to_json(figure, validate=False, remove_uids=True)
    side_json = "null" if side is None else pio.to_json(side, validate=False, remove_uids=True)
    data_json = json.dumps(data or {}, separators=(",", ":"), allow_nan=False)
    return "\n".join(
        [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{_html.escape(title)}</title>",
            f"<style>{STYLE}</style>",
            "</head><body>",
            f'<header><h1>{_html.escape(title)}</h1><div class="sub">{_html.escape(subtitle)}</div></header>',
            f'<div id="controls">{controls}</div>' if controls else "",
            f'<div id="before">{before}</div>' if before else "",
            f'<div id="plots"><div id="view" style="height: {int(height)}px"></div>'
            + (f'<div id="side" style="height: {int(height)}px"></div>' if side is not None else "")
            + "</div>",
            '<div id="status"></div>',
            after,
            "<script>performance.mark('plumetrace:start');</script>",
            f'<script type="text/javascript">{plotly_js(figure, side)}</script>',
            f'<script type="text/javascript">const FIGURE = {_script_json(figure_json)};\n'
            f"const SIDE = {_script_json(side_json)};\n"
            f"const DATA = {_script_json(data_json)};</script>",
            '<script type="text/javascript">',
            "window.plumetraceReady = false;",
            "performance.mark('plumetrace:plot');",
            "const gd = document.getElementById('view'), side = document.getElementById('side');",
            "const CONFIG = {responsive: true, displaylogo: false};",
            prelude,
            "Plotly.newPlot(gd, FIGURE.data, FIGURE.layout, CONFIG).then(function () {",
            "return SIDE === null ? null : Plotly.newPlot(side, SIDE.data, SIDE.layout, CONFIG);",
            "}).then(function () {",
            "performance.mark('plumetrace:plotted');",
            script,
            "performance.mark('plumetrace:ready');",
            "window.plumetraceReady = true;",
            "});",
            "</script>",
            "</body></html>",
            "",
        ]
    )


def write_page(path: str | Path, text: str) -> Path:
    """Write a page atomically (files.atomic_write); returns its Path."""
    from plumetrace.files import atomic_write

    path = Path(path)
    check(path.suffix.lower() in (".html", ".htm"), f"HTML view {str(path)!r} must end in .html or .htm")
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), suffix=".html")
    return path


def significant(values, digits: int = 4) -> list:
    """Floats rounded to ``digits`` significant digits, as a JSON-ready list (a smaller file)."""
    return [float(f"{float(v):.{digits}g}") for v in values]
