// The page's websocket to `assist ui` (docs/ui.md): a hello, then requests that carry one
// wire message each (docs/protocol.md) and are answered by id, and the session's events.
export class Link {
  constructor(hello) {
    this.handlers = {};
    this.waiting = new Map();
    this.count = 0;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    this.socket = new WebSocket(`${scheme}://${location.host}/ws`);
    this.opened = new Promise((resolve, reject) => {
      this.socket.onopen = () => {
        this.socket.send(JSON.stringify({ schema: "ui.hello/1", ...hello }));
        resolve();
      };
      this.socket.onerror = () => reject(new Error("the server cannot be reached"));
    });
    this.socket.onmessage = (event) => this._message(JSON.parse(event.data));
    this.socket.onclose = (event) => this._emit("closed", { code: event.code, reason: event.reason });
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
      this.socket.send(JSON.stringify({ schema: "ui.request/1", id, body }));
    });
  }

  // a put (an input): no reply; a refusal comes back as an error event. `json` is the body as
  // JSON text already, so a stamp of 19 digits keeps its precision
  send(json) {
    if (this.socket.readyState === WebSocket.OPEN) {
      this.socket.send(`{"schema":"ui.request/1","id":${this.count++},"body":${json}}`);
    }
  }
}

// now, in ns since the Unix epoch, as digits (past 2^53: no JavaScript number holds it)
export function nowNs() {
  const us = BigInt(Math.round((performance.timeOrigin + performance.now()) * 1000));
  return (us * 1000n).toString();
}
