// The geoaware viewer's page: picks a crop, asks the server for novel views
// as the sliders move (debounced; only the newest answer is shown) and draws
// the latent and the pose on a canvas that turns with the mouse.
"use strict";

const $ = (id) => document.getElementById(id);
const state = { info: null, crop: null, upload: null, yaw: 0, pitch: 0, roll: 0, blend: 1, background: "own" };
// What the page measured: one entry per view shown, from the event that asked
// for it to the decoded image on screen (read by the browser test).
window.viewerStats = { views: [], errors: [] };

function status(text, isError) {
  const s = $("status");
  s.textContent = text;
  s.className = isError ? "error" : "";
  if (isError) window.viewerStats.errors.push(text);
}

async function json(url, options) {
  const r = await fetch(url, options);
  const body = await r.json();
  if (!r.ok) throw new Error(body.error || r.statusText);
  return body;
}

// A picker: split, sequence, camera and frame of the run's dataset.
function makePicker(root, preferSplit, onChange) {
  root.innerHTML = `<label>split <select class="split"></select></label>
    <label>sequence <select class="sequence"></select></label>
    <label>camera <select class="camera"></select></label>
    <label>frame <input class="frame" type="number" min="0" value="0"></label>
    <input class="frame-range" type="range" min="0" value="0" aria-label="${root.id} frame">`;
  const q = (c) => root.querySelector(c);
  const [split, seq, cam, frame, range] = [".split", ".sequence", ".camera", ".frame", ".frame-range"].map(q);
  const seqs = state.info.sequences;
  const splits = [...new Set(seqs.map((s) => s.split))].sort((a, b) => (a === preferSplit ? -1 : b === preferSplit ? 1 : a.localeCompare(b)));
  split.innerHTML = splits.map((s) => `<option>${s}</option>`).join("");
  const current = () => seqs[Number(seq.value)];
  function fillSequences() {
    seq.innerHTML = seqs.map((s, i) => [s, i]).filter(([s]) => s.split === split.value)
      .map(([s, i]) => `<option value="${i}">${s.subject}/${s.name}</option>`).join("");
    fillCameras();
  }
  function fillCameras() {
    const s = current();
    cam.innerHTML = s.cameras.map((c) => `<option>${c}</option>`).join("");
    frame.max = range.max = s.frames - 1;
    if (Number(frame.value) > s.frames - 1) frame.value = range.value = 0;
  }
  split.onchange = () => { fillSequences(); onChange(); };
  seq.onchange = () => { fillCameras(); onChange(); };
  cam.onchange = onChange;
  frame.oninput = () => { range.value = frame.value; onChange(); };
  range.oninput = () => { frame.value = range.value; onChange(); };
  fillSequences();
  return {
    value: () => { const s = current(); return `${s.subject}/${s.name}/${cam.value}/${frame.value}`; },
    cameras: () => current().cameras,
    set: (text) => {
      const [subject, name, camera, f] = text.split("/");
      const i = seqs.findIndex((s) => s.subject === subject && s.name === name);
      if (i < 0) return false;
      split.value = seqs[i].split; fillSequences(); seq.value = String(i); fillCameras();
      cam.value = camera; frame.value = range.value = f;
      return true;
    },
  };
}

let cropPicker, appearancePicker;

function viewParams(withAngles) {
  const p = new URLSearchParams({ crop: state.crop });
  if (withAngles) { p.set("yaw", state.yaw); p.set("pitch", state.pitch); p.set("roll", state.roll); }
  if ($("use-appearance").checked) { p.set("appearance", appearancePicker.value()); p.set("blend", state.blend); }
  if (state.background !== "own") p.set("background", state.background);
  return p;
}

