"""PPO pieces against hand-computed values, the time-limit bootstrap, checkpoints, runs, and a tiny training run."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcook.agents.networks import make_network
from jaxcook.io.checkpoints import CheckpointError, load_checkpoint, read_metadata, save_checkpoint
from jaxcook.rl.ppo import (
    PartnerSpec,
    Transition,
    gae,
    make_train,
    ppo_config,
    ppo_loss,
    scheduled_partner,
    shaping_factor,
)
from jaxcook.rl.runs import RunError, train_population


def _tr(rewards, values, dones, bootstrap):
    t = len(rewards)
    z = jnp.zeros((t, 1))
    return Transition(obs=z, action=z, log_prob=z, value=jnp.asarray(values, jnp.float32)[:, None],
                      reward=jnp.asarray(rewards, jnp.float32)[:, None], done=jnp.asarray(dones)[:, None],
                      bootstrap=jnp.asarray(bootstrap, jnp.float32)[:, None])


def test_gae_matches_hand_computation():
    g, lam = 0.9, 0.8
    r, v = [1.0, 0.0, 2.0], [0.5, 0.4, 0.3]
    last = 0.2
    adv, targets = gae(_tr(r, v, [False, False, False], [0, 0, 0]), jnp.array([last]), g, lam)
    d2 = 2.0 + g * last - 0.3
    d1 = 0.0 + g * 0.3 - 0.4
    d0 = 1.0 + g * 0.4 - 0.5
    a2, a1 = d2, d1 + g * lam * d2
    a0 = d0 + g * lam * a1
    np.testing.assert_allclose(np.asarray(adv)[:, 0], [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(targets)[:, 0], np.array([a0, a1, a2]) + np.array(v), rtol=1e-6)


def test_time_limit_bootstraps_with_the_final_state_value():
    g, lam = 0.99, 0.95
    # step 1 ends an episode by the horizon: its target uses V(final state) = 7, not the next episode's value
    adv, _ = gae(_tr([0.0, 1.0, 0.0], [0.0, 0.0, 100.0], [False, True, False], [0.0, 7.0, 0.0]),
                 jnp.array([0.0]), g, lam)
    assert np.isclose(float(adv[1, 0]), 1.0 + g * 7.0)
    # and nothing from the next episode (value 100) leaks back across the boundary
    assert np.isclose(float(adv[0, 0]), g * 0.0 + g * lam * float(adv[1, 0]))


def test_ppo_loss_terms_by_hand():
    cfg = ppo_config(clip_eps=0.2, vf_coef=0.5, ent_coef=0.01)
    logits = jnp.log(jnp.array([[0.5, 0.5, 1e-9, 1e-9, 1e-9, 1e-9]]))
    import distrax

    def apply_fn(params, obs):
        return distrax.Categorical(logits=jnp.repeat(logits, obs.shape[0], 0) + params), jnp.full((obs.shape[0],), 1.0)

    batch = Transition(obs=jnp.zeros((2, 1)), action=jnp.array([0, 1]), log_prob=jnp.log(jnp.array([0.25, 0.5])),
                       value=jnp.array([0.5, 0.5]), reward=jnp.zeros(2), done=jnp.zeros(2, bool),
                       bootstrap=jnp.zeros(2))
    adv = jnp.array([1.0, -1.0])
    targets = jnp.array([2.0, 0.0])
    loss, m = ppo_loss(jnp.float32(0.0), apply_fn, batch, adv, targets, cfg)
    # ratios: 0.5/0.25 = 2 (clipped to 1.2 for a positive advantage), 0.5/0.5 = 1; normalised advantages +-1/sqrt(1)...
    an = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = -np.mean([min(2.0 * an[0], 1.2 * an[0]), min(1.0 * an[1], 1.0 * an[1])])
    # values: 1.0 vs old 0.5 -> clipped to 0.7; losses max((1-2)^2, (0.7-2)^2)=1.69 and max(1, 0.49)=1
    v = 0.5 * np.mean([1.69, 1.0])
    np.testing.assert_allclose(float(m["policy_loss"]), pg, rtol=1e-5)
    np.testing.assert_allclose(float(m["value_loss"]), v, rtol=1e-5)
    np.testing.assert_allclose(float(loss), pg + 0.5 * v - 0.01 * float(m["entropy"]), rtol=1e-5)


def test_shaping_anneals_linearly_to_zero():
    assert float(shaping_factor(jnp.int32(0), 100)) == 1.0
    assert np.isclose(float(shaping_factor(jnp.int32(25), 100)), 0.75)
    assert float(shaping_factor(jnp.int32(400), 100)) == 0.0


def test_config_errors_name_the_key():
    with pytest.raises(ValueError, match="unknown PPO config key"):
        ppo_config(learning_rate=3e-4)
    with pytest.raises(ValueError, match="must divide"):
        ppo_config(num_envs=3, rollout_len=5, num_minibatches=4)
    with pytest.raises(ValueError, match="cnn network takes a lossless"):
        ppo_config(network="cnn", obs="featurized96")


def test_chunks_divide_the_run_so_every_chunk_is_one_program():
    from jaxcook.rl.runs import even_chunk

    assert even_chunk(625, 25) == 25 and even_chunk(750, 25) == 25 and even_chunk(60, 12) == 12
    assert even_chunk(10, 4) == 2  # 4 and 3 do not divide 10; 2 is still at least half of 4
    assert even_chunk(14, 10) == 7 and even_chunk(7, 10) == 7
    assert even_chunk(13, 10) == 10  # a prime: no divisor near 10, the last chunk is shorter
    assert even_chunk(3, 25) == 25  # fewer updates than half a chunk: one chunk of all of them


def test_checkpoint_schedule_keeps_the_final_update():
    cfg = ppo_config(num_envs=4, rollout_len=50, total_env_steps=4 * 50 * 10, num_minibatches=5)
    assert cfg.num_updates == 10 and cfg.checkpoint_updates == (2, 4, 7, 9)


# ---- checkpoints


def test_checkpoint_roundtrip_is_exact(tmp_path):
    net = make_network("mlp", hidden=(8,))
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 96)))
    path = save_checkpoint(tmp_path / "a.ckpt", params, {"layout": "cramped_room", "step": 3})
    back, meta = load_checkpoint(path, template=params, expect={"layout": "cramped_room"})
    jax.tree.map(np.testing.assert_array_equal, params, back)
    assert meta["step"] == 3 and read_metadata(path)["layout"] == "cramped_room"
    # a template of shapes alone (jax.eval_shape, as the policy loaders use) restores the same, and checks the same
    shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), jax.ShapeDtypeStruct((1, 96), jnp.float32))
    jax.tree.map(np.testing.assert_array_equal, params, load_checkpoint(path, template=shapes)[0])
    wider = jax.eval_shape(make_network("mlp", hidden=(16,)).init, jax.random.PRNGKey(0),
                           jax.ShapeDtypeStruct((1, 96), jnp.float32))
    with pytest.raises(CheckpointError, match=r"is float32\[8\], expected float32\[16\]"):
        load_checkpoint(path, template=wider)


def test_checkpoint_errors(tmp_path):
    net = make_network("mlp", hidden=(8,))
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 96)))
    path = save_checkpoint(tmp_path / "a.ckpt", params, {"layout": "cramped_room"})
    other = make_network("mlp", hidden=(16,)).init(jax.random.PRNGKey(0), jnp.zeros((1, 96)))
    with pytest.raises(CheckpointError, match="another network"):
        load_checkpoint(path, template=other)
    with pytest.raises(CheckpointError, match="layout='cramped_room', expected 'counter_circuit'"):
        load_checkpoint(path, template=params, expect={"layout": "counter_circuit"})
    data = path.read_bytes()
    (tmp_path / "cut.ckpt").write_bytes(data[: len(data) - 10])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(tmp_path / "cut.ckpt")
    flipped = bytearray(data)
    flipped[-5] ^= 0xFF
    (tmp_path / "bad.ckpt").write_bytes(bytes(flipped))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "bad.ckpt")
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.ckpt")
    assert load_checkpoint(path, template=params)[1]["layout"] == "cramped_room"  # the original is intact


# ---- training on a tiny layout (fast): learning, determinism, resume, partners

TINY = ("XXPXX", "O1  S", "XXD2X", "XXXXX")  # onion, pot, dish and window around three cells
TINY_CFG = dict(layout="\n".join(TINY), num_envs=8, rollout_len=100, horizon=100, total_env_steps=8 * 100 * 60,
                num_minibatches=4, update_epochs=4, lr=3e-3, shaping_horizon=8 * 100 * 40, hidden=(32, 32),
                cook_time=3, checkpoint_fractions=(0.5, 1.0), shuffle="samples",
                gamma=0.99)  # shuffle and gamma: as its thresholds were set


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    cfg = ppo_config(**TINY_CFG)
    out = tmp_path_factory.mktemp("tiny")
    result = train_population(cfg, [0, 1], out, chunk_updates=12, eval_games=8, log=lambda s: None)
    return cfg, out, result


def test_rollout_restarts_each_game_at_the_horizon_in_the_start_state(tiny_run):
    """The trainer resets a finished game by selection (start state and its observation are constants): after 12
    updates of 100-step games (the fixture's programs, from the per-process cache) every game of both seeds ended
    in each update and stands exactly in the start state, with its observation."""
    from jaxcook.rl import runs

    cfg = tiny_run[0]
    init_v, _, _, chunk_v, _ = runs._programs(cfg, None, 8, jax.device_count() == 1)
    from jaxcook.rl.sharding import shard_train_state

    ts0 = init_v(jnp.stack([jax.random.PRNGKey(5), jax.random.PRNGKey(6)]))  # reset's start state and observation
    ts0, _ = shard_train_state(ts0, 2, cfg.num_envs)  # placed as a run places it: the run's compiled program serves
    ts, m, _ = chunk_v(ts0, 12, None)
    assert np.all(np.asarray(m["episodes"]) == cfg.num_envs) and np.all(np.asarray(m["shaped_per_game"])[:, -1] > 0)
    jax.tree.map(np.testing.assert_array_equal, ts.env_state, ts0.env_state)
    np.testing.assert_array_equal(ts.obs, ts0.obs)
    assert not np.array_equal(ts.params["params"]["Dense_0"]["kernel"], ts0.params["params"]["Dense_0"]["kernel"])


def test_split_chunk_trains_as_the_fused_chunk_program(tiny_run):
    """A run on one device drives each update as two programs (rollout, epochs: runs.SplitChunk); from the same
    state they make the same 4 updates as the fused chunk program: the same returns and episode counts, params to
    float tolerance (two programs round differently: over many updates a sampled action may flip and the runs part),
    and the same checkpoint (update 1 kept, the final update's slot masked out)."""
    import copy
    import dataclasses

    from jaxcook.rl import runs
    from jaxcook.rl.ppo import make_trainer
    from jaxcook.rl.sharding import shard_train_state

    cfg = dataclasses.replace(tiny_run[0], checkpoint_fractions=(2 / 60, 1.0))
    init_v, _, _, cached, _ = runs._programs(tiny_run[0], None, 8, True)  # the fixture's compiled programs
    assert isinstance(cached, runs.SplitChunk)
    split = copy.copy(cached)
    split.checkpoint_updates = cfg.checkpoint_updates
    assert cfg.checkpoint_updates == (1, 59)
    fused = jax.jit(jax.vmap(make_trainer(cfg).train_chunk, in_axes=(0, None, None)), static_argnums=1)
    ts0, _ = shard_train_state(init_v(jnp.stack([jax.random.PRNGKey(7), jax.random.PRNGKey(8)])), 2, cfg.num_envs)
    (ta, ma, ca), (tb, mb, cb) = fused(ts0, 4, None), split(ts0, 4, None)
    for name in ("episode_return", "episodes", "sparse_per_game", "env_steps"):
        np.testing.assert_array_equal(np.asarray(ma[name]), mb[name], err_msg=name)
    assert np.asarray(mb["episode_return"]).shape == (2, 4) and np.max(mb["shaped_per_game"]) > 0
    np.testing.assert_array_equal(np.asarray(ca["mask"]), cb["mask"])
    np.testing.assert_array_equal(cb["mask"], [[True, False]] * 2)
    np.testing.assert_array_equal(np.asarray(ca["update"]), cb["update"])
    close = lambda x, y: np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-5)
    jax.tree.map(close, ta.params, tb.params)
    jax.tree.map(lambda x, y: close(np.asarray(x)[:, 0], np.asarray(y)[:, 0]), ca["params"], cb["params"])
    jax.tree.map(np.testing.assert_array_equal, ta.env_state, tb.env_state)
    assert int(np.asarray(tb.update)[0]) == 4


def test_train_curve_is_the_runs_curve_cut_where_asked(tiny_run):
    """runs.train_curve (the benchmarks' driver: train_population's programs without its files) gives the run's own
    training returns, update by update, and stops after the chunk that reaches stop_env_steps."""
    from jaxcook.rl.runs import train_curve

    cfg, _, result = tiny_run
    seen = []
    curve = train_curve(cfg, [0, 1], chunk_updates=12, stop_env_steps=cfg.steps_per_update * 13,
                        on_chunk=lambda c: seen.append(len(c["returns"])))
    assert seen == [12, 24] and curve["env_steps"] == [cfg.steps_per_update * (i + 1) for i in range(24)]
    np.testing.assert_array_equal(np.asarray(curve["returns"]).T, result.metrics["episode_return"][:, :24])
    assert curve["wall_s"] == sorted(curve["wall_s"]) and curve["total_wall_s"] >= curve["wall_s"][-1]


def test_training_return_is_each_envs_last_finished_game_when_rollouts_are_shorter_than_games():
    """Rollouts of half a game: the first update ends no game (return 0, as before any game), the second ends
    every game (the mean of the games' sparse returns, i.e. of both updates' sparse reward per env), and the
    third, which ends none, still reports it rather than 0."""
    from jaxcook.rl.ppo import make_train

    cfg = ppo_config(layout="\n".join(TINY), num_envs=8, rollout_len=200, horizon=400, total_env_steps=8 * 200 * 3,
                     num_minibatches=1, update_epochs=1, hidden=(8,), cook_time=3, lr=3e-3)
    init, chunk, _ = make_train(cfg)
    ts = jax.jit(init)(jax.random.PRNGKey(0))  # a seed whose untrained play serves a soup in these 400-step games
    _, m, _ = jax.jit(chunk, static_argnums=1)(ts, 3)
    ret, sparse = np.asarray(m["episode_return"]), np.asarray(m["sparse_per_game"])
    np.testing.assert_array_equal(np.asarray(m["episodes"]), [0, 8, 0])
    # sparse_per_game scales an update's team reward to a 400-step game: each update holds half of every game
    assert ret[0] == 0.0 and ret[1] == (sparse[0] + sparse[1]) / 2 and ret[2] == ret[1]
    assert ret[1] > 0, "no soup served in these games: pick another seed"


def test_tiny_training_beats_random(tiny_run):
    from jaxcook.agents.play import play_games

    cfg, _, result = tiny_run
    ret = result.metrics["episode_return"]
    shaped = result.metrics["shaped_per_game"]
    assert ret.shape == (2, cfg.num_updates)
    # the random policy: the untrained network (uniform logits) playing itself
    env_params = cfg.env_spec.params()
    from jaxcook.env import Overcooked

    net = result.network
    untrained = net.init(jax.random.PRNGKey(9), jnp.zeros((1, 96), jnp.int8))
    random_ret = float(play_games(Overcooked(obs=cfg.obs), env_params, net, untrained, net, untrained,
                                  jax.random.PRNGKey(0), 64, 0, horizon=cfg.horizon).mean())
    assert random_ret < 2.0
    # both seeds learn to cook and serve: the late training return is clearly above random and above the start
    late = ret[:, -10:].mean(axis=1)
    assert (late >= random_ret + 6.0).all(), ret[:, -10:]
    assert (late > ret[:, :10].mean(axis=1) + 5.0).all()
    assert (shaped[:, -10:].mean(axis=1) > shaped[:, :5].mean(axis=1)).all()


def test_run_saves_checkpoints_with_metadata(tiny_run):
    cfg, out, result = tiny_run
    paths = sorted((out / "population").glob("*.ckpt"))
    assert [p.name for p in paths] == ["seed0_ckpt0.ckpt", "seed0_ckpt1.ckpt", "seed1_ckpt0.ckpt", "seed1_ckpt1.ckpt"]
    meta = read_metadata(out / "population" / "seed1_ckpt1.ckpt")
    assert meta["seed"] == 1 and meta["update"] == cfg.num_updates and meta["layout"] == cfg.layout
    assert meta["env_steps"] == cfg.total_env_steps and "eval_return_mean" in meta
    assert (out / "learning_curve.png").exists() and json.loads((out / "run.json").read_text())["seeds"] == [0, 1]


def test_resume_into_finished_run_errors_and_keeps_checkpoints(tiny_run):
    cfg, out, _ = tiny_run
    before = {p.name: p.read_bytes() for p in (out / "population").glob("*.ckpt")}
    with pytest.raises(RunError, match="finished run"):
        train_population(cfg, [0, 1], out, log=lambda s: None)
    with pytest.raises(RunError, match="another run"):
        train_population(ppo_config(**{**TINY_CFG, "lr": 1e-4}), [0, 1], out, log=lambda s: None)
    assert {p.name: p.read_bytes() for p in (out / "population").glob("*.ckpt")} == before


def test_finished_run_is_reused_from_its_kept_checkpoints_only(tmp_path, tiny_run):
    """allow_finished: the final kept checkpoints are the result, and the full training state is not restored
    (a run finished under an older TrainState layout must stay usable as a population)."""
    import shutil

    cfg, out, full = tiny_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    meta = read_metadata(run / "train_state.ckpt")
    save_checkpoint(run / "train_state.ckpt", {"an_older_layout": np.zeros(3, np.float32)}, meta)
    again = train_population(cfg, [0, 1], run, allow_finished=True, log=lambda s: None)
    last = max(j for _, j in full.checkpoints)
    for got, want in zip(jax.tree.leaves(again.params), jax.tree.leaves(full.params)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert sorted(again.checkpoints) == sorted(full.checkpoints)
    assert last == 1 and again.metrics["episode_return"].shape == full.metrics["episode_return"].shape


def test_interrupted_run_resumes_to_the_same_result(tmp_path, tiny_run):
    cfg, _, full = tiny_run
    short = ppo_config(**TINY_CFG)
    # train 12 of 24 updates, "crash", then resume: identical to the uninterrupted run
    calls = []

    def log(msg):
        calls.append(msg)
        if len(calls) == 1:
            raise KeyboardInterrupt

    from jaxcook.rl import runs

    hits = runs._cached_programs.cache_info().hits
    with pytest.raises(KeyboardInterrupt):
        train_population(short, [0, 1], tmp_path, chunk_updates=12, eval_games=8, log=log)
    resumed = train_population(short, [0, 1], tmp_path, chunk_updates=12, eval_games=8, log=lambda s: None)
    # both calls (an equal config) reused the fixture's programs, traced and compiled once in this process
    assert runs._cached_programs.cache_info().hits == hits + 2
    jax.tree.map(np.testing.assert_array_equal, resumed.params, full.params)
    np.testing.assert_array_equal(resumed.metrics["episode_return"], full.metrics["episode_return"])


def test_partner_play_runs_and_uses_partners(tiny_run):
    cfg, _, result = tiny_run
    pop = jax.tree.map(lambda *x: jnp.stack(x), *[result.checkpoints[k] for k in sorted(result.checkpoints)])
    fcp_cfg = ppo_config(**{**TINY_CFG, "total_env_steps": 8 * 100 * 2})
    partner = PartnerSpec.of_network(result.network, cfg.obs, 4)
    init, chunk, _ = make_train(fcp_cfg, partner)
    ts = jax.jit(init)(jax.random.PRNGKey(3))
    run = jax.jit(chunk, static_argnums=1)
    ts_trained, m, _ = run(ts, 2, pop)
    untrained = jax.tree.map(lambda *x: jnp.stack(x),
                             *[result.network.init(jax.random.PRNGKey(i), jnp.zeros((1, 96), jnp.int8))
                               for i in range(4)])
    _, m_untrained, _ = run(ts, 2, untrained)
    # the same learner meets trained partners: they cook (shaped reward flows) where untrained ones barely do
    assert float(m["shaped_per_game"].mean()) > float(m_untrained["shaped_per_game"].mean()) + 3.0
    ts = ts_trained
    assert set(np.asarray(ts.seat).tolist()) <= {0, 1} and sorted(np.asarray(ts.partner_perm).tolist()) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="partner_params are required"):
        chunk(ts, 1)


def test_scheduled_partner_order():
    order = lambda u, p, r: [int(scheduled_partner(i, u, p, r)) for i in range(u)]
    assert order(8, 4, 1) == [0, 0, 1, 1, 2, 2, 3, 3]  # block: each once, one consecutive block
    assert order(8, 2, 2) == [0, 0, 1, 1, 0, 0, 1, 1]  # cycle: in turn, revisited
    assert order(10, 3, 1) == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]  # uneven split: blocks of 3-4 in order
    assert order(7, 7, 1) == list(range(7))


