// handkin report: the 3D view of the calibrated hand (canvas 2D, orthographic),
// and the page's self-test. No library, no network.
(function () {
  'use strict';

  var data = JSON.parse(document.getElementById('handkin-data').textContent);
  var canvas = document.getElementById('view');
  var ctx = canvas.getContext('2d');
  var info = document.getElementById('view-info');
  var showLabels = document.getElementById('show-labels');
  var showMarkers = document.getElementById('show-markers');
  var ellipsoidScale = document.getElementById('ellipsoid-scale');

  var BACKGROUND = '#ffffff';
  var COLORS = {
    bone: '#b9c2cf', marker: '#7d8593', center: '#1c2330', flexion: '#d0362a',
    abduction: '#1f6fb4', ellipsoid: 'rgba(138, 79, 191, 0.85)', label: '#1c2330'
  };

  // Small vector helpers on [x, y, z] arrays.
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) {
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  }
  function norm(a) { return Math.sqrt(dot(a, a)); }
  function unit(a) { var n = norm(a); return n > 0 ? scale(a, 1 / n) : null; }
  function finite(p) {
    return p && isFinite(p[0]) && isFinite(p[1]) && isFinite(p[2]) &&
      p[0] !== null && p[1] !== null && p[2] !== null;
  }
  // Rotation matrices as three rows.
  function mul(a, b) {
    var out = [];
    for (var i = 0; i < 3; i++) {
      out.push([0, 1, 2].map(function (j) {
        return a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
      }));
    }
    return out;
  }
  function rotY(t) { var c = Math.cos(t), s = Math.sin(t); return [[c, 0, s], [0, 1, 0], [-s, 0, c]]; }
  function rotX(t) { var c = Math.cos(t), s = Math.sin(t); return [[1, 0, 0], [0, c, -s], [0, s, c]]; }
  function apply(m, v) { return [dot(m[0], v), dot(m[1], v), dot(m[2], v)]; }

  var joints = (data.joints || []).filter(function (j) { return finite(j.center); });
  var markers = (data.markers || []).filter(function (m) { return finite(m.p); });
  var byId = {};
  joints.forEach(function (j) { byId[j.id] = j; });

  // The scene's centre and size: the box around every point drawn.
  var pts = markers.map(function (m) { return m.p; }).concat(joints.map(function (j) { return j.center; }));
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  pts.forEach(function (p) {
    for (var k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], p[k]); hi[k] = Math.max(hi[k], p[k]); }
  });
  var middle = pts.length ? scale(add(lo, hi), 0.5) : [0, 0, 0];
  var extent = 1;
  pts.forEach(function (p) { extent = Math.max(extent, norm(sub(p, middle))); });

  // The first view: the hand's long axis (wrist to middle MCP) up, across
  // the knuckles (index to little MCP) to the right, looking along the
  // normal of that plane. The identity when those joints are missing.
  function initialRotation() {
    var w = byId.wrist, m = byId.middle_mcp, i = byId.index_mcp, l = byId.little_mcp;
    if (!(w && m && i && l)) { return [[1, 0, 0], [0, 1, 0], [0, 0, 1]]; }
    var up = unit(sub(m.center, w.center));
    var across = sub(l.center, i.center);
    var right = up && unit(sub(across, scale(up, dot(across, up))));
    if (!up || !right) { return [[1, 0, 0], [0, 1, 0], [0, 0, 1]]; }
    return [right, up, cross(right, up)];
  }

  var state = { rot: initialRotation(), zoom: 1, pan: [0, 0] };
  var size = { w: 960, h: 600 };
  var redraws = 0;

  function resize() {
    var rect = canvas.getBoundingClientRect();
    var dpr = window.devicePixelRatio || 1;
    size.w = Math.max(200, rect.width || 960);
    size.h = Math.max(200, rect.height || 600);
    canvas.width = Math.round(size.w * dpr);
    canvas.height = Math.round(size.h * dpr);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }

  function pixelsPerMm() { return 0.46 * Math.min(size.w, size.h) / extent * state.zoom; }

  // Lab point → [screen x, screen y, depth (towards the viewer)].
  function project(p) {
    var v = apply(state.rot, sub(p, middle));
    var s = pixelsPerMm();
    return [size.w / 2 + state.pan[0] + s * v[0], size.h / 2 + state.pan[1] - s * v[1], v[2]];
  }

  function line(a, b, color, width) {
    var p = project(a), q = project(b);
    ctx.strokeStyle = color;
    ctx.lineWidth = width;
    ctx.beginPath();
    ctx.moveTo(p[0], p[1]);
    ctx.lineTo(q[0], q[1]);
    ctx.stroke();
  }

  function dot2(p, r, color) {
    ctx.fillStyle = color;
    ctx.beginPath();
    ctx.arc(p[0], p[1], r, 0, 2 * Math.PI);
    ctx.fill();
  }

  // One principal ellipse of an ellipsoid: centre + cos t u + sin t v.
  function ellipse(c, u, v) {
    ctx.beginPath();
    for (var k = 0; k <= 48; k++) {
      var t = 2 * Math.PI * k / 48;
      var p = project(add(c, add(scale(u, Math.cos(t)), scale(v, Math.sin(t)))));
      if (k === 0) { ctx.moveTo(p[0], p[1]); } else { ctx.lineTo(p[0], p[1]); }
    }
    ctx.stroke();
  }

  // The lab axes in the lower left corner.
  function triad() {
    var o = [46, size.h - 46];
    var names = ['X', 'Y', 'Z'], colors = ['#c0392b', '#2e8b57', '#1f6fb4'];
    ctx.font = '11px system-ui, sans-serif';
    for (var k = 0; k < 3; k++) {
      var e = [0, 0, 0];
      e[k] = 1;
      var v = apply(state.rot, e);
      var tip = [o[0] + 30 * v[0], o[1] - 30 * v[1]];
      ctx.strokeStyle = colors[k];
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(o[0], o[1]);
      ctx.lineTo(tip[0], tip[1]);
      ctx.stroke();
      ctx.fillStyle = colors[k];
      ctx.fillText(names[k], tip[0] + 3, tip[1] + 3);
    }
  }

  function draw() {
    redraws += 1;
    ctx.fillStyle = BACKGROUND;
    ctx.fillRect(0, 0, size.w, size.h);
    triad();
    ctx.lineCap = 'round';
    // The chains of centres along each digit.
    (data.chains || []).forEach(function (c) {
      var p = (c.points || []).filter(finite);
      for (var k = 1; k < p.length; k++) { line(p[k - 1], p[k], COLORS.bone, 4); }
    });
    // The 95% centre ellipsoids, as their three principal ellipses.
    var es = parseFloat(ellipsoidScale && ellipsoidScale.value) || 1;
    ctx.strokeStyle = COLORS.ellipsoid;
    ctx.lineWidth = 1.2;
    joints.forEach(function (j) {
      if (!j.ellipsoid || j.ellipsoid.length !== 3 || !j.ellipsoid.every(finite)) { return; }
      var a = j.ellipsoid.map(function (v) { return scale(v, es); });
      ellipse(j.center, a[0], a[1]);
      ellipse(j.center, a[1], a[2]);
      ellipse(j.center, a[2], a[0]);
    });
    // Axes, ±half length through each centre.
    var half = data.axis_half_length_mm || 20;
    joints.forEach(function (j) {
      [['flexion', COLORS.flexion], ['abduction', COLORS.abduction]].forEach(function (a) {
        var d = j[a[0]];
        if (!finite(d)) { return; }
        line(add(j.center, scale(d, -half)), add(j.center, scale(d, half)), a[1], 2);
      });
    });
    // Markers and centres, farthest first.
    var dots = [];
    if (!showMarkers || showMarkers.checked) {
      markers.forEach(function (m) { dots.push({ p: project(m.p), r: 3, color: COLORS.marker }); });
    }
    joints.forEach(function (j) { dots.push({ p: project(j.center), r: 4.5, color: COLORS.center, joint: j }); });
    dots.sort(function (a, b) { return a.p[2] - b.p[2]; });
    dots.forEach(function (d) { dot2(d.p, d.r, d.color); });
    if (!showLabels || showLabels.checked) {
      ctx.font = '11px system-ui, sans-serif';
      ctx.fillStyle = COLORS.label;
      joints.forEach(function (j) {
        var p = project(j.center);
        ctx.fillText(j.name, p[0] + 7, p[1] - 6);
      });
    }
  }

  // What is under the pointer: the nearest centre or marker within 8 px.
  function pick(x, y) {
    var best = null, bestD = 64;
    joints.forEach(function (j) {
      var p = project(j.center), d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
      if (d < bestD) { bestD = d; best = { text: j.name + ' centre', p: j.center }; }
    });
    if (!showMarkers || showMarkers.checked) {
      markers.forEach(function (m) {
        var p = project(m.p), d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
        if (d < bestD) { bestD = d; best = { text: 'marker ' + m.label + ' (' + m.segment + ')', p: m.p }; }
      });
    }
    return best;
  }

  function fmt(p) { return '(' + p.map(function (x) { return x.toFixed(1); }).join(', ') + ') mm'; }

  var drag = null;
  function local(e) {
    var r = canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top];
  }
  canvas.addEventListener('pointerdown', function (e) {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
    canvas.classList.add('dragging');
    try { canvas.setPointerCapture(e.pointerId); } catch (err) { /* a synthetic pointer */ }
    e.preventDefault();
  });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) {
      var hit = pick.apply(null, local(e));
      info.textContent = hit ? hit.text + ' ' + fmt(hit.p) : '\u00a0';
      return;
    }
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) {
      state.pan = [state.pan[0] + dx, state.pan[1] + dy];
    } else {
      state.rot = mul(mul(rotY(dx * 0.01), rotX(dy * 0.01)), state.rot);
    }
    draw();
  });
  function endDrag() { drag = null; canvas.classList.remove('dragging'); }
  canvas.addEventListener('pointerup', endDrag);
  canvas.addEventListener('pointercancel', endDrag);
  canvas.addEventListener('contextmenu', function (e) { e.preventDefault(); });
  canvas.addEventListener('wheel', function (e) {
    e.preventDefault();
    state.zoom = Math.min(40, Math.max(0.2, state.zoom * Math.exp(-e.deltaY * 0.0015)));
    draw();
  }, { passive: false });
  canvas.addEventListener('dblclick', function () {
    state = { rot: initialRotation(), zoom: 1, pan: [0, 0] };
    draw();
  });
  [showLabels, showMarkers, ellipsoidScale].forEach(function (el) {
    if (el) { el.addEventListener('change', draw); }
  });
  window.addEventListener('resize', function () { resize(); draw(); });

  resize();
  draw();

  // The self-test: pixels drawn (one read-back), a synthetic drag redraws
  // with a new rotation, the page's tables and plots.
  function inkPixels() {
    var img = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
    var ink = 0;
    for (var i = 0; i < img.length; i += 4) {
      if (Math.abs(img[i] - 255) + Math.abs(img[i + 1] - 255) + Math.abs(img[i + 2] - 255) > 30) {
        ink += 1;
      }
    }
    return ink;
  }
  function selftest() {
    var out = { errors: window.hkErrors || [], done: true };
    out.nonblank_pixels = inkPixels();
    out.canvas_drawn = out.nonblank_pixels > 0;
    var saved = state, redrawsBefore = redraws;
    // The point farthest from the centre of rotation moves most.
    var probe = middle;
    pts.forEach(function (p) { if (norm(sub(p, middle)) > norm(sub(probe, middle))) { probe = p; } });
    var before = project(probe);
    if (typeof PointerEvent === 'function') {
      var r = canvas.getBoundingClientRect();
      var x = r.left + r.width / 2, y = r.top + r.height / 2;
      var opts = function (dx, dy, buttons) {
        return { clientX: x + dx, clientY: y + dy, bubbles: true, pointerId: 1, button: 0, buttons: buttons };
      };
      canvas.dispatchEvent(new PointerEvent('pointerdown', opts(0, 0, 1)));
      canvas.dispatchEvent(new PointerEvent('pointermove', opts(40, 25, 1)));
      canvas.dispatchEvent(new PointerEvent('pointerup', opts(40, 25, 0)));
    }
    var after = project(probe);
    out.drag_redraws = redraws - redrawsBefore;
    var moved = Math.sqrt(Math.pow(after[0] - before[0], 2) + Math.pow(after[1] - before[1], 2));
    out.drag_moved_px = Math.round(moved * 10) / 10;
    out.drag_changed_view = out.drag_moved_px > 0.5;
    state = saved;
    draw();
    out.joint_rows = document.querySelectorAll('#joints tbody tr.joint').length;
    out.joint_sections = document.querySelectorAll('section.joint').length;
    out.plots = document.querySelectorAll('svg.plot').length;
    out.markers = markers.length;
    out.joints_drawn = joints.length;
    out.expected_joints = data.expected ? data.expected.joints : null;
    document.getElementById('selftest').textContent = JSON.stringify(out);
  }
  try {
    selftest();
  } catch (err) {
    (window.hkErrors = window.hkErrors || []).push('selftest: ' + err);
    document.getElementById('selftest').textContent =
      JSON.stringify({ errors: window.hkErrors, done: false });
  }
})();
