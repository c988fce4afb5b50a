// Forms built from the JSON schemas the server publishes (pydantic models), with
// validation messages next to each field.
import { h } from "./dom.js";

function fieldType(prop) {
  if (prop.enum) return "enum";
  if (prop.const !== undefined) return "const";
  let t = prop.type;
  if (!t && prop.anyOf) {
    const nonNull = prop.anyOf.filter((p) => p.type !== "null");
    if (nonNull.length === 1) return fieldType({ ...nonNull[0], nullable: true });
  }
  if (Array.isArray(t)) t = t.find((x) => x !== "null");
  return t || "string";
}

function rangeText(p) {
  const lo = p.exclusiveMinimum !== undefined ? `> ${p.exclusiveMinimum}` : p.minimum !== undefined ? `≥ ${p.minimum}` : "";
  const hi = p.exclusiveMaximum !== undefined ? `< ${p.exclusiveMaximum}` : p.maximum !== undefined ? `≤ ${p.maximum}` : "";
  return [lo, hi].filter(Boolean).join(", ");
}

// schema: a pydantic JSON schema (object). Returns {el, values(), set(obj), showErrors(map, prefix), clearErrors()}
export function schemaForm(schema, initial = {}, { skip = ["kind"], onInput } = {}) {
  const props = schema.properties || {};
  const inputs = {};
  const errors = {};
  const el = h("div.schema-form");
  for (const [name, prop0] of Object.entries(props)) {
    if (skip.includes(name)) continue;
    const prop = prop0.anyOf ? { ...prop0, ...(prop0.anyOf.find((p) => p.type !== "null") || {}) } : prop0;
    const type = fieldType(prop0);
    if (type === "object" || type === "array") continue; // edited elsewhere (e.g. samples as text)
    const id = `f-${name}-${Math.random().toString(36).slice(2, 7)}`;
    const value = initial[name] !== undefined ? initial[name] : prop.default;
    let input;
    if (type === "boolean") {
      input = h("input", { type: "checkbox", id, name });
      input.checked = !!value;
    } else if (type === "enum") {
      input = h("select", { id, name }, ...prop.enum.map((v) => h("option", { value: v }, String(v))));
      if (value !== undefined) input.value = value;
    } else {
      input = h("input", { id, name, type: type === "number" || type === "integer" ? "number" : "text", step: type === "integer" ? "1" : "any" });
      if (value !== undefined && value !== null) input.value = value;
    }
    input.dataset.type = type;
    if (onInput) input.addEventListener("input", onInput);
    if (onInput) input.addEventListener("change", onInput);
    inputs[name] = input;
    errors[name] = h("div.field-error", { id: `${id}-err` });
    const hint = [prop.description, rangeText(prop)].filter(Boolean).join(" · ");
    el.append(h("div.field", h("label", { for: id }, prop.title || name, hint ? h("span.muted", ` — ${hint}`) : ""), input, errors[name]));
  }
  function values() {
    const out = {};
    for (const [name, input] of Object.entries(inputs)) {
      const t = input.dataset.type;
      if (t === "boolean") out[name] = input.checked;
      else if (t === "number" || t === "integer") {
        if (input.value === "") continue;
        out[name] = Number(input.value);
      } else if (input.value !== "") out[name] = input.value;
    }
    return out;
  }
  function set(obj) {
    for (const [name, v] of Object.entries(obj || {})) {
      const input = inputs[name];
      if (!input) continue;
      if (input.dataset.type === "boolean") input.checked = !!v; else input.value = v ?? "";
    }
  }
  function clearErrors() {
    for (const [n, e] of Object.entries(errors)) { e.textContent = ""; inputs[n].removeAttribute("aria-invalid"); }
  }
  // map: {"profile.amplitude": ["..."]}; prefix: "profile." strips to the field name
  function showErrors(map, prefix = "") {
    clearErrors();
    const rest = [];
    for (const [loc, msgs] of Object.entries(map)) {
      const parts = loc.startsWith(prefix) ? loc.slice(prefix.length).split(".") : [];
      const name = parts.find((p) => inputs[p]);
      if (name) { errors[name].textContent = msgs.join("; "); inputs[name].setAttribute("aria-invalid", "true"); }
      else rest.push(`${loc}: ${msgs.join("; ")}`);
    }
    return rest;
  }
  return { el, values, set, showErrors, clearErrors, inputs };
}
