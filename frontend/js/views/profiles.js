// Profiles: list, create and edit every profile kind with a live preview and the table 5 presets.
import { get, post, put, del, ApiError } from "../api.js";
import { h, fmt } from "../dom.js";
import { schemaForm } from "../forms.js";
import { StackedPlots } from "../plots.js";

const LIST_FIELDS = { samples: ["values"], spatial: ["positions", "forces"] };

export async function mount(root, ctx) {
  const err = h("div.error-box");
  const notice = h("div.notice");
  const tbody = h("tbody");
  const kindSel = h("select#p-kind");
  const nameIn = h("input#p-name", { placeholder: "name" });
  const nameErr = h("div.field-error");
  const presetSel = h("select#p-preset", h("option", { value: "" }, "— table 5 presets —"));
  const formHost = h("div#p-form");
  const listHost = h("div#p-lists");
  const formErr = h("div.error-box#p-form-error");
  const saveBtn = h("button.primary#p-save", { type: "button" }, "Save profile");
  const newBtn = h("button#p-new", { type: "button" }, "New");
  const previewEl = h("div#p-preview");
  const canEdit = ctx.can("engineer");
  let editing = null; // id of the profile being edited
  let form = null;
  const lists = {};

  root.append(h("div.row",
    h("div.col", h("div.panel", h("h2", "Stored profiles"), err,
      h("table#profiles-table", h("thead", h("tr", h("th", "#"), h("th", "name"), h("th", "kind"), h("th.num", "ticks"), h("th.num", "max (N)"), h("th", ""))), tbody))),
    h("div.col", h("div.panel", h("h2", canEdit ? "Create or edit" : "Profile (read only)"),
      h("div.toolbar", h("div", h("label", { for: "p-kind" }, "Kind"), kindSel), h("div", h("label", { for: "p-preset" }, "Preset"), presetSel)),
      h("label", { for: "p-name" }, "Name"), nameIn, nameErr, formHost, listHost, formErr, notice,
      h("div.toolbar", canEdit ? saveBtn : "", canEdit ? newBtn : "")),
      h("div.panel", h("h2", "Preview"), previewEl))));

  const schemas = await get("/api/profiles/schemas");   // {kind: JSON schema}
  const presets = await get("/api/profiles/presets");   // [{name, params}]
  kindSel.replaceChildren(...Object.keys(schemas).map((k) => h("option", { value: k }, k)));
  presetSel.append(...presets.map((p, i) => h("option", { value: i }, p.name)));
  const stack = new StackedPlots(previewEl, [{ title: "desired force r", unit: "N", series: ["r"] }], { height: 200 });

  function params() {
    const out = { kind: kindSel.value, ...form.values() };
    for (const [name, ta] of Object.entries(lists)) {
      const nums = ta.value.split(/[\s,;]+/).filter(Boolean).map(Number);
      out[name] = nums;
    }
    return out;
  }
  let previewTimer = null;
  function schedulePreview() { clearTimeout(previewTimer); previewTimer = setTimeout(preview, 150); }
  async function preview() {
    formErr.textContent = "";
    try {
      const p = await post("/api/profiles/preview", { params: params() });
      stack.setData({ t: p.t, r: p.r });
      form.clearErrors();
      notice.textContent = `${p.r.length} ticks, ${fmt(p.t[p.t.length - 1], 4)} s, max ${fmt(Math.max(...p.r), 4)} N`;
    } catch (e) { showErrors(e); }
  }
  function showErrors(e) {
    if (e instanceof ApiError && e.status === 422) {
      const rest = form.showErrors(e.fieldErrors(), "params.");
      const mine = e.fieldErrors();
      nameErr.textContent = (mine.name || []).join("; ");
      formErr.textContent = rest.filter((x) => !x.startsWith("name")).join("\n");
    } else formErr.textContent = e.message;
  }
  function buildForm(kind, initial = {}) {
    const schema = schemas[kind];
    form = schemaForm(schema, initial, { onInput: schedulePreview });
    formHost.replaceChildren(form.el);
    listHost.replaceChildren();
    for (const k of Object.keys(lists)) delete lists[k];
    for (const name of LIST_FIELDS[kind] || []) {
      const ta = h("textarea", { id: `p-${name}`, rows: 3, style: "width:100%", placeholder: "numbers separated by spaces or commas" });
      ta.value = (initial[name] || []).join(", ");
      ta.addEventListener("input", schedulePreview);
      lists[name] = ta;
      listHost.append(h("label", { for: `p-${name}` }, name), ta);
    }
    if (!canEdit) for (const el of root.querySelectorAll("#p-form input, #p-form select, textarea, #p-name")) el.disabled = true;
    schedulePreview();
  }
  kindSel.addEventListener("change", () => buildForm(kindSel.value));
  presetSel.addEventListener("change", () => {
    if (presetSel.value === "") return;
    const p = presets[Number(presetSel.value)];
    kindSel.value = p.params.kind;
    nameIn.value = p.name;
    editing = null;
    buildForm(p.params.kind, p.params);
  });
  newBtn.addEventListener("click", () => { editing = null; nameIn.value = ""; buildForm(kindSel.value); });
  saveBtn.addEventListener("click", async () => {
    formErr.textContent = ""; nameErr.textContent = "";
    try {
      const body = { name: nameIn.value.trim(), params: params() };
      const saved = editing ? await put(`/api/profiles/${editing}`, body) : await post("/api/profiles", body);
      editing = saved.id;
      notice.textContent = `Saved profile #${saved.id}`;
      await load();
    } catch (e) { showErrors(e); }
  });

  async function load() {
    try {
      const page = await get("/api/profiles?limit=200");
      const items = Array.isArray(page) ? page : page.items;
      tbody.replaceChildren(...items.map((p) => {
        const tr = h("tr.selectable", { dataset: { id: p.id } }, h("td", String(p.id)), h("td", p.name), h("td", p.params.kind),
          h("td.num", p.ticks ?? "—"), h("td.num", fmt(p.max_force)),
          h("td", canEdit ? h("button", { type: "button", onclick: async (ev) => {
            ev.stopPropagation();
            try { await del(`/api/profiles/${p.id}`); await load(); } catch (e) { err.textContent = e.message; }
          } }, "Delete") : ""));
        tr.addEventListener("click", () => { editing = p.id; nameIn.value = p.name; kindSel.value = p.params.kind; buildForm(p.params.kind, p.params); });
        return tr;
      }));
    } catch (e) { err.textContent = e.message; }
  }
  buildForm(kindSel.value);
  await load();
  return () => stack.destroy();
}
