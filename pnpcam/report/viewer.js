// pnpcam report viewer: the structure after move k as one mesh of its exposed faces (plotly mesh3d),
// the part moved by move k, where it came from, and the tool-tip path of move k (what the program file
// commands), on the machine's bed, in work millimetres; violations marked where they happen.
// Input: the JSON in <script id="pnpcam-data"> (see pnpcam/report/model.py). No network.
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("pnpcam-data").textContent);
  function i32(s) {
    var b = atob(s), u = new Uint8Array(b.length);
    for (var i = 0; i < b.length; i++) u[i] = b.charCodeAt(i);
    return new Int32Array(u.buffer);
  }
  var NX = D.shape[0], NY = D.shape[1], NZ = D.shape[2], N = D.n_moves;
  function at(x, y, z) { return (x * NY + y) * NZ + z; }
  var occ = new Uint8Array(NX * NY * NZ), fin = new Uint8Array(NX * NY * NZ), stk = new Uint8Array(NX * NY * NZ);
  var init = i32(D.initial), fc = i32(D.final), sc = i32(D.stock);
  var picks = i32(D.picks), places = i32(D.places), stages = i32(D.stages);
  var path = i32(D.path), pstart = i32(D.path_start), cum = i32(D.cum_tenths_s), S = D.path_scale;
  var P = D.part_mm, O = D.origin_mm, ENV = D.envelope_mm, firstLine = i32(D.first_line);
  var vLines = i32(D.viol_lines), vMoves = i32(D.viol_moves), vAt = i32(D.viol_at);
  function mx(x) { return O[0] + x * P; }
  function my(y) { return O[1] + y * P; }
  function mz(z) { return O[2] + z * P; }
  var i, c;
  for (i = 0; i < fc.length; i += 3) fin[at(fc[i], fc[i + 1], fc[i + 2])] = 1;
  for (i = 0; i < sc.length; i += 3) stk[at(sc[i], sc[i + 1], sc[i + 2])] = 1;
  // every cell that is ever occupied: the only ones to look at when drawing
  var seen = new Uint8Array(NX * NY * NZ), cand = [];
  function note(x, y, z) { c = at(x, y, z); if (!seen[c]) { seen[c] = 1; cand.push(c); } }
  for (i = 0; i < init.length; i += 3) { occ[at(init[i], init[i + 1], init[i + 2])] = 1; note(init[i], init[i + 1], init[i + 2]); }
  for (i = 0; i < places.length; i += 3) note(places[i], places[i + 1], places[i + 2]);
  cand.sort(function (a, b) { return a - b; });

  var applied = 0;  // moves applied to occ
  function goTo(k) {
    while (applied < k) {
      var m = 3 * applied;
      occ[at(picks[m], picks[m + 1], picks[m + 2])] = 0;
      occ[at(places[m], places[m + 1], places[m + 2])] = 1;
      applied++;
    }
    while (applied > k) {
      applied--;
      var q = 3 * applied;
      occ[at(places[q], places[q + 1], places[q + 2])] = 0;
      occ[at(picks[q], picks[q + 1], picks[q + 2])] = 1;
    }
  }

  var GREY = [175, 175, 175], GREEN = [60, 170, 80], BLUE = [90, 130, 200], RED = [215, 60, 50];
  // faces: direction, neighbour offset, 4 corners, shade
  var FACES = [
    [[0, 0, 1], [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], 1.0],
    [[0, 0, -1], [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0]], 0.45],
    [[1, 0, 0], [[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]], 0.72],
    [[-1, 0, 0], [[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0]], 0.62],
    [[0, 1, 0], [[0, 1, 0], [0, 1, 1], [1, 1, 1], [1, 1, 0]], 0.82],
    [[0, -1, 0], [[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], 0.55]
  ];
  function rgb(col, s) {
    return "rgb(" + Math.round(col[0] * s) + "," + Math.round(col[1] * s) + "," + Math.round(col[2] * s) + ")";
  }
  function structure(k) {
    var X = [], Y = [], Z = [], I = [], J = [], K = [], C = [];
    var hot = k > 0 ? at(places[3 * k - 3], places[3 * k - 2], places[3 * k - 1]) : -1;
    for (var n = 0; n < cand.length; n++) {
      var cc = cand[n];
      if (!occ[cc]) continue;
      var z = cc % NZ, y = ((cc - z) / NZ) % NY, x = (cc - z - y * NZ) / (NY * NZ);
      var col = cc === hot ? RED : stk[cc] ? BLUE : fin[cc] ? GREY : GREEN;
      for (var f = 0; f < 6; f++) {
        var d = FACES[f][0], ax = x + d[0], ay = y + d[1], az = z + d[2];
        if (ax >= 0 && ay >= 0 && az >= 0 && ax < NX && ay < NY && az < NZ && occ[at(ax, ay, az)]) continue;
        if (az < 0) continue;  // the bed hides bottom faces on layer 0
        var v = X.length, q = FACES[f][1];
        for (var e = 0; e < 4; e++) { X.push(mx(x + q[e][0])); Y.push(my(y + q[e][1])); Z.push(mz(z + q[e][2])); }
        I.push(v, v); J.push(v + 1, v + 2); K.push(v + 2, v + 3);
        var s = rgb(col, FACES[f][2]);
        C.push(s, s);
      }
    }
    return {type: "mesh3d", x: X, y: Y, z: Z, i: I, j: J, k: K, facecolor: C, flatshading: true,
            lighting: {ambient: 1, diffuse: 0, specular: 0, roughness: 1, fresnel: 0},
            hoverinfo: "skip", name: "structure", showscale: false};
  }
  function cubeEdges(x, y, z, h) {
    // the 12 edges of the cube [x, x+h] × [y, y+h] × [z, z+h] (mm) as one polyline with gaps (null)
    var X = [], Y = [], Z = [];
    var C = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]];
    for (var lev = 0; lev < 2; lev++) {
      for (var e = 0; e <= 4; e++) { var p = C[e % 4]; X.push(x + p[0] * h); Y.push(y + p[1] * h); Z.push(z + lev * h); }
      X.push(null); Y.push(null); Z.push(null);
    }
    for (var e2 = 0; e2 < 4; e2++) {
      var r = C[e2];
      X.push(x + r[0] * h, x + r[0] * h, null); Y.push(y + r[1] * h, y + r[1] * h, null); Z.push(z, z + h, null);
    }
    return [X, Y, Z];
  }
  // the machine envelope's floor (the bed) and the grid's outline on it
  function bed() {
    var x0 = ENV[0][0], x1 = ENV[0][1], y0 = ENV[1][0], y1 = ENV[1][1], z0 = ENV[2][0];
    var gx0 = mx(0), gx1 = mx(NX), gy0 = my(0), gy1 = my(NY), gz = mz(0);
    return {type: "scatter3d", mode: "lines", hoverinfo: "skip", name: "bed",
            x: [x0, x1, x1, x0, x0, null, gx0, gx1, gx1, gx0, gx0],
            y: [y0, y0, y1, y1, y0, null, gy0, gy0, gy1, gy1, gy0],
            z: [z0, z0, z0, z0, z0, null, gz, gz, gz, gz, gz],
            line: {color: "rgb(120,120,120)", width: 2}};
  }
  function violations() {
    var X = [], Y = [], Z = [], T = [];
    for (var v = 0; v < vLines.length; v++) {
      X.push(vAt[3 * v] / S); Y.push(vAt[3 * v + 1] / S); Z.push(vAt[3 * v + 2] / S);
      T.push("line " + vLines[v] + (vMoves[v] ? " (move " + vMoves[v] + ")" : "") + ": " + D.viol_reasons[v]);
    }
    return {type: "scatter3d", mode: "markers", x: X, y: Y, z: Z, text: T, hoverinfo: "text", name: "violations",
            marker: {symbol: "x", size: 7, color: "rgb(200,0,0)"}};
  }
  function overlays(k) {
    var out = [];
    if (k < 1) {
      out.push({type: "scatter3d", mode: "lines", x: [], y: [], z: [], name: "path"});
      out.push({type: "scatter3d", mode: "lines", x: [], y: [], z: [], name: "picked from"});
      out.push({type: "scatter3d", mode: "lines", x: [], y: [], z: [], name: "carried"});
      return out;
    }
    var m = k - 1, a = pstart[m], b = pstart[m + 1], X = [], Y = [], Z = [], zmax = -1e9, top = a;
    // a joined path stores each move's first point once: it is the previous move's last
    if (D.path_joined && m > 0 && a > 0) a -= 1;
    top = a;
    for (var p = a; p < b; p++) {
      X.push(path[3 * p] / S); Y.push(path[3 * p + 1] / S); Z.push(path[3 * p + 2] / S);
      if (path[3 * p + 2] >= zmax) { zmax = path[3 * p + 2]; top = p; }
    }
    out.push({type: "scatter3d", mode: "lines", x: X, y: Y, z: Z, line: {color: "rgb(230,140,0)", width: 5},
              hoverinfo: "skip", name: "path"});
    var pe = cubeEdges(mx(picks[3 * m]), my(picks[3 * m + 1]), mz(picks[3 * m + 2]), P);
    out.push({type: "scatter3d", mode: "lines", x: pe[0], y: pe[1], z: pe[2], line: {color: "rgb(215,60,50)", width: 3},
              hoverinfo: "skip", name: "picked from"});
    // the carried part hangs under the tip at the last point of the travel (before the descent)
    var tx = path[3 * top] / S - P / 2, ty = path[3 * top + 1] / S - P / 2, tz = path[3 * top + 2] / S - P;
    var ce = cubeEdges(tx, ty, tz, P);
    out.push({type: "scatter3d", mode: "lines", x: ce[0], y: ce[1], z: ce[2], line: {color: "rgb(215,60,50)", width: 6},
              hoverinfo: "skip", name: "carried"});
    return out;
  }
  function hms(t) {
    t = Math.round(t); var h = Math.floor(t / 3600), mi = Math.floor((t % 3600) / 60), s = t % 60;
    return h + ":" + (mi < 10 ? "0" : "") + mi + ":" + (s < 10 ? "0" : "") + s;
  }
  var total = N > 0 ? cum[N - 1] / 10 : 0;
  function lines(m) {  // the G-code lines of move m (0-based): "lines a–b", or "" without the program
    if (firstLine.length !== N + 1) return "";
    return " · G-code lines " + firstLine[m] + "–" + (firstLine[m + 1] - 1);
  }
  function caption(k) {
    if (k === 0) return "before move 1 of " + N + " · est. machine time 0:00:00 of " + hms(total) +
      (firstLine.length === N + 1 ? " · preamble lines 1–" + (firstLine[0] - 1) : "");
    var m = k - 1;
    return "after move " + k + " of " + N + " · stage " + stages[m] + " · [" + picks[3 * m] + ", " + picks[3 * m + 1] + ", " +
      picks[3 * m + 2] + "] → [" + places[3 * m] + ", " + places[3 * m + 1] + ", " + places[3 * m + 2] + "] · est. machine time " +
      hms(cum[m] / 10) + " of " + hms(total) + lines(m);
  }
  // the move (1-based slider position) holding G-code line n; 0 for the preamble
  function moveOfLine(n) {
    if (firstLine.length !== N + 1 || n < firstLine[0]) return 0;
    var lo = 0, hi = N - 1;
    while (lo < hi) { var mid = (lo + hi + 1) >> 1; if (firstLine[mid] <= n) lo = mid; else hi = mid - 1; }
    return lo + 1;
  }
  var zTop = ENV[2][1];
  var layout = {
    margin: {l: 0, r: 0, t: 0, b: 0}, showlegend: false, uirevision: "keep", paper_bgcolor: "white",
    scene: {aspectmode: "data", camera: {eye: {x: 1.35, y: -1.55, z: 1.05}},
            xaxis: {title: {text: "X (mm)"}, range: [ENV[0][0], ENV[0][1]]},
            yaxis: {title: {text: "Y (mm)"}, range: [ENV[1][0], ENV[1][1]]},
            zaxis: {title: {text: "Z (mm)"}, range: [ENV[2][0], zTop]}}
  };
  var div = document.getElementById("view"), slider = document.getElementById("move");
  var label = document.getElementById("move-label");
  var pending = null, busy = false, first = true;
  function draw() {
    if (busy || pending === null) return;
    var k = pending; pending = null; busy = true;
    goTo(k);
    var traces = [structure(k)].concat(overlays(k), [bed(), violations()]);
    label.textContent = caption(k);
    var done = function () {
      busy = false; document.body.setAttribute("data-rendered", String(k));
      if (pending !== null) window.requestAnimationFrame(draw);
    };
    var pr = first ? Plotly.newPlot(div, traces, layout, {displaylogo: false, responsive: true})
                   : Plotly.react(div, traces, layout);
    first = false;
    pr.then(done, function (err) { busy = false; console.error(err); });
  }
  function show(k) {
    k = Math.max(0, Math.min(N, k | 0));
    if (String(slider.value) !== String(k)) slider.value = String(k);
    pending = k; window.requestAnimationFrame(draw);
  }
  slider.addEventListener("input", function () { show(parseInt(slider.value, 10)); });
  document.getElementById("prev").addEventListener("click", function () { show(parseInt(slider.value, 10) - 1); });
  document.getElementById("next").addEventListener("click", function () { show(parseInt(slider.value, 10) + 1); });
  var timer = null, play = document.getElementById("play");
  play.addEventListener("click", function () {
    if (timer !== null) { clearInterval(timer); timer = null; play.textContent = "▶ play"; return; }
    var step = Math.max(1, Math.round(N / 200));  // about 200 frames for the whole job
    if (parseInt(slider.value, 10) >= N) show(0);
    play.textContent = "❚❚ pause";
    timer = setInterval(function () {
      var v = parseInt(slider.value, 10) + step;
      if (v >= N) { v = N; clearInterval(timer); timer = null; play.textContent = "▶ play"; }
      show(v);
    }, 80);
  });
  var lineBox = document.getElementById("line"), bad = document.getElementById("first-bad");
  function firstBadMove() { return vLines.length ? (vMoves[0] || moveOfLine(vLines[0])) : N; }
  if (vLines.length) {
    bad.hidden = false;
    bad.addEventListener("click", function () { lineBox.value = String(vLines[0]); show(firstBadMove()); });
  }
  lineBox.addEventListener("change", function () {
    var n = parseInt(lineBox.value, 10);
    if (n > 0) show(moveOfLine(n));
  });
  function fromHash() {
    var ln = /line=(\d+)/.exec(window.location.hash), mv = /move=(\d+)/.exec(window.location.hash);
    if (ln) { lineBox.value = ln[1]; return moveOfLine(parseInt(ln[1], 10)); }
    if (mv) return parseInt(mv[1], 10);
    return vLines.length ? firstBadMove() : N;  // a failed program opens at its first violation
  }
  window.addEventListener("hashchange", function () { show(fromHash()); });
  show(fromHash());
})();
