#!/usr/bin/env bash
# The paper-regime training runs outlive a session only in git: outputs/ is ignored and a new session
# starts from a fresh checkout. `runs.sh save` copies each run under outputs/policy/paper into
# docs/results_paper/runs (its config, logs, TensorBoard events and resume checkpoint last.pt, plus
# final.pt when it has finished); `runs.sh restore` copies them back so that the same prism-train
# command with resume=auto continues each run from its last checkpoint. Run from the repository root.
set -euo pipefail
live=outputs/policy/paper
kept=docs/results_paper/runs
case "${1:-}" in
  save)    from=$live; to=$kept ;;
  restore) from=$kept; to=$live ;;
  *) echo "usage: $0 save|restore" >&2; exit 2 ;;
esac
shopt -s nullglob
runs=("$from"/*_seed*/)
[ ${#runs[@]} -gt 0 ] || { echo "$0: no runs under $from" >&2; exit 1; }
for run in "${runs[@]}"; do
  name=$(basename "$run")
  ckpts=("$run"/checkpoints/*.pt)
  if [ ${#ckpts[@]} -eq 0 ]; then echo "$name: no checkpoint yet, skipped"; continue; fi
  # the checkpoint first: logs newer than it are dropped on resume, logs older than it would be a gap
  mkdir -p "$to/$name/checkpoints"
  cp -a "${ckpts[@]}" "$to/$name/checkpoints/"
  for item in config.json metrics.jsonl eval.jsonl policy.log tb .hydra; do
    [ -e "$run/$item" ] && cp -a "$run/$item" "$to/$name/"
  done
  echo "$name: $(ls "$to/$name/checkpoints" | tr '\n' ' ')"
done
