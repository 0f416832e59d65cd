"""The study's analysis: descriptives of hand-made tables exactly (and the paper's Tables III and VI from a table
built to their moments), Friedman against scipy, the JZS Bayes factor against published values (R's
BayesFactor manual), pingouin and an independent integral, the signed-rank Bayes factor against an exact
quadrature of its model, missing games, bad input, the archetype hook and the command line."""

from __future__ import annotations

import csv
import json
import math
import types
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, special, stats
from script_helpers import load_script

from jaxcook.archetypes.agent import AAAgent, AAParams
from jaxcook.env.types import NUM_EVENTS, Event
from jaxcook.io.cli import run_script
from jaxcook.solvers.simplex import simplex_projector
from jaxcook.study.analysis import (
    R_MEDIUM,
    AnalysisError,
    _f,
    _friedman_chi2,
    _signed_rank_batch,
    analyse,
    archetype_link,
    complete_cases,
    describe,
    descriptives,
    format_analysis,
    friedman,
    game_table,
    holm,
    jzs_bf10,
    jzs_bf10_paired,
    jzs_log_bf10,
    pairwise,
    participant_rows,
    plot_measure,
    signed_rank_bf10,
    weight_evenness,
)
from jaxcook.study.profiles import ParticipantPlay, archetype_weights
from jaxcook.styles.features import NUM_COUNTERS

REPO = Path(__file__).resolve().parents[1]
AGENTS = ("AA", "SelfPlay", "Random", "HumanTrained")

# Scores (20 per soup) and 1-5 ratings of 16 participants, built to the moments of the paper's Tables III and VI
# (sums and sums of squares; which participant had which value is a fixed shuffle: the tables do not say)
PAPER_SCORES = {
    "AA": [40] * 13 + [60, 80, 100],
    "SelfPlay": [40] * 9 + [60] * 6 + [80],
    "Random": [20] * 9 + [40] * 7,
    "HumanTrained": [40] * 5 + [60] * 10 + [100],
}
PAPER_RATINGS = {
    "AA": [3] * 8 + [4] * 4 + [5] * 4,
    "SelfPlay": [2] * 6 + [3] * 8 + [4] * 2,
    "Random": [1] * 4 + [2] * 11 + [4],
    "HumanTrained": [3] * 4 + [4] * 7 + [5] * 5,
}
TABLE_III = {"AA": (47.500, 17.701, 4.425, 0.373), "SelfPlay": (50.000, 12.649, 3.162, 0.253),
             "Random": (28.750, 10.247, 2.562, 0.356), "HumanTrained": (56.250, 15.000, 3.750, 0.267)}
TABLE_VI = {"AA": (3.750, 0.856, 0.214, 0.228), "SelfPlay": (2.750, 0.683, 0.171, 0.248),
            "Random": (1.875, 0.719, 0.180, 0.383), "HumanTrained": (4.063, 0.772, 0.193, 0.190)}


def _paper_rows():
    rng = np.random.default_rng(2024)
    perms = {a: rng.permutation(16) for a in AGENTS}
    rows = []
    for p in range(16):
        order = [AGENTS[i] for i in ((0, 1, 3, 2), (1, 2, 0, 3), (2, 3, 1, 0), (3, 0, 2, 1))[p % 4]]
        for pos, a in enumerate(order, start=1):
            rows.append({"participant": f"P{p + 1:02d}", "agent": a, "position": str(pos),
                         "score": str(PAPER_SCORES[a][perms[a][p]]), "rating": str(PAPER_RATINGS[a][perms[a][p]]),
                         "factors": "some words"})
    return rows


@pytest.fixture(scope="module")
def paper_table():
    return game_table(_paper_rows(), agents=AGENTS, scales={"rating": (1, 5)})


# ---------------------------------------------------------------------------------------------------------------
# descriptives


