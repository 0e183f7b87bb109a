// The fleet's operator page: every robot's card (its mode, counters, services and live map),
// one queue of every robot's pending hard resets with the robot's id in large type, Stop per
// robot and Stop all. Live over server-sent events; no external assets.
"use strict";

let lastPending = new Set();
let fleetStatus = null;

async function ack(robot, id) {
  keepToken();
  const data = await post(`/api/robots/${encodeURIComponent(robot)}/hard-resets/${encodeURIComponent(id)}/ack`, null, true);
  if (data) say(`${robot} · ${id}: ${data.message}`);
}
async function stopRobot(robot) {
  const data = await post(`/api/robots/${encodeURIComponent(robot)}/stop`, { reason: `operator pressed Stop for ${robot}` }, false);
  if (data) say(`Stopped: ${robot} is held.`);
}
async function resumeRobot(robot) {
  keepToken();
  const needs = ((fleetStatus || {}).robots || {})[robot]?.resume_needs_token !== false;
  const data = await post(`/api/robots/${encodeURIComponent(robot)}/resume`, null, needs);
  if (data) say(`${robot} resumed.`);
}
$("stop-all").addEventListener("click", async () => {
  const data = await post("/api/stop", { reason: "operator pressed Stop all" }, false);
  if (data) say("Stopped: every robot is held.");
});
$("resume-all").addEventListener("click", async () => {
  keepToken();
  // without operator tokens (--auto-ack) a robot resumes without one, as it stops
  const data = await post("/api/resume", null, !fleetStatus || fleetStatus.resume_needs_token !== false);
  if (data) say("Every robot resumed.");
});


