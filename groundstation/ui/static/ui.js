// The operator page's logic: one websocket to groundstation/ui/server.py (JSON state in, JPEG
// tiles in as binary frames, commands out), rendering at the display's pace, keyboard and
// gamepad (Gamepad API) sticks for the leader with a dead-man (keys released, page hidden or
// window left -> zero command at once; the server zeroes it too after 0.5 s of silence).
"use strict";

const $ = (id) => document.getElementById(id);
const STICK_PERIOD_MS = 50;          // 20 Hz while a stick is off centre
const ZERO_REPEATS = 3;              // a released stick sends zero a few times (one may be lost)
const GAMEPAD_DEADZONE = 0.12;
const KEYMAP = {
  KeyW: ["forward", 1], ArrowUp: ["forward", 1], KeyS: ["forward", -1], ArrowDown: ["forward", -1],
  KeyD: ["yaw", 1], ArrowRight: ["yaw", 1], KeyA: ["yaw", -1], ArrowLeft: ["yaw", -1],
  KeyR: ["vertical", 1], PageUp: ["vertical", 1], KeyF: ["vertical", -1], PageDown: ["vertical", -1],
};

const ui = {
  ws: null, hello: null, state: null, tiles: {}, dirty: false, controls: false,
  keys: new Set(), sent: { forward: 0, vertical: 0, yaw: 0 }, zeroLeft: 0, source: "none",
  pad: { buttons: [] }, statesSeen: 0, rateT0: performance.now(), rate: 0, lastEventId: 0,
  framesSeen: 0,
};
window.blimpUi = ui;   // for the browser tests and the curious

function send(obj) {
  if (ui.ws && ui.ws.readyState === WebSocket.OPEN) ui.ws.send(JSON.stringify(obj));
}

// ---- connection -------------------------------------------------------------------------------