def test_partner_schedules_play_the_scheduled_partner(tiny_run):
    """Block: partners 0..3 in order, one update each; the trained partner (index 1) is the one that cooks."""
    cfg, _, result = tiny_run
    trained = result.checkpoints[max(result.checkpoints)]
    rand = [result.network.init(jax.random.PRNGKey(i), jnp.zeros((1, 96), jnp.int8)) for i in range(3)]
    pop = jax.tree.map(lambda *x: jnp.stack(x), rand[0], trained, rand[1], rand[2])
    partner = PartnerSpec.of_network(result.network, cfg.obs, 4)
    block_cfg = ppo_config(**{**TINY_CFG, "total_env_steps": 8 * 100 * 4, "partner_schedule": "block"})
    init, chunk, _ = make_train(block_cfg, partner)
    _, m, _ = jax.jit(chunk, static_argnums=1)(jax.jit(init)(jax.random.PRNGKey(3)), 4, pop)
    assert np.asarray(m["partner"]).tolist() == [0, 1, 2, 3]
    shaped = np.asarray(m["shaped_per_game"])
    assert shaped[1] > 2 * np.mean(shaped[[0, 2, 3]])  # 4.75 vs 1.75 at these seeds
    # a pool that does not divide the envs: fine when one partner plays the whole batch (3 partners, 8 envs)
    init, chunk, _ = make_train(block_cfg, PartnerSpec.of_network(result.network, cfg.obs, 3))
    three = jax.tree.map(lambda *x: jnp.stack(x), rand[0], trained, rand[1])
    _, m, _ = jax.jit(chunk, static_argnums=1)(jax.jit(init)(jax.random.PRNGKey(3)), 4, three)
    assert np.asarray(m["partner"]).tolist() == [0, 0, 1, 2]  # blocks of 2, 1, 1 updates (4 x 3 // 4)
    shaped = np.asarray(m["shaped_per_game"])
    assert shaped[2] > 2 * np.mean(shaped[[0, 1, 3]])
    with pytest.raises(ValueError, match="must be a multiple"):
        make_train(ppo_config(**TINY_CFG), PartnerSpec.of_network(result.network, cfg.obs, 3))
    with pytest.raises(ValueError, match="needs >= 8 updates"):
        make_train(ppo_config(**{**TINY_CFG, "total_env_steps": 8 * 100 * 4, "partner_schedule": "cycle",
                                 "partner_rounds": 2}), partner)
    with pytest.raises(ValueError, match="unknown partner_schedule"):
        ppo_config(partner_schedule="random")


