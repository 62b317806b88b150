// Status page: camera grid, capture controls, progress, queue, sequences, viewer.
// Everything live comes from GET /events (EventSource); no page reloads.
"use strict";

const $ = (sel) => document.querySelector(sel);
const table = JSON.parse($("#skeleton-table").textContent);
const viewer = new SkeletonViewer($("#viewer-canvas"), table);
const state = {
  capturing: false, ourSequence: null, viewerSequence: null, thumbTimer: null, liveSequence: null,
};

function token() {
  const input = $("#capture-token");
  return input ? input.value : "";
}

// The token lives only in the input field: never in localStorage. Reads that cannot send
// a header (EventSource, <img>) get it as an HttpOnly cookie set by POST /session.
function rememberToken() {
  const input = $("#capture-token");
  if (!input) return;
  input.addEventListener("change", async () => {
    if (!input.value) return;
    const res = await api("/session", { method: "POST" });
    if (!res.ok) $("#capture-message").textContent = `${res.status}: ${detail(res.body)}`;
  });
}

async function api(path, options = {}) {
  const headers = Object.assign({}, options.headers || {});
  const t = token();
  if (t) headers.Authorization = `Bearer ${t}`;
  const response = await fetch(path, Object.assign({}, options, { headers }));
  let body = null;
  const type = response.headers.get("content-type") || "";
  if (type.includes("json")) body = await response.json();
  return { status: response.status, ok: response.ok, body };
}

function detail(body) {
  if (!body) return "request failed";
  if (typeof body.detail === "string") return body.detail;
  if (Array.isArray(body.detail)) return body.detail.map((d) => d.msg).join("; ");
  return JSON.stringify(body);
}

// --- cameras -------------------------------------------------------------------------
function tile(id) { return document.querySelector(`.camera-tile[data-camera="${CSS.escape(id)}"]`); }

function updateTile(cam) {
  const el = tile(cam.id);
  if (!el) return;
  el.dataset.state = cam.state;
  el.querySelector(".cam-state").textContent = cam.state;
  if (cam.fps !== undefined) el.querySelector(".cam-fps").textContent = Number(cam.fps).toFixed(0);
  if (cam.frames_grabbed !== undefined) el.querySelector(".cam-grabbed").textContent = cam.frames_grabbed;
  if (cam.frames_dropped !== undefined) el.querySelector(".cam-dropped").textContent = cam.frames_dropped;
}

function refreshThumbnails() {
  document.querySelectorAll(".camera-tile img").forEach((img) => {
    img.onerror = () => { // no image yet (camera busy or just opened): try once more later
      img.onerror = null;
      setTimeout(() => { img.src = `${img.dataset.src}?t=${Date.now()}`; }, 3000);
    };
    img.src = `${img.dataset.src}?t=${Date.now()}`;
  });
}

async function loadRig() {
  const { ok, body } = await api("/rig");
  if (!ok) return;
  body.cameras.forEach(updateTile);
  $("#camera-count").textContent = body.cameras.length;
  setCapturing(body.capturing);
}

// --- sequences -----------------------------------------------------------------------
async function loadSequences() {
  const { ok, body } = await api("/sequences?limit=12");
  if (!ok) return;
  const rows = body.items.map((s) => {
    const tr = document.createElement("tr");
    tr.dataset.sequence = s.id;
    const cells = [s.id, s.status, s.action, `${s.frames_captured}/${s.frames_planned}`,
      new Date(s.created_at).toLocaleString()];
    cells.forEach((text, i) => {
      const td = document.createElement("td");
      td.textContent = text;
      if (i === 1) td.className = `status-${s.status}`;
      tr.appendChild(td);
    });
    const td = document.createElement("td");
    const stage = ["final", "aligned", "initial", "truth"].find((st) => s.skeleton_stages.includes(st));
    if (stage) {
      const b = document.createElement("button");
      b.type = "button";
      b.textContent = "view";
      b.className = "view-sequence";
      b.addEventListener("click", () => loadSkeleton(s.id, stage));
      td.appendChild(b);
    }
    if (s.status === "failed") showFailure(s.id, td);
    tr.appendChild(td);
    return { tr, s, stage };
  });
  $("#sequences tbody").replaceChildren(...rows.map((r) => r.tr));
  if (!state.viewerSequence) {
    const done = rows.find((r) => r.stage && r.s.status === "done") || rows.find((r) => r.stage);
    if (done) loadSkeleton(done.s.id, done.stage);
  }
}

