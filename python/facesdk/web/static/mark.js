// facesdk mark: place the 14 landmarks on the photos of a folder.
//
// The page keeps the marks as a marks.json document (docs/FORMATS.md) and after every
// change sends it to the server, which writes marks.draft.json (and marks.json once the
// marks pass the check) and answers with the live help: each mark's residual, the
// suspect marks and a suggested position for each landmark not yet marked. Pixel
// coordinates are the photo's as displayed: x right, y down, the top-left pixel's
// centre at (0.5, 0.5).

const $ = (id) => document.getElementById(id);

const DOTS = {
  right_pupil: [70, 100], left_pupil: [130, 100],
  right_eyebrow_inner: [88, 80], left_eyebrow_inner: [112, 80],
  right_nose_corner: [87, 145], left_nose_corner: [113, 145], nose_tip: [100, 138],
  right_ear_top: [24, 102], right_ear_bottom: [30, 150],
  left_ear_top: [176, 102], left_ear_bottom: [170, 150],
  right_lip_corner: [78, 178], left_lip_corner: [122, 178], lip_center: [100, 179],
};
const HINTS = {
  right_pupil: "the centre of the person's right pupil (on the left of a front photo)",
  left_pupil: "the centre of the person's left pupil",
  right_eyebrow_inner: "the inner end of the right eyebrow",
  left_eyebrow_inner: "the inner end of the left eyebrow",
  right_nose_corner: "the outer edge of the right nostril's wing",
  left_nose_corner: "the outer edge of the left nostril's wing",
  nose_tip: "the tip of the nose",
  right_ear_top: "where the top of the right ear meets the head",
  right_ear_bottom: "where the right ear lobe meets the cheek",
  left_ear_top: "where the top of the left ear meets the head",
  left_ear_bottom: "where the left ear lobe meets the cheek",
  right_lip_corner: "the right corner of the mouth",
  left_lip_corner: "the left corner of the mouth",
  lip_center: "the middle of the mouth, between the lips",
};
const PICK_PX = 9; // how near (screen pixels) a press must be to grab a mark

const app = {
  landmarks: [],
  views: [],
  photos: [], // {name, url, width, height, view, img}
  doc: null, // {version, ipd_mm, subject?, images: [{file, view, marks, hidden}]}
  tab: 0,
  current: null, // landmark name
  advice: null,
  revision: 0,
  undo: [],
  redo: [],
  pending: new Set(),
  xf: { s: 1, ox: 0, oy: 0 }, // client = canvas origin + (ox, oy) + s * image
};
let resolveReady;
const ready = new Promise((r) => { resolveReady = r; });

// ------------------------------------------------------------------- server calls

async function call(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  const res = await fetch(path, opts);
  const out = await res.json().catch(() => ({ error: `${res.status} ${res.statusText}` }));
  if (!res.ok) throw new Error(out.error || `${res.status}`);
  return out;
}

function track(promise) {
  app.pending.add(promise);
  promise.finally(() => app.pending.delete(promise));
  return promise;
}

function setStatus(text, kind = "") {
  const el = $("status");
  el.textContent = text;
  el.className = kind;
}

let saveTimer = null;
let assistTimer = null;

function changed() {
  clearTimeout(saveTimer);
  clearTimeout(assistTimer);
  saveTimer = setTimeout(() => track(save()), 120);
  assistTimer = setTimeout(() => track(assist()), 200);
  render();
}

async function save() {
  try {
    const out = await call("api/marks", app.doc);
    setStatus(out.marks ? out.message : `draft saved; marks.json waits: ${out.message}`,
      out.marks ? "ok" : "");
  } catch (err) {
    setStatus(`not saved: ${err.message}`, "error");
  }
}

async function assist() {
  const revision = ++app.revision;
  try {
    const out = await call("api/assist", { doc: app.doc, revision });
    if (out.stale || revision !== app.revision) return;
    app.advice = out;
    render();
  } catch (err) {
    if (revision === app.revision) {
      app.advice = { state: "failed", message: err.message, residuals: {}, suspects: [], suggestions: {} };
      render();
    }
  }
}

