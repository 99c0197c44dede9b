/* IAGF-SA operator input, injected into viser's client page (see app/web/page.py).
 *
 * 1. Gives this tab its own random id and moves the page to /session/<tab>: viser's client then
 *    opens its websocket at that path, so the server knows which tab a viewer belongs to.
 *    A reload makes a new id, hence a new session.
 * 2. Reads the operator's device and sends a deflection u (|u| <= 1) in the desk plane over
 *    /ws/input at 60 Hz: {"type": "input", seq, t, v: [u_x, u_y], grasp, device}. In a 3-D
 *    session (the server's state messages say dims: 3; issue #19) v is [u_x, u_y, u_z] with
 *    u_z > 0 up and |v| <= 1 over all three; in a planar session (dims 2 or none) exactly as above.
 *      - Gamepad API, standard mapping: left stick (up = +x away from the base, right = -y),
 *        button A (0) grasps, optional dead-man: LB (4) must be held. 3-D: z from the right
 *        stick's vertical axis (up = +z) plus the triggers (RT (7) up, LT (6) down), summed and
 *        clipped to [-1, 1]; the deadzone applies to each stick alone (two thumbs).
 *      - WebHID SpaceMouse (3Dconnexion, vendor 0x256f; older ones 0x046d): cap translation
 *        (push away = +x, push right = -y), left button grasps. 3-D: the report's third
 *        translation axis, which is positive with the cap pressed down: lifting the cap = +z.
 *        The deadzone is radial over the cap's translation (one puck).
 *      - Keyboard: W/A/S/D or arrows (up = +x, left = +y), Space grasps; 3-D: E up, Q down
 *        (in a planar session E and Q are no drive keys and pass on). While keyboard driving
 *        is on these keys are taken in the capture phase, before viser or any control sees them:
 *        viser's camera keys do not move the view, a focused dropdown, checkbox, slider or
 *        button neither types "NAsd" nor toggles on Space. They pass through only while a TEXT
 *        field has focus (an editable text-like input, a textarea, contenteditable; viser's
 *        dropdown is a combobox input and is not one). After any control is used (a change, a
 *        click, a chosen dropdown option) focus goes back to the scene, so the keys keep driving.
 *    The server treats the command as a 150 ms lease (it never trusts this script for that).
 *    A study trial page gives the study's device and settings in the attribute
 *    data-study-input = {"device": "gamepad"|"spacemouse", "deadzone", "sensitivity", "deadman"}:
 *    the panel shows them read-only and uses them, stores nothing in localStorage and reads
 *    none of free play's stored settings, drives with that device only (no keyboard, nothing
 *    sent while it is absent, with a notice to connect it). The server enforces the device too.
 * 3. An on-page device tester: raw and processed deflection, deadzone and sensitivity, the
 *    server's lease status and the input-to-state latency; rumble on a toggle, of the strength
 *    the server sends (free play: the field's resistance; a study: the same rule for every
 *    method, or none) — this script computes no feedback of its own.
 * 4. A page whose WebGL renders in software (no GPU: SwiftShader, llvmpipe) says so in the panel
 *    and gets CPU-backed 2-D canvases (see "software rendering" below).
 * The input socket's first message is {"type": "auth", key, software_gl}: the tab's key, which the server
 * put in the free-play page (data-key) or gave the study page (sessionStorage, set by the
 * participant page when it bound the trial). A tab id alone drives nothing.
 */
