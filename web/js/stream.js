// WebSocket client of /ws: reconnects by itself with exponential back-off (0.5 s to 10 s) and
// reports its state ("connecting", "open", "reconnecting") to onState.

export class Stream {
  constructor({ onMessage, onState, subscribe }) {
    this.onMessage = onMessage;
    this.onState = onState;
    this.subscribe = subscribe;  // {rate_hz, every} sent on every (re)connect
    this.delay = 500;
    this.connect();
  }

  connect() {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`;
    this.onState(this.everOpen ? "reconnecting" : "connecting");
    const ws = new WebSocket(url);
    this.ws = ws;
    ws.onopen = () => {
      this.everOpen = true;
      this.delay = 500;
      this.onState("open");
      ws.send(JSON.stringify({ type: "subscribe", ...this.subscribe }));
    };
    ws.onmessage = (ev) => this.onMessage(JSON.parse(ev.data));
    ws.onclose = () => {
      this.onState("reconnecting");
      setTimeout(() => this.connect(), this.delay);
      this.delay = Math.min(10000, this.delay * 2);
    };
    ws.onerror = () => ws.close();
  }
}
