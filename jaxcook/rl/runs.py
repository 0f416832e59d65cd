"""Training jobs as resumable runs: a population of seeds trained together, saved in a run directory.

A run directory holds ``run.json`` (the config and seeds), ``train_state.ckpt`` (every seed's full training
state and the metrics so far, rewritten atomically after each chunk of updates: an interrupt loses at most one
chunk), the kept checkpoints ``population/seed{S}_ckpt{K}.ckpt`` (params + metadata: layout, rules, config,
seed, update, env steps, evaluation return) and ``learning_curve.png``.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.play import play_games
from jaxcook.agents.rundir import RunDir
from jaxcook.env import EnvSpec
from jaxcook.env.types import EVENT_TYPES
from jaxcook.io.checkpoints import CheckpointError, load_checkpoint, read_metadata, save_checkpoint
from jaxcook.rl.chunks import SplitChunk
from jaxcook.rl.compile_ahead import compile_ahead, compile_run_ahead
from jaxcook.rl.distributed import LocalCoordinator, to_host
from jaxcook.rl.distributed import coordinator as default_coordinator
from jaxcook.rl.ppo import PartnerSpec, PPOConfig, make_trainer, program_options
from jaxcook.rl.sharding import replicate, replicated_sharding, shard_train_state


class RunError(ValueError):
    """A run directory that cannot be used as asked (other config, already finished, ...)."""


def config_dict(config: PPOConfig) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()}


# fields added since runs were first saved, at the value every run saved before them trained with (where that
# is not the field's default)
_BEFORE_FIELD = {"shuffle": "samples"}


def _with_defaults(d: dict) -> dict:
    """A saved config dict with fields added since it was written filled in: at the value runs trained with
    before the field existed (``_BEFORE_FIELD``), else at the default."""
    return {**config_dict(PPOConfig()), **_BEFORE_FIELD, **d}


def _run_identity(old: dict) -> dict:
    """A saved ``run.json`` as this version writes it: config fields added since filled in (``_with_defaults``),
    and the env spec (stored since it was introduced) derived from the config where the run predates it."""
    old = {**old, "config": _with_defaults(old.get("config", {}))}
    if "env" not in old:
        old["env"] = EnvSpec.from_metadata({"config": old["config"]}).to_dict()
    return old


@dataclasses.dataclass
class RunResult:
    config: PPOConfig
    seeds: list[int]
    params: object  # final params, stacked over seeds
    checkpoints: dict  # (seed, k) -> params
    checkpoint_paths: dict  # (seed, k) -> Path
    metrics: dict  # name -> [S, U] arrays
    network: object
    evaluations: dict = dataclasses.field(default_factory=dict)  # (seed, k) -> the checkpoint's eval_return_mean
    eval_games: int = 0  # games behind each evaluation (self-play runs; 1 = the training return of partner runs)
    wall_seconds: float = 0.0  # training wall clock over every session of the run, compile included
    updates_done: int = 0
    kind: str = "selfplay"
    run_dir: Path | None = None
    partner: bool = False  # trained against a partner population (its evaluations are training returns)
    session_updates: int = 0  # updates trained by this call

    @property
    def finished(self) -> bool:
        return self.updates_done >= self.config.num_updates


def _plot_curve(path: Path, metrics: dict, seeds: Sequence[int], config: PPOConfig, title: str):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # plots are optional (pip install 'jaxcook[viz]')
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    steps = metrics["env_steps"]
    for i, seed in enumerate(seeds):
        ax.plot(steps[i] / 1e6, metrics["episode_return"][i], label=f"seed {seed}", lw=1.2)
    for u in config.checkpoint_updates:
        ax.axvline((u + 1) * config.steps_per_update / 1e6, color="0.8", lw=0.8, ls="--")
    ax.set_xlabel("env steps (millions)")
    ax.set_ylabel("sparse return per 400-step game")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def duration(seconds: float) -> str:
    """``42s``, ``3m10s``, ``1h05m``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def progress_line(kind: str, done: int, config: PPOConfig, metrics: dict, partner: bool, rate: float,
                  elapsed: float, left: float) -> str:
    """One update's line: where the run is, which return it shows, its speed and the time left."""
    rets = " ".join(f"{r:.1f}" for r in metrics["episode_return"][:, -1])
    if not partner:
        what = "self-play training games"
    elif config.self_play_mix[1] > 0:
        what = f"training games with the partners, {float(metrics['self_play_chance'][0, -1]):.0%} with itself"
    else:
        what = "training games with the partners"
    return (f"[{kind}] update {done}/{config.num_updates} | {done * config.steps_per_update:,}/"
            f"{config.num_updates * config.steps_per_update:,} env steps | return per seed {rets} (sparse, each env's "
            f"last finished game: {what}) | {rate:,.0f} env-steps/s | {duration(elapsed)} elapsed, "
            f"~{duration(left)} left")


