// System identification: run an experiment on the cell, see magnitude, phase and coherence
// (thesis figures 10-14) or the compliance with its fitted model (figures 18-19); save the fit.
import { get, post } from "../api.js";
import { h, fmt, fmtTime } from "../dom.js";
import { xyPlot } from "../plots.js";

export async function mount(root, ctx) {
  const err = h("div.error-box");
  const notice = h("div.notice#sysid-notice");
  const kind = h("select#sx-kind", h("option", { value: "frf" }, "frequency response (random input, table 2 sines)"),
    h("option", { value: "compliance" }, "compliance (eq. 24 input)"));
  const level = h("select#sx-level", h("option", { value: "low" }, "low amplitude (gain 50)"), h("option", { value: "high" }, "high amplitude (gain 100)"));
  const contact = h("input#sx-contact", { type: "checkbox" });
  const runBtn = h("button.primary#sx-run", { type: "button" }, "Run experiment");
  const plots = h("div#sx-plots");
  const summary = h("div#sx-summary");
  const saveName = h("input#sx-save-name", { placeholder: "name for the fitted model" });
  const saveBtn = h("button#sx-save", { type: "button", disabled: true }, "Save fit as compliance model");
  const history = h("tbody");
  const canRun = ctx.can("engineer");
  root.append(h("div.row",
    h("div.col", h("div.panel", h("h2", "Experiment"),
      h("div.toolbar", h("div", h("label", { for: "sx-kind" }, "Experiment"), kind),
        h("div", h("label", { for: "sx-level" }, "Random input"), level),
        h("div", h("label", { for: "sx-contact" }, "In contact (force output)"), contact),
        canRun ? runBtn : h("span.muted", "Engineers run experiments.")),
      err, notice, summary,
      h("div.toolbar", h("div", h("label", { for: "sx-save-name" }, "Model name"), saveName), canRun ? saveBtn : "")),
      h("div.panel", h("h2", "Results"), plots)),
    h("div.col", { style: "max-width:520px" }, h("div.panel", h("h2", "Past experiments"),
      h("table#sx-history", h("thead", h("tr", h("th", "#"), h("th", "when"), h("th", "kind"), h("th", "result"))), history)))));

  let current = null;
  function show(exp) {
    current = exp;
    plots.replaceChildren();
    summary.replaceChildren();
    const r = exp.result || {};
    if (exp.kind === "frf" || r.frf) {
      const f = r.frf;
      const sine = r.sine || { freq: [], magnitude: [], phase_display_deg: [] };
      xyPlot(plots, { title: "magnitude", xlabel: "frequency (Hz)", ylabel: "|H|", logx: true,
        series: [{ label: "random input", x: f.freq, y: f.magnitude }, { label: "sine tests", x: sine.freq, y: sine.magnitude, points: true }] });
      xyPlot(plots, { title: "phase (reset to 0 after -360°)", xlabel: "frequency (Hz)", ylabel: "deg", logx: true,
        series: [{ label: "random input", x: f.freq, y: f.phase_display_deg }, { label: "sine tests", x: sine.freq, y: sine.phase_display_deg, points: true }] });
      xyPlot(plots, { title: "coherence", xlabel: "frequency (Hz)", ylabel: "C", logx: true,
        series: [{ label: "coherence", x: f.freq, y: f.coherence }] });
      const d = r.delay || {};
      summary.append(h("div.readouts",
        h("div.readout", h("div.k", "delay"), h("div.v#sx-delay", `${fmt(d.tau_s, 4)} s`)),
        h("div.readout", h("div.k", "whole ticks"), h("div.v", String(d.ticks ?? "—"))),
        h("div.readout", h("div.k", "fit residual (deg)"), h("div.v", fmt(d.residual_deg, 3))),
        h("div.readout", h("div.k", "valid band"), h("div.v", { style: "font-size:13px" }, r.band ? `${fmt(r.band[0], 2)}–${fmt(r.band[1], 2)} Hz` : "—"))));
      saveBtn.disabled = true;
    } else {
      const c = r.compliance || r;
      const series = [];
      for (const [name, br] of Object.entries(c.branches || {})) series.push({ label: name, x: br.displacement, y: br.force, points: true });
      if (c.model_curve) series.push({ label: "fitted model", x: c.model_curve.displacement, y: c.model_curve.force, bold: true });
      xyPlot(plots, { title: "measured compliance (force against displacement)", xlabel: "displacement (mm)", ylabel: "force (N)", series, height: 320 });
      const fit = c.fit || {};
      summary.append(h("div.readouts",
        h("div.readout", h("div.k", "a (1/mm)"), h("div.v#sx-a", fmt(fit.a, 4))),
        h("div.readout", h("div.k", "b (N/mm)"), h("div.v#sx-b", fmt(fit.b, 4))),
        h("div.readout", h("div.k", "95 % CI a"), h("div.v", { style: "font-size:13px" }, fit.a_ci ? `${fmt(fit.a_ci[0], 4)}…${fmt(fit.a_ci[1], 4)}` : "—")),
        h("div.readout", h("div.k", "hysteresis"), h("div.v", fmt(c.hysteresis, 3)))));
      saveBtn.disabled = !canRun;
    }
  }
  async function loadHistory() {
    try {
      const page = await get("/api/sysid/experiments?limit=50");
      const items = Array.isArray(page) ? page : page.items;
      history.replaceChildren(...items.map((x) => {
        const tr = h("tr.selectable", h("td", String(x.id)), h("td", fmtTime(x.created_at)), h("td", x.kind), h("td", x.summary || ""));
        tr.addEventListener("click", async () => show(await get(`/api/sysid/experiments/${x.id}`)));
        return tr;
      }));
    } catch (e) { err.textContent = e.message; }
  }
  runBtn.addEventListener("click", async () => {
    err.textContent = ""; notice.textContent = "Running the experiment on the cell…"; runBtn.disabled = true;
    try {
      const exp = await post("/api/sysid/experiments", { kind: kind.value, level: level.value, contact: contact.checked });
      notice.textContent = `Experiment #${exp.id} done.`;
      show(exp);
      await loadHistory();
    } catch (e) { err.textContent = e.message; notice.textContent = ""; } finally { runBtn.disabled = false; }
  });
  saveBtn.addEventListener("click", async () => {
    err.textContent = "";
    try {
      const m = await post(`/api/sysid/experiments/${current.id}/save-compliance`, { name: saveName.value.trim() || `fit of experiment ${current.id}` });
      notice.textContent = `Saved compliance model #${m.id} (${m.name}).`;
    } catch (e) { err.textContent = e.message; }
  });
  await loadHistory();
  return () => {};
}
