"""``python -m prism_rl.bench transforms``: it runs end to end and reports every figure (no timing
is asserted: benchmarks measure speed, tests never time)."""

from __future__ import annotations

import re

import torch

from prism_rl.transforms import bench


def test_zero_cost_encoder_returns_zeros_of_out_dim():
    enc = bench._ZeroCostEncoder(out_dim=7)
    z = enc(torch.randn(2, 3, 5, 30, 4), torch.ones(2, 3, 5, 30, dtype=torch.bool))
    assert z.shape == (2, 3, 5, 7) and not z.any()


def test_timed_encoder_counts_targets_only_while_timing():
    calls = []

    class Probe(torch.nn.Module):
        out_dim = 3

        def forward(self, history, mask, targets=None):
            calls.append(targets)
            return history.new_ones(*history.shape[:-2], 3)

    timed = bench._TimedEncoder(Probe())
    history, mask = torch.zeros(2, 4, 30, 4), torch.ones(2, 4, 30, dtype=torch.bool)
    targets = torch.tensor([[False, True, True, False], [False, True, False, False]])
    timed(history, mask, targets=targets)
    assert (timed.calls, timed.targets) == (0, 0)  # not timing yet
    timed.timing = True
    z = timed(history, mask, targets=targets)
    assert (timed.calls, timed.targets) == (1, 3) and timed.seconds > 0
    assert z.shape == (2, 4, 3) and calls[-1] is targets and timed.out_dim == 3


def test_benchmark_runs_and_reports_the_split(capsys):
    torch.manual_seed(0)  # the untrained encoder's weights and the random actions
    bench.main(["--num-envs", "3", "--warmup", "30", "--steps", "12", "--block", "6",
                "--encoder-repeats", "1", "--d-model", "16", "--heads", "2"])
    out = capsys.readouterr().out
    for label in ("bare env:", "+ PRISM transforms:", "+ transforms, zero-cost encoder:"):
        assert re.search(re.escape(label) + r"\s+\d+ env steps/s", out), out
    calls, targets = map(int, re.search(r"encoder inside the env: (\d+) calls, (\d+) targets", out).groups())
    assert calls >= 1 and targets >= 1  # the encoder ran inside the env during the timed steps
    assert "the bar allows" in out
    assert re.search(r"float32 :.*targets/s", out) and re.search(r"bfloat16:.*targets/s", out)
