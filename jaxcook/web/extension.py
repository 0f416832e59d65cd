"""How a package builds on the play server (``jaxcook.study`` does): an :class:`Extension` gives routes, tables,
and start, stop and game-end hooks; :func:`jaxcook.web.create_app` mounts it.

    class MyStudy(Extension):
        def routes(self):                      # mounted before the play server's own
            return [Route("/study", study_page)]
        def create_tables(self, con):          # at start, in one transaction, before on_start
            con.execute("CREATE TABLE IF NOT EXISTS my_rows (game INTEGER, note TEXT)")
        async def on_start(self): ...          # the database is open: load what a stopped server left
        async def on_stop(self): ...           # first thing when the server stops
        def on_game_end(self, result): ...     # a GameResult, once the game's last tick is committed

    app = create_app(server, extensions=[MyStudy()])

A handler finds its server as ``request.app.state.server`` (and the extension itself where ``create_app`` was
told to keep it, :func:`extension_of`). Everything an extension needs of the server is in ``jaxcook.web``'s
``__all__``: :class:`~jaxcook.web.server.PlayServer` (participants, sessions, games, :meth:`transaction
<jaxcook.web.server.PlayServer.transaction>` on the server's database), the request helpers of
:mod:`jaxcook.web.http` and the readers of the recorded games.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from typing import Any

from starlette.requests import Request
from starlette.routing import BaseRoute


class Extension:
    """The protocol, with hooks that do nothing: override what you need (all optional)."""

    #: the name ``request.app.state.extensions`` keeps it under (None: not kept)
    name: str | None = None

    def routes(self) -> Sequence[BaseRoute]:
        """Routes mounted before the play server's own (so they may take ``/``)."""
        return ()

    def create_tables(self, con: sqlite3.Connection) -> None:
        """Create the extension's tables in the server's database (idempotent: ``IF NOT EXISTS``)."""

    async def on_start(self) -> None:
        """After the server opened its database and the tables exist."""

    async def on_stop(self) -> None:
        """When the server stops, before it ends the games still live."""

    def on_game_end(self, result) -> Any:
        """A game ended (:class:`~jaxcook.web.server.GameResult`); may be a coroutine."""


def extension_of(request: Request, name: str) -> Any:
    """The extension an app keeps under ``name`` (:attr:`Extension.name`)."""
    return request.app.state.extensions[name]
