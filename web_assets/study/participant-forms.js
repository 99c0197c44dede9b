// Participant page, questionnaires: CAS and SUS (renderForm) and NASA-TLX (renderTLX). The
// CAS and TLX sliders share their look (study-tlx.css: no thumb until touched).
// Registered on window.IAGFStudyRenderers before participant.js runs; each renderer gets the
// step from /api/me/next and the page's context {el, call, main, render, DEVICE}.
(function () {
  "use strict";
  // NASA-TLX (Hart & Staveland 1988): six 0-100 sliders with the standard anchors and no thumb
  // until touched, then (weighted version) the 15 pairwise comparisons. Submit stays enabled; a
  // press with items unanswered lists them by name instead of sending the form.
  function renderTLX(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    const f = step.form, answers = {}, touched = {}, pairs = {}, boxes = {};
    const dev = DEVICE[step.device] || step.device;
    main.append(el("div", { class: "kicker", text: `Questionnaire · ${dev} · ${step.remaining} form${step.remaining > 1 ? "s" : ""} left` }),
      el("h2", { text: `NASA Task Load Index — ${step.mode_label}` }),
      el("p", { class: "muted", text: `Think of collaboration ${step.mode_label} with the ${dev.toLowerCase()}. ` +
        "Rate each scale by clicking or dragging on its line; there is no preset position." +
        (f.weighted ? " Then choose, for each pair, the scale that contributed more to your workload." : "") }));
    const form = el("form", { id: "form", class: "tlx" });
    f.items.forEach((it, i) => {
      const box = el("div", { class: "item untouched", "data-key": it.key, "data-name": it.name },
        el("p", {}, el("b", { text: `${i + 1}. ${it.name}` }), " — " + it.text));
      const val = el("span", { class: "value", text: "not rated" });
      const input = el("input", { type: "range", class: "tlx-range nothumb", min: String(f.min), max: String(f.max),
                                  step: "1", value: String(Math.round((f.min + f.max) / 2)), name: it.key,
                                  "aria-label": `${it.name}: ${it.anchors[0]} to ${it.anchors[1]}`, "aria-valuetext": "not rated" });
      const row = el("div", { class: "slider untouched" }, el("span", { class: "anchor", text: it.anchors[0] }), input,
        el("span", { class: "anchor hi", text: it.anchors[1] }), val);
      const mark = () => { touched[it.key] = true; answers[it.key] = Number(input.value); val.textContent = input.value;
        input.classList.remove("nothumb"); input.setAttribute("aria-valuetext", input.value); row.className = "slider"; box.className = "item done"; };
      for (const ev of ["input", "change", "pointerup"]) input.addEventListener(ev, mark);
      box.append(row); boxes[it.key] = box; form.append(box);
    });
    (f.pairs || []).forEach((pr, i) => {
      const box = el("div", { class: "item untouched", "data-key": pr.key, "data-name": `pair ${i + 1} (${pr.options[0].name} or ${pr.options[1].name})` },
        el("p", { text: `Pair ${i + 1}. Which contributed more to your workload?` }));
      const row = el("div", { class: "pair" });
      for (const o of pr.options) {
        const r = el("input", { type: "radio", name: "pair-" + pr.key, value: o.key, id: `pair-${pr.key}-${o.key}` });
        r.addEventListener("change", () => { pairs[pr.key] = o.key; box.className = "item done"; });
        row.append(el("label", { for: `pair-${pr.key}-${o.key}` }, r, " " + o.name));
      }
      box.append(row); boxes[pr.key] = box; form.append(box);
    });
    const missing = el("p", { id: "tlx-missing", class: "tlx-missing", role: "alert" });
    const submit = el("button", { id: "submit" }, "Submit");
    submit.addEventListener("click", async (ev) => {
      ev.preventDefault();
      const todo = f.items.filter(it => !touched[it.key]).map(it => it.key)
        .concat((f.pairs || []).filter(pr => pairs[pr.key] === undefined).map(pr => pr.key));
      for (const [k, b] of Object.entries(boxes)) b.classList.toggle("missing", todo.includes(k));
      if (todo.length) {
        missing.textContent = "Please answer before submitting: " + todo.map(k => boxes[k].dataset.name).join(", ") + ".";
        boxes[todo[0]].scrollIntoView({ block: "center" });
        return;
      }
      missing.textContent = "";
      const body = { device: step.device, mode_label: step.mode_label, instrument: "TLX", answers,
                     touched: Object.fromEntries(f.items.map(it => [it.key, !!touched[it.key]])) };
      if (f.weighted) body.pairs = pairs;
      submit.disabled = true;
      try { render(await call("POST", "/questionnaire", body)); } catch (e) { submit.disabled = false; }
    });
    form.append(missing, el("div", { class: "actions" }, submit));
    main.append(form);
  }

  // CAS and SUS. CAS: eight 0-100 sliders with verbal anchors at the ends (from the form,
  // participants/questionnaires.py CAS_ANCHORS) and, like the TLX, no thumb until touched (no
  // anchor at 50). SUS: ten 1-5 radio rows, nothing preselected. Submit stays enabled; a press
  // with items unanswered lists them by number ("3, 7") and marks them instead of sending.
  function renderForm(step, ctx) {
    const { el, call, main, render, DEVICE } = ctx;
    if (step.form.instrument === "TLX") return renderTLX(step, ctx);
    const f = step.form, answers = {}, touched = {}, boxes = {};
    const cas = f.instrument === "CAS";
    const dev = DEVICE[step.device] || step.device;
    const submit = el("button", { id: "submit" }, "Submit");
    main.append(el("div", { class: "kicker", text: `Questionnaire · ${dev} · ${step.remaining} form${step.remaining > 1 ? "s" : ""} left` }),
      el("h2", { text: `${cas ? "Communicative Assistance Scale" : "System Usability Scale"} — ${step.mode_label}` }),
      el("p", { class: "muted", text: `Think of collaboration ${step.mode_label} with the ${dev.toLowerCase()}. ` + (cas
        ? "Rate each statement from 0 to 100 by clicking or dragging on its line; there is no preset position."
        : "Choose one answer per statement: 1 = strongly disagree, 5 = strongly agree.") }));
    const form = el("form", { id: "form", class: cas ? "cas" : "sus" });
    f.items.forEach((it, i) => {
      const box = el("div", { class: "item untouched", "data-key": it.key, "data-n": String(i + 1) }, el("p", { text: `${i + 1}. ${it.text}` }));
      if (cas) {
        const anchors = it.anchors || ["0", "100"];
        const val = el("span", { class: "value", text: "not rated" });
        const input = el("input", { type: "range", class: "tlx-range nothumb", min: String(f.min), max: String(f.max), step: "1",
                                    value: String(Math.round((f.min + f.max) / 2)), name: it.key,
                                    "aria-label": `${i + 1}. ${it.text} ${anchors[0]} (${f.min}) to ${anchors[1]} (${f.max})`, "aria-valuetext": "not rated" });
        const row = el("div", { class: "slider untouched" }, el("span", { class: "anchor", text: anchors[0] }), input,
          el("span", { class: "anchor hi", text: anchors[1] }), val);
        const mark = () => { touched[it.key] = true; answers[it.key] = Number(input.value); val.textContent = input.value;
          input.classList.remove("nothumb"); input.setAttribute("aria-valuetext", input.value); row.className = "slider"; box.className = "item done"; };
        for (const ev of ["input", "change", "pointerup"]) input.addEventListener(ev, mark);
        box.append(row);
      } else {
        const row = el("div", { class: "likert" }, el("span", { class: "muted", text: f.anchors[0] }));
        for (let v = f.min; v <= f.max; v++) {
          const r = el("input", { type: "radio", name: it.key, value: String(v), id: `${it.key}-${v}` });
          r.addEventListener("change", () => { answers[it.key] = v; box.className = "item done"; });
          row.append(el("label", { for: `${it.key}-${v}` }, r, " " + v));
        }
        row.append(el("span", { class: "muted", text: f.anchors[1] }));
        box.append(row);
      }
      boxes[it.key] = box; form.append(box);
    });
    const missing = el("p", { id: "form-missing", class: "tlx-missing", role: "alert" });
    submit.addEventListener("click", async (ev) => {
      ev.preventDefault();
      const todo = f.items.filter(it => answers[it.key] === undefined || (cas && !touched[it.key])).map(it => it.key);
      for (const [k, b] of Object.entries(boxes)) b.classList.toggle("missing", todo.includes(k));
      if (todo.length) {
        const nums = todo.map(k => boxes[k].dataset.n);
        missing.textContent = `Please answer ${nums.length > 1 ? "items" : "item"} ${nums.join(", ")} before submitting.`;
        boxes[todo[0]].scrollIntoView({ block: "center" });
        return;
      }
      missing.textContent = "";
      const body = { device: step.device, mode_label: step.mode_label, instrument: f.instrument, answers };
      if (cas) body.touched = Object.fromEntries(f.items.map(it => [it.key, !!touched[it.key]]));
      submit.disabled = true;
      try { render(await call("POST", "/questionnaire", body)); } catch (e) { submit.disabled = false; }
    });
    form.append(missing, el("div", { class: "actions" }, submit));
    main.append(form);
  }

  const R = (window.IAGFStudyRenderers = window.IAGFStudyRenderers || {});
  R.questionnaire = renderForm;
})();
