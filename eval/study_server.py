"""Run a human study in the browser: consent, instructions, practice, one game with each agent in a
counterbalanced order, a questionnaire after each, the final questions, the completion code.

    python eval/study_server.py --study study.toml --db results/study/study.sqlite \\
        --admin-token-file ~/.study_admin_token

then send participants to http://127.0.0.1:8000/study (a recruiting service's URL parameters, ``[recruiting]``
in the study file, Prolific's ``?PROLIFIC_PID=&STUDY_ID=&SESSION_ID=`` by default, are kept per participant).
The researcher signs in once at ``/admin?token=...`` (the token from the file or ``$JAXCOOK_ADMIN_TOKEN``: it
must be set, never made up) and follows the study at ``/study/admin`` (progress, outcomes, games per agent and
order row, exports, replays). The study file is checked whole and every agent loaded before the server listens:
a bad file or a missing checkpoint stops here, naming the key.

The server binds to 127.0.0.1. Another address needs TLS (``--ssl-certfile``, ``--ssl-keyfile``) or
``--insecure-public`` (e.g. behind a TLS-terminating proxy); ``--public-origin https://study.example.org`` names
the address participants use (its Host and Origin pass the server's checks; docs/deploy/ has Caddy and nginx
configs). Every tick, answer and move to a next stage is committed to ``--db`` as it happens; a restarted server
resumes every participant where they were; back the database up while it runs with ``eval/backup_db.py``.
Analyse with ``python eval/human_study.py --db DB --study study.toml``. See docs/human_study.md.
"""

import argparse
import logging
import os
import sys
from pathlib import Path

from jaxcook.archetypes.agent import DEFAULT_RULE
from jaxcook.io.cli import OneLineParser, batch_sizes, nonnegative_int, positive_float, run_script
from jaxcook.study.app import create_study_app
from jaxcook.study.config import load_study
from jaxcook.study.flow import study_partners
from jaxcook.web.app import LOOPBACK_NAMES, is_loopback, serve
from jaxcook.web.partners import load_partner
from jaxcook.web.server import ServerConfig, check_public_origin


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--study", required=True, help="the study file (TOML; see jaxcook/study/example.toml)")
    p.add_argument("--db", required=True, help="SQLite database (created if absent; reopened to resume)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default: %(default)s)")
    p.add_argument("--port", type=nonnegative_int, default=8000, help="port (default: %(default)s)")
    p.add_argument("--admin-token-file", default=None, help="file holding the admin token (else "
                   "$JAXCOOK_ADMIN_TOKEN; one of them must be set)")
    p.add_argument("--ssl-certfile", default=None, help="TLS certificate (PEM), to serve https")
    p.add_argument("--ssl-keyfile", default=None, help="TLS private key (PEM)")
    p.add_argument("--insecure-public", action="store_true",
                   help="allow a non-loopback bind without TLS (a proxy in front terminates TLS)")
    p.add_argument("--public-origin", action="append", default=[], metavar="URL",
                   help="the origin participants reach the study at (e.g. https://study.example.org, the TLS "
                        "proxy's name): its host passes the Host check, its pages the cross-site check (repeat "
                        "for several; see docs/human_study.md, Deployment)")
    p.add_argument("--countdown", type=positive_float, default=3.0, help="seconds before each game starts")
    p.add_argument("--aa-rule", default=DEFAULT_RULE, help="the AA agent's rule (default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the partners' random seed")
    p.add_argument("--buckets", type=batch_sizes, default=(8, 32),
                   help="batch sizes the tick is compiled for; the largest is the most games at once "
                        "(default: 8,32)")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])
    return p


def admin_token(token_file: str | None) -> str:
    """The admin token from ``token_file`` or ``$JAXCOOK_ADMIN_TOKEN``; a study never makes one up."""
    if token_file:
        try:
            token = Path(token_file).read_text().strip()
        except OSError as e:
            raise ValueError(f"--admin-token-file {token_file}: {e.strerror or e}") from None
        where = token_file
    elif os.environ.get("JAXCOOK_ADMIN_TOKEN"):
        token, where = os.environ["JAXCOOK_ADMIN_TOKEN"].strip(), "$JAXCOOK_ADMIN_TOKEN"
    else:
        raise ValueError("the admin token must be set: --admin-token-file FILE or $JAXCOOK_ADMIN_TOKEN "
                         "(16+ characters, e.g. python -c 'import secrets; print(secrets.token_urlsafe(24))')")
    if len(token) < 16:
        raise ValueError(f"{where}: the admin token must be 16+ characters")
    return token


def check_bind(host: str, certfile: str | None, keyfile: str | None, insecure_public: bool) -> bool:
    """Whether the server serves TLS; refuses a non-loopback bind without TLS or ``--insecure-public``."""
    if bool(certfile) != bool(keyfile):
        raise ValueError("--ssl-certfile and --ssl-keyfile go together")
    for f in (certfile, keyfile):
        if f and not Path(f).is_file():
            raise ValueError(f"{f}: no such file")
    tls = bool(certfile)
    if not is_loopback(host) and not tls and not insecure_public:
        raise ValueError(f"--host {host} exposes the study to the network without TLS: give --ssl-certfile and "
                         "--ssl-keyfile, or --insecure-public if a TLS proxy is in front")
    return tls


def main(argv=None):
    a = parser().parse_args(argv)
    logging.basicConfig(level=a.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    token = admin_token(a.admin_token_file)
    tls = check_bind(a.host, a.ssl_certfile, a.ssl_keyfile, a.insecure_public)
    origins = tuple(check_public_origin(o) for o in a.public_origin)
    study = load_study(a.study)
    partners = study_partners(study, lambda spec, name: load_partner(spec, name=name, aa_rule=a.aa_rule))
    config = ServerConfig(db=Path(a.db), admin_token=token, partners=partners, layouts=(study.game.layout,),
                          open_play=False, human_seat=study.game.human_seat, seed=a.seed,
                          buckets=a.buckets, public_origins=origins)
    loopback = is_loopback(a.host)
    app = create_study_app(study, config, countdown_s=a.countdown,
                           allowed_hosts=LOOPBACK_NAMES if loopback else None)
    host = f"[{a.host}]" if ":" in a.host and not a.host.startswith("[") else a.host
    url = f"{'https' if tls else 'http'}://{host}:{a.port}"
    print(f"study {study.name!r}: {len(study.agents)} agents, {study.design().num_rows} order rows, "
          f"{study.game.steps} steps per game on {study.game.layout}; recording to {a.db}", flush=True)
    if origins:
        url = origins[0]
    print(f"participants: {url}/study   admin: sign in at {url}/admin?token=<your token>, then {url}/study/admin",
          flush=True)
    if not loopback:
        print(f"note: binding {a.host}", file=sys.stderr)
    app.state.server.log = lambda msg: print(msg, flush=True)
    serve(app, host=a.host.strip("[]"), port=a.port, ws_max_size=4096, log_level="warning", lifespan="on",
          timeout_graceful_shutdown=3, ssl_certfile=a.ssl_certfile, ssl_keyfile=a.ssl_keyfile)


if __name__ == "__main__":
    run_script(main)
