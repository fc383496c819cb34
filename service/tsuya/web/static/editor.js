// Tsuya key editor: vanilla JS, no build step. Every frame is rendered by the service's
// own renderer (POST /ui/api/scenes/ID/render); the key curves come from the renderer's
// interpolation code (POST /ui/api/curves); a click on the preview asks the server which
// piece it shows (POST /ui/api/scenes/ID/pick), a click or drag with the place tool puts
// the layer's highlight on the surface under the cursor (the render solves it with the
// aim solver, tsuya.aim), the pin tool pins the layer to that surface point
// (POST /ui/api/scenes/ID/aim), and the frame's map (POST /ui/api/scenes/ID/map) gives the
// hover and mask overlays, the handles and a new layer's centre. The editing state lives
// here and in localStorage (with the undo history), so a reload keeps the work in progress.
"use strict";

const $ = (id) => document.getElementById(id);
const LS_KEY = "tsuya.editor.v1";
const LL = { W: 512, H: 256, M: 64 };          // lat-long panel: width, height, wrap margin
const ANGLE_EPS = 1e-9;                         // constants.ANGLE_EPS: keys at one angle
const SHAPE = ["scale", "rotation", "opacity"]; // a key's footprint shape channels
const wrap = (a) => { let o = a - 360 * Math.floor((a + 180) / 360); if (o >= 180) o -= 360; if (o < -180) o += 360; return o; };
const clamp = (x, a, b) => Math.min(b, Math.max(a, x));
const fmt = (x, d = 3) => (Math.round(x * 10 ** d) / 10 ** d).toString();
const clone = (x) => JSON.parse(JSON.stringify(x));
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));

let S = null;                 // the editing state (persisted)
let scene = null;             // the scene as the server describes it
let undoStack = [], redoStack = [], committed = null;
let info = { auth: false, jobs: false };
const images = {};
let frame = null;             // the last rendered frame's info (positions, shapes, camera, timings)
let curveData = null;
let wantSeq = 0, doneSeq = 0, inflight = false, curvesInflight = 0, lastBlob = null, lastUrl = null;
let picking = 0;
let fmap = null, fmapSeq = -1, fmapBusy = null;   // the frame's map (overlays, handles), for frame doneSeq
let hover = null;             // the pointer's pixel over the preview (overlays)
const NUDGE = 0.005;          // an arrow key moves the highlight this much of u or v (Shift: 5 times)
let playTimer = null;
const stats = { server: [], roundtrip: [] };

// ------------------------------------------------------------------ messages, requests

function say(text, kind = "info") {
  const m = $("message");
  m.textContent = text || "";
  m.className = text ? kind : "";
}

const mb = (n) => `${(n / 1e6).toFixed(1)} MB`;
function errorText(body, status) {
  const big = body && body.field === "body" && /^(\d+) bytes is over the limit of (\d+) bytes$/.exec(body.reason || "");
  if (big) return `the files sent together are ${mb(+big[1])}, over the limit of ${mb(+big[2])} a request`;
  if (body && typeof body.detail === "string") return body.detail;
  if (body && Array.isArray(body.detail))
    return body.detail.map((e) => `${(e.loc || []).filter((x) => x !== "body").join(".")}: ${e.msg}`).join("; ");
  return `HTTP ${status}`;
}

// Files over the server's upload limit, said before they are sent: each by its name and
// size, and the request's whole (the service refuses a body over the limit unread).
function sizeError(files) {
  const lim = info.max_upload_bytes;
  if (!lim) return null;
  for (const [field, f] of files) if (f.size > lim) return `${field}: ${f.name} is ${mb(f.size)}, over the upload limit of ${mb(lim)}`;
  const total = files.reduce((s, [, f]) => s + f.size, 0);
  if (total > lim) return `${files.map(([, f]) => f.name).join(", ")} are ${mb(total)} together, over the upload limit of ${mb(lim)} a request: load them one at a time`;
  return null;
}

async function api(path, { method = "GET", json, body, raw = false } = {}) {
  const headers = {};
  const tok = sessionStorage.getItem("tsuya.token");
  if (tok) headers["Authorization"] = `Bearer ${tok}`;
  if (json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(json); }
  let r;
  try { r = await fetch(path, { method, headers, body }); }
  catch (e) { throw new Error(`the service cannot be reached (${e.message})`); }
  if (!r.ok) {
    let b = null;
    try { b = await r.json(); } catch (_) { /* not JSON */ }
    const err = new Error(errorText(b, r.status));
    err.status = r.status;
    throw err;
  }
  return raw ? r : r.json();
}

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob); a.download = name;
  document.body.appendChild(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}

// ------------------------------------------------------------------ state, history, storage

function maskOf(m) {        // a scene layer's starting mask as the page keeps it
  m = m || {};
  return { materials: [...(m.materials || [])], parts: [...(m.parts || []), ...(m.groups || [])], pieces: [...(m.pieces || [])] };
}

function layerFromScene(l) {
  return {
    name: l.name, gamma: l.gamma, center: l.center, proxy: l.proxy || "auto", footprint: clone(l.footprint),
    intensity: l.intensity, interpolation: l.interpolation, v_range: clone(l.v_range), shape_by: l.shape_by || "dry",
    keys: clone(l.keys), position: clone(l.position), mask: maskOf(l.mask), keep_aspect: null, pin: null, texture: null };
}

function fromScene(sc, old) {
  return {
    sceneId: sc.id, sceneKind: sc.kind, view: clone(sc.view), light: clone(sc.light),
    camera: clone(sc.camera || { frame: "auto", distance: "auto", target: "auto", fov: 30 }), turn: sc.turn || "auto",
    resolution: old ? old.resolution : 384, aa: old ? old.aa : "none", env: old ? old.env : "cube",
    layer: 0, override: null, selectedKey: null, tool: old ? old.tool || "pick" : "pick", pickBy: "piece",
    jobName: old ? old.jobName || "editor" : "editor", pose: "rest", expressions: {}, look_at: null,
    layers: sc.layers.map(layerFromScene),
    seq: old ? clone(old.seq) : { kind: "turntable", axis: "ry", start: -60, degrees: 120, frames: 24, endpoint: true, frame: 0 },
  };
}

function normalize(st, sc) {  // a state saved by an older page: fill what it lacks
  st.camera = st.camera || clone(sc.camera || { frame: "auto", distance: "auto", target: "auto", fov: 30 });
  st.turn = st.turn || "auto";
  st.tool = st.tool || "pick"; st.pickBy = st.pickBy || "piece"; st.jobName = st.jobName || "editor";
  if (st.pose === undefined) st.pose = "rest";
  st.expressions = st.expressions || {}; if (st.look_at === undefined) st.look_at = null;
  st.layers.forEach((l, i) => {
    const sl = sc.layers.find((x) => x.name === l.name) || sc.layers[i] || {};
    if (!l.name) l.name = sl.name;
    if (!l.mask) l.mask = l.mask_groups ? maskOf({ parts: l.mask_groups }) : maskOf(sl.mask);
    delete l.mask_groups;
    l.proxy = l.proxy || "auto"; l.shape_by = l.shape_by || "dry";
    if (l.keep_aspect === undefined) l.keep_aspect = null;
    if (l.pin === undefined) l.pin = null;
    if (l.texture === undefined) l.texture = null;
  });
  return st;
}

function save() {
  if (!S) return;
  try {
    localStorage.setItem(LS_KEY, JSON.stringify({ v: 1, state: S, undo: undoStack.slice(-40), redo: redoStack.slice(-40) }));
  } catch (e) { say(`could not keep the work in the browser's storage: ${e.message}`, "error"); }
}

function commit() {
  if (!S) return;
  const now = JSON.stringify(S);
  if (committed !== null && committed !== now) {
    undoStack.push(committed);
    if (undoStack.length > 100) undoStack.shift();
    redoStack = [];
  }
  committed = now;
  save();
  syncHistory();
}

async function restore(snapshot, from, to) {
  if (!snapshot) return;
  to.push(JSON.stringify(S));
  const next = JSON.parse(snapshot);
  if (!scene || next.sceneId !== scene.id) {
    try { await openScene(next.sceneId); }
    catch (e) { say(`undo: ${e.message}`, "error"); from.push(snapshot); to.pop(); return; }
  }
  S = normalize(next, scene);
  committed = JSON.stringify(S);
  say(from === undoStack ? "undone (Redo: Ctrl+Shift+Z)" : "redone");   // what the message said is stale now
  save(); syncHistory(); syncUI(); refreshCurves(); requestRender();
}
function undo() { if (undoStack.length) restore(undoStack.pop(), undoStack, redoStack); }
function redo() { if (redoStack.length) restore(redoStack.pop(), redoStack, undoStack); }
function syncHistory() { $("undo").disabled = !undoStack.length; $("redo").disabled = !redoStack.length; }

// ------------------------------------------------------------------ scenes

function sceneLayer(l) { return scene.layers.find((x) => x.name === l.name) || scene.layers[0]; }
function textureOf(l) { return l.texture || sceneLayer(l).texture; }   // a swapped texture, else the layer's own

function loadImage(name) {
  if (images[name]) return Promise.resolve(images[name]);
  return api(`/ui/api/scenes/${scene.id}/images/${encodeURIComponent(name)}`, { raw: true })
    .then((r) => r.blob()).then((b) => new Promise((ok) => {
      const im = new Image();
      im.onload = () => { images[name] = im; ok(im); drawLatlong(); syncAspect(); };
      im.onerror = () => ok(null);
      im.src = URL.createObjectURL(b);
    }));
}

async function openScene(id) {
  const sc = await api(`/ui/api/scenes/${id}`);
  useScene(sc);
  return sc;
}

function useScene(sc) {
  scene = sc;
  for (const k of Object.keys(images)) delete images[k];
  for (const l of sc.layers) { loadImage(l.texture); if (l.background) loadImage(l.background); }
  for (const t of Object.keys(sc.textures || {})) loadImage(t);
  showSceneInfo();
}

function sceneSummary(sc) {
  const mi = sc.mesh_info || {}, v = mi.vrm;
  const bits = [`${sc.layers.length} highlight layer(s)`];
  if (v) bits.unshift(`VRM ${v.version} '${v.meta.title || "untitled"}'`);
  if (mi.pieces) bits.push(`${mi.pieces.length} pieces (with the pick tool, click the preview to add one to a layer's mask)`);
  return bits.join(", ");
}

async function newScene(promise, what) {
  say(`loading ${what}…`);
  try {
    const sc = await promise;
    if (S) commit();          // the previous scene and its keys stay one undo away
    const old = S;
    useScene(sc);
    S = fromScene(sc, old);
    commit();
    syncUI(); refreshCurves(); requestRender();
    say(`${what} loaded: ${sceneSummary(sc)}; parts: ${sc.groups.join(", ") || "none"}`, "ok");
  } catch (e) { say(`${what}: ${e.message}`, "error"); }
}

