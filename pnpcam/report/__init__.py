"""The job report: one self-contained HTML page (summary, stage sheet, 3-D view with a move slider).

:mod:`pnpcam.report.model` turns a built job into the page's data (pure);
:mod:`pnpcam.report.page` writes the page around it with plotly.js inlined (no network at view
time) and the viewer script ``viewer.js`` shipped beside it.
"""
