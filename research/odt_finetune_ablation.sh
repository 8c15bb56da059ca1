#!/bin/bash
# Which difference from the ODT code makes online finetuning lower the mean-action
# return (docs/results/odt.md, "ODT on hopper-medium-v5"). One pretraining per optimiser and seed
# (25000 updates, as odt/dt-architecture.yaml sets), then arms that each change one setting against the
# "before" run (AdamW, evaluation on the whole K), all continuing that pretraining bit for bit
# (online.start_from) and all evaluated with mean and sampled actions on the same 100 seeds.
#
#   research/odt_finetune_ablation.sh [TASK] [SEEDS] [ARMS]
#     TASK   hopper (default), walker2d or halfcheetah: the shipped config odt/TASK-medium-dt-architecture
#     SEEDS  default "0 1 2"
#     ARMS   default all of: adamw adamw_ctx5 adamw_lr1e-5 adamw_no_rollouts adamw_fixed_temperature
#            adamw_batch256 lamb_fullctx lamb
#   EVAL_EVERY=25 (rounds between the arms' evaluations: the before/after comparison needs only the
#   first and the last; each is 100 episodes with mean and 100 with sampled actions),
#   ROOT=runs/odt_ablation (runs go to ROOT/TASK/...), COMMITTED_RESULTS=research/results/odt-ablation
#   (the collected runs, skipped), SMOKE=1 (a few updates and rounds, 2
#   episodes: checks the wiring in minutes), DRY=1 (print the commands only). Finished runs are
#   skipped (as are runs collected into research/results/odt-ablation/TASK), interrupted ones resumed;
#   with the default ROOT, each finished arm is collected into research/results/odt-ablation at once.
#   Results: python research/odt_ablation_table.py collect ROOT/TASK
set -euo pipefail
TASK=${1:-hopper}
SEEDS=${2:-"0 1 2"}
ARMS=${3:-"adamw adamw_ctx5 adamw_lr1e-5 adamw_no_rollouts adamw_fixed_temperature adamw_batch256 lamb_fullctx lamb adamw_untimed lamb_untimed lamb_untimed_no_rollouts"}
REPO=$(cd "$(dirname "$0")/.." && pwd)
CONFIG=odt/${TASK}-medium-dt-architecture
DEFAULT_ROOT=$([ -z "${ROOT:-}" ] && echo 1 || echo 0)
ROOT=${ROOT:-runs/odt_ablation}/$TASK
export OMP_NUM_THREADS=1
COMMON=(train.num_threads=1)
PRETRAIN=25000
if [ "${SMOKE:-0}" = 1 ]; then
  PRETRAIN=20 EVAL_EVERY=${EVAL_EVERY:-1}
  COMMON+=(online.pretrain_updates=$PRETRAIN online.rounds=2 online.updates_per_round=10 online.eval_every=1
           eval.episodes=2 train.warmup_steps=10 train.checkpoint_every=1000)
fi

# each arm: the pretraining it continues (an optimiser, "_untimed": a model without the timestep
# embedding, as the ODT code's), then the one setting it changes
arm() {
  case $1 in
    adamw)                   echo "adamw eval.context_length=null" ;;  # docs/results/odt.md's "before"
    adamw_ctx5)              echo "adamw eval.context_length=5" ;;     # the ODT code's evaluation context
    adamw_lr1e-5)            echo "adamw eval.context_length=null train.learning_rate=1.0e-5" ;;  # AdamW steps near LAMB's size
    adamw_no_rollouts)       echo "adamw eval.context_length=null online.add_rollouts=false" ;;  # control: no online data
    adamw_fixed_temperature) echo "adamw eval.context_length=null online.temperature_lr=1.0e-12" ;;  # temperature frozen
    adamw_batch256)          echo "adamw eval.context_length=null train.batch_size=256" ;;  # the ODT code's batch
    lamb_fullctx)            echo "lamb eval.context_length=null" ;;   # the ODT code's optimiser
    lamb)                    echo "lamb eval.context_length=5" ;;      # the ODT code's optimiser and evaluation context
    adamw_untimed)           echo "adamw_untimed eval.context_length=null" ;;  # "adamw" on a model without timesteps
    lamb_untimed)            echo "lamb_untimed eval.context_length=5" ;;  # the ODT code's choices, model included
    lamb_untimed_no_rollouts) echo "lamb_untimed eval.context_length=5 online.add_rollouts=false" ;;  # control: no online data
    *) echo "unknown arm '$1'" >&2; exit 2 ;;
  esac
}

