"""The human study's analysis (seed 000, Tables II-VII) on a per-game table: descriptives per agent, Friedman's
test, pairwise Wilcoxon signed-rank tests with JZS and Bayesian signed-rank BF10, for score and rating; a
figure per measure, per-participant tables, and each participant's archetype weights and play-style cluster
beside the AA agent's score with them.

    python eval/human_study.py --db results/study/study.sqlite --study study.toml --out results/human_study
    python eval/human_study.py games.csv --study study.toml --out results/human_study
    python eval/human_study.py games.csv --rating cooperative --agents AA,SelfPlay,HumanTrained,Random \\
        --archetypes weights.csv --aa-agent AA --out results/human_study

--db: the study server's database (eval/study_server.py; the finished games of participants who completed the
study, with their answers; --study is required). With --db, every participant's archetype weights are computed
from their recorded games (replayed; the AA agent's own alignment of their features over their study games) on
the archetypes of the study's AA agent (--aa-agent, or --coop COOP_JSON), and with --clusters their play-style
cluster under a saved style clustering (cluster/styles.py's output); written to profiles.csv.

games.csv (e.g. the admin view's export): one line per study game with the columns participant, agent (the
researcher's name), position (1-based), score, and the rating question's column (with --study: its first
per-game Likert question; else --rating, default "rating"); other columns (answers) are ignored.
weights.csv: participant, an optional cluster, and one column per archetype weight. See docs/human_study.md.
"""

import argparse
import json
from pathlib import Path

from jaxcook.archetypes.coop import read_coop
from jaxcook.io.cli import nonnegative_int, positive_float, positive_int, run_script
from jaxcook.study.analysis import (
    R_MEDIUM,
    AnalysisError,
    analyse,
    archetype_link,
    format_analysis,
    format_archetype_link,
    game_table,
    participant_rows,
    plot_measure,
    read_games_csv,
    write_csv,
)
from jaxcook.study.config import load_study
from jaxcook.study.profiles import archetype_weights, participant_play, profile_rows, study_coop, style_clusters
from jaxcook.study.store import game_rows


def _read_weights(path):
    rows = read_games_csv(path)
    if not rows or "participant" not in rows[0]:
        raise AnalysisError(f"{path}: expected a header with participant, an optional cluster and weight columns")
    cols = [c for c in rows[0] if c not in ("participant", "cluster")]
    if len(cols) < 2:
        raise AnalysisError(f"{path}: at least 2 weight columns, got {cols}")
    weights = []
    for i, row in enumerate(rows, start=1):
        try:
            weights.append([float(row[c]) for c in cols])
        except (TypeError, ValueError):
            raise AnalysisError(f"{path}: row {i}: weights must be numbers, got {[row[c] for c in cols]}") from None
    clusters = [row["cluster"] for row in rows] if "cluster" in rows[0] else None
    return [row["participant"] for row in rows], weights, clusters


