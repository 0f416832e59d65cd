"""Cooperative models for the AA agent: for each archetype, the population member closest to it, and a PPO
agent trained against that member; then the AA agent assembled from them.

"Closest" is measured between the archetype and each member's mean feature vector over its play-data rows,
in the units the archetypes were fitted in (the data divided by their overall RMS, which keeps the geometry).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, load_policies
from jaxcook.agents.play import play, play_with_stats
from jaxcook.agents.policy import BCPolicy, NetworkPolicy, PoolPolicy, pool_slots
from jaxcook.archetypes.agent import DEFAULT_RULE, AAAgent, AAParams
from jaxcook.archetypes.playdata import study_features
from jaxcook.human.bc import load_bc
from jaxcook.io.checkpoints import file_digest, read_metadata
from jaxcook.io.tables import load_table
from jaxcook.rl.ppo import PartnerSpec, seated
from jaxcook.rl.runs import train_population
from jaxcook.solvers.simplex import simplex_lstsq, simplex_projector


def closest_members(table: dict, features: Sequence[str], archetypes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(member index per archetype [K], distances [K, M]) from the play-data table."""
    x = np.stack([table[f] for f in features], 1).astype(np.float64)
    members = np.unique(table["member"])
    means = np.stack([x[table["member"] == m].mean(0) for m in members])  # [M, d]
    rms = np.sqrt(np.mean((x - x.mean(0)) ** 2)) or 1.0
    dist = np.linalg.norm((np.asarray(archetypes)[:, None, :] - means[None]) / rms, axis=-1)  # [K, M]
    return members[np.argmin(dist, axis=1)], dist


def member_weights(table: dict, features: Sequence[str], archetypes: np.ndarray) -> np.ndarray:
    """float64 [K, M, 2]: each population member's mean convex weight on each archetype over its play-data rows in
    each seat (the rows' exact alignment, as the AA agent computes it online), members in index order. Seats
    matter: in self-play a member often takes one role in seat 0 and the other in seat 1."""
    x = np.stack([table[f] for f in features], 1).astype(np.float64)
    w = np.asarray(simplex_lstsq(x.astype(np.float32), np.asarray(archetypes, np.float32)), np.float64)  # [N, K]
    members = np.unique(table["member"])
    out = np.zeros((w.shape[1], len(members), 2))
    for i, m in enumerate(members):
        for seat in (0, 1):
            rows = (table["member"] == m) & (table["seat"] == seat)
            out[:, i, seat] = w[rows].mean(0) if rows.any() else w[table["member"] == m].mean(0)
    return out


def neighbourhood(weights: np.ndarray, sharpen: float = 2.0, generalist_share: float = 0.25) -> np.ndarray:
    """float64 [K, M, 3]: each archetype model's partner distribution over (population member, the member's
    seat: 0, 1 or -1 = drawn per episode). The archetype's *neighbourhood* (``1 - generalist_share``): (member,
    seat) in proportion to the member's weight on the archetype in that seat raised to ``sharpen`` (the nearest
    heaviest); the rest uniform over members in a drawn seat (so every model still meets every partner)."""
    if not 0 <= generalist_share <= 1:
        raise ValueError(f"generalist_share is in [0, 1], got {generalist_share}")
    w = np.maximum(np.asarray(weights, np.float64), 0.0) ** sharpen  # [K, M, 2]
    w = w / np.maximum(w.sum((1, 2), keepdims=True), 1e-300)
    uniform = np.full(w.shape[:2] + (1,), 1.0 / w.shape[1])
    return np.concatenate([(1 - generalist_share) * w, generalist_share * uniform], axis=2)


def deal_slots(probs: Sequence[float], slots: int) -> np.ndarray:
    """int [slots]: indices dealt so that index i fills round(probs[i] * slots) of them (largest remainders; the
    counts add up to ``slots``), in index order."""
    p = np.asarray(probs, np.float64)
    if p.ndim != 1 or (p < 0).any() or p.sum() <= 0:
        raise ValueError(f"probs must be nonnegative with a positive sum, got {p}")
    want = p / p.sum() * slots
    counts = np.floor(want).astype(int)
    for i in np.argsort(-(want - counts), kind="stable")[: slots - counts.sum()]:
        counts[i] += 1
    return np.repeat(np.arange(len(p)), counts)


def _read_json(path: str | Path, what: str, keys: Sequence[str]) -> dict:
    try:
        d = json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not {what} (not JSON: {e})") from None
    for key in keys:
        if not isinstance(d, dict) or key not in d:
            raise ValueError(f"{path}: not {what} (no {key!r})")
    return d


