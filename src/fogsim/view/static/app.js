// fogsim view: the single-page app (plain JS, no build step). The server does all the fog.
"use strict";

const $ = (id) => document.getElementById(id);
const state = { info: null, frames: [], frameSpec: {}, sources: [], scan: null, runs: [], run: null };

// ---------------------------------------------------------------- helpers
async function getJSON(url) {
  const r = await fetch(url);
  const body = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
  if (!r.ok) throw new Error(body.error || `HTTP ${r.status}`);
  return body;
}
function qs(obj) {
  const p = new URLSearchParams();
  for (const [k, v] of Object.entries(obj)) if (v !== undefined && v !== null && v !== "") p.set(k, v);
  return p.toString();
}
// MOR sliders are logarithmic: 0..1000 -> 5 m .. 5000 m
const morOf = (v) => Math.round(5 * Math.pow(1000, v / 1000) * 10) / 10;
const sliderOf = (mor) => Math.round(1000 * Math.log(mor / 5) / Math.log(1000));
// "latest request wins": at most one update in flight, the newest queued one after it
function serial(fn) {
  let busy = false, again = false;
  const run = async () => {
    if (busy) { again = true; return; }
    busy = true;
    try { do { again = false; await fn(); } while (again); } finally { busy = false; }
  };
  return run;
}
// the URL of a served file: every path segment percent-encoded (encodeURI keeps "#" and "?",
// which would end the path: "a#1.png" must be /files/a%231.png)
const fileURL = (path) => "/files/" + String(path).split("/").map(encodeURIComponent).join("/");
function setImage(img, blob) {
  const old = img.dataset.url;
  const url = URL.createObjectURL(blob);
  img.dataset.url = url;
  img.src = url;
  if (old) setTimeout(() => URL.revokeObjectURL(old), 1000);
}
async function fetchImage(url, img) {
  const r = await fetch(url);
  if (!r.ok) {
    const body = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
    throw new Error(body.error);
  }
  const secs = r.headers.get("X-Fogsim-Seconds");
  setImage(img, await r.blob());
  await img.decode().catch(() => {});
  return secs;
}

// ---------------------------------------------------------------- tabs
function showTab(name) {
  document.querySelectorAll("#tabs button").forEach((b) => b.classList.toggle("active", b.dataset.tab === name));
  document.querySelectorAll(".tab").forEach((s) => s.classList.toggle("active", s.id === `tab-${name}`));
  if (name === "lidar" && !state.scan) updateLidar();
  if (name === "datasets" && !state.runs.length) loadRuns();
  history.replaceState(null, "", `#${name}`);
}

// ---------------------------------------------------------------- frame view
function fogParams() {
  const p = { mor: morOf(+$("mor").value), mode: $("mode").value, refine: $("refine").value };
  const ak = $("airlight-kind").value;
  if (ak === "rgb") {
    const h = $("airlight-color").value;
    p.airlight = [1, 3, 5].map((i) => (parseInt(h.substr(i, 2), 16) / 255).toFixed(4)).join(",");
  } else p.airlight = ak;
  if ($("height-on").checked) {
    p.height_fog = $("height").value;
    if ($("fog-top").value) p.fog_top = $("fog-top").value;
  }
  if ($("fog-field").value !== "none") { p.fog_field = $("fog-field").value; p.fog_seed = $("fog-seed").value; }
  if ($("night").checked) {
    p.night = 1; p.white_nits = $("white-nits").value;
    if ($("lights").value) p.lights = $("lights").value;
  }
  if ($("camera-height").value) p.camera_height = $("camera-height").value;
  return p;
}
function frameParams() { return { ...state.frameSpec, ...fogParams() }; }

const updateFrame = serial(async () => {
  const p = frameParams();
  const q = qs(p);
  $("mor-value").textContent = `${p.mor} m`;
  $("frame-error").textContent = "";
  const t0 = performance.now();
  try {
    const secs = await fetchImage(`/api/frame/image?what=foggy&${q}`, $("foggy"));
    const ms = performance.now() - t0;
    await fetchImage(`/api/frame/image?what=transmittance&${q}`, $("transmittance"));
    const info = await getJSON(`/api/frame/info?${q}`);
    $("command").textContent = info.command;
    $("parameters").textContent = JSON.stringify(info.parameters, null, 1);
    const pr = info.parameters;
    $("foggy-caption").textContent = `foggy: MOR ${(+pr.mor_m).toFixed(1)} m, beta ${(+pr.sigma_t_per_m).toPrecision(4)}/m, ${pr.config}`;
    $("frame-status").textContent = `update ${ms.toFixed(0)} ms (fog ${(1000 * secs).toFixed(0)} ms on the server), ${info.shape[1]}x${info.shape[0]}`;
    $("download").href = `/api/frame/image?what=foggy&fmt=png&${q}`;
    $("download-inputs").classList.toggle("hidden", !info.embedded);
    document.body.dataset.frameUpdates = String(1 + +(document.body.dataset.frameUpdates || 0));
  } catch (e) {
    $("frame-error").textContent = e.message;
  }
});

