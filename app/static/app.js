// fourdeform dashboard: a job list, an upload form and a job page with a 3D viewer.
// Polls the API with ETags, so an idle page costs a 304 per poll.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const $ = (sel) => document.querySelector(sel);
const POLL_MS = 1500;

// ---------------------------------------------------------------- API with ETag polling
const etags = new Map();   // url -> [etag, body]

function headers(extra = {}) {
  const key = localStorage.getItem("fourdeform-api-key");
  return key ? { ...extra, "X-API-Key": key } : extra;
}

async function problemText(res) {
  try { const p = await res.json(); return p.detail || p.title || res.statusText; }
  catch { return res.statusText; }
}

async function getJSON(url) {
  const cached = etags.get(url);
  const res = await fetch(url, { headers: headers(cached ? { "If-None-Match": cached[0] } : {}) });
  if (res.status === 304 && cached) return { body: cached[1], changed: false };
  if (!res.ok) throw new Error(await problemText(res));
  const body = await res.json();
  const tag = res.headers.get("ETag");
  if (tag) etags.set(url, [tag, body]);
  return { body, changed: true };
}

async function post(url, options = {}) {
  const res = await fetch(url, { method: "POST", headers: headers(), ...options });
  if (!res.ok) throw new Error(await problemText(res));
  return res.status === 204 ? null : res.json();
}

// ---------------------------------------------------------------- views and routing
let timer = null;
function schedule(fn) { clearTimeout(timer); timer = setTimeout(fn, POLL_MS); }

function show(id) {
  for (const v of ["view-list", "view-new", "view-job"]) $("#" + v).hidden = v !== id;
}

function route() {
  clearTimeout(timer);
  viewer.stop();
  webhooks.stop();
  const hash = location.hash || "#/";
  const m = hash.match(/^#\/seq\/([0-9a-f]+)/);
  if (m) { show("view-job"); openJob(m[1]); }
  else if (hash.startsWith("#/new")) { show("view-new"); }
  else { show("view-list"); pollList(); }
}
window.addEventListener("hashchange", route);

const fmtTime = (iso) => new Date(iso).toLocaleString();  // the API gives the UTC offset
const fmtEta = (s) => s == null ? "" : s < 90 ? `${Math.round(s)} s left` : `${Math.round(s / 60)} min left`;

function plainError(status, error) {
  if (!error) return "";
  if (status === "failed") return `Training failed: ${error}`;
  return error;
}

// ---------------------------------------------------------------- job list
async function pollList() {
  const status = $("#status-filter").value;
  try {
    const { body, changed } = await getJSON(`/sequences?limit=100${status ? "&status=" + status : ""}`);
    if (changed) renderList(body.items);
  } catch (e) { console.warn(e); }
  if (!$("#view-list").hidden) schedule(pollList);
}
$("#status-filter").addEventListener("change", () => { clearTimeout(timer); pollList(); });

function renderList(items) {
  const tbody = $("#jobs tbody");
  tbody.replaceChildren();
  $("#jobs-empty").hidden = items.length > 0;
  for (const s of items) {
    const tr = document.createElement("tr");
    const pct = s.progress.percent ?? 0;
    tr.innerHTML = `
      <td class="id"><a href="#/seq/${s.id}">${s.id.slice(0, 8)}</a></td>
      <td>${s.keyframes.length} (${s.keyframes[0].kind})</td>
      <td><span class="badge ${s.status}">${s.status}</span></td>
      <td><div class="bar"><div style="width:${pct}%"></div></div>
          <span class="small muted">${pct.toFixed(0)}% ${s.status === "training" ? fmtEta(s.progress.eta_s) : ""}</span>
          ${s.error ? `<div class="small error">${escapeHtml(plainError(s.status, s.error))}</div>` : ""}</td>
      <td>${s.attempts}</td>
      <td class="small">${fmtTime(s.created_at)}</td>
      <td></td>`;
    const actions = tr.lastElementChild;
    if (s.status === "queued" || s.status === "training") {
      actions.append(button("Cancel", () => post(`/sequences/${s.id}/cancel`).then(refreshList)));
    }
    actions.append(button("Delete", () => del(s.id).then(refreshList), "danger"));
    tbody.append(tr);
  }
}

function refreshList() { etags.clear(); clearTimeout(timer); pollList(); }

function button(label, onClick, cls = "") {
  const b = document.createElement("button");
  b.textContent = label; if (cls) b.className = cls;
  b.addEventListener("click", (e) => { e.preventDefault(); onClick().catch((err) => alert(err.message)); });
  return b;
}

async function del(id) {
  if (!confirm("Delete this sequence and its model?")) return;
  const res = await fetch(`/sequences/${id}`, { method: "DELETE", headers: headers() });
  if (!res.ok && res.status !== 404) throw new Error(await problemText(res));
}

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

// ---------------------------------------------------------------- upload form
const drop = $("#drop");
let chosen = [];
function setFiles(list) {
  chosen = [...list];
  $("#file-list").replaceChildren(...chosen.map((f) => {
    const li = document.createElement("li"); li.textContent = `${f.name} (${(f.size / 1024).toFixed(0)} KB)`; return li;
  }));
}
$("#files").addEventListener("change", (e) => setFiles(e.target.files));
drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (e) => { e.preventDefault(); drop.classList.remove("over"); setFiles(e.dataTransfer.files); });

