"""Rehearse a human study with simulated participants: the study's server (in this process), N simulated people
at the real page in Chromium, one after another, through consent, practice, every game and questionnaire; then
the analysis on the database. Everything it writes is labelled simulated.

    python eval/simulate_study.py --study study.toml --db results/study_sim/study.sqlite --participants 16 \\
        --tick-hz 30 --out results/study_sim/analysis

Their moves: the scripted cook on what the page shows (``--moves scripted``, a random move with probability
``--epsilon``), random moves, or none (``stay``). Their rating of each partner: the scale's bottom plus one per
soup served, capped (``jaxcook.study.simulate.rating_rule``). ``--tick-hz`` runs the games faster than the file
says (simulated players need no human pace; the games keep their number of steps). Needs Debian's chromium
(``apt-get install chromium``) and pip ``playwright`` (never ``playwright install``). See docs/human_study.md.
"""

import argparse
import dataclasses
import json
import secrets
import subprocess
import sys
import threading
import time
from pathlib import Path

import uvicorn

from jaxcook.io.cli import nonnegative_int, positive_float, positive_int, run_script
from jaxcook.study.app import create_study_app
from jaxcook.study.config import load_study
from jaxcook.study.flow import study_partners
from jaxcook.study.simulate import MOVES, SimulatedParticipant
from jaxcook.web.app import GracefulServer
from jaxcook.web.partners import load_partner
from jaxcook.web.server import ServerConfig

HERE = Path(__file__).resolve().parent


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--study", required=True, help="the study file")
    p.add_argument("--db", required=True, help="the simulated study's database (a new file: never a real study's)")
    p.add_argument("--participants", type=positive_int, default=2, help="simulated participants (default: 2)")
    p.add_argument("--moves", choices=MOVES, default="scripted", help="their moves (default: %(default)s)")
    p.add_argument("--epsilon", type=float, default=0.1, help="scripted: chance of a random move (default: 0.1)")
    p.add_argument("--tick-hz", type=positive_float, default=None, help="the games' tick rate (default: the file's)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the first participant's seed")
    p.add_argument("--chromium", default="/usr/bin/chromium", help="the browser (default: %(default)s)")
    p.add_argument("--out", default=None, help="the analysis' folder (default: beside --db, analysis/)")
    a = p.parse_args(argv)
    db = Path(a.db)
    if db.exists():
        raise ValueError(f"{db} exists: a simulated study starts from a new database (never a real study's)")
    if not Path(a.chromium).exists():
        raise ValueError(f"{a.chromium}: no browser (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ValueError("simulated participants need playwright (pip install playwright)") from None
    study = load_study(a.study)
    if a.tick_hz is not None:
        study = dataclasses.replace(study, game=dataclasses.replace(study.game, tick_hz=a.tick_hz))
    partners = study_partners(study, lambda spec, name: load_partner(spec, name=name))
    config = ServerConfig(db=db, admin_token=secrets.token_urlsafe(24), partners=partners,
                          layouts=(study.game.layout,), open_play=False, buckets=(8,), warm_all=False)
    app = create_study_app(study, config, countdown_s=0.5)
    server = GracefulServer(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="on",
                                           ws_max_size=4096))
    thread = threading.Thread(target=server.run, daemon=True)
    t0 = time.time()
    thread.start()
    while not server.started:
        if not thread.is_alive():
            raise RuntimeError("the study server did not start")
        time.sleep(0.05)
    port = server.servers[0].sockets[0].getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    print(f"simulated study {study.name!r} at {url}: {a.participants} participants, {study.game.steps} steps at "
          f"{study.game.tick_hz:g}/s per game; recording to {db}", flush=True)
    runs = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=a.chromium, args=["--no-sandbox", "--disable-gpu"])
            for i in range(a.participants):
                sim = SimulatedParticipant(moves=a.moves, epsilon=a.epsilon, seed=a.seed + i,
                                           external_id=f"simulated{i + 1}")
                r = sim.run(browser, url)
                runs.append(r)
                print(f"participant {i + 1}/{a.participants}: scores {r['scores']} ratings {r['ratings']} "
                      f"({r['seconds']:.0f} s)", flush=True)
            browser.close()
    finally:
        server.should_exit = True
        thread.join(timeout=30)
    wall = time.time() - t0
    out = Path(a.out) if a.out else db.parent / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    (out / "simulated.json").write_text(json.dumps(
        {"simulated": True, "participants": a.participants, "moves": a.moves, "epsilon": a.epsilon,
         "tick_hz": study.game.tick_hz, "steps": study.game.steps, "wall_seconds": round(wall, 1),
         "rating_rule": "scale bottom + soups served, capped", "runs": runs}, indent=1))
    print(f"{a.participants} simulated participants in {wall:.0f} s; analysis (simulated data) in {out}", flush=True)
    subprocess.run([sys.executable, str(HERE / "human_study.py"), "--db", str(db), "--study", a.study,
                    "--out", str(out)], check=True)


if __name__ == "__main__":
    run_script(main)
