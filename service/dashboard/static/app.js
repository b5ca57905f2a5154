/* Haulwise dashboard: a small single-page app over the JSON API.
 * The manager's token is kept in sessionStorage (cleared when the tab closes) and sent as a Bearer token;
 * every number shown comes from the API response, formatted only for display (data-value keeps the raw). */
"use strict";

const TOKEN_KEY = "haulwise_token";
const CHARTS = [
  ["state_a", "Accelerating, steady, slowing, stopped (% of engine time)"],
  ["state_b", "Braking, cruise, pedal, coasting (% of driving time)"],
  ["speed_pdf", "Speed (% of driving time)"], ["accel_pdf", "Acceleration (% of driving time)"],
  ["pedal_pdf", "Accelerator pedal (% of pedal time)"], ["speed_pedal", "Pedal by speed"],
  ["cruise_speed", "Cruise control use by speed"], ["cruise_accel", "Cruise control use by acceleration"],
  ["mass_pdf", "Gross mass of the trips"], ["fuel_trend", "Weekly fuel"],
];
const NOT_MEASURED = "not measured";
const view = document.getElementById("view");
const objectUrls = [];
let me = null;

function token() { return sessionStorage.getItem(TOKEN_KEY); }

function el(tag, attrs = {}, ...children) {
  const ns = ["svg", "polyline", "circle", "line", "text", "rect", "g", "title"].includes(tag)
    ? "http://www.w3.org/2000/svg" : null;
  const e = ns ? document.createElementNS(ns, tag) : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined) continue;
    if (k === "text") e.textContent = v; else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

/* a report Figure is {value, status, reason, unit}: missing → "not measured" (never 0); assumed/estimated marked */
function isFig(x) { return x !== null && typeof x === "object" && "status" in x && "value" in x; }
function val(x) { return isFig(x) ? x.value : x; }
function mark(x, text) {
  if (!isFig(x)) return text;
  if (x.status === "missing") return NOT_MEASURED;
  if (x.status === "assumed") return text + " (assumed)";
  if (x.status === "estimated") return "≈ " + text;
  return text;
}
function fmt(x, digits = 1, scale = 1) {
  const v = val(x);
  if (v === null || v === undefined) return isFig(x) ? NOT_MEASURED : "—";
  return mark(x, (Number(v) * scale).toFixed(digits));
}
function pct(x, digits = 0) {
  const v = val(x);
  if (v === null || v === undefined) return isFig(x) ? NOT_MEASURED : "—";
  return mark(x, (100 * v).toFixed(digits) + " %");
}
function why(x) { return isFig(x) && x.reason ? x.reason : null; }

function periodQuery() {
  const q = new URLSearchParams();
  const f = document.getElementById("period-from").value;
  const t = document.getElementById("period-to").value;
  if (f) q.set("from", f);
  if (t) q.set("to", t);
  return q;
}

async function api(path, params) {
  const q = params ? "?" + params.toString() : "";
  const r = await fetch(path + (q === "?" ? "" : q), { headers: { Authorization: "Bearer " + token() } });
  if (r.status === 401) { signOut(); throw new Error("your token is invalid or revoked; sign in again"); }
  if (!r.ok) {
    let msg = r.status + " " + r.statusText;
    try { msg = (await r.json()).message || msg; } catch (_) { /* not JSON */ }
    throw new Error(msg);
  }
  return r;
}
async function json(path, params) { return (await api(path, params)).json(); }

function ready(name) { document.body.dataset.view = name; document.body.dataset.ready = "1"; }
function busy() { document.body.dataset.ready = "0"; objectUrls.splice(0).forEach(URL.revokeObjectURL); view.replaceChildren(); }
function fail(err) { view.append(el("p", { class: "error", id: "error", text: String(err.message || err) })); ready("error"); }

function kpi(key, label, value, shown) {
  const v = val(value);
  return el("div", { class: "kpi", "data-key": key, "data-status": isFig(value) ? value.status : null, title: why(value) },
    el("div", { class: "label", text: label }),
    el("div", { class: "value", "data-value": v === null || v === undefined ? "" : String(v), text: shown }));
}
function cell(cls, x, shown) {
  const v = val(x);
  return el("td", { class: cls, "data-value": v === null || v === undefined ? "" : String(v),
    "data-status": isFig(x) ? x.status : null, title: why(x), text: shown });
}

/* ---------------------------------------------------------------- sign in */
function renderSignIn(message) {
  busy();
  document.getElementById("nav").hidden = true;
  const input = el("input", { id: "token", type: "password", placeholder: "hwt_…", autocomplete: "off" });
  const err = el("p", { id: "signin-error", class: "error", text: message || "" });
  const form = el("form", { class: "signin card", id: "signin-form" },
    el("h1", { text: "Sign in" }), el("p", { class: "muted", text: "Paste your fleet manager token." }),
    input, el("button", { type: "submit", id: "signin", text: "Sign in" }), err);
  form.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const tok = input.value.trim();
    const r = await fetch("/v1/me", { headers: { Authorization: "Bearer " + tok } });
    if (!r.ok) {
      let msg = r.status + " " + r.statusText;
      try { msg = (await r.json()).message || msg; } catch (_) { /* not JSON */ }
      err.textContent = "sign-in failed: " + msg;
      return;
    }
    sessionStorage.setItem(TOKEN_KEY, tok);
    me = await r.json();
    if (location.hash === "#/fleet") route(); else location.hash = "#/fleet";
  });
  view.append(form);
  ready("signin");
}

