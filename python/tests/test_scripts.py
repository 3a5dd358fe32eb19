"""The statistics of scripts/ that docs/results.md quotes: the Wilson
interval against published values, and the wire runs' paired gap."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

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