def test_crossplay_table_and_files(tiny_run, tmp_path):
    from jaxcook.agents.loading import PolicyLoadError, checkpoint_paths
    from jaxcook.evaluation.crossplay import crossplay_table, save_results

    _, out, _ = tiny_run
    paths = checkpoint_paths([out])
    res = crossplay_table(paths, checkpoint_paths([out], final_only=True), games=4)
    assert res["mean"].shape == (4, 2) and res["by_seat"].shape == (4, 2, 2)
    assert np.isfinite(res["mean"]).all() and (res["se"] >= 0).all()
    # final checkpoints (rows 1 and 3) cook with the final partners at least as well as the half-way ones
    assert res["mean"][[1, 3]].mean() >= res["mean"][[0, 2]].mean() - 5.0
    files = save_results(res, tmp_path)
    table = files["table"].read_text()
    assert table.count("\n") == 5 and files["png"].stat().st_size > 1000
    header = table.splitlines()[0].split()
    assert header[3:-1] == [p.split("/")[-1] for p in res["partners"]]  # whole names, not their last 12 characters
    assert len({len(line) for line in table.splitlines()}) == 1  # the columns line up
    with pytest.raises(PolicyLoadError, match="no checkpoints"):
        checkpoint_paths([tmp_path])


def test_cli_warm_up_default_spans_the_run_and_can_be_turned_off():
    import argparse

    from jaxcook.rl.cli import add_ppo_args, config_from_args

    p = argparse.ArgumentParser()
    add_ppo_args(p, warm_up=True)
    assert config_from_args(p.parse_args(["--total-env-steps", "3000000"])).self_play_mix == (0, 3_000_000)
    assert config_from_args(p.parse_args(["--self-play-mix", "0,0"])).self_play_mix == (0, 0)
    plain = argparse.ArgumentParser()
    add_ppo_args(plain)
    assert config_from_args(plain.parse_args([])).self_play_mix == (0, 0)