HAND = [  # participant, agent, position, score, rating
    ("p1", "A", 1, 10, 2), ("p1", "B", 2, 40, 4), ("p1", "C", 3, 20, 1),
    ("p2", "B", 1, 20, 3), ("p2", "C", 2, 20, 1), ("p2", "A", 3, 20, 3),
    ("p3", "C", 1, 0, 2), ("p3", "A", 2, 30, 4), ("p3", "B", 3, 60, 5),
    ("p4", "A", 1, 40, 5), ("p4", "B", 2, 40, 4), ("p4", "C", 3, 40, ""),  # no rating for p4's game with C
]


def _hand_table():
    return game_table([dict(zip(("participant", "agent", "position", "score", "rating"), r)) for r in HAND])


def test_descriptives_of_a_hand_made_table_exactly():
    d = descriptives(_hand_table(), "score")
    # A: 10 20 30 40 -> mean 25, SS = 225 + 25 + 25 + 225 = 500, SD = sqrt(500 / 3), SE = SD / 2, CoV = SD / 25
    assert (d["A"].n, d["A"].mean, d["A"].median) == (4, 25.0, 25.0)
    assert d["A"].sd == pytest.approx(math.sqrt(500 / 3), rel=1e-15)
    assert d["A"].se == pytest.approx(math.sqrt(500 / 3) / 2, rel=1e-15)
    assert d["A"].cov == pytest.approx(math.sqrt(500 / 3) / 25, rel=1e-15)
    # B: 40 20 60 40 -> mean 40, SS = 0 + 400 + 400 + 0 = 800, SD = sqrt(800 / 3)
    assert (d["B"].mean, d["B"].sd) == (40.0, pytest.approx(math.sqrt(800 / 3), rel=1e-15))
    # C: 20 20 0 40 -> mean 20, SS = 800; its 95% interval is mean -+ t(0.975, 3) * SE
    half = stats.t.ppf(0.975, 3) * math.sqrt(800 / 3) / 2
    assert (d["C"].ci_low, d["C"].ci_high) == (pytest.approx(20 - half), pytest.approx(20 + half))
    r = descriptives(_hand_table(), "rating")
    # ratings of C: 1 1 2 (p4 missing) -> n 3, mean 4/3, SS = 1/9 + 1/9 + 4/9 = 2/3, SD = sqrt(1/3), SE = 1/3
    assert (r["C"].n, r["C"].mean, r["C"].sd) == (3, pytest.approx(4 / 3), pytest.approx(math.sqrt(1 / 3)))
    assert r["C"].se == pytest.approx(1 / 3, rel=1e-15)
    assert describe([]).n == 0 and math.isnan(describe([5.0]).sd) and math.isnan(describe([0.0, 0.0]).cov)


def test_a_table_built_to_the_papers_moments_gives_tables_iii_and_vi(paper_table):
    for measure, published in (("score", TABLE_III), ("rating", TABLE_VI)):
        got = descriptives(paper_table, measure)
        for agent, (mean, sd, se, cov) in published.items():
            d = got[agent]
            assert d.n == 16
            # as printed: 3 decimals, halves rounded up (4.0625 -> 4.063, as the paper has it)
            assert [float(_f(v)) for v in (d.mean, d.sd, d.se, d.cov)] == [mean, sd, se, cov], agent


def test_missing_games_are_left_out_of_the_tests_and_reported():
    rows = [r for r in _paper_rows() if not (r["participant"] == "P03" and r["agent"] == "Random")]
    rows = [dict(r, rating="") if (r["participant"], r["agent"]) == ("P07", "AA") else r for r in rows]
    t = game_table(rows, agents=AGENTS)
    assert descriptives(t, "score")["Random"].n == 15 and descriptives(t, "score")["AA"].n == 16
    assert descriptives(t, "rating")["AA"].n == 15
    cs, cr = complete_cases(t, "score"), complete_cases(t, "rating")
    assert len(cs.participants) == 15 and cs.excluded == (("P03", ("Random",)),)
    assert len(cr.participants) == 14 and set(cr.excluded) == {("P03", ("Random",)), ("P07", ("AA",))}
    res = analyse(t, signed_rank=False)
    assert res["score"].friedman.n == 15 and res["rating"].friedman.n == 14
    assert {p.n for p in res["rating"].pairs} == {14}
    text = format_analysis(res)
    assert "Complete cases: 14 of 16 participants" in text and "left out: P07 (no value for AA)" in text
    rows = participant_rows(t)
    p3 = next(r for r in rows if r["participant"] == "P03")
    assert p3["games"] == 3 and p3["score[Random]"] is None and p3["order"].count(";") == 2


