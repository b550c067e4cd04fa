#!/usr/bin/env bash
# The README's main command, quiet and beside two CPU hogs (`yes > /dev/null` twice, nice 0:
# the everyday case of a build next to the loop), at 1 kHz and 10 kHz, 60 000 ticks each; one
# line of figures per run from summary.json. Usage:
#   scripts/measure-load.sh                      # the shipped defaults
#   ARGS="--sched other --wait yield" scripts/measure-load.sh   # a candidate
#   DUR=10 RATES=1000 LOADS=hogs scripts/measure-load.sh
set -euo pipefail
cd "$(dirname "$0")/.."
H=${H:-target/release/hil}
DUR=${DUR:-60}
RATES=${RATES:-"1000 10000"}
LOADS=${LOADS:-"quiet hogs"}
ARGS=${ARGS:-}
SCENARIO=${SCENARIO:-config/scenarios/paper-case1.toml}
OUT=${OUT:-runs/measure-load}
mkdir -p "$OUT"
hogs=()
stop_hogs() { for p in "${hogs[@]:-}"; do [ -n "$p" ] && kill "$p" 2>/dev/null || true; done; hogs=(); }
trap stop_hogs EXIT
for load in $LOADS; do
  for rate in $RATES; do
    if [ "$load" = hogs ]; then
      yes > /dev/null & hogs+=($!)
      yes > /dev/null & hogs+=($!)
      sleep 1
    fi
    # 60 000 ticks at every rate.
    dur=$(python3 -c "print($DUR * 1000 / $rate)")
    dir="$OUT/$load-${rate}hz"
    rm -rf "$dir"
    # shellcheck disable=SC2086
    $H run "$SCENARIO" --rate "$rate" --duration "$dur" --out "$dir" --allow-fail $ARGS \
      > "$dir.log" 2>&1 || true
    stop_hogs
    python3 - "$dir" "$load" "$rate" <<'PY'
import json, sys
d, load, rate = sys.argv[1:]
s = json.load(open(f"{d}/summary.json"))
r = s["runtime"]; v = r["verdict"]; l = v["late_ticks"]; rt = v["round_trip"]; sh = r.get("shadow") or {}
steal = (r.get("host", {}).get("sampled") or {}).get("steal", {}).get("total_ns", 0) / 1e6
oc = r.get("host", {}).get("off_cpu") or {}
off = "/".join(f"{oc[p]['total_ms']:.1f}" if p in oc else "-"
               for p in ("plant-emulator", "controller-bank", "supervisor"))
q = r.get("host", {}).get("cpu_latency") or {}
# Entries into the idle states that halt (all but POLL), all CPUs: near 0 while the request holds.
halts = sum(st["entered"] for c in q.get("idle", []) for st in c["states"] if st["name"] != "POLL")
offmax = "/".join(f"{oc[p]['max_us']:.0f}" if p in oc else "-"
                  for p in ("plant-emulator", "controller-bank", "supervisor"))
print(f"{load:5} {rate:>5} Hz {r['sched']}/{r['wait']}: {v['ticks']} ticks, late {l['total']} "
      f"({100*l['fraction']:.3f} %: deadline {l['torque_deadline']}, skipped {l['grid_skipped']}, "
      f"stale {l['command_stale']}, state {l['state_missed']}; steal {l['steal']}, "
      f"throttling {l['throttling']}, preempted {l['preempted']}, unexplained {l['unexplained']}), "
      f"round trip p50 {rt['p50_us']:.1f} p99 {rt['p99_us']:.1f} p99.9 {rt['p999_us']:.1f} "
      f"max {rt['max_us']:.1f} us, supervisor p99 {v['supervisor_compute']['p99_us']:.2f} us, "
      f"host steal {steal:.0f} ms, off-CPU plant/bank/supervisor {off} ms (max {offmax} us), shadow equivalent {sh.get('equivalent')} "
      f"(before first late: {sh.get('equivalent_before_first_late')}), "
      f"detections {s['detections']}, final {s['final_controller']}, verdict {v['verdict']}, "
      f"kernel {r.get('host', {}).get('facts', {}).get('kernel', '?')}, "
      f"keep-awake CPUs {[k['cpu'] for k in ((r.get('host', {}).get('keep_awake') or {}).get('spinners') or [])]}, "
      f"CPU latency request {'held' if q.get('held') else 'none'} (halts {halts})")
PY
  done
done
