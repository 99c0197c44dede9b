// Audio prompts of scenarios S2/S3. When the end-effector crosses the (invisible) switching line
// the server pushes a prompt to the trial page, which names the new goal aloud with the Web
// Speech API. A short two-note chime always plays first (Web Audio, generated here: nothing to
// download), so a browser without speech voices still gives an audible cue; the page also shows
// the prompt as text.
(function () {
  "use strict";
  let ctx = null;
  function chime() {
    try {
      ctx = ctx || new (window.AudioContext || window.webkitAudioContext)();
      const t0 = ctx.currentTime;
      [[660, 0], [880, 0.16]].forEach(([f, dt]) => {
        const o = ctx.createOscillator(), g = ctx.createGain();
        o.type = "sine"; o.frequency.value = f;
        g.gain.setValueAtTime(0.0001, t0 + dt);
        g.gain.exponentialRampToValueAtTime(0.25, t0 + dt + 0.02);
        g.gain.exponentialRampToValueAtTime(0.0001, t0 + dt + 0.22);
        o.connect(g); g.connect(ctx.destination);
        o.start(t0 + dt); o.stop(t0 + dt + 0.25);
      });
      return true;
    } catch (e) { return false; }  // no audio device: the text prompt remains
  }
  /** Name a goal aloud ("Switch to item C"; the trial's first goal: "Go to item A"). */
  function announceGoal(goal, opts) {
    const item = String(goal).replace(/[^A-Z]/g, "").slice(0, 1);
    const text = (opts && opts.first ? "Go to item " : "Switch to item ") + item;
    const entry = { text, t: performance.now(), chime: chime(), speech: false };
    if (window.speechSynthesis && window.SpeechSynthesisUtterance) {
      const u = new SpeechSynthesisUtterance(text);
      u.rate = 0.95; u.lang = "en-US";
      window.speechSynthesis.cancel();
      setTimeout(() => window.speechSynthesis.speak(u), 250);  // after the chime
      entry.speech = true;
    }
    announced.push(entry);
    return text;
  }
  const announced = [];
  window.iagfStudyAudio = { announceGoal, announced };
})();
