// bftslam dashboard: polls the REST API (a poll starts every POLL_MS, or at once when the last
// one took longer) and draws the swarm. No dependencies, no build step.
"use strict";

const POLL_MS = 800;
const BLOCKS_SHOWN = 10;
const LC_STYLE = {  // loop-closure edges on the map: colour, dash, width
  validated: { colour: "#3fb950", dash: [], width: 2 },
  pending: { colour: "#d29922", dash: [3, 3], width: 2 },
  refused: { colour: "#f85149", dash: [8, 4], width: 2 },
};
// The API's bearer token (when the dashboard has one), typed once into the header's form or
// given in the link's fragment (/#token=...: browsers never send fragments to the server),
// kept in this tab's sessionStorage and sent as an Authorization header, never in a URL.
const TOKEN_KEY = "bftslam.dashboard.token";
const fromLink = new URLSearchParams(location.hash.slice(1)).get("token");
if (fromLink) {
  sessionStorage.setItem(TOKEN_KEY, fromLink);
  history.replaceState(null, "", location.pathname + location.search);
}
const COLOURS = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948",
                 "#b07aa1", "#ff9da7", "#9c755f", "#bab0ac"];
const colour = (robot) => COLOURS[robot % COLOURS.length];
const state = { node: null, byzantine: new Set(), lcStatus: "" };

class Unauthorized extends Error {}

async function api(path) {
  const token = sessionStorage.getItem(TOKEN_KEY);
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  const r = await fetch(path, { headers });
  if (r.status === 401) throw new Unauthorized(token ? "wrong token" : "token needed");
  if (r.status === 404) return null;
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return r.json();
}

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v; else if (k === "style") e.style.cssText = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

const short = (hex) => (hex ? hex.slice(0, 10) : "–");
const fmt = (x, d = 1) => (x === null || x === undefined ? "–" : Number(x).toFixed(d));
const robotLabel = (r) => (state.byzantine.has(r) ? `${r} ✕` : `${r}`);

function renderPicker(nodes) {
  const picker = document.getElementById("robot-picker");
  const ids = nodes.map((n) => String(n.id));
  const current = Array.from(picker.options).map((o) => o.value);
  if (ids.join() !== current.join()) {
    picker.replaceChildren(...ids.map((id) => el("option", { value: id }, robotLabel(+id))));
  }
  if (state.node === null && ids.length) state.node = +ids[0];
  if (state.node !== null) picker.value = String(state.node);
}

function renderHeads(nodes, consensus) {
  const agree = document.getElementById("agree");
  const ok = consensus && consensus.heads_agree && consensus.state_roots_agree;
  agree.textContent = consensus && consensus.nodes
    ? (ok ? "heads agree" : (consensus.heads_agree ? "state roots differ" : "heads differ"))
    : "no status yet";
  agree.className = "badge " + (ok ? "ok" : consensus && consensus.nodes ? "bad" : "");
  const forks = document.getElementById("forks");
  forks.textContent = consensus ? `forks seen: ${consensus.forks_seen}` +
    (consensus.forks.length ? ` (latest at height ${consensus.forks[0].height})` : "") : "";
  const rows = nodes.map((n) => el("tr", {},
    el("td", { class: n.byzantine ? "byz" : "" },
       el("span", { class: "swatch", style: `background:${colour(n.id)}` }), robotLabel(n.id)),
    el("td", {}, n.head ? n.head.height : "–"),
    el("td", { class: "mono" }, short(n.head && n.head.hash)),
    el("td", { class: "mono" }, short(n.state_root)),
    el("td", {}, n.mode || "–"),
    el("td", {}, n.last_seen_t === null ? "–" : `t=${fmt(n.last_seen_t)} s`)));
  document.querySelector("#heads tbody").replaceChildren(...rows);
}

