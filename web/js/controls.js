// The settings form: every setting PATCH /api/rig accepts, built from GET /api/rig (so it always
// matches the server): each field labelled from the server's settings schema (human label, the
// paper's symbol, unit, the one effective allowed range, live or next run). Numbers are parsed
// strictly: a value that is not a whole number literal is refused at its field, never changed.
// Apply sends only what changed; every field error of a 422 (its `errors` list) is shown at its
// input. The form follows the server: it reloads after a reconnect and when the settings change
// elsewhere while nothing is being edited.

import { api, ApiError } from "./api.js";
import { showMessage } from "./message.js";
import { parseNumber } from "./number.js";

export { parseNumber };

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
export const JOINT_LABELS = ["joint 1 (swing)", "joint 2 (boom)", "joint 3 (stick)"];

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

// A symbol or label as the paper writes it: "m_L" and "δ_T" with subscripts, nodes to append.
function math(text) {
  const out = [];
  let last = 0;
  for (const m of text.matchAll(/_(\{[^}]*\}|[^\s_—,()]+)/g)) {
    out.push(text.slice(last, m.index));
    out.push(Object.assign(document.createElement("sub"), { textContent: m[1].replace(/^\{|\}$/g, "") }));
    last = m.index + m[0].length;
  }
  out.push(text.slice(last));
  return out;
}
// Units as the parser declares them ("N*m", "N^2/s") in print: N·m, N²/s.
const unitText = (u) => u.replace(/\*/g, "·").replace(/\^2/g, "²").replace(/\^3/g, "³");

// The allowed range as the server's messages write it: "[lo, hi] unit".
function rangeText(sc) {
  const unit = sc.unit && sc.unit !== "-" && sc.unit !== "1" ? ` ${sc.unit}` : "";
  const one = (lo, hi) => `[${lo}, ${hi}]${unit}`;
  if (Array.isArray(sc.min)) return sc.min.map((lo, k) => `${sc.entries?.[k] ?? k + 1}: ${one(lo, sc.max[k])}`).join("; ");
  if (sc.min_nonzero !== undefined) return `0 or ${one(sc.min_nonzero, sc.max)}`;  // 0: as fast as possible
  return one(sc.min, sc.max);
}

export class SettingsForm {
  constructor(root, { onApplied }) {
    this.root = root;
    this.fieldsEl = root.querySelector("#settings-fields");
    this.msg = root.querySelector("#apply-message");
    this.onApplied = onApplied;
    this.inputs = new Map();  // path -> {get(), set(v), el (the .field), initial, schema}
    this.schema = {};
    root.addEventListener("submit", (e) => { e.preventDefault(); this.apply(); });
    root.querySelector("#btn-revert").addEventListener("click", () => this.load().catch((e) => this.message(e.message, "error")));
    root.addEventListener("input", (e) => {
      const f = e.target.closest(".field");
      this.markChanged(f);
      if (f) this.check(f.dataset.field);
    });
  }

  async load() {
    const rig = await api("GET", "/api/rig");
    this.use(rig);
    this.message("", "");
    return rig;
  }

  use(rig) {
    useKinds(rig.kinds);
    this.settings = rig.settings;
    this.live = new Set(rig.live_settings);
    this.schema = rig.schema || {};
    this.render();
  }

  // Called with every GET /api/rig the page makes: when the server's settings differ from what
  // the form was built from (a restart, another client), the form follows them, unless the user
  // is editing; then it says so.
  sync(rig) {
    if (!this.settings || JSON.stringify(rig.settings) === JSON.stringify(this.settings)) return false;
    if (this.edited()) {
      this.message("The server's settings changed meanwhile; Revert loads them (your edits would be lost).", "error");
      return false;
    }
    this.use(rig);
    this.message("Settings updated from the server.", "ok");
    return true;
  }

  edited() { return [...this.inputs.values()].some((f) => f.text() !== f.initialText); }

  when(path) {
    const sc = this.schemaOf(path);
    if (sc?.when) return sc.when;
    return this.live.has(path.split(".")[0]) ? "live" : "next run";
  }

