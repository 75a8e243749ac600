// mapof fleet map: one page, no build step, nothing fetched from elsewhere.
// The server sends local metres (x east, y north of the fleet origin); commands are requests
// the server signs: no key is ever here.
"use strict";
const SVGNS = "http://www.w3.org/2000/svg";
const TRAIL_POINTS = 300;
const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token") || "";
let hello = null, frame = null, ws = null, requestId = 0, selected = null;
const trails = new Map();           // uav_id -> [[x, y], ...]
const pendingObstacles = [];         // [{x_m, y_m, radius_m}]
let view = null;                     // {cx, cy, s} metres -> pixels

function el(tag, attrs, parent) {
  const node = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs || {})) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}
function fmt(v, digits) { return v === null || v === undefined ? "-" : Number(v).toFixed(digits); }

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${scheme}://${location.host}/ws?token=${encodeURIComponent(token)}`);
  ws.onopen = () => { $("link").textContent = "live"; $("link").className = "good"; };
  ws.onclose = () => {
    $("link").textContent = "disconnected: retrying"; $("link").className = "bad";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (event) => {
    const message = JSON.parse(event.data);
    if (message.type === "hello") { hello = message; showHello(); }
    else if (message.type === "frame") { frame = message; render(); }
  };
}

function showHello() {
  $("fleet").textContent = hello.fleet;
  const o = hello.origin;
  $("origin").textContent = o ? `origin ${o.lat_deg.toFixed(7)}, ${o.lon_deg.toFixed(7)}, ` +
    `${o.alt_amsl_m.toFixed(1)} m AMSL (${hello.origin_source})` : "origin: waiting for a drone";
}

function send(request) {
  request.type = "command";
  request.request_id = ++requestId;
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(request));
}
function targets() {
  const value = $("target").value;
  return value === "all" ? "all" : [value];
}

