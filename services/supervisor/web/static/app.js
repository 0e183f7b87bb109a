// The operator's page: live status over server-sent events (the browser reconnects by itself
// after a supervisor restart), the hard-reset queue with its "Hard reset done" buttons, Stop and
// Resume, counters, plots drawn on canvases (no charting library, nothing from outside).
"use strict";

let lastPending = new Set();
let status = null;

async function ack(id) {
  keepToken();
  const data = await post(`/api/hard-resets/${encodeURIComponent(id)}/ack`, null, true);
  if (data) say(`${id}: ${data.message}`);
}

$("stop").addEventListener("click", async () => {
  const data = await post("/api/stop", { reason: "operator pressed Stop" }, false);
  if (data) say("Stopped: the robot is held.");
});
$("resume").addEventListener("click", async () => {
  keepToken();
  // a run without operator tokens (--auto-ack) resumes without one, as it stops (GET /api/status)
  const data = await post("/api/resume", null, !status || status.resume_needs_token !== false);
  if (data) say("Resumed.");
});


// --- rendering ------------------------------------------------------------------------------------
function render(s) {
  status = s;
  const pending = s.pending_hard_resets || [];
  $("robot").textContent = `robot ${s.robot}`;
  const mode = $("mode");
  mode.textContent = s.mode;
  mode.className = `mode ${s.mode}`;
  $("reason").textContent = s.held_reason || "";
  document.title = pending.length ? `⚠ HARD RESET PENDING – SRRL ${s.robot}` : `SRRL ${s.robot} – ${s.mode}`;
  $("alarm").hidden = pending.length === 0;
  const ids = new Set(pending.map((p) => p.id));
  if ([...ids].some((id) => !lastPending.has(id)) && $("sound").checked) beep();
  lastPending = ids;
  $("pending").replaceChildren(...pending.map((p) => {
    const li = document.createElement("li");
    const label = el("span", ` · ${String(p.cause).replace(/_/g, " ")} · step ${p.step} · ${ago(p.requested_at)}`);
    label.prepend(el("b", p.id));
    li.append(label);
    const b = document.createElement("button");
    b.textContent = "Hard reset done"; b.dataset.id = p.id; b.addEventListener("click", () => ack(p.id));
    li.append(b);
    return li;
  }));
  $("resume").hidden = !s.stopped;
  const c = s.counters || {};
  const rows = [
    ["steps", s.steps], ["forward return (last)", c.forward_return_last], ["forward return (mean 100)", c.forward_return_mean_last100],
    ["forward violations", c.forward_violations], ["reset violations", c.reset_violations], ["hard resets", c.hard_resets],
    ["… forward violation", c.hard_resets_forward_violation], ["… reset violation", c.hard_resets_reset_violation],
    ["… reset timeout", c.hard_resets_reset_timeout], ["… episode end", c.hard_resets_episode_end],
    ["soft-reset share (100)", c.soft_reset_share_last100], ["rejected actions", c.rejected_actions],
    ["steps per hard reset", c.steps_per_hard_reset], ["held for a human", `${fmt(s.held_s, 1)} s`],
    ["stopped", `${fmt(s.stopped_s, 1)} s`], ["deadman stops", s.deadman],
  ];
  $("counters").replaceChildren(...rows.map(([k, v]) => {
    const d = document.createElement("div"); d.append(el("dt", k), el("dd", fmt(v))); return d;
  }));
  const d = s.sim || {};  // a ROS 2 robot's driver reports its topics' health
  $("driver-panel").hidden = d.ros2 !== 1;
  if (d.ros2 === 1) {
    const drows = [
      ["scan", `${fmt(d.scan_hz, 1)} Hz`], ["pose", `${fmt(d.pose_hz, 1)} Hz`],
      ["stale now", d.stale_now ? "yes: zero commands" : "no"], ["staleness stops", d.stale_stops],
      ["new starts (outages, pose jumps)", d.epoch], ["pose jumps", d.pose_jumps],
      ["scan misfits (starts, resets)", d.scan_misfits],
      ["samples refused", d.refused], ["zero commands", d.zero_commands], ["commands sent", d.commands],
    ];
    $("driver").replaceChildren(...drows.map(([k, v]) => {
      const e = document.createElement("div"); e.append(el("dt", k), el("dd", fmt(v))); return e;
    }));
    $("driver").classList.toggle("down", Boolean(d.stale_now));
  }
  const body = $("learners").querySelector("tbody");
  body.replaceChildren(...["forward", "reset"].filter((r) => (s.learner || {})[r] || (s.actors || {})[r]).map((r) => {
    const l = (s.learner || {})[r] || {}, a = (s.actors || {})[r] || {};
    const tr = document.createElement("tr");
    const cells = [["role", r], ["updates", fmt(l.updates)], ["updates/s", fmt(l.updates_per_s, 1)], ["weights", fmt(l.weights_version)],
      ["actor has", fmt(a.weights_version)], ["policy lag", `${fmt(l.policy_lag_steps, 1)} steps`], ["replay", fmt(l.replay_size)]];
    for (const [label, v] of cells) { const td = el("td", v); td.dataset.label = label; tr.append(td); }
    return tr;
  }));
  const ros2 = (s.sim || {}).ros2 === 1;  // its "sim" is a ROS 2 robot's driver: say so
  $("services").replaceChildren(...Object.entries(s.services || {}).map(([key, v]) => {
    const name = ros2 && key.startsWith("sim-") ? `${key} (the ROS 2 driver)` : key;
    const li = document.createElement("li");
    li.className = v.alive ? "" : "down";
    const again = v.restarts ? ` (restarted ${v.restarts}×)` : "";
    li.textContent = (v.alive ? name : `${name} down${v.down_since ? " since " + new Date(v.down_since * 1000).toLocaleTimeString() : ""}`) + again;
    return li;
  }));
  $("audit").replaceChildren(...(s.audit || []).slice().reverse().map((e) => {
    const li = document.createElement("li");
    const when = e.at ? new Date(e.at * 1000).toLocaleTimeString() : "";
    li.textContent = `${when} ${e.event.replace(/_/g, " ")}${e.id ? " " + e.id : ""}${e.by ? " by " + e.by : ""}` +
      `${e.cause ? " (" + e.cause.replace(/_/g, " ") + ")" : ""}${e.reason ? ": " + e.reason : ""}` +
      `${e.waited_s !== undefined && e.waited_s !== null ? `, waited ${e.waited_s.toFixed(1)} s` : ""}`;
    return li;
  }));
}

