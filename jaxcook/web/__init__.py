"""The real-time browser play server: people play with any jaxcook agent, recorded like the 2019 human data.

* :mod:`jaxcook.web.app`: the ASGI app factory (:func:`create_app`), its handlers and routes, the page;
* :mod:`jaxcook.web.extension`: the :class:`Extension` protocol a package built on the server implements
  (routes, tables, start/stop/game-end hooks; ``jaxcook.study`` does);
* :mod:`jaxcook.web.http`: security headers, the cross-site guard, the request helpers handlers share;
* :mod:`jaxcook.web.server`: games and the tick loops (:class:`PlayServer`, :class:`TickLoop`);
* :mod:`jaxcook.web.sessions`: sessions (the browser's token) and the human-human lobby;
* :mod:`jaxcook.web.transport`: the websocket: one connection per browser, hello, keys, refusals;
* :mod:`jaxcook.web.games`: the batched tick (one jitted call for every game of a rate) and game configs;
* :mod:`jaxcook.web.partners`: AI partners from checkpoints and runs;
* :mod:`jaxcook.web.messages`: validated client messages;
* :mod:`jaxcook.web.storage`: SQLite (WAL) recording, one transaction per tick;
* :mod:`jaxcook.web.export`: the 2019 DataFrame, JSON lines, GIFs and replays;
* :mod:`jaxcook.web.codec`: the compact state encoding shared by the database, the wire and the exports.

What is listed in ``__all__`` is the public face: a package built on the server (``jaxcook.study``) imports only
these names. Start one with ``python eval/play_server.py --partner scripted``; see ``docs/play_server.md``.
"""

from jaxcook.web.app import STATIC, create_app
from jaxcook.web.codec import decode_state, decode_states
from jaxcook.web.export import read_game, to_2019_frame
from jaxcook.web.extension import Extension, extension_of
from jaxcook.web.games import DEFAULT_TICK_HZ, GameConfig, GameConfigError
from jaxcook.web.http import bearer_token, error_response, is_admin, read_body
from jaxcook.web.partners import HUMAN, Partner, PartnerError, load_partner
from jaxcook.web.server import Game, GameResult, PlayError, PlayServer, ServerConfig
from jaxcook.web.sessions import Session
from jaxcook.web.storage import open_readonly, token_digest
from jaxcook.web.transport import LIVE

__all__ = [
    # the app and the extension protocol
    "create_app", "Extension", "extension_of", "STATIC",
    # the server a study drives: games, sessions, results
    "PlayServer", "ServerConfig", "GameConfig", "GameConfigError", "DEFAULT_TICK_HZ", "Game", "GameResult", "LIVE",
    "Session", "PlayError", "HUMAN", "Partner", "PartnerError", "load_partner",
    # request helpers for an extension's handlers
    "bearer_token", "error_response", "is_admin", "read_body",
    # the recorded games
    "open_readonly", "token_digest", "read_game", "to_2019_frame", "decode_state", "decode_states",
]