function connect() {
  const token = new URLSearchParams(location.search).get("token") || "";
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws?token=${encodeURIComponent(token)}`);
  ws.binaryType = "arraybuffer";
  ui.ws = ws;
  ws.onopen = () => setConn(true);
  ws.onclose = () => { setConn(false); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (typeof ev.data !== "string") { onFrame(ev.data); return; }
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") onHello(msg);
    else if (msg.type === "state") onState(msg);
    else if (msg.type === "events") onEvents(msg.events);
    else if (msg.type === "refused") logLocal(`refused ${msg.what}: ${msg.text}`);
    else if (msg.type === "pong" && ui.onPong) ui.onPong(msg);
  };
}

function setConn(ok) {
  const el = $("conn");
  el.textContent = ok ? "connected" : "disconnected";
  el.className = "badge " + (ok ? "ok" : "bad");
}

function onHello(msg) {
  ui.hello = msg;
  ui.controls = msg.controls;
  $("readonly").hidden = msg.controls;
  for (const b of document.querySelectorAll("header button, .tile button")) b.disabled = !msg.controls;
  $("truth-caption").textContent = msg.truth ? "ground truth (simulation: blimp-sitl --log)"
                                             : "ground truth: none (not a simulation)";
  buildTiles(msg.order, msg.colours, msg.video);
}

function onState(msg) {
  ui.state = msg;
  ui.statesSeen++;
  const now = performance.now();
  if (now - ui.rateT0 >= 1000) {
    ui.rate = (ui.statesSeen * 1000) / (now - ui.rateT0);
    ui.statesSeen = 0; ui.rateT0 = now;
  }
  if (!ui.dirty) { ui.dirty = true; requestAnimationFrame(render); }
}

// ---- tiles --------------------------------------------------------------------------------------

function buildTiles(order, colours, video) {
  const box = $("tiles");
  box.textContent = "";
  ui.tiles = {};
  const tpl = $("tile-template");
  order.forEach((sysid, i) => {
    const el = tpl.content.firstElementChild.cloneNode(true);
    el.id = `tile-${sysid}`;
    el.dataset.sysid = sysid;
    el.dataset.frames = "0";
    el.querySelector(".swatch").style.background = colours[sysid];
    el.querySelector(".name").textContent = `Blimp ${sysid}`;
    el.querySelector(".hotkey").textContent = i < 9 ? String(i + 1) : "";
    const canvas = el.querySelector(".cam-canvas");
    if (video === "mjpeg") {
      const img = document.createElement("img");
      img.src = `/video/${sysid}.mjpg`;
      img.alt = `camera of blimp ${sysid}`;
      canvas.replaceWith(img);
    }
    el.querySelector(".cam").addEventListener("click", () => pickLeader(sysid));
    el.querySelector(".lead").addEventListener("click", () => pickLeader(sysid));
    el.querySelector(".arm").addEventListener("click", () => send({ type: "arm", sysid }));
    el.querySelector(".disarm").addEventListener("click", () => send({ type: "disarm", sysid }));
    for (const b of el.querySelectorAll("button")) b.disabled = !ui.controls;
    box.appendChild(el);
    const q = (c) => el.querySelector(c);
    ui.tiles[sysid] = {
      el, canvas: video === "mjpeg" ? null : canvas, ctx: video === "mjpeg" ? null : canvas.getContext("2d"),
      frames: 0, role: q(".role"), asked: q(".asked"), sees: q(".sees"), height: q(".height"), battery: q(".battery"),
      attitude: q(".attitude"), rotors: q(".rotors"), mode: q(".mode"), armed: q(".armed"),
      failsafe: q(".failsafe"), link: q(".link"), camera: q(".camera"), cache: {},
    };
  });
}

async function onFrame(buf) {
  const bytes = new Uint8Array(buf);
  const sysid = bytes[0];
  const t = ui.tiles[sysid];
  try {
    if (t && t.ctx) {
      const bmp = await createImageBitmap(new Blob([bytes.subarray(1)], { type: "image/jpeg" }));
      if (t.canvas.width !== bmp.width) { t.canvas.width = bmp.width; t.canvas.height = bmp.height; }
      t.ctx.drawImage(bmp, 0, 0);
      bmp.close();
      t.frames++;
      ui.framesSeen++;
      t.el.dataset.frames = String(t.frames);
    }
  } finally {
    send({ type: "frame_ack", sysid });    // per-tile flow control: the next one may come
  }
}

function pickLeader(sysid) { send({ type: "leader", sysid }); }

// ---- rendering ------------------------------------------------------------------------------------

const deg = (r) => (r == null ? "-" : `${(r * 180 / Math.PI).toFixed(1)}\u00b0`);
const fix = (v, n = 2, unit = "") => (v == null ? "-" : `${v.toFixed(n)}${unit}`);

function setText(t, key, el, text) {
  if (t.cache[key] !== text) { t.cache[key] = text; el.textContent = text; }
}
function setHtml(t, key, el, html) {
  if (t.cache[key] !== html) { t.cache[key] = html; el.innerHTML = html; }
}

function roleText(b) {
  if (b.role === "leader") {
    if (b.slot_mode === "handover") return "LEADER (turning to hand over)";
    return b.look_round ? "LEADER (look-round)" : "LEADER";
  }
  if (b.role === "follower") {
    const how = { slot: "at its slot", separating: "keeping apart", holding: "holding", "pre-turn": "turning toward the leader",
                  fallback: "distance/bearing only" }[b.slot_mode];
    return `follows ${b.follows}` + (how ? ` (${how})` : "");
  }
  if (b.role === "searching") return `searching for ${b.follows}`;
  return b.role;
}

function render() {
  ui.dirty = false;
  const s = ui.state;
  if (!s) return;
  $("rate").textContent = `${ui.rate.toFixed(1)} Hz`;
  $("leader").textContent = String(s.leader);
  $("pending").textContent = s.pending ? `switch to ${s.pending} pending` : "";
  renderAlerts(s);
  for (const b of s.blimps) renderTile(b);
  renderCommand(s);
  drawEstimated(s);
  drawTruth(s);
}

function renderAlerts(s) {
  const parts = [];
  for (const a of s.alerts) {
    parts.push(`<div class="alert ${a.kind}" data-kind="${a.kind}" data-sysid="${a.sysid}">` +
      `${a.kind === "leader_selection" ? "\u26a0 leader-selection error: " : ""}${esc(a.text)}</div>`);
  }
  for (const b of s.blimps) {
    if (b.role === "searching" && !s.alerts.some((a) => a.kind === "lost_leader" && a.sysid === b.sysid)) {
      parts.push(`<div class="alert searching" data-kind="searching" data-sysid="${b.sysid}">blimp ${b.sysid} ` +
        `is searching for blimp ${b.follows} (rotating in place)${b.search_s != null ? `, ${b.search_s.toFixed(0)} s` : ""}</div>`);
    }
  }
  if (s.pending && !s.alerts.some((a) => a.kind === "leader_selection")) {
    parts.push(`<div class="alert pending" data-kind="pending">switching the lead to blimp ${s.pending}: ` +
      `waiting for mutual visibility (<kbd>Esc</kbd> cancels)</div>`);
  }
  if (s.proposal) {
    parts.push(`<div class="alert proposal" data-kind="proposal">assistant: ${esc(s.proposal.text)} ` +
      `<button type="button" data-act="accept">Accept <kbd>Y</kbd></button>` +
      `<button type="button" data-act="ignore">Ignore <kbd>N</kbd></button></div>`);
  }
  const html = parts.join("");
  const box = $("alerts");
  if (box.dataset.html !== html) { box.dataset.html = html; box.innerHTML = html; }
}

$("alerts").addEventListener("click", (ev) => {
  const act = ev.target.closest("button")?.dataset.act;
  if (act) send({ type: act });
});

function esc(text) {
  return String(text).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
}

function renderTile(b) {
  const t = ui.tiles[b.sysid];
  if (!t) return;
  const el = t.el;
  el.classList.toggle("leader", b.leader);
  el.classList.toggle("pending", b.pending);
  el.dataset.role = b.role;
  setText(t, "role", t.role, roleText(b));
  t.asked.hidden = !b.pending;
  t.role.className = `role ${b.role}`;
  const sees = b.detections.map((d) => `<span style="color:${ui.hello.colours[d.sysid]}">B${d.sysid}</span>` +
    (d.distance_m != null ? ` ${d.distance_m.toFixed(2)} m` : "") +
    (d.bearing_rad != null ? ` ${deg(d.bearing_rad)}` : ""));
  setHtml(t, "sees", t.sees, sees.length ? `sees ${sees.join(", ")}` : "sees no blimp");
  const tel = b.telemetry;
  const stale = tel && tel.age_s > 1.0 ? " (stale)" : "";
  setText(t, "height", t.height, tel ? `${fix(tel.height_m, 2, " m")}${stale}` : "-");
  setText(t, "battery", t.battery, fix(b.battery_v, 2, " V"));
  setText(t, "attitude", t.attitude, tel ? `roll ${deg(tel.roll_rad)}  pitch ${deg(tel.pitch_rad)}  yaw ${deg(tel.yaw_rad)}` : "-");
  if (tel) {
    const html = tel.rotor.map((v) => {
      const w = Math.min(Math.abs(v || 0), 1) * 50;
      return `<span class="rotor" title="${fix(v, 2)}"><i style="left:${v >= 0 ? 50 : 50 - w}%;width:${w}%"></i></span>`;
    }).join("");
    setHtml(t, "rotors", t.rotors, html);
  }
  setText(t, "mode", t.mode, tel ? tel.mode : "-");
  setHtml(t, "armed", t.armed, tel ? (tel.armed ? '<span class="bad-text">ARMED</span>' : "disarmed") : "-");
  setHtml(t, "failsafe", t.failsafe, tel ? (tel.failsafe.length ? `<span class="bad-text">${tel.failsafe.join(", ")}</span>`
    : '<span class="ok-text">none</span>') : "-");
  const l = b.link;
  const linkText = l.alive ? `<span class="ok-text">up</span> ${fix(l.quality == null ? null : l.quality * 100, 0, " %")}` +
      ` latency ${fix(l.latency_ms, 1, " ms")}${l.predicted ? " (predicted past)" : ""}` :
      `<span class="bad-text">${l.connected ? "silent" : "down"}</span>`;
  setHtml(t, "link", t.link, linkText);
  const c = b.camera;
  setHtml(t, "camera", t.camera, c.live ? `${c.fps.toFixed(0)} fps, shown ${t.frames}` : '<span class="bad-text">no frames</span>');
}

function setBar(name, sent, applied) {
  const w = Math.min(Math.abs(sent), 1) * 50;
  const bar = $(`sent-${name}`);
  bar.style.left = `${sent >= 0 ? 50 : 50 - w}%`;
  bar.style.width = `${w}%`;
  $(`applied-${name}`).style.left = `${50 + 50 * Math.max(-1, Math.min(1, applied || 0))}%`;
  $(`val-${name}`).textContent = (applied || 0).toFixed(2);
}

function renderCommand(s) {
  for (const k of ["forward", "vertical", "yaw"]) setBar(k, ui.sent[k], s.command[k]);
  $("input-source").textContent = ui.source;
  const live = ["forward", "vertical", "yaw"].some((k) => s.command[k]);
  $("deadman").textContent = live ? `commanding blimp ${s.leader}` : "dead-man: zero command";
}

// ---- top view -----------------------------------------------------------------------------------

function drawBlimp(ctx, x, y, yaw, colour, label, leader, dashed) {
  // yaw: NED, clockwise from north; canvas: up = north
  ctx.save();
  ctx.translate(x, y);
  ctx.rotate(yaw);
  ctx.beginPath();
  ctx.ellipse(0, 0, 5, 11, 0, 0, 2 * Math.PI);
  ctx.fillStyle = colour;
  ctx.globalAlpha = dashed ? 0.35 : 0.9;
  ctx.fill();
  ctx.globalAlpha = 1;
  ctx.strokeStyle = leader ? "#f5c542" : "#111";
  ctx.lineWidth = leader ? 3 : 1;
  ctx.stroke();
  ctx.beginPath(); ctx.moveTo(0, -11); ctx.lineTo(0, -19); ctx.strokeStyle = "#fff"; ctx.lineWidth = 2; ctx.stroke();
  ctx.restore();
  ctx.fillStyle = "#fff";
  ctx.font = "11px DejaVu Sans, sans-serif";
  ctx.fillText(label, x + 9, y + 4);
}

function drawEstimated(s) {
  const c = $("view-est"), ctx = c.getContext("2d");
  const W = c.width, H = c.height;
  let extent = 2;               // m: zoom out until every placed blimp fits
  for (const p of Object.values(s.estimated)) extent = Math.max(extent, Math.abs(p.n) + 0.6, Math.abs(p.e) + 0.6);
  const scale = (Math.min(W, H) / 2 - 4) / extent;  // px per m
  ctx.clearRect(0, 0, W, H);
  ctx.strokeStyle = "#262c33"; ctx.lineWidth = 1;
  for (let m = -Math.ceil(extent); m <= Math.ceil(extent); m++) {
    ctx.beginPath(); ctx.moveTo(W / 2 + m * scale, 0); ctx.lineTo(W / 2 + m * scale, H); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(0, H / 2 + m * scale); ctx.lineTo(W, H / 2 + m * scale); ctx.stroke();
  }
  const pos = (p) => [W / 2 + p.e * scale, H / 2 - p.n * scale];
  const unplaced = [];
  for (const b of s.blimps) {
    const p = s.estimated[String(b.sysid)];
    if (!p) { unplaced.push(`${b.sysid} (${roleText(b)})`); continue; }
    const tgt = s.estimated[String(b.follows)];
    if (tgt && b.role === "follower") {
      const [x0, y0] = pos(p), [x1, y1] = pos(tgt);
      ctx.strokeStyle = "#4f8bc9"; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke(); ctx.setLineDash([]);
    }
  }
  ui.drawn = {};                // what the view drew, canvas px (for the browser tests)
  for (const b of s.blimps) {
    const p = s.estimated[String(b.sysid)];
    if (!p) continue;
    const [x, y] = pos(p);
    ui.drawn[b.sysid] = { x, y, yaw: p.yaw || 0, cx: W / 2, cy: H / 2, scale };
    drawBlimp(ctx, x, y, p.yaw || 0, ui.hello.colours[b.sysid], String(b.sysid), b.leader, p.observable === false);
  }
  $("unplaced").textContent = unplaced.length ? `not placed (no track): ${unplaced.join(", ")}` : "";
}

function drawTruth(s) {
  const c = $("view-truth"), ctx = c.getContext("2d");
  const W = c.width, H = c.height;
  ctx.clearRect(0, 0, W, H);
  if (!s.truth) { ctx.fillStyle = "#8b96a3"; ctx.fillText("no ground truth", 10, 20); return; }
  // the room the truth file gives (`# room_m=`), else sitl's default lab: 12 m north x 8 m east
  const room = s.truth_room || { n: 12, e: 8 };
  const scale = Math.min((W - 10) / room.e, (H - 10) / room.n);
  const ox = (W - room.e * scale) / 2, oy = (H - room.n * scale) / 2;
  ctx.strokeStyle = "#55606c"; ctx.strokeRect(ox, oy, room.e * scale, room.n * scale);
  const pos = (p) => [ox + p.e * scale, oy + (room.n - p.n) * scale];
  ui.drawnTruth = { room, px: {} };   // what the view drew, canvas px (for the browser tests)
  for (const b of s.blimps) {
    const p = s.truth[String(b.sysid)];
    if (!p) continue;
    const [x, y] = pos(p);
    ui.drawnTruth.px[b.sysid] = { x, y };
    drawBlimp(ctx, x, y, p.yaw, ui.hello.colours[b.sysid], String(b.sysid), b.leader, false);
  }
}

