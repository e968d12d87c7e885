// The experimenter's page: set up a participant's session, watch the services, read a
// participant's stored models, feedback and scores (through `assist ui`, docs/ui.md).
import { drawCurves, drawTrend } from "/static/charts.js";
import { Link, refusedLogin } from "/static/link.js";

const $ = (id) => document.getElementById(id);
const page = { status: null, history: null, scores: null, assigned: null, errors: [],
  study: null, enrolled: null };
window.assistPage = page;

function showError(body) {
  const text = body && body.message ? `${body.code}: ${body.message}` : String(body);
  page.errors.push(text);
  $("errors").textContent = text;
}

function cells(row, values) {
  const tr = document.createElement("tr");
  for (const value of values) {
    const td = document.createElement("td");
    td.textContent = value;
    tr.appendChild(td);
  }
  row.appendChild(tr);
}

let link = null;

function connect(password) {
  // under the secure profile the server asks for the experimenter's password first
  let welcomed = false;
  link = new Link({ role: "experimenter", ...(password ? { password } : {}) });
  link.on("welcome", () => {
    welcomed = true;
    $("login").classList.add("hidden");
    $("connection").textContent = "connected";
    refresh();
    setInterval(refresh, 3000);
  });
  link.on("error", (body) => {
    if (welcomed || !refusedLogin(link, body, password)) showError(body);
  });
  link.on("closed", () => ($("connection").textContent = "disconnected"));
}
connect();
$("log-in").onclick = () => connect($("password").value);

function showStudy(study) {
  page.study = study;
  $("study").classList.remove("hidden");
  $("study-title").textContent = study.title;
  const rows = $("study-participants").querySelector("tbody");
  rows.innerHTML = "";
  for (const p of study.participants) {
    cells(rows, [p.participant, p.number, p.kind, `${p.trials} of ${p.of}`, p.answers, p.step]);
  }
}

async function refreshStudy() {
  try {
    showStudy(await link.request({ schema: "ui.study.participants/1" }));
  } catch (error) {
    if (error.code !== "unavailable") showError(error); // no study loaded: no panel
  }
}

$("enrol").onclick = async () => {
  try {
    const study = await link.request({ schema: "ui.study.enrol/1" });
    const { participant, path } = study.enrolled;
    const url = `${location.origin}${path}`;
    $("enrolled").innerHTML = "";
    const a = document.createElement("a");
    a.href = url;
    a.textContent = `${participant}: ${url}`;
    $("enrolled").appendChild(a);
    page.enrolled = study.enrolled;
    showStudy(study);
  } catch (error) {
    showError(error);
  }
};

async function refresh() {
  refreshStudy();
  try {
    const status = await link.request({ schema: "ui.status/1" });
    page.status = status;
    const services = $("services").querySelector("tbody");
    services.innerHTML = "";
    for (const [name, info] of Object.entries(status.services)) {
      const stats = info.stats || {};
      const sessions = Array.isArray(stats.sessions) ? stats.sessions.length : "";
      const up = stats.uptime_s === undefined ? "" : `${Math.round(stats.uptime_s)} s`;
      cells(services, [name, info.instances.length, sessions, up]);
    }
    const pages = $("pages").querySelector("tbody");
    pages.innerHTML = "";
    for (const p of status.pages) cells(pages, [p.user, p.session || "(not started)"]);
  } catch (error) {
    showError(error);
  }
}

$("assign").onsubmit = async (event) => {
  event.preventDefault();
  const form = new FormData(event.target);
  const body = { schema: "ui.assign/1", user: form.get("user"), task: form.get("task"),
    seed: Number(form.get("seed")), difficulty: form.get("difficulty"),
    arbitration: form.get("arbitration"), policy: form.get("policy"),
    episodes: Number(form.get("episodes")), queries: Number(form.get("queries")),
    press: form.get("press") === "on" };
  try {
    const reply = await link.request(body);
    page.assigned = reply;
    const url = `${location.origin}/?user=${encodeURIComponent(body.user)}`;
    $("assigned").innerHTML = `Ready: the participant opens <a href="${url}" target="_blank">${url}</a>` +
      ` (${reply.pages} page${reply.pages === 1 ? "" : "s"} open now).`;
    $("errors").textContent = "";
  } catch (error) {
    showError(error);
  }
};