# ---- partner pools for the AA study's cooperative models: fixed seats, mixed policies, warm starts, HSP rewards

def test_fixed_partner_seats_put_each_partner_in_its_seat(tiny_run):
    """A slot with a fixed seat always meets the learner in the other seat, episode after episode; a drawn slot
    (-1) gets both seats; bad seat tuples are refused."""
    cfg, _, result = tiny_run
    pop = jax.tree.map(lambda *x: jnp.stack(x), *[result.checkpoints[k] for k in sorted(result.checkpoints)])
    from jaxcook.rl.ppo import make_trainer, seated

    seats = (0, 1, -1, 0)
    partner = PartnerSpec.of_network(result.network, cfg.obs, 4, seated=True)
    trainer = make_trainer(ppo_config(**{**TINY_CFG, "total_env_steps": 8 * 100 * 2}), partner)
    collect = jax.jit(trainer.collect)
    ts = jax.jit(trainer.init)(jax.random.PRNGKey(3))
    drawn = set()
    for _ in range(3):  # each rollout is one whole game: at its end a new partner and seat per env
        ts, _ = collect(ts, seated(pop, seats))
        slot = np.asarray(ts.partner_perm)[np.arange(8) // 2]  # each env's next partner, and the learner's seat
        for env, s in enumerate(slot):
            if seats[s] >= 0:
                assert int(ts.seat[env]) == 1 - seats[s], (env, s)
            else:
                drawn.add(int(ts.seat[env]))
    assert drawn <= {0, 1}
    # a run's first games take their seats when its first rollout starts (init draws them)
    ts0 = jax.jit(trainer.init)(jax.random.PRNGKey(4))
    first = jax.jit(lambda t, p: trainer.collect(t, p)[1][0].obs[0])(ts0, seated(pop, seats))
    slot0 = np.asarray(ts0.partner_perm)[np.arange(8) // 2]
    obs0 = np.asarray(ts0.obs)  # [8, 2, 96]: both seats' first observations
    for env, s in enumerate(slot0):
        if seats[s] >= 0:
            np.testing.assert_array_equal(np.asarray(first[env]), obs0[env, 1 - seats[s]])
    with pytest.raises(ValueError, match="seats gives each of the 4 partners"):
        seated(pop, (0, 1))
    with pytest.raises(ValueError, match="seats gives each"):
        seated(jax.tree.map(lambda x: x[:2], pop), (0, 2))


def test_pool_policy_slots_play_their_own_policy_on_their_own_observation():
    import dataclasses

    from jaxcook.agents.policy import PoolPolicy, pool_slots
    from jaxcook.env import EnvSpec, Overcooked

    @dataclasses.dataclass(frozen=True)
    class Fixed:  # plays its params (+ offset); no observation
        offset: int
        obs: None = None

        def init_carry(self, batch):
            return ()

        def act(self, params, obs, state, seat, carry, key, env_params):
            return jnp.full(seat.shape, params + self.offset, jnp.int32), carry

        def reset(self, carry, done):
            return carry

    @dataclasses.dataclass(frozen=True)
    class Probe:  # an action computed from its own observation
        obs: str = "featurized62"

        def init_carry(self, batch):
            return jnp.zeros((batch,), jnp.int32)

        def act(self, params, obs, state, seat, carry, key, env_params):
            return (obs.astype(jnp.int32).sum(-1) + params) % 6, carry + 1

        def reset(self, carry, done):
            return jnp.where(done, 0, carry)

    env_params = EnvSpec("cramped_room").params()
    env = Overcooked(obs="featurized62")
    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), 2), env_params)
    seat = jnp.asarray([0, 1], jnp.int32)
    pool = PoolPolicy((Fixed(0), Probe()))
    slots = pool_slots([jnp.asarray([1, 2]), jnp.asarray([0, 3])], [(0, 0), (1, 1), (0, 1)])
    assert np.asarray(slots.which).tolist() == [0, 1, 0]
    obs = jax.vmap(env.observe, in_axes=(0, None))(state, env_params)  # [2, 2, 62]
    expect_probe = [(int(obs[i, seat[i]].astype(jnp.int32).sum()) + 3) % 6 for i in range(2)]
    for i, want in enumerate(([1, 1], expect_probe, [2, 2])):  # each slot acts on the same two games
        one = jax.tree.map(lambda x, i=i: x[i], slots)
        action, carry = pool.act(one, None, state, seat, pool.init_carry(2), jax.random.PRNGKey(i), env_params)
        assert np.asarray(action).tolist() == list(want), i
        assert np.asarray(carry[1]).tolist() == [1, 1]  # every member's memory moves on
    with pytest.raises(ValueError, match="names model 2 of policy 0"):
        pool_slots([jnp.asarray([1, 2]), jnp.asarray([0, 3])], [(0, 2)])