def load_archetypes(path: str | Path) -> dict:
    """The ``archetypes.json`` written by ``cluster/archetypes.py``."""
    d = _read_json(path, "an archetypes file from cluster/archetypes.py", ("features", "archetypes"))
    d["archetypes"] = np.asarray(d["archetypes"], np.float64)
    return d


def make_aa_agent(network, obs: str, model_params: Sequence, archetypes: np.ndarray, rule: str = DEFAULT_RULE,
                  horizon: int = 400, stays: Sequence[float] | None = None, **options) -> tuple[AAAgent, AAParams]:
    """The AA agent and its params from K cooperative models (one network) and the K archetypes [K, 4] (the
    study's features); ``stays`` [K], if given, places each archetype on the fifth alignment feature too (the
    partner's STAY actions per game)."""
    archetypes = np.asarray(archetypes, np.float64)
    if len(model_params) != archetypes.shape[0]:
        raise ValueError(f"{len(model_params)} cooperative models for {archetypes.shape[0]} archetypes")
    if archetypes.ndim != 2 or archetypes.shape[1] != 4:
        raise ValueError(f"the AA agent reads the study's 4 features; archetypes have shape {archetypes.shape}")
    if stays is not None:
        stays = np.asarray(stays, np.float64)
        if stays.shape != (archetypes.shape[0],) or not np.all(np.isfinite(stays)) or (stays < 0).any():
            raise ValueError(f"stays must be {archetypes.shape[0]} nonnegative counts, one per archetype, got {stays}")
        archetypes = np.concatenate([archetypes, stays[:, None]], axis=1)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *model_params)
    agent = AAAgent(network=network, obs=obs, num_models=len(model_params), rule=rule, horizon=horizon, **options)
    return agent, AAParams(models=stacked, projector=simplex_projector(archetypes, dtype=np.float32))


@dataclasses.dataclass(frozen=True)
class CoopRecipe:
    """How the cooperative models are trained (``train/coop.py``'s defaults; measured in docs/aa_study.md).

    Each archetype's model is a best response to the archetype's *neighbourhood*: population members drawn in
    proportion to their weight on the archetype (``sharpen``ed, mixed with the uniform draw at
    ``generalist_share``) and, at ``human_share``, the BC model of the human train split, fine-tuned from a
    generalist (the FCP agent) so every model starts able to play with anyone. With ``human_model`` one more
    model is trained for human-like partners (BC at ``human_model_share``, the uniform population otherwise),
    and the AA agent gets one more archetype for it: the BC model's own features (and STAY count, ``stays``) in
    games with the generalist. With the human model the archetype models meet no BC partner by default
    (``human_share`` 0): the AA agent hands human-like partners to the human model, and a population-only pool
    trains several times faster (a BC partner's step costs more than a network's).
    """

    sharpen: float = 2.0
    generalist_share: float = 0.25
    human_share: float = 0.0
    human_model: bool = True
    human_model_share: float = 0.75
    human_point_games: int = 32
    # the human model's learning rate (None: the config's): it has further to go from the generalist than the
    # archetype models, which stay close to it at the config's lower rate
    human_lr: float | None = 3e-4
    # with the human model, the AA agent also places partners by their STAY count (a fifth alignment feature: the
    # population's archetypes at the population's mean count with the generalist, the human archetype at BC's),
    # which tells human-like partners from self-play ones where the four event features cannot
    stays: bool = True

    def validate(self) -> CoopRecipe:
        for name in ("generalist_share", "human_share", "human_model_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} is a share in [0, 1], got {getattr(self, name)}")
        if self.sharpen < 0:
            raise ValueError(f"sharpen must be >= 0, got {self.sharpen}")
        if self.human_point_games < 1:
            raise ValueError(f"human_point_games must be >= 1, got {self.human_point_games}")
        if self.human_lr is not None and not self.human_lr > 0:
            raise ValueError(f"human_lr must be > 0, got {self.human_lr}")
        return self


