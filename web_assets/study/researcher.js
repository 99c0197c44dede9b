// Researcher dashboard. The credential is kept in sessionStorage and sent as a Bearer token.
(function () {
  const API = "api/researcher";
  const $ = (id) => document.getElementById(id);
  let cred = sessionStorage.getItem("iagf-researcher") || "";
  $("cred").value = cred;
  $("login").onclick = () => { cred = $("cred").value; sessionStorage.setItem("iagf-researcher", cred); refresh(); };
  async function call(method, path) {
    $("error").textContent = "";
    const r = await fetch(API + path, { method, headers: { Authorization: "Bearer " + cred } });
    if (!r.ok) { const d = await r.json().catch(() => ({})); $("error").textContent = r.status + ": " + (d.detail || r.statusText); throw new Error(r.status); }
    return r;
  }
  async function refresh() {
    const data = await (await call("GET", "/progress")).json();
    const tb = $("progress").querySelector("tbody"); tb.replaceChildren();
    for (const p of data.participants) {
      const tr = document.createElement("tr");
      for (const v of [p.code, p.ordinal + 1, p.consented ? "yes" : "no", `${p.trials_done}/${p.trials_total}`, p.timeouts, `${p.forms_done}/${p.forms_total}`, p.next]) {
        const td = document.createElement("td"); td.textContent = v; tr.append(td);
      }
      tb.append(tr);
    }
  }
  $("refresh").onclick = refresh;
  $("create").onclick = async () => {
    const p = await (await call("POST", "/participants")).json();
    const url = new URL(p.link, location.href).href;
    const box = $("newlink"); box.replaceChildren();
    const c = document.createElement("code"); c.className = "link"; c.id = "participant-link"; c.textContent = url;
    const note = document.createElement("p"); note.className = "muted";
    note.textContent = `Participant ${p.code}: send this link now — it is shown only once.`;
    box.append(note, c); refresh();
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
    a.textContent = `Open report (${res.files.length} files written)`; $("report").replaceChildren(a);
  };
  if (cred) refresh().catch(() => {});
})();