// --------------------------------------------------------------------------- view
function extent() {
  const xs = [0], ys = [0];
  for (const d of frame.drones) if (d.x_m !== undefined) {
    const r = (d.status && d.status.r_d_m) || d.radius_m;
    xs.push(d.x_m - r, d.x_m + r); ys.push(d.y_m - r, d.y_m + r);
    const g = d.status && d.status.goal; if (g) { xs.push(g.x_m); ys.push(g.y_m); }
    for (const w of (d.status && d.status.mission_waypoints) || []) { xs.push(w.x_m); ys.push(w.y_m); }
  }
  for (const o of frame.obstacles.concat(pendingObstacles)) if (o.x_m !== undefined) {
    xs.push(o.x_m - o.radius_m, o.x_m + o.radius_m); ys.push(o.y_m - o.radius_m, o.y_m + o.radius_m);
  }
  return [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
}
function fit() {
  const box = $("map").getBoundingClientRect();
  const [x0, x1, y0, y1] = extent();
  const span = Math.max(x1 - x0, y1 - y0, 10) * 1.25;
  const s = Math.min(box.width, box.height) / span;
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  // Refit only when something leaves the view or the scale changes by > 30 %.
  const inside = view && view.w === box.width && view.h === box.height &&
    fromPx(0, 0)[0] <= x0 && fromPx(view.w, 0)[0] >= x1 &&
    fromPx(0, view.h)[1] <= y0 && fromPx(0, 0)[1] >= y1;
  if (!inside || Math.abs(Math.log(view.s / s)) > 0.26) {
    view = { cx, cy, s, w: box.width, h: box.height };
  }
}
function px(x, y) { return [view.w / 2 + (x - view.cx) * view.s, view.h / 2 - (y - view.cy) * view.s]; }
function fromPx(u, v) { return [view.cx + (u - view.w / 2) / view.s, view.cy - (v - view.h / 2) / view.s]; }

function niceStep(metres) {
  const p = Math.pow(10, Math.floor(Math.log10(metres)));
  for (const m of [1, 2, 5, 10]) if (m * p >= metres) return m * p;
  return 10 * p;
}
function drawGrid() {
  const grid = $("grid"); grid.replaceChildren();
  const step = niceStep(80 / view.s);
  const [x0, y1] = fromPx(0, 0), [x1, y0] = fromPx(view.w, view.h);
  for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
    const [u] = px(x, 0);
    el("line", { x1: u, x2: u, y1: 0, y2: view.h, class: x === 0 ? "grid-axis" : "grid-line" }, grid);
    el("text", { x: u + 2, y: view.h - 4, class: "label" }, grid).textContent = `${fmt(x, 0)} E`;
  }
  for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
    const [, v] = px(0, y);
    el("line", { x1: 0, x2: view.w, y1: v, y2: v, class: y === 0 ? "grid-axis" : "grid-line" }, grid);
    el("text", { x: 2, y: v - 2, class: "label" }, grid).textContent = `${fmt(y, 0)} N`;
  }
  const bar = $("scalebar"); bar.replaceChildren();
  const length = niceStep(120 / view.s), w = length * view.s;
  el("rect", { x: view.w - 20 - w, y: view.h - 30, width: w, height: 5, fill: "#222" }, bar);
  el("text", { x: view.w - 20 - w, y: view.h - 34, class: "label" }, bar).textContent = `${length} m`;
  el("text", { x: view.w - 60, y: 16, class: "label" }, bar).textContent = "N ↑  E →";
}
function drawTiles() {
  const layer = $("tiles"); layer.replaceChildren();
  if (!hello || !hello.tile_url_template || !hello.scale || !hello.origin) return;
  const o = hello.origin, sc = hello.scale;
  const z = Math.max(0, Math.min(20, Math.round(Math.log2(
    view.s * 40075016 * Math.cos(o.lat_deg * Math.PI / 180) / 256))));
  const n = Math.pow(2, z);
  const lonOf = (x) => x / n * 360 - 180;
  const latOf = (y) => Math.atan(Math.sinh(Math.PI * (1 - 2 * y / n))) * 180 / Math.PI;
  const tileX = (lon) => Math.floor((lon + 180) / 360 * n);
  const tileY = (lat) => Math.floor((1 - Math.asinh(Math.tan(lat * Math.PI / 180)) / Math.PI) / 2 * n);
  const [x0, y1] = fromPx(0, 0), [x1, y0] = fromPx(view.w, view.h);
  const lon0 = o.lon_deg + x0 / sc.m_per_deg_east, lon1 = o.lon_deg + x1 / sc.m_per_deg_east;
  const lat0 = o.lat_deg + y0 / sc.m_per_deg_north, lat1 = o.lat_deg + y1 / sc.m_per_deg_north;
  for (let tx = tileX(lon0); tx <= tileX(lon1) && tx - tileX(lon0) < 16; tx++) {
    for (let ty = tileY(lat1); ty <= tileY(lat0) && ty - tileY(lat1) < 16; ty++) {
      const [u0, v0] = px((lonOf(tx) - o.lon_deg) * sc.m_per_deg_east, (latOf(ty) - o.lat_deg) * sc.m_per_deg_north);
      const [u1, v1] = px((lonOf(tx + 1) - o.lon_deg) * sc.m_per_deg_east, (latOf(ty + 1) - o.lat_deg) * sc.m_per_deg_north);
      const href = hello.tile_url_template.replace("{z}", z).replace("{x}", tx).replace("{y}", ty);
      el("image", { href, x: u0, y: v0, width: u1 - u0 + 0.5, height: v1 - v0 + 0.5, opacity: 0.6,
        preserveAspectRatio: "none" }, layer);
    }
  }
}

function circle(parent, x, y, r, cls) {
  const [u, v] = px(x, y);
  return el("circle", { cx: u, cy: v, r: Math.max(r * view.s, 1), class: cls }, parent);
}

