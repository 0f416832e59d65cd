"""Sessions and the lobby: the credentials that bind a browser to one seat of one game, and the games of two
people waiting for their second.

A :class:`Session` holds an unguessable token (192 bits; only its SHA-256 is stored, :func:`token_digest`);
:class:`SessionTable` makes them (recorded through the server's :class:`~jaxcook.web.storage.Recorder`) and
finds them by token in constant time; :class:`Lobby` keeps one waiting human-human game per (layout, length,
rate).
"""

from __future__ import annotations

import dataclasses
import secrets
from typing import Any


@dataclasses.dataclass
class Session:
    """A browser's credential: the token binds it to a participant and to at most one live game."""

    token: str
    participant: int
    id: int = 0
    game: Any = None  # the live Game it plays, if any
    seat: int | None = None
    games: list[int] = dataclasses.field(default_factory=list)  # every game it played (for its replays)
    may_replay: bool = True  # False: its games' replays are the admin's only (a blinded study's sessions)


class SessionTable:
    """Every session of a running server, by token."""

    def __init__(self):
        self.by_token: dict[str, Session] = {}

    async def new(self, recorder, participant: int, may_replay: bool = True) -> Session:
        token = secrets.token_urlsafe(24)
        s = Session(token=token, participant=participant, may_replay=may_replay)
        s.id = await recorder.new_session(participant, token)
        self.by_token[token] = s
        return s

    def get(self, token: str | None) -> Session | None:
        if not token:
            return None
        s = self.by_token.get(token)
        return s if s is not None and secrets.compare_digest(s.token, token) else None


class Lobby:
    """One open human-human game per key ``(layout, steps, tick_hz)``, waiting for its second person."""

    def __init__(self):
        self.waiting: dict[tuple, Any] = {}

    def take(self, key: tuple):
        """The game waiting under ``key`` with its second seat still open (removed from the lobby), or None."""
        g = self.waiting.get(key)
        if g is not None and g.status == "waiting" and g.sessions[1] is None:
            del self.waiting[key]
            return g
        return None

    def open(self, key: tuple, game) -> None:
        self.waiting[key] = game

    def forget(self, game) -> None:
        for k, v in list(self.waiting.items()):
            if v is game:
                del self.waiting[k]
