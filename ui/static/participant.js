// The participant's page: drive the arm, guess where it reaches, read the feedback.
// Every message is the wire's own (docs/protocol.md), sent through `assist ui` (docs/ui.md).
import { drawStrip, drawTrend } from "/static/charts.js";
import { epochNs, Link, refusedLogin } from "/static/link.js";
import { cssColor, objectLabel, View3D } from "/static/view3d.js";

const LINEAR_SPEED = 0.1; // m/s on an axis, as `assist drive`
const ANGULAR_SPEED = 0.6; // rad/s about an axis
const GAMEPAD_MS = 20; // the gamepad is read at 50 Hz (it has no events for its sticks)
const KEYS = { w: [0, 1], s: [0, -1], a: [1, 1], d: [1, -1], r: [2, 1], f: [2, -1],
  u: [3, 1], o: [3, -1], i: [4, 1], k: [4, -1], j: [5, 1], l: [5, -1] };
const DEADZONE = 0.15;
const DEFAULT_TASK = { task: "drive", seed: 0, difficulty: "easy", arbitration: "timid",
  policy: "straight", episodes: 5, queries: 20, press: false };

const $ = (id) => document.getElementById(id);
const user = new URLSearchParams(location.search).get("user");
// what tests and `assist bench ui` read: nothing here is needed by the page itself
const page = { states: 0, state: null, belief: null, errors: [], feedback: 0, demos: 0,
  session: null, scene: null, guesses: 0, inputs: 0, presses: [], study: null };
window.assistPage = page;

const view = new View3D($("view"));
page.view = view;
page.send = (json) => link.send(json); // a wire message as a forger (or a test) would send it
let link = null;
let task = { ...DEFAULT_TASK };
let goals = [];
let episodesDone = 0;
let over = false;
const trend = [];

function showError(body) {
  const text = body && body.message ? `${body.code}: ${body.message}` : String(body);
  page.errors.push(text);
  $("errors").textContent = text;
}

function describe(t) {
  return t.task === "guess"
    ? `Watch the robot move and say which object it is reaching for (${t.queries} motions${t.press ? "; stop each one as soon as you know" : ""}).`
    : `Steer the gripper to an object and close it, ${t.episodes} times. The robot predicts your goal and helps.`;
}

function setTask(t) {
  task = { ...DEFAULT_TASK, ...(t || {}) };
  $("task-text").textContent = describe(task);
  $("start").disabled = false;
}

// --- drive ---------------------------------------------------------------------------------

const held = new Set();
let padMotion = null; // the gamepad's last motion, as JSON, to post changes only

function motion() {
  // the held keys' and the gamepad's motion, or null when nothing moves
  const out = [0, 0, 0, 0, 0, 0];
  for (const key of held) {
    const [axis, sign] = KEYS[key];
    out[axis] += sign;
  }
  for (const pad of navigator.getGamepads ? navigator.getGamepads() : []) {
    if (!pad) continue;
    const stick = (i) => (Math.abs(pad.axes[i] || 0) > DEADZONE ? pad.axes[i] : 0);
    out[0] -= stick(1); // left stick up: forward
    out[1] -= stick(0); // left stick left: left
    out[5] -= stick(2); // right stick: turn
    out[4] -= stick(3);
    out[2] += (pad.buttons[7]?.value || 0) - (pad.buttons[6]?.value || 0); // triggers: up, down
  }
  if (!out.some((v) => v)) return null;
  return { linear: out.slice(0, 3).map((v) => v * LINEAR_SPEED),
    angular: out.slice(3).map((v) => v * ANGULAR_SPEED) };
}

function heldChanged(stampNs) {
  link.twist(motion(), stampNs);
}

function pollGamepad() {
  const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter(Boolean) : [];
  if (!pads.length) return;
  if (pads.some((pad) => pad.buttons[0]?.pressed)) grasp();
  const now = JSON.stringify(motion());
  if (now !== padMotion) {
    padMotion = now;
    heldChanged(epochNs());
  }
}

