"""The human study's analysis (seed 000, section V; Tables II-VII), for score and rating alike:

* :func:`game_table`: the per-game table (one row per participant and agent: ``participant``, ``agent``,
  ``position``, the measures, any answers) checked and pivoted to participants x agents (``nan`` = missing);
* :func:`descriptives`: mean, SD (n - 1), SE = SD / sqrt(n) and CoV = SD / mean per agent (Tables III, VI),
  over every game played;
* :func:`friedman`: the non-parametric repeated-measures test (scipy's Friedman chi-square, tie-corrected;
  Kendall's W) on the participants with every game (complete cases, the count reported);
* :func:`pairwise`: every pair of agents on the same complete cases: the Wilcoxon signed-rank test (scipy;
  zeros dropped, Holm-adjusted p over the pairs; rank-biserial r), the JZS Bayesian paired t-test BF10
  (:func:`jzs_bf10`: Rouder et al. 2009, Cauchy prior of scale r = sqrt(2)/2 on the standardised effect, by
  numerical integration) and the Bayesian Wilcoxon signed-rank BF10 (:func:`signed_rank_bf10`: van Doorn et
  al. 2020's latent-normal model of the signed ranks, by data augmentation and Gibbs sampling, seeded);
* :func:`analyse` all of it, :func:`format_analysis` the tables as text, :func:`plot_measure` a figure per
  measure (each participant's line across agents, the agents' means with 95% intervals);
* :func:`participant_rows`: one row per participant (order, values per agent);
* :func:`archetype_link`: per participant, archetype weights and play-style cluster (computed elsewhere from
  their recorded games) next to the AA agent's score with them, and the Spearman correlation of the weights'
  evenness (normalised entropy) with that score (the paper: the AA agent struggles with evenly mixed partners).

The statistics themselves are pure functions in :mod:`jaxcook.solvers.stats` (re-exported here); this module
holds the study's tables, CSV and formatting. numpy and scipy only; matplotlib is imported by :func:`plot_measure`
alone.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np
from scipy import stats

from jaxcook.solvers.stats import (  # noqa: F401 - the statistics, re-exported with the study's analysis
    R_MEDIUM,
    FriedmanResult,
    SignedRankBF,
    StatsError,
    _friedman_chi2,
    _signed_rank_batch,
    _wilcoxon,
    friedman,
    holm,
    jzs_bf10,
    jzs_bf10_paired,
    jzs_log_bf10,
    paired_t,
    signed_rank_bf10,
)

#: the measures of the paper: the game's score and the per-game cooperativeness rating
MEASURES = ("score", "rating")
#: the default ("medium") Cauchy prior scale of the JZS and signed-rank Bayes factors
_MISSING_TEXT = {"", "na", "nan", "none", "null"}


#: a per-game table that cannot be analysed as it is (the message names the row and column), or data the statistics
#: refuse: one type, so a caller catches both
AnalysisError = StatsError


# ---------------------------------------------------------------------------------------------------------------
# the per-game table


@dataclasses.dataclass(frozen=True, eq=False)
class GameTable:
    """The study's games as participants x agents arrays: ``values[measure][p, a]`` (``nan``: no game or no
    answer) and ``positions[p, a]`` (1-based place in that participant's order; 0: not played)."""

    participants: tuple[str, ...]
    agents: tuple[str, ...]
    measures: tuple[str, ...]
    values: Mapping[str, np.ndarray]
    positions: np.ndarray

    def column(self, measure: str) -> np.ndarray:
        if measure not in self.values:
            raise AnalysisError(f"no measure {measure!r}; the table has {list(self.measures)}")
        return self.values[measure]


def read_games_csv(path: str | Path) -> list[dict[str, str]]:
    """The rows of a per-game CSV export (a header line, then one line per game)."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if not reader.fieldnames:
            raise AnalysisError(f"{path}: empty file (expected a header line)")
        return [dict(r) for r in reader]


def _number(v, where: str) -> float:
    if v is None or (isinstance(v, str) and v.strip().lower() in _MISSING_TEXT):
        return math.nan
    if isinstance(v, bool):
        raise AnalysisError(f"{where}: expected a number, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise AnalysisError(f"{where}: expected a number, got {v!r}") from None
    if math.isinf(x):
        raise AnalysisError(f"{where}: expected a finite number, got {v!r}")
    return x


def game_table(rows: Iterable[Mapping], measures: Sequence[str] = MEASURES, agents: Sequence[str] | None = None,
               scales: Mapping[str, tuple[float, float]] | None = None) -> GameTable:
    """Check the per-game rows and pivot them. Each row needs ``participant``, ``agent``, ``position`` (1-based)
    and every measure's column (empty, ``NA`` or ``nan``: missing). ``agents``: their order in the tables (and
    the only agents allowed); default: sorted. ``scales``: ``{measure: (lo, hi)}`` every value must lie in.
    A participant with two games with one agent, or two games at one position, is an error."""
    measures = tuple(measures)
    if not measures or len(set(measures)) != len(measures):
        raise AnalysisError(f"measures must be distinct and at least one, got {measures!r}")
    parsed, seen, order_seen = [], {}, {}
    for i, row in enumerate(rows, start=1):
        where = f"row {i}"
        if not isinstance(row, Mapping):
            raise AnalysisError(f"{where}: expected a mapping of column to value, got {type(row).__name__}")
        for col in ("participant", "agent", "position", *measures):
            if col not in row:
                raise AnalysisError(f"{where}: no column {col!r} (columns: {sorted(map(str, row))})")
        pid, agent = str(row["participant"]).strip(), str(row["agent"]).strip()
        if not pid or pid.lower() in _MISSING_TEXT:
            raise AnalysisError(f"{where}: participant is empty")
        if not agent or agent.lower() in _MISSING_TEXT:
            raise AnalysisError(f"{where}: agent is empty")
        pos = _number(row["position"], f"{where}, position")
        if math.isnan(pos) or pos != int(pos) or pos < 1:
            raise AnalysisError(f"{where}, position: expected an integer >= 1, got {row['position']!r}")
        pos = int(pos)
        vals = {}
        for m in measures:
            x = _number(row[m], f"{where}, {m}")
            if scales and m in scales and not math.isnan(x):
                lo, hi = scales[m]
                if not lo <= x <= hi:
                    raise AnalysisError(f"{where}, {m}: {x:g} is outside the scale {lo:g}..{hi:g}")
            vals[m] = x
        if (pid, agent) in seen:
            raise AnalysisError(f"{where}: participant {pid!r} has a second game with {agent!r} "
                                f"(first at row {seen[pid, agent]})")
        if (pid, pos) in order_seen:
            raise AnalysisError(f"{where}: participant {pid!r} has two games at position {pos} "
                                f"(rows {order_seen[pid, pos]} and {i})")
        seen[pid, agent], order_seen[pid, pos] = i, i
        parsed.append((pid, agent, pos, vals))
    if not parsed:
        raise AnalysisError("no games in the table")
    found = sorted({a for _, a, _, _ in parsed})
    if agents is None:
        agents = tuple(found)
    else:
        agents = tuple(agents)
        if len(set(agents)) != len(agents):
            raise AnalysisError(f"agents must be distinct, got {agents!r}")
        extra = sorted(set(found) - set(agents))
        if extra:
            raise AnalysisError(f"agent(s) {extra} are not among {list(agents)} (practice games belong elsewhere)")
    participants = tuple(dict.fromkeys(p for p, _, _, _ in parsed))  # first-appearance order
    pi = {p: k for k, p in enumerate(participants)}
    ai = {a: k for k, a in enumerate(agents)}
    values = {m: np.full((len(participants), len(agents)), np.nan) for m in measures}
    positions = np.zeros((len(participants), len(agents)), dtype=np.int64)
    for pid, agent, pos, vals in parsed:
        if pos > len(agents):
            raise AnalysisError(f"participant {pid!r}: position {pos} but only {len(agents)} agents")
        positions[pi[pid], ai[agent]] = pos
        for m in measures:
            values[m][pi[pid], ai[agent]] = vals[m]
    for arr in values.values():
        arr.setflags(write=False)
    positions.setflags(write=False)
    return GameTable(participants, agents, measures, values, positions)


# ---------------------------------------------------------------------------------------------------------------
# descriptives


@dataclasses.dataclass(frozen=True)
class Descriptives:
    n: int
    mean: float
    sd: float  # sample SD (n - 1)
    se: float  # sd / sqrt(n)
    cov: float  # sd / mean (nan when the mean is 0)
    median: float
    ci_low: float  # the mean's 95% t-interval
    ci_high: float


def describe(x) -> Descriptives:
    """Descriptives of the finite values of ``x`` (``nan`` entries are left out)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return Descriptives(0, *([math.nan] * 7))
    mean = float(np.mean(x))
    sd = float(np.std(x, ddof=1)) if n > 1 else math.nan
    se = sd / math.sqrt(n) if n > 1 else math.nan
    half = float(stats.t.ppf(0.975, n - 1)) * se if n > 1 else math.nan
    return Descriptives(n, mean, sd, se, sd / mean if mean != 0 else math.nan, float(np.median(x)),
                        mean - half, mean + half)


