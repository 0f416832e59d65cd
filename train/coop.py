"""Cooperative models for the AA agent (seed 000), one per archetype of cluster/archetypes.py, plus one for
human-like partners. Resumable; writes RUN_DIR/coop.json, from which the AA agent is built.

Each archetype's model is fine-tuned from the generalist (the FCP agent of the main job, ``--init``) against the
archetype's neighbourhood: population members in the seat where they play like the archetype, drawn in
proportion to their weight on it (``--sharpen``), a uniform share of the whole population
(``--generalist-share``), and, if asked, a share of the BC model of the human train split (``--human-share``,
default none; BC_train, the PPO_BC partner). The human model meets BC_train at ``--human-model-share`` and the
population otherwise; its archetype is BC_train's own features and STAY count in games with the generalist (the
AA agent hands it the partners who stand still as people do). The defaults are the study's: measured in
docs/aa_study.md (1M env steps per model, lr 1e-4 and 3e-4 for the human model, no shaped reward, 40 envs = 40
partner slots).

    python train/coop.py --population runs/fcp_cramped_room/stage1 \\
        --archetypes results/archetypes/cramped_room/archetypes.json --playdata results/playdata/cramped_room
"""

import argparse

from jaxcook.archetypes.coop import CoopRecipe, train_coop_models
from jaxcook.io.cli import nonnegative_int, run_script
from jaxcook.rl.cli import add_ppo_args, config_from_args

# the cooperative models' training, where it differs from the trainer's defaults (a fine-tune of a competent
# agent: a tenth of the learning rate, 3e-4 for the human model (--human-lr), the sparse reward only, one env per
# partner slot; docs/aa_study.md)
COOP_DEFAULTS = {"num_envs": 40, "total_env_steps": 1_000_000, "lr": 1e-4, "shaping_horizon": 0}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--population", required=True, help="run directory of the population (its population/)")
    p.add_argument("--archetypes", required=True, help="archetypes.json from cluster/archetypes.py")
    p.add_argument("--playdata", required=True, help="the play-data table (path without suffix)")
    p.add_argument("--init", default=None,
                   help="the generalist the models start from: a checkpoint or a one-seed run directory "
                        "(default: runs/fcp_<layout>/stage2, the main job's FCP agent)")
    p.add_argument("--bc", default=None,
                   help="the BC model of human play (default: runs/bc/<layout>/train/model.ckpt, BC_train)")
    p.add_argument("--run-dir", default=None, help="default: runs/coop_<layout>")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    r = CoopRecipe()
    p.add_argument("--sharpen", type=float, default=r.sharpen,
                   help="a partner's weight on the archetype is raised to this power (default: %(default)s)")
    p.add_argument("--generalist-share", type=float, default=r.generalist_share,
                   help="share of uniformly drawn population members in each archetype model's pool "
                        "(default: %(default)s)")
    p.add_argument("--human-share", type=float, default=r.human_share,
                   help="share of BC_train in each archetype model's pool (default: %(default)s)")
    p.add_argument("--no-human-model", action="store_true", help="no model (and archetype) for human-like partners")
    p.add_argument("--human-model-share", type=float, default=r.human_model_share,
                   help="share of BC_train in the human model's pool (default: %(default)s)")
    p.add_argument("--human-lr", type=float, default=r.human_lr,
                   help="the human model's learning rate (default: %(default)s; the others train at --lr)")
    add_ppo_args(p)
    p.set_defaults(**COOP_DEFAULTS)
    a = p.parse_args(argv)
    config = config_from_args(a, checkpoint_fractions=(1.0,))
    recipe = CoopRecipe(sharpen=a.sharpen, generalist_share=a.generalist_share, human_share=a.human_share,
                        human_model=not a.no_human_model, human_model_share=a.human_model_share,
                        human_lr=a.human_lr)
    run_dir = a.run_dir or f"runs/coop_{config.layout}"
    init = a.init or f"runs/fcp_{config.layout}/stage2"
    uses_bc = recipe.human_model or recipe.human_share > 0
    bc = a.bc or (f"runs/bc/{config.layout}/train/model.ckpt" if uses_bc else None)
    out = train_coop_models(a.population, a.archetypes, a.playdata, config, run_dir, init=init, bc=bc, recipe=recipe,
                            seed=a.seed, chunk_updates=a.chunk_updates)
    for m in out["models"]:
        print(f"{m['name']}: {m['pool']['bc']}/{m['pool']['slots']} partner slots BC_train; return with its "
              f"partners {m['final_return_with_partners']:.1f} -> {m['model']}")
    print(f"wrote {run_dir}/coop.json")


if __name__ == "__main__":
    run_script(main)
