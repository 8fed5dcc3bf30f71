// Browser test of the dashboard, as a person would use it: starts the built `sieve serve
// --init-random` on a free port with a temporary data directory, an API key and a run
// folder, opens `/` in Debian's headless Chromium (playwright-core, no browser download),
// sees the 401 until the key is entered, submits a small evaluation grid through the form,
// waits for it to finish, and checks the success table's cells against the job's results,
// the Pareto plot's points, an episode video that Chromium decodes, the try-it panel
// (rendered frames, action chunk, parsed preference, kept-token overlay), the training view
// (the no-logs notice, then curves once a metrics file appears), the model card, a server
// error shown to the user and cancelling a job.
// Screenshots go to ARTIFACT_DIR/dashboard-*.png. Exit 77 (skip) without chromium or
// node_modules.
//
//   node dashboard_test.mjs path/to/sieve ARTIFACT_DIR
import { spawn } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const [sieveBin, artifacts] = process.argv.slice(2);
if (!sieveBin || !artifacts) {
  console.error('usage: node dashboard_test.mjs SIEVE_BIN ARTIFACT_DIR');
  process.exit(2);
}
const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';
if (!existsSync(chromiumPath)) {
  console.log(`SKIP: no browser at ${chromiumPath} (apt-get install chromium)`);
  process.exit(77);
}
let chromium;
try {
  ({ chromium } = createRequire(join(here, 'package.json'))('playwright-core'));
} catch (e) {
  console.log('SKIP: node modules missing (run `npm ci` in tests/browser)');
  process.exit(77);
}
mkdirSync(artifacts, { recursive: true });

let failures = 0, checks = 0;
function check(ok, what, detail) {
  checks++;
  if (ok) console.log('ok ' + what);
  else { failures++; console.error('FAIL ' + what + (detail !== undefined ? ': ' + detail : '')); }
  return ok;
}
const t0 = Date.now();
const elapsed = () => ((Date.now() - t0) / 1000).toFixed(1) + ' s';

// ---- the server ----
const dataDir = mkdtempSync(join(tmpdir(), 'sieve-dash-'));
const KEY = 'browser-test-key';
writeFileSync(join(dataDir, 'keys'), KEY + '\n');
const runDir = join(dataDir, 'run');  // training logs appear here half-way through the test
mkdirSync(runDir);
const proc = spawn(sieveBin, ['serve', '--init-random', '--port', '0', '--data-dir', join(dataDir, 'data'),
                              '--api-key-file', join(dataDir, 'keys'), '--runs-dir', runDir,
                              '--allow-policy-host', '127.0.0.1'], { stdio: ['ignore', 'pipe', 'pipe'] });
// However this script ends (a failed await at the top level included), the server goes too.
process.on('exit', () => { if (proc.exitCode === null && proc.signalCode === null) proc.kill('SIGKILL'); });
let serverLog = '';
proc.stderr.on('data', (d) => { serverLog += d; });
const port = await new Promise((resolve, reject) => {
  let out = '';
  const timer = setTimeout(() => reject(new Error('no port printed within 30 s:\n' + out + serverLog)), 30000);
  proc.stdout.on('data', (d) => {
    out += d;
    const m = out.match(/listening on http:\/\/[^:]+:(\d+)/);
    if (m) { clearTimeout(timer); resolve(Number(m[1])); }
  });
  proc.on('exit', (c) => reject(new Error(`sieve serve exited with ${c}:\n${out}${serverLog}`)));
});
const base = `http://127.0.0.1:${port}`;
const auth = { Authorization: 'Bearer ' + KEY };
const getJson = async (p) => { const r = await fetch(base + p, { headers: auth }); return { status: r.status, body: await r.json().catch(() => null) }; };

