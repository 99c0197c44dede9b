/* IAGF-SA operator input, injected into viser's client page (see app/page.py).
 *
 * 1. Gives this tab its own random id and moves the page to /session/<tab>: viser's client then
 *    opens its websocket at that path, so the server knows which tab a viewer belongs to.
 *    A reload makes a new id, hence a new session.
 * 2. Reads the operator's device and sends a deflection u (|u| <= 1) in the desk plane over
 *    /ws/input at 60 Hz: {"type": "input", seq, t, v: [u_x, u_y], grasp, device}.
 *      - Gamepad API, standard mapping: left stick (up = +x away from the base, right = -y),
 *        button A (0) grasps, optional dead-man: LB (4) must be held.
 *      - WebHID SpaceMouse (3Dconnexion, vendor 0x256f; older ones 0x046d): cap translation
 *        (push away = +x, push right = -y), left button grasps.
 *      - Keyboard: W/A/S/D or arrows (up = +x, left = +y), Space grasps. While keyboard driving
 *        is on these keys are taken in the capture phase, so viser's camera keys do not move
 *        the view; they pass through whenever a text field has focus.
 *    The server treats the command as a 150 ms lease (it never trusts this script for that).
 * 3. An on-page device tester: raw and processed deflection, deadzone and sensitivity, the
 *    server's lease status and the input-to-state latency; rumble on a toggle, of the strength
 *    the server sends (free play: the field's resistance; a study: the same rule for every
 *    method, or none) — this script computes no feedback of its own.
 * The input socket's first message is {"type": "auth", key}: the tab's key, which the server
 * put in the free-play page (data-key) or gave the study page (sessionStorage, set by the
 * participant page when it bound the trial). A tab id alone drives nothing.
 */
