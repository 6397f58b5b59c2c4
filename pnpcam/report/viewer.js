// pnpcam report viewer: the structure after move k as one mesh of its exposed faces (plotly mesh3d),
// the part moved by move k, where it came from, and the tool-tip path of move k.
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
        for (var e = 0; e < 4; e++) { X.push(x + q[e][0]); Y.push(y + q[e][1]); Z.push(z + q[e][2]); }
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
    // the 12 edges of the cube [x, x+1] × [y, y+1] × [z, z+h] as one polyline with gaps (null)
    var X = [], Y = [], Z = [];
    var P = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]];
    for (var lev = 0; lev < 2; lev++) {
      for (var e = 0; e <= 4; e++) { var p = P[e % 4]; X.push(x + p[0]); Y.push(y + p[1]); Z.push(z + lev * h); }
      X.push(null); Y.push(null); Z.push(null);
    }
    for (var e2 = 0; e2 < 4; e2++) {
      var r = P[e2];
      X.push(x + r[0], x + r[0], null); Y.push(y + r[1], y + r[1], null); Z.push(z, z + h, null);
    }
    return [X, Y, Z];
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
    for (var p = a; p < b; p++) {
      X.push(path[3 * p] / S); Y.push(path[3 * p + 1] / S); Z.push(path[3 * p + 2] / S);
      if (path[3 * p + 2] >= zmax) { zmax = path[3 * p + 2]; top = p; }
    }
    out.push({type: "scatter3d", mode: "lines", x: X, y: Y, z: Z, line: {color: "rgb(230,140,0)", width: 5},
              hoverinfo: "skip", name: "path"});
    var pe = cubeEdges(picks[3 * m], picks[3 * m + 1], picks[3 * m + 2], 1);
    out.push({type: "scatter3d", mode: "lines", x: pe[0], y: pe[1], z: pe[2], line: {color: "rgb(215,60,50)", width: 3},
              hoverinfo: "skip", name: "picked from"});
    // the carried part hangs under the tip at the last point of the travel (before the descent)
    var tx = path[3 * top] / S - 0.5, ty = path[3 * top + 1] / S - 0.5, tz = path[3 * top + 2] / S - 1;
    var ce = cubeEdges(tx, ty, tz, 1);
    out.push({type: "scatter3d", mode: "lines", x: ce[0], y: ce[1], z: ce[2], line: {color: "rgb(215,60,50)", width: 6},
              hoverinfo: "skip", name: "carried"});
    return out;
  }
  function hms(t) {
    t = Math.round(t); var h = Math.floor(t / 3600), mi = Math.floor((t % 3600) / 60), s = t % 60;
    return h + ":" + (mi < 10 ? "0" : "") + mi + ":" + (s < 10 ? "0" : "") + s;
  }
  var total = N > 0 ? cum[N - 1] / 10 : 0;
  function caption(k) {
    if (k === 0) return "before move 1 of " + N + " · est. machine time 0:00:00 of " + hms(total);
    var m = k - 1;
    return "after move " + k + " of " + N + " · stage " + stages[m] + " · [" + picks[3 * m] + ", " + picks[3 * m + 1] + ", " +
      picks[3 * m + 2] + "] → [" + places[3 * m] + ", " + places[3 * m + 1] + ", " + places[3 * m + 2] + "] · est. machine time " +
      hms(cum[m] / 10) + " of " + hms(total);
  }
  var zTop = 0;
  for (i = 2; i < path.length; i += 3) if (path[i] > zTop) zTop = path[i];
  var layout = {
    margin: {l: 0, r: 0, t: 0, b: 0}, showlegend: false, uirevision: "keep", paper_bgcolor: "white",
    scene: {aspectmode: "data", camera: {eye: {x: 1.15, y: -1.3, z: 0.75}},
            xaxis: {title: {text: "x (cells)"}, range: [0, NX]}, yaxis: {title: {text: "y (cells)"}, range: [0, NY]},
            zaxis: {title: {text: "z (cells)"}, range: [0, Math.max(NZ, zTop / S) + 0.5]}}
  };
  var div = document.getElementById("view"), slider = document.getElementById("move");
  var label = document.getElementById("move-label");
  var pending = null, busy = false, first = true;
  function draw() {
    if (busy || pending === null) return;
    var k = pending; pending = null; busy = true;
    goTo(k);
    var traces = [structure(k)].concat(overlays(k));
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
  var h = /move=(\d+)/.exec(window.location.hash);
  show(h ? parseInt(h[1], 10) : N);
})();