def descriptives(table: GameTable, measure: str) -> dict[str, Descriptives]:
    """Per agent (in the table's order), over every game played with it."""
    col = table.column(measure)
    return {a: describe(col[:, k]) for k, a in enumerate(table.agents)}


def position_descriptives(table: GameTable, measure: str) -> dict[int, Descriptives]:
    """Per position in the order (1 = first game), over every agent: a check on practice and fatigue."""
    col = table.column(measure)
    return {p: describe(col[table.positions == p]) for p in range(1, len(table.agents) + 1)}


@dataclasses.dataclass(frozen=True)
class CompleteCases:
    participants: tuple[str, ...]
    matrix: np.ndarray  # (n, agents)
    excluded: tuple[tuple[str, tuple[str, ...]], ...]  # (participant, the agents they have no value for)


def complete_cases(table: GameTable, measure: str) -> CompleteCases:
    """The participants with a value for every agent (the repeated-measures tests' sample), and who is left out."""
    col = table.column(measure)
    ok = ~np.isnan(col).any(axis=1)
    excluded = tuple((p, tuple(a for a, v in zip(table.agents, col[k]) if np.isnan(v)))
                     for k, p in enumerate(table.participants) if not ok[k])
    return CompleteCases(tuple(p for k, p in enumerate(table.participants) if ok[k]), col[ok], excluded)