function setDriving(on) {
  over = !on;
  link.driving(on && page.session !== null);
}

function grasp(stampNs = epochNs()) {
  if (!page.session || over) return;
  link.close(stampNs);
}

async function nextEpisode() {
  if (!page.session || page.study) return; // a study's trials start from its own panel
  if (episodesDone >= task.episodes) return finishDrive();
  try {
    const reply = await link.request({ schema: "assist.episode.start/1" });
    setDriving(true);
    $("episode").textContent = `episode ${reply.episode + 1} of ${task.episodes}`;
    view.setJoints(reply.state.joints, reply.state.aperture);
  } catch (error) {
    showError(error);
  }
}

async function finishDrive() {
  try {
    await link.request({ schema: "assist.session.end/1" });
  } catch (error) {
    showError(error);
  }
  page.session = null;
  setDriving(false);
  $("episode").textContent = "done: thank you";
  $("start").disabled = false;
}

// The belief as it comes (100 a second while driving), drawn at most BELIEF_MS apart and
// only what changed: a person reads no faster, and every change of the page's text is a
// frame the browser draws again (on the CPU, where it has no GPU).
const BELIEF_MS = 100;
let beliefDrawn = 0;
let beliefQueued = false;

function showBelief(belief) {
  if (belief.status === "over") return; // the episode's last word: the demo event says how it ended
  page.belief = belief;
  if (!beliefQueued) {
    beliefQueued = true;
    requestAnimationFrame(drawBelief);
  }
}

function setText(element, text) {
  if (element.textContent !== text) element.textContent = text;
}

function drawBelief(now) {
  if (now - beliefDrawn < BELIEF_MS) return void requestAnimationFrame(drawBelief);
  beliefQueued = false;
  beliefDrawn = now;
  const belief = page.belief;
  setText($("alpha"), `${Math.round(100 * belief.alpha)}%`);
  const mode = $("belief-mode").value;
  setText($("belief"), mode === "sparse"
    ? `→ ${objectLabel(belief.predicted)}  (${Math.round(100 * belief.confidence)}% sure)` : "");
  const bars = $("bars");
  if (mode !== "bars") {
    if (bars.childElementCount) bars.replaceChildren();
    return;
  }
  if (bars.childElementCount !== belief.posterior.length) {
    bars.replaceChildren(...belief.posterior.map((_, i) => {
      const row = document.createElement("div");
      row.className = "bar";
      row.innerHTML = `<b>${objectLabel(i)}</b><div class="fill" style="background:` +
        `${cssColor(goals[i].box.color)}"></div><span></span>`;
      return row;
    }));
  }
  belief.posterior.forEach((p, i) => {
    const percent = `${(100 * p).toFixed(0)}%`;
    const row = bars.children[i];
    if (row.lastChild.textContent === percent) return;
    row.children[1].style.width = percent;
    row.lastChild.textContent = percent;
  });
}

function showFeedback(report) {
  page.feedback += 1;
  $("feedback").classList.remove("hidden");
  const settled = report.live.settled_at;
  const settledS = settled < 1 ? settled * report.duration_s : null;
  drawStrip($("strip"), report.strip, settledS, report.duration_s);
  $("tip").textContent = report.tip;
  trend.push(report.reference.settled_at);
  drawTrend($("trend"), trend);
}

async function startDrive() {
  const body = { schema: "assist.session.start/1", seed: task.seed, difficulty: task.difficulty,
    arbitration: task.arbitration, policy: task.policy };
  const started = await link.request(body);
  page.session = started.session;
  page.scene = started.scene;
  trend.splice(0, trend.length, ...started.trend);
  goals = started.scene.objects;
  $("bars").replaceChildren(); // drawn anew in the new scene's colours
  episodesDone = 0;
  setDriving(true);
  view.setCamera(started.camera);
  view.setScene(started.scene);
  view.setJoints(started.state.joints, started.state.aperture);
  $("drive").classList.remove("hidden");
  $("episode").textContent = `episode 1 of ${task.episodes}`;
}