# ---------------------------------------------------------------------------------------------------------------
# the repeated-measures test


def test_friedman_matches_scipy_on_a_hand_made_table():
    x = np.array([[1, 2, 3, 4], [2, 2, 3, 1], [4, 3, 2, 1], [1, 3, 3, 2], [2, 4, 1, 3], [3, 3, 3, 3]], float)
    ref = stats.friedmanchisquare(*x.T)
    got = friedman(x)
    assert (got.n, got.k, got.df) == (6, 4, 3)
    assert got.statistic == pytest.approx(ref.statistic, rel=1e-12) and got.pvalue == pytest.approx(ref.pvalue)
    assert _friedman_chi2(x) == pytest.approx(ref.statistic, rel=1e-12)  # the k = 2 path's formula, checked here
    assert got.kendall_w == pytest.approx(ref.statistic / (6 * 3))
    # two agents: Friedman's chi2 is the sign test's (wins - losses)^2 / (wins + losses)
    two = np.array([[1, 2], [3, 1], [2, 5], [4, 4], [0, 1]], float)
    assert friedman(two).statistic == pytest.approx((3 - 1) ** 2 / 4)
    with pytest.raises(AnalysisError, match="complete"):
        friedman([[1, np.nan, 2]])


def test_the_papers_table_friedman_and_pairs(paper_table):
    res = analyse(paper_table, signed_rank=True, samples=300, burn=50, chains=2)
    fr = res["score"].friedman
    ref = stats.friedmanchisquare(*complete_cases(paper_table, "score").matrix.T)
    assert (fr.n, fr.statistic) == (16, pytest.approx(ref.statistic))
    pairs = res["rating"].pairs
    assert [(p.a, p.b) for p in pairs] == [("AA", "SelfPlay"), ("AA", "Random"), ("AA", "HumanTrained"),
                                           ("SelfPlay", "Random"), ("SelfPlay", "HumanTrained"),
                                           ("Random", "HumanTrained")]
    x = complete_cases(paper_table, "rating").matrix
    for p in pairs:
        i, j = AGENTS.index(p.a), AGENTS.index(p.b)
        ref = stats.wilcoxon(x[:, i], x[:, j])
        assert (p.wilcoxon_w, p.p) == (pytest.approx(ref.statistic), pytest.approx(ref.pvalue))
        assert p.jzs_bf10 == pytest.approx(jzs_bf10_paired(x[:, i], x[:, j]))
        assert p.mean_diff == pytest.approx(np.mean(x[:, i] - x[:, j]))
        assert p.signed_rank is not None and p.signed_rank.samples == 600
    assert [p.p_holm for p in pairs] == pytest.approx(holm([p.p for p in pairs]))
    json.dumps(res.to_dict(), allow_nan=False)
    assert "Friedman test: chi2(3) =" in format_analysis(res)


def test_holm():
    assert holm([0.01, 0.04, 0.03, float("nan")])[:3] == pytest.approx([0.03, 0.06, 0.06])
    assert math.isnan(holm([0.5, float("nan")])[1])


# ---------------------------------------------------------------------------------------------------------------
# Bayes factors

# R's datasets::sleep (Student 1908): extra hours of sleep with drug 1 and drug 2, the same 10 patients
SLEEP_1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
SLEEP_2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