  schemaOf(path) {
    return this.schema[path] || this.schema[path.replace(/\[\d+\]/g, "[]")] || null;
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

  // The field's label: the schema's human label, the paper's symbol and the unit; the path and
  // description in the tooltip. Without a schema entry, the key with 1-based joint numbers.
  label(path, sc) {
    const label = document.createElement("label");
    const key = path.replace(/^(trajectory|gains|faults|estimation|baseline_gains|parameters|safety)\./, "")
      .replace(/joints\[(\d+)\]\./, (_, j) => `${JOINT_LABELS[+j]}: `);
    const text = document.createElement("span");
    text.append(...math(sc?.label || key.replace(/_/g, " ")));
    label.append(text);
    // The symbol unless the label writes it already (k₁ for k_1).
    if (sc?.symbol && !(sc.label || "").includes(sc.symbol) && !(sc.label || "").includes(sc.symbol.replace(/_(\d)/, (_, d) => "₀₁₂₃₄₅₆₇₈₉"[d]))) {
      const sym = document.createElement("span");
      sym.className = "sym";
      sym.append(" ", ...math(sc.symbol));
      label.append(sym);
    }
    if (sc?.unit && sc.unit !== "-" && sc.type !== "boolean" && sc.type !== "enum") {
      const u = document.createElement("span");
      u.className = "unit";
      u.textContent = ` [${unitText(sc.unit)}]`;
      label.append(u);
    }
    const range = sc && sc.min !== undefined && sc.max !== undefined ? `\nallowed ${rangeText(sc)}` : "";
    label.title = `${sc?.description ? sc.description + "\n" : ""}${path} (${this.when(path)})${range}`;
    return label;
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
    const sc = this.schemaOf(path);
    const field = document.createElement("div");
    field.className = "field";
    field.dataset.field = path;
    const id = "f-" + path.replace(/[^a-z0-9]+/gi, "-");
    const label = this.label(path, sc);
    label.htmlFor = id;
    const box = document.createElement("div");
    box.className = "inputs";
    let getv, setv, text;
    const values = sc?.values || ENUMS[path];
    if (typeof v === "boolean") {
      const i = input("checkbox", id, path);
      box.append(i);
      getv = () => i.checked; setv = (x) => { i.checked = x; }; text = () => String(i.checked);
    } else if (values) {
      const s = document.createElement("select");
      s.id = id;
      s.name = path;
      for (const o of values) s.add(new Option(LABELS[o] || o.replace(/_/g, " "), o));
      box.append(s);
      getv = () => s.value; setv = (x) => { s.value = x; }; text = () => s.value;
    } else if (Array.isArray(v)) {
      field.classList.add("vector");
      const ins = v.map((_, k) => {
        const i = numberInput(k ? `${id}-${k}` : id, `${path}[${k}]`);
        i.title = JOINT_LABELS[k] || `entry ${k + 1}`;
        i.setAttribute("aria-label", `${label.textContent}, ${i.title}`);
        return i;
      });
      box.append(...ins);
      getv = () => ins.map((i) => parseNumber(i.value).value);
      setv = (x) => ins.forEach((i, k) => { i.value = numText(x[k]); });
      text = () => ins.map((i) => i.value.trim()).join("|");
      field.numberInputs = ins;
    } else if (typeof v === "number") {
      const i = numberInput(id, path);
      box.append(i);
      getv = () => parseNumber(i.value).value; setv = (x) => { i.value = numText(x); }; text = () => i.value.trim();
      field.numberInputs = [i];
    } else {
      const i = input("text", id, path);
      box.append(i);
      getv = () => i.value; setv = (x) => { i.value = x ?? ""; }; text = () => i.value;
    }
    setv(v);
    field.append(label, box);
    parent.append(field);
    this.inputs.set(path, { get: getv, set: setv, text, el: field, initial: JSON.stringify(v), initialText: text(), schema: sc });
  }

  markChanged(field) {
    if (!field) return;
    const f = this.inputs.get(field.dataset.field);
    field.classList.toggle("changed", f.text() !== f.initialText);
  }

  // Client-side check of one field: strict number syntax only (what the server cannot see once
  // a value is parsed). Ranges are the server's: its 422 lists every field error at once.
  check(path) {
    const f = this.inputs.get(path);
    if (!f) return [];
    this.clearError(f.el);
    const errs = [];
    for (const [k, i] of (f.el.numberInputs || []).entries()) {
      const at = f.el.numberInputs.length > 1 ? `${path}[${k}]` : path;
      const r = parseNumber(i.value);
      if (r.error) errs.push({ field: at, detail: `${at}: ${r.error}` });
      i.setAttribute("aria-invalid", String(errs.some((e) => e.field === at)));
    }
    for (const e of errs) this.showAt(f.el, e.detail);
    return errs;
  }

  // The changed settings as a nested patch; arrays of objects (joints) are sent whole.
  patch() {
    const out = {};
    for (const [path, f] of this.inputs) {
      if (f.text() === f.initialText) continue;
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
    const local = [...this.inputs.keys()].flatMap((p) => this.check(p));
    if (local.length) {
      this.message(`${local.length} field${local.length > 1 ? "s need" : " needs"} fixing; nothing was sent.`, "error");
      this.reveal(local);
      return;
    }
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
      this.showErrors(e);
    }
  }

  clearError(el) {
    el.classList.remove("invalid");
    for (const x of el.querySelectorAll(".field-error")) x.remove();
  }

  clearErrors() {
    for (const f of this.inputs.values()) this.clearError(f.el);
  }

  // The .field of an error's path, or the closest enclosing one ("trajectory.joints" for an
  // error about the array, "gains.k1_1_s" for "gains.k1_1_s[2]").
  fieldOf(path) {
    if (!path) return null;
    const bare = path.replace(/\[\d+\]$/, "");
    for (const [p, f] of this.inputs) if (p === path || p === bare) return f.el;
    for (const [p, f] of this.inputs) if (p.startsWith(path + ".") || p.startsWith(path + "[")) return f.el;
    return null;
  }

  showAt(el, detail) {
    el.classList.add("invalid");
    const span = document.createElement("span");
    span.className = "field-error";
    span.textContent = detail.replace(/^PATCH \/api\/rig: /, "").replace(/^field '([^']*)'/, "$1");
    el.append(span);
  }

