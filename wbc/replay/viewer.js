/* wbc replay: draws the runs embedded in this page with meshcat's viewer and its three.js (MeshCat.THREE).
 *
 * Data: <script id="wbc-replay"> (JSON: the joint tree, meshes, shapes, marked frames, runs; arrays as
 * {offset, dtype, shape} into the inflated bytes of <script id="wbc-replay-data">). The forward kinematics is
 * pinocchio's: M_j = M_parent(j) * placement_j * motion_j(q), placements [x, y, z, qx, qy, qz, qw] [m].
 * window.wbcReplay is the page's API (seek, play, pause, state, jointPositions, project) for tests and users.
 */
(function () {
  "use strict";
  const THREE = MeshCat.THREE;
  const TYPED = { f4: Float32Array, f8: Float64Array, u1: Uint8Array, u2: Uint16Array, u4: Uint32Array };
  const RUN_COLORS = [0x1f6fd1, 0xe8743b, 0x19a979, 0x945ecf, 0xd4a017, 0xed4a7b, 0x13a4b4];
  const TARGET_COLOR = 0xd62728;
  const FORCE_COLOR = 0x2e7d32;
  const GHOST_OPACITY = 0.35;
  const FORCE_LENGTH = 0.8; // [m] of arrow for a force equal to the robot's weight
  const $ = (id) => document.getElementById(id);

  function message(text, isError) {
    const node = $("wbc-message");
    if (node) {
      node.textContent = text;
      node.className = isError ? "error" : "";
    }
    if (isError) console.error("wbc replay: " + text);
  }

  async function decode() {
    const spec = JSON.parse($("wbc-replay").textContent);
    const text = atob($("wbc-replay-data").textContent.trim());
    const bytes = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    const buffer = await new Response(stream).arrayBuffer();
    const resolve = (node) => {
      if (Array.isArray(node)) return node.map(resolve);
      if (node === null || typeof node !== "object") return node;
      if (node.offset !== undefined && node.dtype !== undefined && node.shape !== undefined) {
        const count = node.shape.reduce((a, b) => a * b, 1);
        const array = new TYPED[node.dtype](buffer, node.offset, count);
        array.shape = node.shape;
        return array;
      }
      const out = {};
      for (const key of Object.keys(node)) out[key] = resolve(node[key]);
      return out;
    };
    return resolve(spec);
  }

  function matrixOf(p) {
    return new THREE.Matrix4().compose(new THREE.Vector3(p[0], p[1], p[2]),
      new THREE.Quaternion(p[3], p[4], p[5], p[6]).normalize(), new THREE.Vector3(1, 1, 1));
  }

  /* Joint placements of configuration q (a Float32Array view): mats[j] for pinocchio joint j, mats[0] = I. */
  function kinematics(joints, q, mats) {
    const quat = new THREE.Quaternion(), axis = new THREE.Vector3(), motion = new THREE.Matrix4();
    const position = new THREE.Vector3(), one = new THREE.Vector3(1, 1, 1);
    mats[0].identity();
    for (const j of joints) {
      const i = j.iq;
      if (j.kind === "free_flyer") {
        quat.set(q[i + 3], q[i + 4], q[i + 5], q[i + 6]).normalize();
        motion.compose(position.set(q[i], q[i + 1], q[i + 2]), quat, one);
      } else if (j.kind === "prismatic") {
        motion.makeTranslation(j.axis[0] * q[i], j.axis[1] * q[i], j.axis[2] * q[i]);
      } else {
        const angle = j.kind === "revolute_unbounded" ? Math.atan2(q[i + 1], q[i]) : q[i];
        motion.makeRotationFromQuaternion(quat.setFromAxisAngle(axis.set(j.axis[0], j.axis[1], j.axis[2]), angle));
      }
      mats[j.index].multiplyMatrices(mats[j.parent], j.matrix).multiply(motion);
    }
  }

  /* Rows of a (n, 3) array as a Float32Array of n points, each NaN row replaced by the last finite one. */
  function finitePoints(values) {
    const n = values.shape[0], out = new Float32Array(3 * n);
    let last = null;
    for (let k = 0; k < n; k++) {
      const ok = isFinite(values[3 * k]) && isFinite(values[3 * k + 1]) && isFinite(values[3 * k + 2]);
      if (ok) last = k;
      const src = last === null ? firstFinite(values) : last;
      for (let a = 0; a < 3; a++) out[3 * k + a] = src === null ? 0 : values[3 * src + a];
    }
    return out;
  }

  function firstFinite(values) {
    for (let k = 0; k < values.shape[0]; k++) {
      if (isFinite(values[3 * k]) && isFinite(values[3 * k + 1]) && isFinite(values[3 * k + 2])) return k;
    }
    return null;
  }

  function line(points, color, opacity, dashed) {
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(points, 3));
    const material = dashed
      ? new THREE.LineDashedMaterial({ color, dashSize: 0.01, gapSize: 0.006, transparent: opacity < 1, opacity })
      : new THREE.LineBasicMaterial({ color, transparent: opacity < 1, opacity });
    material.depthTest = false; // drawn over the robot: a trace behind the hand stays visible
    const object = new THREE.Line(geometry, material);
    object.renderOrder = 10;
    if (dashed) object.computeLineDistances();
    // and as dots of a few pixels (WebGL draws lines one pixel wide), on the same vertices
    const dots = new THREE.Points(geometry, new THREE.PointsMaterial({ color, size: dashed ? 2 : 3.5,
      sizeAttenuation: false, transparent: opacity < 1, opacity, depthTest: false }));
    dots.renderOrder = 10;
    object.add(dots);
    return object;
  }

  function sphere(radius, color, wire) {
    const object = new THREE.Mesh(new THREE.SphereGeometry(radius, 16, 12),
      new THREE.MeshBasicMaterial({ color, wireframe: !!wire, depthTest: false }));
    object.renderOrder = 11;
    return object;
  }

  function format(value) {
    if (!isFinite(value)) return "–";
    const a = Math.abs(value);
    return a !== 0 && (a < 1e-3 || a >= 1e4) ? value.toExponential(2) : value.toPrecision(3);
  }

  function hex(color) {
    return "#" + color.toString(16).padStart(6, "0");
  }

  class Replay {
    constructor(data) {
      this.data = data;
      this.viewer = new MeshCat.Viewer($("meshcat-pane"));
      this.t0 = data.t0;
      this.t1 = data.t1;
      this.time = data.t0;
      this.playing = false;
      this.speed = 1;
      this.njoints = 1 + data.joints.reduce((m, j) => Math.max(m, j.index), 0);
      for (const j of data.joints) j.matrix = matrixOf(j.placement);
      this.geometries = data.meshes.map((m) => {
        const g = new THREE.BufferGeometry();
        g.setAttribute("position", new THREE.BufferAttribute(m.vertices, 3));
        g.setIndex(new THREE.BufferAttribute(m.triangles, 1));
        g.computeVertexNormals();
        return g;
      });
      this.runs = data.runs.map((run, i) => this.buildRun(run, i));
      this.buildPanel();
      this.bindControls();
      this.seek(this.t0);
      this.frameCamera();
      this.render();
    }

    buildRun(run, index) {
      const data = this.data, ghost = index > 0, color = RUN_COLORS[index % RUN_COLORS.length];
      const name = `${index}: ${run.label}`.replace(/\//g, "∕");
      const r = { run, index, color, nq: run.q.shape[1], k: -1, shapes: [], points: [], forces: [] };
      r.mats = Array.from({ length: this.njoints }, () => new THREE.Matrix4());
      const robot = new THREE.Group();
      for (const s of data.shapes) {
        if (ghost && s.joint === 0) continue; // what is fixed to the world is drawn once, by the first run
        const geometry = s.mesh >= 0 ? this.geometries[s.mesh] : new THREE.BoxGeometry(2 * s.box[0], 2 * s.box[1], 2 * s.box[2]);
        const material = ghost
          ? new THREE.MeshPhongMaterial({ color, transparent: true, opacity: GHOST_OPACITY, depthWrite: false })
          : new THREE.MeshPhongMaterial({ color: new THREE.Color(s.color[0], s.color[1], s.color[2]),
            transparent: s.color[3] < 1, opacity: s.color[3] });
        const mesh = new THREE.Mesh(geometry, material);
        mesh.matrixAutoUpdate = false;
        robot.add(mesh);
        r.shapes.push({ mesh, joint: s.joint, placement: matrixOf(s.placement) });
      }
      this.viewer.set_object(["runs", name, "robot"], robot);
      for (const [task, p] of Object.entries(run.points)) {
        const group = new THREE.Group();
        const values = finitePoints(p.values), targets = finitePoints(p.targets);
        const com = p.kind === "com";
        group.add(line(targets, TARGET_COLOR, ghost ? 0.35 : 0.8, true));
        const trace = line(values, color, 1, false);
        group.add(trace);
        const marker = sphere(com ? 0.025 : 0.01, color, false), goal = sphere(com ? 0.035 : 0.016, TARGET_COLOR, true);
        marker.renderOrder = 12;
        group.add(marker, goal);
        let shadow = null;
        if (com) { // the CoM's ground projection, a flat disc at z = 0
          shadow = new THREE.Mesh(new THREE.CircleGeometry(0.03, 24), new THREE.MeshBasicMaterial({ color }));
          group.add(shadow);
        }
        this.viewer.set_object(["runs", name, "tasks", task], group);
        r.points.push({ task, values, targets, trace, marker, goal, shadow });
      }
      for (const [contact, f] of Object.entries(run.forces)) {
        const frame = data.frames[f.frame];
        const group = new THREE.Group();
        const axes = new THREE.AxesHelper(0.08);
        axes.matrixAutoUpdate = false;
        const arrow = new THREE.ArrowHelper(new THREE.Vector3(0, 0, 1), new THREE.Vector3(), 0.1, FORCE_COLOR, 0.04, 0.025);
        for (const m of [axes.material, arrow.line.material, arrow.cone.material]) m.depthTest = false;
        axes.renderOrder = arrow.line.renderOrder = arrow.cone.renderOrder = 12;
        group.add(axes, arrow);
        this.viewer.set_object(["runs", name, "contacts", contact], group);
        r.forces.push({ contact, values: f.values, dim: f.values.shape[1], joint: frame.joint,
          placement: matrixOf(frame.placement), axes, arrow });
      }
      return r;
    }

    frameAt(run, time) {
      const t = run.t;
      let lo = 0, hi = t.length - 1;
      if (time >= t[hi]) return hi;
      while (lo < hi) { // the last frame at or before time
        const mid = (lo + hi + 1) >> 1;
        if (t[mid] <= time) lo = mid; else hi = mid - 1;
      }
      return lo;
    }

    update(r, k) {
      if (r.k === k) return;
      r.k = k;
      const q = r.run.q.subarray(k * r.nq, (k + 1) * r.nq);
      kinematics(this.data.joints, q, r.mats);
      for (const s of r.shapes) s.mesh.matrix.multiplyMatrices(r.mats[s.joint], s.placement);
      for (const p of r.points) {
        p.trace.geometry.setDrawRange(0, k + 1);
        p.marker.position.fromArray(p.values, 3 * k);
        p.goal.position.fromArray(p.targets, 3 * k);
        if (p.shadow) p.shadow.position.set(p.values[3 * k], p.values[3 * k + 1], 0.001);
      }
      const pose = new THREE.Matrix4(), origin = new THREE.Vector3(), rotation = new THREE.Quaternion();
      const scale = new THREE.Vector3(), force = new THREE.Vector3(), cop = new THREE.Vector3();
      for (const c of r.forces) {
        pose.multiplyMatrices(r.mats[c.joint], c.placement);
        c.axes.matrix.copy(pose);
        const f = c.values.subarray(k * c.dim, (k + 1) * c.dim);
        const size = Math.hypot(f[0], f[1], f[2]);
        if (!(size > 1e-6)) {
          c.arrow.visible = false;
          continue;
        }
        c.arrow.visible = true;
        pose.decompose(origin, rotation, scale);
        force.set(f[0], f[1], f[2]).applyQuaternion(rotation);
        cop.set(0, 0, 0);
        if (c.dim === 6 && f[2] > 1e-3) cop.set(-f[4] / f[2], f[3] / f[2], 0); // the centre of pressure
        cop.applyMatrix4(pose);
        c.arrow.position.copy(cop);
        c.arrow.setDirection(force.clone().normalize());
        c.arrow.setLength(Math.max(FORCE_LENGTH * size / this.data.weight, 0.02), 0.04, 0.025);
      }
    }

    seek(time) {
      const t = Math.min(Math.max(Number(time), this.t0), this.t1);
      this.time = t;
      for (const r of this.runs) this.update(r, this.frameAt(r.run, t));
      this.updatePanel();
      const slider = $("wbc-time");
      if (Number(slider.value) !== t) slider.value = String(t);
      $("wbc-clock").textContent = `${t.toFixed(3)} s / ${this.t1.toFixed(3)} s`;
      this.viewer.set_dirty();
    }

    render() {
      this.viewer.render();
    }

    buildPanel() {
      const panel = $("wbc-panel");
      panel.textContent = "";
      const add = (parent, tag, cls, text) => {
        const node = document.createElement(tag);
        if (cls) node.className = cls;
        if (text !== undefined) node.textContent = text;
        parent.appendChild(node);
        return node;
      };
      add(panel, "div", "title", this.data.title);
      this.clock = add(panel, "div", "clock", "");
      for (const r of this.runs) {
        const box = add(panel, "div", "run");
        const head = add(box, "div");
        add(head, "span", "swatch").style.background = hex(r.color);
        add(head, "span", "", `${r.run.label}${r.index > 0 ? " (ghost)" : ""}: `);
        r.statusNode = add(head, "span", "status", "");
        const table = add(box, "table");
        r.errorNodes = Object.keys(r.run.errors).map((task) => {
          const row = add(table, "tr");
          add(row, "td", "", task);
          const value = add(row, "td", "value", "");
          add(row, "td", "unit", r.run.units[task] || "");
          return { task, value };
        });
        for (const note of r.run.notes) add(box, "div", "note", note);
      }
      add(panel, "div", "note", `${this.data.robot}: ${this.data.source}. Targets red; traces in the run's colour; ` +
        "contact forces green (robot weight = " + FORCE_LENGTH + " m).");
    }

    updatePanel() {
      const first = this.runs[0];
      this.clock.textContent = `t = ${this.time.toFixed(3)} s of ${this.t0.toFixed(3)}–${this.t1.toFixed(3)} s, ` +
        `frame ${first.k + 1} of ${first.run.t.length}`;
      for (const r of this.runs) {
        const status = r.run.statuses[r.run.status[r.k]] || "";
        r.statusNode.textContent = status;
        r.statusNode.className = "status " + status;
        for (const e of r.errorNodes) e.value.textContent = format(r.run.errors[e.task][r.k]);
      }
    }

    frameCamera() {
      const box = new THREE.Box3();
      for (const r of this.runs) {
        for (const s of r.shapes) {
          s.mesh.updateMatrixWorld(true);
          box.expandByObject(s.mesh);
        }
      }
      if (box.isEmpty()) return;
      const centre = box.getCenter(new THREE.Vector3()), size = box.getSize(new THREE.Vector3()).length();
      // a floor grid of the scene's size in place of meshcat's 20 m one (whose lines, passing behind the
      // camera, software renderers clip away near it)
      this.viewer.set_property(["Grid"], "visible", false);
      const extent = Math.max(2, 2 * Math.ceil(Math.max(Math.abs(box.min.x), Math.abs(box.max.x),
        Math.abs(box.min.y), Math.abs(box.max.y)) + 0.5));
      const grid = new THREE.GridHelper(extent, Math.round(extent / 0.1), 0x667788, 0x99aabb);
      grid.material.transparent = true;
      grid.material.opacity = 0.45;
      grid.rotateX(Math.PI / 2);
      this.viewer.set_object(["floor"], grid);
      const eye = centre.clone().add(new THREE.Vector3(1.0, 0.45, 0.5).normalize().multiplyScalar(0.85 * size + 0.3));
      // the camera's parent ("rotated") is y-up: a world point (x, y, z) is (x, z, -y) there
      this.viewer.camera.position.set(eye.x, eye.z, -eye.y);
      this.viewer.controls.target.set(centre.x, centre.z, -centre.y);
      this.viewer.controls.update();
    }

    bindControls() {
      const slider = $("wbc-time"), play = $("wbc-play"), speed = $("wbc-speed");
      slider.min = String(this.t0);
      slider.max = String(this.t1);
      slider.disabled = false;
      play.disabled = false;
      slider.addEventListener("input", () => { this.pause(); this.seek(Number(slider.value)); });
      play.addEventListener("click", () => (this.playing ? this.pause() : this.play()));
      speed.addEventListener("change", () => { this.speed = Number(speed.value); });
      document.addEventListener("keydown", (event) => {
        if (event.code === "Space" && event.target.tagName !== "INPUT" && event.target.tagName !== "SELECT") {
          event.preventDefault();
          this.playing ? this.pause() : this.play();
        }
      });
    }

    play() {
      if (this.time >= this.t1) this.seek(this.t0);
      this.playing = true;
      $("wbc-play").innerHTML = "&#10074;&#10074;";
      let last = performance.now();
      const step = (now) => {
        if (!this.playing) return;
        this.seek(this.time + (this.speed * (now - last)) / 1000);
        last = now;
        if (this.time >= this.t1) this.pause();
        else requestAnimationFrame(step);
      };
      requestAnimationFrame(step);
    }

    pause() {
      this.playing = false;
      $("wbc-play").innerHTML = "&#9654;";
    }

    jointPositions(index) {
      return this.runs[index].mats.map((m) => [m.elements[12], m.elements[13], m.elements[14]]);
    }

    project(point) {
      this.viewer.scene.updateMatrixWorld(true); // meshcat's scene is z-up inside three's y-up world
      const v = new THREE.Vector3(point[0], point[1], point[2]).applyMatrix4(this.viewer.scene.matrixWorld)
        .project(this.viewer.camera);
      const canvas = this.viewer.renderer.domElement.getBoundingClientRect();
      return [canvas.left + ((v.x + 1) / 2) * canvas.width, canvas.top + ((1 - v.y) / 2) * canvas.height];
    }
  }

  const ready = decode().then((data) => {
    const replay = new Replay(data);
    Object.assign(api, {
      replay, t0: replay.t0, t1: replay.t1,
      seek: (t) => { replay.seek(t); replay.render(); return replay.time; },
      play: () => replay.play(), pause: () => replay.pause(),
      state: () => ({ time: replay.time, playing: replay.playing, frames: replay.runs.map((r) => r.k) }),
      jointPositions: (i) => replay.jointPositions(i || 0),
      project: (p) => replay.project(p),
    });
    document.body.dataset.ready = "1";
    return api;
  }).catch((error) => {
    message("the replay could not be shown: " + (error && error.message ? error.message : error), true);
    document.body.dataset.ready = "error";
    throw error;
  });
  const api = { ready };
  window.wbcReplay = api;
})();
