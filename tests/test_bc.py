"""Behaviour cloning, the BC agent's unstuck rule, PPO_BC and the human-proxy evaluation on small budgets."""

import json
import re

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHARED

from jaxcook.agents.policy import BCPolicy, init_history, push_history, unstuck_probs
from jaxcook.env import EnvSpec, Overcooked
from jaxcook.env.types import Action
from jaxcook.human.bc import BCDataset, bc_config, bc_dataset, load_bc, save_bc, train_bc
from jaxcook.io.checkpoints import CheckpointError, save_checkpoint

N, S, E, W, STAY, INTERACT = (int(a) for a in (Action.NORTH, Action.SOUTH, Action.EAST, Action.WEST, Action.STAY,
                                               Action.INTERACT))


# ------------------------------------------------------------------------------------------ unstuck rule

def _hist(entries, count):
    h = init_history(1, 3)
    for pos, d, a in entries:
        h = push_history(h, jnp.asarray([pos], jnp.int32), jnp.asarray([d], jnp.int32), jnp.asarray([a], jnp.int32))
    return h.replace(count=jnp.asarray([count], jnp.int32))


def test_unstuck_removes_the_last_actions_only_when_stuck():
    probs = jnp.asarray([[0.5, 0.1, 0.1, 0.1, 0.1, 0.1]])
    here, d = jnp.asarray([[1, 1]]), jnp.asarray([0])
    same = [((1, 1), 0, N), ((1, 1), 0, N), ((1, 1), 0, INTERACT)]
    out = np.asarray(unstuck_probs(probs, _hist(same, 4), here, d))[0]
    np.testing.assert_allclose(out, [0, 0.25, 0.25, 0.25, 0.25, 0], atol=1e-6)
    # fewer than stuck_time + 1 recorded actions (the reference's full history): not stuck yet
    np.testing.assert_allclose(np.asarray(unstuck_probs(probs, _hist(same, 3), here, d)), probs, atol=1e-6)
    # moved, or turned, within the window: not stuck
    moved = [((1, 2), 0, N)] + same[1:]
    np.testing.assert_allclose(np.asarray(unstuck_probs(probs, _hist(moved, 4), here, d)), probs, atol=1e-6)
    np.testing.assert_allclose(np.asarray(unstuck_probs(probs, _hist(same, 4), here, jnp.asarray([2]))), probs,
                               atol=1e-6)
    # all mass on the removed actions: uniform over the others instead of the reference's 0/0
    peaked = jnp.asarray([[1.0, 0, 0, 0, 0, 0]])
    np.testing.assert_allclose(np.asarray(unstuck_probs(peaked, _hist(same, 4), here, d))[0],
                               [0, 0.25, 0.25, 0.25, 0.25, 0], atol=1e-6)


class _FixedNet:
    """A 'network' whose policy ignores the observation: fixed logits (params)."""

    def apply(self, params, obs):
        logits = jnp.broadcast_to(params, obs.shape[:-1] + params.shape[-1:])
        return distrax.Categorical(logits=logits), jnp.zeros(obs.shape[:-1])


def _walk(policy, steps=12):
    """Seat 0 of cramped_room under a policy that always prefers NORTH (argmax), partner staying."""
    env = Overcooked(obs="featurized62", obs_dtype=jnp.float32)
    params = EnvSpec("cramped_room").params()
    logits = jnp.asarray([5.0, 1.0, 2.0, 0.0, 0.0, 0.0])
    _, state = env.reset(jax.random.PRNGKey(0), params)
    carry = policy.init_carry(1)
    step = jax.jit(env.step_env)
    act = jax.jit(lambda o, st, c, k: policy.act(logits, o, jax.tree.map(lambda x: x[None], st),
                                                 jnp.zeros((1,), jnp.int32), c, k, params))
    actions, positions = [], []
    for t in range(steps):
        obs = env.observe(state, params)[0][None]
        a, carry = act(obs, state, carry, jax.random.PRNGKey(t))
        actions.append(int(a[0]))
        state, _ = step(state, jnp.asarray([a[0], STAY], jnp.int32), params)
        positions.append(tuple(int(v) for v in state.pos[0]))
    return actions, positions


