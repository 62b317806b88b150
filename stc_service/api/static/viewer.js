// 3D skeleton viewer on a 2D canvas: perspective projection of our own, orbit by drag,
// zoom by wheel, scrub slider, play/pause. World frame: metres, +z up.
"use strict";

class SkeletonViewer {
  constructor(canvas, table) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.names = table.joint_names;
    this.parents = table.parents;
    this.frames = [];
    this.fps = 30;
    this.index = 0;
    this.playing = false;
    this.yaw = 0.6;      // radians about +z
    this.pitch = 0.25;   // radians above the floor plane
    this.distance = 3.2; // metres from the target
    this.target = [0, 0, 1];
    this.lastTick = 0;
    this.onFrame = () => {};
    this._bindOrbit();
    this.draw();
  }

  load(doc) {
    this.frames = doc.frames || [];
    this.fps = doc.fps || 30;
    this.index = 0;
    const pts = this.frames.flatMap((f) => f.joints.filter((p) => p));
    if (pts.length) {
      const mean = [0, 1, 2].map((a) => pts.reduce((s, p) => s + p[a], 0) / pts.length);
      this.target = mean;
    }
    this.draw();
  }

  // one live skeleton (joints: 20 points or null); recentre on the first of a take only,
  // so that the operator sees it move
  showLive(joints, recentre) {
    this.pause();
    this.frames = [{ joints }];
    this.index = 0;
    const pts = joints.filter((p) => p);
    if (recentre && pts.length) {
      this.target = [0, 1, 2].map((a) => pts.reduce((s, p) => s + p[a], 0) / pts.length);
    }
    this.draw();
  }

  setFrame(i) {
    if (!this.frames.length) return;
    this.index = Math.max(0, Math.min(this.frames.length - 1, i | 0));
    this.draw();
  }

  play() {
    if (!this.frames.length) return;
    this.playing = true;
    this.lastTick = performance.now();
    const step = (now) => {
      if (!this.playing) return;
      const advance = Math.floor(((now - this.lastTick) / 1000) * this.fps);
      if (advance > 0) {
        this.lastTick += (advance * 1000) / this.fps;
        this.setFrame((this.index + advance) % this.frames.length);
      }
      requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
  }

  pause() { this.playing = false; }

  _bindOrbit() {
    let drag = null;
    this.canvas.addEventListener("pointerdown", (e) => {
      drag = { x: e.clientX, y: e.clientY, yaw: this.yaw, pitch: this.pitch };
      this.canvas.setPointerCapture(e.pointerId);
    });
    this.canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      this.yaw = drag.yaw - (e.clientX - drag.x) * 0.01;
      this.pitch = Math.max(-1.4, Math.min(1.4, drag.pitch + (e.clientY - drag.y) * 0.01));
      this.draw();
    });
    const end = () => { drag = null; };
    this.canvas.addEventListener("pointerup", end);
    this.canvas.addEventListener("pointercancel", end);
    this.canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      this.distance = Math.max(1.0, Math.min(20, this.distance * Math.exp(e.deltaY * 0.001)));
      this.draw();
    }, { passive: false });
  }

  // eye on a sphere around the target; returns a world -> screen function (null behind)
  _projector() {
    const { width, height } = this.canvas;
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const dir = [cp * Math.sin(this.yaw), -cp * Math.cos(this.yaw), sp];
    const eye = this.target.map((t, a) => t + dir[a] * this.distance);
    const f = dir.map((d) => -d);
    let r = [f[1], -f[0], 0]; // f x (0, 0, 1)
    const rn = Math.hypot(r[0], r[1]) || 1;
    r = r.map((v) => v / rn);
    const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    const focal = 0.9 * Math.min(width, height);
    return (p) => {
      const v = [p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]];
      const z = v[0] * f[0] + v[1] * f[1] + v[2] * f[2];
      if (z <= 0.05) return null;
      const x = v[0] * r[0] + v[1] * r[1] + v[2] * r[2];
      const y = v[0] * u[0] + v[1] * u[1] + v[2] * u[2];
      return [width / 2 + (focal * x) / z, height / 2 - (focal * y) / z];
    };
  }

  _side(i) {
    const n = this.names[i];
    return n.endsWith("_left") ? "#4aa3ff" : n.endsWith("_right") ? "#ff6b5b" : "#e3e7ec";
  }

  draw() {
    const ctx = this.ctx;
    const { width, height } = this.canvas;
    ctx.fillStyle = "#0b0e12";
    ctx.fillRect(0, 0, width, height);
    const project = this._projector();
    ctx.strokeStyle = "#263040";
    ctx.lineWidth = 1;
    for (let g = -1.5; g <= 1.501; g += 0.5) { // floor grid, z = 0
      for (const [a, b] of [[[g, -1.5, 0], [g, 1.5, 0]], [[-1.5, g, 0], [1.5, g, 0]]]) {
        const pa = project(a), pb = project(b);
        if (pa && pb) { ctx.beginPath(); ctx.moveTo(...pa); ctx.lineTo(...pb); ctx.stroke(); }
      }
    }
    let drawn = 0;
    const frame = this.frames[this.index];
    if (frame) {
      const screen = frame.joints.map((p) => (p ? project(p) : null));
      ctx.lineWidth = 3;
      this.parents.forEach((parent, child) => {
        if (parent < 0 || !screen[parent] || !screen[child]) return;
        ctx.strokeStyle = this._side(child);
        ctx.beginPath(); ctx.moveTo(...screen[parent]); ctx.lineTo(...screen[child]); ctx.stroke();
      });
      screen.forEach((s, i) => {
        if (!s) return;
        drawn += 1;
        ctx.fillStyle = this._side(i);
        ctx.beginPath(); ctx.arc(s[0], s[1], 4, 0, 2 * Math.PI); ctx.fill();
      });
    }
    this.canvas.dataset.jointsDrawn = String(drawn);
    this.canvas.dataset.frame = String(this.index);
    this.onFrame(this.index, this.frames.length);
  }
}

window.SkeletonViewer = SkeletonViewer;
