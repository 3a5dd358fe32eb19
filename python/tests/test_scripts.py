"""The statistics of scripts/ that docs/results.md quotes: the Wilson
interval against published values, the wire runs' paired gap, and the
success binned by the oracle's time."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import by_oracle_time  # noqa: E402
import results_ci  # noqa: E402
import wire_vs_harness  # noqa: E402


def test_the_intervals_hold_their_published_values_and_properties() -> None:
    results_ci.self_test()


def test_a_wire_report_s_gap_counts_only_missions_flown_to_an_end() -> None:
    def ep(harness: str, wire: str) -> dict:
        return {"harness": harness, "wire": wire}

    eps = (
        [ep("success", "success")] * 6
        + [ep("trapped", "success")] * 3
        + [ep("success", "geofence")]
        + [ep("collision", "collision")] * 10
        + [ep("success", "not_flown"), ep("success", "fly_failed")]
    )
    flown = wire_vs_harness.flown_of(eps)
    assert len(flown) == 20
    assert wire_vs_harness.paired_successes(flown) == (6, 3, 1, 10)
    line = wire_vs_harness.gap_line({"episodes_detail": eps})
    lo, hi = results_ci.paired_gap95(6, 3, 1, 10)
    assert line.startswith(f"+10.0 points [{100 * lo:+.1f}, {100 * hi:+.1f}] over 20 missions"), line
    assert lo < 0.0 < 0.10 < hi


def test_a_wire_success_the_sitl_s_truth_did_not_see_is_short() -> None:
    """fly's arrival is judged on the position estimate; the harness's on
    the truth. A wire success whose SITL says "goal not reached" counts as
    a miss in the gap, and a report without the SITL's word is left as is."""
    seen = {"harness": "success", "wire": "success", "sitl_goal": True}
    unseen = {"harness": "success", "wire": "success", "sitl_goal": False, "wire_fly_outcome": "success"}
    old = {"harness": "success", "wire": "success"}
    assert wire_vs_harness.truth_scored(seen) == seen
    assert wire_vs_harness.truth_scored(unseen)["wire"] == "short"
    assert wire_vs_harness.truth_scored(unseen)["wire_fly_outcome"] == "success"
    assert wire_vs_harness.truth_scored(old) == old
    eps = [seen] * 3 + [unseen] + [{"harness": "trapped", "wire": "trapped", "sitl_goal": False}] * 6
    line = wire_vs_harness.gap_line({"episodes_detail": eps})
    assert line.startswith("-10.0 points") and "over 10 missions" in line, line
    assert "in the harness alone 1" in line, line


def test_pooled_reports_are_one_setup_on_different_seeds() -> None:
    """--pooled-gap-of: the missions of reports flown on different eval
    seeds count together; another realism, or the same seed twice, is
    refused naming what differs."""
    import pytest

    def report(seed: int, realism: str, eps: list[dict]) -> dict:
        setup = {"env": "IV", "scenario": None, "realism": realism, "link": None,
                 "controller": ["bundled frsvg0"], "max_time_s": 300.0, "fly_defaults": False, "eval_seed": seed}
        return {"setup": setup, "episodes_detail": eps}

    win = {"harness": "success", "wire": "success"}
    miss = {"harness": "success", "wire": "trapped"}
    a = report(0, "px4-like", [win] * 4 + [miss])
    b = report(1, "px4-like", [win] * 5)
    line = wire_vs_harness.gap_line(wire_vs_harness.pooled([a, b]))
    assert line.startswith("-10.0 points") and "over 10 missions" in line, line
    with pytest.raises(ValueError, match="setup.realism"):
        wire_vs_harness.pooled([a, report(1, "ideal", [win])])
    with pytest.raises(ValueError, match="eval seeds"):
        wire_vs_harness.pooled([a, report(0, "px4-like", [win])])
    # A map of the buildings 5 m off is another setup than an exact one.
    exact, off = report(2, "px4-like", [win]), report(3, "px4-like", [win])
    exact["setup"] |= {"known_buildings": True, "prior_offset": 0.0, "prior_missing": 0.0, "geojson": False}
    off["setup"] |= {"known_buildings": True, "prior_offset": 5.0, "prior_missing": 0.0, "geojson": False}
    with pytest.raises(ValueError, match="setup.prior_offset"):
        wire_vs_harness.pooled([exact, off])
    with pytest.raises(ValueError, match="setup.known_buildings"):
        wire_vs_harness.pooled([a, exact])


def test_success_is_binned_by_the_oracle_s_time_on_the_same_missions() -> None:
    """Each mission the oracle solved counts in the bin of the oracle's
    steps; the ones it did not are left out; other missions are refused."""
    import pytest

    def rec(env: str, index: int, outcome: str, steps: int) -> dict:
        return {"env": env, "index": index, "seed": 100 + index, "outcome": outcome, "steps": steps}

    oracle = [rec("I", 0, "success", 50), rec("I", 1, "success", 120), rec("I", 2, "success", 100),
              rec("IV", 0, "success", 250), rec("IV", 1, "collision", 80)]
    flown = [rec("I", 0, "success", 90), rec("I", 1, "trapped", 300), rec("I", 2, "success", 200),
             rec("IV", 0, "trapped", 300), rec("IV", 1, "success", 99)]
    cells = by_oracle_time.binned(oracle, flown, [100, 200])
    assert cells == {("I", "< 100"): [1, 1], ("I", "100-200"): [1, 2], ("IV", ">= 200"): [0, 1]}
    table = by_oracle_time.table(cells, ["I", "IV"], [100, 200])
    assert "| 100-200 | 50 (2) [" in table and "| < 100 | 100 (1) [" in table, table
    with pytest.raises(ValueError, match="same missions"):
        by_oracle_time.binned(oracle, flown[:-1], [100, 200])
