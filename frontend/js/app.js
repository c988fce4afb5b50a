// The console shell: login, navigation, the state banner (always visible) and the live link.
import { api, get, post, getToken, setToken, wsUrl, ApiError } from "./api.js";
import { clear } from "./dom.js";

const ROLES = ["viewer", "operator", "engineer", "admin"];
const views = {
  live: () => import("./views/live.js"),
  profiles: () => import("./views/profiles.js"),
  runs: () => import("./views/runs.js"),
  sysid: () => import("./views/sysid.js"),
  settings: () => import("./views/settings.js"),
};

export const ctx = {
  me: null,
  cell: { state: "UNKNOWN", legal: [], fault: null, run_id: null },
  listeners: new Set(),
  can(role) { return this.me && ROLES.indexOf(this.me.role) >= ROLES.indexOf(role); },
  on(fn) { this.listeners.add(fn); return () => this.listeners.delete(fn); },
  emit(ev) { for (const fn of this.listeners) { try { fn(ev); } catch (e) { console.error(e); } } },
  lastSeq: null,
  gaps: 0,
};
window.grindforce = ctx; // for tests and the curious

function renderBanner() {
  const s = ctx.cell;
  const el = document.getElementById("state");
  el.textContent = s.state;
  el.dataset.state = s.state;
  const fault = document.getElementById("fault");
  fault.textContent = s.fault ? `FAULT: ${s.fault.cause}${s.fault.values ? " " + JSON.stringify(s.fault.values) : ""}` : "";
  const abort = document.getElementById("abort");
  abort.disabled = !(ctx.can("operator") && s.legal.includes("abort"));
  abort.classList.toggle("hidden", !ctx.can("operator"));
}

function setCell(update) {
  Object.assign(ctx.cell, update);
  renderBanner();
}

let ws = null;
let wsRetry = 0;
function connectLive() {
  if (ws) ws.close();
  const link = document.getElementById("link");
  ws = new WebSocket(wsUrl("/ws/live"));
  ws.onopen = () => { wsRetry = 0; link.textContent = "link ok"; link.classList.remove("bad"); };
  ws.onclose = () => {
    link.textContent = "link lost"; link.classList.add("bad");
    if (getToken()) setTimeout(connectLive, Math.min(5000, 500 * 2 ** wsRetry++));
  };
  ws.onmessage = (msg) => {
    const batch = JSON.parse(msg.data);
    if (ctx.lastSeq !== null && batch.seq !== ctx.lastSeq + 1) ctx.gaps += batch.seq - ctx.lastSeq - 1;
    ctx.lastSeq = batch.seq;
    for (const ev of batch.events || []) {
      if (ev.type === "state") setCell({ state: ev.state, legal: ev.legal || [], fault: ev.fault || null, run_id: ev.run_id ?? ctx.cell.run_id });
      else if (ev.type === "fault") setCell({ fault: ev });
      ctx.emit(ev);
    }
  };
}

async function refreshCell() {
  try {
    const c = await get("/api/cell");
    setCell({ state: c.state, legal: c.legal_commands || c.legal || [], fault: c.fault || null, run_id: c.run_id ?? null });
  } catch (e) { /* shown by the link indicator */ }
}

let cleanup = null;
async function route() {
  if (!ctx.me) return;
  const name = (location.hash.replace(/^#\//, "").split("/")[0]) || "live";
  const load = views[name] || views.live;
  for (const a of document.querySelectorAll("#nav a")) a.classList.toggle("current", a.dataset.view === name);
  if (cleanup) { try { cleanup(); } catch (e) { console.error(e); } cleanup = null; }
  const main = clear(document.getElementById("view"));
  const mod = await load();
  cleanup = await mod.mount(main, ctx, location.hash.split("/").slice(2));
}

async function login(token) {
  setToken(token);
  try {
    ctx.me = await get("/api/me");
  } catch (e) {
    setToken(null);
    ctx.me = null;
    throw e;
  }
  document.getElementById("login").classList.add("hidden");
  document.getElementById("top").classList.remove("hidden");
  document.getElementById("who").textContent = `${ctx.me.name || ctx.me.username || "user"} (${ctx.me.role})`;
  document.body.dataset.role = ctx.me.role;
  await refreshCell();
  connectLive();
  await route();
}

function showLogin(message = "") {
  document.getElementById("top").classList.add("hidden");
  clear(document.getElementById("view"));
  document.getElementById("login").classList.remove("hidden");
  document.getElementById("login-error").textContent = message;
}

document.getElementById("login-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const token = document.getElementById("token").value.trim();
  try { await login(token); } catch (err) { showLogin(err instanceof ApiError && err.status === 401 ? "That token is not valid." : err.message); }
});
document.getElementById("logout").addEventListener("click", () => { setToken(null); ctx.me = null; if (ws) ws.close(); showLogin(); });
document.getElementById("abort").addEventListener("click", async () => {
  // One click, no dialog: the pass retracts.
  try { await post("/api/runs/abort"); } catch (e) { setCell({ fault: { cause: `abort refused: ${e.message}` } }); }
});
window.addEventListener("hashchange", route);

// A token in the URL (from the server's first-start message) logs in directly.
const params = new URLSearchParams(location.search);
const urlToken = params.get("token");
if (urlToken) history.replaceState(null, "", location.pathname + location.hash);
const start = urlToken || getToken();
if (start) login(start).catch(() => showLogin("That token is not valid.")); else showLogin();
