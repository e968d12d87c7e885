// Small canvas charts: the feedback's P(true goal) strip and trend over episodes, and the
// experimenter's accuracy curves.
function setup(canvas) {
  const ratio = window.devicePixelRatio || 1;
  const width = canvas.clientWidth || 300;
  const height = canvas.clientHeight || 140;
  canvas.width = width * ratio;
  canvas.height = height * ratio;
  const g = canvas.getContext("2d");
  g.scale(ratio, ratio);
  g.clearRect(0, 0, width, height);
  g.font = "11px system-ui, sans-serif";
  return { g, width, height, left: 34, right: width - 8, top: 8, bottom: height - 20 };
}

function axes(c, xLabel, yTicks) {
  const { g, left, right, top, bottom } = c;
  g.strokeStyle = "#c5ccd6";
  g.fillStyle = "#5b6575";
  g.beginPath();
  g.moveTo(left, top);
  g.lineTo(left, bottom);
  g.lineTo(right, bottom);
  g.stroke();
  for (const [value, text] of yTicks) {
    const y = bottom - value * (bottom - top);
    g.fillText(text, 4, y + 4);
  }
  g.fillText(xLabel, right - g.measureText(xLabel).width, bottom + 15);
}

// strip: {times, p_true}; settledS: when the robot knew for good (null: never)
export function drawStrip(canvas, strip, settledS, duration) {
  const c = setup(canvas);
  const { g, left, right, top, bottom } = c;
  axes(c, `${duration.toFixed(1)} s`, [[0, "0"], [0.5, "0.5"], [1, "1"]]);
  const x = (t) => left + (t / Math.max(duration, 1e-6)) * (right - left);
  const y = (p) => bottom - p * (bottom - top);
  g.strokeStyle = "#2f6fdf";
  g.lineWidth = 2;
  g.beginPath();
  strip.times.forEach((t, i) => (i ? g.lineTo(x(t), y(strip.p_true[i])) : g.moveTo(x(t), y(strip.p_true[i]))));
  g.stroke();
  if (settledS !== null) {
    g.strokeStyle = "#27ae60";
    g.setLineDash([4, 3]);
    g.beginPath();
    g.moveTo(x(settledS), top);
    g.lineTo(x(settledS), bottom);
    g.stroke();
    g.setLineDash([]);
    g.fillStyle = "#27ae60";
    g.fillText(`knew at ${settledS.toFixed(1)} s`, Math.min(x(settledS) + 4, right - 80), top + 10);
  }
}

// values: one per episode, in [0, 1] (the fraction of the motion until the robot knew)
export function drawTrend(canvas, values) {
  const c = setup(canvas);
  const { g, left, right, top, bottom } = c;
  axes(c, `episode ${values.length}`, [[0, "0%"], [0.5, "50%"], [1, "100%"]]);
  const n = values.length;
  const x = (i) => left + (n > 1 ? i / (n - 1) : 0.5) * (right - left);
  const y = (v) => bottom - v * (bottom - top);
  g.strokeStyle = "#8e44ad";
  g.fillStyle = "#8e44ad";
  g.lineWidth = 2;
  g.beginPath();
  values.forEach((v, i) => (i ? g.lineTo(x(i), y(v)) : g.moveTo(x(i), y(v))));
  g.stroke();
  values.forEach((v, i) => {
    g.beginPath();
    g.arc(x(i), y(v), 3, 0, 2 * Math.PI);
    g.fill();
  });
}

const PALETTE = ["#2f6fdf", "#e67e22", "#27ae60", "#8e44ad", "#c0392b", "#16a085", "#7f8c8d", "#d35400"];

// curves: {name: [accuracy per tenth of the motion seen, or null]}, one line and key each
export function drawCurves(canvas, curves, xLabel) {
  const c = setup(canvas);
  const { g, left, right, top, bottom } = c;
  axes(c, xLabel, [[0, "0"], [0.5, "0.5"], [1, "1"]]);
  Object.entries(curves).forEach(([name, values], k) => {
    const color = PALETTE[k % PALETTE.length];
    const x = (i) => left + ((i + 0.5) / values.length) * (right - left);
    const y = (v) => bottom - v * (bottom - top);
    g.strokeStyle = color;
    g.lineWidth = 2;
    g.beginPath();
    let drawing = false;
    values.forEach((v, i) => {
      if (v === null) return void (drawing = false);
      drawing ? g.lineTo(x(i), y(v)) : g.moveTo(x(i), y(v));
      drawing = true;
    });
    g.stroke();
    g.fillStyle = color;
    g.fillText(name, right - 70, top + 12 + 12 * k);
  });
}
