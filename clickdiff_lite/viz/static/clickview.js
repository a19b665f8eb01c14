// Front end of clickdiff_lite's click widget (an anywidget ESM).
//
// Python prepends `loadMeshCat()`, which evaluates meshcat's bundled viewer (meshcat/viewer/dist/main.min.js
// of the installed meshcat package) once per page and caches {Viewer, THREE} on globalThis. No CDN.
//
// Model traits read here:
//   _scene     {uid, root, ids: [int], cmds: [bytes]}  meshcat commands, umsgpack.packb(cmd.lower()) each;
//              a view applies every command whose id is above the last id it applied (a new uid: start over)
//   pick_path  meshcat path of the object mesh that clicks are raycast against (e.g. "/clickdiff/object")
//   height     viewer height, px
//   show_controls  show meshcat's own dat.GUI panel ("Open Controls"); hidden when false (the default)
// Model trait written here:
//   last_click {seq, hit, point: [x,y,z] (object frame, m), face, distance (m), pixel: [x,y], size: [w,h]}
//              a press and release that moved less than MOVE_TOL px (an orbit drag moves more)

const MOVE_TOL = 4; // px

function asBytes(b) {
  if (b instanceof Uint8Array) return b;
  if (b instanceof DataView) return new Uint8Array(b.buffer, b.byteOffset, b.byteLength);
  if (b instanceof ArrayBuffer) return new Uint8Array(b);
  if (ArrayBuffer.isView(b)) return new Uint8Array(b.buffer, b.byteOffset, b.byteLength);
  if (typeof b === "string") { // base64 (the static test page)
    const s = atob(b);
    const out = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }
  throw new Error("clickdiff view: cannot read a command of type " + typeof b);
}

function splitPath(p) {
  return String(p).split("/").filter((x) => x.length > 0);
}

// The THREE object at a meshcat path (the node's "<object>" child), or null; creates nothing.
function objectAt(viewer, path) {
  let node = viewer.scene_tree;
  for (const name of splitPath(path)) {
    node = node.children[name];
    if (node === undefined) return null;
  }
  const leaf = node.children["<object>"];
  return leaf === undefined ? null : leaf.object;
}

function visibleInScene(obj) {
  for (let o = obj; o; o = o.parent) if (!o.visible) return false;
  return true;
}

