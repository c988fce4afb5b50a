// Settings: safety limits (engineer), users and tokens (admin), the audit log (engineer).
import { get, post, put, del } from "../api.js";
import { h, fmtTime } from "../dom.js";
import { schemaForm } from "../forms.js";

export async function mount(root, ctx) {
  const panels = [];
  if (ctx.can("engineer")) panels.push(limitsPanel(ctx));
  if (ctx.can("admin")) panels.push(usersPanel());
  if (ctx.can("engineer")) panels.push(auditPanel());
  if (!panels.length) root.append(h("div.panel", h("h2", "Settings"), h("p.muted", "Your role can only view. Ask an engineer or an admin.")));
  for (const p of panels) root.append(await p);
  return () => {};
}

async function limitsPanel(ctx) {
  const err = h("div.error-box"), notice = h("div.notice");
  const el = h("div.panel#limits", h("h2", "Safety limits"), err, notice);
  try {
    const [schema, limits] = await Promise.all([get("/api/cell/limits/schema"), get("/api/cell/limits")]);
    const form = schemaForm(schema, limits, { skip: [] });
    const save = h("button.primary#limits-save", { type: "button" }, "Save limits");
    save.addEventListener("click", async () => {
      err.textContent = ""; notice.textContent = "";
      try { await put("/api/cell/limits", form.values()); form.clearErrors(); notice.textContent = "Limits saved; they apply from the next pass."; }
      catch (e) { const rest = form.showErrors(e.fieldErrors ? e.fieldErrors() : {}, ""); err.textContent = rest.join("; ") || e.message; }
    });
    el.append(form.el, save);
  } catch (e) { err.textContent = e.message; }
  return el;
}

async function usersPanel() {
  const err = h("div.error-box"), notice = h("div.notice#token-notice");
  const tbody = h("tbody");
  const name = h("input#u-name", { placeholder: "user name" });
  const role = h("select#u-role", ...["viewer", "operator", "engineer", "admin"].map((r) => h("option", { value: r }, r)));
  const add = h("button.primary#u-add", { type: "button" }, "Add user and issue a token");
  const el = h("div.panel#users", h("h2", "Users and tokens"), err, notice,
    h("div.toolbar", h("div", h("label", { for: "u-name" }, "Name"), name), h("div", h("label", { for: "u-role" }, "Role"), role), add),
    h("table", h("thead", h("tr", h("th", "#"), h("th", "name"), h("th", "role"), h("th", "tokens"), h("th", ""))), tbody));
  async function load() {
    try {
      const users = await get("/api/users");
      const items = Array.isArray(users) ? users : users.items;
      tbody.replaceChildren(...items.map((u) => h("tr", h("td", String(u.id)), h("td", u.name), h("td", u.role),
        h("td", String((u.tokens || []).filter((t) => !t.revoked_at).length)),
        h("td", h("button", { type: "button", onclick: () => issue(u.id) }, "New token")))));
    } catch (e) { err.textContent = e.message; }
  }
  async function issue(userId) {
    try {
      const t = await post("/api/tokens", { user_id: userId });
      notice.textContent = `Token (shown once): ${t.token}`;
      await load();
    } catch (e) { err.textContent = e.message; }
  }
  add.addEventListener("click", async () => {
    err.textContent = "";
    try { const u = await post("/api/users", { name: name.value.trim(), role: role.value }); await issue(u.id); }
    catch (e) { err.textContent = e.message; }
  });
  await load();
  return el;
}

async function auditPanel() {
  const err = h("div.error-box");
  const tbody = h("tbody");
  const el = h("div.panel#audit", h("h2", "Audit log"), err,
    h("table", h("thead", h("tr", h("th", "when"), h("th", "who"), h("th", "action"), h("th", "target"), h("th", "result"))), tbody));
  try {
    const page = await get("/api/audit?limit=50");
    const items = Array.isArray(page) ? page : page.items;
    tbody.replaceChildren(...items.map((a) => h("tr", h("td", fmtTime(a.at || a.created_at)), h("td", a.actor || a.user || "—"),
      h("td", a.action), h("td", a.target || ""), h("td", a.result || ""))));
  } catch (e) { err.textContent = e.message; }
  return el;
}