def _pool(pop_net, pop_obs: str, pop_params, bc, member_probs: np.ndarray, bc_share: float, slots: int):
    """(PartnerSpec, stacked slot params, description): ``slots`` partners dealt from the population by
    ``member_probs`` [M, 3] (member, seat 0 / 1 / drawn; :func:`neighbourhood`) and, at ``bc_share``, the BC model
    ``bc = (network, params, obs)`` (in a drawn seat)."""
    probs = np.asarray(member_probs, np.float64)
    m = probs.shape[0]
    flat = np.concatenate([(1 - bc_share) * probs.ravel() / probs.sum(), [bc_share if bc else 0.0]])
    dealt = deal_slots(flat, slots)
    is_bc = dealt == 3 * m
    member, seat_code = np.divmod(np.where(is_bc, 0, dealt), 3)
    seats = tuple(int(-1 if b or c == 2 else c) for b, c in zip(is_bc, seat_code))
    counts = np.bincount(member[~is_bc], minlength=m)
    desc = {"slots": int(slots), "members": counts.tolist(), "bc": int(is_bc.sum()),
            "fixed_seats": int(sum(x >= 0 for x in seats))}
    if not is_bc.any():  # the population only: one network, its members repeated over the slots
        spec = PartnerSpec.of_network(pop_net, pop_obs, slots, seated=True)
        return spec, seated(jax.tree.map(lambda x: jnp.asarray(x)[jnp.asarray(member)], pop_params), seats), desc
    bc_net, bc_params, bc_obs = bc
    policy = PoolPolicy((NetworkPolicy(pop_net, pop_obs), BCPolicy(bc_net, obs=bc_obs)))
    slot_list = [(1, 0) if b else (0, int(i)) for b, i in zip(is_bc, member)]
    params = pool_slots([pop_params, jax.tree.map(lambda x: jnp.asarray(x)[None], bc_params)], slot_list)
    return PartnerSpec(policy=policy, size=slots, seated=True), seated(params, seats), desc


def human_point(env_params, generalist, generalist_params, bc, key, games: int, horizon: int) -> np.ndarray:
    """float64 [4]: the BC model's mean study features in games with the generalist (both seats): where a
    human-like partner sits in the archetypes' space, as the AA agent measures partners (in its own games)."""
    bc_net, bc_params, bc_obs = bc
    partner = BCPolicy(bc_net, obs=bc_obs)

    def seat(s, k):
        final = play(env_params, generalist, generalist_params, partner, bc_params, k, games, s, horizon)
        return final.event_counts[:, 1 - s]  # the BC model's counters [games, E]

    counts = jax.jit(jax.vmap(seat))(jnp.arange(2), jax.random.split(key))
    return np.asarray(study_features(np.asarray(counts, np.float32)), np.float64).reshape(-1, 4).mean(0)


def stay_counts(env_params, generalist, generalist_params, partner, partner_params, key, games: int,
                horizon: int) -> np.ndarray:
    """float64 [P]: each partner member's mean count of STAY actions per game with the generalist (one member,
    params unstacked), over ``games`` games in each seat: where partners sit on the AA agent's fifth alignment
    feature (:data:`jaxcook.archetypes.agent.STAYS`)."""
    n = jax.tree.leaves(partner_params)[0].shape[0] if jax.tree.leaves(partner_params) else 1

    def member(pp, k):
        def seat(s, ks):
            return play_with_stats(env_params, partner, pp, generalist, generalist_params, ks, games, s,
                                   horizon)[1]["idle_a"]

        return jax.vmap(seat)(jnp.arange(2), jax.random.split(k))

    pp = partner_params if jax.tree.leaves(partner_params) else None
    idle = jax.jit(jax.vmap(member, in_axes=(0 if pp is not None else None, 0)))(pp, jax.random.split(key, n))
    return np.asarray(idle, np.float64).reshape(n, -1).mean(1)