// A failed take: why (the sequence's message), and the contact sheet of its first failed
// frame (every view's silhouette and the hull's outline: where the views disagree).
async function showFailure(id, td) {
  const { ok, body } = await api(`/sequences/${id}`);
  if (!ok) return;
  const why = document.createElement("span");
  why.className = "failure";
  const first = body.frame_errors[0];
  why.textContent = first ? `frame ${first.frame} (${first.stage}): ${first.message}` : body.message;
  td.appendChild(why);
  if (!first) return;
  const link = document.createElement("a");
  link.className = "contact-sheet";
  link.href = `/sequences/${id}/frames/${first.frame}/contact-sheet`;
  link.target = "_blank";
  link.textContent = "contact sheet";
  td.append(" ", link);
}

async function loadSkeleton(id, stage) {
  const { status, body } = await api(`/sequences/${id}/skeleton?stage=${stage}`);
  if (status !== 200) {
    $("#viewer-title").textContent = `${id}: ${status === 202 ? "processing…" : detail(body)}`;
    return;
  }
  state.viewerSequence = id;
  $("#viewer-live").hidden = true;
  $("#viewer-stage").value = stage;
  viewer.load(body);
  $("#viewer-title").textContent = `${id} · ${stage} · ${body.frames.length} frames`;
  for (const link of document.querySelectorAll("#viewer-downloads a")) {
    link.href = `/sequences/${id}/skeleton?stage=${stage}&format=${link.dataset.format}`;
  }
  $("#viewer-downloads").hidden = false;
  $("#overlay-form").hidden = false;
  const scrub = $("#viewer-scrub");
  scrub.max = Math.max(0, body.frames.length - 1);
  scrub.value = 0;
  scrub.disabled = body.frames.length < 2;
  $("#viewer-play").disabled = body.frames.length < 2;
}

viewer.onFrame = (i, n) => {
  $("#viewer-frame").textContent = n ? `${i + 1} / ${n}` : "–";
  $("#viewer-scrub").value = i;
  const frame = viewer.frames[i];
  if (frame && frame.index !== undefined) $("#overlay-frame").value = frame.index;
};

// --- overlay: the shown sequence's skeleton over one camera's image --------------------
$("#overlay-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const id = state.viewerSequence;
  if (!id) return;
  const camera = $("#overlay-camera").value;
  const frame = $("#overlay-frame").value;
  const query = new URLSearchParams({ camera, frame, stage: $("#viewer-stage").value });
  const headers = token() ? { Authorization: `Bearer ${token()}` } : {};
  const response = await fetch(`/sequences/${id}/overlay.png?${query}`, { headers });
  const img = $("#overlay-image");
  if (!response.ok) {
    const body = (response.headers.get("content-type") || "").includes("json") ? await response.json() : null;
    $("#overlay-message").textContent = `${response.status}: ${detail(body)}`;
    img.hidden = true;
    return;
  }
  if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
  img.onload = () => { img.dataset.shown = `${camera}/${frame}`; };
  img.src = URL.createObjectURL(await response.blob());
  img.hidden = false;
  $("#overlay-message").textContent = `${id} · ${camera} · frame ${frame}`;
});
$("#viewer-scrub").addEventListener("input", (e) => { viewer.pause(); $("#viewer-play").textContent = "Play"; viewer.setFrame(Number(e.target.value)); });
$("#viewer-play").addEventListener("click", () => {
  if (viewer.playing) { viewer.pause(); $("#viewer-play").textContent = "Play"; }
  else { viewer.play(); $("#viewer-play").textContent = "Pause"; }
});
$("#viewer-stage").addEventListener("change", (e) => {
  if (state.viewerSequence) loadSkeleton(state.viewerSequence, e.target.value);
});

// --- capture -------------------------------------------------------------------------
function setCapturing(on) {
  state.capturing = on;
  $("#capture-start").disabled = on;
  $("#capture-stop").disabled = !on;
  if (on && !state.thumbTimer) state.thumbTimer = setInterval(refreshThumbnails, 2000);
  if (!on && state.thumbTimer) { clearInterval(state.thumbTimer); state.thumbTimer = null; }
}