function renderBlocks(page) {
  const body = document.querySelector("#blocks tbody");
  document.getElementById("blocks-source").textContent = page
    ? `(node ${page.node}'s canonical chain, ${page.source === "chain"
        ? "from its chain queryable" : "as gossip shows it"})` : "";
  if (!page) { body.replaceChildren(); return; }
  body.replaceChildren(...page.blocks.slice().reverse().map((b) => el("tr", {},
    el("td", {}, b.height),
    el("td", { class: "mono" }, short(b.hash)),
    el("td", { class: state.byzantine.has(b.signer) ? "byz" : "" }, robotLabel(b.signer)),
    el("td", {}, b.transactions.length),
    el("td", {}, fmt(b.timestamp_ms / 1000)))));
}

function renderBars(rep) {
  const box = document.getElementById("bars");
  document.getElementById("rep-node").textContent = rep ? `(as node ${rep.node} sees it)` : "";
  if (!rep) { box.replaceChildren(el("p", { class: "muted" }, "no status yet")); return; }
  const maxRep = Math.max(1, ...rep.entries.map((e) => e.reputation));
  const maxBal = Math.max(1, ...rep.entries.map((e) => e.balance));
  const bar = (value, max, c) => el("div", { class: "bar" },
    el("span", { style: `width:${(100 * Math.max(0, value)) / max}%;background:${c}` }),
    el("em", {}, value));
  box.replaceChildren(
    el("div", { class: "bar-row muted small" }, el("span", {}, "robot"),
       el("span", {}, "reputation"), el("span", {}, "balance")),
    ...rep.entries.map((e) => el("div", { class: "bar-row" + (e.byzantine ? " byz-row" : ""),
                                          "data-byzantine": String(e.byzantine) },
      el("span", { class: e.byzantine ? "byz" : "" }, robotLabel(e.robot)),
      bar(e.reputation, maxRep, colour(e.robot)), bar(e.balance, maxBal, colour(e.robot)))));
  box.dataset.byzantine = String(rep.entries.filter((e) => e.byzantine).length);
}

function renderLoopClosures(lcs) {
  const counts = document.getElementById("lc-counts");
  const body = document.querySelector("#lcs tbody");
  if (!lcs) { counts.textContent = ""; body.replaceChildren(); return; }
  const c = lcs.counts;
  counts.textContent = `validated ${c.validated} · pending ${c.pending} · refused ${c.refused}`;
  const items = lcs.items.slice(-100).reverse();
  body.replaceChildren(...items.map((lc) => el("tr", {},
    el("td", {}, lc.index),
    el("td", {}, `${robotLabel(lc.sender)} → ${robotLabel(lc.receiver)}`),
    el("td", {}, `${lc.sender_keyframe} / ${lc.receiver_keyframe}`),
    el("td", { class: `st-${lc.status}` }, lc.status + (lc.reason ? ` (${lc.reason})` : "")),
    el("td", {}, lc.security_level),
    el("td", {}, lc.block_height === null ? "–" : lc.block_height))));
}