async function loadFrameStatic() {
  const q = qs({ ...state.frameSpec, mor: 100 });
  try {
    await Promise.all([fetchImage(`/api/frame/image?what=depth&${q}`, $("depth")),
                       fetchImage(`/api/frame/image?what=clear&${q}`, $("clear"))]);
  } catch (e) { $("frame-error").textContent = e.message; }
}
function selectFrame(id) {
  const f = state.frames.find((x) => x.id === id) || state.frames[0];
  state.frameSpec = {};
  for (const k of ["rgb", "depth", "depth_kind", "depth_scale", "disparity", "camera", "intrinsics"]) if (f[k]) state.frameSpec[k] = f[k];
  $("in-rgb").value = f.rgb || ""; $("in-depth").value = f.depth || ""; $("in-depth-kind").value = f.depth_kind || "z";
  $("in-depth-scale").value = f.depth_scale || ""; $("in-disparity").value = f.disparity || "";
  $("in-camera").value = f.camera || ""; $("in-intrinsics").value = f.intrinsics || "";
  loadFrameStatic(); updateFrame();
}
function applyInputs() {
  state.frameSpec = { rgb: $("in-rgb").value, depth: $("in-depth").value, depth_kind: $("in-depth").value ? $("in-depth-kind").value : "",
                      depth_scale: $("in-depth-scale").value, disparity: $("in-disparity").value,
                      camera: $("in-camera").value, intrinsics: $("in-intrinsics").value };
  loadFrameStatic(); updateFrame();
}

// ---------------------------------------------------------------- LiDAR view
const COLORS = [[154, 165, 177], [59, 130, 246], [245, 158, 11], [239, 68, 68]];
function b64(s, Type) {
  const bin = atob(s); const u8 = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) u8[i] = bin.charCodeAt(i);
  return new Type(u8.buffer);
}
function drawPoints(canvas, xyz, labels, project) {
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height;
  const img = ctx.createImageData(W, H);
  const d = img.data;
  for (let i = 0; i < d.length; i += 4) { d[i] = 18; d[i + 1] = 22; d[i + 2] = 30; d[i + 3] = 255; }
  const n = labels.length;
  for (let i = 0; i < n; i++) {
    const uv = project(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
    if (!uv) continue;
    const u = uv[0] | 0, v = uv[1] | 0;
    if (u < 0 || v < 0 || u >= W - 1 || v >= H - 1) continue;
    const c = COLORS[labels[i]] || COLORS[0];
    for (const o of [0, 4, 4 * W, 4 * W + 4]) {
      const k = 4 * (v * W + u) + o;
      d[k] = c[0]; d[k + 1] = c[1]; d[k + 2] = c[2];
    }
  }
  ctx.putImageData(img, 0, 0);
}
function bev(canvas, range) {
  const s = canvas.width / (2 * range);
  return (x, y) => [canvas.width / 2 - y * s, canvas.height / 2 - x * s];
}
function perspective(canvas, yawDeg) {
  const yaw = yawDeg * Math.PI / 180, el = 22 * Math.PI / 180, dist = 38, target = [8, 0, 0];
  const eye = [target[0] + dist * Math.cos(el) * Math.cos(yaw), target[1] + dist * Math.cos(el) * Math.sin(yaw), 1.7 + dist * Math.sin(el)];
  const f = [target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]];
  const fl = Math.hypot(...f); f[0] /= fl; f[1] /= fl; f[2] /= fl;
  let r = [f[1], -f[0], 0]; const rl = Math.hypot(...r); r = r.map((v) => v / rl);
  const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
  const foc = canvas.width * 0.8, cx = canvas.width / 2, cy = canvas.height / 2;
  return (x, y, z) => {
    const v0 = x - eye[0], v1 = y - eye[1], v2 = z - eye[2];
    const zc = v0 * f[0] + v1 * f[1] + v2 * f[2];
    if (zc < 0.5) return null;
    return [cx + foc * (v0 * r[0] + v1 * r[1] + v2 * r[2]) / zc, cy - foc * (v0 * u[0] + v1 * u[1] + v2 * u[2]) / zc];
  };
}
function drawScan() {
  const s = state.scan;
  if (!s) return;
  const range = +$("lidar-range").value, yaw = +$("lidar-yaw").value;
  $("lidar-range-value").textContent = `${range} m`;
  for (const [which, xyz, lab] of [["before", s.bxyz, s.blab], ["after", s.axyz, s.alab]]) {
    drawPoints($(`lidar-bev-${which}`), xyz, lab, bev($(`lidar-bev-${which}`), range));
    drawPoints($(`lidar-persp-${which}`), xyz, lab, perspective($(`lidar-persp-${which}`), yaw));
  }
  document.body.dataset.lidarDraws = String(1 + +(document.body.dataset.lidarDraws || 0));
}
const updateLidar = serial(async () => {
  const mor = morOf(+$("lidar-mor").value);
  $("lidar-mor-value").textContent = `${mor} m`;
  $("lidar-error").textContent = "";
  const src = $("lidar-source").value || "embedded";
  const p = { source: src, mor, sensor: $("lidar-sensor").value, mode: $("lidar-mode").value, seed: $("lidar-seed").value };
  try {
    const r = await getJSON(`/api/lidar/scan?${qs(p)}`);
    state.scan = { bxyz: b64(r.before_xyz, Float32Array), blab: b64(r.before_labels, Uint8Array),
                   axyz: b64(r.after_xyz, Float32Array), alab: b64(r.after_labels, Uint8Array) };
    drawScan();
    $("lidar-counts").textContent = `${r.n_before} points before, ${r.n_after} after (${r.seconds * 1000 | 0} ms): ` +
      Object.entries(r.counts).map(([k, v]) => `${k} ${v}`).join(", ");
    $("lidar-command").textContent = r.command || "";
    $("lidar-command").classList.toggle("hidden", !r.command);
    const source = state.sources.find((x) => x.id === src) || {};
    const fig = $("lidar-camera-fig");
    if (source.camera === "embedded") {
      fig.classList.remove("hidden");
      $("lidar-camera-caption").textContent = `camera frame of the same street, MOR ${mor} m`;
      await fetchImage(`/api/frame/image?what=foggy&${qs({ mor })}`, $("lidar-camera"));
    } else if (source.camera) {
      fig.classList.remove("hidden");
      $("lidar-camera-caption").textContent = `camera: ${source.camera}`;
      $("lidar-camera").src = `/api/thumb?${qs({ path: source.camera, w: 640 })}`;
    } else fig.classList.add("hidden");
  } catch (e) { $("lidar-error").textContent = e.message; }
});