# ---------------------------------------------------------------------------------------------------------------
# pairwise tests


@dataclasses.dataclass(frozen=True)
class PairTest:
    a: str
    b: str
    n: int
    mean_diff: float  # mean of a - b
    median_diff: float
    wilcoxon_w: float  # scipy's statistic: min(W+, W-), zeros dropped
    p: float
    p_holm: float
    rank_biserial: float  # (W+ - W-) / (W+ + W-): positive when a is higher
    t: float
    jzs_bf10: float
    signed_rank: SignedRankBF | None


def pairwise(table: GameTable, measure: str, r: float = R_MEDIUM, signed_rank: bool = True, chains: int = 4,
             samples: int = 5000, burn: int = 200, seed: int = 0) -> tuple[PairTest, ...]:
    """Every pair of agents (in the table's order) on the complete cases of ``measure``."""
    cc = complete_cases(table, measure)
    x, names = cc.matrix, table.agents
    pairs = list(itertools.combinations(range(len(names)), 2))
    diffs = np.stack([x[:, i] - x[:, j] for i, j in pairs]) if pairs else np.zeros((0, x.shape[0]))
    sr = (_signed_rank_batch(diffs, r, chains, samples, burn, seed) if signed_rank and pairs and x.shape[0] >= 2
          else [None] * len(pairs))
    rows = []
    for (i, j), d, s in zip(pairs, diffs, sr):
        n = int(d.size)
        w, p, rb = _wilcoxon(d) if n >= 1 else (math.nan, math.nan, math.nan)
        t, _ = paired_t(d)
        rows.append([names[i], names[j], n, float(np.mean(d)) if n else math.nan,
                     float(np.median(d)) if n else math.nan, w, p, rb, t, jzs_bf10(t, n, r), s])
    adj = holm([row[6] for row in rows])
    return tuple(PairTest(a, b, n, md, med, w, p, pa, rb, t, bf, s)
                 for (a, b, n, md, med, w, p, rb, t, bf, s), pa in zip(rows, adj))


# ---------------------------------------------------------------------------------------------------------------
# the whole analysis


@dataclasses.dataclass(frozen=True)
class MeasureAnalysis:
    measure: str
    descriptives: dict[str, Descriptives]
    by_position: dict[int, Descriptives]
    complete: CompleteCases
    friedman: FriedmanResult
    pairs: tuple[PairTest, ...]


