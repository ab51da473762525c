#!/usr/bin/env bash
# Copy the records of every finished run under ROOT into the clone's
# results/ folder, so that `drive report results/<sweep>` works from any
# checkout after the machine that trained them is gone. A run counts as
# finished when it has done.json; checkpoints, replay, plots and videos
# stay behind (they are large and can be regrown from the same seed).
#
#   tools/archive_runs.sh /work/runs            # every sweep under it
#   tools/archive_runs.sh /work/runs pixels-s1  # one sweep
#
# DRIVE_RESULTS_DIR sets another destination (the tests use it).
set -euo pipefail
root="${1:?usage: tools/archive_runs.sh ROOT [SWEEP...]}"
shift
dest="${DRIVE_RESULTS_DIR:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/results}"
if [ "$#" -gt 0 ]; then sweeps=("$@"); else
  mapfile -t sweeps < <(find "$root" -mindepth 1 -maxdepth 1 -type d -printf '%f\n' | sort)
fi
n=0
for sweep in "${sweeps[@]}"; do
  [ -d "$root/$sweep" ] || { echo "archive_runs: no sweep folder $root/$sweep" >&2; exit 1; }
  while IFS= read -r done; do
    run="$(dirname "$done")"
    rel="${run#"$root"/}"
    mkdir -p "$dest/$rel"
    # A finished run always has these; a run made by `drive run` outside a
    # sweep has no sweep-run.json.
    cp -p "$run/config.json" "$run/metrics.jsonl" "$run/done.json" "$dest/$rel/"
    if [ -f "$run/sweep-run.json" ]; then cp -p "$run/sweep-run.json" "$dest/$rel/"; fi
    n=$((n + 1))
  done < <(find "$root/$sweep" -name done.json -type f | sort)
done
echo "archived $n finished runs into $dest"
