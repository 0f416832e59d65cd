"""Agent sources: the one grammar for "which agent" (a partner of the play server, an agent of a study file), the
probe that finds what a source is on disk without loading it, and the loader that returns its policy, params and
env spec. The play server (:func:`jaxcook.web.load_partner`) and the study file (:mod:`jaxcook.study.config`) both
read sources through :class:`AgentSource`.

=========================================  ==========================================================================
``random``                                 uniformly random actions
``scripted`` / ``scripted:0.05``           the greedy scripted cook (random with probability epsilon, default 0.1)
``human``                                  a person's seat (a study's human-human game; nothing to load)
``zoo:fcp/cramped_room``                   a pretrained agent shipped with jaxcook (:mod:`jaxcook.zoo`)
``runs/selfplay_cramped_room``             a run (``population/``): the final checkpoint of its first seed
``runs/fcp_cramped_room``                  an FCP run of ``train/fcp.py``: the stage-2 agent
``runs/.../population/seed1_ckpt3.ckpt``   one checkpoint (PPO network, or BC model by its metadata)
``runs/bc/cramped_room/train``             a BC model directory of ``train/bc.py`` (``model.ckpt``), played with
                                           the reference's "unstuck" rule
``runs/coop/coop.json`` (or its dir)       the AA agent of ``train/coop.py`` (its carry is kept per game)
=========================================  ==========================================================================

    src = AgentSource.parse("runs/fcp_cramped_room")   # the kind, from the disk; nothing loaded
    agent = src.load()                                 # .policy, .params, .env (EnvSpec), .layout, .description
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax

from jaxcook.agents.loading import PolicyLoadError, env_spec, load_policies
from jaxcook.agents.policy import BCPolicy, NetworkPolicy, RandomPolicy, ScriptedPolicy
from jaxcook.agents.rundir import RunDir
from jaxcook.archetypes.agent import DEFAULT_RULE
from jaxcook.archetypes.coop import CoopModelMissing, coop_model_path, load_aa_agent
from jaxcook.env import EnvSpec
from jaxcook.env.layouts import LayoutError
from jaxcook.human.bc import load_bc
from jaxcook.io.checkpoints import CheckpointError, read_metadata
from jaxcook.zoo import PREFIX as ZOO_PREFIX
from jaxcook.zoo import ZooError, locate
from jaxcook.zoo import load as load_zoo

#: what a source is, as found on disk (:meth:`AgentSource.parse`)
SOURCE_KINDS = ("random", "scripted", "aa", "run", "fcp", "bc", "checkpoint", "human", "zoo")
HUMAN = "human"


class SourceError(ValueError):
    """A source that is not one of the grammar's, or that cannot be found or loaded; the message says why."""


@dataclasses.dataclass(frozen=True)
class LoadedAgent:
    """A source, loaded: a policy (static, hashable), its params, the env it was trained in (None: it plays any)."""

    kind: str  # "random", "scripted", "ppo", "bc", "aa"
    policy: Any
    params: Any = dataclasses.field(compare=False, hash=False, repr=False)
    env: EnvSpec | None = None
    description: str = ""

    @property
    def layout(self) -> str | None:
        return None if self.env is None else self.env.layout


@dataclasses.dataclass(frozen=True)
class AgentSource:
    """One source: its ``kind`` (:data:`SOURCE_KINDS`), ``spec`` (builtins and zoo names as written; paths as
    given, or absolute where :meth:`parse` had a ``root``), and, for files, ``path`` (what to open: the
    checkpoint, the ``coop.json``, the run directory)."""

    kind: str
    spec: str
    path: Path | None = None
    epsilon: float = 0.1  # the scripted cook's

    @classmethod
    def parse(cls, source: str, root: str | Path | None = None) -> AgentSource:
        """The source ``source`` is, found on disk without loading it. Relative paths are relative to ``root`` (and
        ``spec`` becomes absolute), or to the working directory (``root=None``: ``spec`` as written)."""
        if not isinstance(source, str) or not source:
            raise SourceError("a partner spec must be a non-empty string")
        if source in ("random", HUMAN):
            return cls(source, source)
        if source.startswith(ZOO_PREFIX):
            try:
                locate(source)
            except ZooError as e:
                raise SourceError(str(e)) from None
            return cls("zoo", source)
        head, _, arg = source.partition(":")
        if head == "scripted":
            return cls("scripted", source, epsilon=_epsilon(arg))
        path = Path(source).expanduser()
        if root is not None:
            path = (path if path.is_absolute() else Path(root) / path).resolve()
        spec = source if root is None else str(path)
        if path.is_file() and path.suffix == ".json":
            _check_coop(path)
            return cls("aa", spec, path)
        if path.is_file():
            if path.stat().st_size == 0:
                raise SourceError(f"{path} is an empty file, not a checkpoint")
            return cls("checkpoint", spec, path)
        if path.is_dir():
            return _directory(path, spec)
        where = "" if root is None else f" (relative to {root})"
        raise SourceError(f"{source}: no such file or directory{where}, and not 'random', 'scripted[:EPS]' or "
                          f"'{ZOO_PREFIX}KIND/LAYOUT'")

    def load(self, aa_rule: str = DEFAULT_RULE) -> LoadedAgent:
        """The policy, its params and its env spec (errors of the files as :class:`SourceError`)."""
        try:
            return self._load(aa_rule)
        except SourceError:
            raise
        except (CheckpointError, PolicyLoadError, LayoutError, KeyError, ValueError, OSError) as e:
            raise SourceError(str(e)) from None

    def _load(self, aa_rule: str) -> LoadedAgent:
        if self.kind == "random":
            return LoadedAgent("random", RandomPolicy(), (), None, "uniformly random moves")
        if self.kind == "scripted":
            return LoadedAgent("scripted", ScriptedPolicy(epsilon=self.epsilon), (), None,
                               f"scripted greedy cook (random {self.epsilon:.0%} of the time)")
        if self.kind == HUMAN:
            raise SourceError("'human' is a person's seat, not a policy to load")
        if self.kind == "zoo":
            return _from_zoo(self.spec)
        if self.kind == "aa":
            return _from_coop(self.path if self.path.suffix == ".json" else self.path / "coop.json", aa_rule)
        return _from_checkpoint(self.checkpoint())

    def checkpoint(self) -> Path:
        """The checkpoint a checkpoint-backed source plays: the file, ``model.ckpt`` of a BC directory, the first
        seed's final checkpoint of a run (of an FCP run's stage 2)."""
        if self.kind == "checkpoint":
            return self.path
        if self.kind == "bc":
            return self.path / "model.ckpt"
        if self.kind in ("run", "fcp"):
            run = RunDir(self.path / "stage2" if self.kind == "fcp" else self.path)
            return run.checkpoint_paths(final_only=True)[0]  # sorted by (seed, checkpoint): the first seed's
        raise SourceError(f"{self.spec}: a {self.kind} source has no checkpoint")


