"""Behaviour cloning on the human trials: featurized state -> the human's action, cross-entropy, Adam.

As in Carroll et al. 2019: both players' data are used (each row gives one sample per seat, featurized from
that player's point of view), a validation split is held out, and the model with the lowest validation loss
is kept (early stopping). The validation split is the last ``val_fraction`` of every trial's steps (both
seats), so neighbouring, nearly identical steps do not straddle the split. Parameters after chosen fractions
of the epochs run are kept too: BC models of increasing skill.

One epoch is one jitted ``lax.scan`` over shuffled minibatches; the host loop over epochs does the early
stopping and the progress line. A trained model plays through :class:`~jaxcook.agents.policy.BCPolicy`
(stochastic, with the reference's "unstuck" rule), which is also how it becomes a PPO partner.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxcook.agents.loading import params_template
from jaxcook.agents.networks import ACTIVATIONS, make_network
from jaxcook.agents.play import jit_play_both_seats
from jaxcook.agents.policy import BCPolicy
from jaxcook.env import EnvSpec, Overcooked
from jaxcook.env.interop import state_from_arrays
from jaxcook.env.layouts import canonical_name
from jaxcook.human.data import LayoutTransitions, load_human_data
from jaxcook.io.checkpoints import CheckpointError, load_checkpoint, read_metadata, save_checkpoint
from jaxcook.io.config import build_config


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """Defaults follow the 2019 work: 62-d featurized input, MLP 64x64, Adam 1e-3, 100 epochs, 15% held out,
    the last epoch kept (with these, BC_train + BC_test scores match the published numbers on all five
    layouts). ``patience=20`` is the newer reference's early stopping on validation loss; ``restore_best``
    keeps the lowest-validation-loss epoch instead of the last."""

    obs: str = "featurized62"
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "relu"
    lr: float = 1e-3
    adam_eps: float = 1e-8
    batch_size: int = 64
    epochs: int = 100
    patience: int = 0  # stop after this many epochs without a better validation loss (0: never)
    restore_best: bool = False  # keep the epoch of lowest validation loss (else the last epoch run)
    val_fraction: float = 0.15
    checkpoint_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)  # of the epochs run: skill levels
    seed: int = 0
    rules: str = "2019"

    def validate(self) -> BCConfig:
        if not self.obs.startswith("featurized"):
            raise ValueError(f"BC reads a featurized observation (featurized62 or featurized96), not {self.obs!r}")

        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; use one of {sorted(ACTIVATIONS)}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden is one or more layer widths >= 1, got {self.hidden}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError("epochs and batch_size must be >= 1")
        if any(not 0 < f <= 1 for f in self.checkpoint_fractions):
            raise ValueError(f"checkpoint_fractions must be in (0, 1], got {self.checkpoint_fractions}")
        return self


def bc_config(**overrides) -> BCConfig:
    """A validated :class:`BCConfig`; an unknown key raises ValueError naming it."""
    return build_config(BCConfig, "BC", overrides)


@dataclasses.dataclass
class BCDataset:
    """Samples of one layout: ``obs[i]`` is what player ``seat[i]`` saw at ``step[i]`` of ``trial[i]``."""

    layout: str
    obs_name: str
    obs: np.ndarray  # float32 [M, D]
    actions: np.ndarray  # int32 [M]
    trial: np.ndarray  # int64 [M]
    seat: np.ndarray  # int8 [M]
    step: np.ndarray  # int32 [M]

    def __len__(self) -> int:
        return len(self.actions)

    def select(self, rows) -> BCDataset:
        """The samples at ``rows`` (a boolean mask or index array)."""
        return BCDataset(layout=self.layout, obs_name=self.obs_name, obs=self.obs[rows], actions=self.actions[rows],
                         trial=self.trial[rows], seat=self.seat[rows], step=self.step[rows])

    def players(self, players) -> BCDataset:
        """The samples of the given players, each a ``(trial, seat)`` pair."""
        want = {(int(t), int(s)) for t, s in players}
        have = set(zip(self.trial.tolist(), self.seat.tolist()))
        missing = sorted(want - have)
        if missing:
            raise ValueError(f"no samples of player(s) (trial, seat) {missing[:5]} on {self.layout}")
        mask = np.asarray([(t, s) in want for t, s in zip(self.trial.tolist(), self.seat.tolist())])
        return self.select(mask)

    def validation_mask(self, fraction: float) -> np.ndarray:
        """bool [M]: the last ``fraction`` of each trial's steps (both seats)."""
        mask = np.zeros(len(self), bool)
        for tid in np.unique(self.trial):
            rows = self.trial == tid
            steps = np.unique(self.step[rows])
            cut = steps[len(steps) - max(1, int(round(fraction * len(steps))))]
            mask |= rows & (self.step >= cut)
        return mask


