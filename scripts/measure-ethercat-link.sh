#!/bin/bash
# The EtherCAT cycle beside the UDP link and the iceoryx2 hop, in one session: three realtime
# runs of paper-case1 at 1 kHz back to back (the emulator backend, UDP across a veth pair
# between two network namespaces, EtherCAT across another), then their percentiles side by
# side. Root (namespaces, raw sockets). DUR=seconds per run (default 20); LOAD=hogs runs all
# three beside two CPU hogs (`yes > /dev/null` twice, nice 0), started and stopped here.
set -e
cd "$(dirname "$0")/.."
ROOT=$(pwd)
H=${HIL:-$ROOT/target/release/hil}
D=${DUR:-20}
M=/tmp/meas-ecat
rm -rf $M && mkdir -p $M
abs() { sed -e "s#\"../plant.toml\"#\"$ROOT/config/plant.toml\"#" -e "s#\"../bank.toml\"#\"$ROOT/config/bank.toml\"#" "$1"; }
abs config/scenarios/paper-case1-udp.toml \
  | sed -e 's#127.0.0.1:9000#10.77.201.2:9000#' -e 's#127.0.0.1:0#10.77.201.1:0#' \
        -e 's#spawn_emulator = true#spawn_emulator = true\nemulator_netns = "mecat-b"#' > $M/udp.toml
abs config/scenarios/paper-case1-ethercat.toml \
  | sed -e 's#"hilecat0"#"mea"#' -e 's#"hilecat1"#"meb"\nemulator_netns = "mecat-b"#' > $M/ecat.toml
ip netns add mecat-a; ip netns add mecat-b
hogs=()
cleanup() {
  for p in "${hogs[@]:-}"; do [ -n "$p" ] && kill "$p" 2>/dev/null || true; done
  ip netns delete mecat-a; ip netns delete mecat-b
}
trap cleanup EXIT
ip -n mecat-a link add mua type veth peer name mub netns mecat-b
ip -n mecat-a addr add 10.77.201.1/24 dev mua; ip -n mecat-b addr add 10.77.201.2/24 dev mub
ip -n mecat-a link add mea type veth peer name meb netns mecat-b
for n in mecat-a:mua mecat-b:mub mecat-a:mea mecat-b:meb; do ip -n ${n%:*} link set ${n#*:} up; done
for n in mecat-a mecat-b; do ip -n $n link set lo up; done
if [ "${LOAD:-quiet}" = hogs ]; then
  yes > /dev/null & hogs+=($!)
  yes > /dev/null & hogs+=($!)
  sleep 1
fi
echo "load ${LOAD:-quiet}, load average before: $(cat /proc/loadavg)"
$H run config/scenarios/paper-case1.toml --duration $D --out $M/emu --run-id mecat-emu > $M/emu.log 2>&1 || true
ip netns exec mecat-a $H run $M/udp.toml --duration $D --out $M/udp --run-id mecat-udp > $M/udp.log 2>&1 || true
ip netns exec mecat-a $H run $M/ecat.toml --duration $D --out $M/ecat --run-id mecat-ecat > $M/ecat.log 2>&1 || true
echo "load after: $(cat /proc/loadavg)"
python3 - <<'PY'
import json
M="/tmp/meas-ecat"
print("| path | link round trip p50 / p99 / p99.9 [µs] | iceoryx2 hop bank → plant p50 / p99 / p99.9 [µs] | loop round trip p50 / p99 / p99.9 [µs] | late ticks (deadline / skipped / stale / state; unexplained) | frames lost / wrong WKC |")
print("|---|---|---|---|---|---|")
for name, label in [("emu","emulator backend (no link)"),("udp","UDP, veth between two namespaces"),("ecat","EtherCAT, veth between two namespaces")]:
    try:
        p=json.load(open(f"{M}/{name}/plant-emulator.json"))
    except Exception as e:
        print(f"| {label} | run failed: {e} | | | | |"); continue
    L=p["latency"]; c=p["counters"]; d=c.get("drive",{})
    def f(s):
        x=L.get(s)
        return "–" if not x or not x.get("count") else "%.1f / %.1f / %.1f" % (x["p50_us"], x["p99_us"], x["p999_us"])
    lost="%s / %s" % (d.get("frames_lost",0), d.get("working_counter_errors","–"))
    try:
        v=json.load(open(f"{M}/{name}/summary.json"))["runtime"]["verdict"]
        l=v["late_ticks"]; rt=v["round_trip"]
        late=f"{l['total']} ({l['torque_deadline']} / {l['grid_skipped']} / {l['command_stale']} / {l['state_missed']}; {l['unexplained']})"
        loop="%.1f / %.1f / %.1f" % (rt["p50_us"], rt["p99_us"], rt["p999_us"])
    except Exception as e:
        late=loop=f"no summary: {e}"
    print(f"| {label} | {f('link_round_trip')} | {f('hop_bank_to_plant')} | {loop} | {late} | {lost} |")
PY
