// A minimal DOM for running service/dashboard/static/app.js under node (test helper, no browser):
// elements with attributes, children, text and listeners; fetch answered from a JSON map of path → body.
"use strict";
const fs = require("fs");
const [appPath, dataPath, hash] = process.argv.slice(2);
const data = JSON.parse(fs.readFileSync(dataPath, "utf8"));

class El {
  constructor(tag) { this.tagName = tag; this.attrs = {}; this.children = []; this._text = ""; this.listeners = {}; this.dataset = {}; this.hidden = false; this.value = ""; }
  setAttribute(k, v) { this.attrs[k] = String(v); }
  getAttribute(k) { return this.attrs[k]; }
  append(...cs) { for (const c of cs) this.children.push(typeof c === "string" ? { text: c } : c); }
  replaceChildren() { this.children = []; }
  addEventListener(ev, f) { this.listeners[ev] = f; }
  set textContent(v) { this._text = String(v); }
  get textContent() { return this._text + this.children.map((c) => (c instanceof El ? c.textContent : c.text)).join(""); }
  click() {}
  toJSON() { return { tag: this.tagName, attrs: this.attrs, text: this._text, children: this.children }; }
}
const byId = {};
for (const id of ["view", "nav", "period-from", "period-to", "signout"]) byId[id] = new El(id === "view" ? "main" : "x");
global.document = {
  body: new El("body"),
  getElementById: (id) => byId[id],
  createElement: (t) => new El(t),
  createElementNS: (_ns, t) => new El(t),
};
global.sessionStorage = { _d: { haulwise_token: "hwt_test" }, getItem(k) { return this._d[k] ?? null; }, setItem(k, v) { this._d[k] = v; }, removeItem(k) { delete this._d[k]; } };
global.location = { hash };
global.window = { addEventListener() {} };
global.URL = { createObjectURL: () => "blob:x", revokeObjectURL() {} };
global.URLSearchParams = URLSearchParams;
global.fetch = async (url) => {
  const path = url.split("?")[0];
  const body = data[path];
  if (body === undefined) return { ok: false, status: 404, statusText: "Not Found", json: async () => ({ message: path }) };
  return { ok: true, status: 200, json: async () => body, blob: async () => ({}) };
};
// images resolve at once
Object.defineProperty(El.prototype, "src", { set(v) { this.attrs.src = v; if (this.onload) this.onload(); } });
const src = fs.readFileSync(appPath, "utf8");
new Function(src)();
const done = () => document.body.dataset.ready === "1";
(async () => {
  for (let i = 0; i < 200 && !done(); i++) await new Promise((r) => setTimeout(r, 10));
  process.stdout.write(JSON.stringify({ view: document.body.dataset.view, dom: byId.view }));
})();
