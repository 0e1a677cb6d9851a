#!/usr/bin/env bash
# Issue 16's training study: arms of the near-optimal recipe trained on the same dataset, seed
# and step budget, each changing one thing (the -ft arms fine-tune models/near-optimal-small
# instead of starting from nothing, -ft-tight models/near-optimal-tight-small), then scored by
# the evaluator on the same held-out set and the MovingAI maps. About 15 minutes a 600-step arm
# on 2 idle cores, 25-35 a 1,200-step fine-tune.
#
#   bash scripts/study.sh [WORKDIR] [ARM ...]      (default: study, every arm)
#
# Each arm's config is written to WORKDIR/configs/ARM.toml; its run is WORKDIR/checkpoints/ARM
# and its evaluation WORKDIR/eval/ARM. `python3 scripts/study-table.py WORKDIR` prints the table.
# A rerun skips what is done (training resumes, finished evaluations are kept).
set -euo pipefail
cd "$(dirname "$0")/.."
L=${LODESTAR:-target/release/lodestar}
[ -x "$L" ] || cargo build -q --release -p lodestar-cli
work=${1:-study}
shift || true
steps=${STUDY_STEPS:-600}
# MOVINGAI= (empty) scores the held-out set only.
movingai=${MOVINGAI-../shared/maps/movingai}
all_arms=(mse-20 l1-20 bce-20 none mse-80 lr-x2 half-data delta-0.02 delta-0.02-ft delta-0.02-ft-bce
  delta-0.01-ft-bce delta-0.01-ft-tight-bce)
# Fine-tunes that continue the shipped model train longer: STUDY_FT_STEPS (default 1200).
ft_steps=${STUDY_FT_STEPS:-1200}
arms=("${@:-${all_arms[@]}}")
mkdir -p "$work/configs" "$work/eval"

# The recipe of pipeline/near-optimal.toml at a shorter budget: $1 holds the arm's [training]
# lines, $2 the dataset's shard count, $3 what the arm changes, $4 extra [generation] lines.
config() {
  cat <<TOML
# Study arm written by scripts/study.sh: pipeline/near-optimal.toml, ${5:-$steps} steps, with
# [training] changed by: ${3:-nothing (the baseline)}
[dataset]
name = "near-optimal"
num_shards = $2
maps_per_shard = 15

[generation]
near_optimal = true
${4:-}

[model]
repair = "connect"

[training]
steps = ${5:-$steps}
validation_fraction = 0.2
validation_samples = 64
log_every = 50
validate_every = 300
checkpoint_every = 300
target = "near-optimal"
augment = true
$1

[evaluation]
rrt_star_tasks = 100
runs = 20
eval_shards = 2
TOML
}

lr="lr_generator = 0.001
lr_discriminator = 0.0001"
# The BCE fine-tunes' training section, less the model they start from.
ft_bce="lr_generator = 0.0005
lr_discriminator = 0.00005
pixel_loss = \"bce\"
pixel_weight = 20.0"
# Every arm's config is written, since the datasets below are made from some of them.
for arm in "${all_arms[@]}"; do
  shards=32 gen="" arm_steps=""
  case $arm in
    mse-20) body="$lr
pixel_loss = \"mse\"
pixel_weight = 20.0" why="" ;;
    l1-20) body="$lr
pixel_loss = \"l1\"
pixel_weight = 20.0" why="the pixel loss is L1" ;;
    bce-20) body="$lr
pixel_loss = \"bce\"
pixel_weight = 20.0" why="the pixel loss is BCE" ;;
    none) body="$lr" why="no pixel loss (the paper's adversarial terms only)" ;;
    mse-80) body="$lr
pixel_loss = \"mse\"
pixel_weight = 80.0" why="the pixel weight is 80" ;;
    lr-x2) body="lr_generator = 0.002
lr_discriminator = 0.0002
pixel_loss = \"mse\"
pixel_weight = 20.0" why="both learning rates doubled" ;;
    half-data) shards=16 body="$lr
pixel_loss = \"mse\"
pixel_weight = 20.0" why="half the dataset (16 of the 32 shards: the same first 16)" ;;
    delta-0.02) body="$lr
pixel_loss = \"mse\"
pixel_weight = 20.0" why="the target: the band at delta = 0.02 (its own dataset)" gen="near_optimal_delta = 0.02" ;;
    delta-0.02-ft) body="lr_generator = 0.0005
lr_discriminator = 0.00005
pixel_loss = \"mse\"
pixel_weight = 20.0
init_from = \"models/near-optimal-small\"" why="the delta = 0.02 target, fine-tuning the shipped model at half the learning rates" gen="near_optimal_delta = 0.02" ;;
    delta-0.0[12]-ft-bce) delta=${arm#delta-} delta=${delta%-ft-bce} arm_steps=$ft_steps body="$ft_bce
init_from = \"models/near-optimal-small\"" why="the delta = $delta target with BCE, fine-tuning the shipped model at half the learning rates" gen="near_optimal_delta = $delta" ;;
    delta-0.01-ft-tight-bce) arm_steps=$ft_steps body="$ft_bce
init_from = \"models/near-optimal-tight-small\"" why="the delta = 0.01 target with BCE, fine-tuning the tight-band model (a second stage after delta = 0.02)" gen="near_optimal_delta = 0.01" ;;
    *) echo "unknown arm $arm (one of ${all_arms[*]})" >&2; exit 2 ;;
  esac
  config "$body" "$shards" "$why" "$gen" "$arm_steps" > "$work/configs/$arm.toml"
done

# The datasets each arm needs and the held-out set: generated once, skipped when committed.
needs_base=false
for arm in "${arms[@]}"; do [[ $arm = delta-* ]] || needs_base=true; done
if $needs_base; then
  $L generate --config "$work/configs/mse-20.toml" --out "$work/shards/near-optimal"
fi
$L generate --config "$work/configs/mse-20.toml" --eval-set --out "$work/shards/near-optimal-eval"
if [[ " ${arms[*]} " == *" half-data "* ]]; then
  $L generate --config "$work/configs/half-data.toml" --out "$work/shards/half"
fi
if [[ " ${arms[*]} " == *" delta-0.02"* ]]; then
  $L generate --config "$work/configs/delta-0.02.toml" --out "$work/shards/delta-0.02"
fi
if [[ " ${arms[*]} " == *" delta-0.01"* ]]; then
  $L generate --config "$work/configs/delta-0.01-ft-bce.toml" --out "$work/shards/delta-0.01"
fi

for arm in "${arms[@]}"; do
  data="$work/shards/near-optimal"
  [ "$arm" = half-data ] && data="$work/shards/half"
  [[ "$arm" = delta-0.02* ]] && data="$work/shards/delta-0.02"
  [[ "$arm" = delta-0.01* ]] && data="$work/shards/delta-0.01"
  $L train --config "$work/configs/$arm.toml" --data "$data" --checkpoints "$work/checkpoints" --run "$arm" --resume
  if [ ! -f "$work/eval/$arm/eval.json" ]; then
    latest=$(cat "$work/checkpoints/$arm/latest")
    $L eval --config "$work/configs/$arm.toml" --checkpoint "$work/checkpoints/$arm/$latest" \
      --data "$work/shards/near-optimal-eval" ${movingai:+--data-unseen "$movingai"} \
      --out "$work/eval/$arm" --leaderboard "$work/leaderboard.jsonl"
  fi
done
