// Participant page. The token arrives in the URL fragment (#t=…), which is never sent to the
// server; it is kept in sessionStorage, removed from the address bar, and sent as a header.
// This script is the page's core (token, API calls, progress steps, dispatch); each step kind is
// drawn by a renderer that participant-consent.js, participant-phases.js and participant-forms.js
// register on window.IAGFStudyRenderers (loaded before this one).
(function () {
  const API = "api/me";
  let token = null;
  const m = location.hash.match(/t=([A-Za-z0-9_-]+)/);
  if (m) { token = m[1]; sessionStorage.setItem("iagf-token", token); history.replaceState(null, "", location.pathname); }
  else { token = sessionStorage.getItem("iagf-token"); }
  const main = document.getElementById("main");
  const err = document.getElementById("error");

  function el(tag, attrs, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "on") for (const [ev, fn] of Object.entries(v)) e.addEventListener(ev, fn);
      else if (k === "text") e.textContent = v; else e.setAttribute(k, v);
    }
    for (const k of kids) e.append(k);
    return e;
  }
  async function call(method, path, body) {
    err.textContent = "";
    const r = await fetch(API + path, {
      method, headers: { "X-Participant-Token": token || "", "Content-Type": "application/json" },
      body: body === undefined ? undefined : JSON.stringify(body),
    });
    const data = await r.json().catch(() => ({}));
    if (!r.ok) {
      const d = data.detail;
      err.textContent = Array.isArray(d) ? d.map(x => (x.loc || []).slice(1).join(".") + ": " + x.msg).join("\n") : (d || r.statusText);
      throw new Error(err.textContent);
    }
    return data;
  }
  let poll = null;
  async function refresh() { render(await call("GET", "/next")); }

  const STEPS = [["consent", "Consent"], ["tutorial", "Tutorial"], ["practice", "Practice"],
                 ["trial", "Trials & questionnaires"], ["done", "Finished"]];
  function renderSteps(kind) {
    const k = kind === "questionnaire" || kind === "break" ? "trial" : kind;
    const at = STEPS.findIndex(([s]) => s === k);
    document.getElementById("steps").replaceChildren(...STEPS.map(([s, label], i) =>
      el("li", { class: i < at ? "done" : i === at ? "now" : "", text: label })));
  }
  const DEVICE = { joystick: "Gamepad", haptic: "3D mouse" };

  function render(step) {
    clearTimeout(poll);
    main.replaceChildren();
    window.iagfStudyStep = step;  // for tests and the scene script
    renderSteps(step.kind);
    if (step.code) document.getElementById("who").textContent = "Participant " + step.code;
    const fn = (window.IAGFStudyRenderers || {})[step.kind];
    if (fn) fn(step, ctx);
    else main.append(el("h2", { text: "This page is out of date" }), el("p", { text: "Please reload the page." }));
  }
  const ctx = { el, call, main, render, DEVICE };

  if (!token) { renderSteps("consent"); main.replaceChildren(el("h2", { text: "Personal link needed" }), el("p", { text: "This page needs your personal study link. Please open the link the researcher gave you." })); }
  else refresh().catch(() => {});
})();