def test_bc_agent_gets_unstuck_against_a_wall():
    net = _FixedNet()
    frozen, _ = _walk(BCPolicy(net, stuck_time=0, stochastic=False))
    assert frozen == [N] * 12  # walks into the counter above (1, 1) and stays there forever
    actions, positions = _walk(BCPolicy(net, stuck_time=3, stochastic=False))
    # 1 move + 3 bumps, then stuck at the 5th decision: NORTH is removed and the next best (EAST) is taken
    assert actions[:4] == [N, N, N, N] and actions[4] == E
    assert len(set(positions)) > 1


# ---------------------------------------------------------------------------------------- training

@pytest.fixture(scope="module")
def cramped_slice(human_data):
    tr = human_data["train"]["cramped_room"]
    keep = np.isin(tr.trial, tr.trial_ids[:2])
    return bc_dataset(tr.select(keep), obs="featurized62")


def test_bc_dataset_uses_both_seats(cramped_slice, human_data):
    ds = cramped_slice
    n = len(ds) // 2
    assert ds.obs.shape == (2 * n, 62) and ds.obs.dtype == np.float32
    assert (ds.seat[:n] == 0).all() and (ds.seat[n:] == 1).all()
    tr = human_data["train"]["cramped_room"]
    first = tr.trial_slices()[int(tr.trial_ids[0])]
    np.testing.assert_array_equal(ds.actions[: first.stop - first.start], tr.actions[first, 0])
    val = ds.validation_mask(0.15)
    assert 0.13 < val.mean() < 0.17
    for tid in np.unique(ds.trial):  # the held-out rows are the end of every trial
        rows = ds.trial == tid
        assert ds.step[rows & val].min() > ds.step[rows & ~val].max()


def test_bc_loss_decreases_on_a_small_slice(cramped_slice, tmp_path):
    cfg = bc_config(epochs=6, checkpoint_fractions=(0.5, 1.0), patience=0)
    res = train_bc(cramped_slice, cfg, log=lambda s: None)
    h = res.history
    assert h["train_loss"][-1] < h["train_loss"][0] < np.log(6)
    assert h["val_acc"][-1] > 0.6  # STAY alone is about 0.7 of the data; far above chance (1/6)
    assert res.stage_epochs == {0: 3, 1: 6} and res.best_epoch == 6
    paths = save_bc(res, cramped_slice, tmp_path / "bc")
    net, params, meta = load_bc(paths["model"], layout="cramped_room")
    assert meta["kind"] == "bc" and meta["obs"] == "featurized62" and meta["epoch"] == 6
    jax.tree.map(np.testing.assert_array_equal, params, res.params)
    with pytest.raises(CheckpointError, match="layout"):
        load_bc(paths["model"], layout="counter_circuit")
    save_checkpoint(tmp_path / "other.ckpt", params, {"kind": "selfplay", "layout": "cramped_room"})
    with pytest.raises(CheckpointError, match="not a BC checkpoint"):
        load_bc(tmp_path / "other.ckpt")


def test_early_stopping_and_restore_best(cramped_slice):
    # a learning rate this high overfits/oscillates quickly: patience stops the run, restore keeps the best
    cfg = bc_config(epochs=40, patience=2, restore_best=True, lr=3e-2)
    res = train_bc(cramped_slice, cfg, log=lambda s: None)
    run = len(res.history["val_loss"])
    assert res.stopped_early and run < 40
    assert res.best_epoch == int(np.argmin(res.history["val_loss"])) + 1 == run - 2
    with pytest.raises(ValueError, match="unknown BC config key"):
        bc_config(epoch=3)
    with pytest.raises(ValueError, match="featurized"):
        bc_config(obs="lossless20")