def _open_run(run_dir: Path, meta: dict, config: PPOConfig, seeds: list[int], allow_finished: bool,
              processes: int) -> dict:
    """The lead's look at the run directory: refuse another run, a finished one (unless allowed) or a resume over
    another process count; then write ``run.json``. Nothing is written before every check has passed."""
    rd = RunDir(run_dir)
    if rd.run_file.exists():
        old = _run_identity(rd.read_run())
        if old != meta:
            diff = sorted(k for k in set(old["config"]) | set(meta["config"])
                          if old["config"].get(k) != meta["config"].get(k))
            raise RunError(f"{run_dir} holds another run (config differs in {diff or ['seeds/kind/partner']}); "
                           "use a new --run-dir, or the same settings to resume")
    state_file = rd.state_file
    out = {"finished": False, "resume": False, "wall_seconds": 0.0}
    if state_file.exists():
        saved = read_metadata(state_file)
        if _with_defaults(saved.get("config", {})) != meta["config"] or saved.get("seeds") != seeds:
            raise RunError(f"{state_file}: saved training state is for another config or seeds")
        out["finished"] = int(saved.get("updates_done", -1)) >= config.num_updates
        out["wall_seconds"] = float(saved.get("wall_seconds", 0.0))
        if out["finished"] and not allow_finished:
            raise RunError(f"{run_dir} is a finished run ({config.num_updates}/{config.num_updates} updates); its "
                           "checkpoints are in population/. Use a new --run-dir to train again")
        saved_processes = int(saved.get("processes", 1))
        if not out["finished"] and saved_processes != processes:
            raise RunError(f"{state_file} was saved by a run over {saved_processes} process(es), at update "
                           f"{saved.get('updates_done')}/{config.num_updates}; resume it over {saved_processes} "
                           f"(this is {processes}), or use a new --run-dir (a run is reproducible on the layout "
                           "it started with)")
        out["resume"] = not out["finished"]
    rd.write_run(meta)
    return out


def _quiet(_: str) -> None:
    pass


def seed_keys(seeds: Sequence[int]) -> np.ndarray:
    """``jnp.stack([jax.random.PRNGKey(s) for s in seeds])``, built on the host: with the default threefry keys a
    seed ``0 <= s < 2**31`` is the key ``[0, s]``, so a run's first moments compile no eager ops for its keys (a few
    tenths of a second); other key implementations or seeds go through ``jax.random``."""
    seeds = [int(s) for s in seeds]
    if jax.config.jax_default_prng_impl == "threefry2x32" and all(0 <= s < 2**31 for s in seeds):
        return np.stack([np.zeros(len(seeds), np.uint32), np.asarray(seeds, np.uint32)], axis=-1)
    return np.asarray(jnp.stack([jax.random.PRNGKey(s) for s in seeds]))


def even_chunk(num_updates: int, chunk_updates: int) -> int:
    """Updates per chunk: the largest divisor of ``num_updates`` in ``[chunk_updates / 2, chunk_updates]``, so every
    chunk is one compiled program (a shorter last chunk would compile another); ``chunk_updates`` if none is."""
    for k in range(min(chunk_updates, num_updates), 0, -1):
        if 2 * k < chunk_updates:
            break
        if num_updates % k == 0:
            return k
    return chunk_updates