$("#upload-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  $("#upload-error").textContent = "";
  if (chosen.length < 2) { $("#upload-error").textContent = "Choose at least two keyframe files."; return; }
  const manifest = { options: { preset: $("#preset").value } };
  const times = $("#times").value.trim();
  if (times) manifest.times = times.split(/[\s,]+/).map(Number);
  if ($("#corr").value !== "estimate") manifest.correspondences = $("#corr").value;
  if ($("#fraction").value) manifest.correspondence_fraction = Number($("#fraction").value);
  if ($("#budget").value) manifest.options.budget_s = Number($("#budget").value);
  if ($("#webhook").value.trim()) manifest.webhook = { url: $("#webhook").value.trim() };
  const form = new FormData();
  for (const f of chosen) form.append("keyframes", f, f.name);
  form.append("manifest", JSON.stringify(manifest));
  $("#submit").disabled = true;
  try {
    const seq = await post("/sequences", { body: form });
    location.hash = `#/seq/${seq.id}`;
  } catch (err) {
    $("#upload-error").textContent = err.message;
  } finally { $("#submit").disabled = false; }
});

// ---------------------------------------------------------------- job page
let job = null;

async function openJob(id) {
  job = { id, seq: null };
  $("#job-title").textContent = `Sequence ${id.slice(0, 8)}`;
  $("#job-cancel").onclick = () => post(`/sequences/${id}/cancel`).catch((e) => alert(e.message));
  $("#job-delete").onclick = () => del(id).then(() => { location.hash = "#/"; }).catch((e) => alert(e.message));
  $("#job-model").onclick = () => downloadModel(id).catch((e) => alert(e.message));
  $("#job-animation").onclick = () => downloadAnimation(id).catch((e) => alert(e.message));
  pollJob();
}

// A plain link would send no X-API-Key: fetch with the key, then save what came back.
async function download(url, name) {
  const res = await fetch(url, { headers: headers() });
  if (!res.ok) throw new Error(await problemText(res));
  const link = document.createElement("a");
  link.href = URL.createObjectURL(await res.blob());
  link.download = name;
  link.click();
  setTimeout(() => URL.revokeObjectURL(link.href), 10_000);
}

function downloadModel(id) { return download(`/sequences/${id}/model`, `${id}.fdm`); }

// The keyframe span in the viewer's kind, at 30 fps or fewer frames than the service allows
// (implicit meshes are one marching cubes each: at most 40 of them).
function downloadAnimation(id) {
  const s = job.seq, kind = $("#kind").value;
  const span = s.times.at(-1) - s.times[0];
  const fps = Math.min(30, (kind === "mesh" ? 39 : 200) / span);
  return download(`/sequences/${id}/animation?fps=${fps}&kind=${kind}`, `${id}-animation.glb`);
}

