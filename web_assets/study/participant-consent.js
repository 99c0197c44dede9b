// Participant page, informed consent. Registered on window.IAGFStudyRenderers before
// participant.js runs; the renderer gets the step and the page's context.
// The consent step carries the text, its version and the researcher's contact
// (StudyConfig.contact_name / contact_email). "I agree" and "I do not agree" are both one press;
// a decline is recorded by the server and the next step is "declined" (nothing more is asked).
// "Print or save a copy" prints the consent text alone (study.css hides the rest in print).
(function () {
  "use strict";
  function contactLine(step, el) {
    const name = step.contact_name, email = step.contact_email;
    if (!name && !email) return el("p", { class: "consent-contact", text: "Questions about the study? Ask the researcher who gave you this link." });
    const p = el("p", { class: "consent-contact" }, "Questions about the study? Contact " + (name || "the researcher"));
    if (email) p.append(" (", el("a", { href: "mailto:" + email, text: email }), ")");
    p.append(".");
    return p;
  }
  function renderConsent(step, ctx) {
    const { el, call, main, render } = ctx;
    const agree = el("button", { id: "agree" }, "I agree");
    const decline = el("button", { id: "decline", class: "secondary" }, "I do not agree");
    const print = el("button", { id: "print-consent", class: "secondary", type: "button" }, "Print or save a copy");
    const busy = (on) => { agree.disabled = on; decline.disabled = on; };
    agree.addEventListener("click", async () => {
      busy(true);
      try { render(await call("POST", "/consent", { version: step.version })); } catch (e) { busy(false); }
    });
    decline.addEventListener("click", async () => {
      busy(true);
      try { render(await call("POST", "/consent/decline", { version: step.version })); } catch (e) { busy(false); }
    });
    print.addEventListener("click", () => window.print());
    main.append(el("div", { class: "kicker", text: "Step 1" }), el("h2", { text: "Informed consent" }),
      el("div", { id: "consent-text", class: "consent-copy" },
        el("div", { class: "consent-text" }, el("p", { text: step.text })), contactLine(step, el),
        el("p", { class: "muted consent-version", text: "Consent form version " + step.version + ". We never ask for your name or e-mail address." })),
      el("div", { class: "actions consent-actions" }, agree, decline, print));
  }
  function renderDeclined(step, ctx) {
    const { el, main } = ctx;
    main.append(el("h2", { text: "Thank you" }),
      el("p", { id: "declined", text: "You have declined to take part. Only the fact that this study code declined is " +
        "recorded, and nothing further is asked of you. You can close this page now." }),
      contactLine(step, el));
  }
  const R = (window.IAGFStudyRenderers = window.IAGFStudyRenderers || {});
  R.consent = renderConsent;
  R.declined = renderDeclined;
})();