(function () {
  "use strict";
  const SEND_HZ = 60;
  const SPACEMOUSE_FULL = 350; // counts at full deflection
  const SPACEMOUSE_VENDORS = [0x256f, 0x046d];
  const DRIVE_KEYS = {
    KeyW: [1, 0], ArrowUp: [1, 0], KeyS: [-1, 0], ArrowDown: [-1, 0],
    KeyA: [0, 1], ArrowLeft: [0, 1], KeyD: [0, -1], ArrowRight: [0, -1],
  };

  function newTabId() {
    const b = new Uint8Array(16);
    crypto.getRandomValues(b);
    return btoa(String.fromCharCode.apply(null, b)).replace(/\+/g, "-").replace(/\//g, "_")
      .replace(/=+$/, "");
  }
  // A study page is given its tab (and path) by the server: data-tab, data-base.
  const script = document.currentScript;
  const given = script && script.dataset.tab;
  const tab = given && /^[A-Za-z0-9_-]{16,64}$/.test(given) ? given : newTabId();
  history.replaceState(null, "", ((script && script.dataset.base) || "/session/") + tab);
  function inputKey() {
    if (script && script.dataset.key) return script.dataset.key;
    try { return sessionStorage.getItem("iagf-input-key:" + tab) || ""; } catch (e) { return ""; }
  }

  const settings = loadSettings();
  function loadSettings() {
    const d = { deadzone: 0.12, sensitivity: 1.0, deadman: false, rumble: true, keyboard: true,
                device: "auto", collapsed: false };
    try { return Object.assign(d, JSON.parse(localStorage.getItem("iagf.input") || "{}")); }
    catch (e) { return d; }
  }
  function saveSettings() {
    try { localStorage.setItem("iagf.input", JSON.stringify(settings)); } catch (e) { /* private mode */ }
  }

  const st = {
    tab, seq: 0, sent: 0, paused: false, ws: null, wsOpen: false, server: null, hello: null,
    lastError: null, latencies: [], raw: { gamepad: null, spacemouse: null, keyboard: null },
    u: [0, 0], grasp: false, device: "keyboard", ended: false,
  };

  // ------------------------------------------------------------------ devices
  const keysDown = new Set();
  function typingTarget(e) {
    const t = e.target;
    if (!t || !t.tagName) return false;
    const tag = t.tagName.toLowerCase();
    return tag === "input" || tag === "textarea" || tag === "select" || t.isContentEditable;
  }
  function onKey(e, down) {
    if (!settings.keyboard || typingTarget(e)) return;
    if (!(e.code in DRIVE_KEYS) && e.code !== "Space") return;
    e.preventDefault();
    e.stopImmediatePropagation();
    if (down) keysDown.add(e.code); else keysDown.delete(e.code);
  }
  window.addEventListener("keydown", (e) => onKey(e, true), true);
  window.addEventListener("keyup", (e) => onKey(e, false), true);
  window.addEventListener("blur", () => keysDown.clear());

  function readKeyboard() {
    let x = 0, y = 0;
    for (const k of keysDown) { if (DRIVE_KEYS[k]) { x += DRIVE_KEYS[k][0]; y += DRIVE_KEYS[k][1]; } }
    const n = Math.hypot(x, y);
    if (n > 1) { x /= n; y /= n; }
    return { u: [x, y], grasp: keysDown.has("Space"), enable: true, name: "keyboard" };
  }

  function readGamepad() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    for (const p of pads || []) {
      if (!p || !p.connected) continue;
      const ax = p.axes || [], bt = p.buttons || [];
      const pressed = (i) => !!(bt[i] && (bt[i].pressed || bt[i].value > 0.5));
      return { u: [-(ax[1] || 0), -(ax[0] || 0)], grasp: pressed(0), enable: pressed(4),
               name: p.id || "gamepad", pad: p, raw: [ax[0] || 0, ax[1] || 0] };
    }
    return null;
  }

  const mouse = { device: null, t: [0, 0, 0], buttons: 0, name: null };
  function onHidReport(ev) {
    const d = ev.data;
    if (ev.reportId === 1 && d.byteLength >= 6) {
      mouse.t = [d.getInt16(0, true), d.getInt16(2, true), d.getInt16(4, true)];
    } else if (ev.reportId === 3 && d.byteLength >= 1) {
      mouse.buttons = d.getUint8(0);
    }
  }
  async function attachHid(dev) {
    if (!dev) return;
    if (!dev.opened) await dev.open();
    dev.addEventListener("inputreport", onHidReport);
    mouse.device = dev;
    mouse.name = dev.productName || "SpaceMouse";
    render();
  }
  async function connectSpaceMouse() {
    if (!navigator.hid) { st.lastError = "WebHID is not available in this browser"; render(); return; }
    try {
      const devs = await navigator.hid.requestDevice(
        { filters: SPACEMOUSE_VENDORS.map((v) => ({ vendorId: v })) });
      if (devs && devs.length) await attachHid(devs[0]);
    } catch (e) { st.lastError = "SpaceMouse: " + e.message; render(); }
  }
  if (navigator.hid && navigator.hid.getDevices) {
    navigator.hid.getDevices().then((devs) => {
      const d = (devs || []).find((x) => SPACEMOUSE_VENDORS.includes(x.vendorId));
      if (d) attachHid(d);
    }).catch(() => {});
  }
  function readSpaceMouse() {
    if (!mouse.device) return null;
    const [tx, ty] = mouse.t;
    return { u: [-ty / SPACEMOUSE_FULL, -tx / SPACEMOUSE_FULL], grasp: (mouse.buttons & 1) !== 0,
             enable: true, name: mouse.name, raw: [tx, ty] };
  }

  function shape(u, deadzone, gain) {
    const r = Math.hypot(u[0], u[1]);
    if (r <= deadzone || r === 0) return [0, 0];
    let s = Math.min(1, (r - deadzone) / (1 - deadzone)) * gain;
    s = Math.min(1, s);
    return [u[0] / r * s, u[1] / r * s];
  }

  function sample() {
    const gp = readGamepad(), sm = readSpaceMouse(), kb = readKeyboard();
    st.raw = { gamepad: gp, spacemouse: sm, keyboard: kb };
    const cands = [];
    if (gp && (settings.device === "auto" || settings.device === "gamepad")) {
      const ok = !settings.deadman || gp.enable;
      cands.push({ dev: "gamepad", u: ok ? shape(gp.u, settings.deadzone, settings.sensitivity) : [0, 0],
                   grasp: ok && gp.grasp });
    }
    if (sm && (settings.device === "auto" || settings.device === "spacemouse")) {
      cands.push({ dev: "spacemouse", u: shape(sm.u, settings.deadzone, settings.sensitivity),
                   grasp: sm.grasp });
    }
    if (settings.keyboard && (settings.device === "auto" || settings.device === "keyboard")) {
      cands.push({ dev: "keyboard", u: shape(kb.u, 0, settings.sensitivity), grasp: kb.grasp });
    }
    let best = { dev: cands.length ? cands[0].dev : "keyboard", u: [0, 0], grasp: false };
    for (const c of cands) if (Math.hypot(c.u[0], c.u[1]) > Math.hypot(best.u[0], best.u[1])) best = c;
    best.grasp = cands.some((c) => c.grasp);
    return best;
  }

  // ------------------------------------------------------------------ websocket
  let backoff = 250;
  function connect() {
    if (st.ended) return;
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const ws = new WebSocket(`${proto}//${location.host}/ws/input?tab=${encodeURIComponent(tab)}`);
    st.ws = ws;
    ws.onopen = () => { st.wsOpen = true; backoff = 250; ws.send(JSON.stringify({ type: "auth", key: inputKey() })); render(); };
    ws.onclose = () => {
      st.wsOpen = false; st.hello = null; render();
      if (!st.ended) setTimeout(connect, backoff);
      backoff = Math.min(backoff * 2, 4000);
    };
    ws.onmessage = (ev) => {
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      window.dispatchEvent(new CustomEvent("iagf-message", { detail: m }));  // study pages listen
      if (m.type === "state") onState(m);
      else if (m.type === "hello") { st.hello = m; sendVisibility(); }
      else if (m.type === "error") { st.lastError = m.error; if (m.fatal) render(); }
      else if (m.type === "ended") { st.ended = true; st.lastError = "session ended: " + m.reason; render(); }
    };
  }
  function now() { return performance.timeOrigin + performance.now(); }
  function send(obj) {
    if (!st.ws || st.ws.readyState !== 1 || !st.hello) return false;
    st.ws.send(JSON.stringify(obj));
    st.sent++;
    return true;
  }
  function sendVisibility() {
    send({ type: "visibility", seq: ++st.seq, t: now(), hidden: document.hidden });
  }
  document.addEventListener("visibilitychange", sendVisibility);
  window.addEventListener("pagehide", () => send({ type: "visibility", seq: ++st.seq, t: now(), hidden: true }));

  let lastSeqSeen = -1;
  let lastRumble = 0;
  function onState(m) {
    st.server = m;
    if (m.seq > lastSeqSeen && m.t > 0) {
      lastSeqSeen = m.seq;
      st.latencies.push(now() - m.t);
      if (st.latencies.length > 120) st.latencies.shift();
      st.rtt = st.latencies[st.latencies.length - 1];  // reported in the next inputs (the trial's record)
    }
    const pad = st.raw.gamepad && st.raw.gamepad.pad;
    const t = performance.now();
    // the strength is the server's: "rumble" (a study: the same rule for every method, 0 when
    // the study has no rumble) or, in free play, the field's "resistance"
    const strength = typeof m.rumble === "number" ? m.rumble : typeof m.resistance === "number" ? m.resistance : 0;
    if (settings.rumble && pad && pad.vibrationActuator && strength > 0.02 && t - lastRumble > 100) {
      lastRumble = t;
      pad.vibrationActuator.playEffect("dual-rumble",
        { duration: 120, strongMagnitude: Math.min(1, strength), weakMagnitude: Math.min(1, strength * 0.5) })
        .catch(() => {});
    }
  }

  function tick() {
    const s = sample();
    st.u = s.u; st.grasp = s.grasp; st.device = s.dev;
    if (!st.paused && !document.hidden) {
      const msg = { type: "input", seq: ++st.seq, t: now(), v: [s.u[0], s.u[1]], grasp: s.grasp, device: s.dev };
      // the latest input→state round trip [ms]: recorded per trial by the server, never used to steer
      if (Number.isFinite(st.rtt) && st.rtt >= 0 && st.rtt <= 60000) msg.rtt = Math.round(st.rtt * 10) / 10;
      send(msg);
    }
  }
  setInterval(tick, 1000 / SEND_HZ);
  setInterval(render, 100);

  // ------------------------------------------------------------------ device tester panel
  let root = null, els = {};
  function el(tag, attrs, kids) {
    const e = document.createElement(tag);
    for (const k in attrs || {}) {
      if (k === "text") e.textContent = attrs[k]; else if (k.startsWith("on")) e.addEventListener(k.slice(2), attrs[k]);
      else e.setAttribute(k, attrs[k]);
    }
    for (const c of kids || []) e.appendChild(c);
    return e;
  }
  function slider(label, key, min, max, step) {
    const val = el("span", { class: "iagf-val", text: settings[key].toFixed(2) });
    const inp = el("input", { type: "range", min, max, step, value: settings[key], "data-setting": key,
      oninput: (e) => { settings[key] = parseFloat(e.target.value); val.textContent = settings[key].toFixed(2); saveSettings(); } });
    return el("label", { class: "iagf-row" }, [el("span", { text: label }), inp, val]);
  }
  function check(label, key) {
    const inp = el("input", { type: "checkbox", "data-setting": key,
      onchange: (e) => { settings[key] = e.target.checked; saveSettings(); if (key === "keyboard") keysDown.clear(); } });
    inp.checked = !!settings[key];
    return el("label", { class: "iagf-check" }, [inp, el("span", { text: label })]);
  }
  function build() {
    if (root) return;  // one panel per page, whoever asks first (render's timer or page load)
    const sel = el("select", { "data-setting": "device", onchange: (e) => { settings.device = e.target.value; saveSettings(); } },
      ["auto", "gamepad", "spacemouse", "keyboard"].map((d) => el("option", { value: d, text: d })));
    sel.value = settings.device;
    els.dot = el("span", { class: "iagf-dot" });
    els.lease = el("span", { class: "iagf-lease", text: "…" });
    els.canvas = el("canvas", { width: 88, height: 88, class: "iagf-pad" });
    els.nums = el("pre", { class: "iagf-nums" });
    els.devs = el("div", { class: "iagf-devs" });
    els.err = el("div", { class: "iagf-err" });
    els.body = el("div", { class: "iagf-body" }, [
      el("div", { class: "iagf-row" }, [el("span", { text: "Device" }), sel]),
      els.devs,
      el("div", { class: "iagf-tester" }, [els.canvas, els.nums]),
      slider("Deadzone", "deadzone", 0, 0.5, 0.01),
      slider("Sensitivity", "sensitivity", 0.2, 1.5, 0.05),
      el("div", { class: "iagf-checks" }, [check("Dead-man (hold LB)", "deadman"), check("Rumble", "rumble"),
                                            check("Keyboard driving", "keyboard")]),
      el("button", { class: "iagf-btn", type: "button", id: "iagf-connect-spacemouse",
                     onclick: connectSpaceMouse, text: "Connect SpaceMouse…" }),
      el("div", { class: "iagf-hint", text: "Stick / cap / W A S D: up = away from the base. A / button / Space: grasp." }),
      els.err,
    ]);
    const head = el("div", { class: "iagf-head", onclick: () => { settings.collapsed = !settings.collapsed; saveSettings(); render(); } },
      [els.dot, el("b", { text: "Operator input" }), els.lease]);
    root = el("div", { id: "iagf-input-panel" }, [head, els.body]);
    document.body.appendChild(root);
  }
  function pct(a, q) {
    if (!a.length) return NaN;
    const s = a.slice().sort((x, y) => x - y);
    return s[Math.min(s.length - 1, Math.floor(q * s.length))];
  }
  function render() {
    if (!root) { if (document.body) build(); else return; }
    root.classList.toggle("collapsed", !!settings.collapsed);
    const srv = st.server;
    els.dot.className = "iagf-dot " + (st.wsOpen ? (srv && srv.live ? "live" : "idle") : "down");
    els.lease.textContent = !st.wsOpen ? "offline" : srv ? (srv.live ? "live" : srv.reason) : "connecting";
    const gp = st.raw.gamepad, sm = st.raw.spacemouse;
    els.devs.textContent = [
      "gamepad: " + (gp ? gp.name.slice(0, 38) : "none (press a button)"),
      "SpaceMouse: " + (sm ? sm.name : navigator.hid ? "not connected" : "WebHID unavailable"),
      "keyboard: " + (settings.keyboard ? "on" : "off"),
    ].join("\n");
    const lat = pct(st.latencies, 0.5);
    els.nums.textContent =
      `active  ${st.device}\n` +
      `u       [${st.u[0].toFixed(2)}, ${st.u[1].toFixed(2)}]\n` +
      `grasp   ${st.grasp ? "yes" : "no"}\n` +
      `seq     ${st.seq}\n` +
      `x [m]   ${srv ? "[" + srv.x[0].toFixed(3) + ", " + srv.x[1].toFixed(3) + "]" : "—"}\n` +
      `method  ${srv ? srv.method : "—"}\n` +
      `latency ${isNaN(lat) ? "—" : lat.toFixed(0) + " ms"}` +
      (srv && typeof srv.resistance === "number" ? `\nresist  ${srv.resistance.toFixed(2)}` : "");
    els.err.textContent = st.lastError || "";
    drawPad();
  }
  function drawPad() {
    const c = els.canvas, g = c.getContext("2d"), r = c.width / 2 - 4, o = c.width / 2;
    g.clearRect(0, 0, c.width, c.height);
    g.strokeStyle = "#cbd5e1"; g.lineWidth = 1;
    g.beginPath(); g.arc(o, o, r, 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.arc(o, o, r * settings.deadzone, 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.moveTo(o - r, o); g.lineTo(o + r, o); g.moveTo(o, o - r); g.lineTo(o, o + r); g.stroke();
    // screen: up = +x, right = -y
    const px = (u) => [o - u[1] * r, o - u[0] * r];
    const raw = st.raw[st.device];
    if (raw && raw.u) {
      const [a, b] = px(raw.u);
      g.fillStyle = "#94a3b8"; g.beginPath(); g.arc(a, b, 3, 0, 2 * Math.PI); g.fill();
    }
    const [a, b] = px(st.u);
    g.strokeStyle = "#dc2626"; g.lineWidth = 2; g.beginPath(); g.moveTo(o, o); g.lineTo(a, b); g.stroke();
    g.fillStyle = st.grasp ? "#16a34a" : "#dc2626"; g.beginPath(); g.arc(a, b, 4, 0, 2 * Math.PI); g.fill();
  }

  window.iagfInput = {
    state: st, settings,
    pause(on) { st.paused = !!on; },
    latencyP50() { return pct(st.latencies, 0.5); },
    connectSpaceMouse,
  };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", () => { build(); connect(); });
  else { build(); connect(); }
})();