function signOut() { sessionStorage.removeItem(TOKEN_KEY); me = null; location.hash = "#/signin"; }

/* ---------------------------------------------------------------- fleet overview */
function trendSvg(weekly) {
  const W = 760, H = 220, P = 40;
  const pts = weekly.filter((w) => val(w.l_per_100km) !== null).map((w) => ({ ...w, l_per_100km: val(w.l_per_100km) }));
  const svg = el("svg", { id: "trend", width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: "img",
    "aria-label": "weekly fuel consumption" });
  if (!pts.length) {
    svg.append(el("text", { x: P, y: H / 2, text: weekly.length ? NOT_MEASURED + ": no fuel signal" : "no data" }));
    return svg;
  }
  const ys = pts.map((w) => w.l_per_100km);
  const lo = Math.min(...ys) * 0.95, hi = Math.max(...ys) * 1.05;
  const x = (i) => P + (pts.length === 1 ? (W - 2 * P) / 2 : (i * (W - 2 * P)) / (pts.length - 1));
  const y = (v) => H - P - ((v - lo) / (hi - lo || 1)) * (H - 2 * P);
  svg.append(el("polyline", { fill: "none", stroke: "#1f6feb", "stroke-width": 2,
    points: pts.map((w, i) => `${x(i)},${y(w.l_per_100km)}`).join(" ") }));
  pts.forEach((w, i) => {
    const c = el("circle", { cx: x(i), cy: y(w.l_per_100km), r: 4, fill: "#1f6feb", class: "week",
      "data-week": w.week, "data-value": String(w.l_per_100km) });
    c.append(el("title", { text: `${w.week}: ${fmt(w.l_per_100km)} L/100 km, ${w.n_trips} trips` }));
    svg.append(c);
    svg.append(el("text", { x: x(i), y: H - P + 16, "font-size": 10, "text-anchor": "middle", text: w.week.slice(5) }));
  });
  svg.append(el("text", { x: 4, y: y(hi / 1.05) + 4, "font-size": 10, text: fmt(hi / 1.05) }));
  svg.append(el("text", { x: 4, y: y(lo / 0.95) + 4, "font-size": 10, text: fmt(lo / 0.95) }));
  svg.append(el("text", { x: P, y: 14, "font-size": 11, text: "fleet L/100 km per week" }));
  return svg;
}

