"""Table 2 metric definitions on hand-made episode records, and the records CSV."""

from __future__ import annotations

import math

import numpy as np
import pytest

from prism_rl.eval.episodes import (
    RECORD_FIELDS,
    TABLE2_METRICS,
    check_records,
    metric_terms,
    read_records_csv,
    summarize,
    write_records_csv,
)
from tests.eval.conftest import make_record


def _records():
    # 10 episodes: 5 successes, 2 human collisions, 2 obstacle collisions, 1 timeout
    outcomes = ["success"] * 5 + ["collision_human"] * 2 + ["collision_obstacle"] * 2 + ["timeout"]
    nav = [10.0, 12.0, 14.0, 16.0, 18.0, 3.0, 4.0, 5.0, 6.0, 50.0]
    path = [5.0, 5.5, 6.0, 6.5, 7.0, 1.0, 1.0, 2.0, 2.0, 9.0]
    return [make_record(k, o, n, p, intrusion_ratio=0.1 * k) for k, (o, n, p) in enumerate(zip(outcomes, nav, path))]


def test_rates_and_success_only_means():
    s = summarize(_records())
    assert s["episodes"] == 10
    assert s["success"] == pytest.approx(0.5)
    assert s["collision"] == pytest.approx(0.4)
    assert s["collision_human"] == pytest.approx(0.2)
    assert s["collision_obstacle"] == pytest.approx(0.2)
    assert s["timeout"] == pytest.approx(0.1)
    # outcome rates partition the episodes; the two collision kinds add up to the overall rate
    assert s["success"] + s["collision"] + s["timeout"] == pytest.approx(1.0)
    assert s["collision_human"] + s["collision_obstacle"] == pytest.approx(s["collision"])
    # nav time and path length: successful episodes only (failures' 3-50 s are ignored)
    assert s["nav_time"] == pytest.approx(14.0)
    assert s["path_length"] == pytest.approx(6.0)
    assert s["intrusion_ratio"] == pytest.approx(0.45)
    assert set(TABLE2_METRICS) <= set(s)


def test_no_success_gives_nan_nav_time():
    s = summarize([make_record(0, "timeout", 50.0), make_record(1, "collision_human", 2.0)])
    assert s["success"] == 0.0
    assert math.isnan(s["nav_time"]) and math.isnan(s["path_length"])


def test_min_human_distance_ignores_episodes_without_humans():
    recs = [make_record(0, "success", min_human_distance=0.4), make_record(1, "success", min_human_distance=float("nan")),
            make_record(2, "success", min_human_distance=0.8)]
    assert summarize(recs)["min_human_distance"] == pytest.approx(0.6)
    x, w = metric_terms(recs, "min_human_distance")
    np.testing.assert_array_equal(w, [1.0, 0.0, 1.0])


def test_metric_terms_are_ratio_parts():
    recs = _records()
    x, w = metric_terms(recs, "nav_time")
    assert x.shape == w.shape == (10,)
    np.testing.assert_array_equal(w, [1] * 5 + [0] * 5)
    assert x.sum() / w.sum() == pytest.approx(14.0)
    with pytest.raises(ValueError, match="metric='speed' unknown; allowed: success, collision"):
        metric_terms(recs, "speed")


def test_inconsistent_outcomes_are_refused():
    bad = make_record(3, "success")
    bad["timeout"] = 1
    with pytest.raises(ValueError, match=r"episode 3: exactly one of success, collision_human, collision_obstacle, timeout"):
        check_records([make_record(0, "success"), bad])
    with pytest.raises(ValueError, match="no episode records"):
        summarize([])


def test_records_csv_roundtrip(tmp_path):
    recs = _records()
    recs[0]["min_human_distance"] = float("nan")
    path = write_records_csv(tmp_path / "sub" / "records.csv", recs)
    assert path.read_text().splitlines()[0] == ",".join(RECORD_FIELDS)
    assert not list(path.parent.glob(".*tmp*"))  # the temp file of the atomic write is gone
    back = read_records_csv(path)
    assert len(back) == 10
    assert back[3]["episode"] == 3 and isinstance(back[3]["success"], int)
    assert math.isnan(back[0]["min_human_distance"])
    assert summarize(back) == pytest.approx(summarize(recs), nan_ok=True)


def test_read_refuses_other_csv(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"not a records file, column\(s\) \['policy', 'setting', 'episode'"):
        read_records_csv(p)
