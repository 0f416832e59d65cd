"""The browser play server: people play with jaxcook agents (or each other) in real time, recorded like the
2019 human data.

    python eval/play_server.py                                          # the zoo's agents: nothing to train first
    python eval/play_server.py --partner zoo:ppo_bc/coordination_ring --partner scripted
    python eval/play_server.py --partner runs/selfplay_cramped_room     # a run of train/selfplay.py
    python eval/play_server.py --partner sp=runs/fcp_cramped_room --partner bc=runs/bc/cramped_room/train \\
        --partner aa=runs/coop_cramped_room/coop.json --partner random

then open http://127.0.0.1:8000/ and play (arrow keys / WASD, space). Partners: ``zoo:KIND/LAYOUT`` (a
pretrained agent shipped with jaxcook, e.g. ``zoo:fcp/cramped_room``; with no ``--partner`` the server offers the
zoo's FCP agent of every layout, the scripted cook and random), ``random``, ``scripted[:EPS]``, a run directory
(self-play, PPO_BC, FCP), a checkpoint file, a BC model directory, an AA agent's coop.json; ``NAME=SPEC`` names
one on the page's menu. "another person" on the menu pairs two browsers in a lobby. Every tick goes to ``--db``
(SQLite) as it happens; export with ``python eval/play_export.py``.

The server binds to 127.0.0.1 unless ``--host`` says otherwise. The admin view (games, replays) needs a
token: ``--admin-token-file`` or ``$JAXCOOK_ADMIN_TOKEN``, else a random one is made and printed once as a
sign-in URL.
"""

import argparse
import logging
import os
import secrets
import sys
from pathlib import Path

from jaxcook.archetypes.agent import DEFAULT_RULE
from jaxcook.io.cli import OneLineParser, batch_sizes, nonnegative_int, positive_float, run_script
from jaxcook.web.app import LOOPBACK_NAMES, create_app, is_loopback, serve
from jaxcook.web.games import DEFAULT_BUCKETS, DEFAULT_TICK_HZ, DISCONNECT_POLICIES, GameConfig
from jaxcook.web.partners import default_partners, load_partner
from jaxcook.web.server import ServerConfig, check_public_origin


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--partner", action="append", default=None, metavar="[NAME=]SPEC",
                   help="an AI partner (repeat for a menu); default: the zoo's FCP agents (zoo:fcp/LAYOUT, every "
                        "layout), scripted and random")
    p.add_argument("--layouts", nargs="+", default=None,
                   help="layouts served (default: the partners' training layouts, else cramped_room)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default: %(default)s; anything else "
                   "exposes the server to the network: an explicit choice)")
    p.add_argument("--port", type=nonnegative_int, default=8000, help="port (default: %(default)s)")
    p.add_argument("--public-origin", action="append", default=[], metavar="URL",
                   help="the origin the page is served under to the internet (e.g. https://play.example.org, "
                        "behind a TLS proxy): its host passes the Host check, its pages the cross-site check "
                        "(repeat for several)")
    p.add_argument("--db", default="runs/play/games.sqlite", help="SQLite database (default: %(default)s)")
    p.add_argument("--tick-hz", type=positive_float, default=DEFAULT_TICK_HZ,
                   help="steps per second (default: %(default)s, the 2019 trials' rate)")
    p.add_argument("--seconds", type=positive_float, default=60.0, help="game length (default: %(default)s)")
    p.add_argument("--countdown", type=float, default=3.0, help="seconds of countdown (default: %(default)s)")
    p.add_argument("--on-disconnect", choices=DISCONNECT_POLICIES, default="pause",
                   help="what a dropped connection does to a game (default: %(default)s)")
    p.add_argument("--grace", type=positive_float, default=30.0,
                   help="seconds a game waits for a dropped player to come back (default: %(default)s)")
    p.add_argument("--human-seat", type=int, choices=(0, 1), default=0, help="the person's seat with an AI")
    p.add_argument("--aa-rule", default=DEFAULT_RULE, help="the AA agent's rule (default: %(default)s)")
    p.add_argument("--buckets", type=batch_sizes, default=DEFAULT_BUCKETS,
                   help="batch sizes the tick is compiled for; the largest is the most concurrent games "
                        "(default: %(default)s)")
    p.add_argument("--admin-token-file", default=None, help="file holding the admin token (else "
                   "$JAXCOOK_ADMIN_TOKEN, else a random one is printed once)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the partners' random seed")
    p.add_argument("--ws", default="websockets-sansio", choices=["auto", "websockets", "websockets-sansio", "wsproto"],
                   help="uvicorn's websocket implementation (default: %(default)s)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    return p


def main(argv=None):
    a = parser().parse_args(argv)
    logging.basicConfig(level=a.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    origins = tuple(check_public_origin(o) for o in a.public_origin)
    specs = a.partner or default_partners()
    partners = []
    for spec in specs:
        name, sep, rest = spec.partition("=")
        partners.append(load_partner(rest, name=name, aa_rule=a.aa_rule) if sep else
                        load_partner(spec, aa_rule=a.aa_rule))
    layouts = a.layouts or list(dict.fromkeys(p.layout for p in partners if p.layout)) or ["cramped_room"]
    if a.admin_token_file:
        token = Path(a.admin_token_file).read_text().strip()
        if len(token) < 16:
            raise ValueError(f"{a.admin_token_file}: the admin token must be 16+ characters")
    elif os.environ.get("JAXCOOK_ADMIN_TOKEN"):
        token = os.environ["JAXCOOK_ADMIN_TOKEN"]
        if len(token) < 16:
            raise ValueError("$JAXCOOK_ADMIN_TOKEN must be 16+ characters")
    else:
        token = secrets.token_urlsafe(24)
    steps = max(1, round(a.seconds * a.tick_hz))
    game = GameConfig(layout=layouts[0], steps=steps, tick_hz=a.tick_hz, countdown_s=a.countdown,
                      on_disconnect=a.on_disconnect, grace_s=a.grace)
    config = ServerConfig(db=Path(a.db), admin_token=token, partners=tuple(partners), layouts=tuple(layouts),
                          game=game, buckets=a.buckets, human_seat=a.human_seat, seed=a.seed,
                          public_origins=origins)
    loopback = is_loopback(a.host)
    app = create_app(config, allowed_hosts=LOOPBACK_NAMES if loopback else None)
    host = f"[{a.host}]" if ":" in a.host and not a.host.startswith("[") else a.host
    url = f"http://{host}:{a.port}"
    if not loopback:
        print(f"note: binding {a.host}: anyone who can reach this machine can open the play page", file=sys.stderr)
    print(f"jaxcook play server: {url}/  partners {[p.name for p in partners]}, layouts {layouts}, "
          f"{a.tick_hz:g} steps/s, {steps} steps per game; recording to {a.db}", flush=True)
    if not a.admin_token_file and not os.environ.get("JAXCOOK_ADMIN_TOKEN"):
        print(f"admin (games, replays), one-time sign-in URL: {url}/admin?token={token}", flush=True)
    app.state.server.log = lambda msg: print(msg, flush=True)
    serve(app, host=a.host.strip("[]"), port=a.port, ws=a.ws, ws_max_size=4096, log_level="warning",
          lifespan="on", timeout_graceful_shutdown=3)


if __name__ == "__main__":
    run_script(main)