def test_warm_start_trains_on_from_the_given_params_and_is_part_of_the_run(tmp_path, tiny_run):
    cfg, _, result = tiny_run
    trained = result.params  # [2 seeds, ...]
    res = train_population(cfg, [0, 1], tmp_path / "warm", chunk_updates=12, eval_games=8, log=lambda s: None,
                           max_updates=1, init_params=trained, init_info={"from": "tiny"})
    # one update of 16 Adam steps at lr 3e-3 moves each weight by at most ~16 x lr from where it started
    drift = max(float(jnp.abs(a - b).max()) for a, b in zip(jax.tree.leaves(res.params), jax.tree.leaves(trained)))
    assert drift < 16 * 3e-3 * 1.5
    fresh = train_population(cfg, [0, 1], tmp_path / "fresh", chunk_updates=12, eval_games=8, log=lambda s: None,
                             max_updates=1)
    far = max(float(jnp.abs(a - b).max()) for a, b in zip(jax.tree.leaves(fresh.params), jax.tree.leaves(trained)))
    assert far > 10 * drift
    assert json.loads((tmp_path / "warm" / "run.json").read_text())["init"] == {"from": "tiny"}
    with pytest.raises(RunError, match="another run"):  # the init is part of the run's identity
        train_population(cfg, [0, 1], tmp_path / "warm", chunk_updates=12, eval_games=8, log=lambda s: None,
                         max_updates=1, init_params=trained, init_info={"from": "elsewhere"})
    bad = jax.tree.map(lambda x: x[:1], trained)
    with pytest.raises(RunError, match="init_params have shape"):
        train_population(cfg, [0, 1], tmp_path / "bad", chunk_updates=12, eval_games=8, log=lambda s: None,
                         max_updates=1, init_params=bad)