function showSceneInfo() {
  const box = $("scene-info");
  if (!scene) { box.innerHTML = ""; return; }
  const mi = scene.mesh_info || {}, v = mi.vrm;
  const file = (scene.files && scene.files.mesh) || scene.mesh;
  const rows = [`<b>${esc(file)}</b>: ${mi.vertices ?? "?"} vertices, ${mi.faces ?? "?"} faces` +
    (mi.turn ? `, turned ${fmt(mi.turn, 1)}° to face +Z` : "")];
  if (v) {
    const m = v.meta || {};
    const yes = (x) => x === true ? "yes" : x === false ? "no" : x == null ? "–" : esc(x);
    rows.push(`VRM ${esc(v.version)}: <b id="meta-title">${esc(m.title || "untitled")}</b> by <span id="meta-authors">${esc((m.authors || []).join(", ") || "?")}</span>`);
    rows.push(`licence <span id="meta-license">${esc(m.license || "–")}</span> · commercial use <span id="meta-commercial">${yes(m.commercial_use)}</span>` +
      ` · redistribution <span id="meta-redistribution">${yes(m.redistribution)}</span>` + (m.credit ? ` · credit ${esc(m.credit)}` : ""));
  }
  box.innerHTML = rows.map((r) => `<div>${r}</div>`).join("");
}

// ------------------------------------------------------------------ rendering

function layerPayload(l) {
  return { name: l.name, gamma: l.gamma, center: l.center, proxy: l.proxy, footprint: l.footprint, intensity: l.intensity,
           interpolation: l.interpolation, v_range: l.v_range, shape_by: l.shape_by, keys: l.keys, position: l.position,
           mask: l.mask, pin: l.pin || null, texture: l.texture || null };
}
function renderPayload() {
  const p = { view: S.view, light: S.light, camera: S.camera, turn: S.turn, resolution: S.resolution, aa: S.aa, env: S.env,
              layers: S.layers.map(layerPayload), override: S.override, pose: S.pose, expressions: S.expressions, look_at: S.look_at };
  if (S.look_at === "camera") p.sequence = seqSpec();   // the eyes look at its first frame's camera
  return p;
}

function requestRender() {
  if (!S || !scene) return;
  wantSeq++;
  save();
  drawLatlong(); drawCurves(); showPos();
  pump();
}

async function pump() {
  if (inflight || !scene || doneSeq === wantSeq) return;
  inflight = true;
  const seq = wantSeq;
  const t0 = performance.now();
  try {
    const sent = renderPayload();
    const r = await api(`/ui/api/scenes/${scene.id}/render`, { method: "POST", json: sent, raw: true });
    const blob = await r.blob();
    const fi = JSON.parse(r.headers.get("X-Tsuya-Frame") || "{}");
    const img = $("preview");
    await new Promise((ok) => {
      const url = URL.createObjectURL(blob);
      img.onload = img.onerror = () => ok();
      img.src = url;
      if (lastUrl) URL.revokeObjectURL(lastUrl);
      lastUrl = url;
    });
    lastBlob = blob;
    frame = fi;
    takeAims(fi, sent);
    const rt = performance.now() - t0;
    stats.server.push(fi.total_ms); stats.roundtrip.push(rt);
    if (stats.server.length > 500) { stats.server.shift(); stats.roundtrip.shift(); }
    $("frame-info").textContent =
      `${S.resolution}² · server ${fmt(fi.total_ms, 1)} ms (draw ${fmt(fi.draw_ms, 1)}, env ${fmt(fi.env_ms, 1)}` +
      `${fi.rebuilt ? `, rebuilt ${fmt(fi.build_ms, 0)}` : ""}) · round trip ${fmt(rt, 0)} ms · cube ${fi.face_size || "–"}` +
      (fi.camera ? ` · distance ${fmt(fi.camera.distance, 2)}` : "");
    if ($("message").className.includes("render-error")) say("");
    syncShape();
    if (fmap && fmap.key !== `${seq}/${S.layer}`) fmap = null;
    drawOverlay();
  } catch (e) {
    say(`render: ${e.message}`, "render-error");
    $("message").className = "error render-error";
  } finally {
    doneSeq = seq;
    inflight = false;
    if (doneSeq !== wantSeq) pump();
    drawLatlong(); drawCurves(); showPos();
  }
}

function currentPos() {
  if (S.override && S.override.layer === S.layer) return { u: S.override.u, v: S.override.v, dragged: true };
  if (frame && frame.positions && frame.positions[S.layer]) return { u: frame.positions[S.layer][0], v: frame.positions[S.layer][1], dragged: false };
  const l = S.layers[S.layer];
  return { u: l.position[0], v: l.position[1], dragged: false };
}

// The footprint shape shown: the dragged one, else the keyed one of the last frame.
function currentShape(j = S.layer) {
  const keyed = (frame && frame.shapes && frame.shapes[j]) || { scale: [1, 1], rotation: 0, opacity: 1 };
  const o = S.override && S.override.layer === j ? S.override : {};
  return { scale: o.scale || keyed.scale, rotation: o.rotation ?? keyed.rotation, opacity: o.opacity ?? keyed.opacity };
}

// The shape channels a new key or a drag carries: those the layer's keys set, and those
// the user has changed (at their current values).
function shapeChannels(j = S.layer) {
  const l = S.layers[j], cur = currentShape(j), out = {};
  const o = S.override && S.override.layer === j ? S.override : {};
  for (const ch of SHAPE) if (o[ch] != null || l.keys.some((k) => k[ch] != null)) out[ch] = clone(cur[ch]);
  return out;
}

function rel() { return { drx: wrap(S.light.rx - S.view.rx), dry: wrap(S.light.ry - S.view.ry) }; }

// Why a drag moves u only: Shift is held, or a key sits at this Δrx (every key of a
// turntable does), where a different v would be refused as a conflict; not the key at
// exactly these angles, which Add key or Update would change rather than add to.
function uOnlyReason(shift) {
  if (shift) return "Shift held";
  const l = S.layers[S.layer], r = rel();
  if (l.pin) return null;   // a pinned layer keys offsets from the pin
  const here = (k) => k.view.rx === S.view.rx && k.view.ry === S.view.ry && k.light.rx === S.light.rx && k.light.ry === S.light.ry;
  const i = l.keys.findIndex((k) => !here(k) && Math.abs(wrap(wrap(k.light.rx - k.view.rx) - r.drx)) <= ANGLE_EPS);
  return i >= 0 ? `key ${i + 1} is at this Δrx ${fmt(r.drx, 1)}°, so v stays` : null;
}

function showPos() {
  if (!S) return;
  const p = currentPos(), r = rel(), why = uOnlyReason(false);
  $("pos-info").textContent = `Δrx ${fmt(r.drx, 2)}°, Δry ${fmt(r.dry, 2)}° → u ${fmt(p.u)}, v ${fmt(p.v)}` +
    (p.dragged ? " (dragged: Add key or Update selected to keep it)" : " (from the keys)") +
    (why ? ` · drag: u only (${why})` : " · drag: u and v (Shift: u only)");
}

// ------------------------------------------------------------------ lat-long panel

function drawLatlong() {
  const c = $("latlong"), g = c.getContext("2d");
  const { W, H, M } = LL;
  g.fillStyle = "#20232c"; g.fillRect(0, 0, c.width, c.height);
  if (!S || !scene) return;
  const l = S.layers[S.layer], sl = sceneLayer(l);
  const bg = sl.background && images[sl.background];
  if (bg) for (const k of [-1, 0, 1]) g.drawImage(bg, M + k * W, 0, W, H);
  g.strokeStyle = "rgba(255,255,255,0.10)"; g.lineWidth = 1;
  for (let i = -2; i <= 14; i++) { const x = M + i * W / 12 + 0.5; g.beginPath(); g.moveTo(x, 0); g.lineTo(x, H); g.stroke(); }
  for (let j = 1; j < 6; j++) { const y = j * H / 6 + 0.5; g.beginPath(); g.moveTo(0, y); g.lineTo(c.width, y); g.stroke(); }
  // v range: the highlight centre is clamped into it
  g.fillStyle = "rgba(255,90,90,0.10)";
  g.fillRect(0, 0, c.width, l.v_range[0] * H); g.fillRect(0, l.v_range[1] * H, c.width, H - l.v_range[1] * H);
  g.strokeStyle = "rgba(255,120,120,0.6)"; g.setLineDash([4, 4]);
  for (const v of l.v_range) { g.beginPath(); g.moveTo(0, v * H); g.lineTo(c.width, v * H); g.stroke(); }
  g.setLineDash([]);
  // the highlight, drawn three times so that a part past one edge shows on the other;
  // scaled, turned (counter-clockwise as shown) and faded as its keys or the drag say
  const p = currentPos(), tex = images[textureOf(l)], sh = currentShape();
  const w = Math.min(l.footprint[0] * sh.scale[0], 1) * W, h = Math.min(l.footprint[1] * sh.scale[1], 1) * H;
  for (const k of [-1, 0, 1]) {
    g.save();
    g.translate(M + (p.u + k) * W, p.v * H);
    g.rotate(-sh.rotation * Math.PI / 180);
    g.globalAlpha = clamp(sh.opacity, 0, 1) * 0.8 + 0.2;
    if (tex) g.drawImage(tex, -w / 2, -h / 2, w, h);
    g.globalAlpha = 1;
    g.strokeStyle = p.dragged ? "rgba(255,200,60,0.9)" : "rgba(120,200,255,0.8)";
    g.strokeRect(-w / 2 + 0.5, -h / 2 + 0.5, w, h);
    g.restore();
  }
  // the wrap margins: the same environment continued, dimmed
  g.fillStyle = "rgba(10,10,14,0.55)";
  g.fillRect(0, 0, M, H); g.fillRect(M + W, 0, M, H);
  g.strokeStyle = "rgba(255,255,255,0.7)"; g.setLineDash([6, 3]);
  for (const x of [M + 0.5, M + W + 0.5]) { g.beginPath(); g.moveTo(x, 0); g.lineTo(x, H); g.stroke(); }
  g.setLineDash([]);
  g.fillStyle = "rgba(255,255,255,0.6)"; g.font = "10px sans-serif";
  g.fillText("u=1 ↺", 4, 12); g.fillText("↻ u=0", M + W + 6, 12);
  g.fillText("u=0", M + 3, H - 4); g.fillText("u=0.5 faces the camera", M + W / 2 + 3, H - 4);
  g.fillText("u=1", M + W - 20, H - 4);
  // keys
  l.keys.forEach((k, i) => {
    if (k.u === undefined) return;   // a pinned layer's offset key: its place moves with the pin
    const u = ((k.u % 1) + 1) % 1, x = M + u * W, y = clamp(k.v, l.v_range[0], l.v_range[1]) * H;
    g.beginPath(); g.arc(x, y, i === S.selectedKey ? 6 : 4, 0, 2 * Math.PI);
    g.fillStyle = i === S.selectedKey ? "#ffb020" : "#7fd0ff"; g.fill();
    g.fillStyle = "#fff"; g.fillText(String(i + 1), x + 6, y - 5);
  });
  // the current centre
  const cx = M + p.u * W, cy = p.v * H;
  g.strokeStyle = "#fff"; g.beginPath(); g.moveTo(cx - 8, cy); g.lineTo(cx + 8, cy); g.moveTo(cx, cy - 8); g.lineTo(cx, cy + 8); g.stroke();
}