// Only the newest request's answer is shown; the latency of a view runs from
// the input event that asked for it.
let viewSeq = 0, viewTimer = null, latentTimer = null;
function requestView(eventTime) {
  const t0 = eventTime ?? performance.now();
  clearTimeout(viewTimer);
  viewTimer = setTimeout(() => loadView(t0), 15);
  clearTimeout(latentTimer);
  latentTimer = setTimeout(loadLatent, 80);
  const p = viewParams(true);
  $("download-png").href = `/api/view.png?${p}&download=1`;
  $("download-gif").href = `/api/turntable.gif?${p}&frames=8`;
}

async function loadView(t0) {
  const my = ++viewSeq;
  const url = `/api/view.png?${viewParams(true)}`;
  try {
    const r = await fetch(url);
    if (!r.ok) throw new Error((await r.json()).error);
    const blob = await r.blob();
    if (my !== viewSeq) return;
    const img = $("view");
    const old = img.src;
    img.src = URL.createObjectURL(blob);
    await img.decode();
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    if (my !== viewSeq) return;
    const ms = performance.now() - t0;
    img.dataset.url = url;
    window.viewerStats.views.push({ url, ms });
    status(`view in ${ms.toFixed(0)} ms (yaw ${state.yaw}, pitch ${state.pitch}, roll ${state.roll})`, false);
  } catch (e) {
    if (my === viewSeq) status(`view: ${e.message}`, true);
  }
}

async function loadCrop() {
  const url = `/api/crop.png?crop=${encodeURIComponent(state.crop)}`;
  $("input").src = url;
  $("crop-label").textContent = state.upload ? state.upload : state.crop;
}

// Background choices: own, white, black and the crop's sequence's cameras.
function fillBackgrounds() {
  const cams = state.crop.startsWith("upload:") ? [] : cropPicker.cameras();
  const opts = ["own", "white", "black", ...cams];
  $("background").innerHTML = opts.map((o) => `<option>${o}</option>`).join("");
  state.background = opts.includes(state.background) ? state.background : "own";
  $("background").value = state.background;
}

function cropChanged() {
  state.crop = cropPicker.value();
  state.upload = null;
  fillBackgrounds();
  loadCrop();
  requestView();
}

// The latent canvas: two panels (points, pose) turned together by dragging.
const orbit = { a: 0, b: 0, data: null };
async function loadLatent() {
  try {
    orbit.data = await json(`/api/latent.json?${new URLSearchParams({ crop: state.crop, yaw: state.yaw, pitch: state.pitch, roll: state.roll })}`);
    drawLatent();
    const m = orbit.data.metrics;
    $("metrics").textContent = m
      ? `this frame: MPJPE ${m.mpjpe.toFixed(1)} mm, N-MPJPE ${m.n_mpjpe.toFixed(1)} mm, P-MPJPE ${m.p_mpjpe.toFixed(1)} mm`
      : orbit.data.pose ? "no ground truth for this crop" : "no pose run (geoaware serve --pose POSE_RUN)";
  } catch (e) {
    status(`latent: ${e.message}`, true);
  }
}