$("history").onsubmit = async (event) => {
  event.preventDefault();
  const user = new FormData(event.target).get("user");
  try {
    const history = await link.request({ schema: "ui.history/1", user });
    page.history = history;
    const box = $("history-view");
    box.innerHTML = "";
    const table = document.createElement("table");
    table.innerHTML = "<thead><tr><th>model</th><th>version</th><th>served</th><th>demos</th><th>when</th></tr></thead>";
    const body = document.createElement("tbody");
    for (const m of [...history.models, ...history.observer_models]) {
      cells(body, [m.kind, m.version + (m.current ? " (current)" : ""), m.params.served || "",
        m.metrics.demos ?? m.metrics.answered ?? "", m.created_at.slice(0, 19).replace("T", " ")]);
    }
    table.appendChild(body);
    box.appendChild(table);
    const note = document.createElement("p");
    note.className = "muted";
    note.textContent = `${history.feedback.length} feedback reports; when the robot knew, per episode:`;
    box.appendChild(note);
    const chart = document.createElement("canvas");
    chart.className = "chart";
    box.appendChild(chart);
    drawTrend(chart, history.feedback.map((r) => r.reference.settled_at));
  } catch (error) {
    showError(error);
  }
};

const number = (v, digits = 3) => (v === null || v === undefined ? "" : v.toFixed(digits));
const interval = (gain) => (gain === null ? "" : gain.low === null
  ? `${gain.mean >= 0 ? "+" : ""}${number(gain.mean)} (n<3)`
  : `${gain.mean >= 0 ? "+" : ""}${number(gain.mean)} [${number(gain.low)}, ${number(gain.high)}]`);

$("scores").onsubmit = async (event) => {
  event.preventDefault();
  const form = new FormData(event.target);
  const box = $("scores-view");
  box.textContent = "scoring (assist eval replays every demo)…";
  try {
    const scores = await link.request({ schema: "ui.scores/1", user: form.get("user"), kind: form.get("kind") });
    page.scores = scores;
    box.innerHTML = "";
    if (!scores.scored) {
      box.textContent = scores.reason;
      return;
    }
    const goal = scores.kind === "goal";
    const table = document.createElement("table");
    table.innerHTML = goal
      ? `<thead><tr><th>predictor</th><th>n</th><th>log P</th><th>accuracy</th><th>t_c</th><th>gain over ${scores.baseline} [95%]</th></tr></thead>`
      : `<thead><tr><th>predictor</th><th>n</th><th>log-loss</th><th>accuracy</th><th>below the ${scores.baseline} [95%]</th></tr></thead>`;
    const body = document.createElement("tbody");
    for (const r of scores.rows) {
      cells(body, goal
        ? [r.predictor, r.n, number(r.mean_log_p), number(r.accuracy), number(r.settled_at), interval(r.gain)]
        : [r.predictor, r.n, number(r.log_loss), number(r.accuracy), interval(r.gain)]);
    }
    table.appendChild(body);
    box.appendChild(table);
    const pick = scores.recommendation;
    const note = document.createElement("p");
    note.className = "muted";
    note.textContent = `recommended: ${pick.version ? "v" + pick.version : "none"} ` +
      `(current: ${pick.current ? "v" + pick.current : "none"}): ${pick.reason}`;
    box.appendChild(note);
    const chart = document.createElement("canvas");
    chart.className = "chart";
    box.appendChild(chart);
    drawCurves(chart, scores.curves, goal ? "fraction of the motion seen" : "where the motion stopped");
  } catch (error) {
    box.textContent = "";
    showError(error);
  }
};