let drag = null;
function toUV(e) {
  const c = $("latlong"), r = c.getBoundingClientRect();
  const x = (e.clientX - r.left) * c.width / r.width, y = (e.clientY - r.top) * c.height / r.height;
  return { u: (x - LL.M) / LL.W, v: y / LL.H };
}
function dragTo(q, shift) {
  const l = S.layers[S.layer];
  let u = q.u - drag.ou, v = q.v - drag.ov;
  u = ((u % 1) + 1) % 1;
  v = uOnlyReason(shift) ? drag.v0 : clamp(v, l.v_range[0], l.v_range[1]);
  S.override = { ...(S.override && S.override.layer === S.layer ? S.override : shapeChannels()), layer: S.layer, u, v };
  requestRender();
}
function setupLatlong() {
  const c = $("latlong");
  c.addEventListener("pointerdown", (e) => {
    if (!S || !scene) return;
    stopPlay();
    c.setPointerCapture(e.pointerId);
    const q = toUV(e), p = currentPos(), l = S.layers[S.layer], sh = currentShape();
    let du = q.u - p.u; du -= Math.round(du);
    const dv = q.v - p.v;
    const inside = Math.abs(du) <= l.footprint[0] * sh.scale[0] / 2 && Math.abs(dv) <= l.footprint[1] * sh.scale[1] / 2;
    drag = inside ? { ou: du, ov: dv, v0: p.v } : { ou: 0, ov: 0, v0: p.v };
    dragTo(q, e.shiftKey);
  });
  c.addEventListener("pointermove", (e) => { if (drag) dragTo(toUV(e), e.shiftKey); });
  const end = () => { if (drag) { drag = null; commit(); } };
  c.addEventListener("pointerup", end);
  c.addEventListener("pointercancel", end);
}

// ------------------------------------------------------------------ picking

function previewXY(e) {   // the pointer as a pixel of the frame (x right, y down)
  const r = $("preview").getBoundingClientRect();
  return { x: (e.clientX - r.left) * S.resolution / r.width, y: (e.clientY - r.top) * S.resolution / r.height };
}

async function pickAt(x, y) {
  const l = S.layers[S.layer];
  picking++;
  try {
    if (S.pickBy !== "piece") return await pickRegion(l, x, y);
    const d = await api(`/ui/api/scenes/${scene.id}/pick`, { method: "POST", json: { state: renderPayload(), x, y } });
    if (d.piece < 0) { say("nothing there to pick: click on the mesh", "error"); return; }
    const had = l.mask.pieces.includes(d.piece);
    l.mask.pieces = had ? l.mask.pieces.filter((p) => p !== d.piece) : [...l.mask.pieces, d.piece].sort((a, b) => a - b);
    commit(); syncMask(); requestRender(); centreNew(S.layer);
    say(`piece ${d.piece} (${d.part} · ${d.material}, ${d.faces} faces) ${had ? "removed from" : "added to"} ${l.name}'s mask` +
      ` (pieces: ${l.mask.pieces.join(", ") || "none"})`, "ok");
  } catch (err) { say(`pick: ${err.message}`, "error"); }
  finally { picking--; }
}

// A region of the piece under the cursor (split by UV island, colour or crease: io.pieces),
// in or out of the mask: a piece's region is a mask entry of its own, so the bangs can be
// taken without the hair cap they share a piece with.
async function pickRegion(l, x, y) {
  const d = await api(`/ui/api/scenes/${scene.id}/region`, { method: "POST", json: { state: renderPayload(), x, y, by: S.pickBy } });
  const entry = { piece: d.piece, by: d.by, region: d.region };
  if (d.by === "crease") entry.angle = d.angle;
  if (d.by === "color") entry.tolerance = d.tolerance;
  const same = (r) => r.piece === entry.piece && r.by === entry.by && r.region === entry.region;
  const regions = l.mask.regions || [];
  const had = regions.some(same);
  l.mask.regions = had ? regions.filter((r) => !same(r)) : [...regions, entry];
  if (!l.mask.regions.length) delete l.mask.regions;
  commit(); syncMask(); requestRender(); centreNew(S.layer);
  say(`region ${d.region + 1} of ${d.regions} (${d.by}) of piece ${d.piece}, ${d.count} faces, ${had ? "removed from" : "added to"} ${l.name}'s mask`, "ok");
}

// The render's solved drags: a position dragged on the model (`pixel`) becomes the (u, v)
// (a pinned layer's: the offset) the solver found, so that it stays where it was put when
// the view or light changes; a pixel off the layer's mask is said, and the drag keeps its u, v.
function takeAims(fi, sent) {
  const ov = S.override, was = sent.override;
  if (!ov || !ov.pixel || !was || !was.pixel || ov.pixel[0] !== was.pixel[0] || ov.pixel[1] !== was.pixel[1]) return;
  const a = (fi.aims || []).find((x) => x.layer === ov.layer);
  delete ov.pixel;
  if (!a) return;
  if (a.error) { say(`place: ${a.error}`, "error"); return; }
  ov.u = a.u; ov.v = a.v;
  if (a.offset) ov.offset = a.offset; else delete ov.offset;
  if (!dragModel) commit();
}

let dragModel = null;   // a place-tool drag on the model
function placeAt(x, y) {
  const l = S.layers[S.layer], p = currentPos();
  const base = S.override && S.override.layer === S.layer ? S.override : { ...shapeChannels(), layer: S.layer };
  S.override = { ...base, layer: S.layer, u: p.u, v: p.v, pixel: [+x.toFixed(3), +y.toFixed(3)] };
  if (l.pin) delete S.override.offset;
  requestRender();
}

// Pin the layer to the surface point under the cursor (spec.Pin): its centre is solved onto
// it at every frame; its keys then give offsets from it (u, v keys are set aside: Undo).
async function pinAt(x, y) {
  const l = S.layers[S.layer];
  picking++;
  try {
    const d = await api(`/ui/api/scenes/${scene.id}/aim`, { method: "POST", json: { state: { ...renderPayload(), override: null }, layer: S.layer, x, y } });
    const gone = l.keys.filter((k) => k.offset === undefined).length;
    l.pin = { point: d.point, piece: d.piece };
    if (gone) l.keys = l.keys.filter((k) => k.offset !== undefined);
    S.override = null; S.selectedKey = null;
    commit(); syncUI(); refreshCurves(); requestRender();
    say(`${l.name} pinned to piece ${d.piece} at [${d.point.map((c) => fmt(c, 4)).join(", ")}]` +
      (gone ? ` (${gone} u, v key(s) set aside: a pinned layer keys offsets; Undo brings them back)` : ""), "ok");
  } catch (err) { say(`pin: ${err.message}`, "error"); }
  finally { picking--; }
}
function unpin() {
  const l = S.layers[S.layer];
  if (!l.pin) return;
  l.pin = null; l.keys = l.keys.filter((k) => k.offset === undefined); S.override = null;
  commit(); syncUI(); refreshCurves(); requestRender();
  say(`${l.name} unpinned (Undo pins it again)`, "ok");
}

// The frame's map (web.surface): pieces, faces, the layer's mask and its (u, v) per cell.
async function refreshMap() {
  if (!S || !scene) return null;
  const seq = doneSeq, key = `${seq}/${S.layer}`;
  if (fmap && fmap.key === key) return fmap;
  if (fmapBusy && fmapBusy.key === key) return fmapBusy.p;
  const p = (async () => {
    const m = await api(`/ui/api/scenes/${scene.id}/map`, { method: "POST", json: { state: { ...renderPayload(), override: null }, layer: S.layer } });
    const dec = (b, T) => new T(Uint8Array.from(atob(b), (c) => c.charCodeAt(0)).buffer);
    return { key, w: m.w, h: m.h, step: m.step, centre: m.centre, cells: m.cells,
             piece: dec(m.piece, Int32Array), mask: dec(m.mask, Uint8Array), u: dec(m.u, Float32Array), v: dec(m.v, Float32Array) };
  })();
  fmapBusy = { key, p };
  try { const m = await p; if (fmapBusy && fmapBusy.key === key) fmap = m; drawOverlay(); return m; }
  catch (e) { return null; }
  finally { if (fmapBusy && fmapBusy.key === key) fmapBusy = null; }
}

// A new layer (no keys, no pin, not dragged) starts centred on its mask as seen: its
// position is the (u, v) that puts its centre on the mask's middle (web.surface.mask_centre).
async function centreNew(j) {
  const l = S.layers[j];
  if (l.keys.length || l.pin || (S.override && S.override.layer === j)) return;
  picking++;
  try {
    while (inflight || doneSeq !== wantSeq) await new Promise((ok) => setTimeout(ok, 20));
    if (S.layer !== j) return;
    const m = await refreshMap();
    if (!m || !m.centre || l.keys.length || l.pin) return;
    l.position = [+m.centre.u.toFixed(6), +m.centre.v.toFixed(6)];
    commit(); requestRender();
  } finally { picking--; }
}

