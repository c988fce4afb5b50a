// Runs: a filtered, paged table; one run's traces (zoom, shared cursor, markers), spec, metrics,
// CSV and 3D replay; overlay and compare of several runs.
import { get, post, api } from "../api.js";
import { h, fmt, fmtTime } from "../dom.js";
import { StackedPlots } from "../plots.js";

const PAGE = 20;
const STATUSES = ["", "running", "COMPLETE", "ABORTED", "FAULTED", "interrupted"];

export async function mount(root, ctx, args) {
  if (args[0] === "compare") return compare(root, (args[1] || "").split(",").filter(Boolean).map(Number));
  if (args[0]) return runPage(root, ctx, Number(args[0]));
  return list(root, ctx);
}

async function list(root, ctx) {
  const f = {
    status: h("select#f-status", ...STATUSES.map((s) => h("option", { value: s }, s || "any"))),
    law: h("input#f-law", { placeholder: "e.g. nonlinear" }),
    since: h("input#f-since", { type: "date" }),
    until: h("input#f-until", { type: "date" }),
  };
  const err = h("div.error-box");
  const tbody = h("tbody");
  const pageInfo = h("span.muted#page-info");
  const prev = h("button#prev", { type: "button" }, "‹ Newer");
  const next = h("button#next", { type: "button" }, "Older ›");
  const compareBtn = h("button#compare", { type: "button", disabled: true }, "Compare selected");
  const selected = new Set();
  let offset = 0, total = 0;
  root.append(h("div.panel", h("h2", "Runs"),
    h("div.toolbar",
      h("div", h("label", { for: "f-status" }, "Status"), f.status),
      h("div", h("label", { for: "f-law" }, "Law"), f.law),
      h("div", h("label", { for: "f-since" }, "From"), f.since),
      h("div", h("label", { for: "f-until" }, "To"), f.until),
      compareBtn),
    err,
    h("table#runs-table", h("thead", h("tr", h("th", ""), h("th", "#"), h("th", "started"), h("th", "status"),
      h("th", "profile"), h("th", "law"), h("th.num", "ticks"), h("th.num", "RMS error (N)"), h("th", "fault"))), tbody),
    h("div.pager", prev, next, pageInfo)));

  async function load() {
    err.textContent = "";
    const q = new URLSearchParams({ limit: PAGE, offset });
    if (f.status.value) q.set("status", f.status.value);
    if (f.law.value.trim()) q.set("law", f.law.value.trim());
    if (f.since.value) q.set("since", f.since.value);
    if (f.until.value) q.set("until", f.until.value + "T23:59:59");
    try {
      const page = await get(`/api/runs?${q}`);
      total = page.total;
      tbody.replaceChildren(...page.items.map((r) => {
        const box = h("input", { type: "checkbox", "aria-label": `select run ${r.id}` });
        box.checked = selected.has(r.id);
        box.addEventListener("click", (e) => { e.stopPropagation(); box.checked ? selected.add(r.id) : selected.delete(r.id); compareBtn.disabled = selected.size < 2; });
        const tr = h("tr.selectable", { dataset: { id: r.id } },
          h("td", box), h("td", String(r.id)), h("td", fmtTime(r.started_at || r.created_at)),
          h("td", h("span.tag." + r.status, r.status)), h("td", r.profile_name || "—"), h("td", r.law || "—"),
          h("td.num", r.samples ?? "—"), h("td.num", fmt(r.metrics?.rms_error)), h("td", r.fault?.cause || ""));
        tr.addEventListener("click", () => { location.hash = `#/runs/${r.id}`; });
        return tr;
      }));
      pageInfo.textContent = total ? `${offset + 1}–${Math.min(offset + PAGE, total)} of ${total}` : "no runs";
      prev.disabled = offset === 0;
      next.disabled = offset + PAGE >= total;
    } catch (e) { err.textContent = e.message; }
  }
  for (const el of Object.values(f)) el.addEventListener("change", () => { offset = 0; load(); });
  prev.addEventListener("click", () => { offset = Math.max(0, offset - PAGE); load(); });
  next.addEventListener("click", () => { offset += PAGE; load(); });
  compareBtn.addEventListener("click", () => { location.hash = `#/runs/compare/${[...selected].join(",")}`; });
  await load();
  const off = ctx.on((ev) => { if (ev.type === "result" || (ev.type === "state" && ["COMPLETE", "ABORTED", "FAULTED"].includes(ev.state))) load(); });
  return off;
}

async function downloadCsv(id) {
  const res = await api("GET", `/api/runs/${id}/trace.csv`, undefined, { raw: true });
  const blob = await res.blob();
  const a = h("a", { href: URL.createObjectURL(blob), download: `run-${id}.csv` });
  document.body.append(a); a.click(); a.remove();
}