function drawLatent() {
  const d = orbit.data;
  if (!d) return;
  const c = $("latent"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const w = c.width / 2, h = c.height;
  const [ca, sa, cb, sb] = [Math.cos(orbit.a), Math.sin(orbit.a), Math.cos(orbit.b), Math.sin(orbit.b)];
  const turn = ([x, y, z]) => { const x1 = ca * x + sa * z, z1 = -sa * x + ca * z; return [x1, cb * y - sb * z1]; };
  function fit(sets) {
    const all = sets.flat();
    if (!all.length) return null;
    const m = [0, 1, 2].map((k) => all.reduce((s, p) => s + p[k], 0) / all.length);
    const r = Math.max(1e-9, ...all.map((p) => Math.hypot(p[0] - m[0], p[1] - m[1], p[2] - m[2])));
    return (x0, p) => { const [u, v] = turn([p[0] - m[0], p[1] - m[1], p[2] - m[2]]); return [x0 + w / 2 + 0.42 * h * u / r, h / 2 + 0.42 * h * v / r]; };
  }
  const pts = fit([d.points]);
  d.points.forEach((p, i) => {
    const t = i / Math.max(1, d.points.length);
    g.fillStyle = `rgb(${255 * t},${255 * (1 - Math.abs(2 * t - 1))},${255 * (1 - t)})`;
    const [x, y] = pts(0, p);
    g.beginPath(); g.arc(x, y, 3, 0, 2 * Math.PI); g.fill();
  });
  const poses = [d.pose, d.ground_truth].filter(Boolean);
  const map = fit(poses);
  const draw = (pose, colour) => {
    if (!pose) return;
    g.strokeStyle = g.fillStyle = colour; g.lineWidth = 2;
    for (const [a, b] of d.bones) {
      const [x1, y1] = map(w, pose[a]), [x2, y2] = map(w, pose[b]);
      g.beginPath(); g.moveTo(x1, y1); g.lineTo(x2, y2); g.stroke();
    }
  };
  draw(d.ground_truth, "rgb(34, 153, 34)");
  draw(d.pose, "#c33");
  g.fillStyle = "rgb(68, 68, 68)"; g.font = "12px sans-serif";
  g.fillText("latent points", 8, 16);
  g.fillText(poses.length ? "pose (mm)" : "pose: none", w + 8, 16);
}

function setupCanvas() {
  const c = $("latent");
  let drag = null;
  c.onpointerdown = (e) => { drag = [e.clientX, e.clientY]; c.setPointerCapture(e.pointerId); };
  c.onpointermove = (e) => {
    if (!drag) return;
    orbit.a += (e.clientX - drag[0]) * 0.01; orbit.b += (e.clientY - drag[1]) * 0.01;
    drag = [e.clientX, e.clientY]; drawLatent();
  };
  c.onpointerup = () => { drag = null; };
}

function setupControls() {
  for (const k of ["yaw", "pitch", "roll"]) {
    $(k).oninput = (e) => {
      state[k] = Number($(k).value);
      document.querySelector(`output[for=${k}]`).textContent = state[k];
      requestView(e.timeStamp || performance.now());
    };
  }
  $("reset").onclick = () => {
    for (const k of ["yaw", "pitch", "roll"]) { $(k).value = 0; state[k] = 0; document.querySelector(`output[for=${k}]`).textContent = 0; }
    requestView();
  };
  $("blend").oninput = () => { state.blend = Number($("blend").value); document.querySelector("output[for=blend]").textContent = state.blend; requestView(); };
  $("use-appearance").onchange = () => requestView();
  $("background").onchange = () => { state.background = $("background").value; requestView(); };
  $("upload").onchange = async () => {
    const f = $("upload").files[0];
    if (!f) return;
    try {
      const r = await json("/api/upload", { method: "POST", body: f });
      state.crop = r.id;
      state.upload = `${r.id}: ${f.name} (${r.width} x ${r.height} px)${r.warning ? "; " + r.warning : ""}`;
      fillBackgrounds();
      loadCrop();
      requestView();
    } catch (e) {
      status(`upload: ${e.message}`, true);
    }
  };
}

async function start() {
  try {
    state.info = await json("/api/info");
  } catch (e) {
    status(`cannot load the run: ${e.message}`, true);
    return;
  }
  const i = state.info;
  $("run-info").textContent = `${i.run}: step ${i.step}, ${i.size} x ${i.size} px, ${i.points} points` +
    (i.pose ? `; pose run ${i.pose.dir} (${i.pose.labels})` : "");
  cropPicker = makePicker($("crop-picker"), "test", cropChanged);
  appearancePicker = makePicker($("appearance-picker"), "train", () => { if ($("use-appearance").checked) requestView(); });
  setupControls();
  setupCanvas();
  // A crop named in the page's address (?crop=S9/walking/cam0/40) is picked first.
  const asked = new URLSearchParams(location.search).get("crop");
  if (asked) cropPicker.set(asked);
  cropChanged();
}

start();