function render() {
  fit(); drawTiles(); drawGrid();
  const obstacles = $("obstacles"); obstacles.replaceChildren();
  frame.obstacles.forEach((o, i) => {
    if (o.x_m === undefined) return;
    const c = circle(obstacles, o.x_m, o.y_m, o.radius_m, "obstacle");
    c.setAttribute("data-x-m", o.x_m); c.setAttribute("data-y-m", o.y_m);
    c.setAttribute("data-obstacle", i);
    const rm = frame.drones.find((d) => d.status && d.status.r_m_m);
    if (rm) circle(obstacles, o.x_m, o.y_m, o.radius_m + rm.status.r_m_m, "obstacle-rm");
  });
  for (const o of pendingObstacles) circle(obstacles, o.x_m, o.y_m, o.radius_m, "pending");
  $("pending").textContent = pendingObstacles.length ? `${pendingObstacles.length} pending` : "";

  const goals = $("goals"); goals.replaceChildren();
  const dronesLayer = $("drones"); dronesLayer.replaceChildren();
  const trailLayer = $("trails"); trailLayer.replaceChildren();
  const select = $("target");
  for (const d of frame.drones) {
    if (![...select.options].some((o) => o.value === d.uav_id)) {
      const option = document.createElement("option");
      option.value = option.textContent = d.uav_id; select.appendChild(option);
    }
    if (d.x_m === undefined) continue;
    const trail = trails.get(d.uav_id) || [];
    const last = trail[trail.length - 1];
    if (!last || Math.hypot(last[0] - d.x_m, last[1] - d.y_m) > 0.1) trail.push([d.x_m, d.y_m]);
    if (trail.length > TRAIL_POINTS) trail.shift();
    trails.set(d.uav_id, trail);
    el("polyline", { points: trail.map(([x, y]) => px(x, y).join(",")).join(" "), class: "trail" }, trailLayer);
    const st = d.status || {};
    if (st.goal) {
      const [u, v] = px(st.goal.x_m, st.goal.y_m);
      el("path", { d: `M${u - 6},${v - 6}L${u + 6},${v + 6}M${u - 6},${v + 6}L${u + 6},${v - 6}`, class: "goal", "data-goal-of": d.uav_id, "data-x-m": st.goal.x_m, "data-y-m": st.goal.y_m }, goals);
      el("text", { x: u + 7, y: v - 4, class: "label" }, goals).textContent = `goal ${d.uav_id}`;
    }
    drawMission(goals, d.uav_id, st);
    for (const key of ["waypoints", "route"]) {
      if (Array.isArray(st[key])) st[key].forEach((w, i) => {
        if (w && typeof w.x_m === "number") {
          const [u, v] = px(w.x_m, w.y_m);
          el("rect", { x: u - 3, y: v - 3, width: 6, height: 6, class: "goal", "data-waypoint-of": d.uav_id,
            "data-x-m": w.x_m, "data-y-m": w.y_m }, goals);
          if (st[key].length <= 12) el("text", { x: u + 5, y: v + 4, class: "label" }, goals).textContent = `${i + 1}`;
        }
      });
    }
    if (st.temporary_target) {
      const [u, v] = px(st.temporary_target.x_m, st.temporary_target.y_m);
      el("circle", { cx: u, cy: v, r: 3, class: "target", "data-target-of": d.uav_id }, goals);
    }
    const [u, v] = px(d.x_m, d.y_m);
    const classes = ["drone"];
    if (d.uav_id === selected) classes.push("selected");
    if (d.stale) classes.push("stale");
    if (d.origin_mismatch_m > 1.0) classes.push("mismatch");
    const g = el("g", { class: classes.join(" "), transform: `translate(${u},${v})`,
      "data-uav-id": d.uav_id, "data-x-m": d.x_m, "data-y-m": d.y_m, "data-state": d.state,
      "data-alt-rel-m": d.alt_rel_m }, dronesLayer);
    if (st.r_d_m) el("circle", { r: st.r_d_m * view.s, class: "r-d" }, g);
    if (st.r_m_m) el("circle", { r: st.r_m_m * view.s, class: "r-m" }, g);
    const size = Math.max(d.radius_m * view.s, 7);
    el("path", { d: `M0,${-size}L${size * 0.6},${size * 0.7}L0,${size * 0.35}L${-size * 0.6},${size * 0.7}Z`,
      class: "drone-body", transform: `rotate(${d.heading_deg})` }, g);
    const mission = missionProgress(st);
    el("text", { x: size + 3, y: -2, class: "label", "data-label-of": d.uav_id }, g).textContent =
      `${d.uav_id} ${d.state} ${fmt(d.alt_rel_m, 1)} m ${fmt(d.speed_m_s, 1)} m/s` +
      (mission ? ` ${mission}` : "");
  }
  renderTable(); renderCounters(); renderLog();
}