def _build_programs(config: PPOConfig, partner: PartnerSpec | None, eval_games: int, one_device: bool):
    """The run's jitted programs: (vmapped init, trainer, network, chunk driver, self-play evaluation).
    ``one_device``: the chunk driver's outputs come out committed to the one device's mesh, as
    :func:`~jaxcook.rl.sharding.shard_train_state` put the state in (so the next chunk does not compile again);
    otherwise nothing is pinned (a run over several devices makes its own driver from the trainer once it has
    placed the state: :meth:`Run.start`)."""
    trainer = make_trainer(config, partner)
    init, network = trainer.init, trainer.network
    chunk_v = SplitChunk(trainer, config, replicated_sharding() if one_device else None)
    env, env_params = config.env_spec.env(), config.env_spec.params()
    eval_fn = jax.jit(jax.vmap(lambda p, k: play_games(env, env_params, network, p, network, p, k, eval_games, 0,
                                                       horizon=config.horizon)))
    return jax.jit(jax.vmap(init), compiler_options=program_options("init")), trainer, network, chunk_v, eval_fn


__all__ = ["RunError", "RunResult", "SplitChunk", "compile_ahead", "compile_run_ahead", "even_chunk", "load_population",
           "seed_keys", "train_curve", "train_population"]

_cached_programs = functools.lru_cache(maxsize=8)(_build_programs)


def _programs(config: PPOConfig, partner: PartnerSpec | None, eval_games: int, one_device: bool):
    """:func:`_build_programs`, the same functions for the same (hashable) arguments within a process: a run of a
    config trained before in this process (another seed set, a resume, the next model of a study) is neither
    traced nor compiled again."""
    try:
        hash((config, partner))
    except TypeError:  # a partner policy holding unhashable data: build afresh
        return _build_programs(config, partner, eval_games, one_device)
    return _cached_programs(config, partner, eval_games, one_device)


def train_curve(config: PPOConfig, seeds: Sequence[int], *, chunk_updates: int = 10,
                stop_env_steps: int | None = None, on_chunk: Callable[[dict], None] | None = None) -> dict:
    """Train ``seeds`` together with :func:`train_population`'s programs, compiled as it compiles them, without
    its run directory, evaluations and plots, and return the training curve: ``env_steps`` and ``wall_s`` (seconds
    since the programs were built, compile included) per update, ``returns`` ``[updates][seeds]``. Stops after the
    chunk that reaches ``stop_env_steps`` (the config's budget, and so its schedules, unchanged); ``on_chunk`` gets
    the curve so far after every chunk. For benchmarks of time and env steps to competence."""
    seeds = [int(s) for s in seeds]
    t0 = time.perf_counter()
    init_v, _, _, step, _ = _programs(config, None, 1, jax.device_count() == 1)
    keys = seed_keys(seeds)
    ahead = compile_run_ahead(step, jax.eval_shape(init_v, keys))
    ts, _ = shard_train_state(init_v(keys), len(seeds), config.num_envs)
    n = even_chunk(config.num_updates, chunk_updates)
    curve: dict = {"env_steps": [], "returns": [], "wall_s": []}
    done = 0
    while done < config.num_updates and (stop_env_steps is None or done * config.steps_per_update < stop_env_steps):
        k = min(n, config.num_updates - done)
        ts, m, _ = step(ts, k, None)
        r = to_host(m["episode_return"])  # [seeds, k]: the chunk's updates, timed at its end (when they arrive)
        now = time.perf_counter() - t0
        for i in range(k):
            done += 1
            curve["env_steps"].append(done * config.steps_per_update)
            curve["returns"].append(r[:, i].tolist())
            curve["wall_s"].append(now)
        if on_chunk is not None:
            on_chunk(curve)
    ahead.join()
    return curve | {"total_wall_s": time.perf_counter() - t0}


