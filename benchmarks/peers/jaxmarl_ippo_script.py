"""JaxMARL's own IPPO script, run from the user's checkout of the JaxMARL repository (nothing of it is copied).

``baselines/IPPO/ippo_ff_overcooked.py`` is loaded as it is, with its published ``config/ippo_ff_overcooked.yaml``;
only what it needs from outside the computation is stubbed: ``wandb`` (its per-update ``wandb.log`` callback is
where the curve is read: env steps, the logged ``returned_episode_returns``, the host time of the call),
``hydra`` and ``omegaconf`` (its ``main`` is not called: ``make_train(config)`` is, as ``main`` does, with the
layout and seed set). The ``jaxmarl`` package it imports is the one installed (``pip install jaxmarl==0.2.0``,
the PyPI release, or ``pip install -e <checkout>``).

``env="jaxcook"`` runs the same script on jaxcook's JaxMARL face (:mod:`jaxcook.compat.jaxmarl_env`) with one line
of it changed, the one that builds the env in ``make_train`` (:data:`JAXMARL_LINE` -> :data:`JAXCOOK_LINE`); the
layout is then passed by name (the 2019 layout, exact to the reference engine) instead of JaxMARL's layout dict.
"""

from __future__ import annotations

import contextlib
import sys
import time
import types
from pathlib import Path

SCRIPT = Path("baselines/IPPO/ippo_ff_overcooked.py")
#: the line of make_train that builds the env, and what it becomes to train on jaxcook's face
JAXMARL_LINE = '    env = jaxmarl.make(config["ENV_NAME"], **config["ENV_KWARGS"])'
JAXCOOK_LINE = ('    env = __import__("jaxcook.compat.jaxmarl_env", fromlist=["make"]).make(config["ENV_NAME"], '
                '**config["ENV_KWARGS"])')
CONFIG = Path("baselines/IPPO/config/ippo_ff_overcooked.yaml")


class PeerError(ValueError):
    """A checkout without the script, or an environment that cannot run it; the message says which."""


class _Competent(Exception):
    """Raised from the script's logging callback once the run is competent (``stop_when_competent``): XLA aborts
    the training program there, the rest of the budget is not trained."""


def _number(v):
    if isinstance(v, str):
        try:
            return float(v)  # YAML 1.1 reads 5e6 as a string; OmegaConf as the script runs it reads a number
        except ValueError:
            return v
    return v


def read_config(repo: str | Path) -> dict:
    repo = Path(repo)
    script, config = repo / SCRIPT, repo / CONFIG
    if not script.is_file():
        raise PeerError(f"--jaxmarl-repo {repo}: no {SCRIPT} there (a checkout of github.com/FLAIROx/JaxMARL?)")
    if not config.is_file():
        raise PeerError(f"--jaxmarl-repo {repo}: no {CONFIG} there")
    import yaml

    cfg = yaml.safe_load(config.read_text())
    if not isinstance(cfg, dict) or "TOTAL_TIMESTEPS" not in cfg:
        raise PeerError(f"{config}: not the IPPO config (no TOTAL_TIMESTEPS)")
    return {k: _number(v) for k, v in cfg.items()}


@contextlib.contextmanager
def _stubs(log):
    wandb = types.ModuleType("wandb")
    wandb.log, wandb.init = log, lambda *a, **k: None
    hydra = types.ModuleType("hydra")
    hydra.main = lambda *a, **k: (lambda f: f)
    omegaconf = types.ModuleType("omegaconf")
    omegaconf.OmegaConf = type("OmegaConf", (), {"to_container": staticmethod(lambda c, **k: c)})
    saved = {n: sys.modules.get(n) for n in ("wandb", "hydra", "omegaconf")}
    sys.modules.update(wandb=wandb, hydra=hydra, omegaconf=omegaconf)
    try:
        yield
    finally:
        for n, m in saved.items():
            if m is None:
                sys.modules.pop(n, None)
            else:
                sys.modules[n] = m


