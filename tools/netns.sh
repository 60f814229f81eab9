#!/bin/sh
# Run a command inside a private network namespace whose loopback carries IPv4 multicast, so
# that augv processes can share a udp_multicast CAN bus without the multicast route leaving the
# machine. Everything started by the command lives and dies inside the namespace. Needs root
# (or an unprivileged user namespace: `unshare -rn`).
#   tools/netns.sh sh -c 'python -m augv sim-vcu --interface udp_multicast --channel 239.74.163.2 & ...'
# With --vcan, also creates vcan0 in the namespace (fails where the kernel has no CAN).
set -eu
vcan=""
if [ "${1:-}" = "--vcan" ]; then
  vcan="ip link add dev vcan0 type vcan && ip link set up vcan0 &&"
  shift
fi
if [ "$#" -eq 0 ]; then
  echo "usage: $0 [--vcan] COMMAND [ARG...]" >&2
  exit 2
fi
exec unshare -n sh -c "ip link set lo up && ip link set lo multicast on &&
  ip route add 224.0.0.0/4 dev lo && $vcan exec \"\$@\"" netns "$@"