def train_population(
    config: PPOConfig,
    seeds: Sequence[int],
    run_dir: str | Path,
    *,
    partner: PartnerSpec | None = None,
    partner_params=None,
    chunk_updates: int = 25,
    eval_games: int = 32,
    allow_finished: bool = False,
    log: Callable[[str], None] = print,
    title: str = "self-play PPO",
    kind: str = "selfplay",
    shard: bool = True,
    partner_info: dict | None = None,
    max_updates: int | None = None,
    init_params=None,
    init_info: dict | None = None,
    coordinator: LocalCoordinator | None = None,
) -> RunResult:
    """Train one PPO learner per seed (vmapped together), resuming from ``run_dir`` if it holds this run: a
    :class:`Run`'s phases in order (open or resume, train the budget chunk by chunk, the kept checkpoints).

    ``partner_info`` (JSON-able) names the partners (e.g. BC model files and digests): it is part of the run's
    identity (a resume with other partners is refused) and is copied into every checkpoint's metadata.
    ``max_updates``: train at most this many updates in this call, then save and return (the run is resumed by
    the same call; ``result.finished`` says whether it is done). ``init_params`` (stacked over seeds, the config's
    network) start the learners from trained params instead of a fresh init (a fine-tune; the optimiser starts
    afresh); ``init_info`` (JSON-able, e.g. the checkpoint it came from) is part of the run's identity, as
    ``partner_info`` is.

    ``coordinator``: how the processes agree (default: :func:`~jaxcook.rl.distributed.coordinator`, nothing on one
    process). In a ``jax.distributed`` run every process calls this with the same arguments (checked): the state
    is sharded across the devices of all processes, and process 0 alone reads and writes ``run_dir`` and logs
    (see :mod:`jaxcook.rl.distributed`)."""
    run = Run(config, seeds, run_dir, partner=partner, partner_params=partner_params, chunk_updates=chunk_updates,
              eval_games=eval_games, allow_finished=allow_finished, log=log, title=title, kind=kind, shard=shard,
              partner_info=partner_info, max_updates=max_updates, init_params=init_params, init_info=init_info,
              coordinator=coordinator)
    run.open()
    run.start()
    run.train()
    return run.result()


