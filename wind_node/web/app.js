// windcomp cabin display: live wind over Server-Sent Events, drawn on canvas.
// Vanilla JS, no external resources (the page must work with no internet).
(function () {
  'use strict';

  const S = {
    config: { trace_window_s: 300, history_s: 600, stale_s: 5, history_rate_hz: 5 },
    epoch: null,
    lastSeq: 0,
    points: [],          // [seq, t, u, v, w, tas] (t: header stamp, s)
    snap: null,
    lastUpdateWall: 0,
    connected: false,
    windowS: null,
    dirty: true,
    resyncing: false,
    pendingLatencyT: null,
  };
  // Exposed for tests and the latency benchmark.
  const W = (window.windcomp = {
    updates: 0, inits: 0, resyncs: 0, latencies: [], lastLatencyMs: null, state: S,
  });

  const fieldEls = Array.from(document.querySelectorAll('[data-group][data-field]'));
  const streamsBox = document.getElementById('streams');
  const connEl = document.getElementById('conn');
  const timeEl = document.getElementById('sample_time');
  const dial = document.getElementById('dial');
  const traces = document.getElementById('traces');

  // ------------------------------------------------------------ formatting
  function fmt(x, digits, sign) {
    if (x === null || x === undefined || !isFinite(x)) return '--';
    let s = x.toFixed(digits);
    if (parseFloat(s) === 0) s = (0).toFixed(digits);   // no "-0.00"
    if (sign && s[0] !== '-') s = '+' + s;
    return s;
  }
  function fmtDir(x) {
    if (x === null || x === undefined || !isFinite(x)) return '---';
    const d = Math.round(x) % 360;
    return String(d).padStart(3, '0');
  }
  function fmtTime(t) {
    if (t === null || t === undefined || !isFinite(t)) return '--:--:--.-';
    const d = new Date(Math.floor(t * 10) * 100);
    const p = (n) => String(n).padStart(2, '0');
    return p(d.getUTCHours()) + ':' + p(d.getUTCMinutes()) + ':' + p(d.getUTCSeconds()) +
      '.' + Math.floor(d.getUTCMilliseconds() / 100);
  }
  function esc(s) {
    return String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' }[c]));
  }

  // ------------------------------------------------------------ data
  function applySnapshot(snap) {
    const prevWindT = S.snap && S.snap.groups.wind ? S.snap.groups.wind.t : null;
    S.snap = snap;
    for (const el of fieldEls) {
      const g = snap.groups[el.dataset.group];
      const v = g ? g[el.dataset.field] : null;
      const text = el.dataset.format === 'dir' ? fmtDir(v)
        : fmt(v, parseInt(el.dataset.digits, 10), el.dataset.sign === '1');
      if (el.textContent !== text) el.textContent = text;
      const t = g && g.t !== null ? String(g.t) : '';
      if (el.dataset.t !== t) el.dataset.t = t;
      el.classList.toggle('stale', !!(g && g.stale));
    }
    const wind = snap.groups.wind;
    timeEl.textContent = fmtTime(wind ? wind.t : null);
    timeEl.dataset.t = wind && wind.t !== null ? String(wind.t) : '';
    if (wind && wind.t !== null && wind.t !== prevWindT) S.pendingLatencyT = wind.t;
    renderStreams(snap.streams || []);
    S.dirty = true;
  }

  function renderStreams(rows) {
    const num = (x, d) => (x === null || x === undefined ? '--' : Number(x).toFixed(d));
    let html = '';
    for (const r of rows) {
      const lv = esc(r.level);
      html += '<div class="stream ' + lv + '" data-stream="' + esc(r.name) + '" data-level="' + lv +
        '" title="' + esc(r.message || '') + '"><span class="dot ' + lv + '"></span>' +
        '<span class="name">' + esc(r.name) + '</span>' +
        '<span class="num"><span data-field="rate_hz">' + num(r.rate_hz, 1) + '</span><span class="u">Hz</span></span>' +
        '<span class="num"><span data-field="age_s">' + num(r.age_s, 1) + '</span><span class="u">s</span></span>' +
        '<span class="num"><span data-field="rejected">' + num(r.rejected, 0) + '</span><span class="u">rej</span></span>' +
        '</div>';
    }
    if (streamsBox.dataset.html !== html) {
      streamsBox.innerHTML = html;
      streamsBox.dataset.html = html;
    }
  }

  function mergePoints(epoch, pts) {
    if (epoch !== S.epoch) {        // trace reset on the server (time jump)
      S.epoch = epoch;
      S.points = [];
      S.lastSeq = 0;
    }
    let gap = false;
    for (const p of pts) {
      if (p[0] <= S.lastSeq) continue;
      if (S.lastSeq && p[0] > S.lastSeq + 1) gap = true;
      S.points.push(p);
      S.lastSeq = p[0];
    }
    prune();
    return gap;
  }

  function prune() {
    if (!S.points.length) return;
    const tEnd = S.points[S.points.length - 1][1];
    const keep = S.config.history_s;
    let i = 0;
    while (i < S.points.length && S.points[i][1] < tEnd - keep) i++;
    if (i > 0) S.points.splice(0, i);
  }

  function resync() {
    // Updates were dropped (slow link): refill the trace from the server's ring buffer.
    if (S.resyncing) return;
    S.resyncing = true;
    W.resyncs++;
    fetch('/api/history', { cache: 'no-store' }).then((r) => r.json()).then((h) => {
      const newer = h.epoch === S.epoch ? S.points.filter((p) => p[0] > h.seq) : [];
      S.epoch = h.epoch;
      S.points = h.points.concat(newer);
      S.lastSeq = S.points.length ? S.points[S.points.length - 1][0] : 0;
      prune();
      S.dirty = true;
    }).catch(() => {}).finally(() => { S.resyncing = false; });
  }

  function onInit(ev) {
    const m = JSON.parse(ev.data);
    Object.assign(S.config, m.config);
    if (S.windowS === null) S.windowS = savedWindow() || S.config.trace_window_s;
    markWindowButtons();
    S.epoch = m.history.epoch;
    S.points = m.history.points;
    S.lastSeq = S.points.length ? S.points[S.points.length - 1][0] : 0;
    prune();
    applySnapshot(m.snapshot);
    S.lastUpdateWall = Date.now();
    W.inits++;
  }

  function onUpdate(ev) {
    const snap = JSON.parse(ev.data);
    if (mergePoints(snap.epoch, snap.points)) resync();
    applySnapshot(snap);
    S.lastUpdateWall = Date.now();
    W.updates++;
  }

  function connect() {
    const es = new EventSource('/api/stream');
    es.addEventListener('init', onInit);
    es.addEventListener('update', onUpdate);
    es.onopen = () => { S.connected = true; };
    es.onerror = () => { S.connected = false; };   // EventSource reconnects by itself
  }

  function updateConn() {
    let level = 'error', text = 'OFFLINE';
    if (S.connected) {
      // The chip follows the /wind stream's health as the server rates it.
      const row = S.snap && (S.snap.streams || []).find((r) => r.name === '/wind');
      if (Date.now() - S.lastUpdateWall > 2000) { level = 'warn'; text = 'STALLED'; }
      else if (!row || row.level === 'error') { level = 'error'; text = 'NO DATA'; }
      else if (row.level === 'warn') { level = 'warn'; text = 'LATE'; }
      else { level = 'ok'; text = 'LIVE'; }
    }
    if (connEl.dataset.level !== level) {
      connEl.className = 'chip ' + level;
      connEl.dataset.level = level;
    }
    if (connEl.textContent !== text) connEl.textContent = text;
  }

  // ------------------------------------------------------------ drawing
  function fit(c) {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr));
    const h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    const ctx = c.getContext('2d');
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    return { ctx, w, h, dpr };
  }
  const css = (name) => getComputedStyle(document.documentElement).getPropertyValue(name).trim();

  function drawDial() {
    const { ctx, w, h, dpr } = fit(dial);
    ctx.clearRect(0, 0, w, h);
    const cx = w / 2, cy = h / 2, r = Math.min(w, h) / 2 * 0.84;
    const text = css('--text'), dim = css('--dim');
    ctx.lineWidth = 2 * dpr;
    ctx.strokeStyle = dim;
    ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.stroke();
    const pt = (deg, rr) => [cx + rr * Math.sin(deg * Math.PI / 180), cy - rr * Math.cos(deg * Math.PI / 180)];
    for (let d = 0; d < 360; d += 10) {
      const major = d % 30 === 0;
      const [x0, y0] = pt(d, r); const [x1, y1] = pt(d, r * (major ? 0.88 : 0.93));
      ctx.lineWidth = (major ? 3 : 1.5) * dpr;
      ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
    }
    ctx.fillStyle = text;
    ctx.textAlign = 'center'; ctx.textBaseline = 'middle';
    ctx.font = 'bold ' + Math.round(r * 0.14) + 'px sans-serif';
    for (const [d, l] of [[0, 'N'], [90, 'E'], [180, 'S'], [270, 'W']]) {
      const [x, y] = pt(d, r * 0.74); ctx.fillText(l, x, y);
    }
    const wind = S.snap && S.snap.groups.wind;
    const ok = wind && wind.dir_deg !== null && !wind.stale;
    if (ok) {
      // Pointer on the FROM side of the ring, pointing downwind (towards the centre),
      // leaving the centre free for the numerals.
      const D = wind.dir_deg;
      const [tx, ty] = pt(D, r * 1.0); const [hx, hy] = pt(D, r * 0.50);
      ctx.strokeStyle = css('--arrow'); ctx.fillStyle = css('--arrow');
      ctx.lineWidth = 9 * dpr; ctx.lineCap = 'round';
      ctx.beginPath(); ctx.moveTo(tx, ty); ctx.lineTo(hx, hy); ctx.stroke();
      const a = (D + 180) * Math.PI / 180, s = r * 0.20;
      const [px, py] = pt(D, r * 0.40);
      ctx.beginPath();
      ctx.moveTo(px, py);
      ctx.lineTo(hx + s * 0.45 * Math.sin(a + Math.PI / 2), hy - s * 0.45 * Math.cos(a + Math.PI / 2));
      ctx.lineTo(hx + s * 0.45 * Math.sin(a - Math.PI / 2), hy - s * 0.45 * Math.cos(a - Math.PI / 2));
      ctx.closePath(); ctx.fill();
    }
    ctx.fillStyle = ok ? text : dim;
    ctx.font = 'bold ' + Math.round(r * 0.30) + 'px sans-serif';
    ctx.fillText(ok ? fmt(wind.speed, 1) : '--', cx, cy - r * 0.04);
    ctx.fillStyle = dim;
    ctx.font = Math.round(r * 0.11) + 'px sans-serif';
    ctx.fillText('m/s  from ' + (ok ? fmtDir(wind.dir_deg) + '°' : '---'), cx, cy + r * 0.24);
  }

  const STRIPS = [
    { idx: 2, name: 'u', color: '--u', unit: 'm/s', minSpan: 2 },
    { idx: 3, name: 'v', color: '--v', unit: 'm/s', minSpan: 2 },
    { idx: 4, name: 'w', color: '--w', unit: 'm/s', minSpan: 1 },
    { idx: 5, name: 'TAS', color: '--tas', unit: 'm/s', minSpan: 5 },
  ];

  function drawTraces() {
    const { ctx, w, h, dpr } = fit(traces);
    ctx.clearRect(0, 0, w, h);
    const pts = S.points;
    const win = S.windowS || S.config.trace_window_s;
    const left = 150 * dpr, right = 70 * dpr, bottom = 18 * dpr;
    const pw = Math.max(1, w - left - right);
    const sh = (h - bottom) / STRIPS.length;
    // "now" on the stamps' clock: the newest point plus the time since its group came in, so a
    // feed that stopped visibly stops short of "now" (it ran up to it as if live before)
    const groups = (S.snap && S.snap.groups) || {};
    const age = groups.wind && groups.wind.age_s !== null && groups.wind.age_s > 0 ? groups.wind.age_s : 0;
    const tEnd = pts.length ? pts[pts.length - 1][1] + age : 0;
    const labels = [];
    const t0 = tEnd - win;
    let i0 = pts.length;
    while (i0 > 0 && pts[i0 - 1][1] >= t0) i0--;
    const dim = css('--dim'), edge = css('--edge'), text = css('--text');
    // A break in the line only for a real gap (1 Hz recordings still draw as lines).
    const gapS = Math.max(2.5, 3.5 / (S.config.history_rate_hz || 5));
    // Vertical time grid
    const step = win <= 120 ? 10 : 60;
    ctx.strokeStyle = edge; ctx.lineWidth = 1 * dpr; ctx.fillStyle = dim;
    ctx.font = Math.round(11 * dpr) + 'px sans-serif'; ctx.textAlign = 'center'; ctx.textBaseline = 'top';
    for (let k = 0; k <= win; k += step) {
      const x = left + pw * (1 - k / win);
      ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, h - bottom); ctx.stroke();
      ctx.fillText(k === 0 ? 'now' : (step === 60 ? '-' + k / 60 + ' min' : '-' + k + ' s'), x, h - bottom + 2 * dpr);
    }
    STRIPS.forEach((s, j) => {
      const y0 = j * sh, y1 = y0 + sh;
      let lo = Infinity, hi = -Infinity;
      for (let i = i0; i < pts.length; i++) {
        const v = pts[i][s.idx];
        if (v !== null) { if (v < lo) lo = v; if (v > hi) hi = v; }
      }
      const last = pts.length ? pts[pts.length - 1][s.idx] : null;
      if (lo > hi) { lo = -1; hi = 1; }
      if (hi - lo < s.minSpan) { const m = (hi + lo) / 2; lo = m - s.minSpan / 2; hi = m + s.minSpan / 2; }
      const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
      const Y = (v) => y1 - 3 * dpr - (v - lo) / (hi - lo) * (sh - 6 * dpr);
      ctx.strokeStyle = edge; ctx.beginPath(); ctx.moveTo(left, y1); ctx.lineTo(left + pw, y1); ctx.stroke();
      if (lo < 0 && hi > 0 && s.name !== 'TAS') {
        ctx.setLineDash([4 * dpr, 4 * dpr]); ctx.beginPath(); ctx.moveTo(left, Y(0)); ctx.lineTo(left + pw, Y(0)); ctx.stroke(); ctx.setLineDash([]);
      }
      const color = css(s.color);
      ctx.strokeStyle = color; ctx.lineWidth = 2 * dpr; ctx.lineJoin = 'round';
      ctx.beginPath();
      let pen = false, prevT = null;
      for (let i = i0; i < pts.length; i++) {
        const v = pts[i][s.idx], t = pts[i][1];
        if (v === null || (prevT !== null && t - prevT > gapS)) pen = false;
        if (v !== null) {
          const x = left + pw * (t - t0) / win, y = Y(v);
          if (pen) ctx.lineTo(x, y); else ctx.moveTo(x, y);
          pen = true;
        }
        prevT = t;
      }
      ctx.stroke();
      ctx.textAlign = 'left'; ctx.textBaseline = 'middle';
      ctx.fillStyle = color; ctx.font = 'bold ' + Math.round(15 * dpr) + 'px sans-serif';
      ctx.fillText(s.name, 8 * dpr, y0 + sh * 0.35);
      ctx.fillStyle = text; ctx.font = 'bold ' + Math.round(17 * dpr) + 'px sans-serif';
      // a stale group's last value is no reading: '--' (it stayed in bold as current before)
      const grp = groups[s.name === 'TAS' ? 'flow' : 'wind'];
      const label = (grp && grp.stale ? '--' : fmt(last, 1)) + ' ' + s.unit;
      labels.push(label);
      ctx.fillText(label, 8 * dpr, y0 + sh * 0.7);
      ctx.fillStyle = dim; ctx.font = Math.round(11 * dpr) + 'px sans-serif';
      ctx.fillText(hi.toFixed(1), left + pw + 6 * dpr, y0 + 9 * dpr);
      ctx.fillText(lo.toFixed(1), left + pw + 6 * dpr, y1 - 9 * dpr);
    });
    W.traceLabels = labels;
  }

  function frame() {
    if (S.dirty) {
      S.dirty = false;
      try { drawDial(); drawTraces(); } catch (e) { console.error(e); }
    }
    if (S.pendingLatencyT !== null) {
      // Sample stamp to pixels on screen (meaningful when stamps are live wall time).
      const ms = Date.now() - S.pendingLatencyT * 1000;
      S.pendingLatencyT = null;
      W.lastLatencyMs = ms;
      W.latencies.push(ms);
      if (W.latencies.length > 2000) W.latencies.splice(0, W.latencies.length - 2000);
    }
    requestAnimationFrame(frame);
  }

  // ------------------------------------------------------------ controls
  function savedWindow() {
    try { const v = parseFloat(localStorage.getItem('windcomp.window')); return isFinite(v) ? v : null; }
    catch (e) { return null; }
  }
  function markWindowButtons() {
    for (const b of document.querySelectorAll('[data-window]')) {
      b.classList.toggle('on', parseFloat(b.dataset.window) === S.windowS);
    }
  }
  for (const b of document.querySelectorAll('[data-window]')) {
    b.addEventListener('click', () => {
      S.windowS = parseFloat(b.dataset.window);
      try { localStorage.setItem('windcomp.window', String(S.windowS)); } catch (e) { /* private mode */ }
      markWindowButtons(); S.dirty = true;
    });
  }
  function toggleDim() {
    document.body.classList.toggle('dim');
    document.getElementById('dim').classList.toggle('on', document.body.classList.contains('dim'));
  }
  document.getElementById('dim').addEventListener('click', toggleDim);
  document.addEventListener('keydown', (e) => { if (e.key === 'd' || e.key === 'D') toggleDim(); });
  window.addEventListener('resize', () => { S.dirty = true; });

  setInterval(updateConn, 250);
  connect();
  requestAnimationFrame(frame);
})();