// --- a study (docs/study.md): consent, trials, questionnaires, each step the server's --------

function studyStep(status) {
  page.study = status;
  $("task").classList.add("hidden");
  $("study").classList.remove("hidden");
  $("study-title").textContent = status.title;
  const go = $("study-go");
  const form = $("study-questions");
  form.replaceChildren();
  go.classList.add("hidden");
  const step = $("study-step");
  if (status.step === "consent") {
    step.innerHTML = "";
    const text = document.createElement("p");
    text.className = "consent";
    text.textContent = status.consent;
    step.appendChild(text);
    go.textContent = "I agree";
    go.onclick = () => studyRequest({ schema: "ui.study.consent/1" });
    go.classList.remove("hidden");
  } else if (status.step === "trial") {
    step.textContent = `Trial ${status.place + 1} of ${status.total}` +
      (status.practice ? " (practice)" : "") + ".";
    go.textContent = "Start the trial";
    go.onclick = startTrial;
    go.classList.remove("hidden");
  } else if (status.step === "running") {
    step.textContent = `Trial ${status.place + 1} of ${status.total} is running.`;
  } else if (status.step === "questionnaire") {
    step.textContent = "A few questions about the block you have just done" +
      (status.break_s ? `, then a break of ${Math.round(status.break_s)} s.` : ".");
    for (const question of status.questions) form.appendChild(questionForm(question));
  } else {
    step.textContent = "The study is over: thank you.";
    $("drive").classList.add("hidden");
  }
}

function questionForm(question) {
  const box = document.createElement("fieldset");
  box.dataset.instrument = question.instrument;
  const title = document.createElement("legend");
  title.textContent = { preference: "Your preference", tlx: "Workload", trust: "Trust",
    free_text: "Comments" }[question.instrument] || question.instrument;
  box.appendChild(title);
  const read = {};
  for (const item of question.items) {
    const label = document.createElement("label");
    label.className = "item";
    label.textContent = item.label + " ";
    let input;
    if (item.kind === "choice") {
      input = document.createElement("select");
      for (const option of item.options) input.add(new Option(option, option));
      read[item.name] = () => input.value;
    } else if (item.kind === "scale") {
      input = document.createElement("input");
      Object.assign(input, { type: "range", min: item.low, max: item.high, step: item.step,
        value: item.low + Math.round((item.high - item.low) / item.step / 2) * item.step });
      const shown = document.createElement("output");
      shown.textContent = input.value;
      input.oninput = () => { shown.textContent = input.value; };
      label.append(input, shown);
      read[item.name] = () => Number(input.value);
      input.name = item.name;
      box.appendChild(label);
      continue;
    } else {
      input = document.createElement("textarea");
      input.maxLength = item.max;
      read[item.name] = () => input.value;
    }
    input.name = item.name;
    label.appendChild(input);
    box.appendChild(label);
  }
  const send = document.createElement("button");
  send.type = "button";
  send.className = "primary";
  send.textContent = "Send";
  send.onclick = () => {
    const answer = Object.fromEntries(Object.entries(read).map(([name, get]) => [name, get()]));
    studyRequest({ schema: "ui.study.answer/1", instrument: question.instrument, answer });
  };
  box.appendChild(send);
  return box;
}

async function studyRequest(body) {
  try {
    studyStep(await link.request(body));
  } catch (error) {
    showError(error);
  }
}

