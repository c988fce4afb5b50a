// REST and websocket client. The token is the only credential; it lives in localStorage.
const TOKEN_KEY = "grindforce.token";

export function getToken() { return localStorage.getItem(TOKEN_KEY); }
export function setToken(t) { if (t) localStorage.setItem(TOKEN_KEY, t); else localStorage.removeItem(TOKEN_KEY); }

export class ApiError extends Error {
  constructor(status, detail) {
    super(ApiError.message(status, detail));
    this.status = status;
    this.detail = detail;
  }
  static message(status, detail) {
    if (Array.isArray(detail)) return detail.map((d) => `${(d.loc || []).filter((x) => x !== "body").join(".")}: ${d.msg}`).join("; ");
    if (typeof detail === "string") return detail;
    if (detail && detail.message) return detail.message;
    return `HTTP ${status}`;
  }
  // Field errors keyed by dotted location without the leading "body".
  fieldErrors() {
    const out = {};
    if (Array.isArray(this.detail)) {
      for (const d of this.detail) {
        const key = (d.loc || []).filter((x) => x !== "body").join(".");
        (out[key] ||= []).push(d.msg.replace(/^Value error, /, ""));
      }
    }
    return out;
  }
}

export async function api(method, path, body, { raw = false } = {}) {
  const headers = {};
  const token = getToken();
  if (token) headers["Authorization"] = `Bearer ${token}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  if (raw) {
    if (!res.ok) throw new ApiError(res.status, await res.text());
    return res;
  }
  const text = await res.text();
  let data = null;
  if (text) { try { data = JSON.parse(text); } catch { data = text; } }
  if (!res.ok) throw new ApiError(res.status, data && data.detail !== undefined ? data.detail : data);
  return data;
}

export const get = (p) => api("GET", p);
export const post = (p, b) => api("POST", p, b === undefined ? {} : b);
export const put = (p, b) => api("PUT", p, b);
export const patch = (p, b) => api("PATCH", p, b);
export const del = (p) => api("DELETE", p);

export function wsUrl(path) {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const sep = path.includes("?") ? "&" : "?";
  return `${proto}//${location.host}${path}${sep}token=${encodeURIComponent(getToken() || "")}`;
}
