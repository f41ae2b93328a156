"""The page ``gonio monitor`` serves: HTML, JavaScript and CSS, shipped as Python strings
(nothing fetched from elsewhere, no package data to declare). The script polls
``/api/state`` and fills the page with DOM calls (``textContent``, never HTML from data)."""

PAGE_HTML = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>gonio monitor</title>
<link rel="stylesheet" href="/monitor.css">
<script src="/monitor.js" defer></script>
</head>
<body>
<header>
  <h1>gonio monitor: <span id="campaign">…</span></h1>
  <div id="status-line">loading…</div>
</header>
<noscript><p class="error">This page needs JavaScript to update itself; the data is at /api/state.</p></noscript>
<div id="error" class="error" hidden></div>
<main id="content">
<section id="overview">
  <h2>Campaign</h2>
  <table class="kv">
    <tr><th>campaign</th><td id="v-campaign">-</td></tr>
    <tr><th>rig</th><td id="v-rig">-</td></tr>
    <tr><th>sample</th><td id="v-sample">-</td></tr>
    <tr><th>folder</th><td id="v-folder">-</td></tr>
    <tr><th>started</th><td id="v-created">-</td></tr>
    <tr><th>state</th><td id="v-state">-</td></tr>
  </table>
</section>
<section id="progress-section">
  <h2>Progress</h2>
  <progress id="bar" max="1" value="0"></progress>
  <div id="progress">-</div>
  <table class="kv">
    <tr><th>ETA</th><td id="v-eta">-</td></tr>
    <tr><th>samples per hour</th><td id="v-rate">-</td></tr>
    <tr><th>time per sample</th><td id="v-per">-</td></tr>
    <tr><th>planner's estimate</th><td id="v-estimate">-</td></tr>
  </table>
</section>
<section id="config-section">
  <h2>Current configuration</h2>
  <div id="current">-</div>
  <img id="img-arms" class="plot" alt="the two arms over the sample">
</section>
<section id="slices-section">
  <h2>BRDF slices</h2>
  <div id="values-basis">-</div>
  <img id="img-slices" class="plot" alt="slices in the plane of incidence">
</section>
<section id="fill-section">
  <h2>Matrix fill</h2>
  <div id="fill">-</div>
  <div class="legend"><span class="sw measured"></span>measured <span class="sw symmetry"></span>by symmetry
    <span class="sw missing"></span>missing <span class="sw empty"></span>outside the domain</div>
  <img id="img-fill" class="matrix" alt="matrix fill">
</section>
<section id="references-section">
  <h2>References and lamp drift</h2>
  <div id="drift">-</div>
  <img id="img-drift" class="plot" alt="lamp drift">
  <table id="references" class="rows"><thead><tr><th>#</th><th>kind</th><th>before sample</th><th>time</th>
    <th>reading</th></tr></thead><tbody></tbody></table>
</section>
<section id="readings-section">
  <h2>Last readings</h2>
  <table id="readings" class="rows"><thead><tr><th>#</th><th>kind</th><th>sample</th><th>θi</th><th>φi</th>
    <th>θo</th><th>φo</th><th>reading</th><th>time</th></tr></thead><tbody></tbody></table>
</section>
<section id="runs-section">
  <h2>Runs, faults and retries</h2>
  <div id="faults">-</div>
  <table id="runs" class="rows"><thead><tr><th>run</th><th>started</th><th>stopped</th><th>status</th>
    <th>message</th></tr></thead><tbody></tbody></table>
</section>
<section id="products-section" hidden>
  <h2>Processed products</h2>
  <div id="choice"></div>
  <table id="candidates" class="rows"><thead><tr><th>parametrization</th><th>domain</th><th>fit</th>
    <th>method</th><th>terms</th><th>relative error</th><th>error at the samples</th><th>time</th></tr></thead>
    <tbody></tbody></table>
  <div id="figures"></div>