@dataclasses.dataclass(frozen=True)
class Analysis:
    agents: tuple[str, ...]
    participants: int
    r: float
    seed: int
    measures: tuple[MeasureAnalysis, ...]

    def __getitem__(self, measure: str) -> MeasureAnalysis:
        for m in self.measures:
            if m.measure == measure:
                return m
        raise KeyError(measure)

    def to_dict(self) -> dict:
        """JSON-ready (``nan`` and ``inf`` become ``None``)."""
        return _jsonable(dataclasses.asdict(self))


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def analyse(table: GameTable, measures: Sequence[str] | None = None, r: float = R_MEDIUM,
            signed_rank: bool = True, chains: int = 4, samples: int = 5000, burn: int = 200,
            seed: int = 0) -> Analysis:
    """Descriptives, Friedman's test and the pairwise tests of every measure (default: all of the table's)."""
    out = []
    for m in measures or table.measures:
        cc = complete_cases(table, m)
        out.append(MeasureAnalysis(m, descriptives(table, m), position_descriptives(table, m), cc,
                                   friedman(cc.matrix),
                                   pairwise(table, m, r, signed_rank, chains, samples, burn, seed)))
    return Analysis(table.agents, len(table.participants), r, seed, tuple(out))


def _f(x, digits: int = 3, width: int = 8) -> str:
    """Fixed decimals, halves rounded up (of the shortest decimal form: 4.0625 -> 4.063, as JASP prints)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-".rjust(width)
    if isinstance(x, float) and math.isinf(x):
        return ("inf" if x > 0 else "-inf").rjust(width)
    q = Decimal(repr(float(x))).quantize(Decimal(1).scaleb(-digits), rounding=ROUND_HALF_UP)
    return str(abs(q) if q == 0 else q).rjust(width)  # no "-0.000"


def _g(x, width: int = 9) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-".rjust(width)
    return f"{x:{width}.4g}"


def format_analysis(res: Analysis) -> str:
    """The tables as text, one block per measure."""
    w = max(12, *(len(a) for a in res.agents)) + 1
    lines = []
    for ma in res.measures:
        cc = ma.complete
        lines += [f"== {ma.measure} ==", "", f"Descriptives ({res.participants} participants; every game played)",
                  f"{'agent':{w}s}  {'n':>3s} {'mean':>8s} {'SD':>8s} {'SE':>8s} {'CoV':>8s} {'median':>8s}"]
        for a, d in ma.descriptives.items():
            lines.append(f"{a:{w}s}  {d.n:3d} {_f(d.mean)} {_f(d.sd)} {_f(d.se)} {_f(d.cov)} {_f(d.median)}")
        lines += ["", f"Complete cases: {len(cc.participants)} of {res.participants} participants"]
        for p, missing in cc.excluded:
            lines.append(f"  left out: {p} (no value for {', '.join(missing)})")
        fr = ma.friedman
        lines += [f"Friedman test: chi2({fr.df}) = {_f(fr.statistic, 3, 0).strip()}, p = {_g(fr.pvalue, 0).strip()}, "
                  f"Kendall's W = {_f(fr.kendall_w, 3, 0).strip()} (n = {fr.n}, k = {fr.k})", ""]
        lines.append(f"Pairwise tests (a vs b; Wilcoxon signed-rank, zeros dropped, Holm over {len(ma.pairs)} pairs; "
                     f"BF10: JZS paired t-test and Bayesian signed-rank, Cauchy prior r = {res.r:.3f})")
        lines.append(f"{'a':{w}s} {'b':{w}s} {'n':>3s} {'mean a-b':>9s} {'W':>7s} {'p':>9s} {'p Holm':>9s} "
                     f"{'r_rb':>6s} {'t':>7s} {'BF10 JZS':>9s} {'BF10 rank':>9s} {'error %':>8s}")
        for t in ma.pairs:
            s = t.signed_rank
            lines.append(f"{t.a:{w}s} {t.b:{w}s} {t.n:3d} {_f(t.mean_diff, 3, 9)} {_f(t.wilcoxon_w, 1, 7)} "
                         f"{_g(t.p)} {_g(t.p_holm)} {_f(t.rank_biserial, 2, 6)} {_f(t.t, 2, 7)} {_g(t.jzs_bf10)} "
                         f"{_g(s.bf10 if s else None)} {_f(s.error_pct if s else None, 2, 8)}")
        if ma.pairs and ma.pairs[0].signed_rank:
            s = ma.pairs[0].signed_rank
            lines.append(f"(signed-rank BF10: {s.samples} draws per pair; max R-hat "
                         f"{max(t.signed_rank.rhat for t in ma.pairs):.3f}; seed {res.seed})")
        lines += ["", "By position in the order (every agent):"]
        for pos, d in ma.by_position.items():
            lines.append(f"  game {pos}: n = {d.n:3d}  mean {_f(d.mean).strip()}  SD {_f(d.sd).strip()}")
        lines.append("")
    return "\n".join(lines)


def participant_rows(table: GameTable) -> list[dict]:
    """One row per participant: their order (agents by position, ``;``-joined) and each measure per agent."""
    out = []
    for k, p in enumerate(table.participants):
        pos = table.positions[k]
        order = [table.agents[i] for i in np.argsort(pos, kind="stable") if pos[i] > 0]
        row = {"participant": p, "games": int((pos > 0).sum()), "order": ";".join(order)}
        for m in table.measures:
            for i, a in enumerate(table.agents):
                v = table.values[m][k, i]
                row[f"{m}[{a}]"] = None if np.isnan(v) else float(v)
        out.append(row)
    return out


def write_csv(rows: Sequence[Mapping], path: str | Path) -> Path:
    """Rows of dicts (the union of their keys, in first-seen order) as CSV; ``None`` as empty."""
    path = Path(path)
    cols = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in cols})
    return path


def plot_measure(table: GameTable, measure: str, path: str | Path, title: str | None = None) -> Path:
    """Each participant's values across the agents (thin lines, slightly jittered), and each agent's mean with
    its 95% t-interval. Needs matplotlib (the ``viz`` extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = table.column(measure)
    k = len(table.agents)
    xs = np.arange(k, dtype=np.float64)
    rng = np.random.default_rng(0)  # the jitter only
    fig, ax = plt.subplots(figsize=(1.6 * k + 2.0, 4.2))
    for row in col:
        jitter = rng.uniform(-0.06, 0.06, size=k)
        ok = ~np.isnan(row)
        ax.plot(xs[ok] + jitter[ok], row[ok], "-o", color="0.55", alpha=0.35, lw=0.8, ms=3, zorder=1)
    desc = descriptives(table, measure)
    means = np.array([desc[a].mean for a in table.agents])
    lo = np.array([desc[a].ci_low for a in table.agents])
    hi = np.array([desc[a].ci_high for a in table.agents])
    err = np.vstack([means - lo, hi - means])
    ax.errorbar(xs, means, yerr=np.nan_to_num(err), fmt="D", color="C3", ms=7, capsize=5, lw=2, zorder=3,
                label="mean, 95% CI")
    ax.set_xticks(xs)
    ax.set_xticklabels([f"{a}\n(n={desc[a].n})" for a in table.agents])
    ax.set_xlim(-0.5, k - 0.5)
    ax.set_ylabel(measure)
    ax.set_title(title or f"{measure}: each line one participant")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------------------------
# archetype weights and the AA agent's score


def weight_evenness(weights) -> np.ndarray:
    """The normalised entropy of each row of convex weights: 0 for one archetype, 1 for an even mixture."""
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] < 2:
        raise AnalysisError(f"weights must be participants x archetypes (2 or more), got shape {w.shape}")
    if np.isnan(w).any() or (w < -1e-9).any():
        raise AnalysisError("weights must be >= 0 and not missing")
    total = w.sum(axis=1, keepdims=True)
    if (total <= 0).any():
        raise AnalysisError("every participant's weights must have a positive sum")
    p = np.clip(w, 0.0, None) / total
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -np.sum(np.where(p > 0, p * np.log(p), 0.0), axis=1)
    return h / math.log(w.shape[1])


