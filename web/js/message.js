// Status messages that don't go stale: each says when it was written (hh:mm:ss), replaces the
// one before, and an "ok" message clears itself after kOkLifetimeMs; errors stay until the
// next message (the next action or state change).

const kOkLifetimeMs = 20000;
const timers = new WeakMap();

export function showMessage(el, text, kind = "") {
  clearTimeout(timers.get(el));
  el.className = `message ${kind}`;
  if (!text) {
    el.replaceChildren();
    return;
  }
  const t = document.createElement("time");
  t.textContent = new Date().toLocaleTimeString([], { hour12: false });
  t.className = "muted";
  el.replaceChildren(t, " ", text);
  if (kind !== "error") timers.set(el, setTimeout(() => showMessage(el, ""), kOkLifetimeMs));
}
