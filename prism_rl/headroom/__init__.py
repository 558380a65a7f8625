"""The headroom probe: what knowing each pedestrian's social stiffness is worth to a planner.

- :mod:`prism_rl.headroom.planner`: a sampling-based model-predictive controller whose crowd model is
  ORCA (pyrvo) under a given mu (numpy + pyrvo, no torch);
- :mod:`prism_rl.headroom.probe`: one cell (a crowd model x an env config) on ``prism-eval``'s
  paired scenario list, with records in ``prism-eval``'s format;
- :mod:`prism_rl.headroom.report`: the table and figure (``docs/headroom``);
- :mod:`prism_rl.headroom.cli`: ``prism-rl headroom`` (Hydra) and ``prism-rl headroom-report``.
"""

from prism_rl.headroom.planner import CROWD_MODELS, MPCPlanner, PlannerConfig
from prism_rl.headroom.probe import HeadroomConfig, PlannerPolicy, run_cell

__all__ = ["CROWD_MODELS", "MPCPlanner", "PlannerConfig", "HeadroomConfig", "PlannerPolicy", "run_cell"]
