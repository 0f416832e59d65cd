// The play page: menu -> waiting -> countdown -> playing (-> paused / reconnecting) -> game over.
// Only keys go to the server; everything drawn comes from it. window.jaxcook is a read-only view of what the
// page knows (tests read it; so can a curious player's console).

import { requestGame } from "./connection.js";
import { GameView, newView } from "./game.js";
import { attachKeys } from "./input.js";

const $ = (id) => document.getElementById(id);
const page = newView();
window.jaxcook = page;
let game = null;

async function start(partner, layout) {
  $("menu-error").textContent = "";
  try {
    const data = await requestGame(partner, layout, sessionStorage.getItem("jaxcook-token"));
    sessionStorage.setItem("jaxcook-token", data.token);
    $("menu").hidden = true;
    $("game").hidden = false;
    game.connect(data.token);
  } catch (e) {
    if (String(e.message).includes("unknown session token")) sessionStorage.removeItem("jaxcook-token");
    $("menu-error").textContent = e.message;
    page.error = { message: e.message };
  }
}

async function main() {
  const [menu, palette] = await Promise.all([fetch("/api/menu").then((r) => r.json()),
    fetch("/api/palette").then((r) => r.json())]);
  // the server no longer knows the session (it restarted): forget it; "Play again" starts a new one
  game = new GameView(page, palette, { onGone: () => sessionStorage.removeItem("jaxcook-token") });
  const ps = $("partner");
  for (const p of menu.partners) ps.add(new Option(`${p.name}: ${p.description}`, p.name));
  ps.add(new Option("another person (the lobby pairs you)", "human"));
  for (const l of menu.layouts) $("layout").add(new Option(l.replace(/_/g, " "), l));
  const params = new URLSearchParams(location.search);
  const trainedOn = () => {
    const p = menu.partners.find((q) => q.name === ps.value);
    if (p && p.layout && menu.layouts.includes(p.layout)) $("layout").value = p.layout;
  };
  ps.onchange = trainedOn;
  if (params.get("partner")) ps.value = params.get("partner");
  trainedOn();
  if (params.get("layout")) $("layout").value = params.get("layout");
  $("play").onclick = () => start(ps.value, $("layout").value);
  $("again").onclick = () => start(ps.value, $("layout").value);
  attachKeys((action, t) => game.sendKey(action, t), { minRepeatMs: 1000 / menu.tick_hz });
  page.menu = menu;
  if (params.get("autostart") === "1") start(ps.value, $("layout").value);
}

main();
