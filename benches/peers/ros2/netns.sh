# Sourced by this folder's scripts: a network namespace of the script's
# own, `$ns`, whose loopback carries multicast (DDS discovery), and
# `in_ns` to run a command in it with ROS 2's environment. The caller
# sets `ns` and deletes the namespace on exit.

make_ns() {
  ip netns add "$ns"
  ip netns exec "$ns" ip link set lo up
  ip netns exec "$ns" ip link set lo multicast on
  ip netns exec "$ns" ip route add 224.0.0.0/4 dev lo
}

in_ns() { ip netns exec "$ns" env ROS_DOMAIN_ID=0 RMW_IMPLEMENTATION=rmw_fastrtps_cpp "$@"; }
