// The Sieve dashboard: evaluation jobs (submit a grid, live progress, the papers' tables, the
// Pareto front, episode videos, CSV), a try-it panel for /v1/act, training curves and the
// model card. Plain DOM, no build step; every server error is shown to the user.
'use strict';
(function () {
  const { lineChart, paretoPlot, paretoCompare, extent } = window.SievePlots;
  const KEY_STORE = 'sieve.apiKey';
  const state = { tasks: null, model: null, modelError: null, timer: null, route: '', objectUrls: [] };

  // ---------- DOM helpers ----------
  // h('tag', {attr: v, onclick: fn, class: 'x'}, child, 'text', [children]) builds an element;
  // text is always set as text, never parsed as HTML.
  function h(tag, attrs, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v === undefined || v === null || v === false) continue;
      if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
      else if (k === 'class') e.className = v;
      else if (k === 'text') e.textContent = v;
      else if (k in e && typeof v !== 'string') e[k] = v;
      else e.setAttribute(k, v === true ? '' : String(v));
    }
    for (const kid of kids.flat(Infinity)) {
      if (kid === null || kid === undefined || kid === false) continue;
      e.appendChild(kid instanceof Node ? kid : document.createTextNode(String(kid)));
    }
    return e;
  }
  const $ = (sel, root) => (root || document).querySelector(sel);
  const pct = (v) => (isFinite(v) ? (100 * v).toFixed(1) + '%' : '—');
  const num = (v, d = 2) => (typeof v === 'number' && isFinite(v) ? v.toFixed(d) : '—');
  const when = (iso) => (iso ? new Date(iso).toLocaleString() : '—');

  // ---------- errors ----------
  function showError(err, where) {
    const box = $('#errors');
    const text = (where ? where + ' — ' : '') +
      (err instanceof ApiError ? `${err.status} ${err.type}: ${err.message}` : String(err && err.message || err));
    // A poll that keeps failing shows its error once, with a count.
    const same = [...box.children].find((c) => c.dataset.text === text);
    if (same) { same.dataset.count = String(Number(same.dataset.count) + 1); same.querySelector('.count').textContent = ` (×${same.dataset.count})`; return; }
    const item = h('div', { class: 'error', 'data-text': text, 'data-count': '1' },
      h('span', { class: 'msg' }, text, h('span', { class: 'count' })),
      h('button', { type: 'button', onclick: () => item.remove(), 'aria-label': 'Dismiss this error' }, 'Dismiss'));
    box.appendChild(item);
    while (box.children.length > 5) box.firstChild.remove();
  }
  function clearErrors() { $('#errors').replaceChildren(); }

  class ApiError extends Error {
    constructor(status, type, message) { super(message); this.status = status; this.type = type; }
  }

  // ---------- API ----------
  function apiKey() { return localStorage.getItem(KEY_STORE) || ''; }
  function authHeaders() { const k = apiKey(); return k ? { Authorization: 'Bearer ' + k } : {}; }

  async function raise(res) {
    let type = 'http_error', message = res.statusText || 'request failed';
    const text = await res.text().catch(() => '');
    try {
      const j = JSON.parse(text);
      if (j && j.error) { type = j.error.type || type; message = j.error.message || message; }
    } catch (_) { if (text) message = text.slice(0, 300); }
    throw new ApiError(res.status, type, message);
  }
  async function request(method, path, body) {
    const opts = { method, headers: authHeaders() };
    if (body !== undefined) { opts.headers['Content-Type'] = 'application/json'; opts.body = JSON.stringify(body); }
    let res;
    try { res = await fetch(path, opts); } catch (e) { throw new ApiError(0, 'network', `${method} ${path}: server unreachable (${e.message})`); }
    if (!res.ok) await raise(res);
    return res;
  }
  const api = {
    get: async (p) => (await request('GET', p)).json(),
    post: async (p, b) => (await request('POST', p, b)).json(),
    del: async (p) => (await request('DELETE', p)).json(),
    blob: async (method, p, b) => { const r = await request(method, p, b); return { blob: await r.blob(), headers: r.headers }; },
  };
  // A URL that an <a>/<video> can use: the route itself without a key; with a key (headers
  // cannot be attached to a plain link) the body fetched with the key as an object URL.
  async function authedUrl(path) {
    if (!apiKey()) return path;
    const { blob } = await api.blob('GET', path);
    const u = URL.createObjectURL(blob);
    state.objectUrls.push(u);
    return u;
  }

  // ---------- shared data ----------
  async function loadModel() {
    try {
      state.model = await api.get('/v1/model');
      state.modelError = null;
      const m = state.model;
      $('#model-line').textContent = `${m.name} ${m.version} · ${m.trained ? 'trained' : 'untrained'} · ${m.tokens.total} visual tokens`;
    } catch (e) {
      state.model = null;
      state.modelError = e;
      $('#model-line').textContent = e.status === 401 ? 'Model card: an API key is needed (enter it on the right).' : 'Model card unavailable: ' + e.message;
    }
  }
  async function loadTasks() {
    if (state.tasks) return state.tasks;
    state.tasks = await api.get('/v1/tasks');
    return state.tasks;
  }
  function suiteOf(task) {
    const t = state.tasks && state.tasks.tasks.find((x) => x.name === task);
    return t ? t.suite : '';
  }

  // ---------- results normalisation ----------
  // Cells and fronts in the shape of `sieve eval --json`; weights and returns may come as
  // arrays or as {efficiency, safety} objects.
  const pair = (v) => (Array.isArray(v) ? v : v ? [v.efficiency, v.safety] : [NaN, NaN]);
  function cellsOf(results) {
    return (results && results.cells || []).map((c) => {
      const p = c.preference || {};
      const w = pair(p.w || p.weights);
      return { ...c, pref: p.label || w.join(','), w, ret: pair(c.returns) };
    });
  }
  function frontsOf(results) {
    return (results && results.fronts || []).map((f) => {
      const objPts = f.points && f.points.length && !Array.isArray(f.points[0]);
      return {
        ...f,
        pts: objPts ? f.points.map((p) => [p.efficiency, p.safety]) : (f.points || []),
        labels: objPts ? f.points.map((p) => p.preference) : (f.labels || []),
        ref: f.reference || (results && results.hypervolume_reference) || null,
      };
    });
  }
  // 95% Wilson score interval of s successes in n.
  function wilson(s, n) {
    if (!n) return [0, 1];
    const z = 1.959963984540054, p = s / n, d = 1 + (z * z) / n;
    const c = (p + (z * z) / (2 * n)) / d, r = (z * Math.sqrt((p * (1 - p)) / n + (z * z) / (4 * n * n))) / d;
    return [Math.max(0, c - r), Math.min(1, c + r)];
  }
  const colKey = (c) => `${c.perturbation} @ ${c.keep_ratio}`;
  function uniq(list) { return [...new Set(list)]; }
  // Markdown-style `code` spans of a manifest's text as <code> elements, the rest as text.
  function withCode(text) { return String(text).split('`').map((part, i) => (i % 2 ? h('code', {}, part) : part)); }
  // An object URL for a download, replacing (and revoking) the one made before under `key`.
  const downloads = {};
  function downloadUrl(key, text, type) {
    if (downloads[key]) URL.revokeObjectURL(downloads[key]);
    downloads[key] = URL.createObjectURL(new Blob([text], { type }));
    return downloads[key];
  }
  function plural(n, word) { return `${n} ${word}${n === 1 ? '' : 's'}`; }

  // ---------- views ----------
  const main = () => $('#main');
  // Views render after awaiting the server; one whose route is no longer current (the user
  // moved on meanwhile) must not overwrite the view that replaced it.
  function setView(token, title, ...content) {
    if (token !== state.route) return;
    main().replaceChildren(h('h2', {}, title), ...content.flat().filter((c) => c !== null && c !== undefined && c !== false));
    document.title = `${title} · Sieve`;
  }
  function stopPolling() { if (state.timer) clearTimeout(state.timer); state.timer = null; }
  // Wide tables scroll inside their own box; a box whose content is wider than it gets the
  // class "overflows", which shows a cue (app.css). Checked after every change and resize.
  function markOverflow() {
    for (const b of document.querySelectorAll('.table-wrap, .episodes-wrap'))
      b.classList.toggle('overflows', b.scrollWidth > b.clientWidth + 1);
  }
  let overflowQueued = false;
  function queueOverflowCheck() {
    if (overflowQueued) return;
    overflowQueued = true;
    requestAnimationFrame(() => { overflowQueued = false; markOverflow(); });
  }
  // A table in a box that scrolls sideways (with the cue) instead of widening the page.
  function wide(table) { return h('div', { class: 'table-wrap' }, table); }
  // Re-runs fn every ms while the view of `token` is current and fn answers true.
  function poll(token, fn, ms, what) {
    if (token !== state.route) return;
    stopPolling();
    const route = token;
    const tick = async () => {
      if (state.route !== route) return;
      const again = await fn().catch((e) => { showError(e, what); return true; });
      if (again && state.route === route) state.timer = setTimeout(tick, ms);
    };
    state.timer = setTimeout(tick, ms);
  }

  // ===== Evaluations: list and submit form =====
  async function viewJobs() {
    const tok = state.route;
    const listBox = h('div', { id: 'job-list' }, 'Loading…');
    const formBox = h('div', {}, 'Loading tasks…');
    setView(tok, 'Evaluations',
      h('section', { class: 'card', 'aria-labelledby': 'form-title' }, h('h3', { id: 'form-title' }, 'New evaluation grid'), formBox),
      h('section', { class: 'card', 'aria-labelledby': 'list-title' }, h('h3', { id: 'list-title' }, 'Jobs'), listBox));
    loadTasks().then(() => formBox.replaceChildren(gridForm()))
      .catch((e) => { formBox.replaceChildren(h('p', { class: 'inline-error' }, 'Cannot load the task list: ' + e.message)); showError(e, 'GET /v1/tasks'); });
    let last = '';
    const refresh = async () => {
      const j = await api.get('/v1/evaluations');
      const key = JSON.stringify(j);  // re-rendered only on a change, so keyboard focus stays put
      if (key !== last) { last = key; listBox.replaceChildren(jobTable(j.evaluations || [], refresh)); }
      return true;
    };
    await refresh().catch((e) => { listBox.replaceChildren(h('p', { class: 'inline-error' }, e.message)); showError(e, 'GET /v1/evaluations'); });
    poll(tok, refresh, 2000, 'GET /v1/evaluations');
  }

  function statusBadge(s, id) { return h('span', { class: 'status ' + s, id }, s); }
  function progressCell(job) {
    const p = job.progress || { done: 0, total: 0 };
    const s = Math.round(p.eta_s);
    const eta = typeof p.eta_s === 'number' && job.status === 'running' ? ` · ETA ${s >= 90 ? `${Math.floor(s / 60)} min ${s % 60} s` : `${s} s`}` : '';
    return [h('progress', { max: Math.max(1, p.total), value: p.done, 'aria-label': `${p.done} of ${p.total} episodes` }),
            ` ${p.done}/${p.total}${eta}`];
  }
  async function cancelJob(id, after) {
    try { await api.del(`/v1/evaluations/${encodeURIComponent(id)}`); } catch (e) { showError(e, `cancel ${id}`); }
    if (after) await after().catch((e) => showError(e));
  }
  function jobTable(jobs, refresh) {
    if (!jobs.length) return h('p', { class: 'muted' }, 'No evaluation jobs yet. Submit a grid above.');
    return h('div', { class: 'table-wrap' }, h('table', { class: 'jobs' },
      h('thead', {}, h('tr', {}, ['job', 'status', 'progress', 'policy', 'grid', 'created', ''].map((t) => h('th', { scope: 'col' }, t)))),
      h('tbody', {}, jobs.map((j) => {
        const g = j.grid || {};
        const live = j.status === 'queued' || j.status === 'running';
        return h('tr', { 'data-job': j.id },
          h('td', {}, h('a', { href: `#/jobs/${encodeURIComponent(j.id)}` }, j.name || j.id), h('span', { class: 'cell-sub mono' }, j.id)),
          h('td', {}, statusBadge(j.status), j.error ? h('span', { class: 'cell-sub' }, j.error) : null),
          h('td', {}, progressCell(j)),
          h('td', { class: 'job-policy' }, policyLabel(j)),
          h('td', {}, h('span', { class: 'hint' }, gridSummary(g))),
          h('td', {}, when(j.created)),
          h('td', {}, live ? h('button', { type: 'button', class: 'danger', onclick: () => cancelJob(j.id, refresh) }, 'Cancel') : null));
      }))));
  }
  // Which policy a job evaluates: this server's model, or a remote one (URL and protocol).
  function policyLabel(job) {
    const p = job.policy || { kind: 'local' };
    if (p.kind !== 'remote') return h('span', { class: 'hint' }, "this server's model");
    return h('span', {}, h('span', { class: 'mono' }, p.url), h('span', { class: 'cell-sub' }, `remote, ${p.protocol} protocol`));
  }
  function gridSummary(g) {
    const n = (a) => (Array.isArray(a) ? a.length : 0);
    return `${n(g.tasks)} tasks × ${n(g.perturbations)} perturbations × ${n(g.keep_ratios)} keep ratios × ${n(g.preferences)} preferences × ${g.episodes ?? '?'} episodes`;
  }

  const PREF_WORDS = ['rapidly', 'swiftly', 'balanced', 'carefully', 'precisely'];
  function splitList(s) { return s.split(/[\s,;]+/).map((x) => x.trim()).filter(Boolean); }

  function gridForm() {
    const T = state.tasks;
    const suites = Object.keys(T.suites || {});
    const words = state.model ? state.model.preference_words.map((p) => p.word) : PREF_WORDS;
    const err = h('p', { class: 'inline-error', role: 'alert' });
    const summary = h('span', { class: 'muted', 'aria-live': 'polite' });
    const taskChecks = suites.map((s) => h('div', {},
      h('span', { class: 'hint' }, s + ': '),
      h('span', { class: 'checks' }, (T.suites[s] || []).map((t) =>
        h('label', {}, h('input', { type: 'checkbox', name: 'task', value: t }), t)))));
    const suiteSel = h('select', { id: 'f-suite', name: 'suite' },
      h('option', { value: '' }, 'the tasks ticked below'),
      [...suites, 'all'].map((s) => h('option', { value: s }, `suite ${s}`)));
    const pertRows = (T.perturbations || []).map((k) => h('span', { class: 'pert-row' },
      h('label', {}, h('input', { type: 'checkbox', name: 'pert', value: k }), k),
      h('label', { class: 'hint' }, 'severity ', h('input', { type: 'text', name: 'sev-' + k, value: '3', 'aria-label': `${k} severities (1-5, comma separated)` }))));
    const form = h('form', { id: 'grid-form', novalidate: true },
      h('fieldset', {}, h('legend', {}, 'Tasks'),
        h('label', { class: 'field' }, 'Run', suiteSel), taskChecks),
      h('fieldset', {}, h('legend', {}, 'Perturbations'),
        h('div', { class: 'checks' }, h('label', {}, h('input', { type: 'checkbox', name: 'pert', value: 'none', checked: true }), 'none'), pertRows),
        h('label', { class: 'field' }, 'combined (optional, comma separated)',
          h('input', { type: 'text', id: 'f-combined', placeholder: 'light:3+layout:1' }))),
      h('fieldset', {}, h('legend', {}, 'Preferences'),
        h('div', { class: 'checks' }, words.map((w) =>
          h('label', {}, h('input', { type: 'checkbox', name: 'pref', value: w, checked: w === 'balanced' }), w))),
        h('label', { class: 'field' }, 'weights (efficiency,safety pairs separated by ";")',
          h('input', { type: 'text', id: 'f-weights', placeholder: '0.2,0.8; 0.6,0.4' }))),
      h('fieldset', {}, h('legend', {}, 'Policy'),
        h('p', { class: 'hint' }, "Leave the URL empty to evaluate this server's model. A remote policy server must be on a host the server allows (--allow-policy-host)."),
        h('div', { class: 'form-grid' },
          h('label', {}, 'remote policy URL (optional)', h('input', { type: 'url', id: 'f-policy-url', placeholder: 'http://policy-box:8000' })),
          h('label', {}, 'its protocol', h('select', { id: 'f-policy-protocol' },
            h('option', { value: 'sieve' }, 'Sieve (POST /v1/act)'), h('option', { value: 'openvla' }, 'OpenVLA (POST /act, json-numpy)'))),
          h('label', {}, 'header sent with each call (optional)', h('input', { type: 'text', id: 'f-policy-header', placeholder: 'Authorization: Bearer …', autocomplete: 'off' })))),
      h('div', { class: 'form-grid' },
        h('label', {}, 'keep ratios', h('input', { type: 'text', id: 'f-keep', value: '0.5', 'aria-describedby': 'keep-hint' }),
          h('span', { class: 'hint', id: 'keep-hint' }, 'e.g. 0.25, 0.5, 1')),
        h('label', {}, 'episodes per cell', h('input', { type: 'number', id: 'f-episodes', value: '5', min: '1', max: '200' })),
        h('label', {}, 'seed', h('input', { type: 'number', id: 'f-seed', value: '1000000', min: '0' })),
        h('label', {}, 'videos: first episodes of each cell', h('input', { type: 'number', id: 'f-videos', value: '0', min: '0' })),
        h('div', { class: 'field' }, h('span', {}, 'videos of failures'),
          h('label', { class: 'inline' }, h('input', { type: 'checkbox', id: 'f-video-failures' }), ' also record every failed episode')),
        h('label', {}, 'name (optional)', h('input', { type: 'text', id: 'f-name' })),
        h('div', { class: 'field' }, h('span', {}, 'video overlay'),
          h('label', { class: 'inline' }, h('input', { type: 'checkbox', id: 'f-overlay' }), ' outline the kept tokens'))),
      h('div', { class: 'actions-row' }, h('button', { type: 'submit', class: 'primary', id: 'f-submit' }, 'Submit grid'), summary),
      err);

    const readGrid = () => {
      const body = {};
      const name = $('#f-name', form).value.trim();
      if (name) body.name = name;
      const suite = suiteSel.value;
      if (suite) body.suite = suite;
      else {
        body.tasks = [...form.querySelectorAll('input[name=task]:checked')].map((c) => c.value);
        if (!body.tasks.length) throw new Error('Tick at least one task or choose a suite.');
      }
      const perts = [];
      for (const c of form.querySelectorAll('input[name=pert]:checked')) {
        if (c.value === 'none') { perts.push('none'); continue; }
        const sev = splitList(form.querySelector(`input[name="sev-${c.value}"]`).value);
        if (!sev.length) throw new Error(`Give a severity for ${c.value}.`);
        for (const s of sev) perts.push(`${c.value}:${s}`);
      }
      perts.push(...$('#f-combined', form).value.split(',').map((s) => s.trim()).filter(Boolean));
      if (!perts.length) throw new Error('Choose at least one perturbation (or none).');
      body.perturbations = perts;
      const keeps = splitList($('#f-keep', form).value).map(Number);
      if (!keeps.length || keeps.some((k) => !(k > 0 && k <= 1))) throw new Error('Keep ratios must be numbers in (0, 1].');
      body.keep_ratios = keeps;
      const prefs = [...form.querySelectorAll('input[name=pref]:checked')].map((c) => c.value);
      for (const part of $('#f-weights', form).value.split(';').map((s) => s.trim()).filter(Boolean)) {
        const w = part.split(/[\s,]+/).map(Number);
        if (w.length !== 2 || w.some((x) => !(x >= 0))) throw new Error(`"${part}" is not a weight pair such as 0.3,0.7.`);
        prefs.push(w);
      }
      if (!prefs.length) throw new Error('Choose at least one preference.');
      body.preferences = prefs;
      body.episodes = Number($('#f-episodes', form).value);
      body.seed = Number($('#f-seed', form).value);
      const first = Number($('#f-videos', form).value);
      body.videos = $('#f-video-failures', form).checked ? { first, failures: true } : first;
      body.overlay = $('#f-overlay', form).checked;
      const url = $('#f-policy-url', form).value.trim();
      if (url) {
        body.policy = { url, protocol: $('#f-policy-protocol', form).value };
        const header = $('#f-policy-header', form).value.trim();
        if (header) {
          const colon = header.indexOf(':');
          if (colon < 1) throw new Error('Write the header as "Name: value".');
          body.policy.headers = { [header.slice(0, colon).trim()]: header.slice(colon + 1).trim() };
        }
      }
      return body;
    };
    const updateSummary = () => {
      try {
        const g = readGrid();
        const nt = g.tasks ? g.tasks.length : g.suite === 'all' ? T.tasks.length : (T.suites[g.suite] || []).length;
        const cells = nt * g.perturbations.length * g.keep_ratios.length * g.preferences.length;
        summary.textContent = `${cells} cells × ${g.episodes} episodes = ${cells * g.episodes} episodes`;
      } catch (_) { summary.textContent = ''; }
    };
    const syncTasks = () => {
      for (const c of form.querySelectorAll('input[name=task]')) c.disabled = !!suiteSel.value;
    };
    suiteSel.addEventListener('change', syncTasks);
    form.addEventListener('input', updateSummary);
    form.addEventListener('change', updateSummary);
    form.addEventListener('submit', async (ev) => {
      ev.preventDefault();
      err.textContent = '';
      let body;
      try { body = readGrid(); } catch (e) { err.textContent = e.message; return; }
      const btn = $('#f-submit', form);
      btn.disabled = true;
      try {
        const job = await api.post('/v1/evaluations', body);
        location.hash = `#/jobs/${encodeURIComponent(job.id)}`;
      } catch (e) {
        err.textContent = e instanceof ApiError ? `${e.status} ${e.type}: ${e.message}` : e.message;
        showError(e, 'POST /v1/evaluations');
      } finally { btn.disabled = false; }
    });
    updateSummary();
    return form;
  }

  // ===== One job =====
  async function viewJob(id) {
    const tok = state.route;
    const head = h('div', {}, 'Loading…');
    const tables = h('div');
    const front = h('div');
    const episodes = h('div', {}, h('p', { class: 'muted' }, 'Episodes appear when the job has finished episodes.'));
    const compare = h('div', {}, h('p', { class: 'muted' }, 'Fronts appear when the job has finished episodes.'));
    setView(tok, 'Evaluation ' + id,
      h('p', {}, h('a', { href: '#/jobs' }, '← all evaluations')),
      h('section', { class: 'card' }, head),
      h('section', { class: 'card', 'aria-labelledby': 't1' }, h('h3', { id: 't1' }, 'Success rates'), tables),
      h('section', { class: 'card', 'aria-labelledby': 't3' }, h('h3', { id: 't3' }, 'Pareto front'), front),
      h('section', { class: 'card', 'aria-labelledby': 't5' }, h('h3', { id: 't5' }, 'Compare fronts'), compare),
      h('section', { class: 'card', 'aria-labelledby': 't4' }, h('h3', { id: 't4' }, 'Episodes'), episodes));
    const path = `/v1/evaluations/${encodeURIComponent(id)}`;
    let lastDone = -1, frontChoice = null, episodesShown = -1, lastHead = '', compareTask = null;
    const refresh = async () => {
      const job = await api.get(path);
      const live = job.status === 'queued' || job.status === 'running';
      const headKey = JSON.stringify({ ...job, results: undefined });
      if (headKey !== lastHead) {
        lastHead = headKey;
        head.replaceChildren(jobHeader(job, path, refresh));
        if (state.route === tok) document.title = `${job.name || job.id} · Sieve`;
      }
      const done = job.progress ? job.progress.done : 0;
      if (done !== lastDone || !live) {
        lastDone = done;
        tables.replaceChildren(...resultTables(job));
        const choose = (c) => { frontChoice = c; front.replaceChildren(frontView(job, c, choose)); };
        front.replaceChildren(frontView(job, frontChoice, choose));
      }
      // The episode list follows the progress: fetched again whenever more episodes finished.
      if (episodesShown !== done && (done > 0 || !live)) {
        episodesShown = done;
        let eps = null;
        try { eps = (await api.get(path + '/episodes')).episodes || []; } catch (e) {
          showError(e, 'GET ' + path + '/episodes');
          episodes.replaceChildren(h('p', { class: 'inline-error' }, 'Cannot load episodes: ' + e.message));
        }
        if (eps) {
          episodes.replaceChildren(episodeList(path, job, eps));
          const chooseTask = (t) => { compareTask = t; compare.replaceChildren(compareView(job, eps, t, chooseTask)); };
          compare.replaceChildren(compareView(job, eps, compareTask, chooseTask));
        }
      }
      return live;
    };
    try { if (await refresh()) poll(tok, refresh, 1500, 'GET ' + path); } catch (e) {
      head.replaceChildren(h('p', { class: 'inline-error' }, e.message));
      showError(e, 'GET ' + path);
    }
  }

  function jobHeader(job, path, refresh) {
    const g = job.grid || {};
    const live = job.status === 'queued' || job.status === 'running';
    const csv = h('a', { href: path + '/results.csv', download: `${job.id}.csv`, id: 'csv-link' }, 'Download results (CSV)');
    const jsonUrl = downloadUrl('job-json', JSON.stringify(job, null, 2) + '\n', 'application/json');
    const jsonLink = h('a', { href: jsonUrl, download: `${job.id}.json`, id: 'json-link' }, 'the job with its results (JSON)');
    csv.addEventListener('click', async (ev) => {
      if (!apiKey()) return;  // a plain link works without a key
      ev.preventDefault();
      try { const u = await authedUrl(path + '/results.csv'); const a = h('a', { href: u, download: `${job.id}.csv` }); a.click(); }
      catch (e) { showError(e, 'CSV download'); }
    });
    const prefs = (g.preferences || []).map((p) => (typeof p === 'string' ? p : `${p.label} (${pair(p.w || p.weights).map((x) => num(x)).join(', ')})`));
    return h('div', {},
      h('p', {}, h('strong', {}, job.name || job.id), ' ', statusBadge(job.status, 'job-status'), ' ', progressCell(job), ' ',
        live ? h('button', { type: 'button', class: 'danger', id: 'cancel-job', onclick: () => cancelJob(job.id, refresh) }, 'Cancel job') : null),
      job.error ? h('p', { class: 'inline-error' }, 'Error: ' + job.error) : null,
      h('dl', { class: 'kv' },
        h('dt', {}, 'policy'), h('dd', { id: 'job-policy' }, policyLabel(job)),
        h('dt', {}, 'tasks'), h('dd', {}, (g.tasks || []).join(', ')),
        h('dt', {}, 'perturbations'), h('dd', {}, (g.perturbations || []).join(', ')),
        h('dt', {}, 'keep ratios'), h('dd', {}, (g.keep_ratios || []).join(', ')),
        h('dt', {}, 'preferences'), h('dd', {}, prefs.join('; ')),
        h('dt', {}, 'episodes per cell'), h('dd', {}, `${g.episodes ?? '—'} (seeds ${g.seed ?? '?'}…), videos of the first ${g.videos ?? 0} per cell${g.video_failures ? ' and of every failure' : ''}${g.overlay ? ', with the overlay' : ''}`),
        h('dt', {}, 'created / started / finished'), h('dd', {}, `${when(job.created)} / ${when(job.started)} / ${when(job.finished)}`)),
      job.results && job.results.policy_errors
        ? h('p', { class: 'inline-error', id: 'policy-errors' }, `${job.results.policy_errors} episode(s) ended with a policy error: the remote's call failed after its retries. They are not counted in the tables below; the episode list says why.`)
        : null,
      h('p', {}, csv, ' · ', jsonLink));
  }

  function successCell(s, n, ci) {
    if (!n) return h('td', { class: 'num' }, '—');
    const [lo, hi] = ci || wilson(s, n);
    return h('td', { class: 'num', 'data-n': n, 'data-s': s },
      h('span', { class: 'cell-main' }, pct(s / n)),
      h('span', { class: 'cell-sub' }, `[${(100 * lo).toFixed(0)}, ${(100 * hi).toFixed(0)}]`),
      h('span', { class: 'cell-sub' }, `${s}/${n}`));
  }

  // PARL-VLA Table 1: rows = tasks then suite averages, columns = perturbation × keep ratio,
  // each cell summed over preferences. MO-VLA Table 1 per (perturbation, keep): rows = tasks,
  // per preference success and mean returns, then the front's hypervolume and expected utility.
  function resultTables(job) {
    const cells = cellsOf(job.results);
    if (!cells.length) return [h('p', { class: 'muted' }, job.status === 'queued' ? 'Queued: no results yet.' : 'No finished episodes yet.')];
    const cols = uniq(cells.map(colKey));
    const colInfo = cols.map((k) => cells.find((c) => colKey(c) === k));
    const tasks = uniq(cells.map((c) => c.task));
    const agg = (pred) => cells.filter(pred).reduce((a, c) => [a[0] + c.successes, a[1] + c.episodes], [0, 0]);
    const groupCi = (pred) => { const g = cells.filter(pred); return g.length === 1 && g[0].ci95 ? g[0].ci95 : null; };
    const suites = uniq(tasks.map(suiteOf));
    const avgRows = suites.length > 1
      ? [...suites.map((s) => ({ label: `${s || 'other'} average`, pred: (c) => suiteOf(c.task) === s })), { label: 'all tasks average', pred: () => true }]
      : [{ label: `${suites[0] ? suites[0] + ' ' : ''}average`, pred: () => true }];
    const t1 = h('table', { id: 'table-success' },
      h('caption', {}, 'Success by perturbation and keep ratio ρ'),
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'task'),
        colInfo.map((c) => h('th', { scope: 'col', class: 'num', 'data-col': colKey(c) }, c.perturbation, h('span', { class: 'cell-sub' }, `ρ = ${c.keep_ratio}`))))),
      h('tbody', {},
        tasks.map((t) => h('tr', { 'data-task': t }, h('th', { scope: 'row' }, t),
          cols.map((k) => { const p = (c) => c.task === t && colKey(c) === k; const [s, n] = agg(p); return successCell(s, n, groupCi(p)); }))),
        avgRows.map((r) => h('tr', { class: 'avg', 'data-average': r.label }, h('th', { scope: 'row' }, r.label),
          cols.map((k) => { const [s, n] = agg((c) => r.pred(c) && colKey(c) === k); return successCell(s, n); })))));

    const fronts = frontsOf(job.results);
    const prefs = uniq(cells.map((c) => c.pref));
    const t2s = cols.map((k) => {
      const ci = cells.find((c) => colKey(c) === k);
      return h('div', { class: 'table-wrap' }, h('table', { class: 'table-prefs' },
        h('caption', {}, `perturbation ${ci.perturbation}, ρ = ${ci.keep_ratio}`),
        h('thead', {},
          h('tr', {}, h('th', { scope: 'col', rowspan: 2 }, 'task'),
            prefs.map((p) => h('th', { scope: 'colgroup', colspan: 3 }, p)),
            h('th', { scope: 'col', rowspan: 2, class: 'num' }, 'HV'), h('th', { scope: 'col', rowspan: 2, class: 'num' }, 'EU')),
          h('tr', {}, prefs.map(() => ['succ.', 'R_eff', 'R_safe'].map((t) => h('th', { scope: 'col', class: 'num' }, t))))),
        h('tbody', {}, tasks.map((t) => {
          const f = fronts.find((x) => x.task === t && colKey(x) === k);
          return h('tr', {}, h('th', { scope: 'row' }, t),
            prefs.map((p) => {
              const c = cells.find((x) => x.task === t && colKey(x) === k && x.pref === p);
              if (!c || !c.episodes) return [h('td', { class: 'num' }, '—'), h('td', { class: 'num' }, '—'), h('td', { class: 'num' }, '—')];
              return [h('td', { class: 'num' }, pct(c.success_rate), h('span', { class: 'cell-sub' }, `${c.successes}/${c.episodes}`)),
                      h('td', { class: 'num' }, num(c.ret[0])), h('td', { class: 'num' }, num(c.ret[1]))];
            }),
            h('td', { class: 'num' }, f && f.pts.length ? num(f.hypervolume, 1) : '—'), h('td', { class: 'num' }, f && f.pts.length ? num(f.expected_utility, 3) : '—'));
        }))));
    });
    return [h('p', { class: 'hint' }, 'Each cell: success rate over all preferences, its 95% Wilson interval, and successes/episodes.'),
            h('div', { class: 'table-wrap' }, t1), h('h3', {}, 'Per preference'),
            h('p', { class: 'hint' }, 'Per task: success and mean returns (efficiency, safety) for each preference; hypervolume (HV) and expected utility (EU) of the task\'s front.'),
            ...t2s];
  }

  function frontView(job, choice, onChoose) {
    const fronts = frontsOf(job.results).filter((f) => f.pts.length);
    if (!fronts.length) return h('p', { class: 'muted' }, 'No front yet: it needs finished episodes.');
    const key = (f) => `${f.task} · ${f.perturbation} · ρ ${f.keep_ratio}`;
    const idx = Math.max(0, fronts.findIndex((f) => key(f) === choice));
    const f = fronts[idx];
    const sel = h('select', { id: 'front-select', onchange: (e) => onChoose(e.target.value) },
      fronts.map((x) => h('option', { value: key(x), selected: key(x) === key(f) }, key(x))));
    const ref = f.ref ? `(${f.ref.map((x) => num(x, 0)).join(', ')})` : 'not reported';
    const eu = job.results && job.results.expected_utility_weights ? ` over ${job.results.expected_utility_weights}` : '';
    const pointTable = h('table', { id: 'front-points' }, h('caption', {}, 'Points (mean returns per preference)'),
      h('thead', {}, h('tr', {}, ['preference', 'efficiency', 'safety'].map((t) => h('th', { scope: 'col' }, t)))),
      h('tbody', {}, f.pts.map((p, i) => h('tr', {}, h('th', { scope: 'row' }, f.labels[i] ?? i + 1), h('td', { class: 'num' }, num(p[0])), h('td', { class: 'num' }, num(p[1]))))));
    return h('div', {},
      h('label', { class: 'field' }, 'front (task · perturbation · keep ratio)', sel),
      h('div', { class: 'front-row' }, paretoPlot(f.pts, f.labels, { title: key(f) }), wide(pointTable)),
      h('p', { class: 'front-meta', id: 'front-meta' },
        `Hypervolume ${num(f.hypervolume, 2)} with reference point ${ref} (efficiency, safety); `,
        `expected utility ${num(f.expected_utility, 3)}${eu}. Filled points are non-dominated; the dashed line is the front.`),
      f.pts.length === 1
        ? h('p', { class: 'hint', id: 'front-one-point' }, 'One point so far: a front needs finished episodes of two or more preferences. Until then its hypervolume is the area the one point dominates, and its expected utility that point\'s.')
        : null);
  }

  // Every front of one task (each perturbation x keep ratio) on one plot, on axes fixed over
  // the whole job, each point with ±1 standard error of its mean returns over its episodes.
  function compareView(job, eps, choice, onChoose) {
    const fronts = frontsOf(job.results).filter((f) => f.pts.length);
    if (!fronts.length) return h('p', { class: 'muted' }, 'No front yet: it needs finished episodes.');
    const tasks = uniq(fronts.map((f) => f.task));
    const task = tasks.includes(choice) ? choice : tasks[0];
    // Mean, standard error and n of each cell's returns, from its episodes (policy errors left out).
    const stats = new Map();
    for (const e of eps) {
      if (e.policy_error) continue;
      const pref = typeof e.preference === 'string' ? e.preference : (e.preference || {}).label;
      const key = [e.task, e.perturbation, e.keep_ratio, pref].join('\u0001');
      const s = stats.get(key) || { n: 0, r: [[], []] };
      const r = pair(e.returns);
      s.n += 1; s.r[0].push(r[0]); s.r[1].push(r[1]);
      stats.set(key, s);
    }
    const se = (xs) => {
      if (xs.length < 2) return NaN;
      const m = xs.reduce((a, b) => a + b, 0) / xs.length;
      return Math.sqrt(xs.reduce((a, b) => a + (b - m) * (b - m), 0) / (xs.length - 1) / xs.length);
    };
    const shaped = fronts.map((f) => {
      const cells = f.labels.map((l) => stats.get([f.task, f.perturbation, f.keep_ratio, l].join('\u0001')));
      return {
        task: f.task, name: `${f.perturbation} · ρ ${f.keep_ratio}`, points: f.pts, labels: f.labels,
        spread: cells.map((c) => (c ? [se(c.r[0]), se(c.r[1])] : null)), n: cells.map((c) => (c ? c.n : 0)),
      };
    });
    // Axes over every front of the job, error bars included: choosing another task keeps them.
    const xs = [], ys = [];
    for (const f of shaped) f.points.forEach((p, i) => {
      const s = f.spread[i] || [0, 0];
      for (const sign of [-1, 1]) { xs.push(p[0] + sign * (isFinite(s[0]) ? s[0] : 0)); ys.push(p[1] + sign * (isFinite(s[1]) ? s[1] : 0)); }
    });
    const domain = { x: extent(xs, 0.08), y: extent(ys, 0.08) };
    const mine = shaped.filter((f) => f.task === task);
    const sel = h('select', { id: 'compare-task', onchange: (ev) => onChoose(ev.target.value) },
      tasks.map((t) => h('option', { value: t, selected: t === task }, t)));
    const rows = mine.flatMap((f) => f.points.map((p, i) => h('tr', {},
      h('th', { scope: 'row' }, f.name), h('td', {}, f.labels[i]),
      h('td', { class: 'num' }, `${num(p[0])} ± ${isFinite((f.spread[i] || [])[0]) ? num(f.spread[i][0]) : '—'}`),
      h('td', { class: 'num' }, `${num(p[1])} ± ${isFinite((f.spread[i] || [])[1]) ? num(f.spread[i][1]) : '—'}`),
      h('td', { class: 'num' }, f.n[i]))));
    return h('div', {},
      h('p', { class: 'hint' }, 'Every perturbation and keep ratio of one task on one plot. The axes stay the same for every task of this job, so plots can be compared side by side. Bars show ±1 standard error of each mean over its episodes: with a few episodes per cell, points closer than their bars are not distinguishable.'),
      h('label', { class: 'field' }, 'task', sel),
      h('div', { class: 'front-row' }, paretoCompare(mine, { title: task, domain }),
        wide(h('table', { id: 'compare-points' }, h('caption', {}, 'Mean returns ± standard error'),
          h('thead', {}, h('tr', {}, ['front', 'preference', 'efficiency', 'safety', 'episodes'].map((t) => h('th', { scope: 'col' }, t)))),
          h('tbody', {}, rows)))));
  }

  function episodeList(path, job, eps) {
    const local = !(job && job.policy && job.policy.kind === 'remote');
    if (!eps.length) return h('p', { class: 'muted' }, 'No finished episodes.');
    const withVideo = eps.filter((e) => e.video).length;
    // Several replicas sharing a job store ran this job: say which ran each episode.
    const replicas = uniq(eps.map((e) => e.replica).filter(Boolean));
    const byReplica = replicas.length > 1;
    const rows = eps.map((e) => {
      const videoCell = h('td', {});
      if (e.video) {
        const src = `${path}/episodes/${e.n}/video`;
        const v = h('video', { controls: true, preload: 'auto', muted: true, 'data-route': src, 'aria-label': `episode ${e.n} video, front and wrist views` });
        authedUrl(src).then((u) => { v.appendChild(h('source', { src: u, type: 'video/webm' })); v.load(); })
          .catch((err) => { videoCell.appendChild(h('span', { class: 'inline-error' }, err.message)); showError(err, 'video ' + e.n); });
        videoCell.appendChild(v);
      }
      const pref = typeof e.preference === 'string' ? e.preference : e.preference ? e.preference.label : '';
      const r = pair(e.returns);
      const tryLink = `#/try?${new URLSearchParams({ task: e.task, seed: String(e.seed), perturbation: e.perturbation }).toString()}`;
      const trace = `sieve trace --task ${e.task} --seed ${e.seed} --perturb '${e.perturbation}' --model ${local ? (state.model && state.model.path) || 'CKPT' : 'CKPT'} --keep ${e.keep_ratio} --preference '${pref}'`;
      return h('tr', { 'data-episode': e.n },
        h('td', { class: 'num' }, e.n), h('td', {}, e.task), h('td', {}, e.perturbation), h('td', { class: 'num' }, e.keep_ratio),
        h('td', {}, pref), h('td', { class: 'num' }, e.episode), h('td', { class: 'num', 'data-seed': e.seed }, e.seed),
        h('td', {}, e.policy_error ? h('span', { class: 'status cancelled', title: e.policy_error }, 'policy error')
          : e.success ? h('span', { class: 'status done' }, 'success') : h('span', { class: 'status failed' }, 'failure')),
        h('td', { class: 'num' }, e.length), h('td', { class: 'num' }, num(r[0])), h('td', { class: 'num' }, num(r[1])),
        h('td', {}, h('a', { href: tryLink, class: 'try-link' }, 'first frame in try-it'),
          h('code', { class: 'cell-sub trace-cmd', title: 'replays this episode step by step' }, trace)),
        byReplica ? h('td', { class: 'mono replica' }, e.replica || '—') : null,
        videoCell);
    });
    const csvRows = [['n', 'task', 'perturbation', 'keep_ratio', 'preference', 'episode', 'seed', 'outcome', 'steps', 'return_efficiency', 'return_safety', 'mean_kept_tokens', 'policy_error']]
      .concat(eps.map((e) => [e.n, e.task, e.perturbation, e.keep_ratio, typeof e.preference === 'string' ? e.preference : (e.preference || {}).label, e.episode, e.seed,
        e.policy_error ? 'policy_error' : e.success ? 'success' : 'failure', e.length, pair(e.returns)[0], pair(e.returns)[1], e.mean_kept_tokens ?? '', e.policy_error || '']));
    const csvText = csvRows.map((row) => row.map((v) => { const t = String(v ?? ''); return /[",\n]/.test(t) ? `"${t.replace(/"/g, '""')}"` : t; }).join(',')).join('\n') + '\n';
    const csvUrl = downloadUrl('episodes-csv', csvText, 'text/csv');
    return h('div', {},
      h('p', { class: 'muted' }, `${eps.length} episodes, ${withVideo} with video${byReplica ? `, run by ${replicas.length} replicas` : ''}. `,
        h('a', { href: csvUrl, download: 'episodes.csv', id: 'episodes-csv' }, 'Download the episodes (CSV)')),
      h('div', { class: 'episodes-wrap' }, h('table', { id: 'episodes' },
        h('thead', {}, h('tr', {}, ['#', 'task', 'perturbation', 'ρ', 'preference', 'episode', 'seed', 'outcome', 'steps', 'R_eff', 'R_safe', 'replay', byReplica ? 'replica' : null, 'video']
          .filter(Boolean).map((t) => h('th', { scope: 'col' }, t)))),
        h('tbody', {}, rows))));
  }

  // ===== Try it =====
  async function viewTry() {
    const tok = state.route;
    const m = state.model;
    const cams = m ? m.cameras.map((c) => c.name) : ['front', 'wrist'];
    const images = {};
    let uploaded = false, renderedState = null;
    const views = h('div', { class: 'views', id: 'try-views' }, h('p', { class: 'muted' }, 'No images yet.'));
    const err = h('p', { class: 'inline-error', role: 'alert' });
    const out = h('div', { id: 'try-out' });
    const showViews = () => views.replaceChildren(...cams.map((c) => h('figure', {},
      images[c] ? h('img', { src: images[c].startsWith('data:') ? images[c] : 'data:image/png;base64,' + images[c], alt: `${c} camera input` })
                : h('div', { class: 'muted' }, '(zeros)'), h('figcaption', {}, c))));
    const taskSel = h('select', { id: 'try-task' }, h('option', { value: '' }, 'loading…'));
    const seed = h('input', { type: 'number', id: 'try-seed', value: '7', min: '0' });
    const pert = h('input', { type: 'text', id: 'try-pert', value: 'none', 'aria-describedby': 'pert-hint' });
    const cmd = h('input', { type: 'text', id: 'try-command', size: 48, placeholder: 'open the drawer carefully' });
    // One slider step is one visual token, so every position is an exact k / total.
    const total = m ? m.tokens.total : 128;
    const kmin = m ? m.tokens.keep_ratio_min : 1 / total, kmax = m ? m.tokens.keep_ratio_max : 1, kdef = m ? m.tokens.default_keep_ratio : 0.5;
    const keep = h('input', { type: 'range', id: 'try-keep', min: kmin, max: kmax, step: 1 / total, value: kdef });
    const keepOut = h('output', { for: 'try-keep', id: 'try-keep-value' });
    const showKeep = () => { keepOut.textContent = `${Number(keep.value).toFixed(2)} (${Math.round(keep.value * total)} of ${total} tokens)`; };
    showKeep();
    let debounce = null;
    keep.addEventListener('input', () => {
      showKeep();
      clearTimeout(debounce);
      if (Object.keys(images).length && cmd.value.trim()) debounce = setTimeout(run, 300);
    });
    const render = async () => {
      err.textContent = '';
      try {
        const r = await api.post('/v1/render', { task: taskSel.value, seed: Number(seed.value), perturbation: pert.value.trim() || 'none' });
        for (const k of Object.keys(images)) delete images[k];
        Object.assign(images, r.images);
        uploaded = false;
        renderedState = Array.isArray(r.state) ? r.state : null;
        if (!cmd.value.trim() || cmd.dataset.auto === '1') { cmd.value = r.instruction; cmd.dataset.auto = '1'; }
        showViews();
      } catch (e) { err.textContent = `${e.status || ''} ${e.type || ''}: ${e.message}`; showError(e, 'POST /v1/render'); }
    };
    cmd.addEventListener('input', () => { cmd.dataset.auto = '0'; });
    const uploads = cams.map((c) => h('label', { class: 'field' }, `${c} image (PNG or JPEG)`,
      h('input', { type: 'file', accept: 'image/png,image/jpeg', 'data-camera': c, onchange: (ev) => {
        const file = ev.target.files[0];
        if (!file) return;
        const rd = new FileReader();
        rd.onload = () => { images[c] = rd.result; uploaded = true; renderedState = null; showViews(); };
        rd.onerror = () => showError(rd.error, `reading ${file.name}`);
        rd.readAsDataURL(file);
      } })));
    const run = async () => {
      const btn = $('#try-run');
      if (!btn) return;  // a debounced run that fires after the user left this view
      err.textContent = '';
      if (!cmd.value.trim()) { err.textContent = 'Type a command.'; return; }
      if (!Object.keys(images).length) { err.textContent = 'Render a task or upload an image first.'; return; }
      const body = { instruction: cmd.value.trim(), images: { ...images }, keep_ratio: Number(keep.value) };
      if (uploaded) body.resize = true;
      if (renderedState) body.state = renderedState;  // the gripper state of the rendered frame
      btn.disabled = true;
      try {
        const [act, ov] = await Promise.all([api.post('/v1/act', body), api.blob('POST', '/v1/act/overlay', body)]);
        out.replaceChildren(actResult(act, ov));
      } catch (e) {
        err.textContent = `${e.status || ''} ${e.type || ''}: ${e.message}`;
        showError(e, 'POST /v1/act');
      } finally { btn.disabled = false; }
    };
    setView(tok, 'Try it',
      h('div', { class: 'cols' },
        h('section', { class: 'card', 'aria-labelledby': 'in-title' }, h('h3', { id: 'in-title' }, 'Observation'),
          h('fieldset', {}, h('legend', {}, 'Render a task'),
            h('div', { class: 'form-grid' }, h('label', {}, 'task', taskSel), h('label', {}, 'seed', seed),
              h('label', {}, 'perturbation', pert), h('div', { class: 'field' }, h('span', {}, '\u00a0'), h('button', { type: 'button', id: 'try-render', onclick: render }, 'Render'))),
            h('span', { class: 'hint', id: 'pert-hint' }, 'perturbation: none, or e.g. light:3')),
          h('fieldset', {}, h('legend', {}, 'Or upload camera images'), h('div', { class: 'form-grid two' }, uploads),
            h('span', { class: 'hint' }, 'Images of another size are resized to the model\'s.')),
          views),
        h('section', { class: 'card', 'aria-labelledby': 'cmd-title' }, h('h3', { id: 'cmd-title' }, 'Command'),
          h('label', { class: 'field' }, 'command', cmd),
          h('div', { class: 'slider' }, h('label', { for: 'try-keep' }, 'keep ratio'), keep, keepOut),
          h('div', { class: 'actions-row' }, h('button', { type: 'button', class: 'primary', id: 'try-run', onclick: run }, 'Run the policy')),
          err)),
      out);
    // #/try?task=T&seed=S&perturbation=P&command=C (the episode list links here): that episode's first frames.
    const q = new URLSearchParams((location.hash.split('?')[1]) || '');
    if (q.has('seed')) seed.value = q.get('seed');
    if (q.has('perturbation')) pert.value = q.get('perturbation');
    if (q.has('command')) { cmd.value = q.get('command'); cmd.dataset.auto = '0'; }
    try {
      const T = await loadTasks();
      const want = q.get('task') || 'drawer-open';
      taskSel.replaceChildren(...T.tasks.map((t) => h('option', { value: t.name, selected: t.name === want }, t.name)));
      if (q.has('task')) await render();
    } catch (e) { showError(e, 'GET /v1/tasks'); taskSel.replaceChildren(h('option', { value: '' }, 'task list unavailable')); }
  }

  function actResult(a, ov) {
    const names = state.model ? state.model.action.names : a.actions[0].map((_, i) => 'a' + i);
    const url = URL.createObjectURL(ov.blob);
    state.objectUrls.push(url);
    const p = a.preference, pr = a.pruning, t = a.timing_ms;
    return h('div', { class: 'cols' },
      h('section', { class: 'card', 'aria-labelledby': 'act-title' }, h('h3', { id: 'act-title' }, 'Action chunk'),
        wide(h('table', { id: 'action-chunk' },
          h('caption', {}, `${a.chunk} steps × ${a.action_dim} (each in [-1, 1])${a.deterministic ? ', mean action' : ''}. dx, dy, dz move the gripper up to 1 cm per step at ±1; grip +1 opens it, −1 closes it.`),
          h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'step'), names.map((n) => h('th', { scope: 'col', class: 'num' }, n)))),
          h('tbody', {}, a.actions.map((row, i) => h('tr', {}, h('th', { scope: 'row' }, i + 1), row.map((v) => h('td', { class: 'num' }, v.toFixed(3)))))))),
        h('h3', {}, 'Parsed command'),
        h('dl', { class: 'kv', id: 'parsed' },
          h('dt', {}, 'input'), h('dd', {}, a.instruction.input),
          h('dt', {}, 'task read by the policy'), h('dd', {}, a.instruction.task),
          h('dt', {}, 'preference'), h('dd', {}, p.objectives.map((o, i) => `${o} ${num(p.weights[i])}`).join(', ')),
          h('dt', {}, 'source'), h('dd', {}, p.source),
          h('dt', {}, 'matched words'), h('dd', {}, p.matched.length ? p.matched.map((x) =>
            `"${x.text}" → ${x.canonical}${x.modifiers.length ? ' (' + x.modifiers.join(', ') + ')' : ''}${x.edit_distance ? ' (typo)' : ''}, efficiency ${num(x.efficiency)}`).join('; ') : 'none')),
        h('h3', {}, 'Pruning and timing'),
        h('dl', { class: 'kv', id: 'pruning' },
          h('dt', {}, 'kept tokens'), h('dd', {}, `k = ${pr.k} of ${pr.total_tokens} (keep ratio ${num(pr.keep_ratio)}, ${pr.budget_source}, ranking ${pr.ranking})`),
          h('dt', {}, 'per camera'), h('dd', {}, Object.entries(pr.cameras).map(([c, v]) => `${c} ${v.kept_count}`).join(', ')),
          h('dt', {}, 'timing (ms)'), h('dd', {}, `queue ${num(t.queue)}, decode ${num(t.decode)}, forward ${num(t.forward)}, total ${num(t.total)}, batch of ${t.batch_size}`),
          h('dt', {}, 'model'), h('dd', {}, `${a.model.name} ${a.model.version}`, h('span', { class: 'cell-sub mono' }, a.model.hash)),
          h('dt', {}, 'seed'), h('dd', {}, a.seed),
          a.warnings.length ? [h('dt', {}, 'warnings'), h('dd', {}, a.warnings.join('; '))] : null)),
      h('section', { class: 'card', 'aria-labelledby': 'ov-title' }, h('h3', { id: 'ov-title' }, 'Kept-token overlay'),
        h('figure', { class: 'overlay-fig' },
          h('div', { class: 'overlay-labels', 'aria-hidden': 'true' }, ...(state.model ? state.model.cameras.map((c) => c.name) : ['front', 'wrist']).map((c) => h('span', {}, c))),
          h('img', { class: 'overlay', id: 'overlay-img', src: url, alt: `Camera views (${(state.model ? state.model.cameras.map((c) => c.name) : ['front', 'wrist']).join(' and ')}, side by side) with the ${pr.k} kept patches outlined and the dropped ones dimmed` })),
        h('p', { class: 'hint', id: 'overlay-hint' }, `The policy looked at ${pr.k} of ${pr.total_tokens} patches (${Object.entries(pr.cameras).map(([c, v]) => `${v.kept_count} in the ${c} view`).join(', ')}): those are outlined; the ones it dropped are dimmed.`)));
  }

  // ===== Training =====
  // How a metric is drawn: its y-axis label with units, success rates on [0, 1], learning
  // rates on a log scale, and counters (integers that never decrease, such as dagger_round or
  // an iteration number) as steps rather than slopes.
  function curveStyle(k, series) {
    const ys = series.map((p) => p.y);
    const counter = ys.length > 1 && ys.every((y, i) => Number.isInteger(y) && (i === 0 || y >= ys[i - 1])) && new Set(ys).size < ys.length;
    if (/success/.test(k)) return { ylabel: 'success rate (0 to 1)', yDomain: [0, 1] };
    if (/(^|_)lr$|learning_rate/.test(k) && ys.every((y) => y > 0)) return { ylabel: 'learning rate (log scale)', logY: true };
    if (k === 'approx_kl' || /(^|_)kl$/.test(k)) return { ylabel: 'KL (nats)' };
    if (/return|reward|r_eff|r_safe/i.test(k)) return { ylabel: 'return per episode' };
    if (/loss/.test(k)) return { ylabel: 'loss (per sample)' };
    if (/entropy/.test(k)) return { ylabel: 'entropy (nats)' };
    if (/(^|_)(s|sec|seconds)$/.test(k)) return { ylabel: 'seconds' };
    if (/_ms$/.test(k)) return { ylabel: 'milliseconds' };
    if (counter) return { ylabel: k.replace(/_/g, ' ') + ' (count)', step: true };
    return { ylabel: k.replace(/_/g, ' ') };
  }
  // The curves shown first, in this order; every other numeric key goes under "Other metrics".
  const PRIMARY = [[/^approx_kl$/], [/success/], [/return|reward|r_eff|r_safe/i], [/^loss$/]];
  async function viewTraining() {
    const tok = state.route;
    setView(tok, 'Training', h('p', {}, 'Loading…'));
    let tr;
    try { tr = await api.get('/v1/training'); } catch (e) {
      if (e.status === 404) {
        setView(tok, 'Training', h('div', { class: 'notice', id: 'training-none' }, h('strong', {}, 'No training logs for this checkpoint.'),
          h('p', {}, 'To see a run\'s curves here, start the server with ', h('code', {}, '--runs-dir RUN'),
            ', the folder that ', h('code', {}, 'sieve train … --out RUN'), ' wrote (it holds metrics.jsonl).'),
          h('p', { class: 'muted' }, `The server answered: ${e.message}`)));
      } else { setView(tok, 'Training', h('p', { class: 'inline-error' }, e.message)); showError(e, 'GET /v1/training'); }
      return;
    }
    const rows = tr.metrics || [];
    const keys = uniq(rows.flatMap((r) => Object.keys(r).filter((k) => k !== 'step' && typeof r[k] === 'number')));
    const rank = (k) => { const i = PRIMARY.findIndex(([re]) => re.test(k)); return i < 0 ? 99 : i; };
    const primary = keys.filter((k) => rank(k) < 99).sort((a, b) => rank(a) - rank(b));
    const rest = keys.filter((k) => rank(k) === 99);
    const chart = (k) => {
      const series = rows.filter((r) => typeof r[k] === 'number').map((r, i) => ({ x: typeof r.step === 'number' ? r.step : i, y: r[k] }));
      return lineChart(series, { title: k === 'approx_kl' ? 'approximate KL (approx_kl)' : k, xlabel: 'training step', width: 560, height: 220, ...curveStyle(k, series) });
    };
    setView(tok, 'Training',
      h('dl', { class: 'kv' }, h('dt', {}, 'run'), h('dd', { class: 'mono' }, tr.run), h('dt', {}, 'stage'), h('dd', {}, tr.stage || '—'),
        h('dt', {}, 'metric lines'), h('dd', {}, rows.length)),
      rows.length ? null : h('p', { class: 'muted' }, 'The metrics file has no lines yet.'),
      h('h3', {}, 'Curves'),
      primary.length ? h('div', { class: 'charts', id: 'training-charts' }, primary.map(chart)) : h('p', { class: 'muted' }, 'No KL, success, return or loss values in these logs.'),
      rest.length ? h('details', {}, h('summary', {}, `Other metrics (${rest.join(', ')})`), h('div', { class: 'charts' }, rest.map(chart))) : null);
  }

  // ===== Model card =====
  async function viewModel() {
    const tok = state.route;
    await loadModel();
    const m = state.model;
    if (!m) {
      const e = state.modelError;
      setView(tok, 'Model', h('p', { class: 'inline-error' }, e ? `${e.status} ${e.type}: ${e.message}` : 'unavailable'));
      if (e) showError(e, 'GET /v1/model');
      return;
    }
    const ev = m.evaluation;
    const evCells = ev && Array.isArray(ev.cells) ? ev.cells : [];
    const meta = m.metadata && typeof m.metadata === 'object' ? m.metadata : {};
    const protocol = (ev && ev.protocol) || (meta.evaluation && meta.evaluation.protocol);
    setView(tok, 'Model',
      h('div', { class: 'cols' },
        h('section', { class: 'card' }, h('h3', {}, 'Checkpoint'),
          h('dl', { class: 'kv', id: 'model-card' },
            h('dt', {}, 'name'), h('dd', {}, m.name), h('dt', {}, 'version'), h('dd', {}, m.version),
            h('dt', {}, 'hash'), h('dd', { class: 'mono' }, m.hash), h('dt', {}, 'path'), h('dd', { class: 'mono' }, m.path || '(none: generated at start-up)'),
            h('dt', {}, 'trained'), h('dd', {}, m.trained ? 'yes' : 'no (random initialisation)'),
            meta.stage ? [h('dt', {}, 'training stage'), h('dd', {}, meta.stage)] : null,
            meta.demonstrations && typeof meta.demonstrations === 'object'
              ? [h('dt', {}, 'demonstrations'), h('dd', {}, Object.entries(meta.demonstrations).map(([k, v]) => `${v} ${k}`).join(', '))] : null,
            m.architecture ? [h('dt', {}, 'architecture'), h('dd', {}, Object.entries(m.architecture).map(([k, v]) => `${k} ${typeof v === 'object' ? JSON.stringify(v) : v}`).join(', '))] : null,
            h('dt', {}, 'cameras'), h('dd', {}, m.cameras.map((c) => `${c.name} ${c.width}×${c.height}×${c.channels}`).join(', ')),
            h('dt', {}, 'state'), h('dd', {}, `${m.state.dim}: ${m.state.names.join(', ')}`),
            h('dt', {}, 'action'), h('dd', {}, `chunk ${m.action.chunk} × ${m.action.dim} (${m.action.names.join(', ')}) in [${m.action.low}, ${m.action.high}]`),
            h('dt', {}, 'visual tokens'), h('dd', {}, `${m.tokens.total} (${m.tokens.per_camera} per camera, patch ${m.tokens.patch_size}); keep ratio ${num(m.tokens.keep_ratio_min, 3)}–${num(m.tokens.keep_ratio_max)}, default ${num(m.tokens.default_keep_ratio)}`),
            h('dt', {}, 'objectives'), h('dd', {}, m.objectives.join(', ')),
            h('dt', {}, 'preference words'), h('dd', {}, m.preference_words.map((p) => `${p.word} (${p.weights.map((w) => num(w)).join(', ')})`).join('; ')),
            h('dt', {}, 'batching'), h('dd', {}, m.batching.enabled ? `on, up to ${m.batching.max_batch}, wait ≤ ${m.batching.max_wait_us} µs, ${plural(m.batching.workers, 'worker')}` : `off, ${plural(m.batching.workers, 'worker')}`))),
        h('section', { class: 'card' }, h('h3', {}, 'Evaluation summary'),
          h('p', {}, h('a', { href: '#/jobs', id: 'model-evaluations' }, "This server's evaluation jobs"), ' (run a grid on this model there).'),
          ev ? h('div', {},
            protocol ? h('p', { id: 'model-protocol' }, ...withCode(protocol)) : null,
            typeof ev.success_rate === 'number' ? h('p', {}, h('strong', {}, pct(ev.success_rate)), ` success (${ev.successes ?? '?'}/${ev.episodes ?? '?'} episodes)`) : null,
            evCells.length ? wide(h('table', { id: 'model-eval' }, h('thead', {}, h('tr', {}, ['task', 'ρ', 'success', '95% interval', 'n/N'].map((t) => h('th', { scope: 'col' }, t)))),
              h('tbody', {}, evCells.map((c) => h('tr', {}, h('th', { scope: 'row' }, c.task), h('td', { class: 'num' }, c.keep_ratio ?? '—'),
                h('td', { class: 'num' }, pct(c.success_rate)), h('td', { class: 'num' }, c.ci95 ? `[${pct(c.ci95[0])}, ${pct(c.ci95[1])}]` : '—'),
                h('td', { class: 'num' }, `${c.successes}/${c.episodes}`)))))) : null,
            evCells.length ? null : h('pre', { class: 'mono' }, JSON.stringify(ev, null, 1)))
            : h('p', { class: 'muted' }, 'This checkpoint has no evaluation summary in its manifest.'),
          m.forward_ms_by_k && m.forward_ms_by_k.length > 1
            ? lineChart(m.forward_ms_by_k.map((r) => ({ x: r.k, y: r.forward_ms })), { title: 'measured forward time by kept tokens k', xlabel: 'k (kept visual tokens)', ylabel: 'ms', width: 520, height: 200 })
            : null)));
  }

  // ---------- routing ----------
  function route() {
    stopPolling();
    for (const u of state.objectUrls.splice(0)) URL.revokeObjectURL(u);
    const hash = location.hash || '#/jobs';
    state.route = hash + ':' + Date.now();
    const parts = hash.slice(2).split('?')[0].split('/');
    const section = parts[0] || 'jobs';
    for (const a of document.querySelectorAll('nav a')) {
      if (a.dataset.nav === section) a.setAttribute('aria-current', 'page'); else a.removeAttribute('aria-current');
    }
    const view = section === 'jobs' && parts[1] ? viewJob(decodeURIComponent(parts[1]))
      : section === 'try' ? viewTry() : section === 'training' ? viewTraining() : section === 'model' ? viewModel() : viewJobs();
    Promise.resolve(view).catch((e) => showError(e));
  }

  function initKey() {
    const input = $('#api-key');
    input.value = apiKey();
    const showState = () => { $('#key-state').textContent = apiKey() ? 'key set' : 'no key'; };
    showState();
    $('#key-form').addEventListener('submit', async (ev) => {
      ev.preventDefault();
      const k = input.value.trim();
      if (k) localStorage.setItem(KEY_STORE, k); else localStorage.removeItem(KEY_STORE);
      showState();
      clearErrors();
      state.tasks = null;
      await loadModel();
      route();
    });
  }

  // Errors stay until dismissed or until the user moves to another view.
  window.addEventListener('hashchange', () => { clearErrors(); route(); main().focus({ preventScroll: true }); });
  window.addEventListener('resize', queueOverflowCheck);
  new MutationObserver(queueOverflowCheck).observe(main(), { childList: true, subtree: true });
  initKey();
  loadModel().finally(route);
})();