def test_hsp_biased_reward_adds_each_players_weighted_own_events():
    """Biased (HSP) learners: one favoured (by seed) and one avoided HSP event (+-s, the rest 0); the rollout's
    rewards differ from the plain run's (same key, so the same games) by multiples of the scale only, and do
    differ; an unknown mode is refused."""
    from jaxcook.env.types import EVENT_TYPES
    from jaxcook.rl.ppo import HSP_EVENTS, hsp_weights, make_trainer

    ws = np.stack([np.asarray(hsp_weights(jax.random.PRNGKey(s), 10.0, s)) for s in range(16)])
    idx = [EVENT_TYPES.index(e) for e in HSP_EVENTS]
    assert np.all((ws == 10).sum(1) == 1) and np.all((ws == -10).sum(1) == 1)  # one favoured, one avoided
    assert [int(np.argmax(w[idx])) for w in ws] == [s % len(HSP_EVENTS) for s in range(16)]  # in turn by seed
    assert np.all(np.delete(ws, idx, axis=1) == 0) and len({w.tobytes() for w in ws}) >= 8  # of 20 pairs
    base = {**TINY_CFG, "total_env_steps": 8 * 100 * 2}
    biased = make_trainer(ppo_config(**base, biased_reward="hsp", biased_scale=5.0))
    potting = EVENT_TYPES.index("potting_onion")
    key = jax.random.PRNGKey(HSP_EVENTS.index("potting_onion"))  # the seed that favours potting
    rewards = {}
    for mode, t in (("hsp", biased), ("none", make_trainer(ppo_config(**base)))):
        _, (traj, _, _, _) = jax.jit(t.collect)(jax.jit(t.init)(key), None)  # random first policies pot now and then
        rewards[mode] = np.asarray(traj.reward)
    assert float(jax.jit(biased.init)(key).event_weights[potting]) == 5.0
    diff = rewards["hsp"] - rewards["none"]
    assert np.any(diff != 0)
    np.testing.assert_allclose(diff / 5.0, np.round(diff / 5.0), atol=1e-4)
    with pytest.raises(ValueError, match="unknown biased_reward"):
        ppo_config(biased_reward="greedy")