async function renderFleet() {
  busy();
  const fid = me.fleet_id;
  if (fid === null) { fail(new Error("this token is not bound to a fleet; use a fleet manager token")); return; }
  const rq = periodQuery();
  const sortBy = sessionStorage.getItem("haulwise_sort") || "adjusted_fuel";
  rq.set("sort", sortBy);
  const [rank, rep] = await Promise.all([json(`/v1/fleets/${fid}/ranking`, rq),
    json(`/v1/fleets/${fid}/report`, periodQuery())]);
  const f = rep.figures;
  view.append(el("h1", { id: "fleet-name", text: rep.subject.name || `Fleet ${fid}` }));
  if (!rep.has_data) view.append(el("p", { id: "no-data", class: "muted", text: rep.message }));
  view.append(el("div", { class: "kpis" },
    kpi("l_per_100km", "fleet L/100 km", rank.fleet_l_per_100km, fmt(rank.fleet_l_per_100km)),
    kpi("distance_km", "distance [km]", f.distance_km, fmt(f.distance_km, 0)),
    kpi("fuel_used_l", "fuel [L]", f.fuel_used_l, fmt(f.fuel_used_l, 0)),
    kpi("l_per_100tkm", "L/100 t·km", f.l_per_100tkm, fmt(f.l_per_100tkm, 2)),
    kpi("co2_kg", "CO2 [t]", f.co2_kg, fmt(f.co2_kg, 2, 1 / 1000)),
    kpi("idle_share", "idling (% of engine time)", f.idle_share, pct(f.idle_share)),
    kpi("n_trips", "trips", f.n_trips, String(f.n_trips))));
  view.append(el("h2", { text: sortBy === "score" ? "Drivers ranked on the driver score"
    : sortBy === "adjusted_score" ? "Drivers ranked on the difficulty-adjusted driver score (≈, estimated)"
    : "Drivers ranked on mass-and-route-adjusted fuel" }));
  const sortSel = el("select", { id: "sort" },
    el("option", { value: "adjusted_fuel", text: "rank by adjusted fuel" }), el("option", { value: "score", text: "rank by score" }),
    el("option", { value: "adjusted_score", text: "rank by difficulty-adjusted score" }));
  sortSel.value = sortBy;
  sortSel.addEventListener("change", () => { sessionStorage.setItem("haulwise_sort", sortSel.value); route(); });
  view.append(sortSel);
  view.append(el("p", { id: "comparability", class: "muted", text: rank.comparability.summary }));
  const tbody = el("tbody");
  for (const d of rank.drivers) {
    tbody.append(el("tr", { "data-driver-id": d.driver_id },
      el("td", { class: "rank", text: String(d.rank) }),
      el("td", { class: "name" }, el("a", { href: `#/driver/${d.driver_id}`, text: d.name })),
      cell("score", d.score, fmt(d.score, 0)),
      cell("score-change", d.score_change, val(d.score_change) === null ? "—"
        : (val(d.score_change) >= 0 ? "+" : "") + fmt(d.score_change, 0)),
      cell("adjusted-score", d.adjusted_score, val(d.adjusted_score) === null || val(d.adjusted_score) === undefined
        ? (isFig(d.adjusted_score) ? "not adjusted" : "—") : fmt(d.adjusted_score, 0)),
      cell("adjusted", d.adjusted_l_per_100km, fmt(d.adjusted_l_per_100km)),
      cell("l100", d.l_per_100km, fmt(d.l_per_100km)),
      cell("l100tkm", d.l_per_100tkm, fmt(d.l_per_100tkm, 2)),
      cell("mass", d.mean_mass_kg, fmt(d.mean_mass_kg, 1, 1 / 1000)),
      cell("urban", d.band_distance_share.urban, pct(d.band_distance_share.urban)),
      cell("distance", d.distance_km, fmt(d.distance_km, 0)),
      cell("cruise", d.cruise_share_time, pct(d.cruise_share_time)),
      cell("idle", d.idle_share, pct(d.idle_share)),
      cell("harsh-brake", d.harsh_brake_per_100km, fmt(d.harsh_brake_per_100km, 2))));
  }
  view.append(el("table", { id: "ranking" }, el("thead", {}, el("tr", {},
    ...["#", "driver", "score /100", "change", "difficulty-adjusted score (≈)", "adjusted L/100 km", "L/100 km", "L/100 t·km", "mean mass [t]", "urban (% of distance)",
      "distance [km]", "cruise (% of driving time)", "idling (% of engine time)", "harsh brakes /100 km"]
      .map((h) => el("th", { text: h })))), tbody));
  const exp = el("p", { id: "exports", class: "muted" }, "Download: ");
  for (const [what, path] of [["ranking", `/v1/fleets/${fid}/ranking`], ["fleet report", `/v1/fleets/${fid}/report`]]) {
    for (const fmtName of ["csv", "xlsx"]) {
      const a = el("a", { href: "#", "data-export": `${what}.${fmtName}`, text: `${what} (${fmtName.toUpperCase()})` });
      a.addEventListener("click", async (ev) => {
        ev.preventDefault();
        const q = periodQuery(); q.set("format", fmtName);
        const blob = await (await api(path, q)).blob();
        const url = URL.createObjectURL(blob); objectUrls.push(url);
        const dl = el("a", { href: url, download: `${what.replace(" ", "-")}.${fmtName}` }); dl.click();
      });
      exp.append(a, " ");
    }
  }
  view.append(exp);
  view.append(el("h2", { text: "Fuel trend" }), trendSvg(rep.weekly || []));
  ready("fleet");
}

/* ---------------------------------------------------------------- driver page */
async function fitSection(driverId) {
  /* the latest finished driver-model fit with its verdict: a failed fit never feeds a what-if */
  const box = el("div", { id: "driver-fit" });
  const fits = (await json(`/v1/drivers/${driverId}/fits`)).filter((f) => f.status === "done");
  if (!fits.length) { box.append(el("p", { class: "muted", id: "no-fit", text: "not fitted yet" })); return box; }
  const f = fits[0], r = f.result || {};
  const w = (r.fitted || []).map((k) => `${k} = ${Number(r.weights[k]).toPrecision(3)}`).join(", ");
  const iv = r.interval ? ` [${Number(r.interval.low).toPrecision(3)}, ${Number(r.interval.high).toPrecision(3)}]` : "";
  box.append(el("div", { class: "verdict", "data-verdict": f.verdict || "unassessed",
    text: `fit ${f.id} (${f.source}): ${w}${iv}, Γ = ${fmt(r.gamma, 4)} — ${f.verdict || "unassessed"}` }));
  for (const reason of f.reasons || []) box.append(el("div", { class: "muted reason", text: reason }));
  return box;
}

const SUB_LABELS = { anticipation: "anticipation (coasting instead of braking)", pedal_at_speed: "pedal at speed",
  cruise: "cruise control use", idling: "idling", harsh_events: "harsh accelerations and brakings", overspeed: "overspeed" };