def featurize_states(states: dict, layout: str, obs: str, rules: str = "2019", chunk: int = 8192) -> np.ndarray:
    """float32 [N, 2, D]: both players' featurized observations of recorded states (jitted, in chunks of
    ``chunk`` rows, the last one padded: one compiled program per layout and observation)."""
    params = EnvSpec(layout, rules, obs=obs).params()
    n = len(states["time"])
    out = []
    for start in range(0, n, chunk):
        part = {k: v[start:start + chunk] for k, v in states.items()}
        rows = len(part["time"])
        if rows < chunk:  # pad by repeating the last row; its observations are dropped
            part = {k: np.concatenate([v, np.repeat(v[-1:], chunk - rows, axis=0)]) for k, v in part.items()}
        out.append(np.asarray(_observe_rows(state_from_arrays(part), params, obs=obs))[:rows])
    return np.concatenate(out) if out else np.zeros((0, 2, 0), np.float32)


@functools.partial(jax.jit, static_argnames="obs")
def _observe_rows(states, params, obs: str):
    return jax.vmap(Overcooked(obs=obs, obs_dtype=jnp.float32).observe, in_axes=(0, None))(states, params)


def bc_dataset(transitions: LayoutTransitions, obs: str = "featurized62", rules: str = "2019") -> BCDataset:
    """Both seats' (observation, action) pairs of every recorded step of one layout."""
    feats = featurize_states(transitions.states, transitions.layout, obs, rules)
    n = len(transitions)
    return BCDataset(
        layout=transitions.layout, obs_name=obs,
        obs=np.concatenate([feats[:, 0], feats[:, 1]]),
        actions=np.concatenate([transitions.actions[:, 0], transitions.actions[:, 1]]).astype(np.int32),
        trial=np.concatenate([transitions.trial, transitions.trial]),
        seat=np.repeat(np.array([0, 1], np.int8), n),
        step=np.concatenate([transitions.step, transitions.step]),
    )


def _loss_and_acc(network, params, x, y, w):
    dist, _ = network.apply(params, x)
    nll = -dist.log_prob(y)
    acc = (jnp.argmax(dist.logits, -1) == y).astype(jnp.float32)
    total = jnp.maximum(w.sum(), 1.0)
    return (nll * w).sum() / total, (acc * w).sum() / total


def make_bc_fns(config: BCConfig, network, tx: optax.GradientTransformation | None = None
                ) -> tuple[Callable, Callable, optax.GradientTransformation]:
    """``(epoch, evaluate, tx)``: ``epoch(params, opt, key, x, y, train_idx) -> (params, opt, mean loss)``
    runs one shuffled pass in minibatches (jit; the remainder that does not fill a batch is skipped this
    epoch, a different one each epoch); ``evaluate(params, x, y, w) -> (loss, accuracy)`` with weights ``w``.
    ``tx`` defaults to Adam at ``config.lr``."""
    tx = tx or optax.adam(config.lr, eps=config.adam_eps)
    bs = config.batch_size

    @jax.jit
    def epoch(params, opt_state, key, x, y, train_idx):
        n_batches = train_idx.shape[0] // bs
        perm = jax.random.permutation(key, train_idx)[: n_batches * bs].reshape(n_batches, bs)

        def body(carry, idx):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(
                lambda p: _loss_and_acc(network, p, x[idx], y[idx], jnp.ones((bs,)))[0])(params)
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = jax.lax.scan(body, (params, opt_state), perm)
        return params, opt_state, losses.mean()

    evaluate = jax.jit(lambda params, x, y, w: _loss_and_acc(network, params, x, y, w))
    return epoch, evaluate, tx


@dataclasses.dataclass
class BCResult:
    config: BCConfig
    network: Any
    params: Any  # the kept (lowest validation loss) model
    stages: dict  # stage index -> params after that fraction of the epochs run
    stage_epochs: dict  # stage index -> epoch (1-based)
    history: dict  # "train_loss", "val_loss", "val_acc", "train_acc": per epoch
    best_epoch: int  # 1-based
    stopped_early: bool


