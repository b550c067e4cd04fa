#!/usr/bin/env bash
# Every fault case at the ends of its interval (and case 1 at the paper's b = 11.69), onset
# 1.5 s, x(0) = [1, 0.4, 0.5, 0.1], pessimistic policy, under Algorithms 1 and 2 and both
# references of law (6); prints a Markdown table (docs/results.md). Needs target/release/hil
# (cargo build --release -p hil) and jq. Usage: [POLICY=optimistic] scripts/vertex-table.sh [OUT_DIR]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
hil="$root/target/release/hil"
out="${1:-$(mktemp -d)}"
policy="${POLICY:-pessimistic}"
mkdir -p "$out"
cases=(
  "1|b = 10.0|b=10" "1|b = 11.69|b=11.69" "1|b = 15.0|b=15"
  "2|k_scale = 0.25|k=25%" "2|k_scale = 0.5|k=50%"
  "3|k_scale = 0.5|k=50%" "3|k_scale = 0.75|k=75%"
  "4|c = 30.0|c=30" "4|c = 40.0|c=40"
  "0||fault-free"
)
echo "| case | value | law (6) reference | alg | detection [s] | sequence | final |"
echo "|---|---|---|---|---|---|---|"
for spec in "${cases[@]}"; do
  IFS='|' read -r mode value label <<<"$spec"
  for ref in activation sliding; do
    for alg in 1 2; do
      f="$out/case$mode-${label//[^a-z0-9]/_}-$ref-$alg.toml"
      {
        echo "name = \"vertex\""
        echo "plant = \"$root/config/plant.toml\""
        echo "bank = \"$root/config/bank.toml\""
        echo "rate_hz = 1000.0"
        echo "duration_s = 6.0"
        echo "x0 = [1.0, 0.4, 0.5, 0.1]"
        if [ "$mode" != 0 ]; then
          echo "[fault]"; echo "mode = $mode"; echo "onset_s = 1.5"; echo "$value"
        fi
        echo "[supervisor]"; echo "algorithm = $alg"; echo "policy = \"$policy\""
        echo "[detector]"; echo "reference = \"$ref\""
        if [ "$ref" = sliding ]; then echo "window_s = 0.25"; fi
      } >"$f"
      run="${f%.toml}"
      "$hil" sim "$f" --out "$run" >/dev/null
      jq -r --arg c "$mode" --arg v "$label" --arg r "$ref" --arg a "$alg" '
        def seq: [.switches[] | (if .why == "accepted" then .controller + "✓"
                   elif .why == "pruned" then .controller + "✗"
                   elif .dwell_s == null then .controller + "(" + .why + ")"
                   else .controller + "(" + ((.dwell_s * 1000 | round | tostring) + " ms)") end)]
                 | if length == 0 then "—" else join(" → ") end;
        "| \(if $c == "0" then "5" else $c end) | \($v) | \($r) | \($a) | \(if .detection_time_s == null then "none" else (.detection_time_s * 1000 | round / 1000 | tostring) end) | \(seq) | \(.final_controller)\(if .final_controller_matches_fault then " (right)" else "" end) |"
      ' "$run/summary.json"
    done
  done
done
