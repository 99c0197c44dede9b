// Audio prompts of scenarios S2/S3: when the end-effector crosses the (invisible) switching line
// the session tells the page, which names the new goal aloud (Web Speech API), with a tone as
// fallback where speech synthesis is unavailable.
(function () {
  function tone() {
    try {
      const ctx = new (window.AudioContext || window.webkitAudioContext)();
      const o = ctx.createOscillator(); o.frequency.value = 880; o.connect(ctx.destination);
      o.start(); o.stop(ctx.currentTime + 0.25);
    } catch (e) { /* no audio device */ }
  }
  function announceGoal(goal) {
    const text = "Switch to item " + String(goal).replace(/[^A-Z]/g, "");
    if (window.speechSynthesis && window.SpeechSynthesisUtterance) {
      const u = new SpeechSynthesisUtterance(text); u.rate = 1.0;
      window.speechSynthesis.cancel(); window.speechSynthesis.speak(u);
    } else { tone(); }
    return text;
  }
  window.iagfStudyAudio = { announceGoal: announceGoal };
})();