async function runPage(root, ctx, id) {
  const err = h("div.error-box");
  root.append(h("p", h("a", { href: "#/runs" }, "‹ all runs")), err);
  let run, trace;
  try {
    [run, trace] = await Promise.all([get(`/api/runs/${id}`), get(`/api/runs/${id}/trace?points=4000`)]);
  } catch (e) { err.textContent = e.message; return () => {}; }
  const cols = trace.columns;
  const t = cols.t;
  const e = cols.y.map((y, i) => (y == null || cols.r[i] == null ? null : y - cols.r[i]));
  const plotsEl = h("div#run-plots");
  const slider = h("input#replay", { type: "range", min: 0, max: Math.max(0, t.length - 1), value: 0, style: "width:100%" });
  const sliderLabel = h("span.muted#replay-label", "");
  const m = run.metrics || {};
  const metricRows = Object.entries(m).map(([k, v]) => h("tr", h("th", k), h("td.num", fmt(v, 4))));
  root.append(
    h("div.panel", h("h2", `Run #${run.id}`),
      h("div.readouts",
        h("div.readout", h("div.k", "status"), h("div.v", h("span.tag." + run.status, run.status))),
        h("div.readout", h("div.k", "law"), h("div.v", run.law || run.spec?.law?.kind || "—")),
        h("div.readout", h("div.k", "started"), h("div.v", { style: "font-size:13px" }, fmtTime(run.started_at || run.created_at))),
        h("div.readout", h("div.k", "samples"), h("div.v", String(trace.total_samples ?? t.length)))),
      run.fault ? h("div.error-box", `Fault at tick ${run.fault.tick}: ${run.fault.cause} ${JSON.stringify(run.fault.values || {})}`) : "",
      h("div.toolbar", h("button#csv", { type: "button", onclick: () => downloadCsv(id).catch((x) => { err.textContent = x.message; }) }, "Download CSV"),
        h("button#zoom-reset", { type: "button", onclick: () => stack.zoom(t[0], t[t.length - 1]) }, "Reset zoom"),
        trace.decimated ? h("span.muted", ` min/max decimated to ${t.length} points of ${trace.total_samples}`) : "")),
    h("div.row",
      h("div.col", h("div.panel", h("h2", "Traces (drag to zoom; one cursor for all)"), plotsEl,
        h("label", { for: "replay" }, "Replay: time slider (moves the cursor and the 3D view) "), slider, sliderLabel)),
      h("div.col", { style: "max-width:520px" },
        h("div.panel", h("h2", "3D replay"), h("iframe.viz#viz-run", { src: "/viz/", title: "3D replay" })),
        h("div.panel", h("h2", "Metrics"), h("table#metrics", h("tbody", ...metricRows))),
        h("div.panel", h("h2", "Spec"), h("pre.spec#spec", JSON.stringify(run.spec, null, 2))))),
  );
  const stack = new StackedPlots(plotsEl, [
    { title: "force", unit: "N", series: ["r", "y", "psi"] },
    { title: "error y - r", unit: "N", series: ["e"] },
    { title: "correction and disturbance", unit: "mm", series: ["u", "d"] },
  ], {
    onCursor: (idx) => { if (document.activeElement !== slider) slider.value = idx; },
  });
  stack.setData({ ...cols, e });
  stack.setMarkers((trace.markers || []).map((mk) => ({ x: mk.t, label: mk.label, alarm: !!mk.alarm })));
  window.grindforceRun = { stack, trace };
  let pending = null;
  slider.addEventListener("input", () => {
    const i = Number(slider.value);
    stack.setCursorTime(t[i]);
    sliderLabel.textContent = ` t = ${fmt(t[i], 4)} s`;
    clearTimeout(pending);
    pending = setTimeout(() => post("/api/viz/replay", { run_id: id, t: t[i] }).catch(() => {}), 30);
  });
  return () => { stack.destroy(); delete window.grindforceRun; };
}

async function compare(root, ids) {
  const err = h("div.error-box");
  root.append(h("p", h("a", { href: "#/runs" }, "‹ all runs")), err);
  let data;
  try { data = await get(`/api/runs/compare?ids=${ids.join(",")}&points=3000`); } catch (e) { err.textContent = e.message; return () => {}; }
  const runs = data.runs;
  const keys = Array.from(new Set(runs.flatMap((r) => Object.keys(r.metrics || {}))));
  const table = h("table#compare-table",
    h("thead", h("tr", h("th", "metric"), ...runs.map((r) => h("th.num", `#${r.id} ${r.law || ""}`)))),
    h("tbody", ...keys.map((k) => h("tr", h("th", k), ...runs.map((r) => h("td.num", fmt(r.metrics?.[k], 4)))))));
  const plotsEl = h("div#compare-plots");
  root.append(h("div.panel", h("h2", `Compare ${runs.map((r) => "#" + r.id).join(", ")}`), plotsEl), h("div.panel", h("h2", "Metrics side by side"), table));
  const series = runs.map((r) => `y #${r.id}`);
  const stack = new StackedPlots(plotsEl, [
    { title: "measured force, aligned on time", unit: "N", series: ["r", ...series] },
    { title: "error y - r", unit: "N", series: runs.map((r) => `e #${r.id}`) },
  ]);
  const cols = { t: data.t, r: runs[0].r };
  runs.forEach((r) => { cols[`y #${r.id}`] = r.y; cols[`e #${r.id}`] = r.y.map((y, i) => (y == null || r.r[i] == null ? null : y - r.r[i])); });
  stack.setData(cols);
  return () => stack.destroy();
}