(function () {
  "use strict";
  const SEND_HZ = 60;
  const SPACEMOUSE_FULL = 350; // counts at full deflection
  const SPACEMOUSE_VENDORS = [0x256f, 0x046d];
  const STUDY_DEVICES = ["gamepad", "spacemouse"];
  /** Input types that take typed text: the drive keys pass through to these (see isTextField). */
  const TEXT_TYPES = new Set(["text", "search", "email", "url", "tel", "password", "number"]);
  const DRIVE_KEYS = {
    KeyW: [1, 0], ArrowUp: [1, 0], KeyS: [-1, 0], ArrowDown: [-1, 0],
    KeyA: [0, 1], ArrowLeft: [0, 1], KeyD: [0, -1], ArrowRight: [0, -1],
  };
  /** The vertical drive keys of a 3-D session: u_z (+1 up). No drive keys in a planar one. */
  const VERTICAL_KEYS = { KeyE: 1, KeyQ: -1 };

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

  const study = parseStudyInput(script ? script.dataset.studyInput : undefined);
  const settings = study ? studySettings(study) : loadSettings();
  /** data-study-input → {device, deadzone, sensitivity, deadman} or {error} (a bad attribute
   *  drives nothing and says what was wrong); undefined when the page is not a study trial.
   *  Keys other than these four are ignored. */
  function parseStudyInput(raw) {
    if (raw === undefined || raw === null) return null;
    let o;
    try { o = JSON.parse(raw); } catch (e) { return { error: "data-study-input is not JSON: " + e.message }; }
    if (!o || typeof o !== "object" || Array.isArray(o)) return { error: "data-study-input must be a JSON object" };
    if (!STUDY_DEVICES.includes(o.device)) {
      return { error: `data-study-input.device must be one of ${STUDY_DEVICES.join(", ")}, got ${JSON.stringify(o.device)}` };
    }
    if (typeof o.deadzone !== "number" || !(o.deadzone >= 0 && o.deadzone < 1)) {
      return { error: `data-study-input.deadzone must be a number in [0, 1), got ${JSON.stringify(o.deadzone)}` };
    }
    if (typeof o.sensitivity !== "number" || !(o.sensitivity > 0 && o.sensitivity <= 5)) {
      return { error: `data-study-input.sensitivity must be a number in (0, 5], got ${JSON.stringify(o.sensitivity)}` };
    }
    if (typeof o.deadman !== "boolean") {
      return { error: `data-study-input.deadman must be true or false, got ${JSON.stringify(o.deadman)}` };
    }
    return { device: o.device, deadzone: o.deadzone, sensitivity: o.sensitivity, deadman: o.deadman };
  }
  function studySettings(s) {
    // device "none" (a bad attribute): no candidate device, nothing is sent
    return Object.freeze({ deadzone: s.error ? 0 : s.deadzone, sensitivity: s.error ? 0 : s.sensitivity,
      deadman: !!s.deadman, rumble: true, keyboard: false, device: s.error ? "none" : s.device });
  }
  const ui = { collapsed: !study && !!settings.collapsed };
  function loadSettings() {
    const d = { deadzone: 0.12, sensitivity: 1.0, deadman: false, rumble: true, keyboard: true,
                device: "auto", collapsed: false };
    try { return Object.assign(d, JSON.parse(localStorage.getItem("iagf.input") || "{}")); }
    catch (e) { return d; }
  }
  function saveSettings() {
    if (study) return;  // a study's settings are the server's: never stored
    settings.collapsed = ui.collapsed;
    try { localStorage.setItem("iagf.input", JSON.stringify(settings)); } catch (e) { /* private mode */ }
  }

  // ------------------------------------------------------------------ software rendering
  // A browser without a GPU draws WebGL in software (SwiftShader, llvmpipe). There, 2-D canvases
  // (viser's uPlot plots, the stick tester) are by default rasterised on the same software "GPU"
  // thread as the 3-D scene, and each redraw waits behind a scene frame: the page stalled for
  // seconds. Such a page gets CPU-backed 2-D canvases (willReadFrequently, the per-canvas form
  // of --disable-accelerated-2d-canvas); this script runs before viser's, so every canvas does.
  const renderInfo = detectRenderer();
  function detectRenderer() {
    try {
      const c = document.createElement("canvas");
      const gl = c.getContext("webgl2") || c.getContext("webgl");
      if (!gl) return { renderer: null, webgl: false, software: true };
      const ext = gl.getExtension("WEBGL_debug_renderer_info");
      const renderer = String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
      const lose = gl.getExtension("WEBGL_lose_context");
      if (lose) lose.loseContext();
      return { renderer, webgl: true, software: /swiftshader|llvmpipe|softpipe|software/i.test(renderer) };
    } catch (e) {
      return { renderer: null, webgl: false, software: false, error: String(e) };
    }
  }
  // Its WebGL contexts also get no multisampling (MSAA): in software every sample is shaded on
  // the CPU, and viser's canvas asks for antialias: true (benchmarks.frame_gaps, variant no-msaa).
  // And the page reports a device pixel ratio of SOFTWARE_DPR: viser's adaptive resolution lowers
  // a slow canvas to 0.75 × the ratio, so the 3-D canvas then draws at half the CSS resolution (a
  // quarter of the pixels to shade); the plots draw at the ratio. HTML (labels, panels, text) is
  // laid out by the browser and stays sharp.
  // Criterion: the largest ratio at which the median frame gap of a software page with the arm
  // moving stays under 100 ms on a 2-core laptop-class CPU (benchmarks.frame_gaps, no-msaa-dpr).
  const SOFTWARE_DPR = 2 / 3;
  if (renderInfo.software) {
    try { Object.defineProperty(window, "devicePixelRatio", { configurable: true, get: () => SOFTWARE_DPR }); }
    catch (e) { /* a browser that refuses: full resolution */ }
    const getContext = HTMLCanvasElement.prototype.getContext;
    HTMLCanvasElement.prototype.getContext = function (type, options) {
      if (type === "2d") options = Object.assign({ willReadFrequently: true }, options || {});
      else if (type === "webgl2" || type === "webgl") options = Object.assign({}, options || {}, { antialias: false });
      return getContext.call(this, type, options);
    };
  }
  function softwareNotice() {
    return "This browser draws the 3-D scene without a GPU" +
      (renderInfo.webgl ? "" : " (no WebGL)") +
      ((script && script.dataset.page) === "free-play" ? "; the scene is drawn coarser, and the scene and the plots update less often."
                                                     : "; the scene is drawn coarser and may update less often.");
  }

  const st = {
    tab, seq: 0, sent: 0, paused: false, ws: null, wsOpen: false, server: null, hello: null,
    lastError: null, latencies: [], raw: { gamepad: null, spacemouse: null, keyboard: null },
    u: [0, 0], grasp: false, device: "keyboard", ended: false, absent: false,
    dims: 2,  // the session's mode, from the server's state messages (3: send u_z too)
  };
  if (study && study.error) st.lastError = study.error;

  // ------------------------------------------------------------------ devices
  const keysDown = new Set();
  /** Whether t takes typed text (then the drive keys are the user's typing, not driving): an
   *  editable text-like <input>, a <textarea>, a contenteditable element. Not a text field:
   *  checkboxes, sliders, buttons, <select>, and combobox inputs (viser's dropdown is a
   *  Mantine Select, an <input role="combobox">: typing there only filters its options). */
  function isTextField(t) {
    if (!t || !t.tagName) return false;
    if (t.isContentEditable) return true;
    const tag = t.tagName.toLowerCase();
    if (tag === "textarea") return !t.readOnly && !t.disabled;
    if (tag !== "input" || t.readOnly || t.disabled) return false;
    if ((t.getAttribute("role") || "").toLowerCase() === "combobox") return false;
    return TEXT_TYPES.has((t.getAttribute("type") || "text").toLowerCase());
  }
  function isDriveKey(code) {
    return code in DRIVE_KEYS || code === "Space" || (st.dims === 3 && code in VERTICAL_KEYS);
  }
  function onKey(e, down) {
    if (!isDriveKey(e.code) || isTextField(document.activeElement) || isTextField(e.target)) return;
    // a study drives with its device only; its page still keeps these keys from the controls
    if (!settings.keyboard && !study) return;
    e.preventDefault();
    e.stopImmediatePropagation();
    if (down && !e.repeat) returnFocusToScene(true);
    if (!settings.keyboard) return;
    if (down) keysDown.add(e.code); else keysDown.delete(e.code);
  }
  window.addEventListener("keydown", (e) => onKey(e, true), true);
  window.addEventListener("keyup", (e) => onKey(e, false), true);
  window.addEventListener("keypress", (e) => {
    if (isDriveKey(e.code) && !isTextField(document.activeElement) && (settings.keyboard || study)) {
      e.preventDefault(); e.stopImmediatePropagation();
    }
  }, true);
  window.addEventListener("blur", () => keysDown.clear());

  /** viser's 3-D canvas (three.js marks its canvas data-engine), else the largest canvas. */
  function sceneCanvas() {
    const c = document.querySelector("canvas[data-engine]");
    if (c) return c;
    let best = null, area = 0;
    for (const x of document.querySelectorAll("canvas")) {
      if (root && root.contains(x)) continue;
      const a = x.clientWidth * x.clientHeight;
      if (a > area) { best = x; area = a; }
    }
    return best;
  }
  /** Give focus back to the scene unless a text field has it. An open dropdown (aria-expanded)
   *  keeps it until its option is chosen, except when a drive key is pressed (force). */
  function returnFocusToScene(force) {
    const a = document.activeElement;
    if (!a || a === document.body || a === document.documentElement || isTextField(a)) return;
    if (a.tagName === "CANVAS" && a === sceneCanvas()) return;
    if (!force && a.getAttribute("aria-expanded") === "true") return;
    a.blur();
    const c = sceneCanvas();
    if (c) {
      if (!c.hasAttribute("tabindex")) c.tabIndex = -1;  // focusable by script, not in the tab order
      c.focus({ preventScroll: true });
    }
  }
  // after a control is used: a value change, a click (buttons, checkboxes, a dropdown's option,
  // viser's sliders) or a pointer release; after the control's own handlers ran (next task)
  for (const type of ["change", "click", "pointerup"]) {
    document.addEventListener(type, (e) => {
      if (isTextField(e.target)) return;
      setTimeout(() => returnFocusToScene(false), 0);
    }, true);
  }

  function readKeyboard() {
    let x = 0, y = 0, z = 0;
    for (const k of keysDown) { if (DRIVE_KEYS[k]) { x += DRIVE_KEYS[k][0]; y += DRIVE_KEYS[k][1]; } }
    if (st.dims === 3) {
      for (const k of keysDown) if (k in VERTICAL_KEYS) z += VERTICAL_KEYS[k];
      const n = Math.hypot(x, y, z);
      if (n > 1) { x /= n; y /= n; z /= n; }
      return { u: [x, y, z], grasp: keysDown.has("Space"), enable: true, name: "keyboard" };
    }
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
      const value = (i) => (bt[i] && Number.isFinite(bt[i].value) ? bt[i].value : 0);
      // 3-D: right stick vertical (up = +z; the API's axes are + down) + RT − LT, clipped
      const z = Math.max(-1, Math.min(1, -(ax[3] || 0) + value(7) - value(6)));
      return { u: [-(ax[1] || 0), -(ax[0] || 0)], z, grasp: pressed(0), enable: pressed(4),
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
    const [tx, ty, tz] = mouse.t;
    // HID axes: x right, y toward the user, z pressed down (right-handed): lifting = +z up
    return { u: [-ty / SPACEMOUSE_FULL, -tx / SPACEMOUSE_FULL], z: -tz / SPACEMOUSE_FULL,
             grasp: (mouse.buttons & 1) !== 0, enable: true, name: mouse.name, raw: [tx, ty] };
  }

  /** Radial deadzone and sensitivity over all of u's components (2 in the plane, 1 for a
   *  lone vertical axis, 3 for the SpaceMouse's cap); the result has |u| <= 1. */
  function shape(u, deadzone, gain) {
    const r = u.length === 2 ? Math.hypot(u[0], u[1]) : Math.hypot(...u);
    if (r <= deadzone || r === 0) return u.map(() => 0);
    let s = Math.min(1, (r - deadzone) / (1 - deadzone)) * gain;
    s = Math.min(1, s);
    return u.map((c) => c / r * s);
  }
  /** The stick's shaped plane part and a shaped vertical part as one deflection, |u| <= 1. */
  function joinVertical(uxy, uz) {
    const u = [uxy[0], uxy[1], uz];
    const n = Math.hypot(u[0], u[1], u[2]);
    return n > 1 ? u.map((c) => c / n) : u;
  }
  function norm(u) { return u.length === 2 ? Math.hypot(u[0], u[1]) : Math.hypot(...u); }

  function sample() {
    const gp = readGamepad(), sm = readSpaceMouse(), kb = readKeyboard();
    st.raw = { gamepad: gp, spacemouse: sm, keyboard: kb };
    const cands = [];
    const three = st.dims === 3, zero = three ? [0, 0, 0] : [0, 0];
    const dz = settings.deadzone, gain = settings.sensitivity;
    if (gp && (settings.device === "auto" || settings.device === "gamepad")) {
      const ok = !settings.deadman || gp.enable;
      const u = !ok ? zero : three ? joinVertical(shape(gp.u, dz, gain), shape([gp.z], dz, gain)[0])
                                   : shape(gp.u, dz, gain);
      cands.push({ dev: "gamepad", u, grasp: ok && gp.grasp, enable: settings.deadman ? !!gp.enable : undefined });
    }
    if (sm && (settings.device === "auto" || settings.device === "spacemouse")) {
      cands.push({ dev: "spacemouse", u: shape(three ? [sm.u[0], sm.u[1], sm.z] : sm.u, dz, gain),
                   grasp: sm.grasp });
    }
    if (settings.keyboard && (settings.device === "auto" || settings.device === "keyboard")) {
      cands.push({ dev: "keyboard", u: shape(kb.u, 0, gain), grasp: kb.grasp });
    }
    if (study && !cands.length) return null;  // the study's device is absent: nothing to send
    let best = { dev: cands.length ? cands[0].dev : "keyboard", u: zero, grasp: false };
    for (const c of cands) if (norm(c.u) > norm(best.u)) best = c;
    best.grasp = cands.some((c) => c.grasp);
    // With the dead-man on, the gamepad's LB state goes to the server, which moves the arm only
    // while it is held (app.session.input.InputLease.restrict(require_enable=True) in a study).
    const pad = cands.find((c) => c.dev === "gamepad");
    if (pad && pad.enable !== undefined) best.enable = pad.enable;
    return best;
  }

  // ------------------------------------------------------------------ websocket
  let backoff = 250;
  function connect() {
    if (st.ended) return;
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const ws = new WebSocket(`${proto}//${location.host}/ws/input?tab=${encodeURIComponent(tab)}`);
    st.ws = ws;
    ws.onopen = () => { st.wsOpen = true; backoff = 250; ws.send(JSON.stringify({ type: "auth", key: inputKey(), software_gl: !!renderInfo.software })); render(); };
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
    const dims = m.dims === 3 ? 3 : 2;
    if (dims !== st.dims) {
      st.dims = dims;
      for (const k in VERTICAL_KEYS) keysDown.delete(k);  // held in the other mode: not driving
      render();
    }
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
    st.absent = !s;
    if (!s) { st.u = [0, 0]; st.grasp = false; st.device = settings.device; return; }
    st.u = s.u; st.grasp = s.grasp; st.device = s.dev;
    if (!st.paused && !document.hidden) {
      const v = st.dims === 3 ? [s.u[0], s.u[1], s.u[2] || 0] : [s.u[0], s.u[1]];
      const msg = { type: "input", seq: ++st.seq, t: now(), v, grasp: s.grasp, device: s.dev };
      if (s.enable !== undefined) msg.enable = s.enable;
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
    els.dot = el("span", { class: "iagf-dot" });
    els.lease = el("span", { class: "iagf-lease", text: "…" });
    els.canvas = el("canvas", { width: 88, height: 88, class: "iagf-pad" });
    els.nums = el("pre", { class: "iagf-nums" });
    els.devs = el("div", { class: "iagf-devs" });
    els.err = el("div", { class: "iagf-err" });
    els.notice = el("div", { class: "iagf-notice", id: "iagf-device-notice", role: "status" });
    els.soft = el("div", { class: "iagf-soft", id: "iagf-software-notice", role: "note" });
    // the vertical controls: shown in a 3-D session only (render)
    els.hint3 = el("div", { class: "iagf-hint", id: "iagf-hint-3d", hidden: "" });
    const connect = el("button", { class: "iagf-btn", type: "button", id: "iagf-connect-spacemouse",
                                   onclick: connectSpaceMouse, text: "Connect SpaceMouse…" });
    const tester = el("div", { class: "iagf-tester" }, [els.canvas, els.nums]);
    let rows;
    if (study) {
      // the study's settings, read-only: text, no control a participant could change
      const fixed = (label, value, key) => el("div", { class: "iagf-row iagf-fixed" },
        [el("span", { text: label }), el("span", { class: "iagf-fixed-val", "data-study-setting": key, text: value })]);
      rows = [
        fixed("Device", settings.device === "none" ? "—" : settings.device, "device"),
        els.devs, tester,
        fixed("Deadzone", settings.deadzone.toFixed(2), "deadzone"),
        fixed("Sensitivity", settings.sensitivity.toFixed(2), "sensitivity"),
        fixed("Dead-man", settings.deadman ? "on (hold LB)" : "off", "deadman"),
        el("div", { class: "iagf-hint", text: "Set by the study for this block." }),
      ];
      if (settings.device === "spacemouse") rows.push(connect);
      rows.push(el("div", { class: "iagf-hint", text: settings.device === "spacemouse"
        ? "Cap: push away = away from the base. Left button: grasp."
        : "Left stick: up = away from the base. A: grasp." }));
      rows.push(els.hint3);
    } else {
      const sel = el("select", { "data-setting": "device", onchange: (e) => { settings.device = e.target.value; saveSettings(); } },
        ["auto", "gamepad", "spacemouse", "keyboard"].map((d) => el("option", { value: d, text: d })));
      sel.value = settings.device;
      rows = [
        el("div", { class: "iagf-row" }, [el("span", { text: "Device" }), sel]),
        els.devs, tester,
        slider("Deadzone", "deadzone", 0, 0.5, 0.01),
        slider("Sensitivity", "sensitivity", 0.2, 1.5, 0.05),
        el("div", { class: "iagf-checks" }, [check("Dead-man (hold LB)", "deadman"), check("Rumble", "rumble"),
                                              check("Keyboard driving", "keyboard")]),
        connect,
        el("div", { class: "iagf-hint", text: "Stick / cap / W A S D: up = away from the base. A / button / Space: grasp." }),
        els.hint3,
      ];
    }
    els.body = el("div", { class: "iagf-body" }, [els.notice].concat(rows, [els.soft, els.err]));
    const head = el("div", { class: "iagf-head", onclick: () => { ui.collapsed = !ui.collapsed; saveSettings(); render(); } },
      [els.dot, el("b", { text: study ? "Input device" : "Operator input" }), els.lease]);
    root = el("div", { id: "iagf-input-panel" }, [head, els.body]);
    if (study) root.dataset.study = "";
    document.body.appendChild(root);
  }
  /** The notice while a study's device is not there yet (empty otherwise). */
  function deviceNotice() {
    if (!study || study.error || !st.absent) return "";
    return settings.device === "spacemouse" ? "Connect your SpaceMouse" : "Connect your gamepad — press any button";
  }
  /** The vertical controls' hint (3-D sessions): the devices this page drives with. */
  function verticalHint() {
    if (study) {
      return settings.device === "spacemouse" ? "3-D: lift the cap = up, press it down = down."
        : "3-D: right stick up / RT = up, right stick down / LT = down.";
    }
    return "3-D: E / Q, right stick up / down or RT / LT, lift / press the cap: up / down.";
  }
  function fmt(v, digits) { return "[" + Array.from(v, (c) => c.toFixed(digits)).join(", ") + "]"; }
  function pct(a, q) {
    if (!a.length) return NaN;
    const s = a.slice().sort((x, y) => x - y);
    return s[Math.min(s.length - 1, Math.floor(q * s.length))];
  }
  function render() {
    if (!root) { if (document.body) build(); else return; }
    const notice = deviceNotice();
    root.classList.toggle("collapsed", ui.collapsed && !notice);
    els.notice.textContent = notice;
    els.soft.textContent = renderInfo.software ? softwareNotice() : "";
    els.hint3.hidden = st.dims !== 3;
    els.hint3.textContent = st.dims === 3 ? verticalHint() : "";
    const srv = st.server;
    els.dot.className = "iagf-dot " + (st.wsOpen ? (srv && srv.live ? "live" : "idle") : "down");
    els.lease.textContent = !st.wsOpen ? "offline" : srv ? (srv.live ? "live" : srv.reason) : "connecting";
    const gp = st.raw.gamepad, sm = st.raw.spacemouse;
    els.devs.textContent = [
      "gamepad: " + (gp ? gp.name.slice(0, 38) : "none (press a button)"),
      "SpaceMouse: " + (sm ? sm.name : navigator.hid ? "not connected" : "WebHID unavailable"),
      "keyboard: " + (study ? "not used in this study" : settings.keyboard ? "on" : "off"),
    ].filter((line) => !study || line.startsWith(settings.device === "spacemouse" ? "SpaceMouse" : "gamepad"))
     .join("\n");
    const lat = pct(st.latencies, 0.5);
    els.nums.textContent =
      `active  ${st.device}\n` +
      `u       ${fmt(st.u, 2)}\n` +
      `grasp   ${st.grasp ? "yes" : "no"}\n` +
      `seq     ${st.seq}\n` +
      `x [m]   ${srv && srv.x ? fmt(srv.x, 3) : "—"}\n` +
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
    if (st.dims === 3 && st.u.length === 3) {
      // u_z as a bar at the right edge: up from the centre line = up
      const h = st.u[2] * r;
      g.fillStyle = "#2563eb";
      g.fillRect(c.width - 6, Math.min(o, o - h), 4, Math.max(1, Math.abs(h)));
    }
  }

  window.iagfInput = {
    state: st, settings, study, render: renderInfo,
    pause(on) { st.paused = !!on; },
    latencyP50() { return pct(st.latencies, 0.5); },
    connectSpaceMouse,
  };
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", () => { build(); connect(); });
  else { build(); connect(); }
})();
