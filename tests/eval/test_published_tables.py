"""The published Table 2 files under docs/results*/: every rate interval lies inside [0, 1], and the
Student-t tables say which interval each row uses (logit-scale t for rates)."""

import csv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TABLES = sorted(ROOT.glob("docs/results*/**/table2.csv"))
RATES = ("success", "collision", "collision_human", "collision_obstacle", "timeout")


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.skipif(not TABLES, reason="no published tables in this checkout")
@pytest.mark.parametrize("path", TABLES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_rate_interval_of_a_published_table_lies_inside_0_1(path):
    outside = []
    for row in _rows(path):
        if row["kind"] != "method":
            continue  # differences of rates lie in [-1, 1] and are not rates
        for rate in RATES:
            low, high = float(row[f"{rate}_low"]), float(row[f"{rate}_high"])
            if not 0.0 <= low <= float(row[rate]) <= high <= 1.0:
                outside.append(f"{row['setting']}/{row['method']}/{rate} [{low:.3f}, {high:.3f}]")
    assert not outside, f"{path}: {outside}"


@pytest.mark.parametrize("path", [p for p in TABLES if p.parent.name == "t_interval"],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_t_interval_tables_use_the_logit_scale_for_rates_and_say_so(path):
    methods = {row["ci_method"] for row in _rows(path) if row["kind"] == "method"}
    assert methods == {"logit_t"}, methods
    caption = path.with_suffix(".md").read_text().splitlines()[0]
    assert "on the logit scale for rates" in caption
