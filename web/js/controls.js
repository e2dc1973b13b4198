// The settings form: every setting PATCH /api/rig accepts, built from GET /api/rig (so it always
// matches the server), each marked "live" or "next run" as the server says. Apply sends only
// what changed; a 422 problem's field (e.g. "trajectory.move_time_s") is shown at that input.

import { api, ApiError } from "./api.js";

// Controller and estimator kinds come from the server's registry (GET /api/rig's "kinds", the
// same as GET /api/kinds): no list of them lives in the web code.
const ENUMS = { "trajectory.shape": ["point_to_point", "sine", "coordinated"] };
const LABELS = {};
export function useKinds(kinds) {
  ENUMS.controller = kinds.controllers.map((c) => c.name);
  ENUMS.estimator = kinds.estimators.filter((e) => e.selectable).map((e) => e.name);
  for (const k of [...kinds.controllers, ...kinds.estimators]) LABELS[k.name] = k.label;
}
export const kindLabel = (name) => LABELS[name] || name;

// Groups shown, in order: [title, setting paths]. Everything else of the settings is under "more".
const GROUPS = [
  ["Rig", ["target_realtime_factor", "payload_kg", "estimator"]],
  ["Plant faults", ["faults"]],
  ["Controller", ["controller", "duration_s"]],
  ["Trajectory", ["trajectory"]],
  ["DIARC gains", ["gains"]],
  ["Estimation", ["estimation"]],
  ["Baseline PID gains", ["baseline_gains"]],
];

export class SettingsForm {
  constructor(root, { onApplied }) {
    this.root = root;
    this.fieldsEl = root.querySelector("#settings-fields");
    this.msg = root.querySelector("#apply-message");
    this.onApplied = onApplied;
    this.inputs = new Map();  // path -> {get(), set(v), el (the .field)}
    root.addEventListener("submit", (e) => { e.preventDefault(); this.apply(); });
    root.querySelector("#btn-revert").addEventListener("click", () => this.load());
    root.addEventListener("input", (e) => this.markChanged(e.target.closest(".field")));
  }

  async load() {
    const rig = await api("GET", "/api/rig");
    useKinds(rig.kinds);
    this.settings = rig.settings;
    this.live = new Set(rig.live_settings);
    this.render();
    this.message("", "");
    return rig;
  }

  when(path) {
    return this.live.has(path.split(".")[0]) ? "live" : "next run";
  }

  render() {
    this.fieldsEl.replaceChildren();
    this.inputs.clear();
    const listed = new Set(GROUPS.flatMap(([, ps]) => ps));
    const rest = Object.keys(this.settings).filter((k) => !listed.has(k) && this.settings[k] !== null &&
      !(typeof this.settings[k] === "object" && !Object.keys(this.settings[k]).length));
    for (const [title, paths] of [...GROUPS, ["More", rest]]) {
      const fs = document.createElement("fieldset");
      const when = [...new Set(paths.map((p) => this.when(p)))].join(" / ");
      fs.innerHTML = `<legend>${title}<span class="when">${when}</span></legend>`;
      for (const p of paths) this.addValue(fs, p, get(this.settings, p));
      if (title === "Controller" || title === "Rig" || title === "Plant faults") this.fieldsEl.append(fs);
      else {
        const d = document.createElement("details");
        d.className = "group";
        d.innerHTML = `<summary>${title} <span class="muted">(${when})</span></summary>`;
        d.append(fs);
        this.fieldsEl.append(d);
      }
    }
  }