@dataclasses.dataclass(frozen=True)
class ArchetypeLink:
    agent: str
    measure: str
    rows: tuple[dict, ...]  # participant, w0.., evenness, max_weight, cluster, <measure> with <agent>
    n: int  # participants with both weights and a value with the agent
    spearman_rho: float  # evenness vs the agent's value
    spearman_p: float
    by_cluster: dict[str, Descriptives]

    def to_dict(self) -> dict:
        """JSON-ready (``nan`` becomes ``None``)."""
        return _jsonable(dataclasses.asdict(self))


def archetype_link(table: GameTable, participants: Sequence[str], weights, clusters: Sequence | None = None,
                   agent: str = "AA", measure: str = "score") -> ArchetypeLink:
    """For every participant given: their archetype weights (rows of ``weights``), the weights' evenness
    (:func:`weight_evenness`), their largest weight, their play-style cluster, and their ``measure`` with
    ``agent``; the Spearman correlation of evenness with that value (over those who have both), and the
    value's descriptives per cluster. A participant without a game with ``agent`` keeps ``None``."""
    if agent not in table.agents:
        raise AnalysisError(f"no agent {agent!r} in the table; agents: {list(table.agents)}")
    participants = [str(p) for p in participants]
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[0] != len(participants):
        raise AnalysisError(f"weights: one row per participant ({len(participants)}), got shape {w.shape}")
    if len(set(participants)) != len(participants):
        raise AnalysisError("participants must be distinct")
    if clusters is not None and len(clusters) != len(participants):
        raise AnalysisError(f"clusters: one per participant ({len(participants)}), got {len(clusters)}")
    even = weight_evenness(w)
    col = table.column(measure)[:, table.agents.index(agent)]
    index = {p: k for k, p in enumerate(table.participants)}
    unknown = [p for p in participants if p not in index]
    if unknown:
        raise AnalysisError(f"participant(s) {unknown[:5]} have no games in the table")
    vals = np.array([col[index[p]] for p in participants])
    norm = np.clip(w, 0, None) / w.sum(axis=1, keepdims=True)
    rows = []
    for k, p in enumerate(participants):
        row = {"participant": p}
        row.update({f"w{j}": float(norm[k, j]) for j in range(w.shape[1])})
        row["evenness"] = float(even[k])
        row["max_weight"] = float(norm[k].max())
        row["cluster"] = None if clusters is None else str(clusters[k])
        row[f"{measure}[{agent}]"] = None if np.isnan(vals[k]) else float(vals[k])
        rows.append(row)
    ok = ~np.isnan(vals)
    n = int(ok.sum())
    if n >= 3 and np.ptp(even[ok]) > 0 and np.ptp(vals[ok]) > 0:
        res = stats.spearmanr(even[ok], vals[ok])
        rho, p = float(res.statistic), float(res.pvalue)
    else:
        rho = p = math.nan
    by_cluster = {}
    if clusters is not None:
        for c in dict.fromkeys(str(c) for c in clusters):
            by_cluster[c] = describe(vals[[str(x) == c for x in clusters]])
    return ArchetypeLink(agent, measure, tuple(rows), n, rho, p, by_cluster)


