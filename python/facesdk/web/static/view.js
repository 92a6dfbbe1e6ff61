// facesdk view: the model (model.glb) in three.js, with a slider per expression recipe and
// per ARKit shape, a button per animation clip, and the clip packed for the messaging apps.
//
// Everything comes from this server (the page's Content-Security-Policy allows nothing
// else): three.js from static/vendor/three/ (copied there by `make install`), the model,
// the expression library (api/expressions) and the sticker previews (api/previews).
//
// For tests, window.facesdkView = {ready, setWeight(name, w), shapes, clips, ...}: `ready`
// resolves once the model is loaded and its first frame drawn (see the end of the file).

const $ = (id) => document.getElementById(id);

let resolveReady;
let rejectReady;
const ready = new Promise((resolve, reject) => {
  resolveReady = resolve;
  rejectReady = reject;
});
ready.catch(() => {}); // the page shows the error; a test that awaits `ready` still sees it

const api = {
  ready,
  shapes: [],
  recipes: {},
  clips: [],
  setWeight: () => {
    throw new Error("the viewer is not ready");
  },
};
window.facesdkView = api;

function el(tag, props = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k === "class") node.className = v;
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (k in node) node[k] = v;
    else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c);
  return node;
}

function showStatus(parts, { error = false } = {}) {
  const box = $("status");
  box.replaceChildren(...(Array.isArray(parts) ? parts : [parts]));
  box.classList.toggle("error", error);
  box.hidden = false;
}

function hideStatus() {
  $("status").hidden = true;
}

// The responses stay referenced for the page's life: Chromium may cancel the request of a
// fetch whose Response is collected after its body is read but before the network says it
// is finished, and reports it failed (net::ERR_ABORTED), which a loaded CPU makes likely.
const held = [];

async function getJSON(url) {
  const response = await fetch(url, { cache: "no-store" });
  held.push(response);
  let body = null;
  try {
    body = await response.json();
  } catch {
    // a 404 and the like are plain text
  }
  if (!response.ok) throw new Error(body?.error ?? `${url}: HTTP ${response.status}`);
  return body;
}

// The model's bytes (GLTFLoader.load would fetch them in a Response nobody holds).
async function fetchModel() {
  const response = await fetch("model.glb", { cache: "no-store" });
  held.push(response);
  if (!response.ok) throw new Error(`model.glb: HTTP ${response.status}`);
  return response.arrayBuffer();
}

const clamp01 = (x) => Math.min(1, Math.max(0, x));
const fmt = (x) => x.toFixed(2);

// ------------------------------------------------------------------------ grouping
const SHAPE_GROUPS = [
  ["Eyes", /^eye/],
  ["Brows", /^brow/],
  ["Jaw", /^jaw/],
  ["Mouth", /^mouth/],
  ["Cheeks", /^cheek/],
  ["Nose", /^nose/],
  ["Tongue", /^tongue/],
];

function shapeGroup(name) {
  for (const [group, re] of SHAPE_GROUPS) if (re.test(name)) return group;
  return "Other";
}

function recipeGroup(name, clips) {
  if (name.startsWith("viseme_")) return "Visemes";
  if (clips.has(name)) return "Emotions";
  return "Other";
}

function groupBy(names, key) {
  const groups = new Map();
  for (const n of names) {
    const g = key(n);
    if (!groups.has(g)) groups.set(g, []);
    groups.get(g).push(n);
  }
  return groups;
}