def test_jzs_bayes_factor_matches_the_bayesfactor_package():
    """BayesFactor's manual (?ttestBF): the paired sleep data give 17.25888 and drug 2 alone 10.71554 (r =
    sqrt(2)/2, printed to 7 digits)."""
    assert jzs_bf10_paired(SLEEP_1, SLEEP_2) == pytest.approx(17.25888, abs=6e-6)
    t, n = stats.ttest_1samp(SLEEP_2, 0.0).statistic, 10
    assert jzs_bf10(t, n) == pytest.approx(10.71554, abs=6e-6)


def _jzs_by_the_effect_size(t, n, r):
    """An independent computation: the noncentral t likelihood of t averaged over the Cauchy(0, r) prior on the
    effect (delta = r tan(theta), theta uniform), over the central t density."""
    f = lambda th: stats.nct.pdf(t, n - 1, r * math.tan(th) * math.sqrt(n)) / math.pi
    mid = math.atan(t / math.sqrt(n) / r)  # the likelihood's peak, for quad
    num = sum(integrate.quad(f, a, b, epsabs=0, epsrel=1e-11, limit=200)[0]
              for a, b in ((-math.pi / 2, mid), (mid, math.pi / 2)))
    return num / stats.t.pdf(t, n - 1)


@pytest.mark.parametrize("t, n", [(0.0, 10), (1.0, 16), (-2.0, 30), (2.5, 16), (3.5, 20), (5.0, 8), (0.3, 3)])
def test_jzs_bayes_factor_matches_pingouin_and_the_effect_size_integral(t, n):
    ours = jzs_bf10(t, n)
    assert ours == pytest.approx(_jzs_by_the_effect_size(t, n, R_MEDIUM), rel=1e-7)
    pg = pytest.importorskip("pingouin")
    # the same formula integrated over g (pingouin's default r is 0.707, rounded: pass the exact scale)
    assert ours == pytest.approx(pg.bayesfactor_ttest(t, n, paired=True, r=R_MEDIUM), rel=1e-6)


def test_jzs_bayes_factor_at_the_extremes():
    assert jzs_log_bf10(50.0, 16) == pytest.approx(math.log(_jzs_by_the_effect_size(50.0, 16, R_MEDIUM)),
                                                   rel=1e-6)
    assert math.isfinite(jzs_log_bf10(1e4, 1000)) and jzs_bf10(1e4, 1000) == math.inf
    assert jzs_bf10(0.0, 1000) < 0.05  # evidence for the null grows with n
    assert math.isnan(jzs_bf10(1.0, 1)) and math.isnan(jzs_bf10(float("nan"), 5))
    assert jzs_bf10_paired([1, 2, 3], [0, 1, 2]) == math.inf  # a constant nonzero difference


def _exact_signed_rank_bf10(d, grid, r=R_MEDIUM, nodes=40):
    """BF10 of van Doorn et al.'s model by quadrature (no sampling): P(the observed signs and ranks | delta) by
    a recursion over the rank groups on a grid of |z| (ties: unordered within a group; zeros: either sign),
    averaged over the Cauchy prior by Gauss-Legendre in theta = atan(delta / r)."""
    d = np.asarray(d, float)
    vals, gid = np.unique(np.round(np.abs(d), 10), return_inverse=True)
    sign = np.sign(d)
    th, wt = np.polynomial.legendre.leggauss(nodes)

    def lik(delta):
        x = np.linspace(0, abs(delta) + 10.0, grid + 1)
        mid = 0.5 * (x[1:] + x[:-1])

        def cdf(s, v):  # P(|z| <= v and sign s) for z ~ N(delta, 1); s = 0: either sign
            lo = special.ndtr(-v - delta) if s <= 0 else special.ndtr(-delta)
            hi = special.ndtr(v - delta) if s >= 0 else special.ndtr(-delta)
            return hi - lo

        F = np.prod([cdf(s, x) for s in sign[gid == 0]], axis=0)
        for k in range(1, len(vals)):
            members, dF = sign[gid == k], np.diff(F)
            if len(members) == 1:  # F'(x) = sum over cells below x of dF * (cdf(x) - cdf(cell)): by prefix sums
                below = lambda v: np.concatenate([[0.0], np.cumsum(v)])
                F = cdf(members[0], x) * below(dF) - below(dF * cdf(members[0], mid))
                continue
            prod = np.ones((grid + 1, grid)) * (mid[None, :] < x[:, None])
            for s in members:
                prod *= np.clip(cdf(s, x)[:, None] - cdf(s, mid)[None, :], 0, None)
            F = prod @ dF
        return F[-1]

    marginal = sum(w / 2 * lik(r * math.tan(t * math.pi / 2)) for t, w in zip(th, wt))
    return marginal / lik(0.0)