function drawMap(map, proximity) {
  const canvas = document.getElementById("map");
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (!map) return;
  const pts = [];
  for (const t of [...map.estimate, ...map.ground_truth]) for (const p of t.poses) pts.push(p);
  for (const p of [...map.positions, ...map.scenes]) pts.push([0, p.x, p.y]);
  for (const lc of map.loop_closure_edges) pts.push([0, ...lc.sender_xy], [0, ...lc.receiver_xy]);
  if (!pts.length) return;
  let [x0, x1, y0, y1] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const p of pts) { x0 = Math.min(x0, p[1]); x1 = Math.max(x1, p[1]);
                         y0 = Math.min(y0, p[2]); y1 = Math.max(y1, p[2]); }
  const pad = 24, span = Math.max(x1 - x0, y1 - y0, 1e-6);
  const s = (Math.min(canvas.width, canvas.height) - 2 * pad) / span;
  const X = (x) => pad + (x - x0) * s;
  const Y = (y) => canvas.height - pad - (y - y0) * s;  // y up

  const line = (poses, c, dash, width) => {
    if (poses.length < 2) return;
    ctx.beginPath(); ctx.setLineDash(dash); ctx.strokeStyle = c; ctx.lineWidth = width;
    poses.forEach((p, i) => (i ? ctx.lineTo(X(p[1]), Y(p[2])) : ctx.moveTo(X(p[1]), Y(p[2]))));
    ctx.stroke(); ctx.setLineDash([]);
  };
  for (const t of map.ground_truth) line(t.poses, colour(t.robot) + "99", [6, 5], 1);
  for (const t of map.estimate) line(t.poses, colour(t.robot), [], 2);

  const drawn = { validated: 0, pending: 0, refused: 0 };
  for (const status of ["pending", "refused", "validated"]) {  // validated on top
    const st = LC_STYLE[status];
    ctx.beginPath(); ctx.setLineDash(st.dash); ctx.strokeStyle = st.colour;
    ctx.lineWidth = st.width;
    const ends = map.loop_closure_edges.filter((lc) => lc.status === status);
    for (const lc of ends) {
      ctx.moveTo(X(lc.sender_xy[0]), Y(lc.sender_xy[1]));
      ctx.lineTo(X(lc.receiver_xy[0]), Y(lc.receiver_xy[1]));
    }
    ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = st.colour;  // the two keyframes it joins
    for (const lc of ends) {
      for (const [x, y] of [lc.sender_xy, lc.receiver_xy]) {
        ctx.beginPath(); ctx.arc(X(x), Y(y), 2.5, 0, 2 * Math.PI); ctx.fill();
      }
    }
    drawn[status] = ends.length;
  }

  ctx.font = "11px system-ui, sans-serif";
  for (const sc of map.scenes) {
    const cx = X(sc.x), cy = Y(sc.y);
    ctx.strokeStyle = "#c9d1d9"; ctx.lineWidth = 1; ctx.strokeRect(cx - 5, cy - 5, 10, 10);
    ctx.fillStyle = "#8b95a1"; ctx.fillText(sc.name, cx + 7, cy + 12);
  }

  const pos = new Map(map.positions.map((p) => [p.robot, p]));
  if (proximity) {
    ctx.strokeStyle = "#ffffff33"; ctx.lineWidth = 1;
    for (const [a, b] of proximity.edges) {
      const pa = pos.get(a), pb = pos.get(b);
      if (!pa || !pb) continue;
      ctx.beginPath(); ctx.moveTo(X(pa.x), Y(pa.y)); ctx.lineTo(X(pb.x), Y(pb.y)); ctx.stroke();
    }
  }
  ctx.font = "12px system-ui, sans-serif";
  for (const p of map.positions) {
    const cx = X(p.x), cy = Y(p.y);
    ctx.fillStyle = colour(p.robot);
    ctx.beginPath(); ctx.arc(cx, cy, 6, 0, 2 * Math.PI); ctx.fill();
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 1.5; ctx.beginPath(); ctx.moveTo(cx, cy);
    ctx.lineTo(cx + 11 * Math.cos(p.theta), cy - 11 * Math.sin(p.theta)); ctx.stroke();
    if (state.byzantine.has(p.robot)) {
      ctx.strokeStyle = "#f85149"; ctx.lineWidth = 2; ctx.beginPath();
      ctx.moveTo(cx - 9, cy - 9); ctx.lineTo(cx + 9, cy + 9);
      ctx.moveTo(cx + 9, cy - 9); ctx.lineTo(cx - 9, cy + 9); ctx.stroke();
    }
    ctx.fillStyle = "#e6e6e6"; ctx.fillText(robotLabel(p.robot), cx + 9, cy - 8);
  }
  // For people reading the DOM (and the browser test): what the last draw showed.
  canvas.dataset.robots = String(map.positions.length);
  canvas.dataset.scenes = String(map.scenes.length);
  canvas.dataset.loopClosures = String(drawn.validated + drawn.pending + drawn.refused);
  canvas.dataset.lcValidated = String(drawn.validated);
  canvas.dataset.lcPending = String(drawn.pending);
  canvas.dataset.lcRefused = String(drawn.refused);
  canvas.dataset.byzantine = String(map.positions.filter((p) => state.byzantine.has(p.robot))
    .length);
  canvas.dataset.draws = String((Number(canvas.dataset.draws) || 0) + 1);
  canvas.dataset.drawnAt = String(Date.now());
  const ape = document.getElementById("ape");
  const inMap = `robots in map: ${map.included.map(robotLabel).join(", ") || "–"}`;
  ape.textContent = map.ape
    ? `APE rmse ${fmt(map.ape.rmse, 2)} m · mean ${fmt(map.ape.mean, 2)} m · ` +
      `max ${fmt(map.ape.max, 2)} m over ${map.ape.matched} keyframes · ${inMap}`
    : `no APE yet (${map.aligned ? "" : "not aligned; "}${inMap})`;
  document.getElementById("headline").textContent = map.ape
    ? `APE ${fmt(map.ape.rmse, 2)} m (node ${map.node}, ${map.mode})` : "";
  document.getElementById("lc-drawn").textContent =
    `loop closures drawn: ${drawn.validated} validated, ${drawn.pending} pending, ` +
    `${drawn.refused} refused (of ${map.loop_closures_total})`;
  document.getElementById("legend").replaceChildren(...map.estimate.map((t) => el("span", {},
    el("span", { class: "swatch", style: `background:${colour(t.robot)}` }), robotLabel(t.robot))));
}

