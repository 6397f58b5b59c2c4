"""The report page: summary, 3-D view with a move slider, stage sheet — one self-contained HTML file.

plotly.js (from the ``plotly`` package, MIT) is inlined, the viewer script ``viewer.js`` and the
stage sheet (a PNG as a ``data:`` URI) too, so the page opens offline and asks nothing of the
network. Why plotly: a maintained WebGL 3-D plotting library with camera controls that draws
the structure as one mesh (only the exposed faces, a few hundred thousand triangles at 25,000
parts), instead of a hand-written renderer. Pure: data in, the page's text out; the same job
gives the same bytes.
"""

from __future__ import annotations

import base64
import json
from dataclasses import asdict
from html import escape
from importlib import resources

from pnpcam.errors import RenderError
from pnpcam.report.model import Summary


def plotly_js() -> str:
    """The plotly.js bundle shipped in the ``plotly`` package, or a RenderError saying how to get it."""
    try:
        from plotly.offline import get_plotlyjs
    except ImportError as exc:  # pragma: no cover - plotly is a dependency
        raise RenderError("the report needs plotly: pip install plotly") from exc
    js: str = get_plotlyjs()
    return js


def viewer_js() -> str:
    return resources.files("pnpcam.report").joinpath("viewer.js").read_text(encoding="utf-8")


def _hms(s: float) -> str:
    h, r = divmod(round(s), 3600)
    m, sec = divmod(r, 60)
    return f"{h}:{m:02d}:{sec:02d}"


def _rows(s: Summary) -> list[tuple[str, str]]:
    bound = "unknown" if s.lower_bound is None else (
        f"{s.lower_bound:,} (cost is +{(s.cost / s.lower_bound - 1) * 100:.2f} % above)" if s.lower_bound
        else f"{s.lower_bound:,}")
    rows = [
        ("machine", f"{s.machine} ({s.firmware})"),
        ("strategy", s.strategy),
        ("parts", f"source {s.source_parts:,}, destination {s.destination_parts:,}; stock "
                  f"{s.stock_supplied:,} supplied, {s.stock_received:,} received"),
        ("moves", f"{s.moves:,} in {s.stages:,} stages"),
        ("Eq. 1 cost", f"{s.cost:,}"),
        ("lower bound", bound),
        ("estimated machine time", f"{_hms(s.machine_time_s)} ({s.machine_time_s:,.1f} s, ruckig, homing excluded)"),
    ]
    if s.travel_m is not None:
        rows.append(("travel", f"{s.travel_m:,.1f} m"))
    rows.append(("verification", s.verdict))
    return rows


CSS = """
body{font:15px/1.4 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#222;background:#fafafa}
header{padding:14px 22px;background:#2d3e50;color:#fff}
header h1{font-size:20px;margin:0}
main{padding:10px 22px;max-width:1400px}
table.summary{border-collapse:collapse;margin:8px 0 16px}
table.summary th{text-align:left;padding:3px 14px 3px 0;font-weight:600;white-space:nowrap;vertical-align:top}
table.summary td{padding:3px 0}
.ok{color:#17702c;font-weight:600}.bad{color:#b3261e;font-weight:600}
#view{width:100%;height:560px;background:#fff;border:1px solid #ddd}
.controls{display:flex;gap:10px;align-items:center;margin:8px 0}
.controls input[type=range]{flex:1}
#move-label{font-variant-numeric:tabular-nums;min-height:1.4em;margin:4px 0 10px}
.legend span{display:inline-block;margin-right:16px}
.legend i{display:inline-block;width:12px;height:12px;margin-right:5px;vertical-align:-1px;border:1px solid #0003}
img.sheet{max-width:100%;border:1px solid #ddd;background:#fff}
"""

LEGEND = [("rgb(175,175,175)", "in place"), ("rgb(60,170,80)", "moves later"), ("rgb(90,130,200)", "stock"),
          ("rgb(215,60,50)", "moved by this move (outline: where it came from, and carried)"),
          ("rgb(230,140,0)", "tool-tip path of this move")]


def report_html(s: Summary, data: dict[str, object], stage_png: bytes | None, note: str = "") -> str:
    """The page's HTML text. ``data`` is :func:`pnpcam.report.model.viewer_data`'s output;
    ``stage_png`` the stage sheet (None leaves it out, with ``note`` saying why)."""
    n = int(str(data["n_moves"]))
    rows = "".join(
        f"<tr><th>{escape(k)}</th><td{' class=' + ('ok' if s.verified_ok else 'bad') if k == 'verification' and s.verified_ok is not None else ''}>"
        f"{escape(v)}</td></tr>" for k, v in _rows(s))
    legend = "".join(f'<span><i style="background:{c}"></i>{escape(t)}</span>' for c, t in LEGEND)
    if stage_png is not None:
        sheet = (f'<img class="sheet" alt="the plan stage by stage" '
                 f'src="data:image/png;base64,{base64.b64encode(stage_png).decode("ascii")}">')
    else:
        sheet = f"<p>{escape(note or 'no stage sheet')}</p>"
    payload = json.dumps({"summary": asdict(s), **data}, separators=(",", ":"), sort_keys=True)
    payload = payload.replace("</", "<\\/")
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        # nothing may be fetched: no origin is allowed but the page's own inline code and data: images
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
        "script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; img-src data: blob:; "
        "worker-src blob:\">",
        f"<title>pnpcam report: {escape(s.title)}</title>",
        f"<style>{CSS}</style></head><body>",
        f"<header><h1>{escape(s.title)}</h1></header><main>",
        f'<table class="summary">{rows}</table>',
        "<h2>The job move by move</h2>",
        f'<div class="legend">{legend}</div>',
        '<div class="controls"><button id="prev" type="button">◀</button>'
        f'<input id="move" type="range" min="0" max="{n}" value="{n}" step="1" aria-label="move">'
        '<button id="next" type="button">▶</button><button id="play" type="button">▶ play</button></div>',
        '<div id="move-label"></div>',
        '<div id="view"></div>',
        "<p>Drag to turn, scroll to zoom. Cells are parts; the slider shows the structure after each move.</p>",
        "<h2>Stages</h2>",
        sheet,
        f'<script type="application/json" id="pnpcam-data">{payload}</script>',
        f"<script>{plotly_js()}</script>",
        f"<script>{viewer_js()}</script>",
        "</main></body></html>",
        "",
    ])
