#!/usr/bin/env bash
# Create a virtual SocketCAN interface (default vcan0) for two-process runs on machines
# whose kernel has the vcan module. Needs root (or CAP_NET_ADMIN).
#   scripts/setup-vcan.sh [NAME]
set -euo pipefail
name="${1:-vcan0}"
if ip link show "$name" >/dev/null 2>&1; then
  echo "$name exists"
  exit 0
fi
if ! modprobe vcan 2>/dev/null && ! ip link add dev "$name" type vcan 2>/dev/null; then
  echo "this kernel has no vcan support (CONFIG_CAN_VCAN); use udp_multicast with --isolate" >&2
  exit 1
fi
ip link show "$name" >/dev/null 2>&1 || ip link add dev "$name" type vcan
ip link set up "$name"
echo "$name is up"