def test_bc_reproduces_a_fitted_state_action_mapping():
    rng = np.random.default_rng(0)
    protos = rng.normal(size=(12, 62)).astype(np.float32)
    labels = np.arange(12) % 6
    reps = 40  # each (state, action) pair seen at 40 steps of 2 trials
    obs = np.tile(protos, (reps, 1))
    ds = BCDataset(layout="cramped_room", obs_name="featurized62", obs=obs,
                   actions=np.tile(labels, reps).astype(np.int32), trial=np.repeat([0, 1], len(obs) // 2),
                   seat=np.zeros(len(obs), np.int8),
                   step=np.tile(np.repeat(np.arange(reps // 2), 12), 2).astype(np.int32))
    res = train_bc(ds, bc_config(epochs=30, batch_size=32, lr=3e-3), log=lambda s: None)
    dist, _ = res.network.apply(res.params, jnp.asarray(protos))
    np.testing.assert_array_equal(np.asarray(jnp.argmax(dist.logits, -1)), labels)
    assert float(dist.probs[jnp.arange(12), labels].min()) > 0.9


# ------------------------------------------------------------------------------ PPO_BC and evaluation

@pytest.fixture(scope="module")
def bc_root(cramped_slice, tmp_path_factory):
    root = tmp_path_factory.mktemp("bc")
    for split, seed in (("train", 0), ("test", 1)):
        res = train_bc(cramped_slice, bc_config(epochs=3, seed=seed), log=lambda s: None)
        save_bc(res, cramped_slice, root / "cramped_room" / split, split=split)
    return root


@pytest.fixture(scope="module")
def ppo_bc_run(bc_root, tmp_path_factory):
    from jaxcook.rl.ppo import ppo_config
    from jaxcook.rl.ppo_bc import run_ppo_bc

    cfg = ppo_config(layout="cramped_room", num_envs=8, rollout_len=50, horizon=400, total_env_steps=8 * 50 * 4,
                     num_minibatches=2, update_epochs=1, hidden=(16, 16), checkpoint_fractions=(0.5, 1.0),
                     self_play_mix=(0, 800))
    out = tmp_path_factory.mktemp("ppo_bc")
    bc = [bc_root / "cramped_room" / "train" / "model.ckpt"]
    return cfg, out, bc, run_ppo_bc(cfg, [0, 1], out, bc, chunk_updates=2, log=lambda s: None)


def test_ppo_bc_smoke_run(ppo_bc_run, bc_root):
    from jaxcook.io.checkpoints import read_metadata
    from jaxcook.rl.ppo import ppo_config
    from jaxcook.rl.ppo_bc import run_ppo_bc
    from jaxcook.rl.runs import RunError

    cfg, out, bc, result = ppo_bc_run
    m = result.metrics
    assert m["episode_return"].shape == (2, 4) and np.isfinite(m["policy_loss"]).all()
    # the self-play warm-up: chance 1 at the start, falling linearly to 0 at 800 env steps
    np.testing.assert_allclose(m["self_play_chance"][0], [1.0, 0.5, 0.0, 0.0])
    meta = read_metadata(result.checkpoint_paths[(0, 1)])
    assert meta["kind"] == "ppo_bc" and meta["partner"]["models"][0]["path"] == str(bc[0])
    assert meta["partner"]["stuck_time"] == 3
    with pytest.raises(RunError, match="another run"):  # same dir, another BC partner: refused
        run_ppo_bc(cfg, [0, 1], out, [bc_root / "cramped_room" / "test" / "model.ckpt"], log=lambda s: None)
    with pytest.raises(CheckpointError, match="layout"):
        run_ppo_bc(ppo_config(**{**cfg.__dict__, "layout": "counter_circuit"}), [0], out.parent / "x", bc,
                   log=lambda s: None)


def test_human_proxy_evaluation_and_report(ppo_bc_run, bc_root, tmp_path):
    from jaxcook.evaluation.human_proxy import ROWS, evaluate_layout, headline_checks, save_report

    _, out, _, _ = ppo_bc_run
    res = evaluate_layout("cramped_room", out, out, bc_root, games=2)
    assert set(res["results"]) == set(ROWS)
    for mean, se in res["results"].values():
        assert np.isfinite(mean) and mean >= 0 and se >= 0
    assert res["num_seeds"] == {"PPO_SP": 2, "PPO_BC": 2}
    files = save_report({"cramped_room": res}, tmp_path)
    text = files["table"].read_text()
    assert "PPO_BC+H_proxy idx1" in text and "156.4" in text  # ours beside the published number
    assert set(headline_checks({"cramped_room": res})["cramped_room"]) == {
        "ppo_bc_beats_ppo_sp_with_h_proxy", "sp_sp_above_both", "bc_h_proxy_within_25pct"}
    saved = json.loads(files["json"].read_text())
    assert saved["results"]["cramped_room"]["results"]["SP+SP"]
    # what made it: the runs' configs as trained, and the code's commit
    run = saved["provenance"]["runs"]["cramped_room/PPO_BC"]
    assert run["dir"] == str(out) and run["config"]["self_play_mix"] == [0, 800]
    assert set(saved["provenance"]) >= {"commit", "dirty", "jaxcook", "time"}
    assert files["png"].stat().st_size > 10_000


def test_bc_seed_spread_summarises_bc_models_of_several_seeds(bc_root, cramped_slice, tmp_path):
    from jaxcook.evaluation.human_proxy import BC_ROWS, bc_pairings, bc_seed_spread, bc_seed_table

    other = tmp_path / "bc_seed2"
    for split, seed in (("train", 2), ("test", 3)):
        res = train_bc(cramped_slice, bc_config(epochs=3, seed=seed), log=lambda s: None)
        save_bc(res, cramped_slice, other / "cramped_room" / split, split=split)
    spread = bc_seed_spread(["cramped_room"], [bc_root, other], games=2, log=lambda s: None)["cramped_room"]
    # each root's rows are its BC pairings (evaluate_layout takes its BC rows from the same function)
    assert spread["per_root"][1] == bc_pairings("cramped_room", other, games=2)
    assert spread["per_root"][0] != spread["per_root"][1]  # other models, other results
    for row in BC_ROWS:
        means = np.array([r[row][0] for r in spread["per_root"]])
        m, se, lo, hi = spread["summary"][row]
        assert m == pytest.approx(means.mean()) and lo == means.min() and hi == means.max()
        assert se == pytest.approx(means.std(ddof=1) / np.sqrt(2))
    table = bc_seed_table({"cramped_room": spread})
    assert "BC+H_proxy idx0" in table and "103.5" in table  # beside the published number


def test_styles_study_comparison_and_report(ppo_bc_run, bc_root, tmp_path):
    from jaxcook.evaluation.styles_study import compare_runs, format_table, partner_scores, save_report

    _, out, _, result = ppo_bc_run
    h = bc_root / "cramped_room" / "test" / "model.ckpt"
    res = compare_runs({"a": out}, {"H_proxy": h}, "cramped_room", games=2, tail=0.5, log=lambda s: None)
    ret = result.metrics["episode_return"]  # [2 seeds, 4 updates]: the tail is the last 2 updates
    assert res["a"]["train_return"][0] == pytest.approx(float(ret[:, -2:].mean()), rel=1e-6)
    sc = partner_scores(out, h, "cramped_room", games=2)
    assert sc.shape == (2,) and res["a"]["per_seed"]["H_proxy"] == pytest.approx(sc.tolist())
    assert res["a"]["seeds"] == 2 and res["a"]["env_steps"] == 8 * 50 * 4
    assert "H_proxy" in format_table(res, ["H_proxy"])
    files = save_report(res, ["H_proxy"], {"a": out}, tmp_path, "cramped_room")
    assert files["curves"].stat().st_size > 5_000 and files["scores"].exists()
    prov = json.loads(files["json"].read_text())["provenance"]
    assert prov["runs"]["a"]["config"]["num_envs"] == 8 and prov["partners"] == ["H_proxy"]
    with pytest.raises(Exception, match="not cramped_room|trained on"):
        partner_scores(out, h, "counter_circuit", games=2)


def test_pool_num_envs_splits_the_envs_into_equal_partner_groups():
    from jaxcook.rl.ppo_bc import pool_num_envs

    assert [pool_num_envs(k) for k in (1, 2, 3, 4, 5, 6, 7, 8, 16, 32)] == [16, 16, 15, 16, 15, 18, 14, 16, 16, 32]
    assert pool_num_envs(3, 18) == 18 and pool_num_envs(4, 6) == 8  # a tie goes up
    for k in range(1, 40):
        assert pool_num_envs(k) % k == 0 and pool_num_envs(k) >= k
    with pytest.raises(ValueError, match="pool size"):
        pool_num_envs(0)


def test_published_numbers_match_the_reference_file():
    from jaxcook.evaluation.published import PUBLISHED_2019

    path = SHARED / "reference" / "published_results.md"
    if not path.exists():
        pytest.skip("reference file not found")
    rows = {}
    for line in path.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        vals = [re.match(r"([\d.]+) ± ([\d.]+)", c) for c in cells[1:]]
        if len(cells) == 6 and all(vals):
            rows[cells[0]] = tuple((float(v.group(1)), float(v.group(2))) for v in vals)
    names = {"SP+SP": "SP+SP (PPO_SP+PPO_SP)", "BC_train+BC_train": "BC_train+BC_train",
             "H_proxy+H_proxy": "BC_test+BC_test (H_proxy self-play)"}
    for key, value in PUBLISHED_2019.items():
        label = names.get(key) or next(k for k in rows if k.startswith((key + " ", key.replace(" idx", ", idx") + " ")))
        assert rows[label] == value, key


def _fitted_mapping_dataset(reps=40):
    rng = np.random.default_rng(0)
    protos = rng.normal(size=(12, 62)).astype(np.float32)
    labels = np.arange(12) % 6
    obs = np.tile(protos, (reps, 1))
    return BCDataset(layout="cramped_room", obs_name="featurized62", obs=obs,
                     actions=np.tile(labels, reps).astype(np.int32), trial=np.repeat([0, 1], len(obs) // 2),
                     seat=np.tile(np.repeat(np.array([0, 1], np.int8), 6), reps),
                     step=np.tile(np.repeat(np.arange(reps // 2), 12), 2).astype(np.int32))


def test_successive_halving_keeps_the_better_half_and_continues_training():
    from jaxcook.human.bc_search import SearchSpace, successive_halving

    ds = _fitted_mapping_dataset()
    space = SearchSpace(layers=(1, 2), units=(16,), activations=("relu", "tanh"), lrs=(1e-5, 1e-2))
    res = successive_halving(ds, space, bc_config(batch_size=32), min_epochs=1, max_epochs=8, log=lambda s: None)
    assert len(res.configs) == 8
    assert [r["epochs"] for r in res.rungs] == [1, 2, 4, 8]  # 8 configs -> 4 -> 2 -> 1, each rung twice as long
    assert [len(r["configs"]) for r in res.rungs] == [8, 4, 2, 1]
    for r, nxt in zip(res.rungs, res.rungs[1:]):  # the kept half are the most accurate of the rung
        acc = dict(zip(r["configs"], r["val_acc"]))
        assert nxt["configs"] == r["kept"] and len(r["kept"]) == len(r["configs"]) // 2
        assert min(acc[i] for i in r["kept"]) >= max(acc[i] for i in acc if i not in r["kept"])
    assert all(res.configs[i].lr == 1e-2 for i in res.rungs[1]["configs"])  # a tiny learning rate is dropped
    assert res.best.lr == 1e-2 and res.best_val_acc == max(res.rungs[-1]["val_acc"])
    assert res.table()[0]["val_acc"] == res.best_val_acc
    with pytest.raises(ValueError, match="eta"):
        successive_halving(ds, space, eta=1)


def test_bc_players_subset_and_activation_roundtrip(tmp_path):
    ds = _fitted_mapping_dataset()
    sub = ds.players([(0, 1), (1, 0)])
    assert len(sub) == len(ds) // 2 and set(zip(sub.trial.tolist(), sub.seat.tolist())) == {(0, 1), (1, 0)}
    with pytest.raises(ValueError, match=r"no samples of player\(s\)"):
        ds.players([(7, 0)])
    res = train_bc(ds, bc_config(epochs=2, batch_size=32, hidden=(24, 24, 24), activation="tanh"), log=lambda s: None)
    paths = save_bc(res, ds, tmp_path / "m")
    net, params, meta = load_bc(paths["model"])
    assert meta["activation"] == "tanh" and net.activation == "tanh" and tuple(net.hidden) == (24, 24, 24)
    x = jnp.asarray(ds.obs[:5])
    np.testing.assert_allclose(net.apply(params, x)[0].logits, res.network.apply(res.params, x)[0].logits, rtol=1e-6)
    with pytest.raises(ValueError, match="unknown activation"):
        bc_config(activation="swish")
