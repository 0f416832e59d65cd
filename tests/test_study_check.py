"""jaxcook.evaluation.study_check and benchmarks/study_check.py: a page's commands read in full, numbers
compared within the noise band, drift and missing numbers failing, config changes named."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from script_helpers import load_script

from jaxcook.evaluation.study_check import band, compare, config_changes, expand, numbers, page_commands

REPO = Path(__file__).resolve().parents[1]


def test_expand_runs_every_value_of_nested_loops_in_order():
    line = "for P in a b; do for S in x y; do python t.py --p $P --s $S; done; done   # -> runs/<P>_<S>"
    assert expand(line) == [["python", "t.py", "--p", p, "--s", s] for p in "ab" for s in "xy"]
    assert expand('python e.py --extra "N, k = 6=runs/x"  # note') == [["python", "e.py", "--extra", "N, k = 6=runs/x"]]
    with pytest.raises(ValueError, match="not a python command"):
        expand("nohup make")


def test_page_commands_reads_the_first_blocks_of_the_commands_section(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# t\n\n    python no.py\n\n## Commands\n\nfirst:\n\n    python a.py\n    python b.py\n\nthen:\n\n"
                    "    python c.py\n\nlast:\n\n    python d.py\n\n## Other\n\n    python e.py\n")
    assert page_commands(page, 1) == ["python a.py", "python b.py"]
    assert page_commands(page, 2) == ["python a.py", "python b.py", "python c.py"]
    assert page_commands(page, 9) == ["python a.py", "python b.py", "python c.py", "python d.py"]
    (tmp_path / "q.md").write_text("# no commands\n")
    with pytest.raises(ValueError, match="Commands"):
        page_commands(tmp_path / "q.md")


@pytest.mark.parametrize("study", ["styles", "human_data", "aa"])
def test_the_studies_chains_end_with_their_evaluation_and_scripts_exist(study):
    page, blocks, _ = load_script("benchmarks/study_check.py").STUDIES[study]
    argvs = [a for line in page_commands(REPO / "docs" / page, blocks) for a in expand(line)]
    for argv in argvs:
        assert (REPO / argv[1]).exists(), argv
    last = {"styles": "eval/styles_study.py", "human_data": "eval/bc_seeds.py", "aa": "eval/aa_study_sets.py"}[study]
    assert argvs[-1][1] == last


def test_band_and_compare():
    assert band((100.0, 1.0), (100.0, 1.0)) == pytest.approx(5.0)  # 5% beats 3 * sqrt(2)
    assert band((10.0, 4.0), (12.0, 3.0)) == pytest.approx(15.0)  # 3 combined SEs
    assert band((10.0, 0.0), (10.0, 0.0)) == 2.0  # the floor
    rows = compare({"a": (100.0, 1.0), "b": (50.0, 0.5), "c": (7.0, 0.0)}, {"a": (104.0, 1.0), "b": (60.0, 0.5),
                                                                            "d": (1.0, 0.0)})
    by = {r["name"]: r for r in rows}
    assert by["a"]["ok"] and not by["b"]["ok"]  # 10 points > max(2.1, 2.5, 2)
    assert not by["c"]["ok"] and by["c"]["fresh"] is None  # missing fails
    assert by["d"]["ok"] and by["d"]["recorded"] is None  # new numbers are listed, not failed


def _styles_results():
    return {"layout": "cramped_room",
            "results": {"PPO_SP": {"train_return": [220.0, 8.0], "H_proxy": [109.0, 2.6], "env_steps": 499200,
                                   "seeds": 3, "per_seed": {"H_proxy": [112, 112, 104]}}},
            "provenance": {"commit": "a" * 40, "runs": {"PPO_SP": {"config": {"gamma": 0.97, "num_envs": 16}}}}}


def test_numbers_of_each_results_kind():
    assert numbers("styles", _styles_results()) == {"PPO_SP | train_return": (220.0, 8.0),
                                                    "PPO_SP | H_proxy": (109.0, 2.6)}
    hp = {"results": {"cramped_room": {"results": {"SP+SP": [220.7, 3.0]}, "seeds": {}}}, "checks": {}}
    assert numbers("human_proxy", hp) == {"cramped_room | SP+SP": (220.7, 3.0)}
    bs = {"cramped_room": {"summary": {"BC+H_proxy idx0": [103.4, 2.5, 98.6, 110.8]}}, "provenance": {}}
    assert numbers("bc_seeds", bs) == {"cramped_room | BC+H_proxy idx0": (103.4, 2.5)}
    cell = lambda m, lo, hi: {"mean": m, "lo": lo, "hi": hi, "n": 60}
    aa = {"unseen vs FCP": {"baseline": "FCP", "pooled": {
        "AA (mix)": {"score": cell(209.9, 205.98, 213.82), "vs_baseline": cell(1.6, -0.36, 3.56)},
        "PPO_SP": {"score": cell(117.4, 110.5, 124.2), "vs_baseline": cell(-90.8, -100.0, -81.6)},
        "FCP": {"score": cell(208.2, 204.28, 212.12), "vs_baseline": cell(0.0, 0.0, 0.0)}}}, "provenance": {}}
    got = numbers("aa_sets", aa)
    assert set(got) == {"unseen vs FCP | AA (mix)", "unseen vs FCP | AA (mix) - FCP", "unseen vs FCP | FCP"}
    assert got["unseen vs FCP | AA (mix) - FCP"] == pytest.approx((1.6, 1.0))
    assert got["unseen vs FCP | FCP"] == pytest.approx((208.2, 2.0))
    with pytest.raises(ValueError, match="unknown results kind"):
        numbers("nope", {})


def test_config_changes_name_the_field():
    a, b = _styles_results(), _styles_results()
    assert config_changes(a, b) == []
    b["provenance"]["runs"]["PPO_SP"]["config"]["gamma"] = 0.99
    assert config_changes(a, b) == ["PPO_SP: gamma 0.97 -> 0.99"]


def test_the_check_fails_loudly_on_drift(tmp_path, capsys, monkeypatch):
    script = load_script("benchmarks/study_check.py")
    recorded = _styles_results()
    ref = tmp_path / "recorded.json"
    ref.write_text(json.dumps(recorded))
    page, blocks, files = script.STUDIES["styles"]
    monkeypatch.setitem(script.STUDIES, "styles", (page, blocks, [(files[0][0], str(ref), "styles")]))
    same = tmp_path / "same.json"
    same.write_text(json.dumps(recorded))
    script.main(["styles", "--fresh", str(same)])
    assert "all numbers within the noise band" in capsys.readouterr().out
    drifted = copy.deepcopy(recorded)
    drifted["results"]["PPO_SP"]["H_proxy"] = [109.0 + 30.0, 2.6]
    drifted["provenance"]["runs"]["PPO_SP"]["config"]["gamma"] = 0.99
    (tmp_path / "drift.json").write_text(json.dumps(drifted))
    with pytest.raises(SystemExit, match="DRIFT: 1 number"):
        script.main(["styles", "--fresh", str(tmp_path / "drift.json")])
    out = capsys.readouterr().out
    assert "PPO_SP | H_proxy" in out and "+30.0" in out and "DRIFT" in out
    assert "config changed: PPO_SP: gamma 0.97 -> 0.99" in out
    with pytest.raises(SystemExit, match="takes 1 file"):
        script.main(["styles", "--fresh", str(same), str(same)])


def test_the_recorded_results_the_pages_cite_exist_and_carry_provenance():
    script = load_script("benchmarks/study_check.py")
    for page, _, files in script.STUDIES.values():
        for _, recorded, kind in files:
            path = REPO / recorded
            if not path.exists():
                pytest.skip(f"{recorded} not recorded yet")
            data = json.loads(path.read_text())
            assert numbers(kind, data), recorded
            assert len(data["provenance"]["commit"]) == 40, recorded
            assert recorded in (REPO / "docs" / page).read_text(), f"docs/{page} does not cite {recorded}"