async function pollJob() {
  if (!job) return;
  const id = job.id;
  try {
    const { body, changed } = await getJSON(`/sequences/${id}`);
    if (changed || !job.seq) renderJob(body);
  } catch (e) { $("#job-error").textContent = e.message; }
  if (job && job.id === id && !$("#view-job").hidden && !["ready", "failed", "cancelled"].includes(job.seq?.status)) {
    schedule(pollJob);
  }
}

function renderJob(s) {
  const first = !job.seq || job.seq.status !== s.status;
  job.seq = s;
  const p = s.progress || {};
  $("#job-status").textContent = s.status;
  $("#job-status").className = `badge ${s.status}`;
  $("#job-bar").style.width = `${p.percent ?? 0}%`;
  $("#job-progress").textContent = s.status === "training" && p.matched
    ? `estimating correspondences · pair ${p.matched[0] + 1} of ${p.matched[1]} · attempt ${s.attempts}`
    : s.status === "training"
    ? `${p.phase} · step ${p.step} · ${(p.percent ?? 0).toFixed(1)}% · ${fmtEta(p.eta_s)} · attempt ${s.attempts}`
    : s.status === "ready" ? `trained in ${(s.train_seconds ?? 0).toFixed(0)} s (${p.step ?? "?"} steps)`
    : `${s.status}${s.attempts ? ` · attempt ${s.attempts}` : ""}`;
  $("#job-error").textContent = plainError(s.status, s.error);
  $("#job-cancel").hidden = !["queued", "training"].includes(s.status);
  $("#job-model").hidden = s.status !== "ready";
  $("#job-animation").hidden = s.status !== "ready";
  $("#job-matches").textContent = s.matches ? "matches: " + s.matches.map((m) =>
    `${m.pair}→${m.pair + 1} ${m.origin}${m.count ? ` ${m.count.toLocaleString("en")}` : ""}` +
    (m.method ? ` by ${m.method}` : "") +
    (m.mean_confidence != null ? ` (confidence ${m.mean_confidence.toFixed(2)})` : "") +
    (m.reason ? ` (${m.reason})` : "") +
    (m.note ? ` · note: ${m.note}` : "")).join(" · ") : "";
  // Without matches the flow does not carry points: only the implicit mesh is offered.
  const unmatched = (s.matches || []).some((m) => m.origin === "none");
  for (const opt of $("#kind").options) {
    opt.disabled = unmatched && opt.value !== "mesh";
    opt.title = opt.disabled ? "a pair was trained without correspondences" : "";
  }
  if (unmatched) $("#kind").value = "mesh";
  drawCurve(p.curve || []);
  webhooks.watch(s);
  const tbody = $("#keyframes tbody");
  tbody.replaceChildren(...s.keyframes.map((k, i) => {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>${i}</td><td>${s.times[i]}</td><td>${escapeHtml(k.name)}</td><td>${k.kind}</td><td>${k.vertices}</td><td>${k.faces}</td>`;
    return tr;
  }));
  if (s.status === "ready" && first) viewer.open(s);
  else if (first && s.status !== "ready") viewer.preview(s);
}

// The webhook's deliveries, polled on their own clock: a "ready" event can still be
// retrying after the job itself has stopped changing.
const webhooks = (() => {
  let timer = null, id = null, done = false;

  function watch(s) {
    $("#webhook-panel").hidden = !s.webhook;
    if (!s.webhook) { clearTimeout(timer); id = null; return; }
    $("#webhook-url").textContent = s.webhook.url;
    done = ["ready", "failed", "cancelled"].includes(s.status);
    if (id !== s.id) { id = s.id; poll(); }
  }

  async function poll() {
    clearTimeout(timer);
    const mine = id;
    let pending = true;
    try {
      const { body, changed } = await getJSON(`/sequences/${mine}/webhooks`);
      if (mine !== id) return;
      if (changed) render(body);
      pending = body.some((d) => d.status === "pending");
    } catch (e) { $("#webhook-url").textContent = e.message; }
    if (mine === id && !$("#view-job").hidden && (pending || !done)) timer = setTimeout(poll, POLL_MS);
  }

  function render(deliveries) {
    $("#webhooks tbody").replaceChildren(...deliveries.map((d) => {
      const tr = document.createElement("tr");
      const answer = d.last_status != null ? `HTTP ${d.last_status}` : (d.last_error || "–");
      tr.innerHTML = `<td>${escapeHtml(d.event)}</td><td><span class="badge ${d.status}">${d.status}</span></td>` +
        `<td>${d.attempts}</td><td>${escapeHtml(answer)}</td>`;
      return tr;
    }));
  }

  return { watch, stop: () => { clearTimeout(timer); id = null; } };
})();

function drawCurve(curve) {
  const svg = $("#loss-curve");
  svg.replaceChildren();
  if (curve.length < 2) return;
  const xs = curve.map((c) => c[0]), ys = curve.map((c) => Math.log10(Math.max(c[1], 1e-9)));
  const [x0, x1] = [Math.min(...xs), Math.max(...xs)], [y0, y1] = [Math.min(...ys), Math.max(...ys)];
  const pts = curve.map((c, i) => `${((xs[i] - x0) / (x1 - x0 || 1)) * 400},${160 - ((ys[i] - y0) / (y1 - y0 || 1)) * 150 - 5}`);
  const line = document.createElementNS("http://www.w3.org/2000/svg", "polyline");
  line.setAttribute("points", pts.join(" "));
  svg.append(line);
}

// ---------------------------------------------------------------- 3D viewer
const viewer = (() => {
  let renderer, scene, camera, controls, current = null, seq = null, playing = false, loading = false;
  let framed = false, lastTick = 0;
  const loader = new GLTFLoader();
  const slider = $("#t-slider");
  const frames = new Map();   // url -> Object3D (the API caches too)

  function init() {
    if (renderer) return;
    const host = $("#viewer");
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(window.devicePixelRatio);
    renderer.setClearColor(0xeef1f7);
    host.append(renderer.domElement);
    scene = new THREE.Scene();
    camera = new THREE.PerspectiveCamera(40, 1, 0.01, 100);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x445066, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(2, 3, 4);
    scene.add(sun);
    controls = new OrbitControls(camera, renderer.domElement);
    new ResizeObserver(resize).observe(host);
    resize();
    renderer.setAnimationLoop(tick);
  }

  function resize() {
    const host = $("#viewer");
    renderer.setSize(host.clientWidth, host.clientHeight, false);
    renderer.domElement.style.width = "100%"; renderer.domElement.style.height = "100%";
    camera.aspect = host.clientWidth / Math.max(host.clientHeight, 1);
    camera.updateProjectionMatrix();
  }

  function tick(now) {
    if (playing && seq && !loading && now - lastTick > 120) {
      lastTick = now;
      const [lo, hi] = seq.extrapolation;
      let t = Number(slider.value) + (hi - lo) / 60;
      if (t > hi) { if ($("#loop").checked) t = lo; else { t = hi; setPlaying(false); } }
      slider.value = t;
      load(t);
    }
    controls.update();
    renderer.render(scene, camera);
  }

  function material(kind) {
    return kind === "points"
      ? new THREE.PointsMaterial({ size: 0.012, color: 0x3456d1, sizeAttenuation: true })
      : new THREE.MeshStandardMaterial({ color: kind === "mesh" ? 0x8fa8ff : 0xf0b27a, roughness: 0.55, metalness: 0.05, side: THREE.DoubleSide });
  }

  async function show(url, kind, label) {
    loading = true;
    try {
      let obj = frames.get(url);
      if (!obj) {
        const res = await fetch(url, { headers: headers() });
        if (!res.ok) throw new Error(await problemText(res));
        const gltf = await loader.parseAsync(await res.arrayBuffer(), "");
        obj = gltf.scene;
        const mat = material(kind);
        obj.traverse((o) => { if (o.isMesh || o.isPoints) o.material = mat; if (o.isMesh) o.geometry.computeVertexNormals(); });
        frames.set(url, obj);
      }
      if (current) scene.remove(current);
      // three.js is Y up: turn a Z-up or X-up capture so that it stands.
      const up = $("#up").value;
      obj.rotation.set(up === "z" ? -Math.PI / 2 : 0, 0, up === "x" ? Math.PI / 2 : 0);
      current = obj;
      scene.add(obj);
      if (!framed) frame(obj);
      $("#viewer-note").hidden = true;
      $("#t-label").textContent = label;
      $("#viewer").dataset.loaded = "true";
    } catch (e) { $("#job-error").textContent = `frame: ${e.message}`; }
    finally { loading = false; }
  }

  function preview(s) {  // before training is done: the first keyframe as uploaded
    init();
    $("#up").value = s.up_axis;
    frames.clear(); framed = false;
    show(`/sequences/${s.id}/keyframes/0`, "advected", "keyframe 0 (training not done yet)");
  }

  async function load(t) {
    if (!seq) return;
    const kind = $("#kind").value;
    const url = `/sequences/${seq.id}/frame?t=${t.toFixed(3)}&kind=${kind}&format=glb&resolution=96`;
    const extra = t < seq.times[0] || t > seq.times.at(-1) ? " (extrapolated)" : "";
    await show(url, kind, `t = ${t.toFixed(3)}${extra}`);
  }

  function frame(obj) {
    obj.updateMatrixWorld(true);
    const sphere = new THREE.Box3().setFromObject(obj).getBoundingSphere(new THREE.Sphere());
    const fov = THREE.MathUtils.degToRad(camera.fov);
    const dist = (sphere.radius / Math.sin(fov / 2)) * 1.05;
    camera.position.copy(sphere.center).add(new THREE.Vector3(0.45, 0.25, 1).normalize().multiplyScalar(dist));
    camera.near = dist / 100; camera.far = dist * 10; camera.updateProjectionMatrix();
    controls.target.copy(sphere.center);
    framed = true;
  }

  function setPlaying(on) { playing = on; $("#play").textContent = on ? "Pause" : "Play"; }

  function open(s) {
    init();
    seq = s; framed = false; frames.clear();
    $("#viewer").dataset.loaded = "false";
    // The sequence's own defaults: the most faithful kind it has, and its up axis.
    $("#up").value = s.up_axis;
    $("#kind").value = s.default_kind;
    // Extrapolation carries the end mesh with V: not past an end pair trained without matches.
    const unmatched = new Set((s.matches || []).filter((m) => m.origin === "none").map((m) => m.pair));
    const lo = unmatched.has(0) ? s.times[0] : s.extrapolation[0];
    const hi = unmatched.has(s.times.length - 2) ? s.times.at(-1) : s.extrapolation[1];
    slider.min = lo; slider.max = hi; slider.step = (hi - lo) / 500; slider.value = s.times[0];
    slider.disabled = false; $("#play").disabled = false;
    const band = $("#keys-band");
    band.style.left = `${((s.times[0] - lo) / (hi - lo)) * 100}%`;
    band.style.width = `${((s.times.at(-1) - s.times[0]) / (hi - lo)) * 100}%`;
    load(Number(slider.value));
  }

  slider.addEventListener("input", () => load(Number(slider.value)));
  $("#kind").addEventListener("change", () => { frames.clear(); load(Number(slider.value)); });
  $("#play").addEventListener("click", () => setPlaying(!playing));
  $("#up").addEventListener("change", () => {
    framed = false;
    load(Number(slider.value));
  });

  return { open, preview, stop: () => { setPlaying(false); seq = null; } };
})();

$("#key-button").addEventListener("click", () => {
  const key = prompt("API key (leave empty for none)", localStorage.getItem("fourdeform-api-key") || "");
  if (key === null) return;
  if (key) localStorage.setItem("fourdeform-api-key", key); else localStorage.removeItem("fourdeform-api-key");
  etags.clear(); route();
});

route();
