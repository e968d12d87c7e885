// The page's websocket to `assist ui`, in a worker of its own: inputs go out at 100 Hz from
// this thread's timer while the page's thread draws the 3D view, which in a browser that
// draws in software can hold it for tens of milliseconds a frame.
const INPUT_MS = 10;
let socket = null;
let twist = null; // {linear, angular}: the held keys' and sticks' motion, or null: hands off
let driving = false; // a session is running and its episode is not over

function send(text) {
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(text);
}

const STILL = { linear: [0, 0, 0], angular: [0, 0, 0] };

// one assist.input/1 (a put: the server answers only a refusal, as an error event)
function input(motion, stampNs, close = false, press = false) {
  const body = close
    ? `{"schema":"assist.input/1","linear":[0,0,0],"close":true,"sent_ns":${stampNs}}`
    : `{"schema":"assist.input/1","linear":${JSON.stringify(motion.linear)},` +
      `"angular":${JSON.stringify(motion.angular)},"sent_ns":${stampNs}}`;
  send(`{"schema":"ui.request/1","id":0,"body":${body}}`);
  postMessage({ op: "sent", press });
}

function nowNs() {
  return (BigInt(Math.round((performance.timeOrigin + performance.now()) * 1000)) * 1000n).toString();
}

onmessage = ({ data }) => {
  if (data.op === "open") {
    socket = new WebSocket(data.url);
    socket.onopen = () => {
      socket.send(JSON.stringify({ schema: "ui.hello/1", ...data.hello }));
      postMessage({ op: "open" });
    };
    socket.onerror = () => postMessage({ op: "error" });
    socket.onmessage = (event) => postMessage({ op: "message", data: event.data });
    socket.onclose = (event) => postMessage({ op: "closed", code: event.code, reason: event.reason });
  } else if (data.op === "send") {
    send(data.text);
  } else if (data.op === "driving") {
    driving = data.on;
  } else if (data.op === "twist") {
    // a change of what is held: the new motion goes out at once, stamped when the key went
    // down (or the stick moved), not at the next tick
    const was = twist !== null;
    twist = data.twist;
    if (driving && (twist !== null || was)) input(twist || STILL, data.stampNs || nowNs(), false, true);
  } else if (data.op === "close") {
    if (driving) input(STILL, data.stampNs || nowNs(), true, true);
  }
};

setInterval(() => {
  if (driving && twist !== null) input(twist, nowNs());
}, INPUT_MS);