def train_bc(data: BCDataset, config: BCConfig = BCConfig(), log: Callable[[str], None] = print,
             every: int = 10) -> BCResult:
    config = config.validate()
    if data.obs_name != config.obs:
        raise ValueError(f"dataset features are {data.obs_name!r} but the config asks for {config.obs!r}")
    network = make_network("bc", hidden=config.hidden, activation=config.activation)
    val = data.validation_mask(config.val_fraction)
    train_idx = jnp.asarray(np.nonzero(~val)[0], jnp.int32)
    if len(train_idx) < config.batch_size:
        raise ValueError(f"{len(train_idx)} training samples is fewer than one batch of {config.batch_size}")
    x, y = jnp.asarray(data.obs, jnp.float32), jnp.asarray(data.actions, jnp.int32)
    w_val, w_train = jnp.asarray(val, jnp.float32), jnp.asarray(~val, jnp.float32)
    key = jax.random.PRNGKey(config.seed)
    key, k_init = jax.random.split(key)
    params = network.init(k_init, x[:1])
    epoch_fn, evaluate, tx = make_bc_fns(config, network)
    opt_state = tx.init(params)
    hist = {"train_loss": [], "val_loss": [], "val_acc": [], "train_acc": []}
    every_params, best, best_epoch, since_best, t0 = [], math.inf, 0, 0, time.time()
    stopped = False
    for e in range(1, config.epochs + 1):
        key, k = jax.random.split(key)
        params, opt_state, _ = epoch_fn(params, opt_state, k, x, y, train_idx)
        tl, ta = evaluate(params, x, y, w_train)
        vl, va = evaluate(params, x, y, w_val)
        for name, v in zip(("train_loss", "train_acc", "val_loss", "val_acc"), (tl, ta, vl, va)):
            hist[name].append(float(v))
        every_params.append(params)
        if hist["val_loss"][-1] < best - 1e-6:
            best, best_epoch, since_best = hist["val_loss"][-1], e, 0
        else:
            since_best += 1
        if e % every == 0 or e == 1:
            log(f"[bc {data.layout}] epoch {e:3d}/{config.epochs} | train loss {hist['train_loss'][-1]:.4f} "
                f"| val loss {hist['val_loss'][-1]:.4f} acc {hist['val_acc'][-1]:.3f} | {time.time() - t0:5.1f}s")
        if config.patience and since_best >= config.patience:
            stopped = True
            log(f"[bc {data.layout}] early stop at epoch {e}: best val loss {best:.4f} at epoch {best_epoch}")
            break
    run = len(every_params)
    if not config.restore_best:
        best_epoch = run
    stage_epochs = {i: min(run, max(1, math.ceil(f * run - 1e-9))) for i, f in enumerate(config.checkpoint_fractions)}
    if stage_epochs:  # the last stage is the kept model
        stage_epochs[max(stage_epochs)] = best_epoch
    stages = {i: every_params[ep - 1] for i, ep in stage_epochs.items()}
    return BCResult(config=config, network=network, params=every_params[best_epoch - 1], stages=stages,
                    stage_epochs=stage_epochs, history=hist, best_epoch=best_epoch, stopped_early=stopped)


# ------------------------------------------------------------------------------------------- checkpoints

def bc_metadata(result: BCResult, data: BCDataset, epoch: int, **extra) -> dict:
    c = result.config
    i = epoch - 1
    return {"kind": "bc", "layout": data.layout, "rules": c.rules, "obs": c.obs, "network": "bc",
            "hidden": list(c.hidden), "activation": c.activation, "config": {k: (list(v) if isinstance(v, tuple) else v)
                                                 for k, v in dataclasses.asdict(c).items()},
            "epoch": epoch, "best_epoch": result.best_epoch, "val_loss": result.history["val_loss"][i],
            "val_acc": result.history["val_acc"][i], "train_loss": result.history["train_loss"][i],
            "samples": len(data), "env": EnvSpec(data.layout, c.rules, obs=c.obs).to_dict(), **extra}


def save_bc(result: BCResult, data: BCDataset, out_dir: str | Path, **extra) -> dict[str, Path]:
    """Writes ``model.ckpt`` (the kept model) and ``stage{k}.ckpt`` (skill levels) with metadata."""
    out_dir = Path(out_dir)
    paths = {}
    for k, params in result.stages.items():
        ep = result.stage_epochs[k]
        paths[f"stage{k}"] = save_checkpoint(out_dir / f"stage{k}.ckpt", params,
                                             bc_metadata(result, data, ep, stage=k, **extra))
    paths["model"] = save_checkpoint(out_dir / "model.ckpt", result.params,
                                     bc_metadata(result, data, result.best_epoch, stage="best", **extra))
    return paths


