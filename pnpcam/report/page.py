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
from pnpcam.report.setup import SetupSheet, Spot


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
        ("estimated machine time", f"{_hms(s.machine_time_s)} ({s.machine_time_s:,.1f} s; {s.timing_model}; "
                                   "homing excluded)"),
    ]
    if s.time_bound_s is not None:
        rows.append(("machine-time lower bound", f"{_hms(s.time_bound_s)} ({s.time_bound_s:,.1f} s; the estimate is "
                                                 f"{s.machine_time_s / max(s.time_bound_s, 1e-9):.2f}× the bound)"))
    if s.travel_m is not None:
        rows.append(("travel", f"{s.travel_m:,.1f} m"))
    if s.sense:
        rows.append(("vacuum switch", s.sense))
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
table.grid{border-collapse:collapse;margin:6px 0 12px;font-variant-numeric:tabular-nums}
table.grid th,table.grid td{border:1px solid #ddd;padding:2px 8px;text-align:right}
#settings td,#settings th{text-align:left}
"""

LEGEND = [("rgb(175,175,175)", "in place"), ("rgb(60,170,80)", "moves later"), ("rgb(90,130,200)", "stock"),
          ("rgb(215,60,50)", "moved by this move (outline: where it came from, and carried)"),
          ("rgb(230,140,0)", "tool-tip path of this move")]


def _f(v: float) -> str:
    return f"{v:,.2f}".rstrip("0").rstrip(".")


def _range(r: tuple[float, float]) -> str:
    return f"{_f(r[0])} to {_f(r[1])}"


def _spots_table(spots: tuple[Spot, ...], what: str, tid: str) -> str:
    if not spots:
        return f"<p>{escape(what)}: none.</p>"
    rows = "".join(f"<tr><td>{n}</td><td>[{sp.cell[0]}, {sp.cell[1]}, {sp.cell[2]}]</td><td>{_f(sp.x_mm)}</td>"
                   f"<td>{_f(sp.y_mm)}</td><td>{_f(sp.z_mm)}</td></tr>" for n, sp in enumerate(spots, start=1))
    table = (f'<table class="grid" id="{tid}"><thead><tr><th>#</th><th>cell</th><th>X mm (centre)</th>'
             f"<th>Y mm (centre)</th><th>Z mm (bottom)</th></tr></thead><tbody>{rows}</tbody></table>")
    head = f"{escape(what)}: {len(spots):,} parts"
    if len(spots) > 12:
        return f"<details><summary>{head} (list)</summary>{table}</details>"
    return f"<p>{head}:</p>{table}"


def bed_svg(sh: SetupSheet) -> str:
    """Top view of the bed (inline SVG, mm, Y up): the envelope, the grid, the columns of the
    structure at the start (grey) and the outline of the destination's (dashed), the stock to
    put in place (blue) and the parts given back (blue outline)."""
    (x0, x1), (y0, y1) = sh.envelope_mm[0], sh.envelope_mm[1]
    w, h = max(x1 - x0, 1e-9), max(y1 - y0, 1e-9)
    px = 560.0 / max(w, h)
    s, (gx, gy, _) = sh.part_mm, sh.grid_origin_mm

    def X(x: float) -> str:
        return f"{(x - x0) * px:.1f}"

    def Y(y: float) -> str:
        return f"{(y1 - y) * px:.1f}"

    c = f"{s * px:.1f}"

    def cell(i: int, j: int, style: str, n: int = 1) -> str:
        return (f'<rect x="{X(gx + i * s)}" y="{Y(gy + (j + 1) * s)}" width="{n * s * px:.1f}" height="{c}" '
                f'class="{style}"/>')

    def runs(cols: tuple[tuple[int, int], ...], style: str) -> list[str]:
        """One rectangle per run of neighbouring columns along X."""
        out: list[str] = []
        run: list[int] | None = None  # [i0, i1, j]
        for j, i in sorted((b, a) for a, b in cols):
            if run is not None and run[2] == j and i == run[1] + 1:
                run[1] = i
                continue
            if run is not None:
                out.append(cell(run[0], run[2], style, run[1] - run[0] + 1))
            run = [i, i, j]
        if run is not None:
            out.append(cell(run[0], run[2], style, run[1] - run[0] + 1))
        return out

    parts = [f'<rect x="0" y="0" width="{w * px:.1f}" height="{h * px:.1f}" class="env"/>',
             f'<rect x="{X(gx)}" y="{Y(gy + sh.grid_shape[1] * s)}" width="{sh.grid_shape[0] * s * px:.1f}" '
             f'height="{sh.grid_shape[1] * s * px:.1f}" class="grid"/>']
    parts += runs(sh.columns_start, "src")
    parts += runs(sh.columns_end, "dst")
    parts += [cell(sp.cell[0], sp.cell[1], "stock-in") for sp in sh.stock_in if sp.cell[2] == 0]
    parts += [cell(sp.cell[0], sp.cell[1], "stock-out") for sp in sh.stock_out if sp.cell[2] == 0]
    parts.append(f'<text x="4" y="{h * px - 4:.1f}" class="lbl">X{_f(x0)} Y{_f(y0)}</text>')
    parts.append(f'<text x="{w * px - 4:.1f}" y="14" class="lbl end">X{_f(x1)} Y{_f(y1)}</text>')
    style = ("<style>.env{fill:#fff;stroke:#777}.grid{fill:none;stroke:#bbb;stroke-dasharray:4 3}"
             ".src{fill:#b4b4b4}.dst{fill:#2d3e50;fill-opacity:.18}"
             ".stock-in{fill:#5a82c8}.stock-out{fill:none;stroke:#5a82c8;stroke-width:1.5}"
             ".lbl{font:11px sans-serif;fill:#555}.end{text-anchor:end}</style>")
    return (f'<svg id="bed-map" xmlns="http://www.w3.org/2000/svg" width="{w * px:.0f}" height="{h * px:.0f}" '
            f'viewBox="0 0 {w * px:.1f} {h * px:.1f}" role="img" aria-label="top view of the bed">{style}'
            + "".join(parts) + "</svg>")


def setup_html(sh: SetupSheet) -> str:
    """The setup sheet section: inputs, bed, work zero, stock to place, parts given back, the
    controller settings the program assumes."""
    ins = "".join(
        f"<tr><th>{escape(i.role)}</th><td>{escape(i.file)} ({escape(i.kind)}"
        + (f", {' × '.join(_f(v) for v in i.size_mm)} mm" if i.size_mm else "")
        + (f", scale {i.scale:g}" if i.scale is not None else "")
        + (f", {i.parts:,} parts" if i.parts is not None else "") + ")</td></tr>" for i in sh.inputs)
    (ex, ey, ez) = sh.envelope_mm
    bed = [("parts", f"{_f(sh.part_mm)} mm cubes (the grid's pitch)"),
           ("machine envelope", f"X {_range(ex)}, Y {_range(ey)}, Z {_range(ez)} mm (tool tip, work coordinates)"),
           ("grid", f"{sh.grid_shape[0]} × {sh.grid_shape[1]} × {sh.grid_shape[2]} cells from X{_f(sh.grid_origin_mm[0])} "
                    f"Y{_f(sh.grid_origin_mm[1])} Z{_f(sh.grid_origin_mm[2])}")]
    if sh.footprint_start_mm is not None:
        fx, fy = sh.footprint_start_mm
        bed.append(("footprint at the start", f"X {_range(fx)}, Y {_range(fy)} mm (structure and stock)"))
    if sh.footprint_end_mm is not None:
        fx, fy = sh.footprint_end_mm
        bed.append(("footprint at the end", f"X {_range(fx)}, Y {_range(fy)} mm"))
    if sh.placement:
        bed.append(("placement", sh.placement))
    bed_rows = "".join(f"<tr><th>{escape(k)}</th><td>{escape(v)}</td></tr>" for k, v in bed)
    req = "".join(f"<tr><td><code>{escape(r.setting)}</code></td><td>{escape(r.value)}</td><td>{escape(r.why)}</td></tr>"
                  for r in sh.requirements)
    req_html = (f'<table class="grid" id="settings"><thead><tr><th>setting</th><th>value</th><th>why</th></tr>'
                f"</thead><tbody>{req}</tbody></table>" if req else "<p>No settings known for this firmware.</p>")
    return "\n".join([
        '<section id="setup"><h2>Setup sheet</h2>',
        f'<table class="summary">{ins}{bed_rows}</table>' if ins or bed_rows else "",
        f'<h3>Work zero</h3><p id="work-zero">{escape(sh.work_zero)}</p>',
        "<h3>The bed from above</h3>",
        '<p class="legend"><span><i style="background:#b4b4b4"></i>the structure at the start</span>'
        '<span><i style="background:#c9ced4"></i>the structure at the end (shaded over)</span>'
        '<span><i style="background:#5a82c8"></i>stock to put in place</span>'
        '<span><i style="background:#fff;border:2px solid #5a82c8"></i>parts given back</span>'
        "<span>frame: the machine envelope; dashed: the grid</span></p>",
        bed_svg(sh),
        "<h3>Before the start</h3>",
        _spots_table(sh.stock_in, "Stock parts to put in place before the start", "stock-in"),
        "<h3>After the job</h3>",
        _spots_table(sh.stock_out, "Parts the job gives back, where they will stand", "stock-out"),
        "<h3>Controller settings the program assumes</h3>",
        req_html,
        "</section>",
    ])


def report_html(s: Summary, data: dict[str, object], stage_png: bytes | None, note: str = "",
                setup: SetupSheet | None = None) -> str:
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
        "" if setup is None else setup_html(setup),
        "<h2>The job move by move</h2>",
        f'<div class="legend">{legend}</div>',
        '<div class="controls"><button id="prev" type="button">◀</button>'
        f'<input id="move" type="range" min="0" max="{n}" value="{n}" step="1" aria-label="move">'
        '<button id="next" type="button">▶</button><button id="play" type="button">▶ play</button>'
        '<label>line <input id="line" type="number" min="1" step="1" style="width:7em" aria-label="G-code line">'
        '</label><button id="first-bad" type="button" hidden>first violation</button></div>',
        '<div id="move-label"></div>',
        '<div id="view"></div>',
        "<p>Drag to turn, scroll to zoom. Axes in mm (work coordinates of the tool tip); the grey frame is the "
        "machine envelope on the bed. The slider shows the structure after each move; the orange path is "
        + ("what the program file commands (traced line by line)" if data.get("path_source") == "program"
           else "the plan's toolpath") + "; red crosses mark violations. Open <code>#line=N</code> to jump to "
        "the move holding G-code line N, <code>#move=K</code> to move K.</p>",
        "<h2>Stages</h2>",
        sheet,
        f'<script type="application/json" id="pnpcam-data">{payload}</script>',
        f"<script>{plotly_js()}</script>",
        f"<script>{viewer_js()}</script>",
        "</main></body></html>",
        "",
    ])