class Run:
    """A training run in phases: :meth:`open` (check the arguments, agree across processes, open or refuse the run
    directory), :meth:`start` (the programs, compiled ahead; init, warm start or resume; placement), :meth:`train`
    (the budget, chunk by chunk: each chunk's checkpoints, metrics, state and curve saved by the lead), and
    :meth:`result` (every kept checkpoint, this session's and earlier ones'). The processes agree through one
    injected coordinator; the run directory's files are :class:`~jaxcook.agents.rundir.RunDir`'s."""

    def __init__(self, config: PPOConfig, seeds: Sequence[int], run_dir: str | Path, *, partner=None,
                 partner_params=None, chunk_updates: int = 25, eval_games: int = 32, allow_finished: bool = False,
                 log: Callable[[str], None] = print, title: str = "self-play PPO", kind: str = "selfplay",
                 shard: bool = True, partner_info: dict | None = None, max_updates: int | None = None,
                 init_params=None, init_info: dict | None = None, coordinator: LocalCoordinator | None = None):
        self.config, self.seeds, self.run_dir, self.rd = config, [int(s) for s in seeds], Path(run_dir), RunDir(run_dir)
        self.partner, self.partner_params, self.chunk_updates, self.eval_games = (partner, partner_params,
                                                                                  chunk_updates, eval_games)
        self.allow_finished, self.title, self.kind, self.shard = allow_finished, title, kind, shard
        self.partner_info, self.max_updates, self.init_params, self.init_info = (partner_info, max_updates,
                                                                                 init_params, init_info)
        self.coord = coordinator or default_coordinator()
        self.log = log if self.coord.lead else _quiet
        self.metrics: dict = {}
        self.ckpt_paths: dict = {}
        self.ahead = None

    # -- phase 1: open or resume ------------------------------------------------------------------------------
    def open(self) -> None:
        """Check the arguments, agree on them across processes, and let the lead open the run directory (refusing
        another run, a finished one unless allowed, a resume over another process count)."""
        seeds, config = self.seeds, self.config
        if not seeds or len(set(seeds)) != len(seeds):
            raise RunError(f"seeds must be one or more distinct integers, got {seeds}")
        if self.max_updates is not None and self.max_updates < 1:
            raise RunError(f"max_updates is >= 1 (or None: to the end), got {self.max_updates}")
        meta = {"config": config_dict(config), "seeds": seeds, "kind": self.kind, "env": config.env_spec.to_dict()}
        if self.partner_info is not None:
            meta["partner"] = self.partner_info
        if self.init_info is not None:
            meta["init"] = self.init_info
        self.meta = meta
        self.coord.agree({"run": meta, "chunk_updates": self.chunk_updates, "eval_games": self.eval_games,
                          "shard": self.shard, "allow_finished": self.allow_finished, "max_updates": self.max_updates,
                          "partner": self.partner is not None, "jax": jax.__version__},
                         f"the run ({self.run_dir.name})")
        processes = self.coord.processes
        self.opened = self.coord.on_lead(
            lambda: _open_run(self.run_dir, meta, config, seeds, self.allow_finished, processes), RunError)
        self.finished = self.opened["finished"]

    # -- phase 2: programs, init, resume, placement ---------------------------------------------------------
    def start(self) -> None:
        """Build (or reuse) the programs, compile the update ahead while init runs, start the learners (a warm start's
        params, or the saved state of a resume), and place the state on the devices."""
        config, seeds, finished = self.config, self.seeds, self.finished
        self.one_device = self.shard and not finished and jax.device_count() == 1  # shard_train_state's "none"
        init_v, trainer, self.network, chunk_plain, self.eval_fn = _programs(config, self.partner, self.eval_games,
                                                                             self.one_device)
        init_keys = seed_keys(seeds)
        self.eval_keys = seed_keys([1000 + s for s in seeds]) if self.partner is None else None
        if not finished and self.coord.processes == 1:  # the update and evaluation compile while init compiles, runs
            shapes = jax.eval_shape(init_v, init_keys)
            evaluation = [(self.eval_fn, shapes.params, self.eval_keys)] if self.partner is None else []
            several = self.shard and not self.one_device  # its driver is made once the state is placed
            self.ahead = compile_run_ahead(None if several else chunk_plain, shapes, self.partner_params, evaluation)
        ts = init_v(init_keys)
        if self.init_params is not None:  # a fine-tune: the learners start from these params (Adam's state: zeros)
            ts = _warm_start(ts, self.init_params, len(seeds))
        ts, self.done = self._resume(ts)
        if self.shard and not finished:
            ts, how = shard_train_state(ts, len(seeds), config.num_envs)
            self.partner_params = replicate(self.partner_params)
            if how != "none":
                over = f" ({self.coord.processes} processes)" if self.coord.processes > 1 else ""
                self.log(f"sharding over {jax.device_count()} devices{over} by {how}")
        placed = jax.tree.map(lambda x: x.sharding, ts) if self.shard and not finished else None
        self.chunk = chunk_plain if placed is None or self.one_device else SplitChunk(trainer, config, placed)
        self.ts = ts

    def _resume(self, ts) -> tuple:
        """``(state, updates done)``: a finished run's metrics, a resumed run's saved state and metrics (the lead
        reads them, every process gets them), or the fresh state at update 0."""
        if not (self.finished or self.opened["resume"]):
            return ts, 0
        loaded: dict = {}
        template = jax.device_get(ts)

        def load():  # the lead: the saved state (to resume) and the metrics so far
            if self.opened["resume"]:
                loaded["ts"], _ = load_checkpoint(self.rd.state_file, template=template)
            done = int(np.asarray(loaded["ts"].update)[0]) if self.opened["resume"] else self.config.num_updates
            loaded["metrics"] = {}
            if self.rd.metrics_file.exists():  # written before the state: may be one chunk ahead after an interrupt
                loaded["metrics"] = {k: np.asarray(v)[:, :done]
                                     for k, v in load_checkpoint(self.rd.metrics_file)[0].items()}
            return done

        done = self.coord.on_lead(load, RunError)
        self.metrics = self.coord.broadcast(loaded.get("metrics"))
        if self.finished:  # only its kept checkpoints are needed (the optimiser state's layout may be older)
            self.log(f"{self.run_dir} is finished: using its kept checkpoints")
            return ts, done
        self.log(f"resuming {self.run_dir} at update {done}/{self.config.num_updates}")
        return self.coord.broadcast(loaded.get("ts"), template=template), done

    # -- phase 3: the budget, chunk by chunk ----------------------------------------------------------------
    def train(self) -> int:
        """Train up to the budget (``max_updates`` of this call, or to the end), chunk by chunk, saving after each;
        returns the updates trained in this call."""
        config = self.config
        per_chunk = even_chunk(config.num_updates, self.chunk_updates)
        t0, done0, warm = time.time(), self.done, None  # warm: (time, updates) after this session's first chunk
        budget = config.num_updates if self.max_updates is None else min(config.num_updates,
                                                                         self.done + self.max_updates)
        while self.done < budget:
            k = min(per_chunk, budget - self.done)
            self.ts, m, ck = self.chunk(self.ts, k, self.partner_params)
            m, ck, host_ts = self.coord.to_host((m, ck, self.ts))
            self.metrics = {name: np.concatenate([self.metrics[name], v], axis=1) if name in self.metrics else v
                            for name, v in m.items()}
            self.done += k
            wall = self.opened["wall_seconds"] + time.time() - t0
            save = lambda ck=ck, h=host_ts, w=wall: self._save_chunk(ck, h, w)
            for seed, j, path in self.coord.on_lead(save, RunError):
                self.ckpt_paths[(seed, j)] = Path(path)
            now = time.time()
            rate = (self.done - done0) * config.steps_per_update * len(self.seeds) / max(now - t0, 1e-9)
            per_update = (now - warm[0]) / (self.done - warm[1]) if warm else (now - t0) / (self.done - done0)
            warm = warm or (now, self.done)
            self.log(progress_line(self.kind, self.done, config, self.metrics, self.partner is not None, rate,
                                   now - t0, per_update * (config.num_updates - self.done)))
        self.wall = self.opened["wall_seconds"] + (time.time() - t0 if self.done > done0 else 0.0)
        if self.ahead is not None:
            self.ahead.join()
        self.session_updates = self.done - done0
        return self.session_updates

    def _save_chunk(self, ck, host_ts, wall: float) -> list:
        """The lead, after a chunk: its kept checkpoints (evaluated), then the metrics, the state and the curve."""
        config, seeds, rd, meta = self.config, self.seeds, self.rd, self.meta
        written = []
        for j in np.nonzero(np.asarray(ck["mask"][0]))[0]:
            params_j = jax.tree.map(lambda x, j=j: x[:, j], ck["params"])
            update = int(ck["update"][0, j])
            if self.partner is None:
                returns = np.asarray(self.eval_fn(params_j, self.eval_keys))
            else:
                returns = np.asarray(self.metrics["episode_return"][:, update])[:, None]
            for i, seed in enumerate(seeds):
                path = rd.checkpoint(seed, int(j))
                save_checkpoint(path, jax.tree.map(lambda x, i=i: x[i], params_j), {
                    "kind": self.kind, "layout": config.layout, "rules": config.rules, "obs": config.obs,
                    "network": config.network, "hidden": list(config.hidden), "config": meta["config"],
                    "env": meta["env"],
                    "seed": seed, "checkpoint": int(j), "update": update + 1,
                    "env_steps": (update + 1) * config.steps_per_update,
                    "eval_return_mean": float(returns[i].mean()), "eval_games": int(returns.shape[1]),
                    **({"partner": self.partner_info} if self.partner_info is not None else {}),
                    **_biased_meta(host_ts, i),
                })
                written.append([seed, int(j), str(path)])
        save_checkpoint(rd.metrics_file, self.metrics, {"updates_done": self.done})
        save_checkpoint(rd.state_file, host_ts, {"config": meta["config"], "seeds": seeds, "updates_done": self.done,
                                                 "processes": self.coord.processes, "devices": jax.device_count(),
                                                 "wall_seconds": wall})
        _plot_curve(rd.curve_file, self.metrics, seeds, config, self.title)
        return written

    # -- phase 4: the kept checkpoints ------------------------------------------------------------------------
    def result(self) -> RunResult:
        """Every kept checkpoint of the run (the lead reads them, every process gets them), and the trained params:
        the state's, or for a finished run each seed's final checkpoint."""
        seeds, lead = self.seeds, self.coord.lead
        template = jax.tree.map(lambda x: np.zeros(x.shape[1:], x.dtype), self.ts.params)
        loaded: dict = {}

        def load_kept():  # the lead: every kept checkpoint of the run, from this session and earlier ones
            paths = {**self.rd.kept(seeds), **self.ckpt_paths}
            loaded["kept"], evals, games = [], [], 0
            for key in sorted(paths):
                try:
                    params, ck_meta = load_checkpoint(paths[key], template=template,
                                                      expect={"layout": self.config.layout})
                except CheckpointError as e:
                    raise RunError(f"kept checkpoint unusable: {e}") from None
                loaded["kept"].append(params)
                evals.append(ck_meta.get("eval_return_mean"))
                games = int(ck_meta.get("eval_games", 0))
            return {"keys": [list(k) for k in sorted(paths)], "paths": [str(paths[k]) for k in sorted(paths)],
                    "evals": evals, "games": games}

        kept = self.coord.on_lead(load_kept, RunError)
        keys = [tuple(k) for k in kept["keys"]]
        checkpoints = {}
        if keys:
            stacked = self.coord.broadcast(
                jax.tree.map(lambda *x: np.stack(x), *loaded["kept"]) if lead else None,
                template=jax.tree.map(lambda x: np.zeros((len(keys),) + x.shape, x.dtype), template))
            checkpoints = {key: jax.tree.map(lambda x, i=i: x[i], stacked) for i, key in enumerate(keys)}
        return RunResult(config=self.config, seeds=seeds, params=self._final_params(checkpoints),
                         checkpoints=checkpoints, checkpoint_paths={k: Path(p) for k, p in zip(keys, kept["paths"])},
                         metrics=self.metrics, network=self.network, evaluations=dict(zip(keys, kept["evals"])),
                         eval_games=kept["games"], wall_seconds=self.wall, updates_done=self.done, kind=self.kind,
                         run_dir=self.run_dir, partner=self.partner is not None, session_updates=self.session_updates)

    def _final_params(self, checkpoints: dict):
        if not self.finished:
            return self.ts.params if self.coord.processes == 1 else self.coord.to_host(self.ts.params)
        # the final kept checkpoint of each seed stands for the trained params
        last = max(j for (_, j) in checkpoints) if checkpoints else None
        if last is None or any((seed, last) not in checkpoints for seed in self.seeds):
            raise RunError(f"{self.run_dir} is finished but its final checkpoints are missing from population/")
        return jax.tree.map(lambda *x: jnp.stack(x), *[checkpoints[(seed, last)] for seed in self.seeds])