function chart(canvas, xs, ys, color) {
  const w = (canvas.width = canvas.clientWidth * devicePixelRatio), h = (canvas.height = 160 * devicePixelRatio);
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, w, h);
  const pts = xs.map((x, i) => [x, ys[i]]).filter((p) => p[1] !== null && p[1] !== undefined);
  g.fillStyle = "#5b6270"; g.font = `${11 * devicePixelRatio}px system-ui`;
  if (pts.length < 2) { g.fillText("no data yet", 8, 20 * devicePixelRatio); return; }
  const x0 = pts[0][0], x1 = pts[pts.length - 1][0];
  let y0 = Math.min(...pts.map((p) => p[1])), y1 = Math.max(...pts.map((p) => p[1]));
  if (y1 - y0 < 1e-9) { y0 -= 1; y1 += 1; }
  const pad = 24 * devicePixelRatio, X = (x) => pad + ((x - x0) / (x1 - x0 || 1)) * (w - 2 * pad);
  const Y = (y) => h - pad - ((y - y0) / (y1 - y0)) * (h - 2 * pad);
  g.strokeStyle = color; g.lineWidth = 2 * devicePixelRatio; g.beginPath();
  pts.forEach(([x, y], i) => (i ? g.lineTo(X(x), Y(y)) : g.moveTo(X(x), Y(y))));
  g.stroke();
  g.fillText(fmt(y1), 2, pad - 6); g.fillText(fmt(y0), 2, h - pad + 14 * devicePixelRatio);
  g.fillText(`step ${x1.toLocaleString()}`, w - pad - 80 * devicePixelRatio, h - 4);
}

async function history() {
  try {
    const r = await fetch("/api/history");
    if (!r.ok) return;
    const hs = await r.json();
    chart($("c-return"), hs.step, hs.forward_return_mean_last100, "#1b7f3b");
    chart($("c-hard"), hs.step, hs.hard_resets, "#c4161c");
    chart($("c-soft"), hs.step, hs.soft_reset_share_last100, "#1f5fbf");
  } catch (e) { /* the supervisor is restarting: the next call will do */ }
}

// --- live updates -----------------------------------------------------------------------------
function connect() {
  const es = new EventSource("/api/events");
  es.onopen = () => { $("conn").textContent = "live"; $("conn").className = "conn"; };
  es.onmessage = (e) => { render(JSON.parse(e.data)); $("conn").textContent = `live · ${new Date().toLocaleTimeString()}`; };
  es.onerror = () => {
    // What the page showed is no longer known to be true: say so, loudly.
    $("conn").textContent = "connection lost – reconnecting…"; $("conn").className = "conn down";
    $("mode").textContent = "unknown"; $("mode").className = "mode held";
    $("reason").textContent = "no contact with the supervisor";
    document.title = `? SRRL – no contact`;
  };
}
connect();
history();
setInterval(history, 3000);