def format_archetype_link(link: ArchetypeLink) -> str:
    k = sum(1 for c in link.rows[0] if c.startswith("w") and c[1:].isdigit()) if link.rows else 0
    head = "participant".ljust(14) + "".join(f"{'w' + str(j):>7s}" for j in range(k))
    lines = [f"Archetype weights and {link.measure} with {link.agent}",
             head + f"{'even':>7s}{'max w':>7s}  {'cluster':10s}{link.measure:>9s}"]
    for row in link.rows:
        v = row[f"{link.measure}[{link.agent}]"]
        lines.append(row["participant"][:13].ljust(14) + "".join(f"{row['w' + str(j)]:7.3f}" for j in range(k))
                     + f"{row['evenness']:7.3f}{row['max_weight']:7.3f}  {str(row['cluster'] or '-'):10s}"
                     + (f"{v:9.2f}" if v is not None else f"{'-':>9s}"))
    lines.append(f"Spearman: evenness of the weights vs {link.measure} with {link.agent}: rho = "
                 f"{_f(link.spearman_rho, 3, 0).strip()}, p = {_g(link.spearman_p, 0).strip()} (n = {link.n})")
    for c, d in link.by_cluster.items():
        lines.append(f"  cluster {c}: n = {d.n}, mean {_f(d.mean, 2, 0).strip()}, SD {_f(d.sd, 2, 0).strip()}")
    return "\n".join(lines)