// ---------------------------------------------------------------- dataset browser
async function loadRuns() {
  try {
    const r = await getJSON("/api/runs");
    state.runs = r.runs;
    const sel = $("run-select");
    sel.innerHTML = "";
    for (const run of r.runs) sel.add(new Option(`${run.run || "."} (${run.frames} frames, ${run.failed} failed)`, run.run));
    $("run-list").textContent = r.runs.length ? `${r.runs.length} run(s) with a manifest.jsonl` : "no manifest.jsonl under the served folder";
    if (r.runs.length) selectRun(r.runs[0].run);
  } catch (e) { $("run-list").textContent = e.message; }
}
function selectRun(run) {
  const info = state.runs.find((x) => x.run === run);
  const dsel = $("density-filter"); const keep = dsel.value;
  dsel.innerHTML = ""; dsel.add(new Option("all", ""));
  for (const d of (info ? info.densities : [])) dsel.add(new Option(d, d));
  if ([...dsel.options].some((o) => o.value === keep)) dsel.value = keep;
  loadRun();
}
async function loadRun() {
  const run = $("run-select").value;
  const p = { run, status: $("status-filter").value, density: $("density-filter").value };
  const grid = $("frame-grid");
  try {
    const r = await getJSON(`/api/run?${qs(p)}`);
    state.run = r;
    grid.innerHTML = "";
    for (const f of r.frames) {
      const div = document.createElement("div");
      div.className = "thumb" + (f.status !== "ok" ? " failed" : "");
      div.dataset.frame = f.frame;
      const foggy = f.outputs.filter((o) => o.kind === "foggy" && (!p.density || o.density === p.density));
      if (foggy.length) {
        const img = document.createElement("img");
        img.loading = "lazy"; img.alt = f.frame;
        img.src = `/api/thumb?${qs({ path: foggy[0].path, w: 240 })}`;
        div.appendChild(img);
      } else {
        const no = document.createElement("div"); no.className = "nothumb";
        no.textContent = f.status === "ok" ? "no image" : "failed"; div.appendChild(no);
      }
      const cap = document.createElement("div");
      cap.textContent = `${f.frame}${foggy.length ? " · " + foggy[0].density : ""}`;
      div.appendChild(cap);
      div.addEventListener("click", () => showDetail(f, div));
      grid.appendChild(div);
    }
    $("run-list").textContent = `${r.frames.length} of ${r.total} frames shown`;
  } catch (e) { $("run-list").textContent = e.message; }
}
function showDetail(f, div) {
  document.querySelectorAll(".thumb.selected").forEach((x) => x.classList.remove("selected"));
  div.classList.add("selected");
  $("frame-detail").classList.remove("hidden");
  $("detail-title").textContent = `${f.frame} — ${f.status}`;
  $("detail-error").textContent = f.error || "";
  const shown = { status: f.status, params: f.params, timings_s: f.timings_s, airlight: f.airlight,
                  fogsim_version: f.fogsim_version, clear: f.clear, outputs: f.outputs.map((o) => o.path) };
  $("detail-params").textContent = JSON.stringify(shown, null, 1);
  const sel = $("detail-output"); sel.innerHTML = "";
  for (const o of f.outputs.filter((o) => o.kind === "foggy" || o.kind === "transmittance")) sel.add(new Option(`${o.kind} ${o.density || ""}: ${o.path}`, o.path));
  const want = $("density-filter").value;
  const pick = f.outputs.find((o) => o.kind === "foggy" && (!want || o.density === want));
  if (pick) sel.value = pick.path;
  $("compare-clear").src = f.clear ? fileURL(f.clear) : "";
  $("compare").classList.toggle("hidden", !sel.value);
  updateCompare();
}
function updateCompare() {
  const path = $("detail-output").value;
  if (path) $("compare-foggy").src = fileURL(path);
  const x = +$("compare-slider").value;
  $("compare-foggy").style.clipPath = `inset(0 0 0 ${x}%)`;
}

