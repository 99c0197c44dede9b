// Researcher dashboard. The credential is kept in sessionStorage and sent as a Bearer token.
(function () {
  const API = "api/researcher";
  const $ = (id) => document.getElementById(id);
  let cred = sessionStorage.getItem("iagf-researcher") || "";
  $("cred").value = cred;
  $("login").onclick = () => { cred = $("cred").value; sessionStorage.setItem("iagf-researcher", cred); refresh(); };
  const COLS = 9;
  async function call(method, path) {
    $("error").textContent = "";
    const r = await fetch(API + path, { method, headers: { Authorization: "Bearer " + cred } });
    if (!r.ok) { const d = await r.json().catch(() => ({})); $("error").textContent = r.status + ": " + (d.detail || r.statusText); throw new Error(r.status); }
    return r;
  }
  const NEXT = { consent: ["not started", ""], tutorial: ["tutorial", "run"], practice: ["practice", "run"],
                 trial: ["trials", "run"], questionnaire: ["questionnaire", "run"], break: ["break", "run"],
                 done: ["done", "ok"], declined: ["declined", "bad"] };
  const DEVICE_WORDS = { gamepad: "gamepad", spacemouse: "3D mouse", keyboard: "keyboard" };
  // The warning the server gives when participant links would start with a loopback address.
  function linkWarning(text) { const w = $("link-warning"); w.textContent = text || ""; w.hidden = !text; }
  // A participant's link (shown once) with a copy button.
  function showLink(p, why) {
    const url = p.url || new URL(p.link, location.href).href;
    const box = $("newlink"); box.replaceChildren(); box.className = "link-box";
    const c = document.createElement("code"); c.className = "link"; c.id = "participant-link"; c.textContent = url;
    const copy = document.createElement("button"); copy.id = "copy-link"; copy.className = "secondary"; copy.textContent = "Copy link";
    const done = document.createElement("span"); done.className = "muted"; done.id = "copy-status";
    copy.onclick = async () => {
      try { await navigator.clipboard.writeText(url); done.textContent = "Copied."; }
      catch (e) {  // no clipboard permission (plain http): select the text for Ctrl+C
        const r = document.createRange(); r.selectNodeContents(c);
        const sel = getSelection(); sel.removeAllRanges(); sel.addRange(r);
        done.textContent = "Selected — press Ctrl+C to copy.";
      }
    };
    const note = document.createElement("p"); note.className = "muted";
    note.textContent = `Participant ${p.code}: ${why} — send this link now; it is shown only once.`;
    const row = document.createElement("div"); row.className = "row"; row.append(c, copy, done);
    box.append(note, row);
    linkWarning(p.link_warning);
  }
  async function newLink(code) {
    if (!confirm(`Issue a new link for ${code}? Their current link stops working at once.`)) return;
    const p = await (await call("POST", `/participants/${encodeURIComponent(code)}/link`)).json();
    showLink(p, "new link issued (the old one no longer works)");
  }
  function devicesText(p) {
    const used = (p.devices_used || []).map((d) => DEVICE_WORDS[d] || d).join(", ") || "—";
    return p.wrong_device_inputs ? `${used} · ${p.wrong_device_inputs} refused` : used;
  }
  async function refresh() {
    const data = await (await call("GET", "/progress")).json();
    $("study-id").textContent = "Study " + data.study_id.slice(0, 8) + " · " + data.n_trials + " trials per participant";
    linkWarning(data.link_warning);
    const tb = $("progress").querySelector("tbody"); tb.replaceChildren();
    const done = data.participants.filter((p) => p.next === "done").length;
    $("summary").textContent = `${data.participants.length} participant(s), ${done} finished`;
    if (!data.participants.length) {
      const td = document.createElement("td"); td.colSpan = COLS; td.className = "empty";
      td.textContent = "No participants yet — create one and send them their link.";
      tb.append(document.createElement("tr")); tb.lastChild.append(td);
    }
    for (const p of data.participants) {
      const tr = document.createElement("tr");
      const [label, cls] = NEXT[p.next] || [p.next, ""];
      const consent = p.declined ? "declined" : p.consented ? "yes" : "no";
      for (const v of [p.code, p.ordinal + 1, consent, `${p.trials_done} / ${p.trials_total}`, p.timeouts, devicesText(p), `${p.forms_done} / ${p.forms_total}`, null]) {
        const td = document.createElement("td");
        if (v === null) { const s = document.createElement("span"); s.className = "pill " + cls; s.textContent = label; td.append(s); }
        else td.textContent = v;
        tr.append(td);
      }
      const td = document.createElement("td");
      const b = document.createElement("button"); b.className = "secondary new-link"; b.dataset.code = p.code;
      b.textContent = "New link"; b.onclick = () => newLink(p.code).catch(() => {});
      td.append(b); tr.append(td);
      tb.append(tr);
      if (p.trials_done > 0) tb.append(recordingsRow(p.code));
    }
    await liveSessions();
  }
  // The running sessions (study trials and free play), each with a Watch button that opens a
  // read-only live view (its address comes from the researcher API only).
  async function liveSessions() {
    let box = $("live-sessions");
    if (!box) {
      const card = document.createElement("section"); card.className = "card";
      const h = document.createElement("h3"); h.textContent = "Live sessions";
      box = document.createElement("div"); box.id = "live-sessions";
      card.append(h, box); $("progress").closest("section").after(card);
    }
    const list = await (await call("GET", "/live")).json();
    box.replaceChildren();
    if (!list.sessions.length) { box.textContent = "No session is running."; box.className = "muted"; return; }
    box.className = "";
    for (const s of list.sessions) {
      const row = document.createElement("div"); row.className = "row";
      const b = document.createElement("button"); b.className = "spectate"; b.dataset.id = s.id;
      b.textContent = "Watch";
      const label = document.createElement("span");
      label.textContent = `${s.title}${s.method ? " · " + s.method : ""} · ${s.spectators} watching`;
      b.onclick = async () => {
        const win = window.open("about:blank", "_blank");
        try {
          const r = await (await call("POST", `/live/${encodeURIComponent(s.id)}/spectate`)).json();
          b.dataset.url = r.url;
          if (win) win.location = r.url; else location.assign(r.url);
        } catch (e) { if (win) win.close(); }
      };
      row.append(b, " ", label); box.append(row);
    }
  }
  // One row under a participant: their recorded trials, each with a Replay button that opens
  // the trial's replay page (its address comes from the researcher API only).
  function recordingsRow(code) {
    const tr = document.createElement("tr"); tr.className = "recordings";
    const td = document.createElement("td"); td.colSpan = COLS; tr.append(td);
    const show = document.createElement("button"); show.textContent = "Recorded trials…";
    show.className = "show-recordings"; show.dataset.code = code; td.append(show);
    show.onclick = async () => {
      const list = await (await call("GET", `/participants/${encodeURIComponent(code)}/recordings`)).json();
      show.remove();
      if (!list.trials.length) { td.append("no recordings yet"); return; }
      for (const t of list.trials) {
        const b = document.createElement("button"); b.className = "replay";
        b.dataset.code = code; b.dataset.index = t.index;
        b.textContent = `Replay ${t.index + 1} (${t.method}, ${t.task}, ${t.status})`;
        b.onclick = async () => {
          const win = window.open("about:blank", "_blank");
          try {
            const r = await (await call("POST", `/participants/${encodeURIComponent(code)}/trials/${t.index}/replay`)).json();
            b.dataset.url = r.url;
            if (win) win.location = r.url; else location.assign(r.url);
          } catch (e) { if (win) win.close(); }
        };
        td.append(b, " ", inputLabel(t.input), " ", netLabel(t.network), " ");
      }
    };
    return tr;
  }
  // The device that drove a trial and the input refused as from another device (server-recorded).
  function inputLabel(i) {
    const s = document.createElement("span"); s.className = "input-device muted";
    if (!i) { s.textContent = "[device: not recorded]"; return s; }
    const n = ["gamepad", "spacemouse", "keyboard"].reduce((a, d) => a + (i["samples_" + d] || 0), 0) + (i.samples_none || 0);
    const share = n ? Math.round(100 * (i["samples_" + i.device] || 0) / n) : 0;
    s.dataset.device = i.device || "";
    s.textContent = i.device ? `[${DEVICE_WORDS[i.device] || i.device} ${share}% of steps, ${i.wrong_device} refused]`
                             : `[no device drove, ${i.wrong_device} refused]`;
    return s;
  }
  // A trial's network quality as the server recorded it (app/session/netstats.py): the page's round
  // trip p50/p95, the stale lease lapses and the time held after lapses, and the grade.
  function netLabel(n) {
    const s = document.createElement("span"); s.className = "net muted";
    if (!n) { s.textContent = "[network: not recorded]"; return s; }
    const ms = (v) => (v === null || v === undefined ? "—" : Math.round(v));
    s.dataset.quality = n.quality;
    s.textContent = `[network ${n.quality}: RTT ${ms(n.rtt_p50_ms)}/${ms(n.rtt_p95_ms)} ms, ` +
      `${n.stale_lapses} lapse${n.stale_lapses === 1 ? "" : "s"}, held ${Number(n.held_s).toFixed(2)} s]`;
    return s;
  }
  $("refresh").onclick = refresh;
  $("create").onclick = async () => {
    const p = await (await call("POST", "/participants")).json();
    showLink(p, "created"); refresh();
  };
  async function download(path, name) {
    const blob = await (await call("GET", path)).blob();
    const a = document.createElement("a"); a.href = URL.createObjectURL(blob); a.download = name; a.click();
  }
  $("export").onclick = () => download("/export", "iagf-sa-export.zip");
  $("export-anon").onclick = () => download("/export?anonymised=true", "iagf-sa-anonymised.zip");
  $("analyze").onclick = async () => {
    const res = await (await call("POST", "/analyze")).json();
    const html = await (await call("GET", "/analysis/report.html")).blob();
    const a = document.createElement("a"); a.href = URL.createObjectURL(html); a.target = "_blank"; a.id = "report-link";
    a.textContent = `Open the report (${res.files.length} files written)`; $("report").replaceChildren(a);
  };
  if (cred) refresh().catch(() => {});
})();
