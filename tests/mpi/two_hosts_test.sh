#!/usr/bin/env bash
# Two hosts on one machine: two network namespaces joined by a veth pair, each with its own
# address (10.213.R.1 and 10.213.R.2) and host name; mpirun runs in the first and starts the
# second rank's daemon in the other through an rsh agent that enters that namespace (where
# a cluster would use ssh), and the ranks talk over TCP between the two addresses only. A
# `sieve eval` over both writes the same JSON and Markdown as one process. Needs root and
# iproute2's `ip netns`; skips (77) where namespaces cannot be made.
# Usage: two_hosts_test.sh PATH_TO_SIEVE
set -u
sieve="$(readlink -f "$1")"
[ "$(id -u)" -eq 0 ] || { echo "skip: needs root for network namespaces"; exit 77; }
command -v ip >/dev/null || { echo "skip: no ip (iproute2)"; exit 77; }
command -v unshare >/dev/null || { echo "skip: no unshare (util-linux)"; exit 77; }
tmp="$(mktemp -d)"
id=$$
na="sieve-a-$id" nb="sieve-b-$id" va="sva$((id % 100000))" vb="svb$((id % 100000))"
net="10.213.$((id % 250))"
cleanup() {
  ip netns del "$na" 2>/dev/null
  ip netns del "$nb" 2>/dev/null
  rm -rf "$tmp"
}
trap cleanup EXIT
if ! ip netns add "$na" 2>/dev/null; then echo "skip: cannot create network namespaces here"; exit 77; fi
ip netns add "$nb" && ip link add "$va" type veth peer name "$vb" && ip link set "$va" netns "$na" &&
  ip link set "$vb" netns "$nb" && ip -n "$na" addr add "$net.1/24" dev "$va" && ip -n "$nb" addr add "$net.2/24" dev "$vb" &&
  ip -n "$na" link set lo up && ip -n "$nb" link set lo up && ip -n "$na" link set "$va" up && ip -n "$nb" link set "$vb" up ||
  { echo "FAIL: could not wire the two namespaces"; exit 1; }

# the rsh agent: "agent [ssh-style options] HOST COMMAND..." runs COMMAND in HOST's namespace
cat >"$tmp/agent" <<AGENT
#!/bin/sh
while [ "\${1#-}" != "\$1" ]; do shift; done
host="\$1"; shift
echo "\$host" >>"$tmp/agent.log"
case "\$host" in
  $net.1) ns=$na ;;
  $net.2) ns=$nb ;;
  *) echo "agent: unknown host \$host" >&2; exit 255 ;;
esac
exec ip netns exec "\$ns" unshare --uts sh -c "hostname \$ns; \$*"
AGENT
chmod +x "$tmp/agent"
printf '%s slots=1\n%s slots=1\n' "$net.1" "$net.2" >"$tmp/hosts"

export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 SIEVE_HOME="${SIEVE_HOME:-.}"
shipped="$SIEVE_HOME/models/default.ckpt"
grid=(eval --model "$shipped" --suite drawer-close,goal-press-red --perturb "none;light:3" --episodes 2 --seed 1000000
      --keep 0.5 --workers 1)
"$sieve" "${grid[@]}" --json "$tmp/one.json" >"$tmp/one.log" 2>&1 || { echo "FAIL: one process: $(tail -3 "$tmp/one.log")"; exit 1; }
# every rank prints where it ran: its host name and the address it has
probe='echo "rank $OMPI_COMM_WORLD_RANK on $(hostname) $(ip -o -4 addr show scope global | tr -s " " | cut -d" " -f4)"'
mca=(--mca plm_rsh_agent "$tmp/agent" --mca btl tcp,self --mca btl_tcp_if_include "$net.0/24"
     --mca oob_tcp_if_include "$net.0/24" --hostfile "$tmp/hosts" -np 2 --map-by node --bind-to none -x SIEVE_HOME)
in_a=(ip netns exec "$na" unshare --uts sh -c 'hostname "$0"; exec "$@"' "$na" timeout 300 mpirun)
fails=0
where="$("${in_a[@]}" "${mca[@]}" sh -c "$probe" 2>&1)"
if grep -q "rank 0 on $na $net.1/24" <<<"$where" && grep -q "rank 1 on $nb $net.2/24" <<<"$where"; then :
else echo "FAIL: the ranks did not run one in each namespace: $where"; fails=$((fails+1)); fi
"${in_a[@]}" "${mca[@]}" "$sieve" "${grid[@]}" --json "$tmp/two.json" >"$tmp/two.log" 2>&1 ||
  { echo "FAIL: eval over two hosts: $(tail -8 "$tmp/two.log")"; fails=$((fails+1)); }
if [ -s "$tmp/one.json" ] && cmp -s "$tmp/one.json" "$tmp/two.json" && cmp -s "$tmp/one.md" "$tmp/two.md"; then :
else echo "FAIL: two hosts wrote other bytes than one process"; fails=$((fails+1)); fi
grep -qx "$net.2" "$tmp/agent.log" 2>/dev/null || { echo "FAIL: the second host's daemon was not started through the agent"; fails=$((fails+1)); }
echo "two hosts: $where" | tr '\n' ';'
echo
[ $fails -eq 0 ] && echo "two hosts: the same evaluation JSON as one process"
[ $fails -eq 0 ]