// ---------------------------------------------------------------- start
async function init() {
  document.querySelectorAll("#tabs button").forEach((b) => b.addEventListener("click", () => showTab(b.dataset.tab)));
  const info = await getJSON("/api/info");
  state.info = info;
  $("root-info").textContent = info.root ? `serving ${info.root}` : "embedded demo data (no folder served)";
  for (const p of info.ranking_pages) {
    const a = document.createElement("a");
    a.href = fileURL(p); a.textContent = `ranking: ${p}`; a.target = "_blank";
    $("ranking-links").appendChild(a);
  }
  for (const k of info.field_kinds) $("fog-field").add(new Option(k, k));
  for (const s of info.sensors) $("lidar-sensor").add(new Option(s, s));
  $("lidar-sensor").value = "hdl64";
  $("mor").value = sliderOf(150);
  $("lidar-mor").value = sliderOf(50);

  const fr = await getJSON("/api/frames");
  state.frames = fr.frames;
  for (const f of fr.frames) $("frame-select").add(new Option(f.label, f.id));
  if (info.start_file && fr.frames.some((f) => f.id === info.start_file)) $("frame-select").value = info.start_file;
  $("frame-select").addEventListener("change", () => selectFrame($("frame-select").value));
  $("in-apply").addEventListener("click", applyInputs);
  for (const id of ["mor", "height", "white-nits", "fog-seed", "fog-top", "camera-height", "lights"]) $(id).addEventListener("input", updateFrame);
  for (const id of ["mode", "refine", "fog-field", "night", "airlight-color"]) $(id).addEventListener("change", updateFrame);
  $("airlight-color").addEventListener("input", updateFrame);
  $("airlight-kind").addEventListener("change", () => { $("airlight-color").disabled = $("airlight-kind").value !== "rgb"; updateFrame(); });
  $("height-on").addEventListener("change", () => { $("height").disabled = $("fog-top").disabled = !$("height-on").checked; updateFrame(); });
  $("height").addEventListener("input", () => { $("height-value").textContent = `${$("height").value} m`; });
  selectFrame($("frame-select").value);

  const ls = await getJSON("/api/lidar/sources");
  state.sources = ls.sources;
  for (const s of ls.sources) $("lidar-source").add(new Option(s.label, s.id));
  for (const id of ["lidar-mor", "lidar-seed"]) $(id).addEventListener("input", updateLidar);
  for (const id of ["lidar-source", "lidar-sensor", "lidar-mode"]) $(id).addEventListener("change", updateLidar);
  for (const id of ["lidar-range", "lidar-yaw"]) $(id).addEventListener("input", drawScan);

  $("run-select").addEventListener("change", () => selectRun($("run-select").value));
  for (const id of ["status-filter", "density-filter"]) $(id).addEventListener("change", loadRun);
  $("runs-refresh").addEventListener("click", loadRuns);
  $("compare-slider").addEventListener("input", updateCompare);
  $("detail-output").addEventListener("change", updateCompare);

  const tab = location.hash.replace("#", "");
  if (["lidar", "datasets"].includes(tab)) showTab(tab);
  document.body.dataset.ready = "1";
}
init().catch((e) => { document.body.dataset.ready = "error"; $("frame-error").textContent = e.message; });
