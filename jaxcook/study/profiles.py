"""Each participant's play, read from their recorded study games: archetype weights and play-style cluster.

Every finished study game (not practice, not interrupted) is replayed from its recorded states and joint
actions through the jaxcook transition (as the 2019 export replays it: jitted, vmapped over all steps of a
layout, summed per game), and each participant's seat is read:

* **archetype weights** (the AA agent's own alignment, :meth:`jaxcook.archetypes.agent.AAAgent.alignment`):
  the simulator's events summed over the participant's games give the AA study's four features
  (:func:`jaxcook.archetypes.playdata.study_features`), scaled to the agent's game length (``features *
  horizon / steps``) and projected exactly on the archetypes' simplex (:func:`jaxcook.solvers.simplex.project`).
  Pooling the games is the agent's rule at the end of one game as long as all of them together.
* **play-style cluster**: the style counters (:func:`jaxcook.styles.features.step_counts`) summed over the
  participant's games form one style row, placed under a saved clustering of the 2019 players by
  :func:`jaxcook.styles.clusters.assign_clusters` (the people's per-layout normaliser, the clustering's PCA,
  the nearest k-means centre).

``eval/human_study.py --db`` feeds these to :func:`jaxcook.study.analysis.archetype_link`, beside the AA
agent's score with each participant.
"""

from __future__ import annotations

import dataclasses
import sqlite3
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.archetypes.playdata import STUDY_FEATURES, study_features
from jaxcook.env.types import NUM_EVENTS, Action
from jaxcook.solvers.simplex import project, simplex_projector
from jaxcook.study.config import Study, source_kind
from jaxcook.study.store import COMPLETED, StudyStoreError
from jaxcook.styles.clusters import assign_clusters
from jaxcook.styles.features import NUM_COUNTERS, StyleTable, raw_features, replayed_counts
from jaxcook.web import decode_states, open_readonly, read_game

#: recorded steps are padded to a multiple of this before the replay, so a few compiles serve any study
PAD = 1024


@dataclasses.dataclass(frozen=True)
class ParticipantPlay:
    """What one participant did over their study games, at their own seat of each game."""

    participant: int
    layout: str
    games: tuple[int, ...]  # the game ids, in the order played
    steps: int  # steps over those games
    events: np.ndarray  # float32 [NUM_EVENTS]: the simulator's events of their seat, summed
    counts: np.ndarray  # float32 [NUM_COUNTERS]: the style counters of their seat, summed
    stays: int = 0  # their STAY actions over those games (the AA agent's fifth alignment feature)

    @property
    def features(self) -> np.ndarray:
        """float32 [4]: the AA study's features (:data:`STUDY_FEATURES`) summed over the games."""
        return study_features(self.events)


def _study_games(con: sqlite3.Connection, study: Study, completed_only: bool) -> list[tuple[int, int]]:
    sql = ("SELECT sg.participant, sg.game, sp.status FROM study_games sg JOIN study_participants sp "
           "ON sp.participant = sg.participant WHERE sg.study = ? AND sg.practice = 0 AND sg.status = 'over' "
           "ORDER BY sg.participant, sg.position, sg.game")
    return [(r[0], r[1]) for r in con.execute(sql, (study.name,))
            if not completed_only or r[2] == COMPLETED]