let browser;
async function finish(code) {
  if (browser) await browser.close().catch(() => {});
  proc.kill('SIGTERM');
  await new Promise((r) => { const t = setTimeout(() => { proc.kill('SIGKILL'); r(); }, 10000); proc.on('exit', () => { clearTimeout(t); r(); }); });
  rmSync(dataDir, { recursive: true, force: true });
  console.log(`${checks - failures}/${checks} checks passed in ${elapsed()}`);
  process.exit(code);
}
process.on('unhandledRejection', async (e) => { console.error('FAIL ' + (e && e.stack || e)); failures++; await finish(1); });
process.on('uncaughtException', async (e) => { console.error('FAIL ' + (e && e.stack || e)); failures++; await finish(1); });

for (let i = 0; ; ++i) {
  const r = await fetch(base + '/v1/ready').catch(() => null);
  if (r && r.status === 200) break;
  if (i > 600) { console.error('FAIL not ready after 60 s\n' + serverLog); await finish(1); }
  await new Promise((res) => setTimeout(res, 100));
}
console.log(`server ready on ${base} (${elapsed()})`);

browser = await chromium.launch({ executablePath: chromiumPath, headless: true,
                                  args: ['--no-sandbox', '--disable-dev-shm-usage', '--disable-gpu'] });
const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
const pageErrors = [];
page.on('pageerror', (e) => pageErrors.push(String(e)));
// Chromium logs every 4xx answer as "Failed to load resource"; the test provokes some on purpose.
page.on('console', (m) => { if (m.type() === 'error' && !m.text().startsWith('Failed to load resource')) pageErrors.push('console: ' + m.text()); });
// Each screenshot also checks that the view fits the 1280-pixel width (no sideways scroll).
const shot = async (name) => {
  const [sw, iw] = await page.evaluate(() => [document.documentElement.scrollWidth, window.innerWidth]);
  check(sw <= iw, `the ${name} view fits ${iw} px without sideways scrolling`, `${sw} > ${iw}`);
  const file = join(artifacts, `dashboard-${name}.png`);
  await page.screenshot({ path: file, fullPage: true });
  console.log('screenshot ' + file);
};