def train_coop_models(population_dir: str | Path, archetypes_path: str | Path, playdata_path: str | Path, config,
                      run_dir: str | Path, *, init: str | Path, bc: str | Path | None = None,
                      recipe: CoopRecipe = CoopRecipe(), seed: int = 0, chunk_updates: int = 25, log=print) -> dict:
    """One cooperative model per archetype (and one for human-like partners, with ``recipe.human_model`` and a BC
    model ``bc``), each a resumable run ``<run_dir>/archetype{k}`` (``<run_dir>/human``) fine-tuned from the
    generalist ``init`` (a checkpoint, or a run directory: its final checkpoint) against its partner pool (see
    :class:`CoopRecipe`; every env is one pool slot, so ``config.num_envs`` slots). Writes and returns
    ``<run_dir>/coop.json`` (archetypes, the human point, each model's pool and final training return)."""
    recipe = recipe.validate()
    if (recipe.human_model or recipe.human_share > 0) and bc is None:
        raise ValueError("the recipe trains with a BC model of human play: give bc (runs/bc/<layout>/train/model.ckpt)")
    arch = load_archetypes(archetypes_path)
    table, meta = load_table(playdata_path)
    paths = checkpoint_paths([population_dir])
    names, stacked, net, pmeta = load_policies(paths)
    if pmeta["layout"] != config.layout:
        raise ValueError(f"the population was trained on {pmeta['layout']}, the config says {config.layout}")
    if meta.get("members") and list(meta["members"]) != list(names):
        raise ValueError(f"{playdata_path} was recorded with other members than {population_dir}")
    init_path = Path(init)
    if init_path.is_dir():
        finals = checkpoint_paths([init_path], final_only=True)
        if len(finals) != 1:
            raise ValueError(f"{init}: expected one final checkpoint (a one-seed run such as FCP's stage 2), "
                             f"found {len(finals)}")
        init_path = finals[0]
    _, init_params, init_net, imeta = load_policies([init_path])
    for key in ("layout", "obs", "hidden", "network"):
        want = pmeta[key] if key == "layout" else getattr(config, key)
        got = imeta[key]
        if (list(got) if isinstance(got, (list, tuple)) else got) != (list(want) if isinstance(want, tuple) else want):
            raise ValueError(f"{init_path}: the generalist's {key} is {got!r}, the cooperative models' is {want!r}")
    bc_model = None
    if bc is not None:
        bc_net, bc_params, bmeta = load_bc(bc, layout=pmeta["layout"])
        bc_model = (bc_net, bc_params, bmeta["obs"])
    weights = member_weights(table, arch["features"], arch["archetypes"])  # [K, M]
    pools = neighbourhood(weights, recipe.sharpen, recipe.generalist_share)
    k_arch = len(pools)
    archetypes = np.asarray(arch["archetypes"], np.float64)
    plans = [(f"archetype{k}", k, pools[k], recipe.human_share, config) for k in range(k_arch)]
    hpoint = stays = None
    if recipe.human_model:
        env_params = config.env_spec.params()
        gen = NetworkPolicy(init_net, imeta["obs"])
        hpoint = human_point(env_params, gen, jax.tree.map(lambda x: x[0], init_params), bc_model,
                             jax.random.PRNGKey(seed + 7), recipe.human_point_games, config.horizon)
        archetypes = np.concatenate([archetypes, hpoint[None]])
        if recipe.stays:  # the fifth alignment feature: the population's archetypes at its mean, the human's at BC's
            k_pop, k_bc = jax.random.split(jax.random.PRNGKey(seed + 8))
            g_params = jax.tree.map(lambda x: x[0], init_params)
            pop_stays = stay_counts(env_params, gen, g_params, NetworkPolicy(net, pmeta["obs"]), stacked, k_pop,
                                    recipe.human_point_games // 2, config.horizon)
            bc_stays = stay_counts(env_params, gen, g_params, BCPolicy(bc_model[0], obs=bc_model[2]),
                                   jax.tree.map(lambda x: jnp.asarray(x)[None], bc_model[1]), k_bc,
                                   recipe.human_point_games // 2, config.horizon)
            stays = [float(pop_stays.mean())] * k_arch + [float(bc_stays[0])]
            log(f"STAY actions per game with the generalist: the population {pop_stays.mean():.1f} "
                f"({pop_stays.min():.0f}-{pop_stays.max():.0f}), BC {bc_stays[0]:.1f}")
        uniform = np.zeros((len(names), 3))
        uniform[:, 2] = 1.0 / len(names)
        human_config = config if recipe.human_lr is None else dataclasses.replace(config, lr=recipe.human_lr)
        plans.append(("human", k_arch, uniform, recipe.human_model_share, human_config))
        log(f"the human archetype (BC's features with the generalist): {np.round(hpoint, 2).tolist()}")
    run_dir = Path(run_dir)
    out = {"archetypes": archetypes.tolist(), "features": arch["features"], "population": str(population_dir),
           "playdata": str(playdata_path), "init": str(init_path), "bc": None if bc is None else str(bc),
           "recipe": dataclasses.asdict(recipe), "human_archetype": None if hpoint is None else k_arch,
           "member_weights": weights.tolist(), "archetype_stays": stays, "models": []}
    bc_info = None if bc is None else {"path": str(bc), "sha256": file_digest(bc)}
    init_info = {"path": str(init_path), "sha256": file_digest(init_path)}
    for name, k, probs, share, model_config in plans:
        partner, params, desc = _pool(net, pmeta["obs"], stacked, bc_model, probs, share, config.num_envs)
        seat_names = ("seat 0", "seat 1", "either seat")
        top = np.argsort(-probs.ravel())[:3]
        log(f"== {name} ({k + 1}/{len(plans)}): {desc['bc']}/{desc['slots']} slots BC, the heaviest partners "
            + ", ".join(f"{names[i // 3]} in {seat_names[i % 3]} {probs.ravel()[i] * (1 - share):.0%}" for i in top))
        info = {"pool": desc, "members": list(names), "archetype": k, "bc": bc_info if desc["bc"] else None}
        res = train_population(model_config, [seed], run_dir / name, partner=partner, partner_params=params,
                               partner_info=info, chunk_updates=chunk_updates, allow_finished=True, log=log,
                               title=f"cooperative model: {name}", kind="coop", init_params=init_params,
                               init_info=init_info)
        final = max(res.checkpoint_paths, key=lambda key: key[1])
        out["models"].append({"archetype": k, "name": name, "pool": desc, "run_dir": str(run_dir / name),
                              "model": str(res.checkpoint_paths[final]),
                              "final_return_with_partners": float(res.metrics["episode_return"][0, -1])})
    (run_dir / "coop.json").write_text(json.dumps(out, indent=1))
    return out


class CoopModelMissing(FileNotFoundError):
    """A ``coop.json``'s model file that is not there; ``looked``: where it was looked for."""

    def __init__(self, coop_json, model: str, looked: str):
        self.model, self.looked = model, looked
        super().__init__(f"{coop_json}: model {model!r} is not a file {looked}")


def coop_model_path(coop_json: str | Path, model: str) -> Path:
    """Where a ``coop.json``'s model file is. ``train/coop.py`` writes each path as it named it, relative to the
    directory it ran in (the project), which holds the ``coop.json`` too: so a relative path is looked for under
    the ``coop.json``'s own directory and each directory above it, nearest first, then under the working directory
    (a ``coop.json`` moved out of its project). A study or server started anywhere loads the models of the
    project the ``coop.json`` belongs to. Raises :class:`CoopModelMissing` naming where it looked."""
    path = Path(model).expanduser()
    if path.is_absolute():
        if path.is_file():
            return path
        raise CoopModelMissing(coop_json, model, "(an absolute path)")
    here = Path(coop_json).expanduser().resolve().parent
    for base in (here, *here.parents, Path.cwd()):
        if (base / path).is_file():
            return base / path
    raise CoopModelMissing(coop_json, model, f"under {here} or any directory above it, nor under the working "
                                             f"directory {Path.cwd()}")


def coop_model_paths(coop_json: str | Path, d: dict | None = None) -> list[Path]:
    """Every cooperative model of a ``coop.json`` (``d``: its parsed content, if read already), as
    :func:`coop_model_path` finds it."""
    if d is None:
        d = _read_json(coop_json, "a coop.json from train/coop.py", ("models", "archetypes"))
    return [coop_model_path(coop_json, m["model"]) for m in d["models"]]


def load_aa_agent(coop_json: str | Path, rule: str = DEFAULT_RULE, **options):
    """``(AAAgent, AAParams)`` from the ``coop.json`` of :func:`train_coop_models`."""
    d = _read_json(coop_json, "a coop.json from train/coop.py", ("models", "archetypes"))
    names, stacked, net, meta = load_policies(coop_model_paths(coop_json, d))
    models = [jax.tree.map(lambda x, i=i: x[i], stacked) for i in range(len(names))]
    return make_aa_agent(net, meta["obs"], models, np.asarray(d["archetypes"]), rule=rule,
                         horizon=int(meta["config"]["horizon"]), stays=d.get("archetype_stays"), **options)


def read_coop(coop_json: str | Path) -> dict:
    """What a ``coop.json`` says of its AA agent without loading a network: ``archetypes`` float64 [K, 4] (the
    study features' units), ``features`` (their names), ``stays`` (each archetype's STAY count per game, the
    alignment's fifth feature, or None), ``horizon`` (the game length its alignment scales to) and ``layout``,
    from the first cooperative model's checkpoint."""
    d = _read_json(coop_json, "a coop.json from train/coop.py", ("models", "archetypes"))
    if not d["models"]:
        raise ValueError(f"{coop_json}: no cooperative models")
    meta = read_metadata(coop_model_path(coop_json, d["models"][0]["model"]))
    return {"archetypes": np.asarray(d["archetypes"], np.float64), "features": d.get("features"),
            "stays": d.get("archetype_stays"), "horizon": int(meta["config"]["horizon"]), "layout": meta.get("layout")}