// The overlays over the preview: the mask's cells (the current layer), the piece under the
// pointer (pick tool) and the footprint's handles on the model (place tool).
function drawOverlay() {
  const c = $("overlay");
  if (!c) return;
  const r = S ? S.resolution : 384;
  if (c.width !== r) { c.width = r; c.height = r; }
  const g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!S || !scene || !fmap || !$("show-mask")) return;
  const m = fmap, st = m.step;
  const hp = hover && S.tool === "pick" ? pieceAt(hover.x, hover.y) : -1;
  for (let i = 0; i < m.h; i++) for (let k = 0; k < m.w; k++) {
    const n = i * m.w + k;
    if ($("show-mask").checked && m.mask[n]) { g.fillStyle = "rgba(90,200,255,0.28)"; g.fillRect(k * st, i * st, st, st); }
    if (hp >= 0 && m.piece[n] === hp) { g.fillStyle = "rgba(255,210,80,0.35)"; g.fillRect(k * st, i * st, st, st); }
  }
  const h = handles();
  if (h && S.tool === "place") {
    g.strokeStyle = "#ffb020"; g.lineWidth = 1.5;
    g.beginPath(); g.moveTo(h.c.x, h.c.y); g.lineTo(h.scale.x, h.scale.y); g.moveTo(h.c.x, h.c.y); g.lineTo(h.rot.x, h.rot.y); g.stroke();
    for (const [q, col] of [[h.scale, "#ffb020"], [h.rot, "#7fd0ff"]]) { g.beginPath(); g.arc(q.x, q.y, 5, 0, 2 * Math.PI); g.fillStyle = col; g.fill(); }
    g.beginPath(); g.arc(h.c.x, h.c.y, 3, 0, 2 * Math.PI); g.fillStyle = "#fff"; g.fill();
  }
}
function pieceAt(x, y) {
  const m = fmap;
  if (!m) return -1;
  const k = Math.floor(x / m.step), i = Math.floor(y / m.step);
  return k >= 0 && i >= 0 && k < m.w && i < m.h ? m.piece[i * m.w + k] : -1;
}
// Where (u, v) lies on the model: the mask cell whose (u, v) is nearest (the map's own
// solve), null where no cell is near.
function uvPixel(u, v) {
  const m = fmap;
  let best = -1, bd = 1e9;
  for (let n = 0; n < m.u.length; n++) {
    if (!m.mask[n]) continue;
    let du = m.u[n] - u; du -= Math.round(du);
    const d = du * du + (m.v[n] - v) ** 2;
    if (d < bd) { bd = d; best = n; }
  }
  if (best < 0 || bd > 0.02 ** 2) return null;
  return { x: (best % m.w + 0.5) * m.step, y: (Math.floor(best / m.w) + 0.5) * m.step };
}
// The footprint's handles on the model: its centre, the end of its scaled half width
// along its turned u axis (drag: scale) and of its half height (drag: rotation).
function handles() {
  if (!fmap || !S || fmap.key !== `${doneSeq}/${S.layer}`) return null;
  const l = S.layers[S.layer], p = currentPos(), sh = currentShape();
  const c = uvPixel(p.u, p.v);
  if (!c) return null;
  const a = sh.rotation * Math.PI / 180, hw = l.footprint[0] * sh.scale[0] / 2, hh = l.footprint[1] * sh.scale[1] / 2;
  const s = uvPixel(p.u + hw * Math.cos(a), p.v - hw * Math.sin(a));
  const t = uvPixel(p.u + hh * Math.sin(a), p.v + hh * Math.cos(a));
  if (!s || !t) return null;
  return { c, scale: s, rot: t };
}

let handleDrag = null;   // dragging a handle: {kind, c, start distance or angle, shape at the start}
function handleUnder(x, y) {
  const h = handles();
  if (!h) return null;
  for (const kind of ["scale", "rot"]) if (Math.hypot(h[kind].x - x, h[kind].y - y) <= 7) return { kind, h };
  return null;
}
function dragHandle(x, y) {
  const d = handleDrag, sh = d.shape;
  const dist = Math.hypot(x - d.h.c.x, y - d.h.c.y), ang = Math.atan2(-(y - d.h.c.y), x - d.h.c.x);
  if (d.kind === "scale") {
    const f = clamp(dist / Math.max(d.dist, 1e-6), 0.05 / sh.scale[0], 4 / sh.scale[0]);
    setShape("scale", [+(sh.scale[0] * f).toFixed(4), +(sh.scale[1] * f).toFixed(4)]);
  } else {
    setShape("rotation", +wrap(sh.rotation + (ang - d.ang) * 180 / Math.PI).toFixed(2));
  }
  syncShape(); requestRender();
}

function setupPreview() {
  const box = $("preview-box");
  box.addEventListener("pointerdown", (e) => {
    if (!S || !scene || e.button !== 0) return;
    e.preventDefault();   // no native image drag (it cancels the pointer's moves)
    const { x, y } = previewXY(e);
    box.focus({ preventScroll: true });   // arrow keys move the highlight from here
    stopPlay();
    if (S.tool === "pick") return pickAt(x, y);
    if (S.tool === "pin") return pinAt(x, y);
    box.setPointerCapture(e.pointerId);
    const hu = handleUnder(x, y);
    if (hu) {
      const sh = currentShape();
      handleDrag = { kind: hu.kind, h: hu.h, shape: clone(sh), dist: Math.hypot(hu.h[hu.kind].x - hu.h.c.x, hu.h[hu.kind].y - hu.h.c.y),
                     ang: Math.atan2(-(hu.h.rot.y - hu.h.c.y), hu.h.rot.x - hu.h.c.x) };
      return;
    }
    dragModel = { x, y };
    placeAt(x, y);
  });
  box.addEventListener("pointermove", (e) => {
    if (!S || !scene) return;
    const { x, y } = previewXY(e);
    hover = { x, y };
    if (handleDrag) return dragHandle(x, y);
    if (dragModel) return placeAt(x, y);
    if (!fmap || fmap.key !== `${doneSeq}/${S.layer}`) refreshMap(); else drawOverlay();
  });
  const end = () => {
    if (handleDrag) { handleDrag = null; commit(); }
    if (dragModel) { dragModel = null; if (S.override && !S.override.pixel) commit(); }
  };
  box.addEventListener("pointerup", end);
  box.addEventListener("pointercancel", end);
  box.addEventListener("pointerleave", () => { hover = null; drawOverlay(); });
  const arrows = (e) => {   // arrow keys move the highlight (Shift: 5 times as far)
    if (!S || !scene || !e.key.startsWith("Arrow")) return;
    e.preventDefault();
    const s = NUDGE * (e.shiftKey ? 5 : 1);
    const du = e.key === "ArrowRight" ? s : e.key === "ArrowLeft" ? -s : 0, dv = e.key === "ArrowDown" ? s : e.key === "ArrowUp" ? -s : 0;
    nudge(du, dv);
  };
  box.addEventListener("keydown", arrows);
  $("latlong").addEventListener("keydown", arrows);
}
function nudge(du, dv) {
  const l = S.layers[S.layer], p = currentPos();
  const base = S.override && S.override.layer === S.layer ? S.override : { ...shapeChannels(), layer: S.layer };
  const v = uOnlyReason(false) ? p.v : clamp(p.v + dv, l.v_range[0], l.v_range[1]);
  S.override = { ...base, layer: S.layer, u: (((p.u + du) % 1) + 1) % 1, v };
  delete S.override.pixel; delete S.override.offset;
  commit(); requestRender();
}

// Changing the view, the light or the frame with a dragged, unkeyed position: it is
// keyed first (at the angles it was dragged at); where the keys refuse it, the page asks
// before letting it go. Resolves true when the angles may change.
async function keepDragged() {
  if (!S.override) return true;
  if (S.override.pixel) await new Promise((ok) => { const t = setInterval(() => { if (!S.override || !S.override.pixel || !inflight && doneSeq === wantSeq) { clearInterval(t); ok(); } }, 20); });
  if (!S.override) return true;
  const j = S.override.layer;
  if (await addKey(j, "kept before the angles changed")) return true;
  if (window.confirm("The dragged position could not be keyed (see the message). Change the angles and let it go?")) {
    S.override = null; commit(); return true;
  }
  return false;
}
let guarding = false;
function guarded(change) {   // run an angle change once the dragged position is kept
  if (!S.override) { change(); return; }
  if (guarding) return;
  guarding = true;
  keepDragged().then((ok) => { guarding = false; if (ok) change(); else { syncUI(); requestRender(); } });
}

// ------------------------------------------------------------------ curves

async function refreshCurves() {
  if (!S) return;
  const l = S.layers[S.layer];
  const my = ++curvesInflight;
  try {
    const d = await checkKeys(S.layer, l.keys);
    if (my === curvesInflight) { curveData = d; drawCurves(); }
  } catch (e) {
    if (my === curvesInflight) { curveData = null; drawCurves(); say(`keys: ${e.message}`, "error"); }
  }
}

function drawCurve(id, which) {
  const c = $(id), g = c.getContext("2d");
  const W = c.width, H = c.height, L = 28, R = 6, T = 8, B = 18;
  const X = (a) => L + (a + 180) / 360 * (W - L - R), Y = (y) => T + (1 - y) * (H - T - B);
  g.fillStyle = "#20232c"; g.fillRect(0, 0, W, H);
  g.strokeStyle = "rgba(255,255,255,0.12)"; g.fillStyle = "rgba(255,255,255,0.6)"; g.font = "10px sans-serif";
  for (let a = -180; a <= 180; a += 90) { g.beginPath(); g.moveTo(X(a), T); g.lineTo(X(a), H - B); g.stroke(); g.fillText(String(a), X(a) - 8, H - 5); }
  for (const y of [0, 0.5, 1]) { g.beginPath(); g.moveTo(L, Y(y)); g.lineTo(W - R, Y(y)); g.stroke(); g.fillText(String(y), 4, Y(y) + 3); }
  if (!S) return;
  const l = S.layers[S.layer];
  if (which === "v") {
    g.fillStyle = "rgba(255,90,90,0.12)";
    g.fillRect(L, Y(1), W - L - R, Y(l.v_range[1]) - Y(1)); g.fillRect(L, Y(l.v_range[0]), W - L - R, Y(0) - Y(l.v_range[0]));
  }
  if (curveData) {
    const ys = curveData[which], as = curveData.angles;
    g.strokeStyle = "#7fd0ff"; g.lineWidth = 1.5; g.beginPath();
    for (let i = 0; i < as.length; i++) {
      const jump = i > 0 && which === "u" && Math.abs(ys[i] - ys[i - 1]) > 0.5;
      if (i === 0 || jump) g.moveTo(X(as[i]), Y(ys[i])); else g.lineTo(X(as[i]), Y(ys[i]));
    }
    g.stroke(); g.lineWidth = 1;
    curveData.keys.forEach((k, i) => {
      const a = which === "u" ? k.dry : k.drx;
      const ku = k.u ?? k.at[0], kv = k.v ?? k.at[1];   // (a pinned layer's key: where it puts the highlight)
      const y = which === "u" ? ((ku % 1) + 1) % 1 : clamp(kv, l.v_range[0], l.v_range[1]);
      g.beginPath(); g.arc(X(a), Y(y), i === S.selectedKey ? 5 : 3.5, 0, 2 * Math.PI);
      g.fillStyle = i === S.selectedKey ? "#ffb020" : "#ffffff"; g.fill();
    });
  }
  const r = rel(), a = which === "u" ? r.dry : r.drx, p = currentPos();
  g.strokeStyle = "#ffb020"; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(X(a), T); g.lineTo(X(a), H - B); g.stroke(); g.setLineDash([]);
  g.beginPath(); g.arc(X(a), Y(which === "u" ? p.u : p.v), 4, 0, 2 * Math.PI);
  g.strokeStyle = p.dragged ? "#ffb020" : "#7fd0ff"; g.stroke();
  g.fillStyle = "rgba(255,255,255,0.8)"; g.fillText(`${which === "u" ? "Δry" : "Δrx"} ${fmt(a, 1)}°`, W - 80, T + 10);
}
function drawCurves() { drawCurve("curve-u", "u"); drawCurve("curve-v", "v"); }

// ------------------------------------------------------------------ keys

// The renderer's own rules decide (e.g. two keys at one Δry with different u): the key
// path is built by the server (a pinned layer's on the scene, where its pin is solved).
async function checkKeys(j, keys) {
  const l = S.layers[j];
  if (l.pin) {
    const st = renderPayload();
    st.override = null; st.layers[j] = { ...st.layers[j], keys };
    return api(`/ui/api/scenes/${scene.id}/curves`, { method: "POST", json: { state: st, layer: j, samples: 361 } });
  }
  return api("/ui/api/curves", { method: "POST", json: { layer: { ...layerPayload(l), keys }, samples: 361 } });
}