@pytest.mark.parametrize("d, grid, exact", [
    ([1.3, -0.4, 2.2, 0.9, 1.7, -0.2, 0.6, 2.9], 4000, 3.0442),  # distinct |d|
    ([2, 2, -1, 1, 0, 3, 2, 1], 300, 2.6433),  # ties and a zero, as ratings give
])
def test_the_signed_rank_bayes_factor_matches_an_exact_quadrature_of_its_model(d, grid, exact):
    # the quadrature itself, within 0.1% of the values written above (grids of 8,000 and 800, 80-400 nodes)
    assert _exact_signed_rank_bf10(d, grid) == pytest.approx(exact, rel=1e-3)
    res = signed_rank_bf10(d, samples=2500, seed=1)
    assert res.rhat < 1.01 and 0 < res.error_pct < 5
    assert abs(math.log(res.bf10 / exact)) < max(0.04, 4 * res.error_pct / 100), res


def test_the_signed_rank_bayes_factor_is_seeded_and_batch_independent():
    d = np.array([3.0, -1.0, 2.0, 2.0, 0.0, 4.0])
    a, b = signed_rank_bf10(d, samples=300, seed=7), signed_rank_bf10(d, samples=300, seed=7)
    assert a == b and signed_rank_bf10(d, samples=300, seed=8) != a
    batch = _signed_rank_batch(np.stack([-d, d, d[::-1]]), R_MEDIUM, 4, 300, 200, 7)
    assert batch[1] == a
    # rank-based: any monotone map of |d| that keeps ties and signs gives the same answer, and a sign flip too
    assert signed_rank_bf10(np.sign(d) * np.abs(d) ** 3, samples=300, seed=7) == a
    assert batch[0].bf10 == pytest.approx(a.bf10, rel=0.05) and batch[0].delta_median == pytest.approx(
        -a.delta_median, abs=0.1)
    with pytest.raises(AnalysisError, match="without missing"):
        signed_rank_bf10([1.0, np.nan])


# ---------------------------------------------------------------------------------------------------------------
# bad input


def _rows(**change):
    base = [{"participant": "p1", "agent": "A", "position": "1", "score": "20", "rating": "3"},
            {"participant": "p1", "agent": "B", "position": "2", "score": "40", "rating": "4"}]
    base[1].update(change)
    return base


@pytest.mark.parametrize("rows, kwargs, message", [
    (_rows(agent="A"), {}, "row 2: participant 'p1' has a second game with 'A' \\(first at row 1\\)"),
    (_rows(position="1"), {}, "row 2: participant 'p1' has two games at position 1"),
    (_rows(position="0"), {}, "row 2, position: expected an integer >= 1, got '0'"),
    (_rows(position="1.5"), {}, "row 2, position: expected an integer >= 1"),
    (_rows(position="3"), {}, "position 3 but only 2 agents"),
    (_rows(score="lots"), {}, "row 2, score: expected a number, got 'lots'"),
    (_rows(score="inf"), {}, "row 2, score: expected a finite number"),
    (_rows(rating="6"), {"scales": {"rating": (1, 5)}}, "row 2, rating: 6 is outside the scale 1..5"),
    (_rows(agent="practice"), {"agents": ["A", "B"]}, r"agent\(s\) \['practice'\] are not among"),
    (_rows(participant=""), {}, "row 2: participant is empty"),
    ([{"participant": "p1", "agent": "A", "position": "1", "score": "1"}], {}, "row 1: no column 'rating'"),
    ([], {}, "no games"),
])
def test_bad_tables_are_refused_with_the_row_and_column(rows, kwargs, message):
    with pytest.raises(AnalysisError, match=message):
        game_table(rows, **kwargs)