def test_layout_budgets_fill_only_the_budget_a_command_leaves_out():
    import argparse

    from jaxcook.rl.budgets import LAYOUT_BUDGETS, layout_budget
    from jaxcook.rl.cli import add_ppo_args, config_from_args
    from jaxcook.rl.ppo import PPOConfig

    long = LAYOUT_BUDGETS["forced_coordination"]
    assert long["total_env_steps"] > PPOConfig.total_env_steps  # the table only holds longer budgets
    p = argparse.ArgumentParser()
    add_ppo_args(p, warm_up=True, layout_budgets=True)
    for name in ("forced_coordination", "random0"):  # either naming scheme
        cfg = config_from_args(p.parse_args(["--layout", name]))
        assert (cfg.total_env_steps, cfg.shaping_horizon) == (long["total_env_steps"], long["shaping_horizon"])
        assert cfg.self_play_mix == (0, long["total_env_steps"])  # the warm-up spans the layout's run
    cramped = config_from_args(p.parse_args(["--layout", "cramped_room"]))
    assert (cramped.total_env_steps, cramped.shaping_horizon) == (PPOConfig.total_env_steps, PPOConfig.shaping_horizon)
    given = config_from_args(p.parse_args(["--layout", "forced_coordination", "--total-env-steps", "800000"]))
    assert (given.total_env_steps, given.shaping_horizon) == (800_000, long["shaping_horizon"])
    assert layout_budget("XXPXX\nO  2O\nX1  X\nXDXSX") == layout_budget("cramped_room")  # grid text: defaults
    plain = argparse.ArgumentParser()  # scripts without layout budgets keep the trainer's defaults
    add_ppo_args(plain)
    assert config_from_args(plain.parse_args(["--layout", "forced_coordination"])).total_env_steps == \
        PPOConfig.total_env_steps
