"""A run in phases behind an injected coordinator, the one checkpoint selection of the chunk driver and the fused
chunk, and FCP's warm start."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
from test_env_spec import ODD

from jaxcook.rl.distributed import JaxCoordinator, LocalCoordinator, coordinator
from jaxcook.rl.ppo import checkpoint_slots, ppo_config
from jaxcook.rl.runs import Run, train_population

# test_env_spec.py's run: the same programs, read back from the suite's compile cache whichever worker compiled them
CFG = ODD


class Recording(LocalCoordinator):
    """One process, every collective call counted."""

    def __init__(self):
        self.agreed, self.lead_calls, self.broadcasts = [], 0, 0

    def agree(self, value, what):
        self.agreed.append((what, value["run"]["seeds"]))

    def on_lead(self, fn, error=ValueError):
        self.lead_calls += 1
        return fn()

    def broadcast(self, tree, template=None):
        self.broadcasts += 1
        return super().broadcast(tree, template)


def test_one_process_needs_no_collectives():
    assert type(coordinator()) is LocalCoordinator and not isinstance(coordinator(), JaxCoordinator)


def test_a_run_agrees_reads_and_writes_through_its_coordinator(tmp_path):
    cfg = ppo_config(**CFG)
    c = Recording()
    res = train_population(cfg, [0, 1], tmp_path / "r", chunk_updates=2, eval_games=2, log=lambda s: None,
                           coordinator=c)
    # open, each of the two chunks' saves, the kept checkpoints: all on the lead, through the coordinator
    assert c.agreed == [("the run (r)", [0, 1])] and c.lead_calls == 4 and c.broadcasts == 1
    assert res.finished and sorted(res.checkpoints) == [(0, 0), (0, 1), (1, 0), (1, 1)]

    again = Recording()
    run = Run(cfg, [0, 1], tmp_path / "r", allow_finished=True, log=lambda s: None, coordinator=again)
    run.open()
    assert run.finished
    run.start()  # a finished run: its metrics read back, nothing trained
    assert run.train() == 0 and run.done == cfg.num_updates
    out = run.result()
    jax.tree.map(np.testing.assert_array_equal, out.params, jax.tree.map(np.asarray, res.params))
    np.testing.assert_array_equal(out.metrics["episode_return"], res.metrics["episode_return"])


def test_the_chunk_driver_and_the_fused_chunk_select_checkpoints_alike():
    updates = np.asarray([1, 5, 9], np.int32)
    for start, k in ((0, 4), (4, 4), (8, 4), (2, 10)):
        host = checkpoint_slots(start, k, updates)
        graph = jax.jit(lambda s, k=k: checkpoint_slots(s, k, jnp.asarray(updates)))(jnp.int32(start))
        assert isinstance(host[0], np.ndarray)
        for a, b in zip(host, graph):
            np.testing.assert_array_equal(a, np.asarray(b))
    index, inside = checkpoint_slots(4, 4, updates)
    assert index.tolist() == [0, 1, 3] and inside.tolist() == [False, True, False]


def test_fcp_warm_start_begins_stage_2_at_the_populations_best_final_checkpoint(tmp_path):
    """``run_fcp(warm_start=True)``: the FCP agent starts from the final checkpoint with the best self-play
    evaluation (with a learning rate of 1e-30 it ends there), and stage 2's run records it."""
    from jaxcook.rl.fcp import best_member, fcp_stage2_config, run_fcp

    sp = ppo_config(**CFG)
    fcp = fcp_stage2_config(sp, 2 * len(sp.checkpoint_fractions), lr=1e-30, checkpoint_fractions=(1.0,),
                            self_play_mix=(0, 0))
    s1, s2 = run_fcp(sp, fcp, 2, tmp_path, chunk_updates=2, eval_games=2, log=lambda s: None, warm_start=True)
    seed, k = best_member(s1)
    last = max(j for _, j in s1.checkpoints)
    assert k == last and s1.evaluations[(seed, k)] == max(s1.evaluations[(s, last)] for s in (0, 1))
    start = s1.checkpoints[(seed, k)]
    jax.tree.map(lambda a, b: np.testing.assert_allclose(np.asarray(a)[0], b, atol=1e-12), s2.params, start)
    other = s1.checkpoints[(1 - seed, k)]
    assert max(float(np.max(np.abs(np.asarray(a) - b))) for a, b in zip(jax.tree.leaves(start),
                                                                         jax.tree.leaves(other))) > 1e-3
    init = json.loads((tmp_path / "stage2" / "run.json").read_text())["init"]
    assert init == {"path": f"seed{seed}_ckpt{k}.ckpt", "seed": seed, "checkpoint": k}
    assert best_member(s1.__class__(**{**s1.__dict__, "evaluations": {(0, last): 5.0, (1, last): 5.0}})) == (0, last)