def _epsilon(arg: str) -> float:
    if not arg:
        return 0.1
    try:
        eps = float(arg)
    except ValueError:
        raise SourceError(f"scripted:EPSILON needs a number, got {arg!r}") from None
    if not 0.0 <= eps <= 1.0:
        raise SourceError(f"scripted:EPSILON must be in [0, 1], got {arg}")
    return eps


def _directory(path: Path, spec: str) -> AgentSource:
    if (path / "coop.json").is_file():
        _check_coop(path / "coop.json")
        return AgentSource("aa", spec, path)
    if (path / "model.ckpt").is_file():
        return AgentSource("bc", spec, path)
    if (path / "stage2" / "population").is_dir():
        if not RunDir(path / "stage2").has_checkpoints():
            raise SourceError(f"{path}: an FCP run with no checkpoints in stage2/population/")
        return AgentSource("fcp", spec, path)
    if (path / "population").is_dir():
        if not RunDir(path).has_checkpoints():
            raise SourceError(f"{path}: a run with no checkpoints (seed*_ckpt*.ckpt) in population/")
        return AgentSource("run", spec, path)
    raise SourceError(f"{path} is a directory, but not a run (population/), an FCP run (stage2/), a BC model "
                      "(model.ckpt) or an AA agent (coop.json)")


def _check_coop(path: Path) -> None:
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SourceError(f"{path}: not a readable coop.json ({e})") from None
    models = d.get("models") if isinstance(d, dict) else None
    if not isinstance(models, list) or not models or not isinstance(d.get("archetypes"), list):
        raise SourceError(f"{path} is not a coop.json of train/coop.py (no 'models' and 'archetypes')")
    for i, m in enumerate(models):
        model = m.get("model") if isinstance(m, dict) else None
        if not isinstance(model, str):
            raise SourceError(f"{path}: models[{i}].model is {model!r}, not a path")
        try:  # where load_aa_agent will open it (jaxcook.archetypes.coop.coop_model_path)
            coop_model_path(path, model)
        except CoopModelMissing as e:
            raise SourceError(f"{path}: models[{i}].model {model!r} is not a file {e.looked}") from None


def _from_checkpoint(path: Path) -> LoadedAgent:
    meta = read_metadata(path)
    if meta.get("kind") == "bc":
        network, params, meta = load_bc(path)
        desc = f"behaviour-cloned human model ({meta['layout']}, {meta.get('split', '?')} split)"
        return LoadedAgent("bc", BCPolicy(network, obs=meta["obs"], stuck_time=3), params, env_spec(meta), desc)
    _, stacked, network, meta = load_policies([path])
    params = jax.tree.map(lambda x: x[0], stacked)
    desc = f"PPO agent ({meta.get('kind', 'selfplay')}, {meta['layout']}, {meta.get('env_steps', 0):,} env steps)"
    return LoadedAgent("ppo", NetworkPolicy(network, meta["obs"]), params, env_spec(meta), desc)


def _from_coop(path: Path, aa_rule: str) -> LoadedAgent:
    d = json.loads(path.read_text())
    agent, params = load_aa_agent(path, rule=aa_rule)
    spec = env_spec(read_metadata(coop_model_path(path, d["models"][0]["model"])))
    desc = f"archetypal-analysis agent ({agent.num_models} cooperative models, rule {aa_rule!r})"
    return LoadedAgent("aa", agent, params, spec, desc)


def _from_zoo(spec: str) -> LoadedAgent:
    try:
        agent = load_zoo(spec)
    except ZooError as e:
        raise SourceError(str(e)) from None
    kind = "bc" if isinstance(agent.policy, BCPolicy) else "ppo"
    score = agent.card.get("scores", {})
    extra = f"; self-play {score['self_play']:.0f}" if score.get("self_play") is not None else ""
    return LoadedAgent(kind, agent.policy, agent.params, agent.env,
                       f"zoo agent: {agent.description} ({agent.layout}{extra})")


__all__ = ["SOURCE_KINDS", "HUMAN", "AgentSource", "LoadedAgent", "SourceError"]