async function setKeys(keys, selected, what, j = S.layer) {
  const l = S.layers[j];
  try {
    const d = await checkKeys(j, keys);
    l.keys = keys; S.override = null;
    if (j === S.layer) { S.selectedKey = selected; curveData = d; }
    commit(); syncKeys(); requestRender();
    say(what, "ok");
    return true;
  } catch (e) {
    const hint = / dry=/.test(e.message) ? " (u is keyed by Δry = ry_L − ry_V: keys at one Δry share u; select that key and Update it, or change ry)"
      : / drx=/.test(e.message) ? " (v is keyed by Δrx = rx_L − rx_V: keys at one Δrx share v; drag with Shift to keep v, or change rx)" : "";
    say(`${what.split(" ").slice(0, 2).join(" ")} refused: ${e.message}${hint}. Nothing was changed.`, "error");
    return false;
  }
}

// A key at the current view and light of layer j: its dragged position (or the frame's),
// as (u, v), or in a pinned layer as the offset from its pin at this frame.
function keyAtCurrent(j = S.layer) {
  const l = S.layers[j], ov = S.override && S.override.layer === j ? S.override : null;
  const k = { view: { rx: S.view.rx, ry: S.view.ry }, light: { rx: S.light.rx, ry: S.light.ry } };
  if (l.pin) {
    let off = ov && ov.offset;
    const pin = frame && frame.pins && frame.pins[j], pos = ov ? [ov.u, ov.v] : frame && frame.positions && frame.positions[j];
    if (!off && pin && pos) { let du = pos[0] - pin.u; du -= Math.round(du); off = [du, pos[1] - pin.v]; }
    k.offset = (off || [0, 0]).map((x) => +x.toFixed(6));
  } else {
    const p = ov ? { u: ov.u, v: ov.v } : currentPos();
    k.u = +p.u.toFixed(6); k.v = +p.v.toFixed(6);
  }
  const sh = shapeChannels(j);
  if (sh.scale) k.scale = sh.scale.map((x) => +x.toFixed(6));
  if (sh.rotation != null) k.rotation = +sh.rotation.toFixed(4);
  if (sh.opacity != null) k.opacity = +sh.opacity.toFixed(6);
  return k;
}

function addKey(j = S.layer, why = "") {
  if (!S) return false;
  if (typeof j !== "number") j = S.layer;   // (a click event)
  const l = S.layers[j], k = keyAtCurrent(j);
  const same = l.keys.findIndex((o) => o.view.rx === k.view.rx && o.view.ry === k.view.ry && o.light.rx === k.light.rx && o.light.ry === k.light.ry);
  const keys = clone(l.keys), tail = why ? ` (${l.name}, ${why})` : "";
  if (same >= 0) {   // a key at exactly these angles: change it rather than conflict with it
    keys[same] = k.u === undefined ? k : { ...k, u: k.u + Math.round(keys[same].u - k.u) };
    return setKeys(keys, same, `key ${same + 1} changed (same view and light)${tail}`, j);
  }
  if (keys.length && k.u !== undefined) {   // u is periodic: write it the short way round from the nearest key in Δry
    const dry = wrap(k.light.ry - k.view.ry);
    let best = keys[0], bd = 1e9;
    for (const o of keys) { const d = Math.abs(wrap(wrap(o.light.ry - o.view.ry) - dry)); if (d < bd) { bd = d; best = o; } }
    k.u = +(k.u + Math.round(best.u - k.u)).toFixed(6);
  }
  keys.push(k);
  return setKeys(keys, keys.length - 1, `key ${keys.length} added at Δrx ${fmt(wrap(k.light.rx - k.view.rx), 1)}°, Δry ${fmt(wrap(k.light.ry - k.view.ry), 1)}°${tail}`, j);
}

function updateKey() {
  const l = S.layers[S.layer], i = S.selectedKey;
  if (i === null || i === undefined || !l.keys[i]) return say("select a key first (click its row)", "error");
  const keys = clone(l.keys), k = keyAtCurrent();
  keys[i] = k.u === undefined ? k : { ...k, u: k.u + Math.round(keys[i].u - k.u) };
  return setKeys(keys, i, `key ${i + 1} changed`);
}

function deleteKey() {
  const l = S.layers[S.layer], i = S.selectedKey;
  if (i === null || i === undefined || !l.keys[i]) return say("select a key first (click its row)", "error");
  const keys = clone(l.keys); keys.splice(i, 1);
  return setKeys(keys, null, `key ${i + 1} deleted (Undo brings it back)`);
}

function clearKeys() {
  const l = S.layers[S.layer];
  if (!l.keys.length) return;
  return setKeys([], null, `${l.keys.length} key(s) cleared (Undo brings them back)`);
}

function selectKey(i) {
  const k = S.layers[S.layer].keys[i];
  if (!k) return;
  stopPlay();
  if (S.override) return guarded(() => selectKey(i));
  S.selectedKey = i; S.view = clone(k.view); S.light = clone(k.light); S.override = null;
  commit(); syncUI(); requestRender();
}

function syncKeys() {
  const l = S.layers[S.layer], tb = $("keys-table").querySelector("tbody");
  tb.innerHTML = "";
  $("keys-count").textContent = `(${l.keys.length}, ${l.interpolation})`;
  const heads = [...$("keys-table").querySelectorAll("thead th")].map((th) => th.title || th.textContent);
  if (l.pin) { heads[7] = "offset u"; heads[8] = "offset v"; }
  $("keys-table").querySelectorAll("thead th")[7].textContent = l.pin ? "du" : "u";
  $("keys-table").querySelectorAll("thead th")[8].textContent = l.pin ? "dv" : "v";
  l.keys.forEach((k, i) => {
    const tr = document.createElement("tr");
    if (i === S.selectedKey) tr.className = "selected";
    const td = (t) => { const e = document.createElement("td"); e.textContent = t; tr.appendChild(e); return e; };
    td(String(i + 1));
    // blank: optional channel not keyed (shape); a number otherwise
    const cell = (get, set, optional = false) => {
      const e = document.createElement("td"), inp = document.createElement("input");
      inp.type = "number"; inp.step = "any"; inp.value = get() ?? "";
      inp.setAttribute("aria-label", `key ${i + 1} ${heads[tr.children.length] || ""}`);
      if (optional) inp.placeholder = "–";
      inp.addEventListener("click", (ev) => ev.stopPropagation());
      inp.addEventListener("change", () => {
        const x = inp.value.trim() === "" && optional ? null : parseFloat(inp.value);
        if (x !== null && !Number.isFinite(x)) { say(`key ${i + 1}: not a number: ${JSON.stringify(inp.value)}`, "error"); inp.value = get() ?? ""; return; }
        const keys = clone(l.keys); set(keys[i], x);
        setKeys(keys, i, `key ${i + 1} changed`).then((ok) => { if (!ok) inp.value = get() ?? ""; });
      });
      e.appendChild(inp); tr.appendChild(e);
    };
    cell(() => k.view.rx, (o, x) => { o.view.rx = x; }); cell(() => k.view.ry, (o, x) => { o.view.ry = x; });
    cell(() => k.light.rx, (o, x) => { o.light.rx = x; }); cell(() => k.light.ry, (o, x) => { o.light.ry = x; });
    td(fmt(wrap(k.light.rx - k.view.rx), 1)); td(fmt(wrap(k.light.ry - k.view.ry), 1));
    if (k.offset) {   // a pinned layer's key: (du, dv) from the pin
      cell(() => k.offset[0], (o, x) => { o.offset = [x, o.offset[1]]; }); cell(() => k.offset[1], (o, x) => { o.offset = [o.offset[0], x]; });
    } else { cell(() => k.u, (o, x) => { o.u = x; }); cell(() => k.v, (o, x) => { o.v = x; }); }
    const scaleSet = (j) => (o, x) => {
      if (x === null) { delete o.scale; return; }
      o.scale = o.scale ? [...o.scale] : [1, 1]; o.scale[j] = x;
    };
    cell(() => k.scale && k.scale[0], scaleSet(0), true); cell(() => k.scale && k.scale[1], scaleSet(1), true);
    for (const ch of ["rotation", "opacity"]) cell(() => k[ch], (o, x) => { if (x === null) delete o[ch]; else o[ch] = x; }, true);
    tr.addEventListener("click", () => selectKey(i));
    tb.appendChild(tr);
  });
}

// ------------------------------------------------------------------ controls

const controls = [];   // {get, set, range, num, min, max, onLive}
function control(parent, id, label, min, max, step, get, set, { angle = false, live = null, note = "", free = false, guard = false } = {}) {
  const row = document.createElement("div"); row.className = "ctl";
  row.innerHTML = `<label for="${id}">${label}</label><input type="range" id="${id}" min="${min}" max="${max}" step="${step}">` +
    `<input type="number" id="${id}-num" step="${step}" aria-label="${label} (${parent.dataset.what || ""})" ${angle || free ? "" : `min="${min}" max="${max}"`}>` + (note ? `<span class="small">${note}</span>` : "");
  parent.appendChild(row);
  const range = row.querySelector(`#${id}`), num = row.querySelector(`#${id}-num`);
  const c = { get, set, range, num, angle, min, max, label };
  controls.push(c);
  range.addEventListener("input", () => {
    if (!S) return;
    if (angle && guard && S.override) { const x = parseFloat(range.value); range.value = wrap(get()); return guarded(() => { range.value = x; range.dispatchEvent(new Event("input")); commit(); }); }
    set(parseFloat(range.value)); num.value = range.value;
    if (live) live(); requestRender();
  });
  range.addEventListener("change", () => { if (S) { commit(); if (c.after) c.after(); } });
  num.addEventListener("change", () => {
    if (!S) return;
    const x = parseFloat(num.value);
    if (!Number.isFinite(x) || (!angle && !free && (x < min || x > max))) {
      say(`${label}: must be ${angle || free ? "a finite number" : `between ${min} and ${max}`} (got ${JSON.stringify(num.value)})`, "error");
      num.value = get(); return;
    }
    if (angle && guard && S.override) { num.value = get(); return guarded(() => { num.value = x; num.dispatchEvent(new Event("change")); }); }
    set(x); range.value = angle ? wrap(x) : x;
    if (live) live(); commit(); requestRender(); if (c.after) c.after();
  });
  return c;
}

function aspectOf(l) {   // the texture's width / height, once its image is in
  const im = scene && images[textureOf(l)];
  return im && im.naturalHeight ? im.naturalWidth / im.naturalHeight : null;
}
function syncAspect() {  // a layer starts keeping its aspect if its footprint has it
  if (!S || !scene) return;
  for (const l of S.layers) {
    const a = aspectOf(l);
    if (l.keep_aspect === null && a) l.keep_aspect = Math.abs(l.footprint[0] / l.footprint[1] / (a / 2) - 1) < 0.02;
  }
  $("keep-aspect").checked = !!S.layers[S.layer].keep_aspect;
}
function setFootprint(i, x) {
  const l = S.layers[S.layer], a = aspectOf(l);
  l.footprint[i] = x;
  if (l.keep_aspect && a) {   // w / h = aspect / 2 on the lat-long (u spans 360°, v 180°)
    if (i === 0) l.footprint[1] = +clamp(2 * x / a, 0.01, 1).toFixed(4);
    else l.footprint[0] = +clamp(x * a / 2, 0.01, 1).toFixed(4);
    syncControls();
  }
}

