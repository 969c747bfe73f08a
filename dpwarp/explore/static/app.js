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
  // a note for ms milliseconds (cleared then only if no other line replaced it meanwhile)
  function note(text, ms) { say(text, true); setTimeout(() => { if ($('message').textContent === text) say(''); }, ms); }

  // ---- numbers: nice steps (1, 2 or 5 × 10^k) and text with the digits a step needs ------------
  function niceStep(raw) {          // the smallest nice step ≥ raw
    const e = Math.floor(Math.log10(raw)), f = raw / Math.pow(10, e);
    return (f <= 1 + 1e-9 ? 1 : f <= 2 + 1e-9 ? 2 : f <= 5 + 1e-9 ? 5 : 10) * Math.pow(10, e);
  }
  function niceFloor(raw) {         // the largest nice number ≤ raw
    const e = Math.floor(Math.log10(raw)), f = raw / Math.pow(10, e);
    return (f >= 5 - 1e-9 ? 5 : f >= 2 - 1e-9 ? 2 : 1) * Math.pow(10, e);
  }
  function stepDecimals(step) { return Math.max(0, -Math.floor(Math.log10(step) + 1e-9)); }
  function ticksOf(lo, hi, step) {  // the multiples of step in [lo, hi]
    const out = [];
    for (let k = Math.ceil(lo / step - 1e-9); k <= Math.floor(hi / step + 1e-9); k++) out.push(k * step);
    return out;
  }
  // a tick's text: fixed decimals where they are few, else the mantissa digits the step needs
  function tickText(v, step) {
    if (Math.abs(v) < step * 1e-6) return '0';
    const dec = stepDecimals(step);
    if (dec <= 4 && Math.abs(v) < 1e5) return v.toFixed(dec);
    return v.toExponential(Math.max(0, Math.floor(Math.log10(Math.abs(v)) + 1e-9) - Math.floor(Math.log10(step) + 1e-9)));
  }
  const typeUnit = (u) => String(u || '').replace('sqrt(l1/g)', '√(l₁/g)');

  // ---- controls, filled from the server's catalogue and the URL ------------------------------
  function fill(name, values, labels, titles) {
    const sel = form.elements[name];
    sel.textContent = '';
    for (const v of values) {
      const o = document.createElement('option');
      o.value = v; o.textContent = labels ? labels[v] || v : v;
      if (titles && titles[v]) o.title = titles[v];
      sel.appendChild(o);
    }
  }
  fill('map', Object.keys(cfg.maps));
  fill('model', Object.keys(cfg.systems),
       Object.fromEntries(Object.entries(cfg.systems).map(([k, v]) => [k, `${k} (${v.n} links)`])),
       Object.fromEntries(Object.entries(cfg.systems).map(([k, v]) => [k, v.description])));
  // every solver of the registry; an adaptive one's steps follow rtol/atol (dt then sets only the progress)
  fill('integrator', Object.keys(cfg.integrators),
       Object.fromEntries(Object.entries(cfg.integrators).map(([k, v]) => [k, v.adaptive ? `${k} (adaptive)` : k])),
       Object.fromEntries(Object.entries(cfg.integrators).map(([k, v]) => [k, v.description])));
  fill('precision', cfg.precisions);
  fill('cmap', cfg.colormaps);
  // a field for each map option of the kinds (the registry's specs: a menu for names, else a number)
  for (const name of cfg.option_fields) {
    const spec = cfg.options[name];
    const label = document.createElement('label');
    label.className = 'option'; label.dataset.option = name; label.title = spec.help;
    let input;
    if (spec.choices.length) {
      input = document.createElement('select');
      for (const c of spec.choices) { const o = document.createElement('option'); o.value = o.textContent = c; input.appendChild(o); }
    } else {
      input = document.createElement('input');
      input.type = 'number'; input.step = spec.number === 'int' ? '1' : 'any'; input.min = spec.number === 'int' ? '1' : '0';
    }
    input.name = name;
    const unit = name === 'delta0' || name === 'tol' ? ' (rad)' : (spec.unit ? ` (${spec.unit})` : '');
    label.append(name + unit + ' ', input);
    form.insertBefore(label, $('render-field'));
  }

  for (const [k, v] of Object.entries(cfg.defaults)) if (form.elements[k]) form.elements[k].value = v;
  const url = new URLSearchParams(location.search);
  for (const k of LAYER_KEYS.concat(['lo', 'hi'])) {
    if (url.has(k) && form.elements[k]) form.elements[k].value = url.get(k);
  }
  if (!url.has('cmap')) form.elements.cmap.value = cfg.maps[form.elements.map.value].colormap || 'viridis';

  // ---- a system of n links: the two swept angles (plane) and a slider for each fixed one --------
  const nLinks = () => (cfg.systems[form.elements.model.value] || { n: 2 }).n;
  function plane() {
    const p = form.elements.plane.value.split(',').map(Number);
    const n = nLinks();
    return p.length === 2 && p.every((a) => Number.isInteger(a) && a >= 1 && a <= n) && p[0] !== p[1] ? p : [1, 2];
  }
  function fixedAngles() {     // {angle index (1-based): start angle, rad} of the angles not swept
    const p = plane(), n = nLinks(), vals = form.elements.fixed.value.split(',').filter((s) => s.trim() !== '').map(Number);
    const out = {};
    let k = 0;
    for (let i = 1; i <= n; i++) if (!p.includes(i)) { out[i] = Number.isFinite(vals[k]) ? vals[k] : 0; k++; }
    return out;
  }
  function writeFixed(angles) {
    const vals = Object.keys(angles).sort((a, b) => a - b).map((i) => angles[i]);
    form.elements.fixed.value = vals.some((v) => v !== 0) ? vals.map(String).join(',') : '';
  }
  function buildLinks() {
    const n = nLinks(), p = plane();
    for (const [name, a] of [['plane-x', p[0]], ['plane-y', p[1]]]) {
      fill(name, Array.from({ length: n }, (_, i) => String(i + 1)),
           Object.fromEntries(Array.from({ length: n }, (_, i) => [String(i + 1), `θ${i + 1}`])));
      form.elements[name].value = String(a);
    }
    form.elements.plane.value = n > 2 ? p.join(',') : '1,2';
    const box = $('fixed-angles');
    box.textContent = '';
    const angles = fixedAngles();
    for (const i of Object.keys(angles)) {
      const row = document.createElement('div');
      row.className = 'fixed-angle';
      const name = document.createElement('span'); name.textContent = `θ${i}`;
      name.title = `start angle θ${i} (rad), fixed: the map sweeps θ${p[0]} and θ${p[1]}`;
      const range = document.createElement('input');
      range.type = 'range'; range.min = '-3.14'; range.max = '3.14'; range.step = '0.01'; range.value = String(angles[i]);
      const num = document.createElement('input');
      num.type = 'number'; num.step = 'any'; num.min = '-3.14159'; num.max = '3.14159'; num.value = String(angles[i]);
      range.dataset.angle = num.dataset.angle = i;
      range.setAttribute('aria-label', `θ${i} (rad)`);
      range.addEventListener('input', () => { num.value = range.value; });
      row.append(name, range, num);
      box.appendChild(row);
    }
    for (const el of form.querySelectorAll('.links')) el.classList.toggle('hidden', n <= 2);
    $('omega1-label').textContent = `ω of θ${p[0]} (rad/√(l₁/g))`;
    $('omega2-label').textContent = `ω of θ${p[1]} (rad/√(l₁/g))`;
  }
  buildLinks();

  // the options the chosen kind reads: its fields, or, where one of them decides (the trust map's
  // trust_on), the catalogue's fields for that option's value in the form
  function kindFields() {
    const kind = cfg.maps[form.elements.map.value];
    const by = kind.fields_by;
    return by ? by.fields[form.elements[by.option].value] || kind.fields : kind.fields;
  }
  // the parameters of a layer as the form gives them (lo/hi as typed: one without the other is refused);
  // the kind's own options that it does not read with these settings are left out (the server refuses them)
  function formQuery() {
    const q = new URLSearchParams();
    const read = kindFields(), unread = cfg.maps[form.elements.map.value].fields.filter((f) => !read.includes(f));
    for (const k of LAYER_KEYS) {
      const v = form.elements[k].value.trim();
      if (v !== '' && !unread.includes(k)) q.set(k, v);
    }
    for (const k of ['lo', 'hi']) {
      const v = form.elements[k].value.trim();
      if (v !== '' && !form.elements[k].disabled) q.set(k, v);
    }
    return q;
  }
  // the fields of the chosen kind, solver, rendering and system are shown, the others hidden
  function showKindFields() {
    const kind = cfg.maps[form.elements.map.value], read = kindFields();
    const cb = kind.choices_by;   // the choices of one option that the value of another allows (trust_ref by trust_on)
    if (cb) {
      const el = form.elements[cb.field], was = el.value, allowed = cb.choices[form.elements[cb.option].value] || [];
      if (allowed.length) { fill(cb.field, allowed); el.value = allowed.includes(was) ? was : allowed[0]; }
    }
    for (const el of form.querySelectorAll('label.option')) el.classList.toggle('hidden', !read.includes(el.dataset.option));
    const adaptive = (cfg.integrators[form.elements.integrator.value] || {}).adaptive;
    for (const el of form.querySelectorAll('label.adaptive')) el.classList.toggle('hidden', !adaptive);
    const renders = cfg.renders[form.elements.map.value], was = form.elements.render.value;
    fill('render', renders);
    form.elements.render.value = renders.includes(was) ? was : renders[0];
    $('render-field').classList.toggle('hidden', renders.length < 2);
    const bands = form.elements.render.value === 'bands', categorical = kind.scale === 'categorical';
    form.elements.cmap.disabled = categorical || bands;
    for (const k of ['lo', 'hi']) form.elements[k].disabled = categorical || bands;
    $('fit').disabled = $('fit-plane').disabled = categorical || bands;
  }

  // ---- the map -------------------------------------------------------------------------------
  const crs = L.extend({}, L.CRS.Simple, {
    transformation: new L.Transformation(T / (2 * W), T / 2, -T / (2 * W), T / 2),
  });
  const world = L.latLngBounds([[-W, -W], [W, W]]);
  // the zoom control on the right (the θ2 axis is on the left); the wheel is handled below, a notch a level
  const map = L.map('map', {
    crs, minZoom: 0, maxZoom: cfg.max_zoom.float64, zoomSnap: 1, attributionControl: false, zoomControl: false,
    scrollWheelZoom: false, maxBounds: world.pad(0.25), maxBoundsViscosity: 0.8, fadeAnimation: false,
  });
  L.control.zoom({ position: 'topright' }).addTo(map);
  const c = (url.get('c') || '').split(',').map(Number);
  if (c.length === 2 && c.every(Number.isFinite) && url.has('z')) {
    map.setView([c[1], c[0]], Math.max(0, Math.min(cfg.max_zoom.float64, parseInt(url.get('z'), 10) || 0)));
  } else {
    map.fitBounds(world);
  }

  // ---- progress: every tile pass (coarse, full) of the loaded tiles, as the server reports it -----
  // A pass advances in time slices (cfg.slice_fractions of t_max); each response says the time its
  // pixels reached, how many are still undecided, and whether the pass is final.
  const prog = { passes: new Map(), t0: 0, steps: 0, hideTimer: 0 };
  function progAdd(id, coarse, pixels) {
    const open = [...prog.passes.values()].some((p) => !p.done);
    if (!open) { prog.t0 = performance.now(); prog.steps = 0; }
    prog.passes.set(id, { coarse, pixels, undecided: pixels, t: 0, done: false, partial: 'decided', failed: false });
    clearTimeout(prog.hideTimer); $('progress').hidden = false; progShow();
  }
  function progUpdate(id, r) {
    const p = prog.passes.get(id);
    if (!p) return;
    Object.assign(p, { t: r.t, done: r.done, undecided: r.undecided, partial: r.partial });
    prog.steps += r.steps;
    progShow();
  }
  function progEnd(id, failed) {
    const p = prog.passes.get(id);
    if (p && !p.done) { p.done = true; p.failed = failed; }
    progShow();
  }
  function progDrop(prefix) { for (const id of [...prog.passes.keys()]) if (id.startsWith(prefix)) prog.passes.delete(id); progShow(); }
  function fmtRate(v) { return v >= 1e4 ? v.toExponential(1) : v.toFixed(0); }
  function progShow() {
    const all = [...prog.passes.values()];
    const tmax = layer ? layer.options.tmax : 0;
    const dt = Number(form.elements.dt.value) || 0.01;
    const secs = (performance.now() - prog.t0) / 1000;
    const rate = secs > 0 ? prog.steps / secs : 0;
    const full = all.filter((p) => !p.coarse), coarse = all.filter((p) => p.coarse);
    const open = all.filter((p) => !p.done);
    const done = (ps) => ps.filter((p) => p.done).length;
    $('progress-bar').style.width = (all.length ? 100 * (all.length - open.length) / all.length : 0) + '%';
    if (!open.length) {
      const failed = all.filter((p) => p.failed).length;
      $('progress-text').textContent = `view final: ${all.length - failed} tile passes to t ${fmt(tmax)}` +
        (failed ? `, ${failed} failed` : '') + ` in ${secs.toFixed(1)} s` + (rate ? ` · ${fmtRate(rate)} steps/s` : '');
      prog.hideTimer = setTimeout(() => { $('progress').hidden = true; }, 1500);
      return;
    }
    // the least time any open pass of the deepest stage has reached; pixels decided over the view's full passes
    const stage = open.some((p) => p.coarse) ? coarse : full;
    const tmin = Math.min(...stage.filter((p) => !p.done).map((p) => p.t));
    const px = stage.reduce((a, p) => a + p.pixels, 0), und = stage.reduce((a, p) => a + (p.done ? 0 : p.undecided), 0);
    const soFar = stage.some((p) => p.partial === 'so_far');
    // what is left at most: every undecided pixel integrated to t_max (a flip map's usually end sooner)
    const left = all.reduce((a, p) => a + (p.done ? 0 : p.undecided * Math.max(0, tmax - p.t) / dt), 0);
    const eta = rate > 0 ? left / rate : null;
    const parts = [`coarse ${done(coarse)}/${coarse.length} shown`, `full ${done(full)}/${full.length} final`,
      `${stage === coarse ? 'coarse' : 'full'} pass at t ≥ ${fmt(tmin)} of ${fmt(tmax)}`];
    if (soFar) parts.push('values so far');
    else if (px) parts.push(`${(100 * (1 - und / px)).toFixed(1)}% decided (grey checks: not yet)`);
    if (rate) parts.push(`${fmtRate(rate)} steps/s`);
    if (eta !== null) parts.push(`≤ ${eta < 90 ? eta.toFixed(0) + ' s' : (eta / 60).toFixed(1) + ' min'} left`);
    parts.push(`${secs.toFixed(1)} s`);
    $('progress-text').textContent = parts.join(' · ');
  }

  async function fetchTile(coords, res, q, t, signal) {
    // the coarse pass: the full pass's own pixels of every (T/res)-th row and column, run ahead of the
    // others (they cost the full pass nothing); only its first slice is drawn
    const ahead = res === cfg.coarse_res ? `&ahead=0&from=${T}` : '';
    const r = await fetch(`/tile/${coords.z}/${coords.x}/${coords.y}.png?${q}&res=${res}&t=${t}${ahead}`, { signal });
    if (!r.ok) {
      let msg = r.statusText;
      try { msg = (await r.json()).error; } catch (e) { /* not JSON */ }
      throw new Error(msg);
    }
    const h = (k) => r.headers.get(k);
    const shown = h('X-Tile-Shown') === '1';
    const blob = await r.blob();
    return { img: shown ? await createImageBitmap(blob) : null, shown, done: h('X-Tile-Done') === '1',
      t: Number(h('X-Tile-Time')), undecided: Number(h('X-Tile-Undecided')), partial: h('X-Tile-Partial'),
      steps: Number(h('X-Tile-Steps')) || 0 };
  }

  // A tile is a canvas: the coarse pass (res/4, drawn pixelated: its first time slice, or all of it
  // for a map without a partial meaning), then the full pass slice by slice in time (the server
  // keeps the tile's state between requests), each slice drawn as it lands, until it is final.  Leaflet fires 'tileunload' when a tile leaves the view:
  // its fetches are aborted, and the server drops the job when no request waits for it any more.
  const DpLayer = L.GridLayer.extend({
    createTile(coords, done) {
      const tile = document.createElement('canvas');
      tile.width = T; tile.height = T; tile.className = 'dp-tile';
      const ctx = tile.getContext('2d');
      ctx.imageSmoothingEnabled = false;
      const ctl = new AbortController();
      tile._dpAbort = ctl;
      const q = this.options.query, tmax = this.options.tmax, slices = cfg.slice_fractions;
      const base = `${this._leaflet_id}/${coords.z}/${coords.x}/${coords.y}/`;
      tile._dpPasses = base;
      const passes = [cfg.coarse_res, T];
      for (const res of passes) progAdd(base + res, res === cfg.coarse_res, res * res);
      (async () => {
        let first = true;
        for (let k = 0; k < passes.length; k++) {
          const res = passes[k], id = base + res;
          let s = 0, last = -1;
          for (;;) {
            let r;
            try {
              r = await fetchTile(coords, res, q, slices[s] * tmax, ctl.signal);
            } catch (e) {
              if (!ctl.signal.aborted) {
                ctx.fillStyle = 'rgba(120,0,0,.6)'; ctx.fillRect(0, 0, T, 14);
                ctx.fillStyle = '#fff'; ctx.font = '10px sans-serif'; ctx.fillText(String(e.message).slice(0, 60), 3, 10);
                say(String(e.message));
                if (first) { first = false; done(null, tile); }
                for (let j = k; j < passes.length; j++) progEnd(base + passes[j], true);   // this pass and the skipped ones
              }
              return;
            }
            if (r.shown) {
              ctx.clearRect(0, 0, T, T);
              ctx.drawImage(r.img, 0, 0, T, T);
              tile.dataset.shown = `${res}@${r.t}`;
              if (r.done) tile.dataset.res = String(res);   // a final pass
              if (first) { first = false; done(null, tile); }
            }
            progUpdate(id, r);
            if (r.done) break;
            // the coarse pass is the first picture: once it shows (what is decided at its first slice),
            // the full pass takes over; a map without a partial meaning (trust) runs it to the end
            if (res === cfg.coarse_res && r.shown && r.partial !== 'none') { progEnd(id, false); break; }
            // the next slice past the time reached (the same one again when the request stopped short of it)
            while (s < slices.length - 1 && slices[s] * tmax <= r.t * (1 + 1e-9)) s++;
            if (r.t <= last && r.steps === 0) await new Promise((ok) => setTimeout(ok, 250));   // nothing moved: do not spin
            last = r.t;
          }
        }
      })();
      return tile;
    },
  });


  // ---- applying a parameter set --------------------------------------------------------------
  // `shown` is the query of the layer on the map (what the readout, the copy and fit buttons and a
  // click use); after an error it stays, and the page says which of its parameters are still shown.
  let layer = null;
  let legendInfo = null;
  let shown = null;
  let scaleSource = 'plane';   // where lo/hi come from: 'plane' (fitted to it), 'view' (fit to view), 'hand'
  let fitInfo = null;
  function markBad(key) {
    for (const el of form.querySelectorAll('.bad')) el.classList.remove('bad');
    const el = form.elements[key];
    if (el && el.classList) el.classList.add('bad');
  }
  function staleText(q) {      // the parameters the map still shows that differ from the form's
    const out = [];
    for (const k of LAYER_KEYS.concat(['lo', 'hi'])) {
      const a = shown.get(k) || '', b = q.get(k) || '';
      if (a !== b) out.push(`${k} ${a === '' ? (k === 'lo' || k === 'hi' ? 'fitted' : 'default') : a}`);
    }
    return out.join(', ');
  }
  let applying = 0;   // the latest call: an earlier one whose legend comes back later is dropped
  async function applyParams() {
    showKindFields();
    say('');
    const q = formQuery(), mine = ++applying;
    let r, body;
    try { r = await fetch('/api/scale?' + q); body = await r.json(); } catch (e) { body = { error: String(e.message) }; }
    if (mine !== applying) return;
    if (!r || !r.ok) {
      markBad(String(body.error).split(':')[0]);
      if (shown) {
        const stale = staleText(q);
        say(`${body.error}\nThe map still shows the last parameters that worked` + (stale ? `: ${stale}.` : '.'));
      } else {
        if (layer) { map.removeLayer(layer); layer = null; }
        say(`${body.error}\nNothing is shown until the parameters are valid.`);
      }
      return;
    }
    markBad('');
    closePendulum();
    legendInfo = body;
    drawLegend(body);
    map.setMaxZoom(body.max_zoom);
    shown = new URLSearchParams(q);
    // the tiles carry the legend's scale, so every tile is coloured as the legend says
    if (body.scale !== 'categorical') { q.set('lo', String(body.lo)); q.set('hi', String(body.hi)); }
    if (layer) map.removeLayer(layer);
    prog.passes.clear();
    layer = new DpLayer({ tileSize: T, bounds: world, noWrap: true, keepBuffer: 1, updateWhenZooming: false,
      updateInterval: 150, query: q.toString(), maxZoom: body.max_zoom,
      tmax: Number(q.get('t_max') || cfg.defaults.t_max) });
    layer.on('tileunload', (e) => {
      if (e.tile._dpAbort) e.tile._dpAbort.abort();
      if (e.tile._dpPasses) progDrop(e.tile._dpPasses);
    });
    layer.addTo(map);
    saveUrl();
    drawAxes();
    showZoom();
    readout();
  }
  form.addEventListener('change', (e) => {
    const name = e.target.name;
    if (e.target.dataset.angle) {          // a fixed angle's slider or number
      const angles = fixedAngles();
      angles[e.target.dataset.angle] = Number(e.target.value);
      writeFixed(angles);
      buildLinks();
    } else if (name === 'plane-x' || name === 'plane-y') {
      const angles = fixedAngles();
      const p = [Number(form.elements['plane-x'].value), Number(form.elements['plane-y'].value)];
      if (p[0] === p[1]) p[name === 'plane-x' ? 1 : 0] = plane()[name === 'plane-x' ? 0 : 1];
      form.elements.plane.value = p.join(',');
      const keep = {};
      for (let i = 1; i <= nLinks(); i++) if (!p.includes(i)) keep[i] = angles[i] || 0;
      writeFixed(keep);
      buildLinks();
    } else if (name === 'model') {
      form.elements.plane.value = '1,2'; form.elements.fixed.value = '';
      buildLinks();
    } else if (name === 'map') {
      form.elements.cmap.value = cfg.maps[e.target.value].colormap || form.elements.cmap.value;
      form.elements.lo.value = form.elements.hi.value = '';
      scaleSource = 'plane';
    } else if (name === 'lo' || name === 'hi') {
      scaleSource = form.elements.lo.value.trim() === '' && form.elements.hi.value.trim() === '' ? 'plane' : 'hand';
    }
    applyParams();
  });
  form.addEventListener('submit', (e) => { e.preventDefault(); applyParams(); });

  function saveUrl() {
    if (!shown) return;
    const q = new URLSearchParams(shown);
    const ctr = map.getCenter();
    q.set('c', `${ctr.lng},${ctr.lat}`);
    q.set('z', String(map.getZoom()));
    history.replaceState(null, '', '?' + q.toString());
  }
  map.on('moveend zoomend', () => { saveUrl(); showZoom(); readout(); });
  map.on('move zoom resize viewreset', () => drawAxes());

  // ---- legend ----------------------------------------------------------------------------------
  function fmt(v) {
    if (v === null || v === undefined) return '–';
    const a = Math.abs(v);
    return (a !== 0 && (a < 1e-3 || a >= 1e5)) ? v.toExponential(3) : String(Number(v.toPrecision(4)));
  }
  function rgb(c) { return `rgb(${c[0]},${c[1]},${c[2]})`; }
  // the legend's ticks: nice numbers inside [lo, hi] (decades on a log scale, with 2 and 5 between
  // them when the range holds few decades; nice linear steps when it holds less than a factor of 10)
  function legendTicks(lg) {
    const span = 4;   // about this many ticks
    if (lg.scale === 'log') {
      const a = Math.log10(lg.lo), b = Math.log10(lg.hi);
      let marks = [];
      const every = Math.max(1, Math.ceil((b - a) / (span + 1)));
      for (let e = Math.ceil(a - 1e-9); e <= Math.floor(b + 1e-9); e += 1) {
        if (e % every === 0) marks.push({ v: Math.pow(10, e), text: tickText(Math.pow(10, e), Math.pow(10, e)) });
      }
      if (marks.length < 3) {
        const more = [];
        for (let e = Math.floor(a) ; e <= Math.ceil(b); e++) {
          for (const m of [1, 2, 5]) {
            const v = m * Math.pow(10, e);
            if (v >= lg.lo * (1 - 1e-9) && v <= lg.hi * (1 + 1e-9)) more.push({ v, text: tickText(v, Math.pow(10, e)) });
          }
        }
        if (more.length >= 3) marks = more;
      }
      if (marks.length < 3) {    // less than a factor of 10 or so: linear steps on the log bar
        const step = niceStep((lg.hi - lg.lo) / span);
        marks = ticksOf(lg.lo, lg.hi, step).map((v) => ({ v, text: tickText(v, step) }));
      }
      return marks;
    }
    const step = niceStep((lg.hi - lg.lo) / span);
    return ticksOf(lg.lo, lg.hi, step).map((v) => ({ v, text: tickText(v, step) }));
  }
  function drawLegend(lg) {
    $('legend-title').textContent = lg.scale === 'categorical' || !lg.units ? lg.quantity
      : `${lg.quantity} [${typeUnit(lg.units)}]` + (lg.scale === 'log' ? ', log scale' : '');
    const cv = $('legend-bar'), ctx = cv.getContext('2d');
    const ticks = $('legend-ticks'), extra = $('legend-extra');
    ticks.textContent = ''; extra.textContent = '';
    ctx.clearRect(0, 0, cv.width, cv.height);
    if (lg.scale === 'categorical') {
      cv.style.display = 'none'; ticks.style.display = 'none';
      for (const cat of lg.categories) {
        const d = document.createElement('div');
        d.innerHTML = `<span class="swatch" style="background:${rgb(cat.rgb)}"></span>`;
        d.appendChild(document.createTextNode(typeUnit(cat.label)));
        extra.appendChild(d);
      }
      return;
    }
    cv.style.display = ''; ticks.style.display = '';
    lg.lut_rgb.forEach((c, i) => { ctx.fillStyle = rgb(c); ctx.fillRect(i, 0, 1, cv.height); });
    const pos = (v) => lg.scale === 'log'
      ? (Math.log10(v) - Math.log10(lg.lo)) / (Math.log10(lg.hi) - Math.log10(lg.lo))
      : (v - lg.lo) / (lg.hi - lg.lo);
    let last = -1;
    for (const m of legendTicks(lg)) {
      const x = 256 * pos(m.v);
      if (x - last < 6 * m.text.length + 4 && last >= 0) continue;   // no overprinting
      const s = document.createElement('span');
      s.style.left = x + 'px';
      s.textContent = m.text;
      s.dataset.value = String(m.v);
      ticks.appendChild(s);
      last = x;
    }
    const d = document.createElement('div');
    d.innerHTML = `<span class="swatch" style="background:${rgb(lg.missing_rgb)}"></span>`;
    d.appendChild(document.createTextNode(typeUnit(lg.missing_label)));
    extra.appendChild(d);
    const src = document.createElement('div');
    src.id = 'legend-source';
    src.textContent = `scale ${fmt(lg.lo)} to ${fmt(lg.hi)}: ` + (lg.fitted ? 'fitted to the whole plane'
      : scaleSource === 'view' && fitInfo ? `fitted to the view (${fitInfo.percentiles[0]}–${fitInfo.percentiles[1]}th ` +
        `percentile of ${fitInfo.pixels} pixels)` : 'set by hand');
    extra.appendChild(src);
  }

  // ---- axes over the map: θ ticks on nice numbers that follow zoom and pan, and a scale bar ----
  // the names of the angles the shown map sweeps (its plane; the form's may be a refused one)
  const axisNames = () => {
    const p = (shown && shown.get('plane') ? shown.get('plane') : '1,2').split(',');
    return [`θ${p[0]}`, `θ${p[1]}`];
  };
  let axesNow = { x: [], y: [] };
  // the nice step whose labels (10 px monospace, about 6.1 px a character) do not touch
  function axisStep(lo, hi, px, vertical) {
    let step = niceStep((hi - lo) / Math.max(1, px / (vertical ? 45 : 80)));
    for (let i = 0; i < 60; i++) {
      const chars = Math.max(Math.abs(lo), Math.abs(hi)).toFixed(stepDecimals(step)).length + 1;
      const need = vertical ? 22 : chars * 6.1 + 16;
      if (step / (hi - lo) * px >= need) break;
      step = niceStep(step * 1.5);
    }
    return step;
  }
  function drawAxes() {
    const svg = $('axes');
    const size = map.getSize(), b = map.getBounds();
    const west = Math.max(b.getWest(), -W), east = Math.min(b.getEast(), W);
    const south = Math.max(b.getSouth(), -W), north = Math.min(b.getNorth(), W);
    const parts = [];
    const names = axisNames();
    const out = { x: [], y: [], names };
    const text = (x, y, s, anchor, cls) =>
      `<text x="${x.toFixed(1)}" y="${y.toFixed(1)}" text-anchor="${anchor}"${cls ? ` class="${cls}"` : ''}>${s}</text>`;
    const tick = (x1, y1, x2, y2) => `<line class="halo" x1="${x1}" y1="${y1}" x2="${x2}" y2="${y2}"/>` +
      `<line x1="${x1}" y1="${y1}" x2="${x2}" y2="${y2}"/>`;
    if (east > west) {      // θ (x axis) along the bottom edge
      const step = axisStep(west, east, size.x * (east - west) / (b.getEast() - b.getWest()), false);
      out.stepX = step;
      for (const v of ticksOf(west, east, step)) {
        const x = map.latLngToContainerPoint([0, v]).x;
        if (x < 78 || x > size.x - 8) continue;   // clear of the axis name in the corner
        const label = tickText(v, step);
        parts.push(tick(x, size.y, x, size.y - 6), text(x, size.y - 9, label, 'middle'));
        out.x.push({ value: v, label, px: x });
      }
    }
    if (north > south) {    // θ (y axis) along the left edge
      const step = axisStep(south, north, size.y * (north - south) / (b.getNorth() - b.getSouth()), true);
      out.stepY = step;
      for (const v of ticksOf(south, north, step)) {
        const y = map.latLngToContainerPoint([v, 0]).y;
        if (y < 44 || y > size.y - 34) continue;
        const label = tickText(v, step);
        parts.push(tick(0, y, 6, y), text(9, y + 3.5, label, 'start'));
        out.y.push({ value: v, label, px: y });
      }
    }
    parts.push(text(6, size.y - 6, `${names[0]} (rad) →`, 'start', 'name'));
    parts.push(text(6, 36, `↑ ${names[1]} (rad)`, 'start', 'name'));
    svg.innerHTML = parts.join('');
    axesNow = out;
    // the scale bar: the longest nice length up to 120 px
    const radPerPx = (b.getEast() - b.getWest()) / size.x;
    const len = niceFloor(Math.min(120 * radPerPx, 2 * W));   // never longer than the plane
    $('scalebar-bar').style.width = (len / radPerPx).toFixed(1) + 'px';
    $('scalebar-text').textContent = `${tickText(len, len)} rad`;
    $('scalebar').dataset.rad = String(len);
  }

  // ---- cursor readout --------------------------------------------------------------------------
  function ulp(x) { return Math.pow(2, Math.floor(Math.log2(Math.max(Math.abs(x), 1e-300))) - 52); }
  const pitch = () => 2 * W / (T * Math.pow(2, map.getZoom()));   // a full-resolution pixel, rad
  // decimals that tell neighbouring pixels apart (10^-d ≤ the pixel), no more
  function digits() { return Math.max(0, Math.ceil(-Math.log10(pitch()) - 1e-9)); }
  function showZoom() {
    const px = pitch();
    const ctr = map.getCenter();
    const ulps = px / ulp(Math.max(Math.abs(ctr.lat), Math.abs(ctr.lng)));
    $('r-zoom').textContent = String(map.getZoom());
    const el = $('r-px');
    el.textContent = `${px.toExponential(2)} rad` + (ulps < 1e6 ? ` (${ulps.toFixed(0)} ulp)` : '');
    el.className = ulps < 64 ? 'warn' : '';
    const names = axisNames();
    $('r-n1').textContent = names[0]; $('r-n2').textContent = names[1];
  }
  showZoom();
  // the readout follows the point under the cursor (a container point): it is redrawn when the map
  // moves or zooms under a still cursor, and asked again while its tile's full pass is still to come
  let probeCtl = null, probeTimer = 0, cursor = null, hovering = false;
  map.on('mousemove', (e) => { cursor = e.containerPoint; hovering = true; readout(); });
  map.on('mouseout', () => { hovering = false; });
  function readout() {
    if (!cursor) return;
    const ll = map.containerPointToLatLng(cursor), n = digits();
    $('r-t1').textContent = ll.lng.toFixed(n);
    $('r-t2').textContent = ll.lat.toFixed(n);
    clearTimeout(probeTimer);
    probeTimer = setTimeout(probe, 120);
  }
  async function probe() {
    probeTimer = 0;
    if (!cursor || !legendInfo || !shown) return;
    if (probeCtl) probeCtl.abort();
    probeCtl = new AbortController();
    const ll = map.containerPointToLatLng(cursor);
    const q = new URLSearchParams(shown);
    q.delete('lo'); q.delete('hi');
    q.set('z', String(map.getZoom()));
    q.set('theta1', String(Math.max(-W, Math.min(W, ll.lng))));
    q.set('theta2', String(Math.max(-W, Math.min(W, ll.lat))));
    try {
      const r = await fetch('/api/probe?' + q, { signal: probeCtl.signal });
      const b = await r.json();
      if (!r.ok) return;
      const units = typeUnit(b.units);
      $('r-val').textContent = b.res === null ? 'not computed yet'
        : (b.value === null ? typeUnit(legendInfo.missing_label) : `${fmt(b.value)} ${units}`) + (b.res !== T ? ' (coarse)' : '');
      if ((b.res === null || b.res !== T) && hovering) probeTimer = setTimeout(probe, 700);   // until its full pass lands
    } catch (e) { /* aborted by the next move */ }
  }

  // ---- the wheel: one notch, one zoom level, about the cursor ------------------------------------
  // (Leaflet's own wheel zoom turns a 100-pixel notch into 1.7 levels, rounded to 2 with zoomSnap 1)
  const wheel = { acc: 0, pending: 0, point: null };
  function wheelStep() {
    if (!wheel.pending || map._animatingZoom) return;
    const d = Math.sign(wheel.pending);
    wheel.pending -= d;
    const z = Math.max(map.getMinZoom(), Math.min(map.getMaxZoom(), map.getZoom() + d));
    if (z === map.getZoom()) { wheel.pending = 0; return; }
    map.setZoomAround(wheel.point, z);
  }
  map.on('zoomend', () => setTimeout(wheelStep, 0));
  map.getContainer().addEventListener('wheel', (e) => {
    e.preventDefault();
    const px = e.deltaY * (e.deltaMode === 1 ? 40 : e.deltaMode === 2 ? 800 : 1);
    let dir = 0;
    if (Math.abs(px) >= 40) { wheel.acc = 0; dir = -Math.sign(px); }         // a mouse wheel's notch
    else { wheel.acc += px; if (Math.abs(wheel.acc) >= 100) { dir = -Math.sign(wheel.acc); wheel.acc = 0; } }   // a touchpad
    if (!dir) return;
    wheel.point = map.mouseEventToContainerPoint(e);
    wheel.pending += dir;
    wheelStep();
  }, { passive: false });

  // ---- the view's window, for the copy and fit buttons ------------------------------------------
  function viewQuery() {
    const b = map.getBounds();
    const q = new URLSearchParams(shown);
    q.delete('lo'); q.delete('hi');
    q.set('z', String(map.getZoom()));
    q.set('c1', String((b.getWest() + b.getEast()) / 2)); q.set('s1', String((b.getEast() - b.getWest()) / 2));
    q.set('c2', String((b.getSouth() + b.getNorth()) / 2)); q.set('s2', String((b.getNorth() - b.getSouth()) / 2));
    return q;
  }

  // ---- colour scale fitted to the view: lo/hi from the values of the tiles it shows ------------
  $('fit').addEventListener('click', async () => {
    if (!shown) return;
    const r = await fetch('/api/fit?' + viewQuery());
    const body = await r.json();
    if (!r.ok) { say(body.error); return; }
    form.elements.lo.value = String(body.lo); form.elements.hi.value = String(body.hi);
    scaleSource = 'view'; fitInfo = body;
    await applyParams();
    if (body.tiles.coarse || body.tiles.missing) {
      note(`scale fitted to the view's tiles so far (${body.tiles.full} full, ${body.tiles.coarse} coarse, ` +
           `${body.tiles.missing} not computed yet)`, 4000);
    }
  });
  $('fit-plane').addEventListener('click', () => {
    form.elements.lo.value = form.elements.hi.value = '';
    scaleSource = 'plane'; fitInfo = null;
    applyParams();
  });

  // ---- copy the dpwarp flipmap command of the view ----------------------------------------------
  // the server writes it: the rectangle of full-resolution pixels of this zoom that covers the view
  // (--res W,H), the scale the tiles are drawn with, an --out named after the view
  $('copy').addEventListener('click', async () => {
    if (!shown) return;
    const q = viewQuery();
    if (legendInfo && legendInfo.scale !== 'categorical') {
      q.set('lo', String(legendInfo.lo)); q.set('hi', String(legendInfo.hi));
    }
    const r = await fetch('/api/command?' + q);
    const body = await r.json();
    if (!r.ok) { say(body.error); return; }
    $('cmd').value = body.text;
    $('cmd-note').textContent = 'Window: ' + body.note + '.';
    $('cmd').select();
    try { await navigator.clipboard.writeText(body.text); note('command copied', 2000); }
    catch (e) { say('the clipboard is not available here: the command is selected in the panel, copy it from there', true); }
  });

  // ---- click: animate a pendulum and its twin --------------------------------------------------
  // The panel: dragged by its header, resized by its corner grip; by default about a fifth of the map.
  const panel = $('pendulum');
  const pend = { data: null, i: 0, playing: true, raf: 0, last: 0, speed: 1, sized: false };
  const CANVASES = ['pend-anim', 'plot-angles', 'plot-energy', 'plot-sep'];
  function closePendulum() { panel.hidden = true; cancelAnimationFrame(pend.raf); pend.data = null; }
  function defaultPanelSize() {
    const m = $('map').getBoundingClientRect();
    const w = Math.round(Math.max(150, Math.min(340, Math.sqrt(0.2 * m.width * m.height / 1.6))));
    return [w, Math.round(Math.min(m.height - 40, 1.6 * w))];
  }
  function layoutPanel() {   // the canvases share the panel: the animation 34 %, each plot 22 %
    const head = $('pend-head').offsetHeight + 2;
    const w = panel.clientWidth - 8, h = Math.max(120, panel.clientHeight - 8 - head);
    const heights = [0.34, 0.22, 0.22, 0.22].map((f) => Math.floor(f * h));
    const dpr = window.devicePixelRatio || 1;
    CANVASES.forEach((id, k) => {
      const cv = $(id);
      cv.style.width = w + 'px'; cv.style.height = heights[k] + 'px';
      cv.width = Math.round(w * dpr); cv.height = Math.round(heights[k] * dpr);
    });
    if (pend.data) drawPendulum();
  }
  function dragger(el, onMove) {     // pointer drags on el call onMove(dx, dy, start)
    el.addEventListener('pointerdown', (e) => {
      if (e.target.closest('button')) return;
      e.preventDefault();
      const main = panel.parentElement.getBoundingClientRect(), r = panel.getBoundingClientRect();
      const start = { x: e.clientX, y: e.clientY, left: r.left - main.left, top: r.top - main.top,
        w: r.width, h: r.height, mw: main.width, mh: main.height };
      el.setPointerCapture(e.pointerId);
      const move = (ev) => onMove(ev.clientX - start.x, ev.clientY - start.y, start);
      const up = () => { el.removeEventListener('pointermove', move); el.removeEventListener('pointerup', up); };
      el.addEventListener('pointermove', move);
      el.addEventListener('pointerup', up);
    });
  }
  dragger($('pend-head'), (dx, dy, s) => {
    panel.style.right = 'auto';
    panel.style.left = Math.max(0, Math.min(s.mw - 60, s.left + dx)) + 'px';
    panel.style.top = Math.max(0, Math.min(s.mh - 30, s.top + dy)) + 'px';
  });
  dragger($('pend-grip'), (dx, dy, s) => {
    panel.style.right = 'auto'; panel.style.left = s.left + 'px';
    panel.style.width = Math.max(150, Math.min(s.mw - s.left, s.w + dx)) + 'px';
    panel.style.height = Math.max(200, Math.min(s.mh - s.top, s.h + dy)) + 'px';
    layoutPanel();
  });
  $('pend-close').addEventListener('click', closePendulum);
  $('pend-play').addEventListener('click', () => {
    pend.playing = !pend.playing;
    $('pend-play').textContent = pend.playing ? 'pause' : 'play';
    if (pend.playing && pend.i >= pend.data.t.length - 1) pend.i = 0;
  });
  for (const id of CANVASES.slice(1)) {
    $(id).addEventListener('click', (e) => {        // seek: the plot's own time axis
      const d = pend.data, ax = $(id)._axis;
      if (!d || !ax) return;
      const t = (e.offsetX - ax.left) / ax.width * ax.tmax;
      pend.i = Math.max(0, Math.min(d.t.length - 1, Math.round(t / (d.t[1] - d.t[0]))));
      drawPendulum();
    });
  }
  map.on('click', async (e) => {
    if (!shown) return;
    const q = new URLSearchParams(shown);
    q.delete('lo'); q.delete('hi');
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
      note(`pendulum kernels for ${q.get('model')} · ${q.get('integrator')} · ${q.get('precision')} built in ` +
           `${d.compile_seconds.toFixed(1)} s`, 4000);
    } else {
      say('');
    }
    pend.data = d; pend.i = 0; pend.playing = true; pend.last = performance.now();
    pend.speed = d.t[d.t.length - 1] / 20;   // the whole run in about 20 s
    $('pend-play').textContent = 'pause';
    $('pend-title').textContent = `θ1 ${d.theta1.toPrecision(8)}, θ2 ${d.theta2.toPrecision(8)}; twin +${d.delta0.toExponential(0)} rad`;
    panel.hidden = false;
    if (!pend.sized) {
      const [w, h] = defaultPanelSize();
      panel.style.width = w + 'px'; panel.style.height = h + 'px';
      pend.sized = true;
    }
    layoutPanel();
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

  // a canvas drawn in CSS pixels (its backing store holds devicePixelRatio times more)
  function context(cv) {
    const ctx = cv.getContext('2d'), dpr = cv.width / (parseFloat(cv.style.width) || cv.width);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    return [ctx, cv.width / dpr, cv.height / dpr];
  }
  function drawPendulum() {
    const d = pend.data, i = pend.i;
    const [ctx, cw, ch] = context($('pend-anim'));
    ctx.fillStyle = '#0c0c10'; ctx.fillRect(0, 0, cw, ch);
    // one arm a link (a chain of n links draws n), angles from the downward vertical
    const ls = d.lengths, total = ls.reduce((a, b) => a + b, 0);
    const s = (ch / 2 - 8) / total, ox = cw / 2, oy = ch / 2;
    const pos = (y) => {                      // [x1, y1, x2, y2, ...]: the joints, the tip last
      const out = [];
      let x = ox, yy = oy;
      ls.forEach((l, k) => { x += s * l * Math.sin(y[k]); yy += s * l * Math.cos(y[k]); out.push(x, yy); });
      return out;
    };
    const tip = (p) => [p[p.length - 2], p[p.length - 1]];
    const runs = [[d.a, '#ffb347'], [d.b, '#4fc3f7']];
    for (const [ys, col] of runs) {          // trails of the lower bob
      ctx.strokeStyle = col; ctx.globalAlpha = 0.35; ctx.lineWidth = 1; ctx.beginPath();
      for (let k = Math.max(0, i - 150); k <= i; k++) {
        if (!ys[k] || ys[k][0] === null) break;
        const [tx, ty] = tip(pos(ys[k]));
        if (k === Math.max(0, i - 150)) ctx.moveTo(tx, ty); else ctx.lineTo(tx, ty);
      }
      ctx.stroke(); ctx.globalAlpha = 1;
    }
    for (const [ys, col] of runs.slice().reverse()) {
      if (!ys[i] || ys[i][0] === null) continue;
      const p = pos(ys[i]);
      ctx.strokeStyle = col; ctx.lineWidth = 3; ctx.beginPath();
      ctx.moveTo(ox, oy);
      for (let q = 0; q < p.length; q += 2) ctx.lineTo(p[q], p[q + 1]);
      ctx.stroke();
      ctx.fillStyle = col;
      for (let q = 0; q < p.length; q += 2) { ctx.beginPath(); ctx.arc(p[q], p[q + 1], 4, 0, 7); ctx.fill(); }
    }
    ctx.fillStyle = '#888'; ctx.beginPath(); ctx.arc(ox, oy, 3, 0, 7); ctx.fill();
    ctx.fillStyle = '#ddd'; ctx.font = '11px sans-serif'; ctx.textAlign = 'left';
    const unit = typeUnit(d.time_unit);
    ctx.fillText(`t = ${d.t[i].toFixed(2)} ${unit}`, 6, 14);
    ctx.fillStyle = '#ffb347'; ctx.fillText('start', 6, 28);
    ctx.fillStyle = '#4fc3f7'; ctx.fillText('twin', 40, 28);

    const t = d.t, tc = t[i];
    const flips = d.flip_time.map((f, k) => f === null ? null
      : { x: f, color: runs[k][1], label: `${k ? 'twin' : 'start'} flips ${f.toFixed(2)}` });
    const [u, v] = d.axes || [0, 1], sub = (k) => String(k + 1).replace(/\d/g, (c) => '₀₁₂₃₄₅₆₇₈₉'[c]);
    plot($('plot-angles'), {
      title: `angles: solid θ${sub(u)}, dashed θ${sub(v)}; flip = first |θ| = π`, ylabel: 'θ (rad)', unit,
      series: [[t, d.a.map((y) => y[u]), '#ffb347', []], [t, d.a.map((y) => y[v]), '#ffb347', [4, 3]],
        [t, d.b.map((y) => y[u]), '#4fc3f7', []], [t, d.b.map((y) => y[v]), '#4fc3f7', [4, 3]]],
      hlines: [Math.PI, -Math.PI], vlines: flips.filter(Boolean), cursor: tc,
    });
    plot($('plot-energy'), {
      title: 'energy error |E − E₀| / (max V − min V)', ylabel: 'ΔE', log: true, unit,
      series: [[t, d.energy_error[0], '#ffb347', []], [t, d.energy_error[1], '#4fc3f7', []]], cursor: tc,
    });
    plot($('plot-sep'), {
      title: `twins' separation in ${ls.length > 2 ? 'all angles' : '(θ1, θ2)'}; tol ${d.tol} rad`, ylabel: 'Δθ (rad)', log: true, unit, xlabel: true,
      series: [[t, d.separation, '#e0e0e0', []]], hlines: [d.tol],
      vlines: d.horizon === null ? [] : [{ x: d.horizon, color: '#ff6e6e', label: `horizon ${d.horizon.toFixed(2)}` }],
      cursor: tc,
    });
  }

  // A small line plot: x = time (ticks on nice numbers, in the run's time unit), y linear or log10
  // (decade ticks; non-positive and missing values skipped), the quantity written along the y axis.
  function plot(cv, o) {
    const [ctx, w, h] = context(cv);
    const L0 = 40, R0 = 6, T0 = 13, B0 = o.xlabel ? 24 : 13;
    ctx.fillStyle = '#0c0c10'; ctx.fillRect(0, 0, w, h);
    const f = (v) => (v === null || !Number.isFinite(v) || (o.log && v <= 0)) ? null : (o.log ? Math.log10(v) : v);
    let lo = Infinity, hi = -Infinity, tmax = 0;
    for (const [xs, ys] of o.series) {
      tmax = Math.max(tmax, xs[xs.length - 1]);
      for (const v of ys) { const u = f(v); if (u !== null) { lo = Math.min(lo, u); hi = Math.max(hi, u); } }
    }
    for (const v of o.hlines || []) { const u = f(v); if (u !== null) { lo = Math.min(lo, u); hi = Math.max(hi, u); } }
    if (!(hi > lo)) { hi = lo + 1; if (!Number.isFinite(lo)) { lo = 0; hi = 1; } }
    const pw = w - L0 - R0, ph = h - T0 - B0;
    const X = (x) => L0 + pw * x / (tmax || 1);
    const Y = (u) => h - B0 - ph * (u - lo) / (hi - lo);
    cv._axis = { left: L0, width: pw, tmax: tmax || 1 };
    ctx.strokeStyle = '#444'; ctx.lineWidth = 1; ctx.strokeRect(L0, T0, pw, ph);
    ctx.font = '9px sans-serif'; ctx.fillStyle = '#aaa'; ctx.textAlign = 'left';
    ctx.fillText(o.title, L0, 9);
    // time ticks
    const tstep = niceStep((tmax || 1) / Math.max(2, pw / 42));
    ctx.textAlign = 'center';
    for (const v of ticksOf(0, tmax || 1, tstep)) {
      ctx.strokeStyle = '#666'; ctx.beginPath(); ctx.moveTo(X(v), h - B0); ctx.lineTo(X(v), h - B0 + 3); ctx.stroke();
      ctx.fillStyle = '#aaa'; ctx.fillText(tickText(v, tstep), X(v), h - B0 + 11);
    }
    if (o.xlabel) { ctx.textAlign = 'right'; ctx.fillText(`t (${o.unit})`, w - R0, h - 2); }
    // y ticks
    ctx.textAlign = 'right';
    let yt;
    if (o.log) {
      const every = Math.max(1, Math.ceil((hi - lo) / Math.max(1, ph / 14)));
      yt = [];
      for (let e = Math.ceil(lo); e <= Math.floor(hi); e++) if (e % every === 0) yt.push([e, `1e${e}`]);
    } else {
      let st = niceStep((hi - lo) / Math.max(2, ph / 16));
      while (ticksOf(lo, hi, st).length < 2) st = niceFloor(st * 0.45);   // two ticks at least
      yt = ticksOf(lo, hi, st).map((v) => [v, tickText(v, st)]);
    }
    cv._ticks = { t: ticksOf(0, tmax || 1, tstep), tstep, y: yt.map(([u, s]) => s) };
    for (const [u, s] of yt) {
      ctx.strokeStyle = '#666'; ctx.beginPath(); ctx.moveTo(L0 - 3, Y(u)); ctx.lineTo(L0, Y(u)); ctx.stroke();
      ctx.fillStyle = '#aaa'; ctx.fillText(s, L0 - 4, Y(u) + 3);
    }
    ctx.save(); ctx.translate(9, T0 + ph / 2); ctx.rotate(-Math.PI / 2); ctx.textAlign = 'center';
    ctx.fillText(o.ylabel, 0, 0); ctx.restore();
    for (const v of o.hlines || []) {
      const u = f(v); if (u === null) continue;
      ctx.strokeStyle = '#777'; ctx.setLineDash([2, 3]); ctx.beginPath(); ctx.moveTo(L0, Y(u)); ctx.lineTo(w - R0, Y(u)); ctx.stroke();
    }
    ctx.setLineDash([]);
    ctx.save(); ctx.beginPath(); ctx.rect(L0, T0, pw, ph); ctx.clip();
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
    ctx.restore();
    ctx.setLineDash([]);
    // vertical marks (flips, horizon), each label on a row of its own where it would touch another
    ctx.font = '9px sans-serif';
    const placed = [];
    for (const v of o.vlines || []) {
      ctx.strokeStyle = v.color; ctx.beginPath(); ctx.moveTo(X(v.x), T0); ctx.lineTo(X(v.x), h - B0); ctx.stroke();
      const tw = ctx.measureText(v.label).width;
      const right = X(v.x) + 2 + tw <= w - R0;
      const x0 = right ? X(v.x) + 2 : X(v.x) - 2 - tw;
      let row = 0;
      while (placed.some((p) => p.row === row && x0 < p.x1 + 3 && x0 + tw > p.x0 - 3)) row++;
      placed.push({ row, x0, x1: x0 + tw });
      ctx.fillStyle = v.color; ctx.textAlign = 'left';
      ctx.fillText(v.label, x0, T0 + 10 + 10 * row);
      v.box = { x0, x1: x0 + tw, row };
    }
    cv._labels = (o.vlines || []).map((v) => ({ label: v.label, ...v.box }));
    ctx.strokeStyle = '#fff'; ctx.globalAlpha = 0.6; ctx.beginPath();
    ctx.moveTo(X(o.cursor), T0); ctx.lineTo(X(o.cursor), h - B0); ctx.stroke(); ctx.globalAlpha = 1;
  }

  window.addEventListener('resize', () => drawAxes());
  window.dpExplore = { map, config: cfg, layer: () => layer, legend: () => legendInfo, pendulum: () => pend.data,
    axes: () => axesNow, shown: () => (shown ? shown.toString() : null),
    plotLabels: (id) => $(id)._labels || [], plotTicks: (id) => $(id)._ticks || null };
  await applyParams();
  drawAxes();
})().catch((e) => {
  document.getElementById('message').textContent = 'the explorer failed to start: ' + e.message;
  throw e;
});
