#!/bin/bash
# Link round trip over loopback and a veth pair (two netns) at 1 kHz, beside the iceoryx2 hop.
set -e
cd "$(dirname "$0")/.."
ROOT=$(pwd)
H=target/release/hil
D=${DUR:-20}  # seconds per run
rm -rf /tmp/meas && mkdir -p /tmp/meas
sed -e "s#\"../plant.toml\"#\"$ROOT/config/plant.toml\"#" -e "s#\"../bank.toml\"#\"$ROOT/config/bank.toml\"#" config/scenarios/paper-case1-udp.toml > /tmp/meas/lo.toml
sed -i "s/watchdog_periods = 5/watchdog_periods = 50/" /tmp/meas/lo.toml
sed -e 's#127.0.0.1:9000#10.77.200.2:9000#' -e 's#127.0.0.1:0#10.77.200.1:0#' -e 's#spawn_emulator = true#spawn_emulator = true\nemulator_netns = "meas-b"#' /tmp/meas/lo.toml > /tmp/meas/veth.toml
ip netns add meas-a; ip netns add meas-b
trap 'ip netns delete meas-a; ip netns delete meas-b' EXIT
ip -n meas-a link add mva type veth peer name mvb netns meas-b
ip -n meas-a addr add 10.77.200.1/24 dev mva; ip -n meas-b addr add 10.77.200.2/24 dev mvb
for n in meas-a:mva meas-b:mvb; do ip -n ${n%:*} link set ${n#*:} up; ip -n ${n%:*} link set lo up; done
$H run config/scenarios/paper-case1.toml --duration $D --out /tmp/meas/emu --run-id meas-emu > /tmp/meas/emu.log 2>&1 || true
$H run /tmp/meas/lo.toml --duration $D --out /tmp/meas/lo --run-id meas-lo > /tmp/meas/lo.log 2>&1 || true
ip netns exec meas-a $H run /tmp/meas/veth.toml --duration $D --out /tmp/meas/veth --run-id meas-veth > /tmp/meas/veth.log 2>&1 || true
python3 - <<'PY'
import json
for name in ["emu","lo","veth"]:
    p=json.load(open(f"/tmp/meas/{name}/plant-emulator.json"))
    L=p["latency"]; c=p["counters"]
    def f(s):
        x=L.get(s,{}); return "n=%s p50 %.1f p99 %.1f p99.9 %.1f max %.1f us"%(x.get("count"),x.get("p50_us",0),x.get("p99_us",0),x.get("p999_us",0),x.get("max_us",0))
    print(name, "ok", p["ok"], "misses", c["deadline_misses"], "published", c["states_published"], "skipped", c["clock_skipped"])
    for s in ["link_round_trip","hop_bank_to_plant","round_trip"]:
        print("  %-18s %s"%(s,f(s)))
    d=c["drive"]; print("  drive", {k:d[k] for k in ["frames_ok","frames_late","frames_lost","frames_corrupted","frames_duplicated","frames_reordered","states_missed","fault_frames"]})
PY
