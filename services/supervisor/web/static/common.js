// What the operator's pages share (index.html: one robot; fleet.html: a fleet): small helpers,
// the operator token (typed, kept in this tab or on this device), the message line, POST with the
// token, the sound. The page's <body data-server="…"> names who a lost request did not reach.
"use strict";

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined ? "–" : typeof v === "number" ? (Number.isInteger(v) ? v.toLocaleString() : v.toFixed(d)) : String(v));
const ago = (t) => (t ? `${Math.max(0, Math.round(Date.now() / 1000 - t))} s ago` : "");
const el = (tag, text, cls) => { const e = document.createElement(tag); if (text !== undefined) e.textContent = text; if (cls) e.className = cls; return e; };
const SERVER = document.body.dataset.server || "server";
const tokenBox = $("token"), remember = $("remember");
tokenBox.value = localStorage.getItem("srrl-token") || sessionStorage.getItem("srrl-token") || "";
remember.checked = !!localStorage.getItem("srrl-token");
function keepToken() {
  sessionStorage.setItem("srrl-token", tokenBox.value);
  if (remember.checked) localStorage.setItem("srrl-token", tokenBox.value);
  else localStorage.removeItem("srrl-token");
}
tokenBox.addEventListener("change", keepToken);
remember.addEventListener("change", keepToken);
$("sound").checked = localStorage.getItem("srrl-sound") === "1";
$("sound").addEventListener("change", (e) => localStorage.setItem("srrl-sound", e.target.checked ? "1" : "0"));

function say(text, bad = false) {
  const m = $("message");
  m.textContent = text;
  m.style.color = bad ? "var(--held)" : "var(--ok)";
}

async function post(path, body, needsToken) {  // null unless it was done; says why
  const headers = { "Content-Type": "application/json" };
  if (tokenBox.value) headers.Authorization = `Bearer ${tokenBox.value.trim()}`;
  if (needsToken && !tokenBox.value) { say("Enter the operator token first.", true); tokenBox.focus(); return null; }
  let r;
  try {
    r = await fetch(path, { method: "POST", headers, body: body ? JSON.stringify(body) : undefined });
  } catch (e) {
    say(`The ${SERVER} cannot be reached: the request was NOT delivered.`, true);
    return null;
  }
  const data = await r.json().catch(() => ({}));
  const detail = Array.isArray(data.detail) ? data.detail.map((d) => d.msg).join("; ") : data.detail;
  if (!r.ok) {
    // a fleet-wide action answers per robot: say each refusal
    const per = data.robots ? Object.entries(data.robots).filter(([, a]) => a.code !== 200).map(([k, a]) => `${k}: ${a.code} ${a.detail || ""}`).join("; ") : "";
    say(`${r.status}: ${detail || per || r.statusText}`, true);
  }
  return r.ok ? data : null;
}

function beep() {
  try {
    const ctx = new AudioContext(), osc = ctx.createOscillator();
    osc.frequency.value = 880; osc.connect(ctx.destination); osc.start(); osc.stop(ctx.currentTime + 0.4);
  } catch (e) { /* no audio: the colour and the title still say it */ }
}