function setShape(ch, value) {   // a shape edit: the dragged state gets the channel
  const p = currentPos();
  const base = S.override && S.override.layer === S.layer ? S.override : { ...shapeChannels(), layer: S.layer, u: p.u, v: p.v };
  S.override = { ...base, [ch]: value };
}

function setupControls() {
  const angleLive = () => stopPlay();   // (a dragged position is kept first: `guarded`)
  const v = $("ctl-view"), li = $("ctl-light"), ly = $("ctl-layer"), sh = $("ctl-shape");
  control(v, "view-rx", "rx", -89, 89, 1, () => S.view.rx, (x) => { S.view.rx = x; }, { angle: true, live: angleLive, guard: true });
  control(v, "view-ry", "ry", -180, 180, 1, () => S.view.ry, (x) => { S.view.ry = x; }, { angle: true, live: angleLive, guard: true });
  control(v, "fov", "fov", 5, 90, 1, () => S.camera.fov, (x) => { S.camera.fov = clamp(x, 1, 169); });
  control(li, "light-rx", "rx", -89, 89, 1, () => S.light.rx, (x) => { S.light.rx = x; }, { angle: true, live: angleLive, guard: true });
  control(li, "light-ry", "ry", -180, 180, 1, () => S.light.ry, (x) => { S.light.ry = x; }, { angle: true, live: angleLive, guard: true });
  const L = () => S.layers[S.layer];
  control(ly, "gamma", "γ", 0, 1, 0.01, () => L().gamma, (x) => { L().gamma = x; }, { note: "pseudo : model normal" });
  control(ly, "intensity", "intensity", 0, 4, 0.05, () => L().intensity, (x) => { L().intensity = x; });
  control(ly, "fp-w", "footprint w", 0.01, 1, 0.01, () => L().footprint[0], (x) => setFootprint(0, x));
  control(ly, "fp-h", "footprint h", 0.01, 1, 0.01, () => L().footprint[1], (x) => setFootprint(1, x));
  const vr = (i) => (x) => {
    const r = L().v_range; r[i] = x;
    if (r[0] > r[1]) { if (i === 0) r[1] = x; else r[0] = x; }
    syncUI();
  };
  for (const c of [control(ly, "v-lo", "v range low", 0, 1, 0.01, () => L().v_range[0], vr(0)),
                   control(ly, "v-hi", "v range high", 0, 1, 0.01, () => L().v_range[1], vr(1))]) c.after = refreshCurves;
  for (const c of [
    control(sh, "scale-w", "scale w", 0.05, 4, 0.01, () => currentShape().scale[0], (x) => setShape("scale", [x, currentShape().scale[1]])),
    control(sh, "scale-h", "scale h", 0.05, 4, 0.01, () => currentShape().scale[1], (x) => setShape("scale", [currentShape().scale[0], x])),
    control(sh, "rotation", "rotation", -180, 180, 1, () => currentShape().rotation, (x) => setShape("rotation", x), { angle: true, note: "degrees, counter-clockwise as shown" }),
    control(sh, "opacity", "opacity", 0, 1, 0.01, () => currentShape().opacity, (x) => setShape("opacity", x)),
  ]) c.shape = true;

  $("keep-aspect").addEventListener("change", () => {
    const l = L(); l.keep_aspect = $("keep-aspect").checked;
    if (l.keep_aspect) setFootprint(0, l.footprint[0]);
    commit(); syncUI(); requestRender();
  });
  $("interp").addEventListener("change", () => { L().interpolation = $("interp").value; commit(); refreshCurves(); requestRender(); syncKeys(); });
  $("shape-by").addEventListener("change", () => {
    const keys = L().keys; L().shape_by = $("shape-by").value;
    setKeys(clone(keys), S.selectedKey, `the shape now follows ${L().shape_by === "dry" ? "Δry" : "Δrx"}`);
  });
  $("layer").addEventListener("change", () => {
    const to = +$("layer").value;
    $("layer").value = String(S.layer);
    guarded(() => { S.layer = to; S.selectedKey = null; commit(); syncUI(); refreshCurves(); requestRender(); });
  });
  $("tool").addEventListener("change", () => { S.tool = $("tool").value; commit(); syncUI(); drawOverlay(); });
  $("pick-by").addEventListener("change", () => { S.pickBy = $("pick-by").value; commit(); });
  $("show-mask").addEventListener("change", () => { refreshMap(); drawOverlay(); });
  $("unpin").addEventListener("click", unpin);
  $("layer-texture").addEventListener("change", () => swapTexture($("layer-texture").value));
  $("swap-texture-file").addEventListener("change", (e) => { const f = e.target.files[0]; e.target.value = ""; if (f) swapTexture("file", f); });
  $("pose").addEventListener("change", () => { S.pose = $("pose").value; commit(); requestRender(); });
  $("look-kind").addEventListener("change", readLook);
  for (const id of ["look-yaw", "look-pitch"]) $(id).addEventListener("change", readLook);
  $("job-name").addEventListener("change", () => { S.jobName = jobName(); commit(); });
  for (const id of ["resolution", "aa", "env"]) $(id).addEventListener("change", () => {
    S[id] = id === "resolution" ? +$(id).value : $(id).value; commit(); requestRender();
  });
  // camera framing and the turn
  $("cam-frame").addEventListener("change", () => { S.camera.frame = $("cam-frame").value; commit(); requestRender(); });
  $("turn").addEventListener("change", () => { const t = $("turn").value; S.turn = t === "auto" ? "auto" : +t; commit(); requestRender(); });
  $("dist-auto").addEventListener("change", () => {
    if ($("dist-auto").checked) S.camera.distance = "auto";
    else S.camera.distance = +(frame && frame.camera ? frame.camera.distance : 3).toFixed(3);
    commit(); syncUI(); requestRender();
  });
  $("distance").addEventListener("change", () => {
    const x = parseFloat($("distance").value);
    if (!(x > 0)) { say(`distance: must be a positive number (got ${JSON.stringify($("distance").value)})`, "error"); syncUI(); return; }
    S.camera.distance = x; commit(); syncUI(); requestRender();
  });
  $("target-auto").addEventListener("change", () => {
    if ($("target-auto").checked) S.camera.target = "auto";
    else S.camera.target = (frame && frame.camera ? frame.camera.target : [0, 0, 0]).map((x) => +x.toFixed(4));
    commit(); syncUI(); requestRender();
  });
  for (const a of ["x", "y", "z"]) $(`target-${a}`).addEventListener("change", () => {
    const xs = ["x", "y", "z"].map((b) => parseFloat($(`target-${b}`).value));
    if (!xs.every(Number.isFinite)) { say("target: give x, y and z as numbers (mesh coordinates after the turn), or tick auto", "error"); return; }
    S.camera.target = xs; commit(); syncUI(); requestRender();
  });
  // proxy and centre
  $("proxy").addEventListener("change", () => { L().proxy = $("proxy").value; commit(); syncUI(); requestRender(); });
  const centre = () => {
    const kind = $("center-kind").value;
    if (kind === "auto") L().center = "auto";
    else if (kind === "bone") {
      if (!$("center-bone").value) { say("O: this mesh has no humanoid bones", "error"); syncUI(); return; }
      L().center = $("center-bone").value;
    } else {
      const xs = ["x", "y", "z"].map((a) => parseFloat($(`center-${a}`).value || "0"));
      if (!xs.every(Number.isFinite)) { say("O: give x, y and z as numbers (in mesh coordinates), or choose auto", "error"); return; }
      L().center = xs;
    }
    commit(); syncUI(); requestRender();
  };
  $("center-kind").addEventListener("change", centre);
  $("center-bone").addEventListener("change", centre);
  for (const a of ["x", "y", "z"]) $(`center-${a}`).addEventListener("change", () => { $("center-kind").value = "point"; centre(); });
}

function syncControls() {
  for (const c of controls) {
    const x = c.get();
    c.num.value = +(+x).toFixed(4); c.range.value = c.angle ? wrap(x) : x;
  }
}

function syncShape() {   // the shape controls follow the keyed shape as the frames come in
  if (!S) return;
  for (const c of controls) if (c.shape && document.activeElement !== c.range && document.activeElement !== c.num) {
    const x = c.get(); c.num.value = +(+x).toFixed(4); c.range.value = c.angle ? wrap(x) : x;
  }
}

function syncMask() {
  const box = $("mask-box"), l = S.layers[S.layer], mi = scene ? scene.mesh_info || {} : {};
  $("mask-layer").textContent = l.name;
  const m = l.mask;
  const boxes = (kind, items) => items.map((it) =>
    `<label title="${it.faces} faces"><input type="checkbox" data-kind="${kind}" data-name="${esc(it.name)}" ${m[kind].includes(it.name) ? "checked" : ""}> ${esc(it.name)}</label>`).join(" ");
  const pieces = mi.pieces || [];
  const chips = m.pieces.map((id) => {
    const p = pieces[id] || { part: "?", material: "?", faces: "?" };
    return `<span class="chip" data-piece="${id}" title="${esc(p.part)} · ${esc(p.material)}, ${p.faces} faces">#${id} <span class="small">${esc(p.part)} · ${esc(p.material)}</span> <button data-remove="${id}" title="remove" aria-label="remove piece ${id}">×</button></span>`;
  }).join(" ");
  const regions = (m.regions || []).map((r, i) =>
    `<span class="chip" data-region="${i}" title="region ${r.region + 1} (${r.by}) of piece ${r.piece}">#${r.piece}.${r.region + 1} <span class="small">${esc(r.by)}</span> <button data-unregion="${i}" title="remove" aria-label="remove region ${r.region + 1} of piece ${r.piece}">×</button></span>`).join(" ");
  const none = !m.materials.length && !m.parts.length && !m.pieces.length && !(m.regions || []).length;
  box.innerHTML =
    `<div class="row" id="mask-materials">materials: ${boxes("materials", mi.materials || [])}</div>` +
    `<div class="row" id="mask-parts">parts: ${boxes("parts", (mi.parts || []).map((p) => ({ name: p.name, faces: p.faces })))}</div>` +
    `<div class="row" id="mask-pieces">pieces: ${chips || "<span class='small'>none picked</span>"}` +
    ` <input type="number" id="piece-add" min="0" step="1" placeholder="id" title="add a piece by id (tsuya inspect lists them)"></div>` +
    (regions ? `<div class="row" id="mask-regions">regions: ${regions}</div>` : "") +
    `<div class="small" id="mask-summary">${none ? "no mask: the whole mesh carries the highlight" : "the highlight covers the union of these"}</div>`;
  box.querySelectorAll("input[type=checkbox]").forEach((inp) => inp.addEventListener("change", () => {
    const k = inp.dataset.kind, n = inp.dataset.name;
    m[k] = inp.checked ? [...m[k], n] : m[k].filter((x) => x !== n);
    commit(); syncMask(); requestRender();
  }));
  box.querySelectorAll("button[data-unregion]").forEach((b) => b.addEventListener("click", () => {
    m.regions.splice(+b.dataset.unregion, 1);
    if (!m.regions.length) delete m.regions;
    commit(); syncMask(); requestRender();
  }));
  box.querySelectorAll("button[data-remove]").forEach((b) => b.addEventListener("click", () => {
    m.pieces = m.pieces.filter((p) => p !== +b.dataset.remove);
    commit(); syncMask(); requestRender();
  }));
  $("piece-add").addEventListener("change", () => {
    const id = parseInt($("piece-add").value, 10);
    if (!(id >= 0 && id < pieces.length)) { say(`piece: the mesh has pieces 0..${pieces.length - 1}`, "error"); return; }
    if (!m.pieces.includes(id)) m.pieces = [...m.pieces, id].sort((a, b) => a - b);
    commit(); syncMask(); requestRender();
  });
}

