// The arm's pose on a canvas: top view (swing q1) and side view (boom q2, stick q3) with the
// payload at the tip, from the plant's link lengths (GET /api/plant) and the kinematics of
// model/arm_kinematics.hpp: boom joint at (r_foot, h_foot) in the turret plane, boom at elevation
// q2 from horizontal, stick at q2 + q3. Dashed: the reference pose.

export class PoseView {
  constructor(canvas, plant) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    const arm = plant.arm;
    this.rFoot = arm.boom_foot_radial_m;
    this.hFoot = arm.boom_foot_height_m;
    this.lBoom = arm.boom.length_m;
    this.lStick = arm.stick.length_m;
    this.payloadMax = arm.payload_max_kg;
    this.reach = this.rFoot + this.lBoom + this.lStick;
    // Draw at the displayed size (crisp text at any width): backing store = CSS size x DPR.
    new ResizeObserver(() => {
      const w = Math.round(canvas.clientWidth * devicePixelRatio);
      if (w > 0 && w !== canvas.width) {
        canvas.width = w;
        canvas.height = Math.round(w * 0.46);
      }
    }).observe(canvas);
  }

  chain(q) {  // side-view points [radial, height] of base, boom joint, stick joint, tip
    const o1 = [this.rFoot, this.hFoot];
    const o2 = [o1[0] + this.lBoom * Math.cos(q[1]), o1[1] + this.lBoom * Math.sin(q[1])];
    const tip = [o2[0] + this.lStick * Math.cos(q[1] + q[2]), o2[1] + this.lStick * Math.sin(q[1] + q[2])];
    return [[0, 0], o1, o2, tip];
  }

  draw(q, qRef, payloadKg, payloadHatKg) {
    const c = this.ctx, dpr = devicePixelRatio;
    c.setTransform(dpr, 0, 0, dpr, 0, 0);  // draw in CSS pixels
    const W = this.canvas.width / dpr, H = this.canvas.height / dpr;
    c.clearRect(0, 0, W, H);
    c.font = "12px system-ui, sans-serif";
    const pad = 16, half = W / 2;
    // Top view: swing angle about the vertical, radial reach from the side view.
    const sTop = (Math.min(half, H) - 2 * pad) / (2 * this.reach);
    const cx = half / 2, cy = H / 2;
    c.strokeStyle = "#d9dee5";
    c.beginPath(); c.arc(cx, cy, this.reach * sTop, 0, 2 * Math.PI); c.stroke();
    c.fillStyle = "#5f6b7a"; c.fillText("top view", pad, pad);
    const top = (qq, style, dash) => {
      const r = this.chain(qq)[3][0];
      const x = cx + r * sTop * Math.cos(qq[0]), y = cy - r * sTop * Math.sin(qq[0]);
      c.setLineDash(dash); c.strokeStyle = style; c.lineWidth = dash.length ? 1.5 : 5;
      c.beginPath(); c.moveTo(cx, cy); c.lineTo(x, y); c.stroke();
      return [x, y];
    };
    if (qRef) top(qRef, "#8b949e", [5, 4]);
    const tipTop = top(q, "#1f6feb", []);
    c.setLineDash([]);
    c.fillStyle = "#0d1117"; c.beginPath(); c.arc(cx, cy, 6, 0, 2 * Math.PI); c.fill();

    // Side view: the plane of the arm, ground at the bottom.
    const sSide = Math.min((half - 2 * pad) / (this.reach + 0.2), (H - 2 * pad) / (this.reach + this.hFoot));
    const gx = half + pad + 0.15 * sSide, gy = H - pad - 0.2 * sSide;
    const P = ([r, z]) => [gx + r * sSide, gy - z * sSide];
    c.fillStyle = "#5f6b7a"; c.fillText("side view", half + pad, pad);
    c.strokeStyle = "#d9dee5"; c.lineWidth = 1;
    c.beginPath(); c.moveTo(half + 4, gy); c.lineTo(W - 4, gy); c.stroke();
    const side = (qq, style, dash, width) => {
      const pts = this.chain(qq).map(P);
      c.setLineDash(dash); c.strokeStyle = style; c.lineWidth = width;
      c.beginPath(); c.moveTo(...pts[0]); for (const p of pts.slice(1)) c.lineTo(...p); c.stroke();
      return pts;
    };
    if (qRef) side(qRef, "#8b949e", [5, 4], 1.5);
    const pts = side(q, "#e8710a", [], 6);
    c.setLineDash([]);
    c.fillStyle = "#0d1117";
    for (const p of pts.slice(0, 3)) { c.beginPath(); c.arc(...p, 4, 0, 2 * Math.PI); c.fill(); }
    // Payload: a block under the tip, its side growing with the cube root of the mass.
    const side_m = 0.04 + 0.1 * Math.cbrt(Math.max(0, payloadKg) / this.payloadMax);
    const a = side_m * sSide, [tx, ty] = pts[3];
    c.fillStyle = "#6e40c9"; c.fillRect(tx - a / 2, ty, a, a);
    c.fillRect(tipTop[0] - a / 4, tipTop[1] - a / 4, a / 2, a / 2);
    c.fillStyle = "#1b1f24";
    // Two short lines: the side view is under 200 px wide in a narrow column.
    c.fillText(`payload ${payloadKg.toFixed(1)} kg`, half + pad, pad + 16);
    if (Number.isFinite(payloadHatKg)) c.fillText(`estimate ${payloadHatKg.toFixed(2)} kg`, half + pad, pad + 31);
    const deg = (v) => (v * 180 / Math.PI).toFixed(1);
    c.fillText(`q = [${deg(q[0])}, ${deg(q[1])}, ${deg(q[2])}] deg`, pad, H - pad / 2);
  }
}