async function startTrial() {
  $("study-go").classList.add("hidden");
  let started;
  try {
    started = await link.request({ schema: "ui.study.next/1" });
  } catch (error) {
    showError(error);
    $("study-go").classList.remove("hidden");
    return;
  }
  const trial = started.trial;
  page.trial = trial;
  if (trial.task !== "teleop") return watchTrial(started);
  page.session = started.session;
  page.scene = started.scene;
  goals = started.scene.objects;
  $("bars").replaceChildren();
  $("next").classList.add("hidden");
  $("belief-mode").value = trial.belief;
  $("belief-mode").disabled = true;
  $("feedback").classList.add("hidden");
  view.setCamera(started.camera);
  view.setScene(started.scene);
  view.setJoints(started.state.joints, started.state.aperture);
  $("drive").classList.remove("hidden");
  $("episode").textContent = `trial ${trial.place + 1} of ${trial.total}`;
  const target = $("target");
  if (trial.target === null) {
    target.textContent = "Reach for the object you choose, and close the gripper on it.";
  } else {
    target.textContent = `Reach for object ${objectLabel(trial.target)} and close the gripper on it.`;
    target.style.color = cssColor(goals[trial.target].box.color);
  }
  $("study-step").textContent = `Trial ${trial.place + 1} of ${trial.total} is running.`;
  setDriving(true);
}

function watchTrial(started) {
  // a guess or probe trial: the motions play here; each answer goes to the study's server
  const trial = started.trial;
  page.scene = started.scene;
  view.setCamera(started.camera);
  view.setScene(started.scene);
  $("drive").classList.add("hidden");
  $("guess").classList.remove("hidden");
  $("guess-status").textContent = trial.task === "probe"
    ? "Press \"Stop, I know\" as soon as you know where the robot is reaching."
    : `${started.queries} short motions: say where each one is heading.`;
  $("study-step").textContent = `Trial ${trial.place + 1} of ${trial.total} is running.`;
  goalButtons(started.scene);
  play(started.snippet);
}

// --- guess ---------------------------------------------------------------------------------

let snippet = null;
let shown = 0; // s of the snippet shown (where a press stopped it)
let playing = false;
let playBegin = 0; // performance.now() when the snippet began

function goalButtons(scene) {
  const row = $("goal-buttons");
  row.innerHTML = "";
  scene.objects.forEach((object, index) => {
    const button = document.createElement("button");
    button.className = "goal";
    button.textContent = objectLabel(index);
    button.style.borderColor = cssColor(object.box.color);
    button.disabled = true;
    button.onclick = () => answer({ goal: index });
    row.appendChild(button);
  });
}

function enableAnswers(on) {
  for (const button of $("goal-buttons").children) button.disabled = !on;
  $("not-sure").disabled = !on;
}

function play(next) {
  snippet = next;
  shown = snippet.stop_s;
  playing = true;
  enableAnswers(false);
  $("stop-know").classList.toggle("hidden", !snippet.press);
  $("query").textContent = `motion ${page.guesses + 1}`;
  playBegin = performance.now();
  const step = () => {
    if (!playing) return;
    const t = (performance.now() - playBegin) / 1000;
    let i = 0;
    while (i + 1 < snippet.times.length && snippet.times[i + 1] <= t) i += 1;
    view.setJoints(snippet.joints[i], snippet.aperture[i]);
    if (t >= snippet.stop_s) return stopPlaying(snippet.stop_s);
    requestAnimationFrame(step);
  };
  requestAnimationFrame(step);
}

function stopPlaying(at) {
  playing = false;
  shown = Math.min(at, snippet.stop_s);
  $("stop-know").classList.add("hidden");
  enableAnswers(true);
}

async function answer(choice) {
  enableAnswers(false);
  const body = { schema: "assist.guess/1", query: snippet.query, ...choice };
  if (snippet.press) body.pressed_at = shown;
  try {
    const reply = await link.request(body);
    page.guesses += 1;
    $("guess-status").textContent = `${reply.answered} answered`;
    if (reply.done) {
      $("guess-status").textContent = "done: thank you";
      if (!page.study) $("start").disabled = false; // a study's next step comes as its event
    } else {
      play(reply.snippet);
    }
  } catch (error) {
    showError(error);
    enableAnswers(true);
  }
}

