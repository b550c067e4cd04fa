#!/bin/sh
# A veth pair for the shipped EtherCAT scenarios (config/scenarios/*-ethercat.toml):
# hilecat0 (the MainDevice, the plant process) <-> hilecat1 (ethercat-emulator), both in this
# network namespace. `scripts/ethercat-veth.sh down` removes it. Needs root (CAP_NET_ADMIN).
set -eu
case "${1:-up}" in
up)
    ip link add hilecat0 type veth peer name hilecat1
    ip link set hilecat0 up
    ip link set hilecat1 up
    ;;
down)
    ip link delete hilecat0
    ;;
*)
    echo "usage: $0 [up|down]" >&2
    exit 2
    ;;
esac