// "mission k/n" from the status key (null: no mission).
function missionProgress(st) {
  return st.mission_count ? `mission ${st.mission_reached ?? 0}/${st.mission_count}` : null;
}

// A mission's waypoints (status key, the drone's local metres): numbered diamonds joined in
// order, reached ones hollow; distinct from the mapof_plus route's squares.
function drawMission(layer, uavId, st) {
  const points = (st.mission_waypoints || []).filter((w) => w && typeof w.x_m === "number");
  if (!points.length) return;
  el("polyline", { points: points.map((w) => px(w.x_m, w.y_m).join(",")).join(" "),
    class: "mission-path" }, layer);
  const reached = st.mission_reached ?? 0;
  points.forEach((w, i) => {
    const [u, v] = px(w.x_m, w.y_m);
    el("path", { d: `M${u},${v - 6}L${u + 6},${v}L${u},${v + 6}L${u - 6},${v}Z`,
      class: i < reached ? "mission-waypoint reached" : "mission-waypoint",
      "data-mission-waypoint-of": uavId, "data-index": i, "data-reached": String(i < reached),
      "data-x-m": w.x_m, "data-y-m": w.y_m }, layer);
    if (points.length <= 24) el("text", { x: u + 7, y: v + 4, class: "label" }, layer).textContent = `M${i + 1}`;
  });
}

function renderTable() {
  const body = $("table").querySelector("tbody"); body.replaceChildren();
  for (const d of frame.drones) {
    const st = d.status || {};
    const row = document.createElement("tr");
    if (d.uav_id === selected) row.className = "selected";
    // Any <name>_index / <name>_count pair of the status key (route waypoints, a mission's
    // items), the route's last.
    const pairs = Object.keys(st).filter((k) => k.endsWith("_index") && st[k] !== null &&
      st[k.replace(/_index$/, "_count")]).sort((a, b) => (a === "waypoint_index") - (b === "waypoint_index"));
    const progress = missionProgress(st) ||
      (pairs.length ? `${st[pairs[0]] + 1}/${st[pairs[0].replace(/_index$/, "_count")]}` : "-");
    const link = d.lost ? "lost" : d.stale ? `stale ${fmt(d.link_age_s, 1)}` : fmt(d.link_age_s, 2);
    for (const text of [d.uav_id, d.state, fmt(d.alt_rel_m, 1), fmt(d.speed_m_s, 1), link,
      st.region ?? "-", progress]) {
      const cell = document.createElement("td"); cell.textContent = text; row.appendChild(cell);
    }
    row.addEventListener("click", () => selectDrone(d.uav_id));
    body.appendChild(row);
  }
  const d = frame.drones.find((x) => x.uav_id === selected);
  if (!d) { $("detail").textContent = ""; return; }
  const st = d.status || {};
  const shown = new Set(["schema_version", "fleet", "uav_id", "boot_id", "seq", "state", "counters",
    "peer_ages_s", "alerts", "origin_lat_deg", "origin_lon_deg", "origin_alt_amsl_m",
    "mission_reached", "mission_count", "mission_waypoints"]);
  const lines = [`${d.uav_id}: x ${fmt(d.x_m, 2)} m E, y ${fmt(d.y_m, 2)} m N, heading ${fmt(d.heading_deg, 0)}°`,
    `battery ${fmt(d.battery_percent, 0)} %, armed ${d.armed}, status age ${fmt(d.status_age_s, 1)} s`,
    `peer ages: ${Object.entries(st.peer_ages_s || {}).map(([k, v]) => `${k} ${fmt(v, 2)} s`).join(", ") || "-"}`];
  const mission = missionProgress(st);
  if (mission) {
    const next = (st.mission_waypoints || [])[st.mission_reached ?? 0];
    lines.push(`${mission}` + (next ? `, next M${(st.mission_reached ?? 0) + 1} at ` +
      `${fmt(next.x_m, 1)} m E, ${fmt(next.y_m, 1)} m N` : ""));
  }
  for (const [k, v] of Object.entries(st)) if (!shown.has(k) && v !== null) lines.push(`${k}: ${JSON.stringify(v)}`);
  for (const alert of st.alerts || []) lines.push(`alert: ${alert}`);
  $("detail").textContent = lines.join("\n");
}
function renderCounters() {
  const lines = [];
  for (const d of frame.drones) {
    const c = (d.status && d.status.counters) || {};
    const refusals = Object.entries(c).filter(([k]) => k.startsWith("cmd_rejected_")).reduce((a, [, v]) => a + v, 0);
    lines.push(`${d.uav_id}: rx ${c.state_received ?? "-"} ok ${c.table_accepted ?? "-"} ` +
      `invalid ${c.state_invalid ?? 0} cmd ${c.cmd_received ?? 0}/${c.cmd_accepted ?? 0} refused ${refusals}`);
  }
  const g = frame.gcs_counters, w = frame.web_counters;
  lines.push(`gcs: acks ${g.ack_valid} invalid states ${g.state_invalid} statuses ${g.status_valid}`);
  lines.push(`web: frames ${w.frames_sent} dropped ${w.frames_dropped} browsers ${frame.browsers}` +
    ` (this one: sent ${frame.client.sent} dropped ${frame.client.dropped})`);
  $("counters").textContent = lines.join("\n");
}
function renderLog() {
  const log = $("log");
  for (const entry of frame.log || []) {
    const item = document.createElement("li");
    item.className = entry.kind;
    item.dataset.kind = entry.kind;
    if (entry.uav_id) item.dataset.uavId = entry.uav_id;
    item.textContent = `${new Date(entry.t * 1000).toISOString().slice(11, 19)} ${entry.text}`;
    log.prepend(item);
  }
  while (log.children.length > 200) log.lastChild.remove();
}