function syncUI() {
  if (!S) return;
  syncControls();
  const l = S.layers[S.layer];
  $("interp").value = l.interpolation; $("shape-by").value = l.shape_by;
  $("resolution").value = String(S.resolution); $("aa").value = S.aa; $("env").value = S.env;
  const sel = $("layer");
  sel.innerHTML = S.layers.map((x, i) => `<option value="${i}">${esc(x.name)}</option>`).join("");
  sel.value = String(S.layer);
  $("remove-layer").disabled = S.layers.length < 2;
  // camera
  $("cam-frame").value = S.camera.frame; $("turn").value = String(S.turn);
  $("dist-auto").checked = S.camera.distance === "auto";
  $("distance").value = S.camera.distance === "auto" ? "" : S.camera.distance; $("distance").disabled = S.camera.distance === "auto";
  $("target-auto").checked = S.camera.target === "auto";
  ["x", "y", "z"].forEach((a, i) => { const e = $(`target-${a}`); e.value = S.camera.target === "auto" ? "" : S.camera.target[i]; e.disabled = S.camera.target === "auto"; });
  // proxy and centre
  $("proxy").value = l.proxy;
  const bones = scene ? (scene.mesh_info || {}).bones || [] : [];
  $("center-bone").innerHTML = bones.map((b) => `<option>${esc(b)}</option>`).join("");
  const kind = l.center === "auto" ? "auto" : typeof l.center === "string" ? "bone" : "point";
  $("center-kind").value = kind;
  $("center-kind").querySelector("option[value=bone]").disabled = !bones.length;
  $("center-row").hidden = !["sphere", "ellipsoid"].includes(l.proxy);
  $("center-bone").hidden = kind !== "bone"; $("center-point").hidden = kind !== "point";
  if (kind === "bone") $("center-bone").value = l.center;
  ["x", "y", "z"].forEach((a, i) => { $(`center-${a}`).value = kind === "point" ? l.center[i] : ""; });
  syncAspect(); syncMask();
  // tools, texture, pin
  $("tool").value = S.tool; $("pick-by").value = S.pickBy; $("pick-by").disabled = S.tool !== "pick";
  $("preview-box").dataset.tool = S.tool;
  $("unpin").disabled = !l.pin;
  $("pin-info").textContent = l.pin ? `pinned to piece ${l.pin.piece} at [${l.pin.point.map((c) => fmt(c, 3)).join(", ")}]: keys give offsets` : "not pinned";
  const texs = scene ? { ...(scene.textures || {}) } : {};
  for (const x of scene ? scene.layers : []) if (!texs[x.texture]) texs[x.texture] = { name: x.texture };
  $("layer-texture").innerHTML = Object.entries(texs).map(([f, t]) => `<option value="${esc(f)}">${esc(t.name || f)}</option>`).join("") +
    `<option value="stock:hair_band">+ stock hair band</option><option value="stock:sparkle">+ stock sparkle</option><option value="file">+ texture file…</option>`;
  $("layer-texture").value = textureOf(l);
  syncPose();
  $("job-name").value = S.jobName;
  const q = S.seq;
  $("seq-kind").value = q.kind; $("seq-axis").value = q.axis; $("seq-start").value = q.start; $("seq-degrees").value = q.degrees;
  $("seq-frames").value = q.frames; $("seq-endpoint").checked = q.endpoint;
  $("seq-axis").disabled = q.kind !== "light_sweep";
  $("scrub").max = String(q.frames - 1); $("scrub").value = String(q.frame);
  $("scrub-label").textContent = `frame ${q.frame + 1}/${q.frames}: ${q.kind === "turntable" ? "view ry" : `light ${q.axis}`} = ${fmt(seqAngle(q.frame), 2)}°`;
  syncKeys(); syncHistory(); drawLatlong(); drawCurves(); showPos();
}

// ------------------------------------------------------------------ layers

async function addLayer(file) {
  if (!S || !scene) return;
  if (S.layers.length >= 4) return say("a job takes at most 4 highlight layers: remove one first", "error");
  const kind = $("add-layer-kind").value;
  let promise;
  if (file) {
    const big = sizeError([["texture", file]]);
    if (big) return say(`add layer: ${big}`, "error");
    const fd = new FormData(); fd.append("texture", file, file.name);
    promise = api(`/ui/api/scenes/${scene.id}/layers`, { method: "POST", body: fd });
  } else promise = api(`/ui/api/scenes/${scene.id}/layers?stock=${kind}`, { method: "POST" });
  try {
    const sc = await promise;
    const before = new Set(scene.layers.map((l) => l.name));
    scene = sc;
    const added = sc.layers.filter((l) => !before.has(l.name));
    for (const l of added) { loadImage(l.texture); S.layers.push(layerFromScene(l)); }
    S.layer = S.layers.length - 1; S.selectedKey = null; S.override = null;
    commit(); syncUI(); refreshCurves(); requestRender();
    say(`layer ${added.map((l) => l.name).join(", ")} added: pick its pieces by clicking the preview`, "ok");
    centreNew(S.layer);
  } catch (e) { say(`add layer: ${e.message}`, "error"); }
}

function removeLayer() {
  if (!S || S.layers.length < 2) return;
  const [gone] = S.layers.splice(S.layer, 1);
  S.layer = Math.min(S.layer, S.layers.length - 1); S.selectedKey = null; S.override = null;
  commit(); syncUI(); refreshCurves(); requestRender();
  say(`layer ${gone.name} left out (Undo brings it back)`, "ok");
}

// A layer's texture changed in place: its mask, keys and pin stay. A stock texture or a
// file is added to the scene first (POST /ui/api/scenes/ID/textures).
async function swapTexture(value, file) {
  const l = S.layers[S.layer];
  if (value === "file" && !file) { $("layer-texture").value = textureOf(l); $("swap-texture-file").click(); return; }
  const big = file && sizeError([["texture", file]]);
  if (big) { say(big, "error"); syncUI(); return; }
  try {
    let tex = value;
    if (value.startsWith("stock:") || value === "file") {
      let d;
      if (file) { const fd = new FormData(); fd.append("texture", file, file.name); d = await api(`/ui/api/scenes/${scene.id}/textures`, { method: "POST", body: fd }); }
      else d = await api(`/ui/api/scenes/${scene.id}/textures?stock=${value.slice(6)}`, { method: "POST" });
      scene = d.scene; tex = d.texture;
    }
    await loadImage(tex);
    l.texture = tex === sceneLayer(l).texture ? null : tex;
    l.keep_aspect = null;
    commit(); syncUI(); requestRender();
    say(`${l.name} now shows ${(scene.textures[tex] || {}).name || tex} (mask, keys and pin kept; Undo: the previous texture)`, "ok");
  } catch (e) { say(`texture${file ? ` ${file.name}` : ""}: ${e.message}`, "error"); syncUI(); }
}

// The avatar's pose, expressions and gaze (the job's pose, expressions and look_at).
function syncPose() {
  const av = (scene && scene.mesh_info && scene.mesh_info.avatar) || { skinned: false, expressions: [], look_at: null };
  $("pose-box").hidden = !scene || !(av.skinned || av.expressions.length || av.look_at);
  $("pose").value = typeof S.pose === "string" ? S.pose : "rest";
  $("pose").disabled = !av.skinned;
  const box = $("expressions");
  const names = av.expressions;
  if (box.dataset.names !== names.join(",")) {
    box.dataset.names = names.join(",");
    box.innerHTML = names.map((n, i) => `<div class="ctl"><label for="expr-${i}">${esc(n)}</label>` +
      `<input type="range" id="expr-${i}" data-name="${esc(n)}" min="0" max="1" step="0.05">` +
      `<input type="number" id="expr-${i}-num" data-name="${esc(n)}" min="0" max="1" step="0.05" aria-label="${esc(n)} weight"></div>`).join("");
    box.querySelectorAll("input").forEach((inp) => {
      inp.addEventListener(inp.type === "range" ? "input" : "change", () => {
        const x = clamp(parseFloat(inp.value) || 0, 0, 1), n = inp.dataset.name;
        if (x > 0) S.expressions[n] = x; else delete S.expressions[n];
        syncPose(); requestRender();
      });
      inp.addEventListener("change", () => commit());
    });
  }
  box.querySelectorAll("input").forEach((inp) => { if (document.activeElement !== inp) inp.value = S.expressions[inp.dataset.name] || 0; });
  const la = S.look_at;
  $("look-kind").value = la === null ? "none" : la === "camera" ? "camera" : "angles";
  $("look-kind").disabled = !av.look_at;
  $("look-angles").hidden = !(la && la !== "camera");
  if (la && la !== "camera") { $("look-yaw").value = la.yaw; $("look-pitch").value = la.pitch; }
}
function readLook() {
  const k = $("look-kind").value;
  if (k === "none") S.look_at = null;
  else if (k === "camera") S.look_at = "camera";
  else S.look_at = { yaw: parseFloat($("look-yaw").value) || 0, pitch: parseFloat($("look-pitch").value) || 0 };
  commit(); syncPose(); requestRender();
}

// ------------------------------------------------------------------ sequence scrub