def _replay(games: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """``(counters [G, 2, C], events [G, 2, E])`` of recorded games on one layout and rule set."""
    terrain = games[0].terrain
    states = [decode_states(game.states, terrain) for game in games]  # each game's clock from 0
    actions = [game.actions for game in games]
    segment = [np.full(len(game), g, np.int32) for g, game in enumerate(games)]
    pad = -sum(map(len, games)) % PAD
    if pad:  # repeated last state, dropped by its segment id
        states.append(jax.tree.map(lambda x: np.repeat(np.asarray(x)[-1:], pad, 0), states[-1]))
        actions.append(np.zeros((pad, 2), np.int32))
        segment.append(np.full(pad, len(games), np.int32))
    states = jax.tree.map(lambda *x: np.concatenate([np.asarray(v) for v in x]), *states)
    actions, segment = np.concatenate(actions), np.concatenate(segment)
    counts, events = replayed_counts(states, jnp.asarray(actions), jnp.asarray(segment), games[0].params,
                                     num_segments=len(games))
    return np.asarray(counts), np.asarray(events)


def participant_play(db: str | Path, study: Study, completed_only: bool = True) -> list[ParticipantPlay]:
    """Every participant's play over their finished study games (``completed_only``: only participants who
    finished the study), sorted by participant id. A human-human game counts for both participants, each at
    their own seat."""
    con = open_readonly(db)
    try:
        if con.execute("SELECT 1 FROM sqlite_master WHERE name = 'study_participants'").fetchone() is None:
            raise StudyStoreError(f"{db}: no study tables (not a study's database)")
        pairs = _study_games(con, study, completed_only)
        recorded = {g: read_game(con, g) for g in dict.fromkeys(g for _, g in pairs)}
    finally:
        con.close()
    by_rules = defaultdict(list)  # games that share a layout and rules replay in one call
    for game in recorded.values():
        if len(game):
            by_rules[(game.layout, game.config.get("rules", "2019"), game.config.get("cook_time", 20))].append(game)
    per_game = {}
    for games in by_rules.values():
        counts, events = _replay(games)
        per_game.update({game.id: (counts[i], events[i]) for i, game in enumerate(games)})
    out: dict[int, dict] = {}
    for p, g in pairs:
        game = recorded[g]
        if game.id not in per_game or p not in game.participants:
            continue
        seat = game.participants.index(p)
        acc = out.setdefault(p, {"layouts": set(), "games": [], "steps": 0,
                                 "events": np.zeros(NUM_EVENTS, np.float32),
                                 "counts": np.zeros(NUM_COUNTERS, np.float32), "stays": 0})
        acc["layouts"].add(game.layout)
        acc["games"].append(game.id)
        acc["steps"] += len(game)
        acc["counts"] += per_game[g][0][seat]
        acc["events"] += per_game[g][1][seat]
        acc["stays"] += int(np.sum(np.asarray(game.actions)[:, seat] == Action.STAY))
    plays = []
    for p in sorted(out):
        acc = out[p]
        if len(acc["layouts"]) > 1:
            raise StudyStoreError(f"participant {p} played on several layouts {sorted(acc['layouts'])}: their "
                                  "features would mix layouts")
        plays.append(ParticipantPlay(p, acc["layouts"].pop(), tuple(acc["games"]), acc["steps"], acc["events"],
                                     acc["counts"], acc["stays"]))
    return plays


def archetype_weights(plays: Sequence[ParticipantPlay], archetypes, horizon: int,
                      features: Sequence[str] | None = None, stays=None) -> np.ndarray:
    """float64 [P, K]: each participant's convex weights on the archetypes [K, 4] (the AA agent's alignment of
    their summed features scaled to ``horizon`` steps; with ``stays`` [K], the archetypes' STAY counts of a
    coop.json, their STAY actions too, as the AA agent places a partner). ``features``: the archetypes' feature
    names, checked against the AA study's."""
    if features is not None and tuple(features) != STUDY_FEATURES:
        raise ValueError(f"the archetypes are over features {list(features)}; the AA agent reads "
                         f"{list(STUDY_FEATURES)}")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if not plays:
        return np.zeros((0, np.asarray(archetypes).shape[0]))
    feats = np.stack([p.features for p in plays]).astype(np.float64)
    archetypes = np.asarray(archetypes, np.float64)
    if stays is not None:
        archetypes = np.concatenate([archetypes, np.asarray(stays, np.float64).reshape(-1, 1)], axis=1)
        feats = np.concatenate([feats, np.asarray([[p.stays] for p in plays], np.float64)], axis=1)
    steps = np.maximum(np.asarray([p.steps for p in plays], np.float64), 1.0)[:, None]
    proj = simplex_projector(archetypes, dtype=np.float32)
    scaled = jnp.asarray(feats * (horizon / steps), jnp.float32)
    return np.asarray(jax.jit(project)(proj, scaled), np.float64)


def style_table(plays: Sequence[ParticipantPlay], source: str = "study") -> StyleTable:
    """One style row per participant (their counters summed over their games; ``game`` = participant id)."""
    counts = np.stack([p.counts for p in plays]).astype(np.float32)
    return StyleTable(source=np.full(len(plays), source).astype(str), layout=np.asarray([p.layout for p in plays]),
                      game=np.asarray([p.participant for p in plays], np.int64), seat=np.zeros(len(plays), np.int8),
                      score=np.zeros(len(plays), np.float32), counts=counts, raw=np.asarray(raw_features(counts)))


def style_clusters(plays: Sequence[ParticipantPlay], clustering: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(cluster int [P], distance to its centre [P])`` of each participant under a saved style clustering
    (a ``clusters.json`` of ``cluster/styles.py`` or its folder)."""
    path = Path(clustering)
    if not (path / "clusters.json" if path.is_dir() else path).is_file():
        raise FileNotFoundError(f"{clustering}: no clusters.json (a clustering of cluster/styles.py)")
    return assign_clusters(path, style_table(plays))


def profile_rows(plays: Sequence[ParticipantPlay], weights=None, clusters=None) -> list[dict]:
    """The per-participant table: id, games, steps, the four features per ``horizon``-free game total, the
    weights ``w0..`` and the cluster (when given)."""
    rows = []
    for i, p in enumerate(plays):
        row = {"participant": p.participant, "layout": p.layout, "games": len(p.games), "steps": p.steps}
        row |= {f: float(v) for f, v in zip(STUDY_FEATURES, p.features)}
        if clusters is not None:
            row["cluster"] = int(clusters[i])
        if weights is not None:
            row |= {f"w{j}": float(w) for j, w in enumerate(weights[i])}
        rows.append(row)
    return rows


def study_coop(study: Study, agent: str) -> Path | None:
    """The ``coop.json`` behind the study's agent ``agent`` when it is an AA agent (its archetypes are the
    ones to weigh participants on), else ``None``."""
    by_name = {a.name: a for a in study.agents}
    if agent not in by_name:
        raise ValueError(f"no agent {agent!r} in the study {study.name!r}; agents: {list(by_name)}")
    try:
        kind, spec = source_kind(by_name[agent].source, study.root)
    except ValueError:
        return None
    if kind != "aa":
        return None
    path = Path(spec)
    return path if path.is_file() else path / "coop.json"