// ------------------------------------------------------------------- the document

const image = (i = app.tab) => app.doc.images[i];
const hidden = (img) => img.hidden || (img.hidden = []);

function edit(fn) {
  app.undo.push(JSON.stringify(app.doc));
  if (app.undo.length > 500) app.undo.shift();
  app.redo = [];
  fn();
  changed();
}

function restore(from, to) {
  if (!from.length) return;
  to.push(JSON.stringify(app.doc));
  app.doc = JSON.parse(from.pop());
  changed();
}

function status(img, name) {
  if (name in img.marks) return "done";
  if (hidden(img).includes(name)) return "hidden";
  return "todo";
}

function nextLandmark(after = null) {
  const img = image();
  const order = app.landmarks;
  const start = after === null ? 0 : order.indexOf(after) + 1;
  for (let k = 0; k < order.length; k++) {
    const name = order[(start + k) % order.length];
    if (status(img, name) === "todo") return name;
  }
  return after ?? order[0];
}

function place(name, x, y) {
  const p = app.photos[app.tab];
  x = Math.min(Math.max(x, 0), p.width);
  y = Math.min(Math.max(y, 0), p.height);
  edit(() => {
    const img = image();
    img.marks[name] = [Math.round(x * 100) / 100, Math.round(y * 100) / 100];
    img.hidden = hidden(img).filter((n) => n !== name);
  });
}

function markHidden(name) {
  edit(() => {
    const img = image();
    delete img.marks[name];
    const h = hidden(img);
    if (h.includes(name)) img.hidden = h.filter((n) => n !== name);
    else h.push(name);
  });
}

function removeMark(name) {
  const img = image();
  if (!(name in img.marks) && !hidden(img).includes(name)) return;
  edit(() => {
    delete img.marks[name];
    img.hidden = hidden(img).filter((n) => n !== name);
  });
}

function suggestion(name, tab = app.tab) {
  const s = app.advice?.suggestions?.[String(tab)];
  return s ? s[name] : undefined;
}

function accept(name) {
  const s = suggestion(name);
  if (!s) return false;
  place(name, s[0], s[1]);
  app.current = nextLandmark(name);
  return true;
}

function acceptAll() {
  const s = app.advice?.suggestions?.[String(app.tab)];
  if (!s) return;
  edit(() => {
    const img = image();
    for (const [name, xy] of Object.entries(s)) {
      if (status(img, name) === "todo") img.marks[name] = xy;
    }
  });
  app.current = nextLandmark(app.current);
}

function isSuspect(tab, name) {
  return (app.advice?.suspects || []).some((s) => s.image === tab && s.landmark === name);
}

function residual(tab, name) {
  return app.advice?.residuals?.[String(tab)]?.[name];
}

// ------------------------------------------------------------------- the canvas

const canvas = $("canvas");
const ctx = canvas.getContext("2d");

function canvasSize() {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(r.width * dpr));
  const h = Math.max(1, Math.round(r.height * dpr));
  if (canvas.width !== w || canvas.height !== h) {
    canvas.width = w;
    canvas.height = h;
  }
  return r;
}

function fit() {
  const r = canvasSize();
  const p = app.photos[app.tab];
  const s = Math.min(r.width / p.width, r.height / p.height) * 0.98;
  app.xf = { s, ox: (r.width - s * p.width) / 2, oy: (r.height - s * p.height) / 2 };
}

function toImage(clientX, clientY) {
  const r = canvas.getBoundingClientRect();
  return [(clientX - r.left - app.xf.ox) / app.xf.s, (clientY - r.top - app.xf.oy) / app.xf.s];
}

function toClient(x, y) {
  const r = canvas.getBoundingClientRect();
  return [r.left + app.xf.ox + app.xf.s * x, r.top + app.xf.oy + app.xf.s * y];
}

