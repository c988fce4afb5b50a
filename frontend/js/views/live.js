// Live: the pass state, start a pass from stored objects, live plots at display rate, the 3D view.
import { get, post, ApiError } from "../api.js";
import { h, fmt } from "../dom.js";
import { LivePlots } from "../plots.js";

const CHANNELS = ["t", "r", "y", "e", "u", "psi"];

export async function mount(root, ctx) {
  const err = h("div.error-box");
  const pick = { profile: h("select#pick-profile"), config: h("select#pick-config"), model: h("select#pick-model") };
  const startBtn = h("button.primary#start", { type: "button" }, "Start pass");
  const tareBtn = h("button#tare", { type: "button" }, "Tare sensor");
  const resetBtn = h("button#reset", { type: "button" }, "Reset fault");
  const readouts = {
    force: h("div.v#ro-force", "—"), ref: h("div.v#ro-ref", "—"), rms: h("div.v#ro-rms", "—"),
    tick: h("div.v#ro-tick", "—"), late: h("div.v#ro-late", "—"),
  };
  const ro = (k, label) => h("div.readout", h("div.k", label), readouts[k]);
  const plotsEl = h("div#live-plots");
  const runLink = h("span.muted#live-run");
  root.append(
    h("div.row",
      h("div.col",
        h("div.panel",
          h("h2", "Pass"),
          h("div.toolbar",
            h("div", h("label", { for: "pick-profile" }, "Force profile"), pick.profile),
            h("div", h("label", { for: "pick-config" }, "Law configuration"), pick.config),
            h("div", h("label", { for: "pick-model" }, "Compliance model"), pick.model),
            startBtn, tareBtn, resetBtn),
          err, runLink),
        h("div.panel", h("h2", "Now"), h("div.readouts", ro("force", "force y (N)"), ro("ref", "desired r (N)"),
          ro("rms", "running RMS error (N)"), ro("tick", "tick k"), ro("late", "tick lateness p99 (ms)"))),
        h("div.panel", h("h2", "Force, error and correction"), plotsEl)),
      h("div.col", { style: "max-width:560px" },
        h("div.panel", h("h2", "Tool and work (3D)"),
          h("iframe.viz#viz-live", { src: "/viz/", title: "3D view of the tool" }),
          h("div.muted", "Force arrow red (measured), gray (desired); tool-z displacements exaggerated 10x.")))),
  );

  const plots = new LivePlots(plotsEl, [
    { title: "force", unit: "N", series: ["r", "y", "psi"] },
    { title: "error y - r", unit: "N", series: ["e"] },
    { title: "correction u", unit: "mm", series: ["u"] },
  ], CHANNELS, { capacity: 4096, intervalMs: 100 });

  // Stored objects to pick from
  const fill = (sel, items, label) => {
    sel.replaceChildren(...items.map((it) => h("option", { value: it.id }, label(it))));
  };
  try {
    const [profiles, configs, models] = await Promise.all([
      get("/api/profiles?limit=200"), get("/api/controller-configs?limit=200"), get("/api/compliance-models?limit=200"),
    ]);
    const items = (x) => (Array.isArray(x) ? x : x.items || []);
    fill(pick.profile, items(profiles), (p) => `${p.name} (${p.kind || p.params?.kind || ""})`);
    fill(pick.config, items(configs), (c) => `${c.name} (${c.law || c.kind || c.params?.kind || ""})`);
    fill(pick.model, items(models), (m) => `${m.name}`);
  } catch (e) { err.textContent = `Could not load stored objects: ${e.message}`; }

  let sumSq = 0, count = 0;
  const legal = () => ctx.cell.legal || [];
  function gate() {
    const operator = ctx.can("operator");
    startBtn.classList.toggle("hidden", !operator);
    tareBtn.classList.toggle("hidden", !operator);
    resetBtn.classList.toggle("hidden", !operator);
    for (const s of Object.values(pick)) s.disabled = !operator;
    startBtn.disabled = !(legal().includes("arm") || legal().includes("start"));
    tareBtn.disabled = !legal().includes("tare");
    resetBtn.disabled = !legal().includes("reset");
  }
  gate();

  startBtn.addEventListener("click", async () => {
    err.textContent = "";
    try {
      const run = await post("/api/runs", {
        profile_id: Number(pick.profile.value), controller_config_id: Number(pick.config.value),
        compliance_model_id: Number(pick.model.value),
      });
      plots.clear(); sumSq = 0; count = 0;
      runLink.replaceChildren("Run ", h("a", { href: `#/runs/${run.id}` }, `#${run.id}`), ` ${run.status || ""}`);
    } catch (e) { err.textContent = e instanceof ApiError ? `${e.status === 409 ? "Busy: " : ""}${e.message}` : e.message; }
  });
  tareBtn.addEventListener("click", async () => { try { await post("/api/cell/tare"); } catch (e) { err.textContent = e.message; } });
  resetBtn.addEventListener("click", async () => { try { await post("/api/cell/reset"); } catch (e) { err.textContent = e.message; } });

  const off = ctx.on((ev) => {
    if (ev.type === "state") { gate(); if (ev.state === "ARMED" || ev.state === "APPROACH") { plots.clear(); sumSq = 0; count = 0; } }
    if (ev.type === "stats" && ev.p99_ms !== undefined) readouts.late.textContent = fmt(ev.p99_ms, 3);
    if (ev.type !== "samples") return;
    const col = Object.fromEntries(ev.columns.map((c, i) => [c, i]));
    let last = null;
    for (const row of ev.rows) {
      const r = row[col.r], y = row[col.y];
      const e = y - r;
      if (Number.isFinite(e)) { sumSq += e * e; count++; }
      plots.push({ t: row[col.t], r, y, e, u: row[col.u], psi: row[col.psi] });
      last = row;
    }
    if (last) {
      readouts.force.textContent = fmt(last[col.y], 4);
      readouts.ref.textContent = fmt(last[col.r], 4);
      readouts.tick.textContent = String(last[col.k]);
      readouts.rms.textContent = count ? fmt(Math.sqrt(sumSq / count), 3) : "—";
      const late = col.lateness_ms !== undefined ? last[col.lateness_ms] : undefined;
      if (late !== undefined) readouts.late.title = `last tick lateness ${fmt(late, 3)} ms`;
    }
  });
  window.grindforceLive = plots; // exposed for tests and the frame-time benchmark
  return () => { off(); plots.destroy(); delete window.grindforceLive; };
}
