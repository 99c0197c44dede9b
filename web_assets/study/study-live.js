// The participant's trial page: a heads-up card over the 3-D scene.
//
// The server runs the trial; this page only shows it. It reads the study part of the state
// messages the server pushes over the input websocket (iagf_input.js re-dispatches every message
// as an "iagf-message" event): the trial's time, whether it has started or ended, and the switch
// prompts. Each new prompt is announced once, aloud (iagfStudyAudio.announceGoal). The page
// never learns the method: the server sends only the block's "Mode k" label.
(function () {
  "use strict";
  const me = document.currentScript;
  const API = me.dataset.api, HOME = me.dataset.home;
  // "live": a scheduled trial; "phase-live": the tutorial or a practice trial (app/study/phases.py)
  const KIND = me.dataset.kind || "live";
  const input = document.querySelector("script[data-tab]");
  const tab = input && input.dataset.tab;
  const token = sessionStorage.getItem("iagf-token") || "";
  const COUNTDOWN_S = 3;
  const st = { phase: "loading", info: null, study: null, announced: 0, wsEnded: false, goSent: false,
               leaving: false, prompts: [], sceneReady: false, resuming: false };
  window.iagfStudyLive = st;  // for tests

  async function call(method, path) {
    const r = await fetch(API + path, { method, headers: { "X-Participant-Token": token } });
    const data = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(typeof data.detail === "string" ? data.detail : r.status + " " + r.statusText);
    return data;
  }

  // ------------------------------------------------------------------ the card
  let card = null;
  const els = {};
  function el(tag, cls, text) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined) e.textContent = text;
    return e;
  }
  function build() {
    card = el("section", "sl-card");
    card.id = "study-hud";
    card.setAttribute("aria-live", "polite");
    els.meta = el("div", "sl-meta", "Loading the trial…");
    els.goal = el("div", "sl-goal", "");
    els.goal.id = "study-goal";
    els.sub = el("div", "sl-sub", "");
    els.bar = el("div", "sl-bar"); els.fill = el("div", "sl-fill"); els.bar.append(els.fill);
    els.btn = el("button", "sl-btn", "Start trial");
    els.btn.id = "study-go"; els.btn.type = "button"; els.btn.hidden = true;
    els.btn.addEventListener("click", start);
    els.home = el("a", "sl-link", "Back to the study page");
    els.home.href = HOME; els.home.hidden = true;
    els.net = el("div", "sl-net", "Connection: checking…");
    els.net.id = "study-connection";
    els.net.style.cssText = "font-size:0.85em;opacity:0.85;margin-top:0.4em";
    // the tutorial's steps, each checked off when the server has judged it done
    els.steps = el("ol", "sl-steps"); els.steps.id = "study-steps"; els.steps.hidden = true;
    els.cont = el("button", "sl-btn", "Continue"); els.cont.id = "study-continue"; els.cont.type = "button";
    els.cont.hidden = true; els.cont.disabled = true;
    els.cont.addEventListener("click", finishTutorial);
    // the server's word on the input (the block's device, the dead-man): app.study.live input_state
    els.notice = el("div", "sl-notice", ""); els.notice.id = "study-input-notice"; els.notice.hidden = true;
    els.notice.setAttribute("role", "alert");
    els.notice.style.cssText = "margin-top:0.5em;padding:0.35em 0.6em;border-radius:6px;background:#fff3cd;color:#5c4400;font-weight:600";
    card.append(els.meta, els.goal, els.sub, els.bar, els.steps, els.notice, els.btn, els.cont, els.home, els.net);
    document.body.append(card);
    // the pause: the server stopped the trial clock (hidden tab, lost input); a click continues
    els.pause = el("div", "sl-pause"); els.pause.id = "study-pause"; els.pause.hidden = true;
    els.pauseTitle = el("div", "sl-pause-title", "Paused — click to continue");
    els.pauseSub = el("div", "sl-pause-sub", "");
    els.pause.append(els.pauseTitle, els.pauseSub);
    els.pause.addEventListener("click", resume);
    document.body.append(els.pause);
    els.flash = el("div", "sl-flash"); els.flash.id = "study-flash";
    document.body.append(els.flash);
  }
  function deviceName(d) { return d === "haptic" ? "3D mouse" : "gamepad"; }
  function fmt(s) { s = Math.max(0, Math.floor(s)); return Math.floor(s / 60) + ":" + String(s % 60).padStart(2, "0"); }
  function flash(text) {
    els.flash.textContent = text;
    els.flash.classList.remove("on"); void els.flash.offsetWidth; els.flash.classList.add("on");
  }

  function render() {
    if (!card) return;
    const i = st.info, s = st.study;
    const tutorial = i && i.phase === "tutorial";
    if (i) els.meta.textContent = tutorial ? `Tutorial  ·  ${deviceName(i.device)}`
      : `${i.phase === "practice" ? "Practice" : "Trial"} ${i.index + 1} of ${i.n_trials}  ·  ${i.mode_label}  ·  ${deviceName(i.device)}`;
    els.steps.hidden = !(tutorial && s && s.steps && st.phase !== "loading");
    if (!els.steps.hidden) {
      els.steps.replaceChildren(...s.steps.map((x) => {
        const li = el("li", x.done ? "done" : x.now ? "now" : "", (x.done ? "✓ " : "") + x.text);
        li.dataset.step = x.id; li.dataset.done = String(x.done); return li;
      }));
    }
    els.cont.hidden = !tutorial || st.phase === "loading" || st.phase === "ready";
    els.cont.disabled = !(s && s.complete && s.state === "committed");  // the server's judgement
    els.btn.hidden = st.phase !== "ready";
    // "Start trial" only once the scene has drawn (sceneWatch); until then it says so
    els.btn.disabled = !st.sceneReady;
    els.btn.textContent = st.sceneReady ? "Start trial" : "Loading the scene…";
    els.home.hidden = !(st.phase === "error" || st.phase === "lost" || st.phase === "elsewhere");
    const paused = st.phase === "running" && s && s.paused;
    els.pause.hidden = !paused;
    if (paused) {
      // "stale": inputs stopped with the page open (a stalled browser or network): the server
      // resumes by itself when they arrive again; hidden / lost: the participant continues
      const waits = s.paused === "stale";
      els.pauseTitle.textContent = waits ? "Paused — waiting for your input" : st.resuming ? "Continuing…" : "Paused — click to continue";
      if (!st.resuming || waits) els.pauseSub.textContent = (s.paused === "hidden" ? "The trial stopped while this tab was hidden."
        : "The trial stopped because your device's input did not reach the server.")
        + (waits ? " The clock is stopped; it runs again as soon as your input arrives."
                 : " The clock is stopped; it runs again when you continue.");
    }
    els.bar.hidden = !(st.phase === "running") || tutorial;
    card.dataset.phase = st.phase;
    if (st.phase === "loading") {
      els.goal.textContent = "Preparing the robot…"; els.sub.textContent = "The scene is loading.";
    } else if (st.phase === "ready" && tutorial) {
      els.goal.textContent = "Tutorial";
      els.sub.textContent = "Press Start, then do the steps below one by one.";
    } else if (st.phase === "ready") {
      els.goal.textContent = `Go to item ${i.first_goal}`;
      els.sub.textContent = i.scenario === "S1" ? "Steer the gripper over the item and grasp it."
        : "Steer the gripper toward the item and grasp it. If a new item is announced, switch to it.";
    } else if (st.phase === "countdown") {
      els.goal.textContent = `Go to item ${i.first_goal}`;
    } else if (st.phase === "running" && s && tutorial) {
      const now = (s.steps || []).find((x) => x.now);
      els.goal.textContent = now && now.id === "switch" ? (s.prompts.length ? "Switch to item " : "Go to item ") + s.target
        : now && now.id === "grasp" ? "Grasp any item" : now && now.id === "stop" ? "Hold still" : "Steer around";
      els.sub.textContent = "Do each step below; it is checked off when done.";
    } else if (st.phase === "ended" && s && tutorial) {
      els.goal.textContent = "Tutorial complete ✓";
      els.sub.textContent = s.state === "committed" ? "Press Continue for the practice." : "Saving…";
    } else if (st.phase === "running" && s) {
      els.goal.textContent = (s.prompts.length ? "Switch to item " : "Go to item ") + s.target;
      els.sub.textContent = `Time ${fmt(s.t)}`;
      els.fill.style.width = Math.min(100, 100 * s.t / s.timeout_s).toFixed(1) + "%";
    } else if (st.phase === "ended" && s && i.phase === "practice") {
      const r = s.result || {};
      els.goal.textContent = s.outcome === "success" ? `Grasped ${r.grasped} ✓` : s.outcome === "timeout" ? "Time is up"
        : `That was item ${r.grasped} — the task was ${r.goal}`;
      els.sub.textContent = s.state === "committed" ? "Practice only: not counted. Back to the study page in a moment…" : "Saving…";
    } else if (st.phase === "ended" && s) {
      els.goal.textContent = s.outcome === "success" ? "Item grasped — well done" : s.outcome === "timeout" ? "Time is up" : "That was another item";
      els.sub.textContent = s.state === "committed" ? "Saved. The next step opens in a moment…" : "Saving…";
    } else if (st.phase === "elsewhere") {
      els.goal.textContent = "This trial was opened in another tab";
      els.sub.textContent = "Use that tab, or go back to the study page to open the trial here.";
    } else if (st.phase === "error") {
      els.goal.textContent = "Something went wrong"; els.sub.textContent = st.error || "";
    } else if (st.phase === "lost") {
      els.goal.textContent = "Connection lost"; els.sub.textContent = "This trial will be repeated. Go back to the study page to continue.";
    }
  }

  // ------------------------------------------------------------------ connection quality
  // A plain grade from what this page measures: the input→state round trip (p95 of the last
  // ~2 s of echoes, iagf_input.js) and the server's lease lapses it was told of (a state turning
  // not-live as "stale") in the last minute. The thresholds are app/session/netstats.py's quality():
  // good: RTT ≤ 200 ms and no lapse; fair: RTT < 400 ms and ≤ 2 lapses per minute; else poor.
  // It reads nothing of the method: the same grade under every method (study mode is blind).
  const GOOD_RTT_MS = 200, FAIR_RTT_MS = 400, FAIR_LAPSES = 2;
  const net = { live: false, lapses: [], grade: "checking", rtt: null };
  st.net = net;  // for tests
  function gradeOf(rtt, lapsesPerMin) {  // = app.session.netstats.quality (rtt null: not measured yet)
    const r = rtt === null || !Number.isFinite(rtt) ? 0 : rtt;
    if (r <= GOOD_RTT_MS && lapsesPerMin <= 0) return "good";
    if (r < FAIR_RTT_MS && lapsesPerMin <= FAIR_LAPSES) return "fair";
    return "poor";
  }
  st.gradeOf = gradeOf;  // for tests
  function netGrade() {
    const inp = window.iagfInput && window.iagfInput.state;
    if (!inp || !inp.wsOpen) return net.grade === "checking" ? "checking" : "poor";  // the socket dropped
    const lat = (inp.latencies || []).slice().sort((a, b) => a - b);
    net.rtt = lat.length ? lat[Math.min(lat.length - 1, Math.floor(0.95 * lat.length))] : null;
    const t = performance.now();
    net.lapses = net.lapses.filter((x) => t - x <= 60000);
    if (net.rtt === null && !net.lapses.length) return "checking";
    return gradeOf(net.rtt, net.lapses.length);
  }
  function renderNet() {
    if (!els.net) return;
    net.grade = netGrade();
    els.net.dataset.quality = net.grade;
    els.net.dataset.rtt = net.rtt === null ? "" : net.rtt.toFixed(1);
    els.net.dataset.lapses = String(net.lapses.length);
    els.net.textContent = "Connection: " + net.grade;
  }
  setInterval(renderNet, 1000);

  // ------------------------------------------------------------------ the trial
  // The scene is ready when viser has drawn what the server built for this trial: the page has
  // the trial's first state, viser's panel shows the participant's "How to steer" text (sent in
  // the same message batch as the robot and the items, app/study/view.py) and two frames have
  // been painted since.
  function sceneWatch() {
    if (st.sceneReady) return;
    const drawn = st.study && document.querySelector("canvas") &&
      (document.body.innerText || "").includes("How to steer");
    if (!drawn) { setTimeout(sceneWatch, 200); return; }
    requestAnimationFrame(() => requestAnimationFrame(() => { st.sceneReady = true; render(); }));
  }
  st.isSceneReady = () => st.sceneReady;  // for tests

  async function finishTutorial() {
    if (els.cont.disabled) return;
    els.cont.disabled = true;
    try { await call("POST", "/phase/tutorial/done"); st.leaving = true; location.assign(HOME); }
    catch (e) { els.sub.textContent = e.message; els.cont.disabled = false; }
  }

  async function resume() {
    if (st.resuming || !(st.study && st.study.paused) || st.study.paused === "stale") return;
    st.resuming = true; render();
    for (let k = COUNTDOWN_S; k > 0; k--) { els.pauseSub.textContent = `Continuing in ${k}…`; await new Promise((r) => setTimeout(r, 1000)); }
    try { await call("POST", `/live/${tab}/continue`); }
    catch (e) { els.pauseSub.textContent = e.message; }
    st.resuming = false;
  }

  async function start() {
    if (st.phase !== "ready" || !st.sceneReady) return;
    st.phase = "countdown"; render();
    // The click is the user gesture that lets the page speak: name the first goal aloud.
    window.iagfStudyAudio.announceGoal(st.info.first_goal, { first: true });
    for (let k = COUNTDOWN_S; k > 0; k--) { els.sub.textContent = `Starting in ${k}…`; await new Promise((r) => setTimeout(r, 1000)); }
    try { await call("POST", `/${KIND}/${tab}/go`); st.goSent = true; }
    catch (e) { st.phase = "error"; st.error = e.message; render(); }
  }

  function onState(s) {
    st.study = s;
    const notice = (s.input && s.input.notice) || "";
    if (els.notice.textContent !== notice) els.notice.textContent = notice;
    els.notice.hidden = !notice;
    for (const p of s.prompts) {
      if (p.n > st.announced) {
        st.announced = p.n;
        st.prompts.push(p.goal);
        window.iagfStudyAudio.announceGoal(p.goal);
        flash(`Switch to item ${p.goal}`);
      }
    }
    if (s.state === "failed") { st.phase = "error"; st.error = s.error; }
    else if (s.done || s.state === "ended" || s.state === "committed") st.phase = "ended";
    else if (s.started) st.phase = "running";
    else if (st.phase === "loading" && s.state === "ready") st.phase = "ready";
    else if (s.state === "abandoned") st.phase = "elsewhere";  // a newer attempt (another tab) took it
    if (s.state === "committed" && !st.leaving && s.phase !== "tutorial") {
      st.leaving = true;
      setTimeout(() => location.assign(HOME), 1800);
    }
    render();
  }

  window.addEventListener("iagf-message", (ev) => {
    const m = ev.detail;
    if (m.type === "state") {
      if (net.live && !m.live && m.reason === "stale") net.lapses.push(performance.now());
      net.live = !!m.live;
    }
    if (m.type === "state" && m.study) onState(m.study);
    else if (m.type === "ended" && !st.leaving) { st.wsEnded = true; if (st.phase !== "ended") { st.phase = "lost"; render(); } }
    else if (m.type === "error" && m.fatal && !st.leaving) { st.phase = "error"; st.error = m.error; render(); }
  });

  async function init() {
    build();
    if (!token || !tab) { st.phase = "error"; st.error = "Open this page from your personal study link."; render(); return; }
    try {
      st.info = await call("GET", `/${KIND}/${tab}`);
      // the input socket's key (iagf_input.js reads it at each connect), also when this page
      // was opened without the participant page
      try { sessionStorage.setItem("iagf-input-key:" + tab, st.info.input_key || ""); } catch (e) { /* private mode */ }
    } catch (e) { location.replace(HOME); return; }
    if (!["waiting", "ready"].includes(st.info.state)) { location.replace(HOME); return; }
    render();
    sceneWatch();
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
