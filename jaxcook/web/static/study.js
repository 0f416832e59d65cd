// The study page: consent -> instructions -> practice -> (game -> questions) x N -> final questions -> end.
// The server holds the participant's place; this page shows the stage it is told and sends what the person
// does, naming the stage, so a reload (or a restarted server) resumes where they were: when the server goes
// away the page keeps asking until it is back, and a game the restarted server no longer has sends the page
// back to the stage (nobody has to reload). The study token lives in localStorage; questionnaire drafts in
// sessionStorage. A recruiting service's URL parameters (the study file's [recruiting]) go with the consent.
// Leaving before the end (declined, screened out, timed out, no partner) shows that outcome's words, code and
// link. window.jaxcookStudy is what the page knows of the study (tests and simulated participants read it);
// window.jaxcook the game's view, as on the play page.

import { GameView, newView } from "./game.js";
import { attachKeys } from "./input.js";

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "jaxcook-study-token";
const SECTIONS = ["consent", "instructions", "practice", "game-intro", "game", "questions", "debrief"];
const view = newView();
window.jaxcook = view;
const study = { info: null, state: null, kind: "loading", stage: null, error: null, busy: false, gameId: null,
  outcome: null };
window.jaxcookStudy = study;
let game = null;

function token() { return localStorage.getItem(TOKEN_KEY); }

const UNREACHABLE = "The study server cannot be reached at the moment; this page keeps trying.";