// ---- 1. the API key, then a small grid through the form ----
await page.goto(base + '/');
await page.waitForSelector('#errors .error', { timeout: 10000 });
const e401 = await page.locator('#errors').textContent();
check(/401 /.test(e401), 'without the key the page shows the server\'s 401', e401);
check(/API key is needed/.test(await page.locator('#model-line').textContent()), 'the header asks for the API key');
await page.fill('#api-key', KEY);
await page.click('#key-form button[type=submit]');
await page.waitForSelector('#grid-form input[name=task]');
check(await page.evaluate(() => localStorage.getItem('sieve.apiKey')) === KEY, 'the key is kept in localStorage');
check((await page.locator('#errors .error').count()) === 0, 'the errors are cleared once the key works');
const TASKS = ['button-press', 'drawer-close'];
const PREFS = ['balanced', 'carefully'];
const EPISODES = 2;  // per cell; one of them recorded
check(await page.locator('nav a[aria-current=page]').textContent() === 'Evaluations', 'the dashboard opens on the evaluations view');
for (const t of TASKS) await page.check(`#grid-form input[name=task][value="${t}"]`);
for (const p of PREFS) await page.check(`#grid-form input[name=pref][value="${p}"]`);
await page.fill('#f-keep', '0.5');
await page.fill('#f-episodes', String(EPISODES));
await page.fill('#f-videos', '1');
await page.fill('#f-name', 'browser test');
await shot('form');
await page.click('#f-submit');
await page.waitForURL(/#\/jobs\/e-/, { timeout: 10000 });
const jobId = decodeURIComponent(page.url().split('#/jobs/')[1]);
check(/^e-[0-9a-f]+$/.test(jobId), 'the form created a job and opened its page', jobId);

// ---- 2. wait for it to finish, then the tables ----
// An untrained policy's 8 episodes take seconds alone, but over two minutes on a loaded 2-core machine.
await page.waitForSelector('#job-status.done, #job-status.failed, #job-status.cancelled', { timeout: 300000 });
const status = await page.locator('#job-status').textContent();
check(status === 'done', 'the job finished', status);
check((await page.title()) === 'browser test · Sieve', 'the tab title names the job', await page.title());
console.log(`job ${jobId} ${status} (${elapsed()})`);
const job = (await getJson(`/v1/evaluations/${jobId}`)).body;
const cells = job.results.cells;
check(cells.length === TASKS.length * PREFS.length, 'the job has tasks × preferences cells', cells.length);

await page.waitForSelector('#table-success tbody tr');
const cols = await page.locator('#table-success thead th[data-col]').count();
check(cols === 1, 'the success table has one column (none, ρ 0.5)', cols);
const rowTasks = await page.locator('#table-success tbody tr[data-task]').evaluateAll((rs) => rs.map((r) => r.dataset.task));
check(JSON.stringify(rowTasks) === JSON.stringify(TASKS), 'one row per task, in grid order', rowTasks);
check(await page.locator('#table-success tbody tr.avg').count() === 1, 'one suite-average row');
for (const t of TASKS) {
  const td = page.locator(`#table-success tr[data-task="${t}"] td`);
  const [n, s] = [await td.getAttribute('data-n'), await td.getAttribute('data-s')];
  const want = cells.filter((c) => c.task === t);
  const wantS = want.reduce((a, c) => a + c.successes, 0), wantN = want.reduce((a, c) => a + c.episodes, 0);
  check(Number(n) === wantN && Number(s) === wantS && wantN === PREFS.length * EPISODES, `cell ${t} shows the job's ${wantS}/${wantN}`, `${s}/${n}`);
  const text = await td.textContent();
  check(text.includes(`${wantS}/${wantN}`) && /\d+\.\d%/.test(text) && /\[\d+, \d+\]/.test(text), `cell ${t} has %, interval and n/N`, text);
}
const avgText = await page.locator('#table-success tr.avg td').textContent();
const totS = cells.reduce((a, c) => a + c.successes, 0);
check(avgText.includes(`${totS}/${TASKS.length * PREFS.length * EPISODES}`), 'the average row sums the cells', avgText);
const prefRows = await page.locator('.table-prefs tbody tr').count();
check(prefRows === TASKS.length, 'the preference table has one row per task', prefRows);

// ---- 3. the Pareto front ----
const points = page.locator('svg.pareto circle.pareto-point');
check(await points.count() === PREFS.length, 'the Pareto plot has one point per preference', await points.count());
const labels = await points.evaluateAll((cs) => cs.map((c) => c.dataset.label));
check(JSON.stringify(labels) === JSON.stringify(PREFS), 'the points are labelled with the preferences', labels);
const coords = await points.evaluateAll((cs) => cs.map((c) => [Number(c.getAttribute('cx')), Number(c.getAttribute('cy'))]));
check(coords.every(([x, y]) => isFinite(x) && isFinite(y)), 'the points have finite coordinates', JSON.stringify(coords));
const box = await page.locator('svg.pareto').boundingBox();
check(box && box.width > 200 && box.height > 150, 'the Pareto plot is drawn at a readable size', JSON.stringify(box));
const meta = await page.locator('#front-meta').textContent();
check(/Hypervolume \d/.test(meta) && /reference point \(/.test(meta) && /expected utility -?\d/.test(meta), 'hypervolume, reference and expected utility are stated', meta);
await page.waitForSelector('svg.pareto-compare', { timeout: 10000 });
const cmpPoints = await page.locator('svg.pareto-compare .compare-point').count();
check(cmpPoints === PREFS.length, 'the comparison plot draws the task\'s front, one point per preference', cmpPoints);
const bars = await page.locator('svg.pareto-compare .error-bar').count();
check(bars === 2 * PREFS.length, 'each compared point has its error bars (±1 standard error, both axes)', bars);
const cmpRows = await page.locator('#compare-points tbody tr').count();
check(cmpRows === PREFS.length, 'the comparison table lists mean ± standard error per point', cmpRows);
const axesBefore = await page.locator('svg.pareto-compare .axis text').allTextContents();
await page.selectOption('#compare-task', TASKS[1]);
const axesAfter = await page.locator('svg.pareto-compare .axis text').allTextContents();
check(JSON.stringify(axesBefore) === JSON.stringify(axesAfter), 'the comparison keeps its axes when another task is chosen', `${axesBefore} vs ${axesAfter}`);

// ---- 4. episodes and a video Chromium decodes ----
await page.waitForSelector('#episodes tbody tr', { timeout: 15000 });
const epRows = await page.locator('#episodes tbody tr').count();
check(epRows === TASKS.length * PREFS.length * EPISODES, 'one row per episode', epRows);
await page.waitForSelector('#episodes video source[src]', { state: 'attached', timeout: 15000 });
const src = await page.locator('#episodes video source').first().getAttribute('src');
const route = await page.locator('#episodes video').first().getAttribute('data-route');
check(src.startsWith('blob:') && /\/episodes\/\d+\/video$/.test(route), 'a video element has a source (fetched with the key)', `${route} -> ${src}`);
const videos = await page.locator('#episodes video').count();
check(videos === TASKS.length * PREFS.length, 'one video per cell (videos 1)', videos);
const decoded = await page.waitForFunction(() => { const v = document.querySelector('#episodes video'); return v && v.readyState >= 2 && v.videoWidth > 0 ? [v.videoWidth, v.videoHeight, v.duration] : null; },
                                           null, { timeout: 15000 }).then((hnd) => hnd.jsonValue()).catch(() => null);
check(decoded !== null, 'Chromium decodes the episode video (a first frame is ready)', JSON.stringify(decoded));
if (decoded) console.log(`video ${decoded[0]}x${decoded[1]}, ${Number(decoded[2]).toFixed(2)} s`);
const csv = await page.locator('#csv-link').getAttribute('href');
const csvRes = await fetch(base + csv, { headers: auth });
const csvText = await csvRes.text();
check(csvRes.status === 200 && csvText.trim().split('\n').length === 1 + cells.length, 'the CSV link gives a header and one row per cell', `${csvRes.status} ${csvText.split('\n').length} lines`);
const apiEps = (await getJson(`/v1/evaluations/${jobId}/episodes`)).body.episodes;
const firstSeed = await page.locator('#episodes tbody tr').first().locator('td[data-seed]').textContent();
check(Number(firstSeed) === apiEps[0].seed, 'the episode table shows each episode\'s seed', `${firstSeed} vs ${apiEps[0].seed}`);
const traceCmd = await page.locator('#episodes tbody tr').first().locator('.trace-cmd').textContent();
check(traceCmd.startsWith(`sieve trace --task ${apiEps[0].task} --seed ${apiEps[0].seed} `), 'each episode shows the sieve trace command that replays it', traceCmd);
const epCsv = await page.evaluate(async () => (await fetch(document.querySelector('#episodes-csv').href)).text());
const epLines = epCsv.trim().split('\n');
check(epLines.length === 1 + apiEps.length && epLines[0].split(',').includes('seed') && epLines[1].split(',')[6] === String(apiEps[0].seed),
      'the per-episode CSV has a header and one row per episode, with the seed', `${epLines.length} lines: ${epLines[0]}`);
const jobDl = await page.evaluate(async () => JSON.parse(await (await fetch(document.querySelector('#json-link').href)).text()));
check(jobDl.id === jobId && jobDl.results.cells.length === cells.length, 'the job JSON download holds the job and its results');
const tryHref = await page.locator('#episodes tbody tr').first().locator('a.try-link').getAttribute('href');
await page.evaluate(() => window.scrollTo(0, 0));
await shot('job');
await page.goto(base + '/' + tryHref);
await page.waitForFunction(() => document.querySelectorAll('#try-views img').length === 2, null, { timeout: 10000 }).catch(() => null);
check(await page.inputValue('#try-task') === apiEps[0].task && await page.inputValue('#try-seed') === String(apiEps[0].seed) &&
      await page.locator('#try-views img').count() === 2, 'an episode\'s try-it link opens try-it on that task and seed, rendered', tryHref);

// ---- 5. try it: render, act, overlay ----
await page.goto(base + '/#/try');
await page.waitForSelector('#try-task option[value="drawer-open"]', { state: 'attached' });
await page.selectOption('#try-task', 'drawer-open');
await page.fill('#try-seed', '7');
await page.click('#try-render');
await page.waitForFunction(() => document.querySelectorAll('#try-views img').length === 2 &&
                                  [...document.querySelectorAll('#try-views img')].every((i) => i.naturalWidth > 0), null, { timeout: 10000 });
check(true, 'the rendered front and wrist frames show');
await page.fill('#try-command', 'open the drawer carefully');
await page.locator('#try-keep').evaluate((el) => { el.value = '0.5'; el.dispatchEvent(new Event('input', { bubbles: true })); });
await page.click('#try-run');
await page.waitForSelector('#overlay-img', { timeout: 15000 });
const ow = await page.waitForFunction(() => { const i = document.querySelector('#overlay-img'); return i && i.complete && i.naturalWidth > 0 ? i.naturalWidth : null; },
                                      null, { timeout: 10000 }).then((hnd) => hnd.jsonValue()).catch(() => 0);
check(ow > 0, 'the kept-token overlay image loads', ow);
const model = (await getJson('/v1/model')).body;
const chunk = await page.locator('#action-chunk tbody tr').evaluateAll((rs) => rs.map((r) => [...r.querySelectorAll('td')].map((td) => Number(td.textContent))));
check(chunk.length === model.action.chunk && chunk.every((r) => r.length === model.action.dim && r.every((v) => v >= -1 && v <= 1)),
      `the action chunk table has ${model.action.chunk} × ${model.action.dim} values in [-1, 1]`, JSON.stringify(chunk));
const parsed = await page.locator('#parsed').textContent();
check(parsed.includes('open the drawer') && parsed.includes('carefully') && parsed.includes('words') && parsed.includes('0.70'), 'the parsed command shows the task, the matched word, the source and the weights', parsed);
const pruning = await page.locator('#pruning').textContent();
const half = Math.round(model.tokens.total * 0.5);
check(pruning.includes(`k = ${half} of ${model.tokens.total}`), `k / total tokens at keep 0.5 (${half}/${model.tokens.total})`, pruning);
await shot('try');
// A slider move schedules a run 300 ms later; leaving the view before it fires must not throw.
await page.locator('#try-keep').evaluate((el) => { el.value = '0.6'; el.dispatchEvent(new Event('input', { bubbles: true })); });
await page.goto(base + '/#/model');
await page.waitForTimeout(500);

// ---- 6. training: the no-logs notice, then curves once the run has a metrics file ----
await page.goto(base + '/#/training');
check((await getJson('/v1/training')).status === 404, '/v1/training is 404 before the run has logs');
await page.waitForSelector('#training-none', { timeout: 5000 });
check((await page.locator('#training-none').textContent()).includes('No training logs for this checkpoint'), 'a 404 from /v1/training shows "no training logs"');
await shot('training-none');
// A GRPO-shaped log of 30 updates: what `sieve train grpo` writes, one JSON object a line.
const lines = [];
for (let s = 1; s <= 30; ++s)
  lines.push(JSON.stringify({ step: s, update: 'replay', approx_kl: 0.004 + 0.0002 * s, rollout_success: Math.min(1, 0.2 + 0.02 * s),
                              loss: 0.3 - 0.005 * s, clip_fraction: 0.05, return_efficiency: 8 + 0.1 * s,
                              lr: 3e-4 * Math.pow(0.9, s), dagger_round: Math.floor(s / 10) }));
writeFileSync(join(runDir, 'metrics.jsonl'), lines.join('\n') + '\n');
await page.goto(base + '/#/model');
await page.goto(base + '/#/training');
await page.waitForSelector('#training-charts svg', { timeout: 5000 });
const charts = await page.locator('#training-charts svg').evaluateAll((ss) => ss.map((s) => s.querySelector('.title').textContent));
check(charts.length === 4 && /KL/.test(charts[0]) && /success/.test(charts[1]) && /return/.test(charts[2]) && charts[3] === 'loss',
      'curves of approximate KL, success, returns and loss, in that order', charts);
const dots = await page.locator('#training-charts svg').first().locator('circle').count();
check(dots === 30, 'each curve has one point per metrics line', dots);
const lastKl = await page.locator('#training-charts svg').first().getAttribute('aria-label');
check(lastKl.includes('last 0.010 at training step 30'), 'the KL curve ends at the last line\'s value', lastKl);
const axisText = async (sel) => page.locator(sel).evaluate((s) => [...s.querySelectorAll('.axis text')].map((t) => t.textContent));
const successAxis = await axisText('#training-charts svg:nth-of-type(2)');
check(successAxis.includes('success rate (0 to 1)') && successAxis.includes('training step'), 'the success curve names its axes and units', successAxis.join('|'));
const successTicks = (await page.locator('#training-charts svg:nth-of-type(2) .axis text[text-anchor=end]').allTextContents())
  .map(Number).filter((v) => !Number.isNaN(v));  // the y axis's tick labels
check(Math.min(...successTicks) >= 0 && Math.max(...successTicks) <= 1 && successTicks.includes(1), 'the success axis is clamped to [0, 1]', successTicks.join(','));
await page.locator('details summary').click();
const other = page.locator('details svg.line-chart');
const otherTitles = await other.evaluateAll((ss) => ss.map((s) => s.querySelector('.title').textContent));
const lrChart = other.nth(otherTitles.indexOf('lr')), roundChart = other.nth(otherTitles.indexOf('dagger_round'));
const lrAxis = await lrChart.evaluate((s) => [...s.querySelectorAll('.axis text')].map((t) => t.textContent));
check(lrAxis.includes('learning rate (log scale)') && lrAxis.some((t) => /e-/.test(t)), 'the learning rate is drawn on a log scale', lrAxis.join('|'));
const roundPath = await roundChart.locator('path.series').getAttribute('d');
check(/H[\d.]+V/.test(roundPath) && !roundPath.includes('L'), 'a counter (dagger_round) is drawn as steps', roundPath.slice(0, 80));
await shot('training');
await page.goto(base + '/#/model');
await page.waitForSelector('#model-card');
check((await page.locator('#model-card').textContent()).includes(model.hash), 'the model card shows the checkpoint hash');
check(!/\b1 workers\b/.test(await page.locator('#model-card').textContent()), 'the model card says "1 worker", not "1 workers"');
check(await page.locator('#model-evaluations').getAttribute('href') === '#/jobs', 'the model card links to its evaluation jobs');
await shot('model');

// ---- 7. a server error is shown; cancelling a job ----
await page.goto(base + '/#/jobs');
await page.waitForSelector('#grid-form input[name=task]');
await page.check('#grid-form input[name=task][value="drawer-open"]');
await page.fill('#f-episodes', '0');
await page.click('#f-submit');
await page.waitForSelector('#errors .error', { timeout: 5000 });
const errText = await page.locator('#errors .error').first().textContent();
const refused = await fetch(base + '/v1/evaluations', { method: 'POST', headers: { ...auth, 'Content-Type': 'application/json' },
                                                       body: JSON.stringify({ tasks: ['drawer-open'], episodes: 0 }) }).then((r) => r.json());
check(/POST \/v1\/evaluations — 4\d\d /.test(errText) && errText.includes(refused.error.message), 'a refused grid shows the server\'s error message', errText);
await page.fill('#f-episodes', '50');
await page.check('#f-video-failures');
await page.click('#f-submit');
await page.waitForURL(/#\/jobs\/e-/, { timeout: 10000 });
const cancelId = decodeURIComponent(page.url().split('#/jobs/')[1]);
check(cancelId !== jobId, 'a second job was created', cancelId);
const failGrid = (await getJson(`/v1/evaluations/${cancelId}`)).body.grid;
check(failGrid.video_failures === true && failGrid.videos === 0, 'the form asks for videos of every failure', JSON.stringify(failGrid));
await page.click('#cancel-job', { timeout: 10000 });
await page.waitForSelector('#job-status.cancelled, #job-status.done', { timeout: 20000 });
const cancelled = (await getJson(`/v1/evaluations/${cancelId}`)).body;
check(cancelled.status === 'cancelled', 'the cancel button cancels the job', cancelled.status);
await page.goto(base + '/#/jobs');
await page.waitForSelector(`tr[data-job="${cancelId}"] .status.cancelled`, { timeout: 5000 });
await page.waitForSelector(`tr[data-job="${jobId}"] .status.done`, { timeout: 5000 });
check(true, 'the job list shows both jobs with their status');
check((await page.locator(`tr[data-job="${jobId}"] .job-policy`).textContent()).includes("this server's model"), 'the job list names a local job\'s policy');
await shot('jobs');

// ---- 8. a remote policy: the server evaluates its own /v1/act over HTTP, with the key as a header ----
await page.check('#grid-form input[name=task][value="drawer-open"]');
await page.fill('#f-episodes', '2');
await page.fill('#f-videos', '0');
await page.fill('#f-name', 'remote job');
await page.fill('#f-policy-url', base);
await page.selectOption('#f-policy-protocol', 'sieve');
await page.fill('#f-policy-header', 'Authorization: Bearer ' + KEY);
await page.click('#f-submit');
await page.waitForURL(/#\/jobs\/e-/, { timeout: 10000 });
const remoteId = decodeURIComponent(page.url().split('#/jobs/')[1]);
check(remoteId !== jobId && remoteId !== cancelId, 'the form created a remote job', remoteId);
await page.waitForSelector('#job-status.done, #job-status.failed', { timeout: 300000 });
const remote = (await getJson(`/v1/evaluations/${remoteId}`)).body;
check(remote.status === 'done', 'the remote job finished', `${remote.status} ${remote.error}`);
check(remote.policy && remote.policy.kind === 'remote' && remote.policy.url === base, 'the job records its remote policy', JSON.stringify(remote.policy));
check(!JSON.stringify(remote).includes(KEY), 'the job JSON holds no header value');
const policyText = await page.locator('#job-policy').textContent();
check(policyText.includes(base) && policyText.includes('sieve protocol'), 'the job page names the remote policy and its protocol', policyText);
const remoteCells = remote.results.cells;
check(remoteCells.length === 1 && remoteCells[0].episodes + remoteCells[0].policy_errors === 2 && remote.results.policy_errors === 0,
      'the remote job\'s cell has its 2 episodes and no policy error', JSON.stringify(remoteCells));
const shown = await page.locator('#table-success tbody tr[data-task="drawer-open"] td').first();
check(Number(await shown.getAttribute('data-n')) === remoteCells[0].episodes && Number(await shown.getAttribute('data-s')) === remoteCells[0].successes,
      'the remote job\'s success cell equals its results');
check(await page.locator('#front-one-point').count() === 1, 'a one-preference job says its front has one point');
await shot('remote-job');
await page.goto(base + '/#/jobs');
await page.waitForSelector(`tr[data-job="${remoteId}"] .job-policy`, { timeout: 5000 });
check((await page.locator(`tr[data-job="${remoteId}"] .job-policy`).textContent()).includes(base), 'the job list shows the remote policy\'s URL');

// ---- 9. a phone: every view fits 390 px; wide tables scroll in their own box, with a cue ----
await page.setViewportSize({ width: 390, height: 844 });
await page.goto(base + '/#/jobs');
await page.waitForSelector(`tr[data-job="${jobId}"]`, { timeout: 5000 });
await page.waitForTimeout(200);
check(await page.locator('#job-list .table-wrap').evaluate((b) => b.classList.contains('overflows') && b.scrollWidth > b.clientWidth),
      'on a phone the job list scrolls inside its box and says so');
const seedBox = await page.locator('#f-seed').boundingBox();
check(seedBox && seedBox.width >= 120, 'the form\'s inputs keep a usable width', JSON.stringify(seedBox));
check(await page.locator(`tr[data-job="${jobId}"] td:last-child`).evaluate((td) => td.closest('.table-wrap') !== null),
      'the job list\'s last columns (Cancel) are inside the scrolling box');
await shot('phone-jobs');
await page.goto(base + `/#/jobs/${jobId}`);
await page.waitForSelector('svg.pareto-compare', { timeout: 10000 });
await page.waitForTimeout(200);
await shot('phone-job');
await page.goto(base + '/#/try?' + new URLSearchParams({ task: 'drawer-open', seed: '3', perturbation: 'none' }).toString());
await page.waitForSelector('#try-views img', { timeout: 10000 });
await page.fill('#try-command', 'open the drawer very carefully');
await page.click('#try-run');
await page.waitForSelector('#overlay-img', { timeout: 10000 });
const cards = await page.locator('main > .cols > section.card').evaluateAll((cs) => cs.map((c) => c.getBoundingClientRect().x));
check(cards.length === 2 && cards[0] === cards[1], 'try-it stacks its two panels in one column on a phone', JSON.stringify(cards));
const parsedWidth = await page.locator('#parsed dd').first().evaluate((d) => d.getBoundingClientRect().width);
check(parsedWidth > 200, 'the parsed command\'s values are not squeezed into a sliver', parsedWidth);
const viewLabels = await page.locator(".overlay-labels span").allTextContents();
check(JSON.stringify(viewLabels) === JSON.stringify(model.cameras.map((c) => c.name)), "the overlay names its views (front, wrist)", viewLabels.join(","));
check(/looked at \d+ of \d+ patches/.test(await page.locator('#overlay-hint').textContent()), 'the overlay hint speaks of patches, not headers');
await shot('phone-try');
await page.goto(base + '/#/training');
await page.waitForSelector('#training-charts svg', { timeout: 5000 });
const chartX = await page.locator('#training-charts svg').evaluateAll((ss) => ss.map((s) => Math.round(s.getBoundingClientRect().x)));
check(new Set(chartX).size === 1, 'training curves are one a row on a phone', JSON.stringify(chartX));
await shot('phone-training');
await page.goto(base + '/#/model');
await page.waitForSelector('#model-card');
const cardWidth = await page.locator('#model-card').evaluate((d) => d.getBoundingClientRect().right);
check(cardWidth <= 390, 'the model card fits the phone', cardWidth);
const hashLines = await page.locator('#model-card dd.mono').first().evaluate((d) => Math.round(d.getBoundingClientRect().height / parseFloat(getComputedStyle(d).lineHeight || '20')));
check(hashLines <= 3, 'the checkpoint hash wraps onto a few lines, not a character per line', hashLines);
await shot('phone-model');
await page.setViewportSize({ width: 1280, height: 800 });

check(pageErrors.length === 0, 'no script errors in the page', pageErrors.join('\n'));
// A browser asks for /favicon.ico (a 404 in every console) unless the page names its icon;
// headless Chromium does not ask, so the test checks the page itself.
check(await page.evaluate(() => !!document.querySelector('link[rel="icon"]')), 'the page names its icon (no /favicon.ico request)');
await finish(failures ? 1 : 0);