function zoomAt(factor, clientX, clientY) {
  const [x, y] = toImage(clientX, clientY);
  const s = Math.min(Math.max(app.xf.s * factor, 0.02), 40);
  const r = canvas.getBoundingClientRect();
  app.xf = { s, ox: clientX - r.left - s * x, oy: clientY - r.top - s * y };
  render();
}

function short(name) {
  return name.replace("right_", "R ").replace("left_", "L ").replace(/_/g, " ");
}

function drawRing(x, y, radius, stroke, dashed = false, width = 2) {
  ctx.beginPath();
  ctx.setLineDash(dashed ? [4, 3] : []);
  ctx.lineWidth = width;
  ctx.strokeStyle = stroke;
  ctx.arc(x, y, radius, 0, 2 * Math.PI);
  ctx.stroke();
  ctx.setLineDash([]);
}

function drawCanvas() {
  const r = canvasSize();
  const dpr = canvas.width / r.width;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#101214";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const p = app.photos[app.tab];
  if (!p?.img) return;
  const { s, ox, oy } = app.xf;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.imageSmoothingEnabled = s < 2;
  ctx.drawImage(p.img, ox, oy, s * p.width, s * p.height);
  const img = image();
  ctx.font = "12px system-ui, sans-serif";
  for (const name of app.landmarks) {
    const at = img.marks[name];
    if (!at) continue;
    const cx = ox + s * at[0];
    const cy = oy + s * at[1];
    const bad = isSuspect(app.tab, name);
    const colour = bad ? "#ff5a5f" : name === app.current ? "#4fb3ff" : "#47c98a";
    ctx.strokeStyle = colour;
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(cx - 10, cy); ctx.lineTo(cx - 3, cy);
    ctx.moveTo(cx + 3, cy); ctx.lineTo(cx + 10, cy);
    ctx.moveTo(cx, cy - 10); ctx.lineTo(cx, cy - 3);
    ctx.moveTo(cx, cy + 3); ctx.lineTo(cx, cy + 10);
    ctx.stroke();
    drawRing(cx, cy, 6, colour, false, name === app.current ? 2.5 : 1.5);
    ctx.fillStyle = colour;
    const res = residual(app.tab, name);
    // Labels once zoomed in (they would cover each other before), and always for the
    // highlighted and the suspect marks.
    if (s >= 0.8 || bad || name === app.current) {
      ctx.fillText(short(name) + (res !== undefined && (bad || res > 3) ? ` ${res.toFixed(1)} px` : ""),
        cx + 9, cy - 8);
    }
  }
  const sug = app.current && status(img, app.current) === "todo" ? suggestion(app.current) : null;
  if (sug) {
    const cx = ox + s * sug[0];
    const cy = oy + s * sug[1];
    drawRing(cx, cy, 9, "#ffd35a", true);
    ctx.fillStyle = "#ffd35a";
    ctx.fillText(`${short(app.current)}? (A)`, cx + 12, cy + 4);
  }
  $("zoom").textContent = `${Math.round(s * 100)} %`;
}

// ------------------------------------------------------------------- the side panel