// ------------------------------------------------------------------------ main
async function main() {
  const session = await getJSON("api/session");
  if (!session.vendor) {
    showStatus(
      [
        el("strong", {}, "three.js is not installed."),
        el("br"),
        "The viewer needs the copy of three.js that ",
        el("code", {}, "make install"),
        " puts in python/facesdk/web/static/vendor/ (from node_modules). Run ",
        el("code", {}, "make install"),
        " and reload this page.",
      ],
      { error: true },
    );
    throw new Error("three.js is not installed (run `make install`)");
  }
  if (!session.model) {
    showStatus("No model to show yet: build one first.", { error: true });
    throw new Error("no model");
  }

  const [THREE, { OrbitControls }, { GLTFLoader }, { MeshoptDecoder }, library] =
    await Promise.all([
      import("./vendor/three/three.module.js"),
      import("./vendor/three/addons/controls/OrbitControls.js"),
      import("./vendor/three/addons/loaders/GLTFLoader.js"),
      import("./vendor/three/addons/libs/meshopt_decoder.module.js"),
      getJSON("api/expressions"),
    ]);
  await MeshoptDecoder.ready;
  const decoder = MeshoptDecoder;

  // ---------------------------------------------------------------- renderer, scene
  const canvas = $("canvas");
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  renderer.toneMapping = THREE.NeutralToneMapping;
  renderer.toneMappingExposure = 1.0;
  const background = new THREE.Color(0x1b1c1f);
  renderer.setClearColor(background, 1);
  api.background = [0x1b, 0x1c, 0x1f];

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(28, 1, 0.001, 100);
  // Soft light: a sky/ground fill, a key from the front-left above, a fill from the right
  // and a rim from behind; all but the hemisphere move with the camera.
  scene.add(new THREE.HemisphereLight(0xf4f1ec, 0x3a3530, 1.6));
  const rig = new THREE.Group();
  const key = new THREE.DirectionalLight(0xfff6ea, 1.9);
  key.position.set(-0.6, 0.7, 1);
  const fill = new THREE.DirectionalLight(0xe8eeff, 0.7);
  fill.position.set(0.9, 0.1, 0.6);
  const rim = new THREE.DirectionalLight(0xffffff, 0.8);
  rim.position.set(0.2, 0.6, -1);
  for (const light of [key, fill, rim]) {
    rig.add(light, light.target);
  }
  camera.add(rig);
  scene.add(camera);

  const controls = new OrbitControls(camera, canvas);
  controls.enableDamping = true;
  controls.dampingFactor = 0.12;
  controls.screenSpacePanning = true;

  // ---------------------------------------------------------------- the model
  showStatus("Loading the model…");
  const loader = new GLTFLoader().setMeshoptDecoder(decoder);
  const gltf = await loader.parseAsync(await fetchModel(), "");
  const root = gltf.scene;
  scene.add(root);
  const morphed = []; // [mesh, influences as loaded]
  root.traverse((o) => {
    if (o.isMesh && o.morphTargetDictionary && o.morphTargetInfluences) {
      morphed.push([o, o.morphTargetInfluences.slice()]);
    }
  });
  const targetNames = new Set(morphed.flatMap(([m]) => Object.keys(m.morphTargetDictionary)));
  const shapes = library.shapes.filter((s) => targetNames.has(s));
  const clipsByName = new Map(gltf.animations.map((c) => [c.name, c]));
  const recipes = library.recipes;
  api.shapes = shapes;
  api.recipes = recipes;
  api.clips = [...clipsByName.keys()];
  api.durations = Object.fromEntries(gltf.animations.map((c) => [c.name, c.duration]));
  const landmarks = root.userData?.facesdk?.landmarks ?? {};

  // ---------------------------------------------------------------- weights
  const shapeW = Object.fromEntries(shapes.map((s) => [s, 0]));
  const recipeW = Object.fromEntries(Object.keys(recipes).map((r) => [r, 0]));
  const sliders = new Map(); // name -> {input, output, row, kind}

  function composed() {
    const out = { ...shapeW };
    for (const [r, w] of Object.entries(recipeW)) {
      if (!w) continue;
      for (const [s, v] of Object.entries(recipes[r])) if (s in out) out[s] += w * v;
    }
    for (const s of shapes) out[s] = clamp01(out[s]);
    return out;
  }

  function applyWeights() {
    const weights = composed();
    for (const [mesh, initial] of morphed) {
      const inf = mesh.morphTargetInfluences;
      for (let i = 0; i < inf.length; i++) inf[i] = initial[i];
      const dict = mesh.morphTargetDictionary;
      for (const s of shapes) {
        const i = dict[s];
        if (i !== undefined) inf[i] = weights[s];
      }
    }
    for (const s of shapes) {
      const { output, row } = sliders.get(s);
      const w = weights[s];
      output.value = fmt(w);
      row.classList.toggle("on", w > 0);
      row.classList.toggle("driven", Math.abs(w - shapeW[s]) > 1e-6);
      row.title = `${s}: slider ${fmt(shapeW[s])}, with the expressions ${fmt(w)}`;
    }
    for (const r of Object.keys(recipes)) {
      const { output, row } = sliders.get(r);
      output.value = fmt(recipeW[r]);
      row.classList.toggle("on", recipeW[r] > 0);
    }
    requestRender();
    return weights;
  }

  function setSlider(name, w) {
    const v = clamp01(Number(w));
    if (!Number.isFinite(v)) throw new Error(`weight ${w} is not a number`);
    if (name in recipeW) recipeW[name] = v;
    else if (name in shapeW) shapeW[name] = v;
    else throw new Error(`no recipe or shape ${JSON.stringify(name)}`);
    sliders.get(name).input.value = String(v);
  }

  function sliderRow(name, kind) {
    const input = el("input", {
      type: "range",
      min: "0",
      max: "1",
      step: "0.01",
      value: "0",
      "aria-label": name,
      dataset: { name, kind },
    });
    const output = el("output", {}, "0.00");
    const row = el("label", { class: "slider" }, el("span", { class: "name" }, name), input, output);
    input.addEventListener("input", () => {
      stopClip();
      setSlider(name, input.valueAsNumber);
      applyWeights();
    });
    sliders.set(name, { input, output, row, kind });
    return row;
  }

  function groupDetails(title, names, kind, open) {
    const box = el("div", { class: "sliders" }, ...names.map((n) => sliderRow(n, kind)));
    return el(
      "details",
      { open },
      el("summary", {}, title, el("span", { class: "count" }, `(${names.length})`)),
      box,
    );
  }

  const clipNames = new Set(api.clips);
  const recipeGroups = groupBy(Object.keys(recipes), (n) => recipeGroup(n, clipNames));
  $("recipes").replaceChildren(
    ...["Emotions", "Other", "Visemes"]
      .filter((g) => recipeGroups.has(g))
      .map((g) => groupDetails(g === "Other" ? "Blink and more" : g, recipeGroups.get(g), "recipe", g !== "Visemes")),
  );
  const shapeGroups = groupBy(shapes, shapeGroup);
  $("shapes").replaceChildren(
    ...[...SHAPE_GROUPS.map(([g]) => g), "Other"]
      .filter((g) => shapeGroups.has(g))
      .map((g) => groupDetails(g, shapeGroups.get(g), "shape", false)),
  );

  function zero(which) {
    for (const k of Object.keys(which)) {
      which[k] = 0;
      sliders.get(k).input.value = "0";
    }
  }
  $("recipes-zero").addEventListener("click", () => {
    stopClip();
    zero(recipeW);
    applyWeights();
  });
  $("shapes-zero").addEventListener("click", () => {
    stopClip();
    zero(shapeW);
    applyWeights();
  });

  // ---------------------------------------------------------------- clips
  const mixer = new THREE.AnimationMixer(root);
  let action = null;
  let selected = null;
  const clipButtons = new Map();
  const loop = $("loop");

  function updateClipUI() {
    for (const [name, b] of clipButtons) {
      b.classList.toggle("active", action !== null && name === action.getClip().name);
      b.setAttribute("aria-pressed", String(name === selected));
    }
    $("stop").disabled = action === null;
    $("stickers").disabled = selected === null;
    $("stickers").textContent = selected ? `Show stickers: ${selected}` : "Show stickers";
  }

  function playClip(name) {
    const clip = clipsByName.get(name);
    if (!clip) throw new Error(`no clip ${JSON.stringify(name)}`);
    mixer.stopAllAction();
    applyWeights();
    action = mixer.clipAction(clip);
    action.reset();
    action.setLoop(loop.checked ? THREE.LoopRepeat : THREE.LoopOnce, Infinity);
    action.clampWhenFinished = false;
    action.play();
    selected = name;
    updateClipUI();
    requestRender();
  }

  function stopClip() {
    if (action === null) return;
    mixer.stopAllAction();
    action = null;
    updateClipUI();
    applyWeights();
  }

  mixer.addEventListener("finished", (e) => {
    if (e.action === action) stopClip();
  });
  loop.addEventListener("change", () => {
    if (action) action.setLoop(loop.checked ? THREE.LoopRepeat : THREE.LoopOnce, Infinity);
  });

  for (const name of api.clips) {
    const duration = clipsByName.get(name).duration;
    const b = el("button", { type: "button", title: `Play ${name} (${duration.toFixed(1)} s)` }, name);
    b.addEventListener("click", () => {
      playClip(name);
      showPreviews(name);
    });
    clipButtons.set(name, b);
  }
  $("clips").replaceChildren(...clipButtons.values());
  if (!api.clips.length) $("clips").append(el("span", { class: "muted" }, "This model has no animations."));
  $("stop").addEventListener("click", stopClip);
  $("stickers").addEventListener("click", () => selected && showPreviews(selected));
  updateClipUI();

  // ---------------------------------------------------------------- previews
  let previewSeq = 0;

  function caption(f) {
    const kb = Math.max(1, Math.round(f.bytes / 1024));
    const kind = { "image/webp": "WebP", "video/webm": "WebM", "image/png": "APNG", "image/gif": "GIF" }[f.mime] ?? f.mime;
    return el(
      "figcaption",
      {},
      el("b", {}, `${f.platform} ${f.role}`),
      el("span", {}, `${f.width}×${f.height}, ${kb} KB`),
      el("span", {}, `${kind}, ${f.frames} frames`),
    );
  }

  function media(f) {
    const alt = `${f.platform} ${f.role} (${f.name})`;
    if (f.mime.startsWith("video/")) {
      // muted + autoplay + loop: no play() call, whose promise a removal would reject
      return el("video", { muted: true, autoplay: true, loop: true, playsInline: true, "aria-label": alt, src: f.url });
    }
    return el("img", { alt, decoding: "async", src: f.url });
  }

  async function showPreviews(name) {
    const seq = ++previewSeq;
    $("previews-clip").textContent = name;
    $("previews-status").textContent = `Packing ${name} for Telegram, WhatsApp, iMessage and GIF… (a few seconds the first time)`;
    $("previews-status").classList.remove("error-text");
    $("previews").replaceChildren();
    let body;
    try {
      body = await getJSON(`api/previews?clip=${encodeURIComponent(name)}`);
    } catch (err) {
      if (seq !== previewSeq) return;
      $("previews-status").textContent = `Could not pack ${name}: ${err.message}`;
      $("previews-status").classList.add("error-text");
      return;
    }
    if (seq !== previewSeq) return;
    const files = body.files ?? [];
    $("previews-status").textContent = files.length
      ? `${files.length} animated files; each as the app gets it.`
      : `No animated files for ${name}.`;
    $("previews").replaceChildren(
      ...files.map((f) =>
        el(
          "figure",
          { dataset: { mime: f.mime }, title: `${f.name}: ${f.frames} frames in ${(f.duration_ms / 1000).toFixed(2)} s` },
          media(f),
          caption(f),
        ),
      ),
    );
  }

  // ---------------------------------------------------------------- camera framing
  const box = new THREE.Box3().setFromObject(root);
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3());
  const radius = size.length() / 2;

  function frame() {
    const tanV = Math.tan(THREE.MathUtils.degToRad(camera.fov / 2));
    const fit = 1.12;
    const distance =
      Math.max((size.y / 2) * fit / tanV, (size.x / 2) * fit / (tanV * camera.aspect)) + size.z / 2;
    camera.position.set(centre.x, centre.y, centre.z + distance);
    camera.near = distance / 100;
    camera.far = distance * 100;
    camera.updateProjectionMatrix();
    controls.target.copy(centre);
    controls.minDistance = radius * 0.3;
    controls.maxDistance = radius * 20;
    controls.update();
    requestRender();
  }
  $("frame").addEventListener("click", frame);
  canvas.addEventListener("dblclick", frame);
  $("neutral").addEventListener("click", () => {
    stopClip();
    zero(recipeW);
    zero(shapeW);
    applyWeights();
  });

  // ---------------------------------------------------------------- drawing
  let dirty = true;
  let frames = 0;
  let waiters = [];
  let last = performance.now();

  function requestRender() {
    dirty = true;
  }

  function resize() {
    const w = Math.max(1, canvas.clientWidth);
    const h = Math.max(1, canvas.clientHeight);
    const size = renderer.getSize(new THREE.Vector2());
    if (size.x === w && size.y === h) return false;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    return true;
  }

  function draw() {
    resize();
    renderer.render(scene, camera);
    dirty = false;
    frames++;
    const done = waiters;
    waiters = [];
    for (const w of done) w(frames);
  }

  function tick(now) {
    requestAnimationFrame(tick);
    // wall-clock time: a slow frame (software WebGL) skips ahead rather than slowing the clip
    const dt = Math.min(Math.max((now - last) / 1000, 0), 1);
    last = now;
    let changed = controls.update(dt);
    if (action !== null) {
      mixer.update(dt);
      changed = true;
    }
    if (changed || dirty) draw();
  }

  controls.addEventListener("change", requestRender);
  new ResizeObserver(() => {
    if (resize()) requestRender();
  }).observe(canvas);

  resize();
  frame();
  applyWeights();
  draw();
  hideStatus();
  requestAnimationFrame(tick);

  // ---------------------------------------------------------------- test hooks
  Object.assign(api, {
    setWeight(name, w) {
      setSlider(name, w);
      const weights = applyWeights();
      draw();
      return weights;
    },
    weights: composed,
    // as its button does; `loop` sets the checkbox first
    play(name, { previews = true, loop: repeat = null } = {}) {
      if (repeat !== null) loop.checked = Boolean(repeat);
      playClip(name);
      if (previews) showPreviews(name);
    },
    stop: stopClip,
    // every slider to 0, no clip, drawn
    neutral() {
      stopClip();
      zero(recipeW);
      zero(shapeW);
      applyWeights();
      draw();
    },
    showPreviews,
    frame,
    // resolves with the frame count once the next frame is drawn
    // (a frame is asked for, so that one comes even when nothing moves)
    nextFrame() {
      requestRender();
      return new Promise((resolve) => waiters.push(resolve));
    },
    frames: () => frames,
    playing: () => action !== null,
    // a landmark of the model (scene extras) in canvas pixels (CSS), or null
    project(name) {
      const p = landmarks[name];
      if (!p) return null;
      const v = new THREE.Vector3(...p).project(camera);
      return [((v.x + 1) / 2) * canvas.clientWidth, ((1 - v.y) / 2) * canvas.clientHeight];
    },
    landmarks: () => Object.keys(landmarks),
  });
}

main().then(
  () => resolveReady(true),
  (err) => {
    if (!$("status").classList.contains("error")) {
      showStatus(["The viewer could not start: ", el("code", {}, String(err?.message ?? err))], { error: true });
    }
    rejectReady(err);
  },
);