def load_bc(path: str | Path, layout: str | None = None):
    """``(network, params, metadata)`` of a saved BC model; ``layout`` checks it was trained there."""
    meta = read_metadata(path)
    if meta.get("kind") != "bc":

        raise CheckpointError(f"{path}: not a BC checkpoint (kind={meta.get('kind')!r})")
    network = make_network("bc", hidden=tuple(meta["hidden"]), activation=meta.get("activation", "relu"))
    spec = EnvSpec.from_metadata(meta)  # the 2019 game (400 steps, cook time 20) for models saved before specs
    template = params_template(network, spec, dtype=jnp.float32)
    params, meta = load_checkpoint(path, template=template, expect={"layout": layout} if layout else None)
    return network, params, {**meta, "env": spec.to_dict()}


# ------------------------------------------------------------------------------------------------- jobs

def plot_bc_history(history: dict, path: str | Path, title: str, best_epoch: int | None = None) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # plots are optional (pip install 'jaxcook[viz]')
        return
    epochs = np.arange(1, len(history["train_loss"]) + 1)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    a1.plot(epochs, history["train_loss"], label="train")
    a1.plot(epochs, history["val_loss"], label="validation")
    a1.set_xlabel("epoch")
    a1.set_ylabel("cross-entropy")
    a2.plot(epochs, history["train_acc"], label="train")
    a2.plot(epochs, history["val_acc"], label="validation")
    a2.set_xlabel("epoch")
    a2.set_ylabel("accuracy")
    for ax in (a1, a2):
        if best_epoch:
            ax.axvline(best_epoch, color="0.6", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bc_model_dir(root: str | Path, layout: str, split: str) -> Path:
    """Where ``train/bc.py`` keeps a model: ``<root>/<layout>/<split>`` (BC_train: train, H_proxy: test)."""

    return Path(root) / canonical_name(layout) / split


def train_bc_job(layout: str, split: str, root: str | Path, config: BCConfig = BCConfig(), *, data_dir=None,
                 cache_dir=None, eval_games: int = 100, log: Callable[[str], None] = print,
                 overwrite: bool = False) -> dict:
    """Train (or reuse) the BC model of one layout and split; returns its summary (also ``summary.json``).

    A finished model with the same config and data is reused; ``overwrite`` retrains. The summary holds the
    validation accuracy and the model's self-play score (two copies, ``eval_games`` games per seating).
    """
    import json


    out = bc_model_dir(root, layout, split)
    summary_file = out / "summary.json"
    cfg = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(config).items()}
    human = load_human_data(split, data_dir=data_dir, cache_dir=cache_dir)
    source = {"split": split, "file": Path(human.report["source"]).name}
    if summary_file.exists() and (out / "model.ckpt").exists() and not overwrite:
        old = json.loads(summary_file.read_text())
        if old.get("config") == cfg and old.get("data") == source:
            log(f"[bc {layout}/{split}] reusing {out}/model.ckpt (val acc {old['val_acc']:.3f})")
            return old
    data = bc_dataset(human[layout], obs=config.obs, rules=config.rules)
    log(f"[bc {layout}/{split}] {len(data):,} samples ({len(np.unique(data.trial))} trials x 2 seats)")
    t0 = time.time()
    result = train_bc(data, config, log=log)
    seconds = time.time() - t0
    paths = save_bc(result, data, out, split=split)
    policy = BCPolicy(result.network, obs=config.obs)
    env_params = EnvSpec(layout, config.rules, obs=config.obs).params()
    ret = np.asarray(jit_play_both_seats(env_params, policy, result.params, policy, result.params,
                                         jax.random.PRNGKey(config.seed), eval_games))
    i = result.best_epoch - 1
    summary = {"layout": data.layout, "data": source, "config": cfg, "samples": len(data),
               "epochs_run": len(result.history["val_loss"]), "kept_epoch": result.best_epoch,
               "val_acc": result.history["val_acc"][i], "val_loss": result.history["val_loss"][i],
               "best_val_acc": max(result.history["val_acc"]), "train_seconds": seconds,
               "selfplay_return_mean": float(ret.mean()), "selfplay_return_se": float(ret.std() / np.sqrt(ret.size)),
               "stage_epochs": {str(k): v for k, v in result.stage_epochs.items()},
               "checkpoints": {k: str(v) for k, v in paths.items()}, "history": result.history}
    summary_file.write_text(json.dumps(summary, indent=1))
    plot_bc_history(result.history, out / "learning_curve.png",
                    f"BC {data.layout} ({split} split): val acc {summary['val_acc']:.3f}", result.best_epoch)
    log(f"[bc {layout}/{split}] val acc {summary['val_acc']:.3f} | BC+BC return {ret.mean():.1f} | {seconds:.1f}s")
    return summary