// --- the live map: the robot from above in its corridor --------------------------------------
function drawMap(canvas, m) {
  const dpr = devicePixelRatio || 1, w = (canvas.width = canvas.clientWidth * dpr), h = (canvas.height = canvas.clientHeight * dpr);
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, w, h);
  if (!m || !m.bounds) { g.fillStyle = "#5b6270"; g.font = `${12 * dpr}px system-ui`; g.fillText("no map yet", 8, 18 * dpr); return; }
  // the part of the corridor that matters: the robot, the bay and the recent path, ±4 m
  const xs = [m.pose ? m.pose[0] : 0, ...(m.bay || []).map((p) => p[0]), ...(m.trajectory || []).map((p) => p[0])];
  const x0 = Math.max(m.bounds[0], Math.min(...xs) - 4), x1 = Math.min(m.bounds[1], Math.max(...xs) + 4);
  const [, , y0, y1] = m.bounds, pad = 6 * dpr;
  g.save(); g.beginPath(); g.rect(0, 0, w, h); g.clip();
  const s = Math.min((w - 2 * pad) / (x1 - x0), (h - 2 * pad) / (y1 - y0));
  const ox = (w - s * (x1 - x0)) / 2, oy = (h - s * (y1 - y0)) / 2;
  const X = (x) => ox + (x - x0) * s, Y = (y) => h - oy - (y - y0) * s;
  g.fillStyle = "#fff"; g.fillRect(X(x0), Y(y1), s * (x1 - x0), s * (y1 - y0));
  g.strokeStyle = "#16181d"; g.lineWidth = 2 * dpr;
  for (const [a, b, c, d] of m.walls || []) { g.beginPath(); g.moveTo(X(a), Y(b)); g.lineTo(X(c), Y(d)); g.stroke(); }
  if (m.bay && m.bay.length) {
    g.fillStyle = "rgba(27,127,59,.15)"; g.strokeStyle = "#1b7f3b"; g.lineWidth = 1.5 * dpr; g.beginPath();
    m.bay.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)))); g.closePath(); g.fill(); g.stroke();
  }
  const mark = (p, color, r) => { g.fillStyle = color; g.beginPath(); g.arc(X(p[0]), Y(p[1]), r * dpr, 0, 7); g.fill(); };
  if (m.target) { g.strokeStyle = "#1b7f3b"; g.lineWidth = 2 * dpr; const [tx, ty] = m.target; g.beginPath(); g.moveTo(X(tx) - 6 * dpr, Y(ty)); g.lineTo(X(tx) + 6 * dpr, Y(ty)); g.moveTo(X(tx), Y(ty) - 6 * dpr); g.lineTo(X(tx), Y(ty) + 6 * dpr); g.stroke(); }
  const tr = m.trajectory || [];
  if (tr.length > 1) {
    g.strokeStyle = m.role === "reset" ? "#1f5fbf" : "#1b7f3b"; g.lineWidth = 1.5 * dpr; g.setLineDash([4 * dpr, 3 * dpr]); g.beginPath();
    tr.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y)))); g.stroke(); g.setLineDash([]);
  }
  for (const p of m.scan || []) mark(p, "rgba(196,22,28,.55)", 1.6);
  for (const p of m.handovers || []) mark(p, "#1f5fbf", 3.5);
  for (const p of m.violations || []) { g.strokeStyle = "#c4161c"; g.lineWidth = 2.5 * dpr; const [vx, vy] = p; const r = 5 * dpr;
    g.beginPath(); g.moveTo(X(vx) - r, Y(vy) - r); g.lineTo(X(vx) + r, Y(vy) + r); g.moveTo(X(vx) + r, Y(vy) - r); g.lineTo(X(vx) - r, Y(vy) + r); g.stroke(); }
  if (m.pose) {  // the platform as its box, a white line from its centre to its front
    const [px, py, th] = m.pose, [L, W] = m.platform || [1, 0.6], c = Math.cos(th), sn = Math.sin(th);
    const corner = ([dx, dy]) => [X(px + c * dx - sn * dy), Y(py + sn * dx + c * dy)];
    g.fillStyle = m.role === "reset" ? "#1f5fbf" : m.role === "forward" ? "#1b7f3b" : "#c4161c"; g.beginPath();
    [[L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2], [L / 2, -W / 2]].map(corner).forEach(([a, b], i) => (i ? g.lineTo(a, b) : g.moveTo(a, b)));
    g.closePath(); g.fill();
    g.strokeStyle = "#fff"; g.lineWidth = 2 * dpr; g.beginPath(); g.moveTo(X(px), Y(py)); g.lineTo(...corner([L / 2, 0])); g.stroke();
  }
  g.restore();
}

// --- rendering --------------------------------------------------------------------------------
const cards = {};
function card(robot) {
  if (cards[robot]) return cards[robot];
  const c = el("article", undefined, "robot"); c.id = `robot-${robot}`; c.dataset.robot = robot;
  const head = el("div", undefined, "robot-head");
  head.append(el("span", robot, "robot-id"), el("span", "", "mode"));
  const reason = el("div", "", "reason");
  const stats = el("dl", undefined, "grid");
  const canvas = el("canvas", undefined, "map"); canvas.setAttribute("aria-label", `map of ${robot}`);
  const row = el("div", undefined, "robot-controls");
  const stop = el("button", `Stop ${robot}`, "stop small-stop"); stop.addEventListener("click", () => stopRobot(robot));
  const resume = el("button", `Resume ${robot}`, "resume"); resume.hidden = true; resume.addEventListener("click", () => resumeRobot(robot));
  row.append(stop, resume);
  const svcs = el("ul", undefined, "services");
  c.append(head, reason, canvas, stats, svcs, row);
  $("robots").append(c);
  return (cards[robot] = { c, mode: head.lastChild, reason, stats, canvas, resume, svcs });
}