def _profiles(a, study, out):
    """(participants, weights, clusters) from the recorded games, and the profiles.csv written; ``(None,
    None)`` when there are no archetypes to weigh on (no AA agent in the study and no --coop)."""
    coop = a.coop or (study_coop(study, a.aa_agent) if a.aa_agent in study.agent_names else None)
    if coop is None and not a.clusters:
        return None, None
    plays = participant_play(a.db, study, completed_only=not a.all_participants)
    if not plays:
        raise AnalysisError(f"{a.db}: no finished study games to read the participants' play from")
    weights = clusters = None
    if coop is not None:
        info = read_coop(coop)
        layouts = sorted({p.layout for p in plays})
        if info["layout"] and layouts != [info["layout"]]:
            raise AnalysisError(f"{coop}: the archetypes are of {info['layout']}, the study's games of {layouts}")
        weights = archetype_weights(plays, info["archetypes"], info["horizon"], info["features"], info["stays"])
    if a.clusters:
        clusters = style_clusters(plays, a.clusters)[0]
    path = write_csv(profile_rows(plays, weights, clusters), out / "profiles.csv")
    if weights is None:
        return None, path
    ids = [str(p.participant) for p in plays]
    return (ids, weights, None if clusters is None else [str(c) for c in clusters]), path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("games", nargs="?", default=None, help="the per-game table (CSV); or --db")
    p.add_argument("--db", default=None, help="the study server's SQLite database (with --study)")
    p.add_argument("--all-participants", action="store_true",
                   help="with --db: also the games of participants who did not finish (default: finished only)")
    p.add_argument("--study", default=None, help="the study file: agent order, rating question and its scale")
    p.add_argument("--score", default="score", help="the score column (default: %(default)s)")
    p.add_argument("--rating", default=None, help="the rating column (default: the study's first per-game "
                                                   "Likert question, else 'rating')")
    p.add_argument("--agents", default=None, help="comma-separated agent order (default: the study's, else sorted)")
    p.add_argument("--prior-r", type=positive_float, default=R_MEDIUM,
                   help="Cauchy prior scale of the Bayes factors (default: sqrt(2)/2)")
    p.add_argument("--samples", type=positive_int, default=5000,
                   help="signed-rank BF: draws per chain (default: %(default)s)")
    p.add_argument("--chains", type=positive_int, default=4, help="signed-rank BF: chains (default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="signed-rank BF: seed (default: %(default)s)")
    p.add_argument("--no-signed-rank", action="store_true", help="skip the Bayesian signed-rank test (MCMC)")
    p.add_argument("--no-plot", action="store_true", help="no figures (they need matplotlib)")
    p.add_argument("--archetypes", default=None, help="CSV: participant, [cluster], archetype weights")
    p.add_argument("--aa-agent", default="AA", help="the AA agent's name: its score is set against the weights, and "
                                                     "with --db its coop.json's archetypes weigh the participants")
    p.add_argument("--coop", default=None, help="with --db: the coop.json whose archetypes weigh the participants "
                                                "(default: the study's --aa-agent's)")
    p.add_argument("--clusters", default=None, help="with --db: a style clustering (clusters.json of "
                                                    "cluster/styles.py, or its folder) for each participant's cluster")
    p.add_argument("--out", default="results/human_study", help="output directory (default: %(default)s)")
    a = p.parse_args(argv)
    if not a.no_plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise AnalysisError("the figures need matplotlib (pip install 'jaxcook[viz]'); or pass --no-plot") from None

    if (a.games is None) == (a.db is None):
        raise AnalysisError("give the per-game table (games.csv) or --db DATABASE, one of them")
    if a.db and not a.study:
        raise AnalysisError("--db needs --study (the study file names the agents and questions)")
    if (a.coop or a.clusters) and not a.db:
        raise AnalysisError("--coop and --clusters read the recorded games: they need --db")
    if a.archetypes and (a.coop or a.clusters):
        raise AnalysisError("--archetypes gives the weights as a table; --coop/--clusters compute them: one of them")
    agents, rating, scales, study = None, a.rating, {}, None
    if a.study:
        study = load_study(a.study, check_sources=False)
        agents = list(study.agent_names)
        q = study.rating_question
        if rating is None and q is not None:
            rating = q.id
        if q is not None and rating == q.id:
            scales[rating] = (q.min, q.max)
    if a.agents:
        agents = [s.strip() for s in a.agents.split(",") if s.strip()]
    rating = rating or "rating"
    if rating == a.score:
        raise AnalysisError(f"--score and --rating name the same column {rating!r}")
    rows = (game_rows(a.db, study, completed_only=not a.all_participants) if a.db else read_games_csv(a.games))
    if not rows:
        raise AnalysisError(f"{a.db or a.games}: no finished study games to analyse")
    table = game_table(rows, (a.score, rating), agents, scales)
    res = analyse(table, r=a.prior_r, signed_rank=not a.no_signed_rank, chains=a.chains, samples=a.samples,
                  seed=a.seed)
    text = format_analysis(res)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"tables": out / "tables.txt", "json": out / "analysis.json"}
    files["participants"] = write_csv(participant_rows(table), out / "participants.csv")
    data = res.to_dict()
    weights = _read_weights(a.archetypes) if a.archetypes else None
    if a.db and not a.archetypes:
        weights, profiles = _profiles(a, study, out)
        if profiles is not None:
            files["profiles"] = profiles
    if weights is not None:
        link = archetype_link(table, *weights, agent=a.aa_agent, measure=a.score)
        text += "\n" + format_archetype_link(link) + "\n"
        files["archetypes"] = write_csv(link.rows, out / "archetypes.csv")
        data["archetypes"] = link.to_dict()
    files["tables"].write_text(text)
    files["json"].write_text(json.dumps(data, indent=1, allow_nan=False))
    if not a.no_plot:
        for m in table.measures:
            files[f"figure {m}"] = plot_measure(table, m, out / f"{m}.png")
    print(text)
    for kind, path in files.items():
        print(f"{kind}: {path}")


if __name__ == "__main__":
    run_script(main)