def test_unknown_measure():
    with pytest.raises(AnalysisError, match="no measure 'speed'"):
        descriptives(_hand_table(), "speed")


# ---------------------------------------------------------------------------------------------------------------
# archetype weights and the AA agent's score


def test_weight_evenness():
    e = weight_evenness([[1, 0, 0], [1 / 3, 1 / 3, 1 / 3], [0.5, 0.5, 0], [2, 2, 2]])
    assert e == pytest.approx([0.0, 1.0, math.log(2) / math.log(3), 1.0])
    for bad, msg in (([[1.0]], "2 or more"), ([[-0.5, 1.5]], ">= 0"), ([[0, 0]], "positive sum")):
        with pytest.raises(AnalysisError, match=msg):
            weight_evenness(bad)


def test_archetype_weights_beside_the_aa_agents_score(paper_table):
    rng = np.random.default_rng(5)
    pids = list(paper_table.participants)
    w = rng.dirichlet([0.7, 0.7, 0.7], size=len(pids))
    clusters = [f"c{k % 3}" for k in range(len(pids))]
    link = archetype_link(paper_table, pids, w, clusters, agent="AA", measure="score")
    aa = paper_table.values["score"][:, 0]
    ref = stats.spearmanr(weight_evenness(w), aa)
    assert (link.n, link.spearman_rho, link.spearman_p) == (16, pytest.approx(ref.statistic),
                                                            pytest.approx(ref.pvalue))
    assert link.rows[0]["score[AA]"] == aa[0] and link.rows[0]["cluster"] == "c0"
    assert sum(link.rows[3][f"w{j}"] for j in range(3)) == pytest.approx(1.0)
    assert link.by_cluster["c1"].n == 5 and link.by_cluster["c1"].mean == pytest.approx(np.mean(aa[1::3]))
    json.dumps(link.to_dict(), allow_nan=False)
    # a participant without a game with the AA agent keeps a row but leaves the correlation
    rows = [r for r in _paper_rows() if not (r["participant"] == "P02" and r["agent"] == "AA")]
    link = archetype_link(game_table(rows, agents=AGENTS), pids, w)
    assert link.n == 15 and link.rows[1]["score[AA]"] is None and link.rows[1]["cluster"] is None
    with pytest.raises(AnalysisError, match="no agent 'FCP'"):
        archetype_link(paper_table, pids, w, agent="FCP")
    with pytest.raises(AnalysisError, match="one row per participant"):
        archetype_link(paper_table, pids[:3], w)
    with pytest.raises(AnalysisError, match=r"participant\(s\) \['X'\] have no games"):
        archetype_link(paper_table, ["X"] + pids[1:], w)


# ---------------------------------------------------------------------------------------------------------------
# the figure and the command line


def test_the_figure(tmp_path, paper_table):
    pytest.importorskip("matplotlib")
    path = plot_measure(paper_table, "score", tmp_path / "score.png")
    assert path.stat().st_size > 5000 and path.read_bytes()[:4] == b"\x89PNG"


def _main(argv):
    return load_script("eval/human_study.py").main(argv)