export function createView(el, opts) {
  // opts: {height, showControls, getScene(), getPickPath(), onClick(msg)}
  const { Viewer, THREE } = loadMeshCat();
  const outer = document.createElement("div");
  outer.className = "clickdiff-view";
  outer.style.position = "relative";
  outer.style.width = "100%";
  outer.style.height = (opts.height || 480) + "px";
  outer.style.background = "#ffffff";
  outer.style.overflow = "hidden";
  const pane = document.createElement("div");
  pane.style.width = "100%";
  pane.style.height = "100%";
  pane.style.cursor = "crosshair";
  outer.appendChild(pane);
  el.appendChild(outer);

  const savedOnload = window.onload; // meshcat's constructor overwrites window.onload
  const viewer = new Viewer(pane, false);
  window.onload = savedOnload;
  // Without arguments meshcat sizes the canvas to window.innerHeight: always use the pane's size.
  const setSize = viewer.set_3d_pane_size.bind(viewer);
  viewer.set_3d_pane_size = (w, h) => {
    const width = w === undefined ? pane.clientWidth : w;
    const height = h === undefined ? pane.clientHeight : h;
    if (width > 0 && height > 0) setSize(width, height);
  };
  // meshcat's dat.GUI panel sits in the view's top-right corner (appended to the pane's parent): hidden unless asked
  function showControls(show) {
    if (!viewer.gui) return;
    viewer.gui.domElement.style.zIndex = "1";
    viewer.gui.domElement.style.display = show ? "" : "none";
  }
  showControls(!!opts.showControls);

  let alive = true;
  const loop = () => {
    if (!alive) return;
    requestAnimationFrame(loop);
    viewer.animator.update();
    if (viewer.needs_render) viewer.render();
  };
  requestAnimationFrame(loop);
  const resizer = new ResizeObserver(() => viewer.set_3d_pane_size());
  resizer.observe(pane);

  // ---- replay the scene's commands
  const state = { uid: null, root: null, lastId: -1 };
  function sync() {
    const sc = opts.getScene();
    if (!sc || !sc.ids) return;
    if (sc.uid !== state.uid) {
      if (state.root) viewer.handle_command({ type: "delete", path: state.root });
      state.uid = sc.uid;
      state.root = sc.root;
      state.lastId = -1;
    }
    let last = state.lastId;
    for (let i = 0; i < sc.ids.length; i++) {
      if (sc.ids[i] > state.lastId) {
        viewer.handle_command_bytearray(asBytes(sc.cmds[i]));
        last = Math.max(last, sc.ids[i]);
      }
    }
    state.lastId = last;
    viewer.set_3d_pane_size();
    viewer.set_dirty();
  }

  // ---- picking: raycast against the object mesh only
  const raycaster = new THREE.Raycaster();
  function pick(clientX, clientY) {
    const canvas = viewer.renderer.domElement;
    const rect = canvas.getBoundingClientRect();
    const px = clientX - rect.left, py = clientY - rect.top;
    const msg = { hit: false, point: null, face: -1, distance: null, pixel: [px, py], size: [rect.width, rect.height] };
    const mesh = objectAt(viewer, opts.getPickPath());
    if (!mesh || !mesh.isMesh || !visibleInScene(mesh) || rect.width <= 0 || rect.height <= 0) {
      msg.reason = mesh ? "hidden" : "no object";
      return msg;
    }
    viewer.scene.updateMatrixWorld(true);
    const ndc = new THREE.Vector2((px / rect.width) * 2 - 1, -(py / rect.height) * 2 + 1);
    raycaster.setFromCamera(ndc, viewer.camera);
    const hits = raycaster.intersectObject(mesh, false);
    if (hits.length === 0) {
      msg.reason = "missed";
      return msg;
    }
    const local = mesh.worldToLocal(hits[0].point.clone()); // the object's own frame (metres, Z-up)
    msg.hit = true;
    msg.point = [local.x, local.y, local.z];
    msg.face = hits[0].faceIndex === undefined ? -1 : hits[0].faceIndex;
    msg.distance = hits[0].distance;
    return msg;
  }

  // ---- a press and release that moved < MOVE_TOL px is a click; more is an orbit drag
  let down = null;
  const onDown = (e) => {
    if (e.button !== 0) { down = null; return; }
    down = { x: e.clientX, y: e.clientY, id: e.pointerId, moved: 0 };
  };
  const onMove = (e) => {
    if (down && e.pointerId === down.id) {
      down.moved = Math.max(down.moved, Math.hypot(e.clientX - down.x, e.clientY - down.y));
    }
  };
  const onUp = (e) => {
    if (!down || e.pointerId !== down.id || e.button !== 0) return;
    const moved = Math.max(down.moved, Math.hypot(e.clientX - down.x, e.clientY - down.y));
    down = null;
    if (moved >= MOVE_TOL) return;
    const msg = pick(e.clientX, e.clientY);
    msg.shift = e.shiftKey;
    opts.onClick(msg);
  };
  pane.addEventListener("pointerdown", onDown, true);
  pane.addEventListener("pointermove", onMove, true);
  pane.addEventListener("pointerup", onUp, true);

  sync();
  const handle = { viewer, THREE, pane, sync, pick, state, showControls };
  el.__clickdiff = handle;
  (globalThis.__clickdiffViews = globalThis.__clickdiffViews || []).push(handle);

  handle.dispose = () => {
    alive = false;
    resizer.disconnect();
    pane.removeEventListener("pointerdown", onDown, true);
    pane.removeEventListener("pointermove", onMove, true);
    pane.removeEventListener("pointerup", onUp, true);
    try {
      viewer.renderer.dispose();
      viewer.renderer.forceContextLoss();
    } catch (err) { /* already gone */ }
    const views = globalThis.__clickdiffViews || [];
    const i = views.indexOf(handle);
    if (i >= 0) views.splice(i, 1);
    outer.remove();
  };
  return handle;
}

function render({ model, el }) {
  const view = createView(el, {
    height: model.get("height"),
    showControls: model.get("show_controls"),
    getScene: () => model.get("_scene"),
    getPickPath: () => model.get("pick_path"),
    onClick: (msg) => {
      const prev = model.get("last_click") || {};
      msg.seq = (prev.seq || 0) + 1;
      model.set("last_click", msg);
      model.save_changes();
    },
  });
  const onScene = () => view.sync();
  const onHeight = () => {
    view.pane.parentElement.style.height = model.get("height") + "px";
  };
  const onControls = () => view.showControls(!!model.get("show_controls"));
  model.on("change:_scene", onScene);
  model.on("change:height", onHeight);
  model.on("change:show_controls", onControls);
  return () => {
    model.off("change:_scene", onScene);
    model.off("change:height", onHeight);
    model.off("change:show_controls", onControls);
    view.dispose();
  };
}

export default { render };
