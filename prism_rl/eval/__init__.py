"""Evaluation of prism-rl policies (paper section 4.2, Table 2) with confidence intervals, and the
paper's reports.

- :mod:`prism_rl.eval.episodes`: fixed evaluation scenarios, batched episodes, per-episode records,
  the Table 2 metric definitions (:func:`~prism_rl.eval.episodes.metric_terms`), CSV files;
- :mod:`prism_rl.eval.policies`: trained checkpoints and reference policies as :class:`PolicyBundle`;
- :mod:`prism_rl.eval.ablations`: closed-loop ablations of PRISM's z / alpha inputs (transforms);
- :mod:`prism_rl.eval.stats`: CIs across training seeds with an episode bootstrap, paired differences;
- :mod:`prism_rl.eval.evaluate`: one ``prism-eval`` job (entry point :mod:`prism_rl.eval.cli`);
- :mod:`prism_rl.eval.report`: ``prism-report`` (Table 2, learning curves); :mod:`prism_rl.eval.table1`:
  ``prism-encoder-report`` (Table 1 and the t-SNE figure of phase 1); :mod:`prism_rl.eval.publish`;
- :mod:`prism_rl.eval.render`: top-down episode GIFs (heading, velocities, mu colour bar, outcome),
  also into TensorBoard;
- :mod:`prism_rl.eval.quickstart`: ``prism-rl quickstart`` (shipped checkpoints' Table 2, then a
  from-scratch wiring demo).
"""

from prism_rl.eval.config import EvaluateConfig, ReportConfig
from prism_rl.eval.episodes import (
    METRICS,
    RECORD_FIELDS,
    TABLE2_METRICS,
    make_eval_scenarios,
    metric_terms,
    read_records_csv,
    run_episodes,
    summarize,
    write_records_csv,
)
from prism_rl.eval.evaluate import evaluate

__all__ = [
    "EvaluateConfig", "ReportConfig", "METRICS", "RECORD_FIELDS", "TABLE2_METRICS", "make_eval_scenarios",
    "metric_terms", "read_records_csv", "run_episodes", "summarize", "write_records_csv", "evaluate",
]
