"""The human study's protocol, without the server: the study file, the counterbalanced order, the analysis.

* :mod:`jaxcook.study.config`: the study file (TOML) read and checked whole at start (:func:`load_study` ->
  :class:`Study`), and the questionnaire answers (:func:`validate_answer`);
* :mod:`jaxcook.study.assignment`: the Williams Latin square over the agents and each newcomer's row
  (:func:`next_row`, :class:`Counterbalance`), keeping completed participants balanced;
* :mod:`jaxcook.study.analysis`: the paper's Tables II-VII for score and rating: descriptives, Friedman's test,
  pairwise Wilcoxon signed-rank tests with JZS and signed-rank Bayes factors, figures, per-participant tables
  and the archetype-weights hook (:func:`analyse`, :func:`archetype_link`).

The protocol and every key of the study file: ``docs/human_study.md``. The browser flow (``jaxcook.web``) reads
a :class:`Study`, asks :class:`Counterbalance` for rows, and exports the per-game table this analysis reads.
"""

from jaxcook.study.analysis import (
    MEASURES,
    R_MEDIUM,
    Analysis,
    AnalysisError,
    ArchetypeLink,
    Descriptives,
    GameTable,
    PairTest,
    SignedRankBF,
    analyse,
    archetype_link,
    complete_cases,
    describe,
    descriptives,
    format_analysis,
    friedman,
    game_table,
    jzs_bf10,
    jzs_bf10_paired,
    participant_rows,
    plot_measure,
    read_games_csv,
    signed_rank_bf10,
    weight_evenness,
)
from jaxcook.study.assignment import AssignmentError, Counterbalance, next_row, williams_square
from jaxcook.study.config import (
    OUTCOMES,
    Agent,
    AnswerError,
    AttentionQuestion,
    ChoiceQuestion,
    LikertQuestion,
    Stage,
    Study,
    StudyError,
    TextQuestion,
    example_path,
    load_study,
    validate_answer,
    validate_answers,
)

__all__ = [name for name in dir() if not name.startswith("_")]