  reveal(errors) {
    const first = this.fieldOf(errors[0]?.field);
    first?.closest("details")?.setAttribute("open", "");
    first?.scrollIntoView({ block: "nearest" });
    for (const e of errors) this.fieldOf(e.field)?.closest("details")?.setAttribute("open", "");
  }

  // Every error of a 422 at its field; the rest (and errors of no field) in the message.
  showErrors(e) {
    if (!(e instanceof ApiError)) return this.message(e.message, "error");
    const errors = e.problem?.errors?.length ? e.problem.errors : e.field ? [{ field: e.field, detail: e.message }] : [];
    const placed = [];
    for (const x of errors) {
      const el = this.fieldOf(x.field);
      if (el) { this.showAt(el, x.detail); placed.push(x); }
    }
    const unplaced = errors.filter((x) => !placed.includes(x)).map((x) => x.detail);
    this.message(errors.length ? [`${errors.length} field error${errors.length > 1 ? "s" : ""}; nothing changed.`, ...unplaced].join(" ") : e.message, "error");
    if (placed.length) this.reveal(placed);
  }

  message(text, kind) { showMessage(this.msg, text, kind); }

  setEnabled(on) {
    for (const el of this.root.querySelectorAll("button, input, select")) el.disabled = !on;
  }
}

function input(type, id, name) {
  const i = document.createElement("input");
  i.type = type;
  i.id = id;
  if (name) i.name = name;
  return i;
}
// A number is typed as text (a type=number input hides what was typed: "12abc" reads as "") and
// parsed strictly by parseNumber.
function numberInput(id, name) {
  const i = input("text", id, name);
  i.inputMode = "decimal";
  i.autocomplete = "off";
  i.spellcheck = false;
  return i;
}
// A setting's number as an input shows it: the shortest text that reads back exactly.
const numText = (x) => (x === null || x === undefined ? "" : String(x));
function get(o, path) {
  return path.split(".").reduce((x, k) => (x == null ? undefined : x[k]), o);
}
function set(o, path, v) {
  const ks = path.split(".");
  let x = o;
  for (const k of ks.slice(0, -1)) x = x[k] ??= {};
  x[ks.at(-1)] = v;
}
