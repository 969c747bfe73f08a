// dpwarp explore: pan and zoom the (θ1, θ2) plane; every tile is computed by the server for its window.
// Leaflet's CRS.Simple with lat = θ2 and lng = θ1 (radians); the transformation below makes
// Leaflet's tile (z, x, y) the server's tile (z, x, y) (dpwarp/explore/view.py).
'use strict';

(async function main() {
  const $ = (id) => document.getElementById(id);
  const form = $('controls');
  const cfg = await (await fetch('/api/config')).json();
  const LAYER_KEYS = cfg.layer_keys;
  const W = cfg.world_half, T = cfg.tile_px;

  // one line over the map: an error (red) or, with info, a note (blue)
  function say(text, info) { const m = $('message'); m.textContent = text || ''; m.className = info ? 'info' : ''; }

  // ---- controls, filled from the server's catalogue and the URL ------------------------------
  function fill(name, values, labels) {
    const sel = form.elements[name];
    for (const v of values) {
      const o = document.createElement('option');
      o.value = v; o.textContent = labels ? labels[v] || v : v;
      if (labels && labels[v]) o.title = labels[v];
      sel.appendChild(o);
    }
  }
  fill('map', Object.keys(cfg.maps));
  fill('model', cfg.models);
  // every solver; an adaptive one's steps follow its default tolerance (dt then sets only the progress)
  fill('integrator', Object.keys(cfg.integrators),
       Object.fromEntries(Object.entries(cfg.integrators).map(([k, v]) => [k, v.adaptive ? `${k} (adaptive)` : k])));
  fill('precision', cfg.precisions);
  fill('cmap', cfg.colormaps);
  // a map option that the page has no field for gets one (before the scale fields)
  for (const name of cfg.option_fields) {
    if (form.elements[name]) continue;
    const label = document.createElement('label');
    label.className = 'option';
    const input = document.createElement('input');
    input.name = name; input.type = 'text';
    label.append(name + ' ', input);
    form.insertBefore(label, form.elements.lo.closest('label'));
  }

  for (const [k, v] of Object.entries(cfg.defaults)) if (form.elements[k]) form.elements[k].value = v;
  const url = new URLSearchParams(location.search);
  for (const k of LAYER_KEYS.concat(['lo', 'hi'])) {
    if (url.has(k) && form.elements[k]) form.elements[k].value = url.get(k);
  }
  if (!url.has('cmap')) form.elements.cmap.value = cfg.maps[form.elements.map.value].colormap || 'viridis';

  function layerQuery(withScale) {
    const q = new URLSearchParams();
    for (const k of LAYER_KEYS) {
      const v = form.elements[k].value.trim();
      if (v !== '') q.set(k, v);
    }
    if (withScale) {
      const lo = form.elements.lo.value.trim(), hi = form.elements.hi.value.trim();
      if (lo !== '' && hi !== '') { q.set('lo', lo); q.set('hi', hi); }
    }
    return q;
  }
  // the option fields of the chosen map kind (its catalogue entry lists them) are shown, the others hidden
  function showKindFields() {
    const kind = cfg.maps[form.elements.map.value];
    for (const el of form.querySelectorAll('label.option')) {
      el.classList.toggle('hidden', !kind.fields.includes(el.querySelector('input').name));
    }
    form.elements.cmap.disabled = kind.scale === 'categorical';
  }

  // ---- the map -------------------------------------------------------------------------------
  const crs = L.extend({}, L.CRS.Simple, {
    transformation: new L.Transformation(T / (2 * W), T / 2, -T / (2 * W), T / 2),
  });
  const world = L.latLngBounds([[-W, -W], [W, W]]);
  const map = L.map('map', {
    crs, minZoom: 0, maxZoom: cfg.max_zoom.float64, zoomSnap: 1, attributionControl: false,
    maxBounds: world.pad(0.25), maxBoundsViscosity: 0.8, fadeAnimation: false,
  });
  const c = (url.get('c') || '').split(',').map(Number);
  if (c.length === 2 && c.every(Number.isFinite) && url.has('z')) {
    map.setView([c[1], c[0]], Math.max(0, Math.min(cfg.max_zoom.float64, parseInt(url.get('z'), 10) || 0)));
  } else {
    map.fitBounds(world);
  }

  // ---- progress: every tile fetch (coarse and full pass) counts ------------------------------
  const prog = { total: 0, done: 0, coarse: 0, coarseDone: 0, hideTimer: 0, t0: 0 };
  function progStart(coarse) {
    if (prog.total === prog.done) { prog.total = prog.done = prog.coarse = prog.coarseDone = 0; prog.t0 = performance.now(); }
    prog.total++; if (coarse) prog.coarse++;
    clearTimeout(prog.hideTimer); $('progress').hidden = false; progShow();
  }
  function progEnd(coarse) {
    prog.done++; if (coarse) prog.coarseDone++;
    progShow();
    if (prog.done === prog.total) prog.hideTimer = setTimeout(() => { $('progress').hidden = true; }, 500);
  }
  function progShow() {
    $('progress-bar').style.width = (prog.total ? 100 * prog.done / prog.total : 0) + '%';
    const s = ((performance.now() - prog.t0) / 1000).toFixed(1);
    $('progress-text').textContent = prog.done === prog.total
      ? `view computed: ${prog.total} tile passes in ${s} s`
      : `computing tiles: coarse ${prog.coarseDone}/${prog.coarse}, full ${prog.done - prog.coarseDone}/${prog.total - prog.coarse} · ${s} s`;
  }

  async function fetchTile(coords, res, q, signal) {
    const r = await fetch(`/tile/${coords.z}/${coords.x}/${coords.y}.png?${q}&res=${res}`, { signal });
    if (!r.ok) {
      let msg = r.statusText;
      try { msg = (await r.json()).error; } catch (e) { /* not JSON */ }
      throw new Error(msg);
    }
    return createImageBitmap(await r.blob());
  }

  // A tile is a canvas: the coarse pass (res/4, drawn pixelated) first, then the full pass.
  // Leaflet fires 'tileunload' when a tile leaves the view: its fetches are aborted, and the
  // server drops the job when no request waits for it any more.
  const DpLayer = L.GridLayer.extend({
    createTile(coords, done) {
      const tile = document.createElement('canvas');
      tile.width = T; tile.height = T; tile.className = 'dp-tile';
      const ctx = tile.getContext('2d');
      ctx.imageSmoothingEnabled = false;
      const ctl = new AbortController();
      tile._dpAbort = ctl;
      const q = this.options.query;
      const passes = [cfg.coarse_res, T];
      progStart(true); progStart(false);
      (async () => {
        let first = true;
        for (let k = 0; k < passes.length; k++) {
          const res = passes[k], coarse = k === 0;
          try {
            const img = await fetchTile(coords, res, q, ctl.signal);
            ctx.drawImage(img, 0, 0, T, T);
            tile.dataset.res = String(res);
            if (first) { first = false; done(null, tile); }
          } catch (e) {
            if (!ctl.signal.aborted) {
              ctx.fillStyle = 'rgba(120,0,0,.6)'; ctx.fillRect(0, 0, T, 14);
              ctx.fillStyle = '#fff'; ctx.font = '10px sans-serif'; ctx.fillText(String(e.message).slice(0, 60), 3, 10);
              say(String(e.message));
              if (first) { first = false; done(null, tile); }
            }
            for (let j = k; j < passes.length; j++) progEnd(j === 0);   // this pass and the skipped ones
            return;
          }
          progEnd(coarse);
        }
      })();
      return tile;
    },
  });

  let layer = null;
  let legendInfo = null;
  async function applyParams() {
    showKindFields();
    say('');
    closePendulum();
    const q = layerQuery(true);
    const r = await fetch('/api/scale?' + q);
    const body = await r.json();
    if (!r.ok) { say(body.error); return; }
    legendInfo = body;
    drawLegend(body);
    map.setMaxZoom(body.max_zoom);
    // the tiles carry the legend's scale, so every tile is coloured as the legend says
    if (body.scale !== 'categorical') { q.set('lo', String(body.lo)); q.set('hi', String(body.hi)); }
    if (layer) map.removeLayer(layer);
    layer = new DpLayer({ tileSize: T, bounds: world, noWrap: true, keepBuffer: 1, updateWhenZooming: false,
      updateInterval: 150, query: q.toString(), maxZoom: body.max_zoom });
    layer.on('tileunload', (e) => { if (e.tile._dpAbort) e.tile._dpAbort.abort(); });
    layer.addTo(map);
    saveUrl();
  }
  form.addEventListener('change', (e) => {
    if (e.target.name === 'map') {
      form.elements.cmap.value = cfg.maps[e.target.value].colormap || form.elements.cmap.value;
      form.elements.lo.value = form.elements.hi.value = '';
    }
    applyParams();
  });
  form.addEventListener('submit', (e) => { e.preventDefault(); applyParams(); });

  function saveUrl() {
    const q = layerQuery(true);
    const ctr = map.getCenter();
    q.set('c', `${ctr.lng},${ctr.lat}`);
    q.set('z', String(map.getZoom()));
    history.replaceState(null, '', '?' + q.toString());
  }
  map.on('moveend zoomend', () => { saveUrl(); showZoom(); });

  // ---- legend ----------------------------------------------------------------------------------
  function fmt(v) {
    if (v === null || v === undefined) return '–';
    const a = Math.abs(v);
    return (a !== 0 && (a < 1e-3 || a >= 1e5)) ? v.toExponential(2) : String(Number(v.toPrecision(4)));
  }
  function rgb(c) { return `rgb(${c[0]},${c[1]},${c[2]})`; }
  function drawLegend(lg) {
    $('legend-title').textContent = lg.scale === 'categorical' ? lg.quantity : `${lg.quantity} [${lg.units}]` +
      (lg.scale === 'log' ? ', log scale' : '');
    const cv = $('legend-bar'), ctx = cv.getContext('2d');
    const ticks = $('legend-ticks'), extra = $('legend-extra');
    ticks.textContent = ''; extra.textContent = '';
    ctx.clearRect(0, 0, cv.width, cv.height);
    if (lg.scale === 'categorical') {
      cv.style.display = 'none'; ticks.style.display = 'none';
      for (const cat of lg.categories) {
        const d = document.createElement('div');
        d.innerHTML = `<span class="swatch" style="background:${rgb(cat.rgb)}"></span>`;
        d.appendChild(document.createTextNode(cat.label));
        extra.appendChild(d);
      }
      return;
    }
    cv.style.display = ''; ticks.style.display = '';
    lg.lut_rgb.forEach((c, i) => { ctx.fillStyle = rgb(c); ctx.fillRect(i, 0, 1, cv.height); });
    const pos = (v) => lg.scale === 'log'
      ? (Math.log10(v) - Math.log10(lg.lo)) / (Math.log10(lg.hi) - Math.log10(lg.lo))
      : (v - lg.lo) / (lg.hi - lg.lo);
    let inner = [];
    if (lg.scale === 'log') {
      for (let e = Math.ceil(Math.log10(lg.lo)); e <= Math.floor(Math.log10(lg.hi)); e++) inner.push(Math.pow(10, e));
    } else {
      inner = [lg.lo + (lg.hi - lg.lo) / 3, lg.lo + 2 * (lg.hi - lg.lo) / 3];
    }
    const marks = [lg.lo];
    for (const v of inner) if (pos(v) - pos(marks[marks.length - 1]) > 0.2 && pos(v) < 0.8) marks.push(v);
    marks.push(lg.hi);
    for (const v of marks) {
      const s = document.createElement('span');
      s.style.left = Math.min(236, Math.max(18, 256 * pos(v))) + 'px';
      s.textContent = fmt(v);
      ticks.appendChild(s);
    }
    const d = document.createElement('div');
    d.innerHTML = `<span class="swatch" style="background:${rgb(lg.missing_rgb)}"></span>`;
    d.appendChild(document.createTextNode(lg.missing_label + (lg.fitted ? '' : ' · scale set by hand')));
    extra.appendChild(d);
  }

  // ---- cursor readout --------------------------------------------------------------------------
  function ulp(x) { return Math.pow(2, Math.floor(Math.log2(Math.max(Math.abs(x), 1e-300))) - 52); }
  function digits() {   // decimals that resolve a pixel of the current zoom
    return Math.max(4, Math.min(17, Math.ceil(-Math.log10(2 * W / T / Math.pow(2, map.getZoom()))) + 2));
  }
  function showZoom() {
    const px = 2 * W / (T * Math.pow(2, map.getZoom()));
    const ctr = map.getCenter();
    const ulps = px / ulp(Math.max(Math.abs(ctr.lat), Math.abs(ctr.lng)));
    $('r-zoom').textContent = String(map.getZoom());
    const el = $('r-px');
    el.textContent = `${px.toExponential(2)} rad` + (ulps < 1e6 ? ` (${ulps.toFixed(0)} ulp)` : '');
    el.className = ulps < 64 ? 'warn' : '';
  }
  showZoom();
  let probeCtl = null, probeTimer = 0, lastMove = null;
  map.on('mousemove', (e) => {
    lastMove = e.latlng;
    const n = digits();
    $('r-t1').textContent = e.latlng.lng.toFixed(n);
    $('r-t2').textContent = e.latlng.lat.toFixed(n);
    if (!probeTimer) probeTimer = setTimeout(probe, 120);
  });
  async function probe() {
    probeTimer = 0;
    if (!lastMove || !legendInfo) return;
    if (probeCtl) probeCtl.abort();
    probeCtl = new AbortController();
    const q = layerQuery(false);
    q.set('z', String(map.getZoom()));
    q.set('theta1', String(Math.max(-W, Math.min(W, lastMove.lng))));
    q.set('theta2', String(Math.max(-W, Math.min(W, lastMove.lat))));
    try {
      const r = await fetch('/api/probe?' + q, { signal: probeCtl.signal });
      const b = await r.json();
      if (!r.ok) return;
      $('r-val').textContent = b.res === null ? 'not computed yet'
        : (b.value === null ? legendInfo.missing_label : `${fmt(b.value)} ${b.units}`) + (b.res !== T ? ' (coarse)' : '');
    } catch (e) { /* aborted by the next move */ }
  }

  // ---- copy the dpwarp flipmap command of the view ----------------------------------------------
  // the server writes it: the square of full-resolution pixels of this zoom that covers the view,
  // the scale the tiles are drawn with, an --out named after the view
  $('copy').addEventListener('click', async () => {
    const b = map.getBounds();
    const q = layerQuery(false);
    q.set('z', String(map.getZoom()));
    q.set('c1', String((b.getWest() + b.getEast()) / 2)); q.set('s1', String((b.getEast() - b.getWest()) / 2));
    q.set('c2', String((b.getSouth() + b.getNorth()) / 2)); q.set('s2', String((b.getNorth() - b.getSouth()) / 2));
    if (legendInfo && legendInfo.scale !== 'categorical') {
      q.set('lo', String(legendInfo.lo)); q.set('hi', String(legendInfo.hi));
    }
    const r = await fetch('/api/command?' + q);
    const body = await r.json();
    if (!r.ok) { say(body.error); return; }
    $('cmd').value = body.text;
    $('cmd-note').textContent = 'Window: ' + body.note + '.';
    $('cmd').select();
    try { await navigator.clipboard.writeText(body.text); say('command copied', true); setTimeout(() => say(''), 2000); }
    catch (e) { say('the clipboard is not available here: the command is selected in the panel, copy it from there', true); }
  });

  // ---- click: animate a pendulum and its twin --------------------------------------------------
  const pend = { data: null, i: 0, playing: true, raf: 0, last: 0, speed: 1 };
  function closePendulum() { $('pendulum').hidden = true; cancelAnimationFrame(pend.raf); pend.data = null; }
  $('pend-close').addEventListener('click', closePendulum);
  $('pend-play').addEventListener('click', () => {
    pend.playing = !pend.playing;
    $('pend-play').textContent = pend.playing ? 'pause' : 'play';
    if (pend.playing && pend.i >= pend.data.t.length - 1) pend.i = 0;
  });
  for (const id of ['plot-angles', 'plot-energy', 'plot-sep']) {
    $(id).addEventListener('click', (e) => {
      if (!pend.data) return;
      const t = (e.offsetX - 34) / (340 - 40) * pend.data.t[pend.data.t.length - 1];
      pend.i = Math.max(0, Math.min(pend.data.t.length - 1, Math.round(t / (pend.data.t[1] - pend.data.t[0]))));
      drawPendulum();
    });
  }
  map.on('click', async (e) => {
    const q = layerQuery(false);
    q.set('z', String(map.getZoom()));
    q.set('theta1', String(Math.max(-W, Math.min(W, e.latlng.lng))));
    q.set('theta2', String(Math.max(-W, Math.min(W, e.latlng.lat))));
    const pr = await (await fetch('/api/probe?' + q)).json();   // snap to the pixel centre
    if (pr.error) { say(pr.error); return; }
    q.set('theta1', String(pr.theta1)); q.set('theta2', String(pr.theta2));
    // the first start of a model, integrator and precision builds its kernels first: say so, with the seconds
    let ticker = 0;
    if (pr.trajectory_compiled) {
      say('integrating the start and its twin…', true);
    } else {
      const what = `${q.get('model')} · ${q.get('integrator')} · ${q.get('precision')}`;
      const t0 = performance.now();
      const show = () => say(`compiling the pendulum kernels for ${what} (the first start only: about a minute ` +
        `on a laptop CPU, seconds where Warp's kernel cache has them) · ` +
        `${((performance.now() - t0) / 1000).toFixed(0)} s`, true);
      show();
      ticker = setInterval(show, 1000);
    }
    let r, d;
    try { r = await fetch('/api/trajectory?' + q); d = await r.json(); } finally { clearInterval(ticker); }
    if (!r.ok) { say(d.error); return; }
    if (d.compile_seconds !== null && d.compile_seconds !== undefined) {
      say(`pendulum kernels for ${q.get('model')} · ${q.get('integrator')} · ${q.get('precision')} built in ` +
          `${d.compile_seconds.toFixed(1)} s`, true);
      setTimeout(() => say(''), 4000);
    } else {
      say('');
    }
    pend.data = d; pend.i = 0; pend.playing = true; pend.last = performance.now();
    pend.speed = d.t[d.t.length - 1] / 20;   // the whole run in about 20 s
    $('pend-play').textContent = 'pause';
    $('pend-title').textContent = `θ1 ${d.theta1.toPrecision(8)}, θ2 ${d.theta2.toPrecision(8)}; twin +${d.delta0.toExponential(0)} rad`;
    $('pendulum').hidden = false;
    cancelAnimationFrame(pend.raf);
    pend.raf = requestAnimationFrame(tick);
  });
  function tick(now) {
    const d = pend.data;
    if (!d) return;
    if (pend.playing) {
      const dtFrame = d.t[1] - d.t[0];
      const adv = (now - pend.last) / 1000 * pend.speed / dtFrame;
      if (adv >= 1) { pend.i = Math.min(d.t.length - 1, pend.i + Math.floor(adv)); pend.last = now; }
      if (pend.i >= d.t.length - 1) { pend.playing = false; $('pend-play').textContent = 'play'; }
    } else {
      pend.last = now;
    }
    drawPendulum();
    pend.raf = requestAnimationFrame(tick);
  }

  function drawPendulum() {
    const d = pend.data, i = pend.i;
    const cv = $('pend-anim'), ctx = cv.getContext('2d');
    ctx.fillStyle = '#0c0c10'; ctx.fillRect(0, 0, cv.width, cv.height);
    const l1 = d.lengths[0], l2 = d.lengths[1];
    const s = (cv.height / 2 - 8) / (l1 + l2), ox = cv.width / 2, oy = cv.height / 2;
    const pos = (y) => {
      const x1 = ox + s * l1 * Math.sin(y[0]), y1 = oy + s * l1 * Math.cos(y[0]);
      return [x1, y1, x1 + s * l2 * Math.sin(y[1]), y1 + s * l2 * Math.cos(y[1])];
    };
    const runs = [[d.a, '#ffb347'], [d.b, '#4fc3f7']];
    for (const [ys, col] of runs) {          // trails of the lower bob
      ctx.strokeStyle = col; ctx.globalAlpha = 0.35; ctx.lineWidth = 1; ctx.beginPath();
      for (let k = Math.max(0, i - 150); k <= i; k++) {
        if (!ys[k] || ys[k][0] === null) break;
        const p = pos(ys[k]);
        if (k === Math.max(0, i - 150)) ctx.moveTo(p[2], p[3]); else ctx.lineTo(p[2], p[3]);
      }
      ctx.stroke(); ctx.globalAlpha = 1;
    }
    for (const [ys, col] of runs.slice().reverse()) {
      if (!ys[i] || ys[i][0] === null) continue;
      const p = pos(ys[i]);
      ctx.strokeStyle = col; ctx.lineWidth = 3; ctx.beginPath();
      ctx.moveTo(ox, oy); ctx.lineTo(p[0], p[1]); ctx.lineTo(p[2], p[3]); ctx.stroke();
      ctx.fillStyle = col;
      for (const [x, y] of [[p[0], p[1]], [p[2], p[3]]]) { ctx.beginPath(); ctx.arc(x, y, 4, 0, 7); ctx.fill(); }
    }
    ctx.fillStyle = '#888'; ctx.beginPath(); ctx.arc(ox, oy, 3, 0, 7); ctx.fill();
    ctx.fillStyle = '#ddd'; ctx.font = '11px sans-serif';
    ctx.fillText(`t = ${d.t[i].toFixed(2)} ${d.time_unit}`, 6, 14);
    ctx.fillStyle = '#ffb347'; ctx.fillText('start', 6, 28);
    ctx.fillStyle = '#4fc3f7'; ctx.fillText('twin', 40, 28);

    const t = d.t, tc = t[i];
    const flips = d.flip_time.map((f, k) => f === null ? null : { x: f, color: runs[k][1], label: `flip ${f.toFixed(2)}` });
    plot($('plot-angles'), {
      title: 'angles θ1, θ2 (rad); flip = first |θ| = π',
      series: [[t, d.a.map((y) => y[0]), '#ffb347', []], [t, d.a.map((y) => y[1]), '#ffb347', [4, 3]],
        [t, d.b.map((y) => y[0]), '#4fc3f7', []], [t, d.b.map((y) => y[1]), '#4fc3f7', [4, 3]]],
      hlines: [Math.PI, -Math.PI], vlines: flips.filter(Boolean), cursor: tc,
    });
    plot($('plot-energy'), {
      title: 'energy error |E − E0| / (max V − min V)', log: true,
      series: [[t, d.energy_error[0], '#ffb347', []], [t, d.energy_error[1], '#4fc3f7', []]], cursor: tc,
    });
    plot($('plot-sep'), {
      title: `twins' separation in (θ1, θ2), rad; tol ${d.tol}`, log: true,
      series: [[t, d.separation, '#e0e0e0', []]], hlines: [d.tol],
      vlines: d.horizon === null ? [] : [{ x: d.horizon, color: '#ff6e6e', label: `horizon ${d.horizon.toFixed(2)}` }],
      cursor: tc,
    });
  }

  // A small line plot: x = time, y linear or log10 (non-positive and missing values skipped).
  function plot(cv, o) {
    const ctx = cv.getContext('2d'), w = cv.width, h = cv.height;
    const L0 = 34, R0 = 6, T0 = 14, B0 = 14;
    ctx.fillStyle = '#0c0c10'; ctx.fillRect(0, 0, w, h);
    const f = (v) => (v === null || !Number.isFinite(v) || (o.log && v <= 0)) ? null : (o.log ? Math.log10(v) : v);
    let lo = Infinity, hi = -Infinity, tmax = 0;
    for (const [xs, ys] of o.series) {
      tmax = Math.max(tmax, xs[xs.length - 1]);
      for (const v of ys) { const u = f(v); if (u !== null) { lo = Math.min(lo, u); hi = Math.max(hi, u); } }
    }
    for (const v of o.hlines || []) { const u = f(v); if (u !== null) { lo = Math.min(lo, u); hi = Math.max(hi, u); } }
    if (!(hi > lo)) { hi = lo + 1; if (!Number.isFinite(lo)) { lo = 0; hi = 1; } }
    const X = (x) => L0 + (w - L0 - R0) * x / (tmax || 1);
    const Y = (u) => h - B0 - (h - T0 - B0) * (u - lo) / (hi - lo);
    ctx.strokeStyle = '#444'; ctx.lineWidth = 1; ctx.strokeRect(L0, T0, w - L0 - R0, h - T0 - B0);
    ctx.fillStyle = '#aaa'; ctx.font = '10px sans-serif';
    ctx.fillText(o.title, L0, 10);
    const lab = (u) => o.log ? `1e${u.toFixed(0)}` : u.toFixed(1);
    ctx.fillText(lab(hi), 2, T0 + 8); ctx.fillText(lab(lo), 2, h - B0);
    ctx.fillText('0', L0 - 3, h - 3); ctx.fillText(tmax.toFixed(0), w - R0 - 18, h - 3);
    for (const v of o.hlines || []) {
      const u = f(v); if (u === null) continue;
      ctx.strokeStyle = '#777'; ctx.setLineDash([2, 3]); ctx.beginPath(); ctx.moveTo(L0, Y(u)); ctx.lineTo(w - R0, Y(u)); ctx.stroke();
    }
    ctx.setLineDash([]);
    for (const [xs, ys, color, dash] of o.series) {
      ctx.strokeStyle = color; ctx.setLineDash(dash); ctx.beginPath();
      let pen = false;
      for (let k = 0; k < xs.length; k++) {
        const u = f(ys[k]);
        if (u === null) { pen = false; continue; }
        if (pen) ctx.lineTo(X(xs[k]), Y(u)); else { ctx.moveTo(X(xs[k]), Y(u)); pen = true; }
      }
      ctx.stroke();
    }
    ctx.setLineDash([]);
    for (const v of o.vlines || []) {
      ctx.strokeStyle = v.color; ctx.beginPath(); ctx.moveTo(X(v.x), T0); ctx.lineTo(X(v.x), h - B0); ctx.stroke();
      ctx.fillStyle = v.color; ctx.fillText(v.label, Math.min(X(v.x) + 2, w - 70), T0 + 20);
    }
    ctx.strokeStyle = '#fff'; ctx.globalAlpha = 0.6; ctx.beginPath();
    ctx.moveTo(X(o.cursor), T0); ctx.lineTo(X(o.cursor), h - B0); ctx.stroke(); ctx.globalAlpha = 1;
  }

  window.dpExplore = { map, config: cfg, layer: () => layer, legend: () => legendInfo, pendulum: () => pend.data };
  await applyParams();
})().catch((e) => {
  document.getElementById('message').textContent = 'the explorer failed to start: ' + e.message;
  throw e;
});
