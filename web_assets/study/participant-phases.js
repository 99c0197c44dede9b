// Participant page, the protocol's phases: tutorial, practice, the next trial's card and the
// end. Registered on window.IAGFStudyRenderers before participant.js runs.
(function () {
  "use strict";
  // A guided phase (StudyConfig.guided_phases) runs live on the trial page (app/study/phases.py):
  // the tutorial's steps are judged by the server, practice trials give their outcome; the
  // "finished" button is offered only once the server says the phase is complete.
  function openLive(kind) {
    return async (ev) => {
      ev.target.disabled = true;
      const r = await ctx0.call("POST", "/phase/" + kind + "/live").catch(() => { ev.target.disabled = false; });
      if (r) { try { sessionStorage.setItem("iagf-input-key:" + r.tab, r.input_key); } catch (e) { /* private mode */ } location.assign(r.url); }
    };
  }
  let ctx0 = null;
  const OUTCOME = { success: "grasped ✓", timeout: "time was up", wrong_item: "another item" };
  function renderPhase(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    ctx0 = ctx;
    const tut = step.kind === "tutorial";
    const mins = Math.max(1, Math.round(step.duration_s / 60));
    main.append(el("div", { class: "kicker", text: tut ? "Step 2" : "Step 3" }),
      el("h2", { text: tut ? "Tutorial" : "Practice" }), el("p", { class: "lead", text: step.text }));
    const done = el("button", { id: "phase-done", on: { click: async () => render(await call("POST", "/phase/" + step.kind + "/done")) } },
      tut ? "Tutorial finished" : "Practice finished");
    if (!step.guided) {
      main.append(el("p", { class: "muted", text: "About " + mins + " min, guided by the researcher." }),
        el("div", { class: "actions" }, done));
      return;
    }
    if (tut) {
      main.append(el("p", { class: "muted", text: step.complete ? "Tutorial complete ✓"
        : "About " + mins + " min. In the 3-D scene you will steer, stop, grasp an item and follow a spoken switch prompt; each step is checked off when you have done it." }));
    } else {
      main.append(el("p", { class: "muted", text: "About " + mins + " min. One practice trial per collaboration mode and device; they are not part of the study's results." }),
        el("ol", { class: "practice-list", id: "practice-list" }, ...step.items.map((it) =>
          el("li", { class: it.done ? "done" : it.n === step.next ? "now" : "", "data-done": String(it.done),
                     text: `${DEVICE[it.device] || it.device} · ${it.mode_label}` + (it.done ? " — " + (OUTCOME[it.outcome] || it.outcome) : "") }))));
    }
    const open = el("button", { id: "phase-open", on: { click: openLive(step.kind) } },
      tut ? "Open the tutorial" : `Open practice trial ${step.next === null ? "" : step.next + 1}`);
    const actions = el("div", { class: "actions" });
    if (!step.complete) actions.append(open);
    else actions.append(done);
    main.append(actions);
  }
  function renderTrial(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    const pct = Math.round(100 * step.index / step.n_trials);
    main.append(el("div", { class: "kicker", text: `Trial ${step.index + 1} of ${step.n_trials}` }),
      el("div", { class: "bar" }, el("div", { style: `width:${pct}%` })),
      el("h2", { text: `Next: go to item ${step.first_goal}` }),
      el("p", { class: "lead", text: "Steer the gripper to the item and grasp it. If you hear a new item named, switch to that item." }),
      el("dl", { class: "facts" },
        el("dt", { text: "Device" }), el("dd", { text: DEVICE[step.device] || step.device }),
        el("dt", { text: "Collaboration" }), el("dd", { text: step.mode_label }),
        el("dt", { text: "Time limit" }), el("dd", { text: Math.round(step.timeout_s) + " s" })),
      el("p", { class: "muted", text: step.status === "running" ? "This trial was interrupted; it starts again from the beginning." : "Take a short break whenever you need one before opening the trial." }),
      el("div", { class: "actions" },
        el("button", { id: "start", on: { click: async (ev) => { ev.target.disabled = true; const r = await call("POST", `/trials/${step.index}/live`).catch(() => { ev.target.disabled = false; }); if (r) { try { sessionStorage.setItem("iagf-input-key:" + r.tab, r.input_key); } catch (e) { /* private mode */ } location.assign(r.url); } } } }, "Open the trial")));
  }
  function renderDone(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    main.append(el("h2", { text: "Thank you!" }),
      el("p", { class: "lead", text: "You have completed all trials and questionnaires." }),
      el("p", { class: "muted", text: "The researcher will now ask you a few questions about the collaboration modes and the devices. You may close this page." }));
  }
  // Between device blocks (StudyConfig.breaks): after the block's questionnaires, before the
  // next block's first trial; the participant ends it (the server records "break_done").
  function renderBreak(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    main.append(el("div", { class: "kicker", text: "Break" }),
      el("h2", { id: "break-title", text: "Break — take a rest; continue when ready" }),
      el("p", { class: "lead", text: "You have finished this device. Stand up, stretch, have a drink of water: take as long as you like." }),
      el("p", { class: "muted", text: "Next: the trials with the " + (DEVICE[step.device] || step.device) + "." }),
      el("div", { class: "actions" },
        el("button", { id: "break-done", on: { click: async (ev) => { ev.target.disabled = true; const r = await call("POST", "/break/" + step.device_block + "/done").catch(() => { ev.target.disabled = false; }); if (r) render(r); } } },
          "Continue")));
  }
  const R = (window.IAGFStudyRenderers = window.IAGFStudyRenderers || {});
  R.tutorial = renderPhase; R.practice = renderPhase; R.trial = renderTrial; R.done = renderDone;
  R.break = renderBreak;
})();