function scoreSection(sc) {
  const box = el("div", { id: "score" });
  const ch = val(sc.change);
  box.append(el("h2", { text: "Driver score" }),
    el("div", { class: "kpis" },
      kpi("score", "score /100", sc.score, fmt(sc.score, 0)),
      kpi("score_change", "change vs previous period", sc.change,
        ch === null ? NOT_MEASURED : (ch >= 0 ? "+" : "") + fmt(sc.change, 0)),
      ...(sc.difficulty ? [kpi("adjusted_score", "adjusted for mass, urban share, stops /100", sc.difficulty.adjusted_score,
        val(sc.difficulty.adjusted_score) === null ? "not adjusted" : "≈ " + fmt(sc.difficulty.adjusted_score, 0))] : [])));
  if (sc.difficulty) {
    const d = sc.difficulty, inp = d.inputs || {};
    const parts = [inp.mass_t && val(inp.mass_t) !== null ? fmt(inp.mass_t, 1) + " t" : null,
      inp.urban_share && val(inp.urban_share) !== null ? pct(inp.urban_share, 0) + " urban" : null,
      inp.stops_per_km && val(inp.stops_per_km) !== null ? fmt(inp.stops_per_km, 2) + " stops/km" : null].filter((x) => x);
    box.append(el("p", { class: "muted", id: "difficulty", text: val(d.adjusted_score) === null
      ? `Not adjusted for difficulty: ${d.adjusted_score.reason}`
      : `Adjusted (estimated) to the fleet's average work from this driver's ${parts.join(", ")}; ${d.n_trips} trips.` }));
  }
  const tb = el("tbody");
  for (const [k, sub] of Object.entries(sc.sub_scores)) {
    const unit = sub.input.unit === "fraction" ? pct(sub.input, 1) : fmt(sub.input, 2) + " " + sub.input.unit;
    tb.append(el("tr", { "data-sub": k }, el("td", { text: SUB_LABELS[k] || k }), cell("sub-score", sub.score, fmt(sub.score, 0)),
      el("td", { text: unit }), el("td", { class: "muted", text: sub.description })));
  }
  for (const [k, why] of Object.entries(sc.left_out || {})) {
    tb.append(el("tr", { "data-sub": k, class: "left-out" }, el("td", { text: SUB_LABELS[k] || k }),
      el("td", { text: NOT_MEASURED }), el("td", { text: "" }), el("td", { class: "muted", text: `left out of the score: ${why}` })));
  }
  box.append(el("table", { id: "sub-scores" }, el("thead", {}, el("tr", {},
    ...["part", "score", "measured", "how"].map((h) => el("th", { text: h })))), tb));
  return box;
}

function massFig(m) {
  return { value: m.mean_kg, status: m.mean_kg === null ? "missing" : m.status, reason: m.reason, unit: "kg" };
}

async function loadChart(img, driverId, name) {
  const r = await api(`/v1/drivers/${driverId}/charts/${name}.png`, periodQuery());
  const url = URL.createObjectURL(await r.blob());
  objectUrls.push(url);
  await new Promise((res) => { img.onload = res; img.onerror = res; img.src = url; });
  img.dataset.loaded = "1";
}

async function renderDriver(id) {
  busy();
  const rep = await json(`/v1/drivers/${id}/report`, periodQuery());
  const f = rep.figures;
  view.append(el("h1", { id: "driver-name", text: rep.subject.name }));
  if (!rep.has_data) view.append(el("p", { id: "no-data", class: "muted", text: rep.message }));
  view.append(el("div", { class: "kpis" },
    kpi("distance_km", "distance [km]", f.distance_km, fmt(f.distance_km)),
    kpi("fuel_used_l", "fuel [L]", f.fuel_used_l, fmt(f.fuel_used_l)),
    kpi("l_per_100km", "L/100 km", f.l_per_100km, fmt(f.l_per_100km)),
    kpi("adjusted_l_per_100km", "adjusted L/100 km", rep.adjusted_l_per_100km, fmt(rep.adjusted_l_per_100km)),
    kpi("l_per_100tkm", "L/100 t·km", f.l_per_100tkm, fmt(f.l_per_100tkm, 2)),
    kpi("co2_kg", "CO2 [kg]", f.co2_kg, fmt(f.co2_kg, 0)),
    kpi("idle_share", "idling (% of engine time)", f.idle_share, pct(f.idle_share)),
    kpi("cruise_share_time", "cruise (% of driving time)", f.cruise_share_time, pct(f.cruise_share_time)),
    kpi("harsh_brake_per_100km", "harsh brakes /100 km", f.harsh_brake_per_100km, fmt(f.harsh_brake_per_100km, 2)),
    kpi("harsh_accel_per_100km", "harsh accelerations /100 km", f.harsh_accel_per_100km, fmt(f.harsh_accel_per_100km, 2)),
    kpi("mean_mass_kg", "mean gross mass [t]", massFig(f.mass), fmt(massFig(f.mass), 1, 1 / 1000))));
  if (rep.score) view.append(scoreSection(rep.score));
  view.append(el("h2", { text: "Coaching" }));
  const list = el("div", { id: "findings" });
  const measured = [["cruise control", f.cruise_share_time], ["pedal at speed", f.high_pedal_high_speed_share],
    ["idling", f.idle_share]].filter(([, x]) => val(x) !== null).map(([n]) => n);
  const unmeasured = [["cruise control", f.cruise_share_time], ["pedal at speed", f.high_pedal_high_speed_share],
    ["idling", f.idle_share]].filter(([, x]) => val(x) === null).map(([n]) => n);
  if (!rep.findings.length) {
    const text = measured.length
      ? `No coaching items: at or better than the fleet median on ${measured.join(", ")}.`
      : "No coaching items: the signals they need were not measured.";
    list.append(el("p", { class: "muted", id: "no-findings", text }));
  }
  if (unmeasured.length) list.append(el("p", { class: "muted", id: "not-coached", text: `Not coached (${NOT_MEASURED}): ${unmeasured.join(", ")}.` }));
  for (const x of rep.findings) {
    list.append(el("div", { class: "finding", "data-kind": x.kind },
      el("div", { class: "message", text: x.message }),
      el("div", { class: "saving", "data-value": String(x.saving_l_per_1000km),
        text: `estimated saving ${fmt(x.saving_l_per_1000km)} L per 1,000 km` }),
      el("div", { class: "muted", text: x.evidence.method || "" })));
  }
  view.append(list);
  view.append(el("h2", { text: "Driver model" }));
  view.append(await fitSection(id));
  view.append(el("h2", { text: "Charts" }));
  const grid = el("div", { class: "charts" });
  const loads = [];
  for (const [name, title] of CHARTS) {
    const img = el("img", { alt: title, "data-chart": name });
    grid.append(el("figure", {}, img, el("figcaption", { class: "muted", text: title })));
    loads.push(loadChart(img, id, name));
  }
  view.append(grid);
  view.append(el("h2", { text: "Trips" }));
  const q = periodQuery();
  q.set("driver", String(id));
  q.set("limit", "50");
  const trips = await json("/v1/trips", q);
  const ul = el("ul", { id: "trips" });
  for (const t of trips) ul.append(el("li", {}, el("a", { href: `#/trip/${t.id}`, "data-trip-id": t.id, text: `${t.code} (${t.start.slice(0, 16).replace("T", " ")})` })));
  if (!trips.length) ul.append(el("li", { class: "muted", text: "no trips" }));
  view.append(ul);
  await Promise.all(loads);
  ready("driver");
}