finetune() {  # RUN_DIR OVERRIDES...
  local run=$1; shift
  [ -f "$run/model/model.json" ] && { echo "done: $run"; return; }
  local resume=(); [ -f "$run/checkpoints/latest.json" ] && resume=(--resume)
  # a run stopped before its first checkpoint has nothing to resume: start it again
  if [ ${#resume[@]} = 0 ] && [ -d "$run" ]; then
    echo "no checkpoint yet, starting over: $run"
    [ "${DRY:-0}" = 1 ] || rm -rf "$run"
  fi
  local cmd=(python -m seqrl.cli finetune "$CONFIG" "${COMMON[@]}" "$@" --run-dir "$run" --no-progress "${resume[@]}")
  echo "${cmd[*]}"
  [ "${DRY:-0}" = 1 ] || (cd "$REPO" && /usr/bin/time -f "%e s wall: $run" "${cmd[@]}")
}

pretraining() {  # KEY: the settings a pretraining (and every arm continuing it) is made with
  local settings=(train.optimizer=${1%%_*} model.timestep_embedding=true)
  [ "${1#*_}" = untimed ] && settings[1]=model.timestep_embedding=false
  echo "${settings[*]}"
}

# a run collected into the repository (python research/odt_ablation_table.py collect) is finished:
# not run again, here or on a machine that lost runs/ (only for the default ROOT, never a smoke run)
COMMITTED=${COMMITTED_RESULTS:-$REPO/research/results/odt-ablation}/$TASK
committed() {
  [ "$DEFAULT_ROOT" = 1 ] && [ "${SMOKE:-0}" != 1 ] && [ -f "$COMMITTED/$1/config.yaml" ]
}
# each finished arm goes into the repository at once (uncommitted changes outlive a lost machine)
collect_now() {
  [ "$DEFAULT_ROOT" = 1 ] && [ "${SMOKE:-0}" != 1 ] || return 0
  local cmd=(python research/odt_ablation_table.py collect "$ROOT")
  echo "${cmd[*]}"
  [ "${DRY:-0}" = 1 ] || (cd "$REPO" && "${cmd[@]}")
}

declare -A TODO  # seed -> the arms still to run
for seed in $SEEDS; do
  for a in $ARMS; do
    if committed "${a}_seed$seed"; then echo "committed: $COMMITTED/${a}_seed$seed"; else TODO[$seed]+=" $a"; fi
  done
done
[ -n "${TODO[*]}" ] || exit 0

# the dataset the shipped config trains on, made from the shipped policy if this machine lacks it
DATASET=$(sed -n 's/^ *dataset: *//p' "$REPO/seqrl/configs/$CONFIG.yaml" | head -n 1)
if [ "${DRY:-0}" = 1 ]; then echo "python -m seqrl.cli data make $DATASET --if-missing --no-progress"
else (cd "$REPO" && python -m seqrl.cli data make "$DATASET" --if-missing --no-progress); fi

for seed in $SEEDS; do
  for key in $(for a in ${TODO[$seed]:-}; do arm "$a" | cut -d' ' -f1; done | sort -u); do
    # shellcheck disable=SC2046
    finetune "$ROOT/pretrain_${key}_seed$seed" train.seed=$seed $(pretraining "$key") online.rounds=0
  done
  for a in ${TODO[$seed]:-}; do
    read -r key changes <<< "$(arm "$a")"
    # shellcheck disable=SC2046,SC2086
    finetune "$ROOT/${a}_seed$seed" train.seed=$seed $(pretraining "$key") $changes \
      online.start_from="$ROOT/pretrain_${key}_seed$seed" online.eval_every="${EVAL_EVERY:-25}"
    collect_now
  done
done