def _biased_meta(host_ts, i: int) -> dict:
    """A biased (HSP) learner's event weights for its checkpoints' metadata (``{}`` for an ordinary run)."""
    if not jax.tree.leaves(host_ts.event_weights):
        return {}
    w = np.asarray(host_ts.event_weights)[i]
    return {"event_weights": {EVENT_TYPES[e]: float(w[e]) for e in np.nonzero(w)[0]}}


def _warm_start(ts, init_params, seeds: int):
    """``ts`` with its params replaced by ``init_params`` (stacked over ``seeds``), checked leaf by leaf."""
    want = jax.tree.structure(ts.params)
    if jax.tree.structure(init_params) != want:
        raise RunError("init_params are not params of this config's network (another architecture)")
    for a, b in zip(jax.tree.leaves(ts.params), jax.tree.leaves(init_params)):
        if np.shape(a) != np.shape(b):
            raise RunError(f"init_params have shape {np.shape(b)} where this config's network (over {seeds} seeds) "
                           f"has {np.shape(a)}")
    return ts.replace(params=jax.tree.map(lambda a, b: jnp.asarray(b, a.dtype), ts.params, init_params))


def load_population(run_dir: str | Path, template=None) -> tuple[list, list[dict]]:
    """All kept checkpoints of a run, sorted by (seed, checkpoint): (params list, metadata list)."""
    paths = list(RunDir(run_dir).kept().values())
    if not paths:
        raise RunError(f"{run_dir}: no population checkpoints in population/")
    out = [load_checkpoint(p, template=template) for p in paths]
    return [o[0] for o in out], [o[1] for o in out]
