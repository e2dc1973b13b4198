// REST client of hydroarm-server. Errors are RFC 9457 problems: an ApiError carries the status,
// the detail and the offending field, so a form can show the message at that field.

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem?.detail || problem?.title || `HTTP ${status}`);
    this.status = status;
    this.field = problem?.field || null;
    this.problem = problem;
  }
}

let token = sessionStorage.getItem("hydroarm_token") || "";
export function setToken(t) {
  token = t;
  sessionStorage.setItem("hydroarm_token", t);
}

export async function api(method, path, body) {
  const headers = {};
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (token && method !== "GET") headers["Authorization"] = `Bearer ${token}`;
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const type = res.headers.get("Content-Type") || "";
  const data = type.includes("json") ? await res.json() : await res.text();
  if (!res.ok) throw new ApiError(res.status, typeof data === "object" ? data : { detail: String(data) });
  return data;
}

export const get = (path) => api("GET", path);

// Runs a state-changing call; asks for the API token once when the server wants one (401).
export async function withToken(call) {
  try {
    return await call();
  } catch (e) {
    if (!(e instanceof ApiError) || e.status !== 401) throw e;
    const t = prompt("This server needs an API token for changes:");
    if (!t) throw e;
    setToken(t);
    return await call();
  }
}