function seqAngle(i) {   // tsuya.sequence._steps
  const q = S.seq;
  if (q.frames <= 1) return q.start;
  return q.start + q.degrees * i / (q.endpoint ? q.frames - 1 : q.frames);
}
function seqSpec() {
  const q = S.seq;
  const s = { kind: q.kind, frames: q.frames, start: q.start, degrees: q.degrees, endpoint: q.endpoint };
  if (q.kind === "light_sweep") s.axis = q.axis;
  return s;
}
function scrubTo(i) {
  if (S.override) return guarded(() => scrubTo(i));
  const q = S.seq;
  q.frame = clamp(Math.round(i), 0, q.frames - 1);
  const a = seqAngle(q.frame);
  if (q.kind === "turntable") S.view.ry = a; else S.light[q.axis] = a;
  S.override = null;
  syncUI(); requestRender();
}
function setupSequence() {
  const read = () => {
    const q = S.seq;
    const n = parseInt($("seq-frames").value, 10), st = parseFloat($("seq-start").value), dg = parseFloat($("seq-degrees").value);
    if (!(n >= 1 && n <= 2000) || !Number.isFinite(st) || !Number.isFinite(dg)) {
      say("sequence: frames must be 1–2000, start and degrees finite numbers", "error"); syncUI(); return;
    }
    Object.assign(q, { kind: $("seq-kind").value, axis: $("seq-axis").value, start: st, degrees: dg, frames: n, endpoint: $("seq-endpoint").checked });
    q.frame = Math.min(q.frame, n - 1);
    commit(); scrubTo(q.frame);
  };
  for (const id of ["seq-kind", "seq-axis", "seq-start", "seq-degrees", "seq-frames", "seq-endpoint"]) $(id).addEventListener("change", () => S && read());
  $("scrub").addEventListener("input", () => { if (S) { stopPlay(); scrubTo(+$("scrub").value); } });
  $("scrub").addEventListener("change", () => S && commit());
  $("play").addEventListener("click", () => {
    if (!S) return;
    if (playTimer) return stopPlay();
    $("play").textContent = "■";
    playTimer = setInterval(() => { if (!inflight && doneSeq === wantSeq) scrubTo((S.seq.frame + 1) % S.seq.frames); }, 30);
  });
}
function stopPlay() { if (playTimer) { clearInterval(playTimer); playTimer = null; $("play").textContent = "▶"; if (S) commit(); } }

// ------------------------------------------------------------------ files, jobs

function keyFileOf(l) {
  const kf = { version: 1, interpolation: l.interpolation, v_range: l.v_range, keys: l.keys };
  if (l.shape_by !== "dry") kf.shape_by = l.shape_by;
  return kf;
}

async function saveKeys() {
  if (!S) return;
  const l = S.layers[S.layer];
  try {
    const r = await api(`/ui/api/keyfile?name=${encodeURIComponent(l.name)}`, { method: "POST", json: keyFileOf(l), raw: true });
    download(await r.blob(), `${l.name}.json`);
    say(`saved ${l.name}.json: ${l.keys.length} key(s), ${l.interpolation}, v range [${l.v_range}]`, "ok");
  } catch (e) { say(`save key file: ${e.message}`, "error"); }
}

async function openKeys(file) {
  if (!S || !file) return;
  let data;
  try { data = JSON.parse(await file.text()); }
  catch (e) { return say(`key file ${file.name}: not valid JSON (${e.message}); nothing was changed`, "error"); }
  try {
    const r = await api("/ui/api/keyfile", { method: "POST", json: data, raw: true });
    const kf = await r.json();
    const l = S.layers[S.layer];
    l.interpolation = kf.interpolation; l.v_range = kf.v_range; l.keys = kf.keys; l.shape_by = kf.shape_by || "dry";
    S.selectedKey = null; S.override = null;
    commit(); syncUI(); refreshCurves(); requestRender();
    say(`${file.name}: ${kf.keys.length} key(s) loaded into ${l.name} (Undo restores the previous keys)`, "ok");
  } catch (e) { say(`key file ${file.name}: ${e.message}; nothing was changed`, "error"); }
}

function jobName() { return $("job-name").value.trim() || "editor"; }   // (kept in the state: a reload keeps it)

async function saveScene() {
  if (!S || !scene) return;
  const name = jobName();
  try {
    const r = await api(`/ui/api/scenes/${scene.id}/save`, {
      method: "POST", json: { state: { ...renderPayload(), override: null }, sequence: seqSpec(), name, exr: $("job-exr").checked }, raw: true });
    download(await r.blob(), `${name}.zip`);
    say(`saved ${name}.zip: ${name}/job.json with ${S.layers.length} layer(s) and their keys, keys/*.json, assets/; ` +
      `render it with: tsuya render ${name}/job.json`, "ok");
  } catch (e) { say(`save scene: ${e.message}`, "error"); }
}

async function submitJob() {
  if (!S || !scene) return;
  if (!info.jobs) return say("this service has no job endpoint (/v1/jobs); save the scene instead", "error");
  const name = jobName();
  const st = $("job-status");
  try {
    st.textContent = "storing assets…";
    const { spec, frames } = await api(`/ui/api/scenes/${scene.id}/jobspec`, {
      method: "POST", json: { state: { ...renderPayload(), override: null }, sequence: seqSpec(), name, exr: $("job-exr").checked } });
    const job = await api("/v1/jobs", { method: "POST", json: { spec } });
    st.innerHTML = "";
    const a = document.createElement("a"); a.href = `/v1/jobs/${job.id}`; a.target = "_blank"; a.textContent = job.id.slice(0, 8);
    st.append("job ", a, ` queued: ${frames} frame(s)`);
    st.dataset.job = job.id;
    say(`job ${job.id} submitted (${frames} frames)`, "ok");
    pollJob(job.id);
  } catch (e) { st.textContent = ""; say(`submit job: ${e.message}`, "error"); }
}
async function pollJob(id) {
  const st = $("job-status");
  for (let i = 0; i < 600 && st.dataset.job === id; i++) {
    try {
      const j = await api(`/v1/jobs/${id}`);
      st.dataset.state = j.state;
      const bits = [`job ${id.slice(0, 8)}: ${j.state}, ${j.frames.done}/${j.frames.total} frames`];
      if (j.error) bits.push(j.error);
      st.textContent = bits.join(" — ");
      if (j.state === "done") {
        const a = document.createElement("a"); a.href = `/v1/jobs/${id}/artifacts/frames.zip`; a.textContent = "frames.zip";
        st.append(" ", a);
      }
      if (["done", "failed", "cancelled"].includes(j.state)) return;
    } catch (e) { st.textContent = `job ${id.slice(0, 8)}: ${e.message}`; return; }
    await new Promise((ok) => setTimeout(ok, 1000));
  }
}

// ------------------------------------------------------------------ start

function setupButtons() {
  $("load-demo").addEventListener("click", () => {
    const which = $("demo-which").value;
    newScene(api(`/ui/api/scenes/demo?which=${which}`, { method: "POST" }), "demo");
  });
  $("upload-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const fd = new FormData();
    const files = [];
    for (const f of ["mesh", "texture", "keys", "background"]) { const x = $(`up-${f}`).files[0]; if (x) { fd.append(f, x, x.name); files.push([f, x]); } }
    if (!fd.has("mesh")) return say("files: choose at least a mesh (a VRM, glTF, OBJ, ...)", "error");
    const big = sizeError(files);
    if (big) return say(`files: ${big}`, "error");
    newScene(api("/ui/api/scenes", { method: "POST", body: fd }), "files");
  });
  $("add-key").addEventListener("click", addKey);
  $("update-key").addEventListener("click", updateKey);
  $("delete-key").addEventListener("click", deleteKey);
  $("clear-keys").addEventListener("click", clearKeys);
  $("revert-pos").addEventListener("click", () => { if (S && S.override) { S.override = null; commit(); requestRender(); syncShape(); } });
  $("add-layer").addEventListener("click", () => { if ($("add-layer-kind").value === "file") $("add-layer-file").click(); else addLayer(null); });
  $("add-layer-file").addEventListener("change", (e) => { const f = e.target.files[0]; e.target.value = ""; if (f) addLayer(f); });
  $("remove-layer").addEventListener("click", removeLayer);
  $("undo").addEventListener("click", undo);
  $("redo").addEventListener("click", redo);
  $("save-keys").addEventListener("click", saveKeys);
  $("open-keys").addEventListener("change", (e) => { openKeys(e.target.files[0]); e.target.value = ""; });
  $("save-scene").addEventListener("click", saveScene);
  $("submit-job").addEventListener("click", submitJob);
  $("token").addEventListener("change", () => { sessionStorage.setItem("tsuya.token", $("token").value.trim()); start(); });
  document.addEventListener("keydown", (e) => {
    if (e.target.tagName === "INPUT" && e.target.type !== "range") return;
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "z") { e.preventDefault(); e.shiftKey ? redo() : undo(); }
    if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === "y") { e.preventDefault(); redo(); }
  });
}

async function start() {
  try { info = await api("/ui/api/info"); } catch (e) { say(e.message, "error"); }
  $("token-box").hidden = !info.auth;
  $("submit-job").disabled = !info.jobs;
  if (!info.jobs) $("submit-job").title = "this service has no /v1/jobs endpoint";
  let saved = null;
  try { saved = JSON.parse(localStorage.getItem(LS_KEY) || "null"); } catch (_) { saved = null; }
  if (!saved || !saved.state) { say("Load a demo, or your own avatar or mesh (a VRM, glTF, ...), to begin."); syncHistory(); return; }
  S = saved.state; undoStack = saved.undo || []; redoStack = saved.redo || [];
  committed = JSON.stringify(S);
  try {
    await openScene(S.sceneId);
    S = normalize(S, scene);
    say("work in progress restored", "ok");
  } catch (e) {
    if (e.status === 401) { say("this service needs a token: enter it above", "error"); return; }
    if (S.sceneKind === "demo") {
      try {
        const sc = await api("/ui/api/scenes/demo", { method: "POST" });
        useScene(sc); S.sceneId = sc.id; S = normalize(S, sc); commit();
        say("the demo scene was made again; your keys are kept", "ok");
      } catch (e2) { say(`demo: ${e2.message}`, "error"); return; }
    } else {
      say(`the scene's files are no longer on the server (${e.message}). Your keys are kept: save the key file, or load the files again.`, "error");
      return;
    }
  }
  syncUI(); refreshCurves(); requestRender();
}

window.tsuya = {
  stats,
  get state() { return S; },
  get scene() { return scene; },
  get frame() { return frame; },
  get info() { return info; },
  idle: () => !!scene && !inflight && doneSeq === wantSeq && !drag && !picking && !guarding && !fmapBusy && !dragModel && !handleDrag,
  settled: () => !!scene && !inflight && doneSeq === wantSeq,
  payload: () => renderPayload(),
  previewBase64: async () => {
    if (!lastBlob) return null;
    const b = new Uint8Array(await lastBlob.arrayBuffer());
    let s = ""; for (let i = 0; i < b.length; i += 0x8000) s += String.fromCharCode.apply(null, b.subarray(i, i + 0x8000));
    return btoa(s);
  },
  get map() { return fmap; },
  refreshMap: () => refreshMap().then((m) => !!m),
  handles: () => handles(),
  latlongPoint: (u, v) => ({ x: (LL.M + u * LL.W) / $("latlong").width, y: v * LL.H / $("latlong").height }),
};

setupControls(); setupSequence(); setupLatlong(); setupPreview(); setupButtons(); drawLatlong(); drawCurves();
start();
