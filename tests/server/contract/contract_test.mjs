// Contract test: lints api/openapi.yaml, starts the built `sieve serve` on a free port with an
// API key and an untrained policy, polls readiness, and validates the status, content type
// and body of every response - errors included - against the OpenAPI document with ajv.
// It ends with SIGTERM and checks the graceful exit. Exit 77 (skip) without node_modules.
//
//   node contract_test.mjs path/to/sieve path/to/api/openapi.yaml
import { spawn, spawnSync } from "node:child_process";
import { deflateSync } from "node:zlib";
import { existsSync, mkdtempSync, readFileSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { createRequire } from "node:module";

const here = dirname(fileURLToPath(import.meta.url));
const [sieveBin, specPath] = process.argv.slice(2);
if (!sieveBin || !specPath) {
  console.error("usage: node contract_test.mjs SIEVE_BIN OPENAPI_YAML");
  process.exit(2);
}
const require = createRequire(join(here, "package.json"));
let Ajv, yaml;
try {
  Ajv = require("ajv");
  yaml = require("js-yaml");
} catch (e) {
  console.log("SKIP: node modules missing (run `npm ci` in tests/server/contract)");
  process.exit(77);
}

let failures = 0, checks = 0;
const fail = (msg) => { failures++; console.error("FAIL " + msg); };

// ---- 1. lint ----
const redocly = join(here, "node_modules", ".bin", "redocly");
if (existsSync(redocly)) {
  const r = spawnSync(redocly, ["lint", specPath], { encoding: "utf8" });
  checks++;
  if (r.status !== 0) fail("redocly lint:\n" + r.stdout + r.stderr);
  else console.log("ok redocly lint");
}

// ---- 2. the schema, converted from OpenAPI 3.0 to JSON Schema for ajv ----
const spec = yaml.load(readFileSync(specPath, "utf8"));
function toJsonSchema(node) {
  if (Array.isArray(node)) return node.map(toJsonSchema);
  if (node === null || typeof node !== "object") return node;
  const out = {};
  for (const [k, v] of Object.entries(node)) out[k] = toJsonSchema(v);
  if (out.nullable === true) {
    if (typeof out.type === "string") out.type = [out.type, "null"];
    else if (out.type === undefined && out.oneOf === undefined) { /* any */ }
    delete out.nullable;
  } else if (out.nullable === false) delete out.nullable;
  if (out.exclusiveMinimum === true) { out.exclusiveMinimum = out.minimum; delete out.minimum; }
  if (out.exclusiveMaximum === true) { out.exclusiveMaximum = out.maximum; delete out.maximum; }
  delete out.example;
  return out;
}
const ajv = new Ajv({ strict: false, allErrors: true, validateFormats: false });
ajv.addSchema({ $id: "openapi", components: { schemas: toJsonSchema(spec.components.schemas) } });
const deref = (obj) => {
  while (obj && obj.$ref) {
    const parts = obj.$ref.replace(/^#\//, "").split("/");
    obj = parts.reduce((o, p) => o[p], spec);
  }
  return obj;
};
function schemaFor(method, path, status, ctype) {
  const op = spec.paths[path]?.[method.toLowerCase()];
  // A method the route does not have: the generic error shape with 405.
  if (!op && spec.paths[path] && status === 405 && ctype.startsWith("application/json"))
    return { schema: { $ref: "#/components/schemas/Error" } };
  if (!op) return { error: `${method} ${path} is not in the spec` };
  const resp = deref(op.responses[String(status)]);
  if (!resp) return { error: `${method} ${path}: status ${status} is not documented` };
  const media = ctype.split(";")[0].trim();
  const content = resp.content?.[media];
  if (!content) return { error: `${method} ${path} ${status}: content type ${media} is not documented` };
  return { schema: toJsonSchema(content.schema) };
}
function rewriteRefs(s) {
  return JSON.parse(JSON.stringify(s).replaceAll('"#/components/', '"openapi#/components/'));
}

// ---- 3. start the server ----
const tmp = mkdtempSync(join(tmpdir(), "sieve-contract-"));
const KEY = "contract-test-key";
writeFileSync(join(tmp, "keys"), "# test key\n" + KEY + "\n");
const proc = spawn(sieveBin, ["serve", "--init-random", "--port", "0", "--api-key-file", join(tmp, "keys"),
  "--max-body-mb", "1", "--data-dir", join(tmp, "data"), "--eval-queue", "2", "--allow-policy-host", "127.0.0.1"],
  { stdio: ["ignore", "pipe", "pipe"] });
let stderr = "";
proc.stderr.on("data", (d) => { stderr += d; });
const port = await new Promise((resolve, reject) => {
  let out = "";
  const t = setTimeout(() => reject(new Error("no listening line in 30 s; stderr:\n" + stderr)), 30000);
  proc.stdout.on("data", (d) => {
    out += d;
    const m = out.match(/listening on http:\/\/127\.0\.0\.1:(\d+)/);
    if (m) { clearTimeout(t); resolve(Number(m[1])); }
  });
  proc.on("exit", (c) => reject(new Error("server exited early: " + c + "\n" + stderr)));
});
const base = `http://127.0.0.1:${port}`;
const auth = { Authorization: `Bearer ${KEY}` };

async function call(name, method, path, { body, headers = {}, expect, specPath: sp } = {}) {
  const res = await fetch(base + path, { method, body, headers });
  const buf = Buffer.from(await res.arrayBuffer());
  const ctype = res.headers.get("content-type") || "";
  checks++;
  if (expect !== undefined && res.status !== expect) {
    fail(`${name}: status ${res.status}, expected ${expect}: ${buf.toString().slice(0, 300)}`);
    return { res, buf };
  }
  const { schema, error } = schemaFor(method, sp || path, res.status, ctype);
  if (error) { fail(`${name}: ${error}`); return { res, buf }; }
  let data = buf;
  if (ctype.startsWith("application/json")) {
    try { data = JSON.parse(buf.toString()); } catch (e) { fail(`${name}: body is not JSON`); return { res, buf }; }
    const validate = ajv.compile(rewriteRefs(schema));
    if (!validate(data)) fail(`${name}: body does not match the schema: ${ajv.errorsText(validate.errors)}\n${buf.toString().slice(0, 400)}`);
  }
  return { res, buf, data };
}

// Minimal PNG encoder (RGB, 8-bit).
const crcTable = Array.from({ length: 256 }, (_, n) => { let c = n; for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1; return c >>> 0; });
const crc32 = (b) => { let c = 0xffffffff; for (const x of b) c = crcTable[(c ^ x) & 0xff] ^ (c >>> 8); return (c ^ 0xffffffff) >>> 0; };
function chunk(type, data) {
  const len = Buffer.alloc(4); len.writeUInt32BE(data.length);
  const td = Buffer.concat([Buffer.from(type), data]);
  const crc = Buffer.alloc(4); crc.writeUInt32BE(crc32(td));
  return Buffer.concat([len, td, crc]);
}
function png(w, h, seed = 0) {
  const raw = Buffer.alloc((w * 3 + 1) * h);
  for (let y = 0; y < h; y++) for (let x = 0; x < w * 3; x++) raw[y * (w * 3 + 1) + 1 + x] = (x * 5 + y * 3 + seed) & 255;
  const ihdr = Buffer.alloc(13); ihdr.writeUInt32BE(w, 0); ihdr.writeUInt32BE(h, 4); ihdr[8] = 8; ihdr[9] = 2;
  return Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]), chunk("IHDR", ihdr), chunk("IDAT", deflateSync(raw)), chunk("IEND", Buffer.alloc(0))]);
}
function fakePngHeader(w, h) {
  const ihdr = Buffer.alloc(13); ihdr.writeUInt32BE(w, 0); ihdr.writeUInt32BE(h, 4); ihdr[8] = 8; ihdr[9] = 2;
  return Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]), chunk("IHDR", ihdr), Buffer.from("garbage!")]);
}
const front = png(64, 64, 1), wrist = png(64, 64, 2);
const json = (o) => ({ body: JSON.stringify(o), headers: { ...auth, "Content-Type": "application/json" } });
const actBody = (extra = {}) => ({ instruction: "open the drawer carefully", images: { front: front.toString("base64"), wrist: wrist.toString("base64") }, state: [0, 0.5, 0.2, 1], ...extra });