async function startGuessing() {
  $("guess-status").textContent = "preparing the motions (this can take half a minute)…";
  const started = await link.request({ schema: "assist.guessing.start/1", seed: task.seed,
    queries: task.queries, press: task.press });
  $("guess").classList.remove("hidden");
  $("guess-status").textContent = "";
  page.scene = started.scene;
  view.setCamera(started.camera);
  view.setScene(started.scene);
  goalButtons(started.scene);
  play(started.snippet);
}

// --- the page ------------------------------------------------------------------------------

function connect(password) {
  // under the secure profile the server asks for the user's password first (docs/security.md)
  $("who").textContent = user;
  let welcomed = false;
  link = new Link({ role: "participant", user, ...(password ? { password } : {}) });
  link.on("welcome", (welcome) => {
    welcomed = true;
    $("login").classList.add("hidden");
    $("connection").textContent = "connected";
    if (welcome.study) studyStep(welcome.study);
    else setTask(welcome.assignment);
  });
  link.on("study", (status) => {
    page.session = null;
    playing = false;
    $("guess").classList.add("hidden");
    setDriving(false);
    $("target").textContent = "";
    studyStep(status);
  });
  link.on("assignment", setTask);
  link.on("state", (state) => {
    page.states += 1;
    page.state = state;
    if (!playing) view.setJoints(state.joints, state.aperture);
  });
  link.on("belief", showBelief);
  link.on("error", (body) => {
    if (welcomed || !refusedLogin(link, body, password)) showError(body);
  });
  link.on("feedback", showFeedback);
  link.on("demo", (demo) => {
    page.demos += 1;
    setDriving(false);
    episodesDone += 1;
    const reached = demo.at_goal === null ? "no object" : `object ${objectLabel(demo.at_goal)}`;
    $("episode").textContent = page.study
      ? `trial over (${reached})`
      : `episode over (${reached}): press n for the next`;
  });
  link.on("sent", (press) => {
    if (press) page.presses.push(page.inputs); // the input a key's press or release made
    page.inputs += 1;
  });
  link.on("closed", (closed) => {
    $("connection").textContent = `disconnected${closed.reason ? ": " + closed.reason : ""}`;
  });
  link.opened.catch(showError);
}

$("start").onclick = async () => {
  $("start").disabled = true;
  $("errors").textContent = "";
  try {
    await (task.task === "guess" ? startGuessing() : startDrive());
  } catch (error) {
    showError(error);
    $("start").disabled = false;
  }
};
$("log-in").onclick = () => connect($("password").value);
$("next").onclick = nextEpisode;
$("grasp").onclick = () => grasp();
$("stop-know").onclick = () => stopPlaying((performance.now() - playBegin) / 1000);
$("not-sure").onclick = () => answer({ not_sure: true });
$("belief-mode").onchange = () => page.belief && showBelief(page.belief);

window.addEventListener("keydown", (event) => {
  if (event.target.tagName === "INPUT" || event.repeat) return;
  const key = event.key.toLowerCase();
  if (key in KEYS) {
    held.add(key);
    heldChanged(epochNs(event.timeStamp)); // stamped when the key went down
    event.preventDefault();
  } else if (key === " ") {
    grasp(epochNs(event.timeStamp));
    event.preventDefault();
  } else if (key === "n") {
    nextEpisode();
  }
});
window.addEventListener("keyup", (event) => {
  const key = event.key.toLowerCase();
  if (held.delete(key)) heldChanged(epochNs(event.timeStamp));
});
window.addEventListener("blur", () => {
  held.clear();
  heldChanged(epochNs());
});
setInterval(pollGamepad, GAMEPAD_MS);

if (user) {
  connect();
} else {
  $("task-text").innerHTML = "Open this page with your name: <code>?user=NAME</code>";
}
