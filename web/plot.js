// Minimal canvas plots for the console: axes (linear or log), lines, stems, segments.
// No library: the console must run on an offline instrument PC.

const PAD = { l: 62, r: 12, t: 10, b: 30 };
export const COLORS = ["#1f6fb4", "#d9641e", "#2a9d4b", "#b8326b", "#6b4fbb"];

export function fmt(v) {
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e4 || a < 1e-2) return v.toExponential(1).replace("e+", "e");
  return String(+v.toPrecision(3));
}

export function fmtTime(s) {
  if (s === 0) return "0 s";
  const a = Math.abs(s);
  const units = [[1, "s"], [1e-3, "ms"], [1e-6, "µs"], [1e-9, "ns"], [1e-12, "ps"], [1e-15, "fs"]];
  for (const [u, name] of units) if (a >= u || u === 1e-15) return `${+(s / u).toPrecision(4)} ${name}`;
  return `${s} s`;
}

function niceTicks(lo, hi, n = 5) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const step0 = span / n;
  const mag = Math.pow(10, Math.floor(Math.log10(step0)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= step0);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(v);
  return out;
}

function logTicks(lo, hi) {
  const out = [];
  for (let e = Math.floor(Math.log10(lo)); e <= Math.ceil(Math.log10(hi)); e++) {
    const v = Math.pow(10, e);
    if (v >= lo * 0.999 && v <= hi * 1.001) out.push(v);
  }
  return out;
}

export class Axes {
  constructor(canvas, opts) {
    this.c = canvas;
    this.g = canvas.getContext("2d");
    Object.assign(this, { xlog: false, ylog: false, xlabel: "", ylabel: "", xfmt: fmt }, opts);
    this.w = canvas.width - PAD.l - PAD.r;
    this.h = canvas.height - PAD.t - PAD.b;
  }
  tx(v) { return this.xlog ? Math.log10(v) : v; }
  ty(v) { return this.ylog ? Math.log10(v) : v; }
  px(x) { return PAD.l + ((this.tx(x) - this.tx(this.x0)) / (this.tx(this.x1) - this.tx(this.x0))) * this.w; }
  py(y) { return PAD.t + this.h - ((this.ty(y) - this.ty(this.y0)) / (this.ty(this.y1) - this.ty(this.y0))) * this.h; }
  // canvas x (px) -> data x
  inv(px) {
    const f = (px - PAD.l) / this.w;
    const v = this.tx(this.x0) + f * (this.tx(this.x1) - this.tx(this.x0));
    return this.xlog ? Math.pow(10, v) : v;
  }
  frac(px) { return Math.min(1, Math.max(0, (px - PAD.l) / this.w)); }

  frame(x0, x1, y0, y1) {
    Object.assign(this, { x0, x1, y0, y1 });
    const g = this.g;
    g.clearRect(0, 0, this.c.width, this.c.height);
    g.fillStyle = "#fff";
    g.fillRect(0, 0, this.c.width, this.c.height);
    g.strokeStyle = "#999";
    g.strokeRect(PAD.l, PAD.t, this.w, this.h);
    g.fillStyle = "#333";
    g.font = "11px sans-serif";
    g.textAlign = "center";
    const xt = this.xlog ? logTicks(x0, x1) : niceTicks(x0, x1);
    for (const v of xt) {
      const X = this.px(v);
      g.fillText(this.xfmt(v), X, PAD.t + this.h + 14);
      g.fillRect(X, PAD.t + this.h, 1, 4);
    }
    g.fillText(this.xlabel, PAD.l + this.w / 2, this.c.height - 2);
    g.textAlign = "right";
    const yt = this.ylog ? logTicks(y0, y1) : niceTicks(y0, y1);
    for (const v of yt) {
      const Y = this.py(v);
      g.fillText(fmt(v), PAD.l - 6, Y + 4);
      g.fillRect(PAD.l - 4, Y, 4, 1);
    }
    g.save();
    g.translate(11, PAD.t + this.h / 2);
    g.rotate(-Math.PI / 2);
    g.textAlign = "center";
    g.fillText(this.ylabel, 0, 0);
    g.restore();
  }

  clip(fn) {
    const g = this.g;
    g.save();
    g.beginPath();
    g.rect(PAD.l, PAD.t, this.w, this.h);
    g.clip();
    fn(g);
    g.restore();
  }

  line(xs, ys, color) {
    this.clip((g) => {
      g.strokeStyle = color;
      g.lineWidth = 1.5;
      g.beginPath();
      let pen = false;
      for (let i = 0; i < xs.length; i++) {
        if (!Number.isFinite(ys[i])) { pen = false; continue; }
        const X = this.px(xs[i]), Y = this.py(ys[i]);
        if (pen) g.lineTo(X, Y); else g.moveTo(X, Y);
        pen = true;
      }
      g.stroke();
    });
  }

  stems(xs, ys, color) {
    this.clip((g) => {
      g.strokeStyle = color;
      g.fillStyle = color;
      const base = this.py(this.y0);
      for (let i = 0; i < xs.length; i++) {
        const X = this.px(xs[i]), Y = this.py(ys[i]);
        g.beginPath();
        g.moveTo(X, base);
        g.lineTo(X, Y);
        g.stroke();
        g.beginPath();
        g.arc(X, Y, 3, 0, 2 * Math.PI);
        g.fill();
      }
    });
  }

  hseg(xa, xb, y, color) {
    this.clip((g) => {
      g.strokeStyle = color;
      g.lineWidth = 2;
      g.setLineDash([6, 3]);
      g.beginPath();
      g.moveTo(this.px(xa), this.py(y));
      g.lineTo(this.px(xb), this.py(y));
      g.stroke();
      g.setLineDash([]);
    });
  }

  legend(items) {
    const g = this.g;
    g.font = "11px sans-serif";
    g.textAlign = "left";
    const wmax = Math.max(0, ...items.map(([label]) => g.measureText(label).width));
    g.fillStyle = "rgba(255, 255, 255, 0.85)";
    if (items.length) g.fillRect(PAD.l + 4, PAD.t + 3, wmax + 24, items.length * 14 + 4);
    items.forEach(([label, color], i) => {
      g.fillStyle = color;
      g.fillRect(PAD.l + 8, PAD.t + 8 + i * 14, 10, 3);
      g.fillStyle = "#333";
      g.fillText(label, PAD.l + 22, PAD.t + 12 + i * 14);
    });
  }

  message(text) {
    const g = this.g;
    g.fillStyle = "#777";
    g.font = "13px sans-serif";
    g.textAlign = "center";
    g.fillText(text, PAD.l + this.w / 2, PAD.t + this.h / 2);
  }
}

export function range(vals, pad = 0.05) {
  const f = vals.filter(Number.isFinite);
  if (!f.length) return [0, 1];
  let lo = Math.min(...f), hi = Math.max(...f);
  if (hi === lo) { const d = Math.abs(hi) * 0.05 || 1; lo -= d; hi += d; }
  const d = (hi - lo) * pad;
  return [lo - d, hi + d];
}

