#!/usr/bin/env bash
# Submits a Monte Carlo study to Slurm: an array job of N tasks, each running
# one slice of the seeds (`hmc experiment monte-carlo --shard K/N`), and a
# merge job that runs once every task has succeeded (`--dependency=afterok`)
# and writes the study's files into OUT/merged, byte for byte those of one
# run. Slurm's own retries (`--requeue`, `scontrol requeue`) apply to each task.
#
#   launch/slurm/submit.sh --trials T --tasks N --out DIR [-- ARGS of monte-carlo]
#
# Runs the `hmc` named by $HMC, else the one on PATH. The job scripts go to
# DIR/array.sh and DIR/merge.sh (kept as a record), the tasks' logs to
# DIR/slices/K.log. The last line printed is the merge job's id.
# Extra sbatch options: $SBATCH_ARGS (e.g. "--partition=short --time=1:00:00").
set -euo pipefail

usage() {
    echo "usage: $0 --trials T --tasks N --out DIR [-- ARGS of hmc experiment monte-carlo]" >&2
    exit 2
}

trials="" tasks="" out=""
extra=()
while (($#)); do
    case "$1" in
        --trials) trials="${2:-}"; shift 2 || usage ;;
        --tasks) tasks="${2:-}"; shift 2 || usage ;;
        --out) out="${2:-}"; shift 2 || usage ;;
        --) shift; extra=("$@"); break ;;
        -h|--help) usage ;;
        *) echo "$0: unknown argument $1" >&2; usage ;;
    esac
done
[[ -n "$trials" && -n "$tasks" && -n "$out" ]] || usage
for pair in "trials:$trials" "tasks:$tasks"; do
    [[ "${pair#*:}" =~ ^[1-9][0-9]*$ ]] || { echo "$0: --${pair%%:*} ${pair#*:}: expected a positive integer" >&2; exit 2; }
done
((tasks <= trials)) || { echo "$0: --tasks $tasks is more than --trials $trials: a task would have no seed" >&2; exit 2; }
hmc="${HMC:-$(command -v hmc || true)}"
[[ -x "$hmc" ]] || { echo "$0: no hmc: set HMC or put hmc on PATH" >&2; exit 2; }
hmc="$(cd "$(dirname "$hmc")" && pwd)/$(basename "$hmc")"
command -v sbatch >/dev/null || { echo "$0: sbatch not found: is this a Slurm login node?" >&2; exit 2; }

mkdir -p "$out/slices"
out="$(cd "$out" && pwd)"
quoted_extra="$(printf ' %q' "${extra[@]+"${extra[@]}"}")"

cat > "$out/array.sh" <<SCRIPT
#!/usr/bin/env bash
# Task K of $tasks: slice K of the seeds 0..$((trials - 1)).
set -euo pipefail
exec $(printf '%q' "$hmc") experiment monte-carlo --trials $trials --shard "\$SLURM_ARRAY_TASK_ID/$tasks" --out "$out/slices/\$SLURM_ARRAY_TASK_ID"$quoted_extra
SCRIPT
cat > "$out/merge.sh" <<SCRIPT
#!/usr/bin/env bash
# Joins the $tasks slices into the files of one study.
set -euo pipefail
exec $(printf '%q' "$hmc") experiment merge \$(seq -f "$out/slices/%g" 1 $tasks) --out "$out/merged"
SCRIPT
chmod +x "$out/array.sh" "$out/merge.sh"

# shellcheck disable=SC2086 # SBATCH_ARGS is a list of options
array_id="$(sbatch --parsable ${SBATCH_ARGS:-} --job-name=hmc-monte-carlo --array="1-$tasks" \
    --output="$out/slices/%a.log" "$out/array.sh")"
array_id="${array_id%%;*}"
# shellcheck disable=SC2086
merge_id="$(sbatch --parsable ${SBATCH_ARGS:-} --job-name=hmc-merge --dependency="afterok:$array_id" \
    --output="$out/merge.log" "$out/merge.sh")"
merge_id="${merge_id%%;*}"
echo "array job $array_id: $tasks tasks of hmc experiment monte-carlo --trials $trials into $out/slices"
echo "merge job $merge_id runs after all of them succeed (afterok), into $out/merged"
echo "$merge_id"