  // A value of the settings: objects recurse; numbers, strings, booleans and arrays of numbers
  // become inputs named by their path.
  addValue(parent, path, v) {
    if (v !== null && typeof v === "object" && !Array.isArray(v)) {
      for (const [k, x] of Object.entries(v)) this.addValue(parent, `${path}.${k}`, x);
      return;
    }
    if (Array.isArray(v) && v.length && typeof v[0] === "object") {  // trajectory.joints
      v.forEach((x, i) => this.addValue(parent, `${path}[${i}]`, x));
      return;
    }
    const field = document.createElement("div");
    field.className = "field";
    field.dataset.field = path;
    const id = "f-" + path.replace(/[^a-z0-9]+/gi, "-");
    const label = document.createElement("label");
    label.htmlFor = id;
    label.textContent = path.replace(/^(trajectory|gains|faults|estimation|baseline_gains)\./, "");
    label.title = `${path} (${this.when(path)})`;
    const box = document.createElement("div");
    box.className = "inputs";
    let getv, setv;
    if (typeof v === "boolean") {
      const i = input("checkbox", id);
      box.append(i);
      getv = () => i.checked; setv = (x) => { i.checked = x; };
    } else if (ENUMS[path]) {
      const s = document.createElement("select");
      s.id = id;
      s.name = path;
      for (const o of ENUMS[path]) s.add(new Option(LABELS[o] || o, o));
      box.append(s);
      getv = () => s.value; setv = (x) => { s.value = x; };
    } else if (Array.isArray(v)) {
      const ins = v.map((_, k) => input("number", k ? `${id}-${k}` : id, `${path}[${k}]`));
      box.append(...ins);
      getv = () => ins.map((i) => num(i.value)); setv = (x) => ins.forEach((i, k) => { i.value = x[k]; });
    } else if (typeof v === "number") {
      const i = input("number", id, path);
      box.append(i);
      getv = () => num(i.value); setv = (x) => { i.value = x; };
    } else {
      const i = input("text", id, path);
      box.append(i);
      getv = () => i.value; setv = (x) => { i.value = x ?? ""; };
    }
    setv(v);
    field.append(label, box);
    parent.append(field);
    this.inputs.set(path, { get: getv, set: setv, el: field, initial: JSON.stringify(v) });
  }

  markChanged(field) {
    if (!field) return;
    const f = this.inputs.get(field.dataset.field);
    field.classList.toggle("changed", JSON.stringify(f.get()) !== f.initial);
  }

  // The changed settings as a nested patch; arrays of objects (joints) are sent whole.
  patch() {
    const out = {};
    for (const [path, f] of this.inputs) {
      if (JSON.stringify(f.get()) === f.initial) continue;
      const m = path.match(/^(.*?)\[(\d+)\]\.(.*)$/);
      if (m) {  // trajectory.joints[i].key: the whole array
        const arr = get(out, m[1]) || structuredClone(get(this.settings, m[1]));
        arr[+m[2]][m[3]] = f.get();
        set(out, m[1], arr);
      } else {
        set(out, path, f.get());
      }
    }
    return out;
  }

  async apply() {
    this.clearErrors();
    const body = this.patch();
    if (!Object.keys(body).length) return this.message("nothing changed", "");
    try {
      const r = await api("PATCH", "/api/rig", body);
      const live = Object.keys(r.applied_live), later = Object.keys(r.applies_at_next_run);
      await this.load();
      this.message([live.length ? `applied live: ${live.join(", ")}` : "", later.length ? `at the next run: ${later.join(", ")}` : ""]
        .filter(Boolean).join("; "), "ok");
      this.onApplied?.(r);
    } catch (e) {
      if (e instanceof ApiError && e.status === 401) throw e;  // the caller asks for the token
      this.showError(e);
    }
  }

  clearErrors() {
    for (const el of this.root.querySelectorAll(".field.invalid")) el.classList.remove("invalid");
    for (const el of this.root.querySelectorAll(".field-error")) el.remove();
  }

  // At the input of the problem's field, or the closest enclosing one ("trajectory.joints" for
  // an error about the array).
  showError(e) {
    if (!(e instanceof ApiError) || !e.field) return this.message(e.message, "error");
    let target = null;
    for (const [path, f] of this.inputs) {
      const norm = path.replace(/\[\d+\]/g, "");
      if (path === e.field || norm === e.field || path.startsWith(e.field + ".") || path.startsWith(e.field + "[")) {
        target = f.el;
        break;
      }
    }
    this.message(e.message, "error");
    if (!target) return;
    target.classList.add("invalid");
    const span = document.createElement("span");
    span.className = "field-error";
    span.textContent = e.message.replace(/^PATCH \/api\/rig: /, "");
    target.append(span);
    target.closest("details")?.setAttribute("open", "");
    target.scrollIntoView({ block: "nearest" });
  }

  message(text, kind) {
    this.msg.textContent = text;
    this.msg.className = `message ${kind}`;
  }
}

function input(type, id, name) {
  const i = document.createElement("input");
  i.type = type;
  i.id = id;
  if (name) i.name = name;
  if (type === "number") i.step = "any";
  return i;
}
const num = (s) => (s === "" ? null : Number(s));
function get(o, path) {
  return path.split(".").reduce((x, k) => (x == null ? undefined : x[k]), o);
}
function set(o, path, v) {
  const ks = path.split(".");
  let x = o;
  for (const k of ks.slice(0, -1)) x = x[k] ??= {};
  x[ks.at(-1)] = v;
}