function drawSide() {
  const img = image();
  const cur = app.current;
  $("current").textContent = cur
    ? `${status(img, cur) === "done" ? "Move" : "Place"}: ${short(cur)} — ${HINTS[cur]}`
    : "";
  const dots = $("dots");
  dots.replaceChildren();
  for (const name of app.landmarks) {
    const [x, y] = DOTS[name];
    const c = document.createElementNS("http://www.w3.org/2000/svg", "circle");
    c.setAttribute("cx", x);
    c.setAttribute("cy", y);
    c.setAttribute("r", 5);
    c.dataset.landmark = name;
    c.classList.add("dot", status(img, name));
    if (isSuspect(app.tab, name)) c.classList.add("suspect");
    if (name === cur) c.classList.add("next");
    const title = document.createElementNS("http://www.w3.org/2000/svg", "title");
    title.textContent = short(name);
    c.append(title);
    c.addEventListener("click", () => { app.current = name; render(); });
    dots.append(c);
  }
  const list = $("landmarks");
  list.replaceChildren();
  for (const name of app.landmarks) {
    const st = status(img, name);
    const li = document.createElement("li");
    li.dataset.landmark = name;
    li.classList.add(st);
    if (name === cur) li.classList.add("next");
    const suspect = isSuspect(app.tab, name);
    if (suspect) li.classList.add("suspect");
    const label = document.createElement("span");
    label.className = "state";
    label.textContent = `${st === "done" ? "✓" : st === "hidden" ? "–" : "○"} ${short(name)}`;
    const res = document.createElement("span");
    res.className = "res";
    const r = residual(app.tab, name);
    res.textContent = suspect ? `suspect ${r?.toFixed(1) ?? ""} px` : r !== undefined ? `${r.toFixed(1)} px` : "";
    const act = document.createElement("span");
    if (st === "todo" && suggestion(name)) {
      const b = document.createElement("button");
      b.textContent = "accept";
      b.title = "accept the suggested position (A)";
      b.dataset.accept = name;
      b.addEventListener("click", (e) => { e.stopPropagation(); app.current = name; accept(name); });
      act.append(b);
    }
    li.append(label, res, act);
    li.addEventListener("click", () => { app.current = name; render(); });
    list.append(li);
  }
  const a = app.advice;
  let text = a ? a.message : "";
  if (a?.suspects?.length) {
    text += ". Suspect: " + a.suspects.map((s) => `${s.view} ${short(s.landmark)} (${s.residual_px} px)`).join(", ");
  }
  $("advice").textContent = text;
  $("advice").dataset.state = a ? a.state : "";
}

function drawTabs() {
  const nav = $("tabs");
  if (nav.children.length !== app.photos.length) {
    nav.replaceChildren();
    app.photos.forEach((p, i) => {
      const tab = document.createElement("div");
      tab.className = "tab";
      tab.dataset.index = i;
      const name = document.createElement("span");
      name.textContent = `${i + 1}. ${p.name}`;
      const select = document.createElement("select");
      select.title = "which direction this photo was taken from";
      for (const v of app.views) select.append(new Option(v, v));
      select.addEventListener("change", () => setView(i, select.value));
      select.addEventListener("click", (e) => e.stopPropagation());
      const count = document.createElement("span");
      count.className = "count";
      tab.append(name, select, count);
      tab.addEventListener("click", () => selectTab(i));
      nav.append(tab);
    });
  }
  app.photos.forEach((p, i) => {
    const tab = nav.children[i];
    const img = image(i);
    const n = Object.keys(img.marks).length;
    const h = hidden(img).length;
    tab.classList.toggle("active", i === app.tab);
    tab.classList.toggle("full", n + h === app.landmarks.length);
    tab.querySelector("select").value = img.view;
    tab.querySelector(".count").textContent = `${n}/${app.landmarks.length - h}`;
  });
}

function setView(i, view) {
  edit(() => {
    // A direction is one photo's: the photo that had it becomes an extra.
    if (view !== "extra") {
      for (const other of app.doc.images) if (other.view === view) other.view = "extra";
    }
    image(i).view = view;
  });
}

function render() {
  if (!app.doc) return;
  drawTabs();
  drawSide();
  drawCanvas();
}

function selectTab(i) {
  if (i < 0 || i >= app.photos.length) return;
  app.tab = i;
  fit();
  app.current = nextLandmark();
  render();
}

// ------------------------------------------------------------------- input

let drag = null; // {kind: "mark"|"pan", name, x0, y0, ox, oy, moved}
let space = false;

function markNear(clientX, clientY) {
  const img = image();
  let best = null;
  let bestD = PICK_PX;
  for (const [name, at] of Object.entries(img.marks)) {
    const [cx, cy] = toClient(at[0], at[1]);
    const d = Math.hypot(cx - clientX, cy - clientY);
    if (d <= bestD) { best = name; bestD = d; }
  }
  return best;
}