try {
  // ---- 4. readiness (503s before ready are validated too) ----
  await call("health", "GET", "/v1/health", { expect: 200 });
  const t0 = Date.now();
  while (true) {
    const { res } = await call("ready poll", "GET", "/v1/ready");
    if (res.status === 200) break;
    if (Date.now() - t0 > 60000) throw new Error("not ready after 60 s");
    await new Promise((r) => setTimeout(r, 100));
  }

  // ---- 5. successful routes ----
  const { data: model } = await call("model", "GET", "/v1/model", { headers: auth, expect: 200 });
  if (model && model.tokens.total !== 128) fail("model: expected 128 tokens");
  const { data: a1 } = await call("act json", "POST", "/v1/act", { ...json(actBody({ keep_ratio: 0.5, request_id: "c-1", seed: 3 })), expect: 200 });
  if (a1) {
    if (a1.request_id !== "c-1") fail("act: request id not echoed");
    if (a1.pruning.k !== 64) fail("act: keep 0.5 should keep 64 of 128");
    if (a1.instruction.task !== "open the drawer") fail("act: task instruction " + a1.instruction.task);
    if (a1.preference.source !== "words" || Math.abs(a1.preference.weights[0] - 0.3) > 1e-9) fail("act: preference");
  }
  await call("act keep_tokens", "POST", "/v1/act", { ...json(actBody({ keep_tokens: 10 })), expect: 200 });
  await call("act latency budget", "POST", "/v1/act", { ...json(actBody({ latency_budget_ms: 50 })), expect: 200 });
  await call("act sampled", "POST", "/v1/act", { ...json(actBody({ deterministic: false, seed: 1 })), expect: 200 });
  await call("act preference object", "POST", "/v1/act", { ...json(actBody({ preference: { efficiency: 2, safety: 1 } })), expect: 200 });
  await call("act override words", "POST", "/v1/act", { ...json(actBody({ instruction: "press the button [w=0.1,0.9]" })), expect: 200 });
  await call("act raw pixels", "POST", "/v1/act", { ...json({ instruction: "press the button", images: { front: { data: Buffer.alloc(64 * 64 * 3, 9).toString("base64"), shape: [64, 64, 3], dtype: "uint8" } } }), expect: 200 });
  await call("act resize", "POST", "/v1/act", { ...json({ instruction: "press the button", images: { front: png(96, 80).toString("base64") }, resize: true }), expect: 200 });
  await call("act data url", "POST", "/v1/act", { ...json({ instruction: "press the button", images: { front: "data:image/png;base64," + front.toString("base64") } }), expect: 200 });
  const fd = new FormData();
  fd.append("front", new Blob([front], { type: "image/png" }), "front.png");
  fd.append("wrist", new Blob([wrist], { type: "image/png" }), "wrist.png");
  fd.append("instruction", "press the button quickly");
  fd.append("keep_ratio", "0.45");
  const { data: mp } = await call("act multipart", "POST", "/v1/act", { body: fd, headers: auth, expect: 200 });
  if (mp && mp.pruning.k !== 57) fail("multipart: keep 0.45 of 128 should be 57, got " + mp.pruning.k);
  const fd2 = new FormData();
  fd2.append("front", new Blob([front], { type: "image/png" }), "front.png");
  fd2.append("instruction", "press the button");
  const { res: ovr, buf: ov } = await call("overlay", "POST", "/v1/act/overlay", { body: fd2, headers: auth, expect: 200 });
  if (ovr.status === 200 && ov.subarray(1, 4).toString() !== "PNG") fail("overlay: not a PNG");
  const img = { __numpy__: Buffer.alloc(224 * 224 * 3, 100).toString("base64"), dtype: "|u1", shape: [224, 224, 3] };
  const ovla = { image: img, instruction: "open the drawer", unnorm_key: "bridge_orig" };
  const { data: o1 } = await call("openvla", "POST", "/act", { ...json(ovla), expect: 200 });
  if (o1 && (o1.dtype !== "<f4" || o1.shape[0] !== 4)) fail("openvla: wrong array");
  const { data: o2 } = await call("openvla encoded", "POST", "/act", { ...json({ encoded: JSON.stringify(ovla) }), expect: 200 });
  if (o2 && typeof o2 !== "string") fail("openvla encoded: answer must be a JSON string");
  await call("openvla chunk", "POST", "/act", { ...json({ ...ovla, return_chunk: true }), expect: 200 });
  const { buf: metricsText } = await call("metrics", "GET", "/metrics", { headers: auth, expect: 200 });
  await call("dashboard", "GET", "/", { expect: 200 });
  await call("openapi", "GET", "/v1/openapi.yaml", { expect: 200 });
  const promtool = spawnSync("promtool", ["check", "metrics"], { input: metricsText, encoding: "utf8" });
  if (promtool.error) console.log("note: promtool not found; metrics format not checked");
  else { checks++; if (promtool.status !== 0) fail("promtool check metrics:\n" + promtool.stdout + promtool.stderr); else console.log("ok promtool check metrics"); }

  // ---- 5b. evaluation jobs, renders, tasks, training curves, dashboard assets ----
  const { data: tasks } = await call("tasks", "GET", "/v1/tasks", { headers: auth, expect: 200 });
  if (tasks && (tasks.suites.mw8?.length !== 8 || !tasks.tasks.some((t) => t.name === "drawer-open" && t.instruction)))
    fail("tasks: mw8 should list 8 tasks with instructions");
  const { data: rend } = await call("render", "POST", "/v1/render", { ...json({ task: "drawer-open", seed: 7, perturbation: "light:2" }), expect: 200 });
  if (rend) {
    if (rend.instruction !== "open the drawer") fail("render: instruction " + rend.instruction);
    // The rendered frames are exactly what /v1/act takes.
    await call("act on a render", "POST", "/v1/act", { ...json({ instruction: rend.instruction + " carefully", images: rend.images, state: rend.state }), expect: 200 });
    const { data: again } = await call("render again", "POST", "/v1/render", { ...json({ task: "drawer-open", seed: 7, perturbation: "light:2" }), expect: 200 });
    if (again && again.images.front !== rend.images.front) fail("render: the same seed gave other pixels");
  }
  await call("training without a run", "GET", "/v1/training", { headers: auth, expect: 404 });
  await call("dashboard asset", "GET", "/dashboard/index.html", { expect: 200, specPath: "/dashboard/{file}" });
  const grid = { name: "contract", tasks: ["button-press"], episodes: 2, videos: 1, overlay: true, preferences: ["rapidly", [0.2, 0.8]], seed: 5 };
  const { data: job, res: jobRes } = await call("create evaluation", "POST", "/v1/evaluations", { ...json(grid), expect: 202 });
  if (job) {
    const jp = "/v1/evaluations/{id}";
    if (jobRes.headers.get("location") !== "/v1/evaluations/" + job.id) fail("create evaluation: Location header");
    if (job.progress.total !== 4 || job.grid.preferences[1].w[0] !== 0.2) fail("create evaluation: grid " + JSON.stringify(job.grid));
    // Polls a job (each answer checked against the schema) until it ends or 90 s pass.
    const waitJob = async (first, what) => {
      let j = first;
      const t1 = Date.now();
      while (j && (j.status === "queued" || j.status === "running")) {
        if (Date.now() - t1 > 90000) { fail(what + " did not finish in 90 s"); break; }
        await new Promise((r) => setTimeout(r, 250));
        ({ data: j } = await call("poll " + what, "GET", "/v1/evaluations/" + first.id, { headers: auth, expect: 200, specPath: jp }));
      }
      return j;
    };
    const j = await waitJob(job, "evaluation");
    if (j && (j.status !== "done" || j.progress.done !== 4 || j.results.cells.length !== 2 ||
              j.results.cells.some((c) => c.episodes !== 2) || j.results.fronts[0].points.length !== 2))
      fail("evaluation results: " + JSON.stringify(j).slice(0, 600));
    const st = j?.results?.preference_steps;
    if (j && (st?.length !== 1 || st[0].from !== "rapidly" || st[0].pairs !== 2 || st[0].mean.length !== 2))
      fail("evaluation results: the step between the two preferences " + JSON.stringify(st));
    const { data: eps } = await call("episodes", "GET", `/v1/evaluations/${job.id}/episodes`, { headers: auth, expect: 200, specPath: jp + "/episodes" });
    const withVideo = (eps?.episodes || []).filter((e) => e.video).map((e) => e.n);
    if (JSON.stringify(withVideo) !== "[0,2]") fail("episodes: videos for " + JSON.stringify(withVideo) + ", expected [0,2]");
    const vp = jp + "/episodes/{n}/video";
    const { res: vr, buf: vb } = await call("video", "GET", `/v1/evaluations/${job.id}/episodes/0/video`, { headers: auth, expect: 200, specPath: vp });
    if (vr.status === 200 && (vb.subarray(0, 4).toString("hex") !== "1a45dfa3" || !vb.includes("V_VP8") ||
                              Number(vr.headers.get("content-length")) !== vb.length))
      fail("video: not a VP8 WebM with its Content-Length");
    await call("no video", "GET", `/v1/evaluations/${job.id}/episodes/1/video`, { headers: auth, expect: 404, specPath: vp });
    await call("no episode", "GET", `/v1/evaluations/${job.id}/episodes/999/video`, { headers: auth, expect: 404, specPath: vp });
    await call("bad episode number", "GET", `/v1/evaluations/${job.id}/episodes/x1/video`, { headers: auth, expect: 404, specPath: vp });
    const { buf: csv } = await call("csv", "GET", `/v1/evaluations/${job.id}/results.csv`, { headers: auth, expect: 200, specPath: jp + "/results.csv" });
    if (csv && csv.toString().trim().split("\n").length !== 3) fail("csv: expected a header and 2 rows");
    const { data: list } = await call("list evaluations", "GET", "/v1/evaluations", { headers: auth, expect: 200 });
    if (list && list.evaluations[0]?.id !== job.id) fail("list: newest job first");
    const { data: del } = await call("cancel a finished job", "DELETE", "/v1/evaluations/" + job.id, { headers: auth, expect: 200, specPath: jp });
    if (del && del.status !== "done") fail("cancel of a finished job changed it to " + del.status);
    // A remote policy: this server's own /v1/act over loopback, the key as a header. Every
    // answer (the job with its stored policy, its results, its episodes) against the schema.
    const remoteGrid = { name: "remote", tasks: ["button-press"], episodes: 2,
                         policy: { url: `http://127.0.0.1:${port}`, protocol: "sieve", headers: { Authorization: "Bearer " + KEY }, timeout_ms: 20000 } };
    const { data: rj } = await call("create remote evaluation", "POST", "/v1/evaluations", { ...json(remoteGrid), expect: 202 });
    if (rj) {
      const r = await waitJob(rj, "remote evaluation");
      if (r && (r.status !== "done" || r.policy.kind !== "remote" || r.grid.policy.credentials !== true ||
                r.results.policy_errors !== 0 || JSON.stringify(r).includes(KEY)))
        fail("remote evaluation: " + JSON.stringify(r).slice(0, 600));
      await call("remote episodes", "GET", `/v1/evaluations/${rj.id}/episodes`, { headers: auth, expect: 200, specPath: jp + "/episodes" });
    }
    // Queue limit (--eval-queue 2): a big job runs, two wait, the next is refused; all cancelled.
    const big = { suite: "all", episodes: 50 };
    const ids = [];
    let saw429 = false;
    for (let i = 0; i < 4 && !saw429; i++) {
      const { res, data } = await call("queue " + i, "POST", "/v1/evaluations", json(big));
      if (res.status === 202) ids.push(data.id);
      else if (res.status === 429) saw429 = res.headers.get("retry-after") !== null;
      else fail("queue " + i + ": status " + res.status);
    }
    if (!saw429) fail("queue: no 429 with Retry-After past --eval-queue 2");
    for (const id of ids) {
      const { data: c } = await call("cancel", "DELETE", "/v1/evaluations/" + id, { headers: auth, expect: 200, specPath: jp });
      if (c && c.status !== "cancelled") fail("cancel: status " + c.status);
    }
  }

  // ---- 6. errors, each validated against the documented error response ----
  const errs = [
    ["no key", "GET", "/v1/model", {}, 401],
    ["wrong key", "GET", "/v1/model", { headers: { Authorization: "Bearer nope" } }, 401],
    ["metrics no key", "GET", "/metrics", {}, 401],
    ["act no key", "POST", "/v1/act", { body: "{}", headers: { "Content-Type": "application/json" } }, 401],
    ["malformed json", "POST", "/v1/act", { body: "{\"instruction\":", headers: { ...auth, "Content-Type": "application/json" } }, 400],
    ["wrong type", "POST", "/v1/act", json(actBody({ instruction: 7 })), 400],
    ["negative keep", "POST", "/v1/act", json(actBody({ keep_ratio: -1 })), 400],
    ["huge keep", "POST", "/v1/act", json(actBody({ keep_ratio: 1e300 })), 400],
    ["empty instruction", "POST", "/v1/act", json(actBody({ instruction: "" })), 400],
    ["bad base64", "POST", "/v1/act", json(actBody({ images: { front: "%%%" } })), 400],
    ["unknown field", "POST", "/v1/act", json(actBody({ keep: 1 })), 400],
    ["undecodable image", "POST", "/v1/act", json(actBody({ images: { front: Buffer.from("junk").toString("base64") } })), 422],
    ["png header garbage", "POST", "/v1/act", json(actBody({ images: { front: fakePngHeader(64, 64).toString("base64") } })), 422],
    ["20000x20000", "POST", "/v1/act", json(actBody({ images: { front: fakePngHeader(20000, 20000).toString("base64") } })), 422],
    ["wrong size", "POST", "/v1/act", json(actBody({ images: { front: png(32, 32).toString("base64") } })), 422],
    ["unknown camera", "POST", "/v1/act", json(actBody({ images: { side: front.toString("base64") } })), 422],
    ["text/plain", "POST", "/v1/act", { body: "hello", headers: { ...auth, "Content-Type": "text/plain" } }, 415],
    ["too large", "POST", "/v1/act", { body: "x".repeat(2 << 20), headers: { ...auth, "Content-Type": "application/json" } }, 413],
    ["overlay bad", "POST", "/v1/act/overlay", json({ instruction: "x" }), 400],
    ["openvla bad", "POST", "/act", json({ encoded: 5 }), 400],
    ["openvla text", "POST", "/act", { body: "{}", headers: { ...auth, "Content-Type": "text/plain" } }, 415],
    ["GET act", "GET", "/v1/act", { headers: auth }, 405, "/v1/act"],
    ["DELETE health", "DELETE", "/v1/health", {}, 405],
    ["evaluation no key", "POST", "/v1/evaluations", { body: "{}", headers: { "Content-Type": "application/json" } }, 401],
    ["evaluation malformed", "POST", "/v1/evaluations", { body: "{\"suite\":", headers: { ...auth, "Content-Type": "application/json" } }, 400],
    ["evaluation unknown field", "POST", "/v1/evaluations", json({ suite: "mw8", workers: 9 }), 400],
    ["evaluation no tasks", "POST", "/v1/evaluations", json({ episodes: 2 }), 400],
    ["evaluation unknown task", "POST", "/v1/evaluations", json({ tasks: ["fly-to-moon"] }), 422],
    ["evaluation bad perturbation", "POST", "/v1/evaluations", json({ suite: "mw8", perturbations: ["fog:2"] }), 422],
    ["evaluation bad preference", "POST", "/v1/evaluations", json({ suite: "mw8", preferences: ["sideways"] }), 422],
    ["evaluation episodes 0", "POST", "/v1/evaluations", json({ suite: "mw8", episodes: 0 }), 422],
    ["evaluation policy host not allowed", "POST", "/v1/evaluations", json({ suite: "mw8", policy: { url: "http://10.0.0.1:8000" } }), 422],
    ["evaluation policy file URL", "POST", "/v1/evaluations", json({ suite: "mw8", policy: { url: "file:///etc/passwd" } }), 422],
    ["evaluation policy unknown field", "POST", "/v1/evaluations", json({ suite: "mw8", policy: { url: "http://127.0.0.1:1", verb: "GET" } }), 400],
    ["evaluation text/plain", "POST", "/v1/evaluations", { body: "{}", headers: { ...auth, "Content-Type": "text/plain" } }, 415],
    ["evaluation unknown id", "GET", "/v1/evaluations/e-0", { headers: auth }, 404, "/v1/evaluations/{id}"],
    ["cancel unknown id", "DELETE", "/v1/evaluations/e-0", { headers: auth }, 404, "/v1/evaluations/{id}"],
    ["cancel no key", "DELETE", "/v1/evaluations/e-0", {}, 401, "/v1/evaluations/{id}"],
    ["csv unknown id", "GET", "/v1/evaluations/e-0/results.csv", { headers: auth }, 404, "/v1/evaluations/{id}/results.csv"],
    ["episodes unknown id", "GET", "/v1/evaluations/e-0/episodes", { headers: auth }, 404, "/v1/evaluations/{id}/episodes"],
    ["video unknown id", "GET", "/v1/evaluations/e-0/episodes/0/video", { headers: auth }, 404, "/v1/evaluations/{id}/episodes/{n}/video"],
    ["DELETE evaluations", "DELETE", "/v1/evaluations", { headers: auth }, 405],
    ["render unknown task", "POST", "/v1/render", json({ task: "fly-to-moon" }), 422],
    ["render bad perturbation", "POST", "/v1/render", json({ task: "hammer", perturbation: "light:7" }), 422],
    ["render malformed", "POST", "/v1/render", { body: "[", headers: { ...auth, "Content-Type": "application/json" } }, 400],
    ["render unknown field", "POST", "/v1/render", json({ task: "hammer", size: 512 }), 400],
    ["render no key", "POST", "/v1/render", { body: "{}", headers: { "Content-Type": "application/json" } }, 401],
    ["tasks no key", "GET", "/v1/tasks", {}, 401],
    ["training no key", "GET", "/v1/training", {}, 401],
    ["dashboard traversal", "GET", "/dashboard/..%2F..%2FCMakeLists.txt", {}, 404, "/dashboard/{file}"],
    ["dashboard hidden", "GET", "/dashboard/.git", {}, 404, "/dashboard/{file}"],
    ["dashboard missing", "GET", "/dashboard/nope.js", {}, 404, "/dashboard/{file}"],
  ];
  for (const [name, method, path, opts, status, sp] of errs) {
    try {
      await call(name, method, path, { ...opts, expect: status, specPath: sp });
    } catch (e) {
      // A 413 may reset the connection before the client finished sending: still an answer?
      fail(`${name}: ${e.message}`);
    }
  }
  // Unknown routes are not in the spec; check the error shape by hand.
  const nf = await fetch(base + "/v1/nothing", { headers: auth });
  const nfBody = await nf.json();
  checks++;
  const errValidate = ajv.compile({ $ref: "openapi#/components/schemas/Error" });
  if (nf.status !== 404 || !errValidate(nfBody)) fail("404: " + JSON.stringify(nfBody));
  await call("health after errors", "GET", "/v1/health", { expect: 200 });
} catch (e) {
  fail("exception: " + e.stack);
}

// ---- 7. graceful shutdown ----
const code = await new Promise((resolve) => {
  const t = setTimeout(() => { proc.kill("SIGKILL"); resolve("timeout"); }, 15000);
  proc.on("exit", (c) => { clearTimeout(t); resolve(c); });
  proc.kill("SIGTERM");
});
checks++;
if (code !== 0) fail("SIGTERM: exit " + code + "\n" + stderr.slice(-2000));
console.log(`${checks - failures} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