async function poll() {
  const conn = document.getElementById("conn");
  const started = Date.now();
  try {
    const [health, nodes, consensus, proximity] = await Promise.all([
      api("/healthz"), api("/api/nodes"), api("/api/consensus"), api("/api/proximity")]);
    // the run metadata's Byzantine robots, else the nodes whose status names an attack
    state.byzantine = new Set(nodes.filter((n) => n.byzantine).map((n) => n.id));
    document.getElementById("swarm").textContent = health.swarm ? `swarm ${health.swarm}` : "";
    document.getElementById("simtime").textContent =
      health.sim_t === null ? "" : `t = ${fmt(health.sim_t)} s`;
    renderPicker(nodes);
    renderHeads(nodes, consensus);
    let map = null, rep = null, lcs = null, blocks = null;
    if (state.node !== null) {
      const q = state.lcStatus ? `?status=${state.lcStatus}` : "";
      const me = nodes.find((n) => n.id === state.node);
      const from = Math.max(0, ((me && me.head && me.head.height) || 0) - BLOCKS_SHOWN + 1);
      [map, rep, lcs, blocks] = await Promise.all([
        api(`/api/map?node=${state.node}`), api(`/api/reputation?node=${state.node}`),
        api(`/api/nodes/${state.node}/loop-closures${q}`),
        api(`/api/nodes/${state.node}/blocks?from_height=${from}&limit=${BLOCKS_SHOWN}`)]);
    }
    drawMap(map, proximity);
    renderBars(rep);
    renderLoopClosures(lcs);
    renderBlocks(blocks);
    conn.textContent = `live · ${health.messages} msgs`; conn.className = "badge ok";
    document.getElementById("token-form").hidden = true;
  } catch (err) {
    conn.textContent = `error: ${err.message}`; conn.className = "badge bad";
    if (err instanceof Unauthorized) {  // wait for the token form instead of polling
      conn.textContent = err.message;
      askForToken();
      return;
    }
  }
  setTimeout(poll, Math.max(0, POLL_MS - (Date.now() - started)));
}

function askForToken() {
  const form = document.getElementById("token-form");
  form.hidden = false;
  document.getElementById("token").focus();
}

document.getElementById("token-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const input = document.getElementById("token");
  sessionStorage.setItem(TOKEN_KEY, input.value.trim());
  input.value = "";
  document.getElementById("token-form").hidden = true;
  document.getElementById("conn").textContent = "connecting…";
  poll();
});

document.getElementById("robot-picker").addEventListener("change", (e) => {
  state.node = +e.target.value;
});
document.getElementById("lc-status").addEventListener("change", (e) => {
  state.lcStatus = e.target.value;
});
poll();