def _write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def test_the_command_line(tmp_path, capsys):
    rows = [dict(r, cooperative=r.pop("rating")) for r in _paper_rows()]
    games = _write_csv(tmp_path / "games.csv", rows)
    weights = _write_csv(tmp_path / "w.csv", [{"participant": f"P{p:02d}", "cluster": p % 2, "a": p / 20,
                                              "b": 1 - p / 20} for p in range(1, 17)])
    out = tmp_path / "out"
    _main([str(games), "--rating", "cooperative", "--agents", ",".join(AGENTS), "--samples", "200",
                    "--chains", "2", "--no-plot", "--archetypes", str(weights), "--out", str(out)])
    printed = capsys.readouterr().out
    assert "== cooperative ==" in printed and "Spearman" in printed and "tables:" in printed
    data = json.loads((out / "analysis.json").read_text())
    assert data["measures"][0]["measure"] == "score" and len(data["measures"][1]["pairs"]) == 6
    assert data["measures"][0]["descriptives"]["AA"]["sd"] == pytest.approx(17.7012, abs=1e-4)
    assert data["archetypes"]["n"] == 16
    with open(out / "participants.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 16 and "score[HumanTrained]" in table[0]
    # bad input ends in one line and exit status 2
    _write_csv(tmp_path / "bad.csv", rows[:3] + [dict(rows[3], cooperative="9")])
    study = tmp_path / "study.toml"
    study.write_text((REPO / "jaxcook/study/example.toml").read_text())
    with pytest.raises(SystemExit) as e:
        run_script(_main, [str(tmp_path / "bad.csv"), "--study", str(study), "--no-plot",
                                    "--no-signed-rank", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "row 4, cooperative: 9 is outside the scale 1..5" in err[0]
    # the participants' weights from recorded games need the database
    with pytest.raises(SystemExit) as e:
        run_script(_main, [str(games), "--rating", "cooperative", "--coop", "coop.json", "--no-plot",
                                    "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "need --db" in err[0]


def test_pairwise_without_complete_cases():
    t = game_table([{"participant": "p1", "agent": "A", "position": 1, "score": 1, "rating": 2},
                    {"participant": "p2", "agent": "B", "position": 1, "score": 3, "rating": 2}])
    (p,) = pairwise(t, "score")
    assert p.n == 0 and math.isnan(p.jzs_bf10) and p.signed_rank is None
    assert math.isnan(friedman(complete_cases(t, "score").matrix).statistic)


def test_participant_archetype_weights_are_the_aa_agents_alignment_hand_counted():
    """Item 4: features summed over a participant's games, scaled to the agent's horizon, projected exactly.
    200 steps with 2 onions put down, 4 potted, 1 soup plated and delivered -> x 400/200 = (4, 8, 2, 2): the
    midpoint of archetypes A0 and A1; a second participant lands on A2 exactly."""
    def play(pid, steps, **events):
        ev = np.zeros(NUM_EVENTS, np.float32)
        for name, n in events.items():
            ev[int(Event[name])] = n
        return ParticipantPlay(pid, "cramped_room", (1, 2), steps, ev, np.zeros(NUM_COUNTERS, np.float32))

    a = np.array([[8.0, 8, 2, 2], [0, 8, 2, 2], [4, 0, 0, 0]])
    plays = [play(1, 200, ONION_DROP=1, DISH_DROP=1, POTTING_ONION=4, SOUP_PICKUP=1, SOUP_DELIVERY=1),
             play(2, 100, TOMATO_DROP=1)]
    np.testing.assert_array_equal(plays[0].features, [2, 4, 1, 1])
    w = archetype_weights(plays, a, horizon=400)
    np.testing.assert_allclose(w, [[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]], atol=1e-5)
    # the same as the agent's own alignment of a partner (seat 1) at step 200 of a game with those events
    agent = AAAgent(network=None, obs="featurized62", num_models=3, horizon=400)
    counts = np.zeros((1, 2, NUM_EVENTS), np.int32)
    counts[0, 1] = plays[0].events
    state = types.SimpleNamespace(event_counts=jnp.asarray(counts), time=jnp.asarray([200]))
    _, w_agent = agent.alignment(AAParams(models=None, projector=simplex_projector(a, np.float32)), state,
                                 jnp.asarray([0]))
    np.testing.assert_allclose(w[:1], w_agent, atol=1e-6)
    np.testing.assert_allclose(archetype_weights(plays[:1], a * 2, horizon=800), w[:1], atol=1e-5)
    with pytest.raises(ValueError, match="features"):
        archetype_weights(plays, a, 400, features=("a", "b", "c", "d"))
    with pytest.raises(ValueError, match="horizon"):
        archetype_weights(plays, a, 0)
