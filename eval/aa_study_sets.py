"""The AA study over disjoint held-out sets: each set's eval/aa_study.py result, and all of them pooled, with
confidence intervals, and each agent's difference to FCP and PPO_SP with unseen self-play partners, to PPO_BC and
FCP with the human proxy, and to FCP and PPO_BC with the biased partners, paired by (partner, seat) cell. What
holds in every set is what the README may say.

    python eval/aa_study.py ... --heldout runs/heldout_cramped_room --out results/aa_study_heldout
    python eval/aa_study.py ... --heldout runs/heldout200_cramped_room --out results/aa_study_heldout200
    python eval/aa_study_sets.py results/aa_study_heldout results/aa_study_heldout200 --out results/aa_study_sets
"""

import argparse
import json
from pathlib import Path

from jaxcook.evaluation.aa_study import compare_sets, format_sets
from jaxcook.io.cli import fraction, run_script
from jaxcook.io.provenance import provenance

# (title, partner groups pooled, the agents each is compared with, per held-out set): unseen self-play partners drawn
# from each held-out set, pooled over the sets; the human proxy and the biased partners are the same partners in
# every set, played with the same keys (the same games), so they are read from the first set only
COMPARISONS = (("unseen self-play partners", ("held-out seeds", "near archetypes"), ("FCP", "PPO_SP"), True),
               ("the human proxy", ("H_proxy",), ("PPO_BC", "FCP"), False),
               ("biased (HSP) partners", ("biased (HSP)",), ("FCP", "PPO_BC"), False))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", help="eval/aa_study.py output folders (aa_study.json), one per held-out set")
    p.add_argument("--level", type=fraction, default=0.95, help="confidence level (default: %(default)s)")
    p.add_argument("--out", default="results/aa_study_sets", help="output folder (default: %(default)s)")
    a = p.parse_args(argv)
    if len(a.results) < 2:
        raise ValueError("give at least two result folders (disjoint held-out sets)")
    results = {}
    for d in a.results:
        f = Path(d) / "aa_study.json"
        if not f.is_file():
            raise ValueError(f"{f}: no such file (run eval/aa_study.py --out {d})")
        results[Path(d).name] = json.loads(f.read_text())
    out, texts = {}, []
    first = next(iter(results))
    for title, groups, baselines, per_set in COMPARISONS:
        these = results if per_set else {first: results[first]}
        if not all(g in r["groups"] for r in these.values() for g in groups):
            continue  # e.g. a study run without --biased
        for baseline in baselines:
            if not all(baseline in r["agents"] for r in these.values()):
                continue
            cmp = compare_sets(these, groups=groups, baseline=baseline, level=a.level)
            out[f"{title} vs {baseline}"] = cmp
            texts.append(f"== {title}, vs {baseline}\n" + format_sets(cmp))
    if not out:
        raise ValueError("the results share no partner group and baseline to compare (see eval/aa_study.py)")
    out["provenance"] = provenance(inputs={n: r.get("provenance") for n, r in results.items()})
    text = "\n\n".join(texts)
    outdir = Path(a.out)
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / "sets.txt").write_text(text + "\n")
    (outdir / "sets.json").write_text(json.dumps(out, indent=1))
    print(text)
    print(f"wrote {outdir / 'sets.txt'}, {outdir / 'sets.json'}")


if __name__ == "__main__":
    run_script(main)