function selectDrone(uavId) {
  selected = uavId; $("target").value = uavId;
  if (frame) render();
}

// Client (page) coordinates of a local point: what a click there sends (used by the tests).
window.mapofClientPoint = (x, y) => {
  const box = $("map").getBoundingClientRect(), [u, v] = px(x, y);
  return { x: box.left + u, y: box.top + v };
};

// --------------------------------------------------------------------------- input
document.addEventListener("DOMContentLoaded", () => {
  for (const button of document.querySelectorAll("button[data-verb]")) {
    button.addEventListener("click", () => {
      const verb = button.dataset.verb, who = targets();
      const needs = hello ? hello.confirm_verbs.includes(verb) : true;
      const label = who === "all" ? "ALL drones" : who.join(", ");
      if (needs && !window.confirm(`Send ${verb.toUpperCase()} to ${label}?`)) return;
      send({ verb, targets: who, confirmed: needs });
    });
  }
  $("target").addEventListener("change", () => {
    selected = $("target").value === "all" ? null : $("target").value; if (frame) render();
  });
  $("map").addEventListener("click", (event) => {
    if (!view) return;
    // The layer is redrawn every frame: find the clicked drone by delegation, not per element.
    const drone = event.target.closest && event.target.closest("g.drone");
    const mode = document.querySelector("input[name=mode]:checked").value;
    if (drone && mode === "select") { selectDrone(drone.dataset.uavId); return; }
    const box = $("map").getBoundingClientRect();
    const [x, y] = fromPx(event.clientX - box.left, event.clientY - box.top);
    if (mode === "goal") {
      const who = targets();
      if (who === "all") { window.alert("select one drone for a goal"); return; }
      send({ verb: "goal", targets: who, goal: { x_m: x, y_m: y, alt_rel_m: Number($("alt").value) } });
    } else if (mode === "obstacle") {
      pendingObstacles.push({ x_m: x, y_m: y, radius_m: Number($("radius").value) });
      if (frame) render();
    }
  });
  $("send-obstacles").addEventListener("click", () => {
    const all = frame.obstacles.filter((o) => o.x_m !== undefined)
      .map((o) => ({ x_m: o.x_m, y_m: o.y_m, radius_m: o.radius_m })).concat(pendingObstacles);
    send({ verb: "obstacles", targets: "all", obstacles: all });
    pendingObstacles.length = 0;
  });
  $("clear-obstacles").addEventListener("click", () => { pendingObstacles.length = 0; if (frame) render(); });
  window.addEventListener("resize", () => { view = null; if (frame) render(); });
  connect();
});