function render(s, maps) {
  fleetStatus = s;
  const robots = s.robots || {}, pending = s.pending_hard_resets || [];
  $("count").textContent = `· ${Object.keys(robots).length} robots · ${fmt(s.steps)} steps`;
  $("mode").textContent = s.mode; $("mode").className = `mode ${s.mode}`;
  $("reason").textContent = pending.length ? `${pending.length} hard reset${pending.length > 1 ? "s" : ""} pending` : "";
  document.title = pending.length ? `⚠ HARD RESET PENDING: ${[...new Set(pending.map((p) => p.robot))].join(", ")} – SRRL fleet` : `SRRL fleet – ${s.mode}`;
  $("alarm").hidden = pending.length === 0;
  const ids = new Set(pending.map((p) => p.id));
  if ([...ids].some((id) => !lastPending.has(id)) && $("sound").checked) beep();
  lastPending = ids;
  $("pending").replaceChildren(...pending.map((p) => {
    const li = el("li"); li.dataset.robot = p.robot;
    li.append(el("span", p.robot, "pending-robot"));
    li.append(el("span", `${p.id} · ${String(p.cause).replace(/_/g, " ")} · step ${p.step} · ${ago(p.requested_at)}`));
    const b = el("button", `Hard reset done (${p.robot})`); b.dataset.id = p.id; b.addEventListener("click", () => ack(p.robot, p.id));
    li.append(b);
    return li;
  }));
  $("resume-all").hidden = !s.stopped;
  for (const [robot, r] of Object.entries(robots)) {
    const k = card(robot);
    k.c.classList.toggle("waiting", r.pending_hard_resets > 0);
    k.c.classList.toggle("gone", r.mode === "unreachable");
    k.mode.textContent = r.mode; k.mode.className = `mode ${r.mode === "unreachable" ? "held" : r.mode}`;
    k.reason.textContent = r.reachable ? (r.held_reason || "") : r.mode === "finished" ? `finished its ${fmt(r.max_steps)} steps` : `its supervisor's API is not answering (${r.error})`;
    const rows = [["steps", r.steps], ["return (100)", r.return], ["hard resets", r.hard_resets], ["pending", r.pending_hard_resets], ["deadman stops", r.deadman_stops]];
    k.stats.replaceChildren(...rows.map(([a, v]) => { const d = el("div"); d.append(el("dt", a), el("dd", fmt(v))); return d; }));
    k.resume.hidden = !r.stopped;
    k.svcs.replaceChildren(...Object.entries(r.services || {}).map(([name, v]) => el("li", v.alive ? name : `${name} down`, v.alive ? "" : "down")));
    drawMap(k.canvas, (maps || {})[robot]);
  }
  const body = $("learners").querySelector("tbody");
  body.replaceChildren(...Object.entries(s.learner || {}).map(([role, l]) => {
    const tr = el("tr");
    const cells = [["role", role], ["updates", fmt(l.updates)], ["updates/s", fmt(l.updates_per_s, 1)], ["weights", fmt(l.weights_version)],
      ["policy lag", `${fmt(l.policy_lag_steps, 1)} steps`], ["replay", fmt(l.replay_size)]];
    for (const [label, v] of cells) { const td = el("td", v); td.dataset.label = label; tr.append(td); }
    return tr;
  }));
  $("services").replaceChildren(...Object.entries(s.services || {}).map(([name, v]) => {
    const again = v.restarts ? ` (restarted ${v.restarts}×)` : "";
    return el("li", (v.alive ? name : `${name} down`) + again, v.alive ? "" : "down");
  }));
}

function connect() {
  const es = new EventSource("/api/events");
  es.onopen = () => { $("conn").textContent = "live"; $("conn").className = "conn"; };
  es.onmessage = (e) => { const d = JSON.parse(e.data); render(d.status, d.map); $("conn").textContent = `live · ${new Date().toLocaleTimeString()}`; };
  es.onerror = () => {
    $("conn").textContent = "connection lost – reconnecting…"; $("conn").className = "conn down";
    $("mode").textContent = "unknown"; $("mode").className = "mode held";
    $("reason").textContent = "no contact with the fleet page";
    document.title = "? SRRL fleet – no contact";
  };
}
connect();