async function api(method, path, body) {
  const headers = { "content-type": "application/json" };
  if (token()) headers.authorization = `Bearer ${token()}`;
  let r;
  try {
    r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch {  // the server is down (or restarting): status 0
    return { ok: false, status: 0, data: { error: UNREACHABLE } };
  }
  let data = {};
  try { data = await r.json(); } catch { /* an empty or non-JSON answer */ }
  if (r.status >= 502 && r.status <= 504 && !data.error) return { ok: false, status: 0, data: { error: UNREACHABLE } };
  return { ok: r.ok, status: r.status, data };
}

// the URL parameters a recruiting service adds (study file: [recruiting]); `participant` also names the id
function recruiting() {
  const params = new URLSearchParams(location.search);
  const names = (study.info && study.info.recruiting) || { id_param: "PROLIFIC_PID", params: [] };
  const out = {};
  const ext = params.get(names.id_param) || params.get("participant");
  if (ext) out.external_id = ext;
  const kept = {};
  for (const n of names.params) if (params.get(n)) kept[n] = params.get(n);
  if (Object.keys(kept).length) out.params = kept;
  return out;
}

function paragraphs(el, text) {
  el.replaceChildren();
  for (const para of String(text || "").split(/\n\s*\n/)) {
    if (!para.trim()) continue;
    const p = document.createElement("p");
    p.textContent = para.trim().replace(/\s*\n\s*/g, " ");
    el.append(p);
  }
}

function show(...ids) {
  for (const id of SECTIONS) $(id).hidden = !ids.includes(id);
}

function message(text) {
  $("message").hidden = !text;
  $("message").textContent = text || "";
}

function setError(text) {
  study.error = text || null;
  $("error").textContent = text || "";
}

// ---------------------------------------------------------------------------------------- the stages
function render(s) {
  study.state = s;
  study.kind = s.kind;
  study.stage = s.stage;
  message("");
  const status = { practice: "practice", game: "playing", debrief: "done" }[s.kind] || s.kind.replace("_", " ");
  if (!s.game) {
    $("status").dataset.status = "menu";
    $("status").textContent = status;
  }
  if (s.kind === "instructions") {
    show("instructions");
  } else if (s.kind === "practice") {
    const p = s.practice;
    $("practice-count").textContent = `Practice games played: ${p.played} (at most ${p.max}` +
      (p.min > 0 ? `; at least ${p.min} before you go on)` : ")");
    $("practice-play").disabled = p.played >= p.max || Boolean(s.game);
    $("practice-ready").disabled = p.played < p.min || Boolean(s.game);
    show("practice", ...(s.game || view.over ? ["game"] : []));
    if (s.game) openGame(s.game);
  } else if (s.kind === "game") {
    $("game-heading").textContent = `Game ${s.position} of ${s.games}: your partner is the ${s.label}`;
    $("game-note").textContent = s.interrupted > 0
      ? "Your last game was interrupted. Press start to play it again." : "Press start when you are ready.";
    $("game-start").disabled = Boolean(s.game);
    show("game-intro", ...(s.game ? ["game"] : []));
    if (s.game) openGame(s.game);
  } else if (s.kind === "game_questions" || s.kind === "final_questions") {
    $("questions-heading").textContent = s.kind === "game_questions"
      ? `About your game with the ${s.label}` : "A few last questions";
    buildForm(s);
    show("questions");
  } else if (s.kind === "debrief" || s.kind === "ended") {
    paragraphs($("debrief-text"), s.kind === "debrief" ? study.info.texts.debrief : s.text);
    study.outcome = s.kind === "debrief" ? "completed" : s.outcome;
    const c = s.completion || {};
    $("completion-code").hidden = !c.code;
    $("code").textContent = c.code || "";
    $("completion-link").hidden = !c.url;
    if (c.url) $("completion-link").href = c.url;
    show("debrief");
    localStorage.removeItem(TOKEN_KEY);
  }
}

function openGame(g) {
  if (study.gameId === g.id && view.connection) return;
  study.gameId = g.id;
  $("game").hidden = false;
  game.connect(g.token);
}

async function refresh() {
  let r = await api("GET", "/api/study/state");
  while (r.status === 0) {  // the server is away (restarting): ask again until it answers
    message(UNREACHABLE);
    await new Promise((res) => setTimeout(res, 1000));
    r = await api("GET", "/api/study/state");
  }
  if (r.ok) {
    render(r.data);
    return r.data;
  }
  if (r.status === 401) {  // no token (or a stale one): a new participant starts at consent
    localStorage.removeItem(TOKEN_KEY);
    study.kind = "consent";
    show("consent");
  } else if (r.status === 410) {  // they left before the end (timed out, screened out, ...): their outcome
    if (r.data.state) {
      render(r.data.state);
    } else {
      study.kind = "expired";
      show();
    }
    localStorage.removeItem(TOKEN_KEY);
    message(r.data.error);
  } else {
    setError(r.data.error || `HTTP ${r.status}`);
  }
  return null;
}

async function act(action, body = {}) {
  if (study.busy) return null;
  study.busy = true;
  setError("");
  try {
    const r = await api("POST", `/api/study/${action}`, { stage: study.stage, ...body });
    if (r.ok) {
      render(r.data);
      return r.data;
    }
    if (r.status === 409 && r.data.state) render(r.data.state);
    if (r.status === 410 || r.status === 401 || r.status === 0) return refresh();
    setError(r.data.error || `HTTP ${r.status}`);
    return null;
  } finally {
    study.busy = false;
  }
}

// after a game's last tick the server moves the participant on; wait for that, then show the next stage
async function afterGame() {
  const before = study.state;
  for (let i = 0; i < 40; i++) {
    await new Promise((res) => setTimeout(res, 250));
    const s = await refresh();
    if (!s) return;
    const moved = s.stage !== before.stage || (s.practice && before.practice && s.practice.played !== before.practice.played)
      || (s.kind === "game" && s.interrupted !== before.interrupted);
    if (moved || !s.game) {
      study.gameId = null;
      return;
    }
  }
}

// ------------------------------------------------------------------------------------ questionnaires
function draftKey(s) { return `jaxcook-study-draft-${s.stage}`; }

function buildForm(s) {
  const form = $("question-form");
  if (form.dataset.stage === String(s.stage)) return;
  form.dataset.stage = String(s.stage);
  form.replaceChildren();
  const draft = JSON.parse(sessionStorage.getItem(draftKey(s)) || "{}");
  for (const q of s.questions) {
    const fs = document.createElement("fieldset");
    fs.dataset.question = q.id;
    const legend = document.createElement("legend");
    legend.textContent = q.text + (q.required ? "" : " (optional)");
    fs.append(legend);
    if (q.type === "likert" || q.type === "choice") {
      const box = document.createElement("div");
      box.className = q.type;
      const options = q.type === "likert"
        ? Array.from({ length: q.max - q.min + 1 }, (_, i) => [String(q.min + i), `${q.min + i}` +
          (q.anchors[String(q.min + i)] ? `: ${q.anchors[String(q.min + i)]}` : "")])
        : q.options.map((o) => [o, o]);
      for (const [value, text] of options) {
        const label = document.createElement("label");
        const input = document.createElement("input");
        Object.assign(input, { type: "radio", name: q.id, value });
        input.checked = draft[q.id] === value;
        label.append(input, document.createTextNode(` ${text}`));
        box.append(label);
      }
      fs.append(box);
    } else {
      const area = document.createElement("textarea");
      area.name = q.id;
      area.maxLength = q.max_length;
      area.value = draft[q.id] || "";
      fs.append(area);
    }
    form.append(fs);
  }
  form.oninput = () => sessionStorage.setItem(draftKey(s), JSON.stringify(formAnswers(s)));
}

function formAnswers(s) {
  const form = $("question-form");
  const out = {};
  for (const q of s.questions) {
    if (q.type === "text") {
      out[q.id] = form.elements[q.id].value;
    } else {
      const checked = form.querySelector(`input[name="${q.id}"]:checked`);
      out[q.id] = checked ? checked.value : null;
    }
  }
  return out;
}

async function submitAnswers() {
  const s = study.state;
  const answers = formAnswers(s);
  const missing = s.questions.filter((q) => q.required && (answers[q.id] === null || !String(answers[q.id]).trim()));
  if (missing.length) {
    $("questions-error").textContent = "Please answer every question marked without (optional).";
    return;
  }
  $("questions-error").textContent = "";
  const payload = {};
  for (const q of s.questions) {
    const v = answers[q.id];
    payload[q.id] = q.type === "likert" && v !== null ? Number(v) : v;
  }
  const stage = s.stage;
  const r = await act("answers", { answers: payload });
  if (r) sessionStorage.removeItem(`jaxcook-study-draft-${stage}`);
  else $("questions-error").textContent = study.error || "";
}

// ----------------------------------------------------------------------------------------------- start
async function main() {
  const [info, palette] = await Promise.all([fetch("/api/study").then((r) => r.json()),
    fetch("/api/palette").then((r) => r.json())]);
  study.info = info;
  document.title = info.title;
  $("title").textContent = info.title;
  paragraphs($("consent-text"), info.texts.consent);
  paragraphs($("instructions-text"), info.texts.instructions);
  paragraphs($("practice-text"), info.texts.practice);
  game = new GameView(view, palette, {
    showReplay: false,
    onOver: () => afterGame(),
    // the server no longer has this game (it restarted): show the stage it says the person is at
    onGone: () => { study.gameId = null; view.connection = null; refresh(); },
  });
  attachKeys((action, t) => game.sendKey(action, t), { minRepeatMs: 1000 / info.game.tick_hz });
  $("agree").onchange = () => { $("consent-button").disabled = !$("agree").checked; };
  $("decline-button").onclick = async () => {  // nothing is stored: the declined outcome's words, code, link
    const r = await api("POST", "/api/study/decline", recruiting());
    if (r.ok) render(r.data);
    else setError(r.data.error || `HTTP ${r.status}`);
  };
  $("consent-button").onclick = async () => {
    const r = await api("POST", "/api/study/consent", { consent: true, ...recruiting() });
    if (r.ok) {
      localStorage.setItem(TOKEN_KEY, r.data.token);
      render(r.data.state);
    } else if (r.status === 503) {
      message(r.data.error);
    } else {
      setError(r.data.error || `HTTP ${r.status}`);
    }
  };
  $("instructions-next").onclick = () => act("next");
  $("practice-play").onclick = () => { view.over = null; act("practice"); };
  $("practice-ready").onclick = () => { if (view.connection) view.connection.close(); act("next"); };
  $("game-start").onclick = () => act("game");
  $("questions-submit").onclick = () => submitAnswers();
  if (token()) await refresh();
  else { study.kind = "consent"; show("consent"); }
}

main();