canvas.addEventListener("contextmenu", (e) => e.preventDefault());
canvas.addEventListener("pointerdown", (e) => {
  canvas.focus();
  canvas.setPointerCapture(e.pointerId);
  const pan = e.button === 1 || e.button === 2 || (e.button === 0 && space);
  if (pan) {
    drag = { kind: "pan", x0: e.clientX, y0: e.clientY, ox: app.xf.ox, oy: app.xf.oy };
    canvas.classList.add("panning");
    return;
  }
  if (e.button !== 0) return;
  const near = markNear(e.clientX, e.clientY);
  drag = { kind: near ? "mark" : "place", name: near, x0: e.clientX, y0: e.clientY, moved: false,
    before: JSON.stringify(app.doc) };
  if (near) { app.current = near; render(); }
});
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  if (drag.kind === "pan") {
    app.xf.ox = drag.ox + e.clientX - drag.x0;
    app.xf.oy = drag.oy + e.clientY - drag.y0;
    drawCanvas();
  } else if (drag.kind === "mark") {
    if (Math.hypot(e.clientX - drag.x0, e.clientY - drag.y0) > 2) drag.moved = true;
    if (drag.moved) {
      const [x, y] = toImage(e.clientX, e.clientY);
      const p = app.photos[app.tab];
      image().marks[drag.name] = [Math.min(Math.max(x, 0), p.width), Math.min(Math.max(y, 0), p.height)];
      drawCanvas();
    }
  }
});
canvas.addEventListener("pointerup", (e) => {
  const d = drag;
  drag = null;
  canvas.classList.remove("panning");
  if (!d || d.kind === "pan") return;
  const [x, y] = toImage(e.clientX, e.clientY);
  if (d.kind === "mark" && d.moved) {
    const at = image().marks[d.name];
    app.doc = JSON.parse(d.before); // the move is one step of the history
    place(d.name, at[0], at[1]);
    return;
  }
  if (d.kind === "mark") return; // a click on a mark selects it
  const p = app.photos[app.tab];
  if (x < 0 || y < 0 || x > p.width || y > p.height || !app.current) return;
  const name = app.current;
  place(name, x, y);
  app.current = nextLandmark(name);
  render();
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  zoomAt(Math.exp(-e.deltaY * (e.deltaMode === 1 ? 0.05 : 0.0015)), e.clientX, e.clientY);
}, { passive: false });
window.addEventListener("resize", () => { fit(); render(); });

function stepLandmark(dir) {
  const order = app.landmarks;
  const i = order.indexOf(app.current);
  app.current = order[(i + dir + order.length) % order.length];
  render();
}

window.addEventListener("keyup", (e) => { if (e.key === " ") space = false; });
window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
  const k = e.key;
  const mod = e.ctrlKey || e.metaKey;
  if (mod && (k === "z" || k === "Z")) {
    e.preventDefault();
    if (e.shiftKey) restore(app.redo, app.undo); else restore(app.undo, app.redo);
    return;
  }
  if (mod && (k === "y" || k === "Y")) { e.preventDefault(); restore(app.redo, app.undo); return; }
  if (mod) return;
  const r = canvas.getBoundingClientRect();
  const centre = [r.left + r.width / 2, r.top + r.height / 2];
  const step = 60;
  switch (k) {
    case " ": space = true; e.preventDefault(); break;
    case "n": case "N": if (app.current) { const c = app.current; markHidden(c); app.current = nextLandmark(c); render(); } break;
    case "a": case "Enter": if (app.current) accept(app.current); break;
    case "A": acceptAll(); break;
    case "Delete": case "Backspace": if (app.current) removeMark(app.current); break;
    case "Tab": e.preventDefault(); stepLandmark(e.shiftKey ? -1 : 1); break;
    case "+": case "=": zoomAt(1.25, ...centre); break;
    case "-": case "_": zoomAt(0.8, ...centre); break;
    case "0": case "f": case "F": fit(); render(); break;
    case "ArrowLeft": app.xf.ox += step; render(); e.preventDefault(); break;
    case "ArrowRight": app.xf.ox -= step; render(); e.preventDefault(); break;
    case "ArrowUp": app.xf.oy += step; render(); e.preventDefault(); break;
    case "ArrowDown": app.xf.oy -= step; render(); e.preventDefault(); break;
    case "PageDown": selectTab(app.tab + 1); e.preventDefault(); break;
    case "PageUp": selectTab(app.tab - 1); e.preventDefault(); break;
    case "b": case "B": startBuild(); break;
    case "?": $("help").showModal(); break;
    default:
      if (/^[1-9]$/.test(k)) selectTab(Number(k) - 1);
  }
});

