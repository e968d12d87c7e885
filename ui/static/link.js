// The page's link to `assist ui` (docs/ui.md): a hello, then requests that carry one wire
// message each (docs/protocol.md) and are answered by id, and the session's events. The
// socket lives in a worker (link-worker.js), which also sends the inputs at 100 Hz.
export class Link {
  constructor(hello) {
    this.handlers = {};
    this.waiting = new Map();
    this.count = 1; // 0 is the inputs' id: they get no reply
    this.worker = new Worker("/static/link-worker.js");
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    this.opened = new Promise((resolve, reject) => {
      this.worker.onmessage = ({ data }) => {
        if (data.op === "message") this._message(JSON.parse(data.data));
        else if (data.op === "open") resolve();
        else if (data.op === "error") reject(new Error("the server cannot be reached"));
        else if (data.op === "closed") this._emit("closed", data);
        else if (data.op === "sent") this._emit("sent", data.press);
      };
    });
    this.worker.postMessage({ op: "open", url: `${scheme}://${location.host}/ws`, hello });
  }

  on(topic, handler) {
    (this.handlers[topic] ||= []).push(handler);
  }

  _emit(topic, body) {
    for (const handler of this.handlers[topic] || []) handler(body);
  }

  _message(message) {
    if (message.schema === "ui.reply/1") {
      const waiter = this.waiting.get(message.id);
      if (waiter) {
        this.waiting.delete(message.id);
        message.ok ? waiter.resolve(message.body) : waiter.reject(message.body);
      }
    } else if (message.schema === "ui.event/1") {
      this._emit(message.topic, message.body);
    }
  }

  // a request the server answers (a query): resolves with the reply, rejects with the error
  request(body) {
    const id = this.count++;
    return new Promise((resolve, reject) => {
      this.waiting.set(id, { resolve, reject });
      this.worker.postMessage({ op: "send", text: JSON.stringify({ schema: "ui.request/1", id, body }) });
    });
  }

  // a wire message as JSON text, sent as it is (a put: a refusal comes back as an error event)
  send(json) {
    this.worker.postMessage({ op: "send", text: `{"schema":"ui.request/1","id":0,"body":${json}}` });
  }

  // whether inputs go out: a session is running and its episode is not over
  driving(on) {
    this.worker.postMessage({ op: "driving", on });
  }

  // what is held now ({linear, angular}, or null: nothing), stamped when it changed
  twist(motion, stampNs) {
    this.worker.postMessage({ op: "twist", twist: motion, stampNs });
  }

  close(stampNs) {
    this.worker.postMessage({ op: "close", stampNs });
  }

  // the link gone: its worker and socket (a login refused, tried again on a new link)
  end() {
    this.worker.terminate();
  }
}

// under the secure profile (docs/security.md): a hello refused for its login shows the page's
// login form (#login) and ends the link, to be opened again with the password typed; true if
// that was the refusal
export function refusedLogin(link, body, password) {
  if (!body || body.code !== "unknown_user") return false;
  document.getElementById("login").classList.remove("hidden");
  document.getElementById("connection").textContent = password ? "wrong password" : "log in";
  link.end();
  return true;
}

// an event's time (performance.now()'s clock, ms) in ns since the Unix epoch, as digits (past
// 2^53: no JavaScript number holds it)
export function epochNs(ms = performance.now()) {
  return (BigInt(Math.round((performance.timeOrigin + ms) * 1000)) * 1000n).toString();
}
