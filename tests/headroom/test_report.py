"""The headroom report: grouping by env config, paired differences on the same episodes, refusals."""

import json

import numpy as np
import pytest

from prism_rl.eval.episodes import write_records_csv
from prism_rl.headroom.report import group_cells, headroom_rows, load_cells, write_report


def _cell(root, model: str, success, vis: float = 1.0, seeds=None):
    out = root / f"{model}_vis{vis}"
    out.mkdir(parents=True)
    recs = []
    for k, s in enumerate(success):
        recs.append({"setting": "train", "policy": f"mpc:{model}", "seed": 0, "eval_seed": 1, "episode": k,
                     "scenario_seed": (seeds or list(range(100, 100 + len(success))))[k], "num_humans": 5,
                     "num_boxes": 8, "outcome": "success" if s else "collision_human", "success": int(s),
                     "collision_human": int(not s), "collision_obstacle": 0, "timeout": 0,
                     "nav_time": 12.0 + k if s else 3.0, "path_length": 6.0, "min_human_distance": 0.4,
                     "intrusion_ratio": 0.1, "return": 1.0})
    write_records_csv(out / "records.csv", recs)
    sim = {"setting": "train", "robot_visible_fraction": vis, "goal_distance": [5.0, 6.0]}
    (out / "summary.json").write_text(json.dumps({"crowd_model": model, "sim_config": sim, "seconds": 1.0}))
    return out


def test_paired_difference_and_groups(tmp_path):
    _cell(tmp_path, "true", [1, 1, 1, 1, 0, 1, 1, 1])
    _cell(tmp_path, "nominal", [1, 0, 1, 0, 0, 1, 1, 1])
    _cell(tmp_path, "nominal", [1] * 8, vis=0.2)
    groups = group_cells(load_cells([tmp_path]))
    assert [g["label"] for g in groups] == ["visible=0.2", "visible=1"]  # only the field that differs
    rows = {(r["group"], r["row"]): r for r in headroom_rows(groups, n_boot=500)}
    diff = rows[("visible=1", "true - nominal")]
    assert diff["success"] == pytest.approx(0.25)
    assert diff["success_low"] <= 0.25 <= diff["success_high"] and diff["success_low"] >= 0.0
    # nav time: compared on the episodes both models succeeded in (same values here: 0)
    assert diff["nav_time"] == pytest.approx(0.0)
    assert rows[("visible=1", "nominal")]["collision_human"] == pytest.approx(3 / 8)
    paths = write_report([tmp_path], tmp_path / "out", n_boot=200)
    text = paths["markdown"].read_text()
    assert "| visible=1 | true - nominal | 8 | +0.250 [" in text
    assert paths["figure"].stat().st_size > 0


def test_cells_that_did_not_play_the_same_episodes_are_refused(tmp_path):
    _cell(tmp_path, "true", [1, 1, 0])
    _cell(tmp_path, "nominal", [1, 1, 0], seeds=[100, 101, 999])
    with pytest.raises(ValueError, match="did not play the same episodes"):
        group_cells(load_cells([tmp_path]))


def test_two_cells_of_one_model_and_an_empty_directory_are_refused(tmp_path):
    _cell(tmp_path / "a", "true", [1, 1])
    _cell(tmp_path / "b", "true", [1, 0])
    with pytest.raises(ValueError, match="two cells of crowd_model=true"):
        group_cells(load_cells([tmp_path]))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no cell"):
        load_cells([tmp_path / "empty"])
    np.testing.assert_equal(len(load_cells([tmp_path / "a"])), 1)