// ---- event log ----------------------------------------------------------------------------------

function onEvents(events) {
  const list = $("events");
  for (const e of events) {
    if (e.id <= ui.lastEventId) continue;
    ui.lastEventId = e.id;
    addEvent(e.t_s, e.kind, e.text);
  }
}
function addEvent(t, kind, text) {
  const list = $("events");
  const li = document.createElement("li");
  li.className = `${kind}-ev`;
  li.dataset.kind = kind;
  li.innerHTML = `<span class="t">${Number(t).toFixed(1)}</span>${esc(text)}`;
  list.prepend(li);
  while (list.children.length > 300) list.lastChild.remove();
}
function logLocal(text) { addEvent(ui.state ? ui.state.t_s : 0, "local", text); }

// ---- operator input: keyboard, gamepad, dead-man ------------------------------------------------

function typing(ev) { return ev.target && ["INPUT", "TEXTAREA", "SELECT"].includes(ev.target.tagName); }

window.addEventListener("keydown", (ev) => {
  if (typing(ev) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if (KEYMAP[ev.code]) { ui.keys.add(ev.code); ev.preventDefault(); tick(); return; }
  if (ev.repeat) return;
  if (ev.code === "Space") { ev.preventDefault(); send({ type: "estop" }); return; }
  if (/^Digit[1-9]$/.test(ev.code) && ui.hello) {
    const i = Number(ev.code.slice(5)) - 1;
    if (i < ui.hello.order.length) pickLeader(ui.hello.order[i]);
    return;
  }
  if (ev.code === "Escape") send({ type: "cancel" });
  else if (ev.code === "KeyY") send({ type: "accept" });
  else if (ev.code === "KeyN") send({ type: "ignore" });
});
window.addEventListener("keyup", (ev) => { if (ui.keys.delete(ev.code)) tick(); });
// dead-man: the page stops commanding the moment it is hidden or loses the keyboard
function release() { ui.keys.clear(); ui.pad = { buttons: [] }; tick(true); }
window.addEventListener("blur", release);
document.addEventListener("visibilitychange", () => { if (document.hidden) release(); });
window.addEventListener("pagehide", release);

function gamepadSticks() {
  const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter((p) => p && p.connected) : [];
  if (!pads.length) return null;
  const p = pads[0];
  const dz = (v) => (Math.abs(v || 0) < GAMEPAD_DEADZONE ? 0 : Math.max(-1, Math.min(1, v)));
  const pressed = p.buttons.map((b) => b.pressed);
  const was = ui.pad.buttons;
  const edge = (i) => pressed[i] && !was[i];
  if (edge(1)) send({ type: "estop" });
  if (edge(0)) send({ type: "accept" });
  if (edge(2)) send({ type: "ignore" });
  if ((edge(4) || edge(5)) && ui.state) {
    const order = ui.state.order, i = order.indexOf(ui.state.pending || ui.state.leader);
    pickLeader(order[(i + (edge(5) ? 1 : order.length - 1)) % order.length]);
  }
  ui.pad.buttons = pressed;
  return { forward: -dz(p.axes[1]), yaw: dz(p.axes[0]), vertical: -dz(p.axes[3]), id: p.id };
}

function tick(force) {
  const k = { forward: 0, vertical: 0, yaw: 0 };
  for (const code of ui.keys) { const [axis, v] = KEYMAP[code]; k[axis] += v; }
  let source = ui.keys.size ? "keyboard" : "none";
  const pad = document.hidden ? null : gamepadSticks();
  if (pad && (pad.forward || pad.yaw || pad.vertical) && !ui.keys.size) {
    k.forward = pad.forward; k.yaw = pad.yaw; k.vertical = pad.vertical; source = `gamepad (${pad.id.slice(0, 24)})`;
  }
  for (const a of ["forward", "vertical", "yaw"]) k[a] = Math.max(-1, Math.min(1, k[a]));
  ui.source = source;
  const moving = k.forward || k.vertical || k.yaw;
  const changed = ["forward", "vertical", "yaw"].some((a) => k[a] !== ui.sent[a]);
  ui.sent = k;
  if (moving) { ui.zeroLeft = ZERO_REPEATS; send({ type: "sticks", ...k }); }
  else if (changed || force || ui.zeroLeft > 0) {
    ui.zeroLeft = Math.max(0, ui.zeroLeft - 1);
    send({ type: "sticks", forward: 0, vertical: 0, yaw: 0 });
  }
  if (ui.state) renderCommand(ui.state);
}
setInterval(tick, STICK_PERIOD_MS);

$("estop").addEventListener("click", () => send({ type: "estop" }));
$("arm-all").addEventListener("click", () => send({ type: "arm_all" }));
$("disarm-all").addEventListener("click", () => send({ type: "disarm_all" }));
connect();