</section>
</main>
<footer>updated <span id="updated">never</span>; times in local time (<span id="tz"></span>)</footer>
</body>
</html>
"""

PAGE_JS = r"""'use strict';
(function () {
  const params = new URLSearchParams(window.location.search);
  const token = params.get('token');
  function withToken(url) {
    if (!token) return url;
    return url + (url.indexOf('?') >= 0 ? '&' : '?') + 'token=' + encodeURIComponent(token);
  }
  const $ = (id) => document.getElementById(id);
  function set(id, text) {
    const e = $(id);
    if (e) e.textContent = (text === null || text === undefined) ? '-' : String(text);
  }
  function hms(s) {
    if (s === null || s === undefined || !isFinite(s)) return '-';
    s = Math.round(s);
    const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60), r = s % 60;
    return h + ':' + String(m).padStart(2, '0') + ':' + String(r).padStart(2, '0');
  }
  function secs(s) { return (s === null || s === undefined) ? '-' : (s < 100 ? s.toFixed(2) + ' s' : hms(s)); }
  function local(iso) {
    if (!iso) return '-';
    const d = new Date(iso);
    return isNaN(d.getTime()) ? iso : d.toLocaleString();
  }
  function num(v, digits) {
    if (v === null || v === undefined || !isFinite(v)) return '-';
    const a = Math.abs(v);
    return (a !== 0 && (a < 1e-3 || a >= 1e5)) ? v.toExponential(digits || 3) : v.toPrecision(digits || 4);
  }
  function deg(v) { return (v === null || v === undefined) ? '-' : v.toFixed(2) + '°'; }
  function pct(v) { return (v === null || v === undefined) ? '-' : (100 * v).toFixed(1) + ' %'; }
  function fillRows(tableId, rows) {
    const body = $(tableId).tBodies[0];
    while (body.firstChild) body.removeChild(body.firstChild);
    for (const cells of rows) {
      const tr = document.createElement('tr');
      for (const c of cells) { const td = document.createElement('td'); td.textContent = c; tr.appendChild(td); }
      body.appendChild(tr);
    }
  }
  function image(id, url) {
    const img = $(id);
    if (!url) { img.hidden = true; return; }
    img.hidden = false;
    const src = url.startsWith('data:') ? url : withToken(url);
    if (img.getAttribute('src') === src) return;
    img.onload = () => { img.dataset.loaded = img.naturalWidth + 'x' + img.naturalHeight; };
    img.onerror = () => { img.dataset.loaded = 'error'; };
    img.setAttribute('src', src);
  }
  function render(s) {
    set('updated', new Date().toLocaleTimeString());
    document.body.dataset.version = s.version;
    if (s.error) {
      $('error').hidden = false;
      set('error', 'Cannot show this campaign: ' + s.error);
      set('status-line', 'no readable journal in ' + (s.folder || 'the folder'));
      set('campaign', '-');
      $('content').hidden = true;
      document.body.dataset.state = 'error';
      return;
    }
    $('error').hidden = true;
    $('content').hidden = false;
    const unit = s.unit ? ' ' + s.unit : '';
    const state = s.running ? 'running' : (s.finished ? 'finished' : 'stopped');
    document.body.dataset.state = state;
    document.body.dataset.done = s.done;
    set('campaign', s.campaign);
    set('v-campaign', s.campaign);
    set('v-rig', s.rig + ' (' + s.kinematics + (s.simulated ? ', simulated' : '') + ', detector ' +
        (s.detector || '-') + ')');
    set('v-sample', s.sample);
    set('v-folder', s.folder);
    set('v-created', local(s.created_utc));
    set('v-state', state + (s.faults.length ? ' — ' + s.faults.length + ' fault(s)' : ''));
    set('status-line', state + ': ' + s.done + ' / ' + s.planned + ' samples');
    $('bar').value = s.fraction || 0;
    set('progress', s.done + ' / ' + s.planned + ' samples (' + pct(s.fraction) + ')');
    const finish = (s.eta_s && s.running) ?
        ', done about ' + new Date(Date.now() + 1000 * s.eta_s).toLocaleString() : '';
    set('v-eta', s.finished ? 'finished' : hms(s.eta_s) + ' (h:mm:ss, from the ' + s.eta_basis + ')' + finish);
    set('v-rate', (s.samples_per_h_wall ? num(s.samples_per_h_wall, 3) + ' samples/h (wall clock), ' : '') +
        (s.samples_per_h_hardware ? num(s.samples_per_h_hardware, 3) + ' samples/h (hardware time)' : '-'));
    set('v-per', secs(s.per_sample_s_hardware) + ' of hardware time per sample (references included)' +
        (s.per_sample_s_wall ? ', ' + secs(s.per_sample_s_wall) + ' wall clock' : ''));
    set('v-estimate', secs(s.per_sample_s_estimate) + ' per sample, ' + hms(s.estimate_total_s) + ' in all' +
        ((s.per_sample_s_hardware && s.per_sample_s_estimate) ?
          ' (measured / planned: ' + (s.per_sample_s_hardware / s.per_sample_s_estimate).toFixed(2) + ')' : ''));
    const c = s.current;
    set('current', c ?
        (c.kind === 'sample' ? 'sample ' + c.ordinal : c.kind + ' reference before sample ' + c.ordinal) +
        ': θi ' + deg(c.theta_i) + ', φi ' + deg(c.phi_i) + ', θo ' + deg(c.theta_o) + ', φo ' + deg(c.phi_o) +
        ' at ' + local(c.wall_utc) : 'no sample yet');
    set('values-basis', (s.values_basis || 'no samples yet') + '; ' + s.slices_count +
        ' points in the plane of incidence');
    const f = s.fill;
    set('fill', f ? f.n + ' × ' + f.n + ' cells: ' + pct(f.measured) + ' measured, ' + pct(f.symmetry) +
        ' by symmetry, ' + pct(f.missing) + ' missing, ' + pct(f.empty) + ' outside the domain' : 'no matrix yet');
    const rc = s.reference_counts;
    set('drift', rc.dark + ' darks, ' + rc.white + ' whites, ' + rc.drift +
        ' drift readings; lamp drift since the first: ' +
        (s.drift_percent === null ? '-' : s.drift_percent.toFixed(3) + ' %'));
    for (const [name, id] of [['arms.svg', 'img-arms'], ['slices.svg', 'img-slices'], ['fill.png', 'img-fill'],
                              ['drift.svg', 'img-drift']]) image(id, s.images[name]);
    fillRows('references', s.references.map((r) => [r.seq, r.kind, r.ordinal, local(r.wall_utc), num(r.mean) + unit +
        (r.std ? ' ± ' + num(r.std, 2) : '')]));
    fillRows('readings', s.last_readings.map((r) => [r.seq, r.kind, r.kind === 'sample' ? r.ordinal : '',
        deg(r.theta_i), deg(r.phi_i), deg(r.theta_o), deg(r.phi_o),
        num(r.mean) + unit + (r.std ? ' ± ' + num(r.std, 2) : '') + ' (' + r.n + ')', local(r.wall_utc)]));
    fillRows('runs', s.runs.map((r) => [r.run_id, local(r.started_utc), r.stopped_utc ? local(r.stopped_utc) : '-',
        r.status, r.message || '']));
    const retried = s.retries || [];
    set('faults', (s.faults.length ? s.faults.length + ' run(s) stopped on a fault' : 'no fault') + '; ' +
        (retried.length ? retried.length + ' step(s) succeeded after a retry, the last: ' +
          retried.map((r) => r.kind + ' ' + r.ordinal + ' (' + r.failed.join('; ') + ')').slice(-3).join(', ')
          : 'no retries'));
    const p = s.products;
    $('products-section').hidden = !p;
    if (p) {
      const fz = p.factorization || {};
      set('choice', fz.why || ('representation: ' + (fz.parametrization || '-')));
      fillRows('candidates', p.candidates.map((r) => [r.parametrization, r.domain, r.fit, r.method, r.terms,
        num(r.relative_error, 3), num(r.sample_error, 3), secs(r.seconds)]));
      const box = $('figures');
      const want = p.figures.join('|');
      if (box.dataset.names !== want) {
        box.dataset.names = want;
        while (box.firstChild) box.removeChild(box.firstChild);
        for (const name of p.figures) {
          const fig = document.createElement('figure');
          const img = document.createElement('img');
          img.className = 'figure';
          img.alt = name;
          img.onload = () => { img.dataset.loaded = img.naturalWidth + 'x' + img.naturalHeight; };
          img.src = withToken('/files/products/figures/' + encodeURIComponent(name));
          const cap = document.createElement('figcaption');
          cap.textContent = name;
          fig.appendChild(img); fig.appendChild(cap); box.appendChild(fig);
        }
      }
    }
  }
  let delay = 2000;
  async function poll() {
    try {
      const r = await fetch(withToken('/api/state'), {cache: 'no-store', credentials: 'same-origin'});
      if (!r.ok) throw new Error('HTTP ' + r.status);
      const s = await r.json();
      delay = 1000 * (s.poll_s || 2);
      render(s);
    } catch (e) {
      $('error').hidden = false;
      set('error', 'The monitor does not answer (' + e.message + '); retrying.');
    }
    window.setTimeout(poll, delay);
  }
  set('tz', Intl.DateTimeFormat().resolvedOptions().timeZone || 'local');
  poll();
})();
"""

PAGE_CSS = """
body { font-family: system-ui, sans-serif; margin: 1em 2em; color: #222; background: #fafafa; }
header h1 { font-size: 1.4em; margin: 0.2em 0; }
#status-line { color: #555; }
main { display: grid; grid-template-columns: repeat(auto-fill, minmax(580px, 1fr)); gap: 1em; }
section { background: white; border: 1px solid #ddd; border-radius: 6px; padding: 0.5em 1em; }
section h2 { font-size: 1.1em; margin: 0.3em 0; }
table.kv th { text-align: left; font-weight: normal; color: #666; padding-right: 1em; }
table.rows { border-collapse: collapse; font-size: 0.85em; width: 100%; }
table.rows th, table.rows td {
  border-bottom: 1px solid #eee; padding: 2px 6px; text-align: right; white-space: nowrap;
}
section { overflow-x: auto; }
#readings-section { grid-column: 1 / -1; }
progress { width: 100%; height: 1.2em; }
img.plot { max-width: 100%; display: block; margin: 0.4em 0; }
img.matrix { width: 384px; max-width: 100%; image-rendering: pixelated; border: 1px solid #ccc; }
img.figure { max-width: 100%; }
.error { background: #fee; border: 1px solid #d33; color: #900; padding: 0.6em 1em; border-radius: 6px; }
.legend { font-size: 0.85em; color: #555; }
.sw { display: inline-block; width: 0.9em; height: 0.9em; margin: 0 0.2em 0 0.6em; vertical-align: middle; }
.sw.measured { background: rgb(31,119,180); } .sw.symmetry { background: rgb(140,200,240); }
.sw.missing { background: rgb(214,39,40); } .sw.empty { background: rgb(235,235,235); }
footer { margin-top: 1em; color: #777; font-size: 0.85em; }
svg text { font-family: sans-serif; }
"""
