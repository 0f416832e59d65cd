// The study's admin view: order rows, games per agent and position, every participant's place and outcome.
// Refreshes.
const $ = (id) => document.getElementById(id);

function cell(tr, text) {
  const td = document.createElement("td");
  td.textContent = text;
  tr.append(td);
  return td;
}

async function load() {
  const r = await fetch("/api/study/admin/progress");
  if (!r.ok) {
    $("status").textContent = `HTTP ${r.status}`;
    return;
  }
  const d = await r.json();
  $("title").textContent = `Study admin: ${d.study}`;
  $("rows").replaceChildren(...d.rows.map((row) => {
    const tr = document.createElement("tr");
    cell(tr, row.row); cell(tr, row.order.join(" → ")); cell(tr, row.completed); cell(tr, row.in_progress);
    return tr;
  }));
  const head = document.createElement("tr");
  for (const h of ["agent", "label", "games", ...d.agents.map((_, i) => `at position ${i + 1}`)]) {
    const th = document.createElement("th");
    th.textContent = h;
    head.append(th);
  }
  $("agents-head").replaceChildren(head);
  $("agents").replaceChildren(...d.agents.map((a) => {
    const tr = document.createElement("tr");
    cell(tr, a); cell(tr, d.labels[a]); cell(tr, d.per_agent[a] || 0);
    for (const n of d.per_position[a]) cell(tr, n);
    return tr;
  }));
  $("participants").replaceChildren(...d.participants.map((p) => {
    const tr = document.createElement("tr");
    cell(tr, p.participant); cell(tr, p.external_id || "");
    cell(tr, Object.entries(p.params || {}).map(([k, v]) => `${k}=${v}`).join(" ")); cell(tr, p.row);
    cell(tr, `${p.stage}: ${p.kind}${p.position ? ` ${p.position}` : ""}`); cell(tr, p.status);
    cell(tr, p.outcome || "(in progress)").dataset.outcome = p.outcome || "";
    cell(tr, p.practice_games); cell(tr, new Date(p.seen * 1000).toLocaleTimeString());
    const td = cell(tr, "");
    if (p.live_game !== null) {
      const a = document.createElement("a");
      a.href = `/replay?game=${p.live_game}`;
      a.textContent = `game ${p.live_game}`;
      td.append(a);
    }
    return tr;
  }));
}

load();
setInterval(load, 5000);