$("#capture-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const body = {
    action: $("#capture-action").value,
    seconds: Number($("#capture-seconds").value),
    fps: Number($("#capture-fps").value),
    notes: $("#capture-notes").value,
  };
  const res = await api("/capture", {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  });
  if (res.status === 202) {
    state.ourSequence = res.body.sequence_id;
    $("#capture-message").textContent = `capturing ${res.body.sequence_id}: ${res.body.frames} frames at ${res.body.fps} fps`;
    setCapturing(true);
  } else {
    $("#capture-message").textContent = `${res.status}: ${detail(res.body)}`;
  }
});

$("#capture-stop").addEventListener("click", async () => {
  $("#capture-stop").disabled = true;
  const res = await api("/capture/stop", { method: "POST" });
  $("#capture-message").textContent = res.ok
    ? `stopped ${res.body.sequence_id}: ${res.body.frames} of ${res.body.frames_planned} frame sets kept`
    : `${res.status}: ${detail(res.body)}`;
  if (!res.ok) $("#capture-stop").disabled = !state.capturing;
});

function showCapture(d) {
  if (d.total) {
    $("#capture-bar").max = d.total;
    $("#capture-bar").value = d.done;
  }
  const text = d.phase === "capturing" || d.phase === "started"
    ? `${d.done} / ${d.total} frames` + (d.missing_views ? ` · ${d.missing_views} missing views` : "")
    : `${d.phase}${d.id ? ` (${d.id}, ${d.done}/${d.total})` : ""}`;
  $("#capture-progress").textContent = text;
  if (d.phase === "started" || d.phase === "capturing") setCapturing(true);
  else {
    setCapturing(false);
    refreshThumbnails();
    loadSequences();
    loadRig();
    $("#capture-message").textContent = d.message || `${d.phase}: ${d.id || ""}`;
  }
}

// --- live preview: the quick skeleton of the newest frame set, while recording ---------
function showPreview(d) {
  if (!state.capturing) return; // a late one after the take: the take's own skeleton follows
  const first = state.liveSequence !== d.id;
  state.liveSequence = d.id;
  state.viewerSequence = null;
  viewer.showLive(d.joints, first);
  const canvas = $("#viewer-canvas");
  canvas.dataset.previewIndex = String(d.index);
  $("#viewer-title").textContent = `${d.id} · live preview`;
  $("#viewer-play").disabled = true;
  $("#viewer-scrub").disabled = true;
  $("#viewer-downloads").hidden = true;
  $("#overlay-form").hidden = true;
  const live = $("#viewer-live");
  live.hidden = false;
  live.textContent = `frame ${d.index} · ${Number(d.age_s).toFixed(2)} s old` +
    (d.skipped ? ` · ${d.skipped} skipped` : "");
}

function showQueue(q) {
  $("#queue-queued").textContent = q.queued;
  $("#queue-running").textContent = q.running;
  $("#queue-workers").textContent = q.workers;
  $("#processing-note").hidden = q.available;
}

// --- events --------------------------------------------------------------------------
function connect() {
  const source = new EventSource("/events");
  const on = (type, fn) => source.addEventListener(type, (e) => fn(JSON.parse(e.data)));
  source.onopen = () => { $("#conn").textContent = "live"; $("#conn").className = "pill pill-on"; };
  source.onerror = () => { $("#conn").textContent = "reconnecting"; $("#conn").className = "pill pill-off"; };
  on("hello", (d) => { setCapturing(d.capturing); showQueue(d.queue); });
  on("capture", showCapture);
  on("processing", (d) => {
    // the worker queue's JobEvent (jobs/events.py): frames as they finish, then the sequence
    const part = { frame_done: "frames", frame_error: "frames", sequence_started: "sequence" }[d.kind];
    if (part && d.total) {
      $("#processing-bar").max = d.total;
      $("#processing-bar").value = d.done;
      $("#processing-progress").textContent = `${d.id} · ${part} ${d.done}/${d.total}`;
    }
  });
  on("sequence", (d) => {
    loadSequences();
    if (d.status === "done" && d.id === state.ourSequence) {
      state.viewerSequence = null;
      loadSkeleton(d.id, "final");
    }
  });
  on("camera", updateTile);
  on("rig", (d) => { d.cameras.forEach(updateTile); setCapturing(d.capturing); });
  on("queue", showQueue);
  on("preview", showPreview);
}

rememberToken();
refreshThumbnails();
loadRig();
loadSequences();
connect();