def script_source(repo: str | Path, env: str = "jaxmarl") -> str:
    """The script's text, with (``env="jaxcook"``) its one env-building line in ``make_train`` changed."""
    text = (Path(repo) / SCRIPT).read_text()
    if env == "jaxmarl":
        return text
    if env != "jaxcook":
        raise PeerError(f"env must be 'jaxmarl' or 'jaxcook', got {env!r}")
    head, sep, body = text.partition("def make_train(config):\n")
    if not sep or not body.startswith(JAXMARL_LINE + "\n"):
        raise PeerError(f"{Path(repo) / SCRIPT}: make_train does not start with the line {JAXMARL_LINE.strip()!r} "
                        "(another version of the script?)")
    return head + sep + JAXCOOK_LINE + body[len(JAXMARL_LINE):]


def run_ippo_script(repo: str | Path, layout: str = "cramped_room", seed: int = 0,
                    total_timesteps: float | None = None, progress=None, env: str = "jaxmarl",
                    stop_when_competent=None) -> dict:
    """Train one seed with the script's ``make_train`` (on JaxMARL's env, or ``env="jaxcook"`` on jaxcook's
    face); returns the curve (per update: env steps, logged return, wall seconds since the start, compile
    included) and the config used.

    ``stop_when_competent(env_steps, returns, wall_s) -> bool``, if given, is asked after every logged update;
    once it says yes the training program is aborted from the logging callback (the config, its learning-rate
    and shaping schedules included, unchanged: the run up to there is the one the full budget trains) and the
    result has ``"stopped": True``."""
    config = read_config(repo)
    source = script_source(repo, env)
    records: list[tuple[float, int, float]] = []

    def log(metric):
        rec = (time.perf_counter(), int(metric["env_step"]), float(metric["returned_episode_returns"]))
        records.append(rec)
        if progress is not None:
            progress(rec)
        if stop_when_competent is not None:
            done = sorted(records, key=lambda r: r[1])
            if stop_when_competent([r[1] for r in done], [r[2] for r in done], [r[0] - t0 for r in done]):
                raise _Competent

    with _stubs(log):
        try:
            import jax

            mod = types.ModuleType("jaxmarl_ippo_ff_overcooked")
            mod.__file__ = str(Path(repo) / SCRIPT)
            sys.modules[mod.__name__] = mod  # its flax modules (dataclasses) look their module up
            with contextlib.redirect_stdout(sys.stderr):
                exec(compile(source, mod.__file__, "exec"), mod.__dict__)
        except ImportError as e:
            raise PeerError(f"{Path(repo) / SCRIPT} cannot be imported here ({e}); it needs jaxmarl "
                            "(pip install jaxmarl==0.2.0), distrax and optax") from None
        layouts = mod.overcooked_layouts
        if layout not in layouts:
            raise PeerError(f"JaxMARL has no layout {layout!r}; it has {sorted(layouts)}")
        config["ENV_KWARGS"] = dict(config.get("ENV_KWARGS") or {},
                                    layout=layouts[layout] if env == "jaxmarl" else layout)
        config["SEED"], config["NUM_SEEDS"] = seed, 1
        if total_timesteps is not None:
            config["TOTAL_TIMESTEPS"] = float(total_timesteps)
        t0 = time.perf_counter()
        stopped = False
        with contextlib.redirect_stdout(sys.stderr):  # the script prints the obs shape while tracing
            try:
                out = jax.jit(mod.make_train(config))(jax.random.PRNGKey(seed))
                jax.block_until_ready(out["metrics"])
            except Exception as e:  # the callback's _Competent comes back as XLA's runtime error
                if stop_when_competent is None or "_Competent" not in f"{type(e).__name__} {e}":
                    raise
                stopped = True
        wall = time.perf_counter() - t0
    records.sort(key=lambda r: r[1])
    shown = {k: v for k, v in config.items() if k not in ("ENV_KWARGS", "ENTITY", "PROJECT", "WANDB_MODE")}
    return {"env_steps": [r[1] for r in records], "returns": [r[2] for r in records],
            "wall_s": [r[0] - t0 for r in records], "total_wall_s": wall, "stopped": stopped,
            "config": shown | {"layout": layout, "env": env}}