$("help-button").addEventListener("click", () => $("help").showModal());
$("ipd").addEventListener("change", () => {
  const v = Number($("ipd").value);
  if (!(v >= 30 && v <= 100)) { setStatus("IPD: 30 to 100 mm", "error"); return; }
  edit(() => { app.doc.ipd_mm = v; });
});

// ------------------------------------------------------------------- build

async function startBuild() {
  try {
    await Promise.all([...app.pending]);
    await call("api/build", app.doc);
  } catch (err) {
    setStatus(`build: ${err.message}`, "error");
    return;
  }
  const bar = $("build-progress");
  bar.hidden = false;
  $("build").disabled = true;
  for (;;) {
    const b = await call("api/build");
    bar.value = b.fraction;
    setStatus(`building: ${b.stage} (${b.seconds} s)`);
    if (b.state === "done") {
      setStatus(`built in ${b.seconds} s`, "ok");
      $("viewer-link").hidden = false;
      window.open("view", "_blank");
      break;
    }
    if (b.state === "failed") { setStatus(`build failed: ${b.error}`, "error"); break; }
    await new Promise((r) => setTimeout(r, 400));
  }
  $("build").disabled = false;
  bar.hidden = true;
}
$("build").addEventListener("click", startBuild);

// ------------------------------------------------------------------- start

async function loadImage(p) {
  const img = new Image();
  img.decoding = "async";
  img.src = p.url;
  await img.decode();
  if (img.naturalWidth !== p.width || img.naturalHeight !== p.height) {
    setStatus(`${p.name}: the browser shows it ${img.naturalWidth}x${img.naturalHeight}, ` +
      `facesdk reads ${p.width}x${p.height}`, "error");
  }
  p.img = img;
}

async function start() {
  const info = await call("api/session");
  app.landmarks = info.landmarks;
  app.views = info.views;
  app.photos = info.photos;
  app.doc = info.doc;
  for (const img of app.doc.images) { img.marks ||= {}; img.hidden ||= []; }
  // The tabs follow the photos' order; the document keeps one image per photo.
  app.doc.images = app.photos.map((p) => app.doc.images.find((img) => img.file === p.name));
  $("folder").textContent = info.folder;
  $("ipd").value = app.doc.ipd_mm ?? 63;
  document.title = `facesdk mark — ${info.folder}`;
  if (info.model) $("viewer-link").hidden = false;
  setStatus(info.source === "new" ? "new marks" : `loaded ${info.source}`);
  await Promise.all(app.photos.map(loadImage));
  selectTab(0);
  if (app.doc.images.some((img) => Object.keys(img.marks).length)) track(assist());
  resolveReady();
}

// For automation (the tests): the view's transform and the state.
window.facesdkMark = {
  ready,
  toClient: (x, y) => toClient(x, y),
  toImage: (x, y) => toImage(x, y),
  scale: () => app.xf.s,
  state: () => JSON.parse(JSON.stringify({ doc: app.doc, advice: app.advice, tab: app.tab, current: app.current })),
  idle: async () => {
    for (let k = 0; k < 50; k++) {
      await new Promise((r) => setTimeout(r, 250));
      if (!app.pending.size) {
        await new Promise((r) => setTimeout(r, 300));
        if (!app.pending.size) return;
      }
    }
  },
};

start().catch((err) => setStatus(`cannot start: ${err.message}`, "error"));