/* ---------------------------------------------------------------- trip page */
function every(arr, n) { const k = Math.max(1, Math.ceil(arr.length / n)); return arr.filter((_, i) => i % k === 0); }

function mapSvg(lat, lon, junctions) {
  const W = 560, H = 420, P = 20;
  const svg = el("svg", { id: "map", width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": "GPS track" });
  if (!lat.length) { svg.append(el("text", { x: P, y: H / 2, text: "no GPS samples" })); return svg; }
  const c = Math.cos((lat.reduce((a, b) => a + b, 0) / lat.length) * Math.PI / 180);  // equirectangular, local
  const xs = lon.map((v) => v * c), ys = lat;
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const s = Math.min((W - 2 * P) / (x1 - x0 || 1e-9), (H - 2 * P) / (y1 - y0 || 1e-9));
  const px = (lo) => P + (lo * c - x0) * s, py = (la) => H - P - (la - y0) * s;
  svg.append(el("polyline", { id: "track", fill: "none", stroke: "#1f6feb", "stroke-width": 2,
    "data-points": String(lat.length), points: lat.map((la, i) => `${px(lon[i]).toFixed(1)},${py(la).toFixed(1)}`).join(" ") }));
  svg.append(el("circle", { cx: px(lon[0]), cy: py(lat[0]), r: 6, fill: "#2da44e" }, el("title", { text: "start" })));
  for (const j of junctions) {
    if (j.lat_deg === null || j.lon_deg === null) continue;
    svg.append(el("circle", { class: "junction", cx: px(j.lon_deg), cy: py(j.lat_deg), r: 5, fill: "#d1242f", "fill-opacity": 0.8 },
      el("title", { text: `${j.kind || "junction"} at ${fmt(j.speed_mps, 0, 3.6)} km/h` })));
  }
  const km = (1000 * s) / 111320;  // scale bar: 1 km in px (1° of latitude ≈ 111.32 km)
  svg.append(el("line", { x1: P, y1: H - 8, x2: P + km, y2: H - 8, stroke: "#000", "stroke-width": 2 }));
  svg.append(el("text", { x: P + 4 + km, y: H - 4, "font-size": 10, text: "1 km" }));
  return svg;
}

function seriesSvg(id, t, v, label, unit, marks = []) {
  /* a time series with km/h (or %) on the y axis and minutes on the x axis; marks: [{t, cls, title}] */
  const W = 560, H = 220, P = 44;
  const svg = el("svg", { id, width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": label });
  if (!t.length) { svg.append(el("text", { x: P, y: H / 2, class: "not-measured", text: `${label}: ${NOT_MEASURED}` })); return svg; }
  const t0 = t[0], t1 = t[t.length - 1], top = Math.max(...v.filter(Number.isFinite), 1e-9);
  const step = top > 60 ? 20 : top > 20 ? 10 : 5, hi = Math.ceil(top / step) * step;
  const x = (tt) => P + ((tt - t0) / (t1 - t0 || 1)) * (W - 2 * P), y = (vv) => H - P - (vv / hi) * (H - 2 * P);
  const axis = el("g", { class: "axis" });
  for (let k = 0; k <= hi; k += step) {
    axis.append(el("line", { x1: P, x2: W - P, y1: y(k), y2: y(k), stroke: "#e5e9ee" }));
    axis.append(el("text", { class: "y-tick", x: P - 4, y: y(k) + 3, "font-size": 10, "text-anchor": "end", text: String(k) }));
  }
  const mins = (t1 - t0) / 60, ms = mins > 60 ? 15 : mins > 20 ? 10 : mins > 5 ? 2 : 1;
  for (let m = 0; m <= mins; m += ms) {
    axis.append(el("text", { class: "x-tick", x: x(t0 + 60 * m), y: H - P + 14, "font-size": 10, "text-anchor": "middle", text: String(m) }));
  }
  axis.append(el("text", { class: "y-label", x: 4, y: 14, "font-size": 11, text: `${label} [${unit}]` }));
  axis.append(el("text", { class: "x-label", x: W - P, y: H - 6, "font-size": 10, "text-anchor": "end", text: "time [min]" }));
  svg.append(axis);
  svg.append(el("polyline", { fill: "none", stroke: "#1f6feb", "stroke-width": 1, "data-points": String(t.length),
    points: t.map((tt, i) => `${x(tt).toFixed(1)},${y(v[i]).toFixed(1)}`).join(" ") }));
  for (const mk of marks) {
    svg.append(el("line", { class: mk.cls, x1: x(mk.t), x2: x(mk.t), y1: P, y2: H - P, stroke: "#d1242f", "stroke-dasharray": "2 2" },
      el("title", { text: mk.title })));
  }
  return svg;
}

const EVENT_LABEL = { harsh_brake: "harsh braking", harsh_accel: "harsh acceleration" };
function localTime(iso) { return iso.slice(0, 16).replace("T", " "); }

function drawRoads(map, box, roads) {
  /* the roads of the fleet's OSM extract, under everything else (the map without basemap tiles) */
  const major = new Set(["motorway", "trunk", "primary", "motorway_link", "trunk_link"]);
  for (const r of roads) {
    L.polyline(r.lat.map((la, i) => [la, r.lon[i]]), { className: `road ${r.highway}`, color: "#8c959f",
      weight: major.has(r.highway) ? 3 : 1.5, opacity: 0.8, interactive: false }).addTo(map).bringToBack();
  }
  box.dataset.roads = String(roads.length);
}

//: tile errors before any tile loaded after which the map falls back to the fleet's roads
const TILE_ERRORS_FALLBACK = 3;

function leafletMap(track, junctions, harsh, geofences, tiles, tripId) {
  /* the track on a basemap (Leaflet, vendored); without tiles — switched off, or failing to load — the track,
   * events and the fleet's imported roundabouts/geofences still draw, over the roads of its OSM extract */
  const box = el("div", { id: "map", class: "map", "data-tiles": tiles.tile_url ? "1" : "0" });
  const n = track.lat.length;
  box.dataset.points = String(n);
  if (!n) { box.append(el("p", { class: "muted", id: "no-gps", text: "no GPS samples" })); return { box, draw() {} }; }
  return { box, draw() {
    const pts = track.lat.map((la, i) => [la, track.lon[i]]);
    const map = L.map(box, { preferCanvas: false, attributionControl: Boolean(tiles.tile_url) });
    map.fitBounds(L.latLngBounds(pts), { padding: [20, 20] });  // a view before any layer is added
    if (tiles.tile_url) {
      const layer = L.tileLayer(tiles.tile_url, { maxZoom: 19, attribution: tiles.attribution || "" }).addTo(map);
      let loaded = 0, errors = 0, fellBack = false;
      layer.on("tileload", () => { loaded += 1; });
      layer.on("tileerror", async () => {  // an unreachable tile server: draw the fleet's roads instead
        errors += 1;
        if (fellBack || loaded || errors < TILE_ERRORS_FALLBACK) return;
        fellBack = true;
        box.dataset.tilesFailed = "1";
        const note = document.getElementById("map-note");
        try {
          const doc = await json(`/v1/trips/${tripId}/roads`);
          drawRoads(map, box, doc.roads);
          if (note) note.textContent = "the basemap tiles could not be loaded: the track is drawn on "
            + (doc.roads.length ? `the roads of the fleet's OSM extract (${doc.road_map})` : "a plain background");
        } catch (err) {
          box.dataset.roads = "0";
          if (note) note.textContent = "the basemap tiles could not be loaded: " + String(err.message || err);
        }
      });
    } else drawRoads(map, box, tiles.roads || []);  // no tiles: the fleet's roads, if there is an extract
    for (const g of geofences) {
      L.geoJSON(g.geojson, { style: { className: "geofence", color: "#8250df", weight: 3, opacity: 0.7 },
        pointToLayer: (_, ll) => L.circleMarker(ll, { radius: 2, className: "geofence" }) })
        .bindTooltip(g.name).addTo(map);
    }
    const line = L.polyline(pts, { className: "track", color: "#1f6feb", weight: 4 }).addTo(map);
    L.circleMarker(pts[0], { className: "start", radius: 7, color: "#2da44e", fillOpacity: 0.9 }).bindTooltip("start").addTo(map);
    L.circleMarker(pts[n - 1], { className: "end", radius: 7, color: "#24292f", fillOpacity: 0.9 }).bindTooltip("end").addTo(map);
    for (const j of junctions) {
      if (j.lat_deg === null || j.lon_deg === null) continue;
      const kind = j.kind === "roundabout" ? "roundabout" : "junction";
      L.circleMarker([j.lat_deg, j.lon_deg], { className: `event junction ${kind}`, radius: 6, color: "#bf8700", fillOpacity: 0.8 })
        .bindTooltip(`${kind} at ${fmt(j.speed_mps, 0, 3.6)} km/h`).addTo(map);
    }
    for (const h of harsh) {
      if (h.lat_deg === null || h.lon_deg === null) continue;
      L.circleMarker([h.lat_deg, h.lon_deg], { className: `event harsh ${h.kind}`, radius: 6, color: "#d1242f", fillOpacity: 0.9 })
        .bindTooltip(`${EVENT_LABEL[h.kind]}: ${fmt(h.peak_mps2, 1)} m/s²`).addTo(map);
    }
    const path = line.getElement();
    if (path) path.setAttribute("data-points", String(n));
    L.control.scale({ imperial: false }).addTo(map);
  } };
}

function statesTable(res) {
  const tb = el("tbody");
  for (const [group, states] of [["A", res.state_a], ["B", res.state_b]]) {
    for (const [k, v] of Object.entries(states || {})) {
      tb.append(el("tr", { "data-state": k }, el("td", { text: group }), el("td", { text: k }),
        el("td", { class: "share", "data-value": v.share === null ? "" : String(v.share),
          text: v.share === null || v.share === undefined ? NOT_MEASURED : pct(v.share, 1) })));
    }
  }
  return el("table", { id: "trip-states" }, el("thead", {}, el("tr", {},
    ...["group", "state", "share"].map((h) => el("th", { text: h })))), tb);
}

async function renderTrip(id) {
  busy();
  const [trip, res, tr] = await Promise.all([json(`/v1/trips/${id}`), json(`/v1/trips/${id}/results`),
    json(`/v1/trips/${id}/track`, new URLSearchParams({ max_points: "1500" }))]);
  let geofences = [];
  try { geofences = await json("/v1/geofences"); } catch (_) { /* no geofences for this token: track only */ }
  view.append(el("h1", { id: "trip-code", text: `Trip ${trip.code}` }));
  view.append(el("p", { id: "trip-who" },
    "Driver ", tr.driver_id === null ? el("span", { id: "trip-driver", text: "not assigned" })
      : el("a", { id: "trip-driver", href: `#/driver/${tr.driver_id}`, text: tr.driver || `driver ${tr.driver_id}` }),
    " · truck ", el("span", { id: "trip-truck", text: tr.truck }),
    " · ", el("span", { id: "trip-start", "data-value": tr.start_local, text: localTime(tr.start_local) }),
    " – ", el("span", { id: "trip-end", "data-value": tr.end_local, text: localTime(tr.end_local) }),
    el("span", { class: "muted", id: "trip-tz", text: ` (${tr.time_zone})` })));
  const sm = res.summary || {};
  if (res.status !== "done") view.append(el("p", { class: "muted", id: "trip-pending", text: res.message }));
  const fuel = (k) => (res.status === "done" && (sm[k] === null || sm[k] === undefined)
    ? { value: null, status: "missing", reason: "no fuel signal" } : sm[k]);
  const nBrake = tr.harsh_events.filter((h) => h.kind === "harsh_brake").length;
  const nAccel = tr.harsh_events.length - nBrake;
  view.append(el("div", { class: "kpis" },
    kpi("distance_m", "distance [km]", sm.distance_m, fmt(sm.distance_m / 1000, 2)),
    kpi("duration_s", "duration [min]", tr.duration_s, fmt(tr.duration_s / 60, 0)),
    kpi("fuel_used_l", "fuel [L]", fuel("fuel_used_l"), isFig(fuel("fuel_used_l")) ? NOT_MEASURED : fmt(sm.fuel_used_l, 2)),
    kpi("l_per_100km", "L/100 km", fuel("l_per_100km"), isFig(fuel("l_per_100km")) ? NOT_MEASURED : fmt(sm.l_per_100km)),
    kpi("mass_kg", "gross mass [t]", res.mass || sm.mass_kg,
      res.mass ? fmt(res.mass, 1, 0.001) : (sm.mass_kg === null || sm.mass_kg === undefined ? "—" : (sm.mass_kg / 1000).toFixed(1))),
    kpi("junctions", "junction events", res.junction_count || (res.junctions || []).length,
      res.junction_count ? fmt(res.junction_count, 0) : String((res.junctions || []).length)),
    kpi("harsh_brakes", "harsh brakings", nBrake, String(nBrake)),
    kpi("harsh_accels", "harsh accelerations", nAccel, String(nAccel))));
  const srcLabel = { wheel_speed: "speed (wheel)", gps_speed: "speed (GPS)" }[tr.speed_source] || "speed";
  const marks = tr.harsh_events.map((h) => ({ t: h.t_s, cls: `harsh ${h.kind}`, title: EVENT_LABEL[h.kind] }));
  const m = leafletMap(tr.track, res.junctions || [], tr.harsh_events, geofences, tr.map, id);
  const haveLeaflet = typeof L !== "undefined";
  const mapBox = haveLeaflet ? m.box
    : mapSvg(tr.track.lat, tr.track.lon, res.junctions || []);
  view.append(el("div", { class: "row" },
    el("div", {}, el("h2", { text: "Route, junctions and harsh events" }), mapBox,
      el("p", { class: "muted", id: "map-note", text: tr.map.tile_url ? "" : "no basemap tiles (map_tile_url is empty): the track is drawn on "
        + ((tr.map.roads || []).length ? "the roads of the fleet's OSM extract" : "a plain background")
        + (geofences.length ? " with the fleet's imported roundabouts and geofences" : "") })),
    el("div", {}, el("h2", { text: "Speed" }),
      seriesSvg("speed-plot", tr.speed_kmh.t, tr.speed_kmh.v, srcLabel, "km/h", marks),
      el("h2", { text: "Accelerator pedal" }),
      tr.accel_pedal_pct ? seriesSvg("pedal-plot", tr.accel_pedal_pct.t, tr.accel_pedal_pct.v, "accelerator pedal", "%")
        : seriesSvg("pedal-plot", [], [], "accelerator pedal", "%"))));
  if (haveLeaflet) m.draw();
  view.append(el("h2", { text: "Driving states (% of time)" }), statesTable(res));
  ready("trip");
}

/* ---------------------------------------------------------------- roundabouts */
async function renderRoundabouts() {
  busy();
  view.append(el("h1", { text: "Roundabouts" }));
  const rep = await json(`/v1/fleets/${me.fleet_id}/report`, periodQuery());
  const r = rep.roundabouts;
  if (!r.available || !r.rows.length) {
    view.append(el("p", { id: "roundabouts-message", class: "muted", text: r.message || "no roundabout analysis yet" }));
  } else {
    /* per roundabout (its most frequent route) and driver, with 95 % intervals */
    const cols = [["name", "roundabout", (x) => x.name], ["route", "route", (x) => `${x.entry_gate} → ${x.exit_gate}`],
      ["driver", "driver", (x) => x.driver], ["n_passes", "passes", (x) => String(x.n_passes)],
      ["cruise", "cruise (% of distance)", (x) => x.cruise_pct_mean === null ? NOT_MEASURED
        : `${fmt(x.cruise_pct_mean, 0)} % (${fmt(x.cruise_pct_ci_low, 0)}–${fmt(x.cruise_pct_ci_high, 0)})`],
      ["fuel", "fuel per pass [L]", (x) => x.fuel_mean_l === null ? NOT_MEASURED
        : `${fmt(x.fuel_mean_l, 2)} (${fmt(x.fuel_ci_low_l, 2)}–${fmt(x.fuel_ci_high_l, 2)})`],
      ["fuel_diff", "fuel vs reference driver", (x) => x.fuel_diff_mean_pct === null ? "—" : `${fmt(x.fuel_diff_mean_pct, 0)} %`],
      ["time", "typical time [s]", (x) => fmt(x.time_typical_s, 0)]];
    const tb = el("tbody");
    for (const row of r.rows) {
      tb.append(el("tr", { "data-geofence-id": row.geofence_id, "data-driver": row.driver },
        ...cols.map(([cls, , f]) => el("td", { class: cls, text: f(row) }))));
    }
    view.append(el("table", { id: "roundabouts" },
      el("thead", {}, el("tr", {}, ...cols.map(([, h]) => el("th", { text: h })))), tb));
  }
  ready("roundabouts");
}

/* ---------------------------------------------------------------- routing */
async function route() {
  const h = location.hash || "#/fleet";
  if (!token()) { renderSignIn(); return; }
  try {
    if (!me) me = await json("/v1/me");
    document.getElementById("nav").hidden = false;
    let m;
    if (h === "#/signin") renderSignIn();
    else if ((m = h.match(/^#\/driver\/(\d+)$/))) await renderDriver(m[1]);
    else if ((m = h.match(/^#\/trip\/(\d+)$/))) await renderTrip(m[1]);
    else if (h === "#/roundabouts") await renderRoundabouts();
    else await renderFleet();
  } catch (e) {
    if (!token()) renderSignIn(e.message); else fail(e);
  }
}

document.getElementById("signout").addEventListener("click", () => { signOut(); renderSignIn(); });
for (const id of ["period-from", "period-to"]) document.getElementById(id).addEventListener("change", route);
window.addEventListener("hashchange", route);
route();
