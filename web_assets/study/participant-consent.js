// Participant page, informed consent. Registered on window.IAGFStudyRenderers before
// participant.js runs; the renderer gets the step and the page's context.
(function () {
  "use strict";
  function renderConsent(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    main.append(el("div", { class: "kicker", text: "Step 1" }), el("h2", { text: "Informed consent" }),
      el("div", { class: "consent-text" }, el("p", { text: step.text })),
      el("p", { class: "muted", text: "Consent form version " + step.version + ". We never ask for your name or e-mail address." }),
      el("div", { class: "actions" },
        el("button", { id: "agree", on: { click: async () => render(await call("POST", "/consent", { version: step.version })) } }, "I agree")));
  }
  const R = (window.IAGFStudyRenderers = window.IAGFStudyRenderers || {});
  R.consent = renderConsent;
})();
