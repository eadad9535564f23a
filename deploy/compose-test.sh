#!/usr/bin/env bash
# The docker-compose lab's test: builds the image, runs the paper scenario in the
# lab (deploy/docker-compose.yml) and checks its report, then runs five faults at
# the container level, each in a fresh run of the lab:
#
#   1. disconnect   one agent's container off the lab network for 5 s
#   2. pause        one agent's container paused for 5 s (a hung robot computer)
#   3. kill         one agent's container killed, started again 5 s later
#   4. lossy-link   30% packet loss and 100 ms delay on one agent's link for 5 s
#                   (tc netem in the container's network namespace, from the host; on a
#                   kernel without sch_netem, iptables NFQUEUE and `lab netem`)
#   5. router       the router's container restarted
#
# then second-agent: beside a running agent-3 container, `docker-compose run` starts a
# second agent-3; told by the router that robot 3 is hosted, it must refuse to start
# (exit 1, naming the token) and the first must keep running; and last, stop-waiting:
# an agent's container started without its router, so that it waits for it, then
# `docker-compose stop`: it must stop at SIGTERM within 5 s with exit code 0, not sit
# out Docker's 10 s grace and be killed.
#
# Each run is judged by `lab check` (deploy/lab/src/check.rs): no two robot centres
# under 0.40 m, the faulty robot reacts as SPEC §5 says, the others keep walking,
# and afterwards every goal is reached with every formation's final RMS ≤ 0.05 m.
# One summary line per case, then `N passed, M failed`; exit 1 if any failed.
# The lab is always torn down, whatever happens (a trap).
#
# Environment: SOCIOFORM_TIME_SCALE (2), SOCIOFORM_LOCALIZATION (truth | vision),
# SOCIOFORM_TEST_OUT (out/compose-test), SOCIOFORM_CASES (all: "paper disconnect
# pause kill lossy-link router second-agent stop-waiting"), SOCIOFORM_NO_BUILD=1 (use the release binaries
# already built), SOCIOFORM_IMAGE, CARGO_TARGET_DIR (target). Needs root for nsenter.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"

TIME_SCALE="${SOCIOFORM_TIME_SCALE:-2}"
OUT_ROOT="${SOCIOFORM_TEST_OUT:-$ROOT/out/compose-test}"
# Absolute: docker-compose reads a relative bind-mount source as a volume's name.
mkdir -p "$OUT_ROOT"
OUT_ROOT="$(cd "$OUT_ROOT" && pwd)"
CASES="${SOCIOFORM_CASES:-paper disconnect pause kill lossy-link router second-agent stop-waiting}"
FAULT_AT=12      # simulated s: every robot is walking then
FAULT_WALL_S=5   # how long a fault lasts (wall s)
RUN_DEADLINE_S=300
# The pid and a random number: jobs in other pid namespaces may share the engine.
PROJECT="socioform-test-$$-$RANDOM"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
BIN="$(cd "$CARGO_TARGET_DIR" 2>/dev/null && pwd || echo "$CARGO_TARGET_DIR")/release"

say() { printf '==> %s\n' "$*" >&2; }
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

# docker compose (v2 plugin) or docker-compose (v1), whichever answers.
if docker compose version >/dev/null 2>&1; then
  COMPOSE=(docker compose)
elif command -v docker-compose >/dev/null 2>&1 && docker-compose version >/dev/null 2>&1; then
  COMPOSE=(docker-compose)
else
  echo "error: neither \`docker compose\` nor \`docker-compose\` works here" >&2
  exit 1
fi
FILES=(-f "$ROOT/deploy/docker-compose.yml")
if [[ "${SOCIOFORM_LOCALIZATION:-truth}" == vision ]]; then
  FILES+=(-f "$ROOT/deploy/docker-compose.vision.yml")
fi
compose() { "${COMPOSE[@]}" -p "$PROJECT" "${FILES[@]}" "$@"; }

# Takes the lab down and sees that it is gone: a container or network of the project
# that `down` left behind (its log says why) is shown and removed, so that the next
# case starts on a clean engine and the cause is in the output.
teardown() {
  local left down_log
  if [[ -n "${NETEM_PID:-}" ]]; then kill -TERM "$NETEM_PID" 2>/dev/null || true; fi
  down_log="$(compose down --volumes --remove-orphans --timeout 5 2>&1)" || true
  left="$(docker ps -aq --filter "label=com.docker.compose.project=$PROJECT" 2>/dev/null)" || true
  if [[ -n "$left" ]]; then
    say "warning: docker-compose down left containers of $PROJECT; removing them:"
    docker ps -a --filter "label=com.docker.compose.project=$PROJECT" \
      --format '    {{.Names}} {{.Status}}' >&2 || true
    tail -3 <<<"$down_log" | sed 's/^/    down: /' >&2
    # shellcheck disable=SC2086 # one id per word
    docker rm -f $left >/dev/null 2>&1 || true
  fi
  left="$(docker network ls -q --filter "label=com.docker.compose.project=$PROJECT" 2>/dev/null)" || true
  if [[ -n "$left" ]]; then
    say "warning: docker-compose down left networks of $PROJECT; removing them"
    # shellcheck disable=SC2086 # one id per word
    docker network rm $left >/dev/null 2>&1 || true
  fi
}
trap 'teardown; rm -f "${TMP_ERR:-}"' EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# Every socket on the host bound to local port $1 (TCP listening, connected or in
# TIME_WAIT, and UDP: `lab up` and socioform's tests claim their ports of the same
# window by holding the UDP port of the number), one per line: empty when the port
# is free to publish.
if ! command -v ss >/dev/null; then
  echo "error: ss (Debian's iproute2) is needed to see that the router's port is free" >&2
  exit 1
fi
port_users() { ss -Htuanp "( sport = :$1 )" 2>/dev/null || true; }
# A port on the host's 127.0.0.1 for the router's published port, as `lab up` picks
# its ports (deploy/lab/src/port.rs): one of the 8192 just below the kernel's
# ephemeral range (just above it where there is no room below), with no socket on it
# now. The probes below connect to the port again and again, also while no router
# listens on it (before `up`, while the router is down); in the ephemeral range, one
# of those connections is in time handed the port itself as its source port and
# connects to itself, and its TIME_WAIT then holds the port against docker's bind
# for 60 s. Measured here: loops of up to 20000 connections to each of five closed
# ports of the range; three connected to themselves, at the 1457th, 3865th and
# 11813th, and `docker run -p` on each of those then failed, "listen tcp4
# 127.0.0.1:P: bind: address already in use" (Zenoh's connections, like those, are
# made without SO_REUSEADDR). One CI run had `up` fail so, it seems (its logs were
# not kept), for the three cases in a row that publish the port, the one after
# them, which does not, passing.
free_port() {
  local low=32768 high=60999 p first room=8192
  read -r low high 2>/dev/null </proc/sys/net/ipv4/ip_local_port_range || true
  if ((low >= 1024 + room)); then
    first=$((low - room))
  elif ((high <= 65535 - room)); then
    first=$((high + 1))
  else
    echo "error: the ephemeral range $low-$high leaves no 8192 ports outside it" >&2
    return 1
  fi
  for _ in $(seq 100); do
    p=$((first + (RANDOM * 32768 + RANDOM) % room))
    if [[ -z "$(port_users "$p")" ]]; then
      echo "$p"
      return 0
    fi
  done
  echo "error: no free port for the router outside the ephemeral range ($first-$((first + room - 1)))" >&2
  return 1
}
PORT="$(free_port)" || exit 1
# Before each `up`: the router's port is still free, or another is taken (said, with
# what holds it: a socket of the host's, or one a lab left, is no fault of the lab's
# next run, but it is worth knowing). A TIME_WAIT of a connection the last lab's
# router port accepted (its peer another port) does not count: it comes from a
# listener's socket, made with SO_REUSEADDR, and docker's bind passes over it
# (measured here: `docker run -p` on such a port started); one connected to itself
# does count.
ensure_port() {
  local users
  users="$(port_users "$PORT" | awk '!($2 == "TIME-WAIT" && $5 != $6)')"
  [[ -z "$users" ]] && return 0
  say "warning: the router's port 127.0.0.1:$PORT is held by:"
  sed 's/^/    /' <<<"$users" >&2
  PORT="$(free_port)" || exit 1
  export SOCIOFORM_ROUTER_PORT="$PORT"
  say "the router's port is now 127.0.0.1:$PORT"
}
# Why `up` failed: its first ERROR line for the summary, its last lines and the
# router port's sockets in the output (CI keeps only what is printed).
up_failed() {
  local log="$1" first
  first="$(grep -m1 -iE '^error|error:' "$log" || tail -1 "$log")"
  first="${first:0:300}"
  say "docker-compose up failed; the last lines of $log:"
  tail -15 "$log" | sed 's/^/    /' >&2
  say "sockets on the router's port 127.0.0.1:$PORT: $(port_users "$PORT" | tr '\n' ';')"
  echo "docker-compose up failed${first:+: $first} (see $log)"
}
export SOCIOFORM_ROUTER_PORT="$PORT" SOCIOFORM_TIME_SCALE="$TIME_SCALE"

say "building the image (deploy/build-image.sh)"
build_log="$(mktemp)"
build_args=()
[[ "${SOCIOFORM_NO_BUILD:-0}" == 1 ]] && build_args+=(--no-build)
if ! deploy/build-image.sh "${build_args[@]}" 2>&1 | tee "$build_log" >&2; then
  echo "error: the image did not build" >&2
  exit 1
fi
IMAGE_LINE="$(grep -o 'built .*' "$build_log" | tail -1)"
rm -f "$build_log"
for b in lab socioform-probe; do
  [[ -x "$BIN/$b" ]] || {
    echo "error: $BIN/$b is missing after the release build" >&2
    exit 1
  }
done
say "compose: ${COMPOSE[*]} ($("${COMPOSE[@]}" version --short 2>/dev/null || echo '?')), project $PROJECT, router on 127.0.0.1:$PORT, time scale $TIME_SCALE"

# Asks the lab over the router's published port (socioform-probe, see its --help).
probe() {
  "$BIN/socioform-probe" --mode client --connect "tcp/127.0.0.1:$PORT" \
    --no-multicast-scouting --namespace "${SOCIOFORM_NAMESPACE:-socioform}" "$@" 2>/dev/null
}
# The same, retried until it answers or DEADLINE (s) passes (the router may be coming back).
probe_until() {
  local end=$((SECONDS + $1))
  shift
  until probe "$@"; do
    ((SECONDS < end)) || return 1
    sleep 0.2
  done
}
# A service's container (the labels both compose tools set; `compose ps` is slow in v1).
cid() {
  docker ps -aq --filter "label=com.docker.compose.project=$PROJECT" \
    --filter "label=com.docker.compose.service=$1"
}
state() { docker inspect -f "$2" "$1" 2>/dev/null; }

# Waits (deadline in s) until the container has exited.
wait_exited() {
  local id="$1" end=$((SECONDS + $2))
  while [[ "$(state "$id" '{{.State.Status}}')" != exited ]]; do
    ((SECONDS < end)) || return 1
    sleep 0.5
  done
}

# Acceptance 2: one running container per robot agent.
one_container_per_agent() {
  local svc n
  for svc in agent-1 agent-2 agent-3 agent-4; do
    n="$(cid "$svc" | grep -c . || true)"
    if [[ "$n" != 1 || "$(state "$(cid "$svc")" '{{.State.Running}}')" != true ]]; then
      echo "$svc has $n containers (running: $(state "$(cid "$svc")" '{{.State.Running}}'))"
      return 1
    fi
  done
}

# Every container but one: id, start time and restart count (to see that none stopped).
others_snapshot() {
  local svc
  for svc in router virtual-center agent-1 agent-2 agent-3 agent-4 sim-world; do
    [[ "$svc" == "$1" ]] && continue
    state "$(cid "$svc")" "$svc {{.State.Running}} {{.State.StartedAt}} {{.RestartCount}}"
  done
}

# The faults: apply SERVICE / lift SERVICE. They set NOTE for the summary line.
NOTE=""
LAB_NET=""
apply_disconnect() {
  # shellcheck disable=SC2016 # a Go template, not a shell expression
  LAB_NET="$(state "$(cid "$1")" '{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{end}}')"
  LAB_NET="${LAB_NET%% *}"
  docker network disconnect "$LAB_NET" "$(cid "$1")" >/dev/null
}
lift_disconnect() { docker network connect "$LAB_NET" "$(cid "$1")" >/dev/null; }
# `docker pause` freezes the container's cgroup; the freeze can fail while a health
# check is being started in it ("unable to freeze"): try again, a few times.
apply_pause() {
  local id end=$((SECONDS + 3))
  id="$(cid "$1")"
  until docker pause "$id" >/dev/null 2>"$TMP_ERR"; do
    if ((SECONDS >= end)); then
      NOTE="docker pause: $(cat "$TMP_ERR")"
      return 1
    fi
    sleep 0.1
  done
}
lift_pause() { docker unpause "$(cid "$1")" >/dev/null; }
apply_kill() { docker kill "$(cid "$1")" >/dev/null; }
lift_kill() {
  local id
  id="$(cid "$1")"
  NOTE="restarts by docker while it was down: $(state "$id" '{{.RestartCount}}')"
  docker start "$id" >/dev/null
}
TMP_ERR="$(mktemp)"
LOSSY_PID=""
LOSSY_HOW=""
NETEM_PID=""
NETEM_LOG=""
# The same fault from user space where the kernel has no sch_netem: iptables queues
# every packet leaving eth0 (what a root netem qdisc on eth0 sees) to `lab netem`,
# which drops 30% and holds the rest 100 ms (deploy/lab/src/netem.rs). With
# --queue-bypass the packets pass untouched whenever lab netem is not running.
NFQUEUE_RULE=(OUTPUT -o eth0 -j NFQUEUE --queue-num 0 --queue-bypass)
apply_lossy-link() {
  LOSSY_PID="$(state "$(cid "$1")" '{{.State.Pid}}')"
  local err
  if err="$(nsenter -t "$LOSSY_PID" -n tc qdisc add dev eth0 root netem loss 30% delay 100ms 2>&1)"; then
    LOSSY_HOW=netem
    NOTE="tc netem loss 30% delay 100ms on eth0"
  elif [[ "$err" == *"qdisc kind is unknown"* ]]; then
    NETEM_LOG="$OUT_ROOT/lossy-link.netem.log"
    nsenter -t "$LOSSY_PID" -n "$BIN/lab" netem --queue 0 --loss 0.3 --delay-ms 100 --seed 4 \
      2>"$NETEM_LOG" &
    NETEM_PID=$!
    # Queue the packets only once lab netem has bound the queue (it says so first).
    local end=$((SECONDS + 10))
    until grep -q 'lab netem: queue' "$NETEM_LOG" 2>/dev/null; do
      if ! kill -0 "$NETEM_PID" 2>/dev/null || ((SECONDS >= end)); then
        NOTE="lab netem did not start: $(tail -3 "$NETEM_LOG" 2>/dev/null)"
        return 1
      fi
      sleep 0.05
    done
    if ! err="$(nsenter -t "$LOSSY_PID" -n iptables -I "${NFQUEUE_RULE[@]}" 2>&1)"; then
      NOTE="iptables -I ${NFQUEUE_RULE[*]}: $err"
      kill -TERM "$NETEM_PID" 2>/dev/null || true
      return 1
    fi
    LOSSY_HOW=nfqueue
    NOTE="the kernel lacks sch_netem: loss 30% delay 100ms on eth0 by iptables NFQUEUE and lab netem"
  else
    echo "tc netem: $err" >&2
    return 1
  fi
}
lift_lossy-link() {
  if [[ "$LOSSY_HOW" == netem ]]; then
    nsenter -t "$LOSSY_PID" -n tc qdisc del dev eth0 root
  else
    local rc=0 err
    err="$(nsenter -t "$LOSSY_PID" -n iptables -D "${NFQUEUE_RULE[@]}" 2>&1)" || rc=$?
    kill -TERM "$NETEM_PID" 2>/dev/null || true
    wait "$NETEM_PID" 2>/dev/null || true
    NOTE="$NOTE ($(grep -o '[0-9]* packets seen, [0-9]* dropped, [0-9]* passed' "$NETEM_LOG" || echo 'no counts'))"
    if ((rc != 0)); then
      NOTE="$NOTE; iptables -D: $err"
      return 1
    fi
  fi
}
apply_router() { docker stop --time 5 "$(cid router)" >/dev/null; }
lift_router() { docker start "$(cid router)" >/dev/null; }

# After a failed case, what its outputs hold that says why (CI keeps only what is
# printed, not the outputs): lab check's lines, then the lab's warnings and errors
# and its last lines.
show_failure() {
  local out="$1" f
  for f in check.txt second-agent-3.log agent-3.log agent-1.log; do
    [[ -s "$out/$f" ]] || continue
    say "$out/$f (last lines):"
    tail -12 "$out/$f" | cut -c1-300 | sed 's/^/    /' >&2
  done
  if [[ -s "$out/compose.log" ]]; then
    say "$out/compose.log: its warnings and errors (the first 20), then its last lines:"
    grep -m20 -E ' (WARN|ERROR) |panicked' "$out/compose.log" | cut -c1-300 | sed 's/^/    /' >&2 || true
    tail -15 "$out/compose.log" | cut -c1-300 | sed 's/^/    /' >&2
  fi
}

PASSED=0
FAILED=0
SUMMARY=()
BASELINE=""

# record NAME LINE WHY OUT: one summary line, PASS when WHY is empty; a failure
# names OUT, the case's outputs, and shows what they say of why.
record() {
  if [[ -z "$3" ]]; then
    PASSED=$((PASSED + 1))
    SUMMARY+=("PASS  $(printf '%-11s' "$1") $2")
    say "${SUMMARY[-1]}"
  else
    FAILED=$((FAILED + 1))
    SUMMARY+=("FAIL  $(printf '%-11s' "$1") $2 — $3 (outputs: $4)")
    say "${SUMMARY[-1]}"
    show_failure "$4"
  fi
}

# The lab's logs into OUT/compose.log, then the lab torn down.
end_lab() {
  compose logs --no-color >"$1/compose.log" 2>&1 || true
  teardown
}

# run_case NAME [FAULT SERVICE FAULTY EXPECT]
run_case() {
  local name="$1" fault="${2:-}" svc="${3:-}" faulty="${4:-}" expect="${5:-}"
  local out="$OUT_ROOT/$name" why="" figures="" line t_up t_moving moved t0 t0b t1 w0 w1 sim rc before after
  rm -rf "$out"
  mkdir -p "$out"
  NOTE=""
  say "case $name: up"
  # Watch for the robots' first steps from before `up`: the probe retries until the
  # router answers, hears the poses of the gathering lab, and returns at the first step.
  ensure_port
  (probe_until 240 moving --timeout 240 >"$out/moving.txt" && now >"$out/moving.wall") 2>/dev/null &
  local watcher=$!
  t_up="$(now)"
  if ! SOCIOFORM_OUT="$out" compose up -d >"$out/compose-up.log" 2>&1; then
    why="$(up_failed "$out/compose-up.log")"
    # The watcher and the probe it is running (which would try the port for 240 s):
    # stopped first, so that it starts no other probe in between.
    kill -STOP "$watcher" 2>/dev/null || true
    pkill -TERM -P "$watcher" 2>/dev/null || true
    kill -TERM "$watcher" 2>/dev/null || true
    kill -CONT "$watcher" 2>/dev/null || true
    wait "$watcher" 2>/dev/null || true
  elif ! wait "$watcher"; then
    why="the robots never moved"
  else
    t_moving="$(cat "$out/moving.wall")"
    moved="$(cat "$out/moving.txt")"
    if [[ -n "$fault" ]]; then
      # Every container but the faulty one, to see afterwards that none stopped.
      before="$(others_snapshot "$svc")"
      if ! t0="$(probe clock --running --at-least "$FAULT_AT" --timeout 120)"; then
        why="no running clock at t = $FAULT_AT s"
      elif w0="$(now)" && ! "apply_$fault" "$svc"; then
        why="the fault could not be applied: $NOTE"
      else
        # When the fault had surely taken hold: the clock read after applying it, or
        # (the router being down) the wall time the command took, in simulated time.
        w1="$(now)"
        t0b="$(probe clock --running --timeout 2 ||
          awk -v t="$t0" -v a="$w0" -v b="$w1" -v k="$TIME_SCALE" 'BEGIN { printf "%.3f", t + (b - a) * k }')"
        say "case $name: $fault on $svc at t = $t0 s (applied by $t0b s); lifting in ${FAULT_WALL_S} s"
        sleep "$FAULT_WALL_S" # the fault's length, not a wait for anything
        if ! "lift_$fault" "$svc"; then
          why="lifting the fault failed: $NOTE"
        elif ! t1="$(probe_until 60 clock --running --timeout 5)"; then
          why="the clock did not run again within 60 s of lifting the fault"
        else
          after="$(others_snapshot "$svc")"
          if [[ "$after" != "$before" ]]; then
            why="another container stopped or restarted: before [$before] after [$after]"
          elif [[ "$svc" != router ]]; then
            NOTE="${NOTE:+$NOTE; }the 6 other containers kept running"
          fi
        fi
      fi
    fi
    # Acceptance 2: one container per agent, shown by `compose ps` during the run.
    compose ps >"$out/compose-ps.txt" 2>&1 || true
    if [[ -z "$why" ]] && ! why="$(one_container_per_agent)"; then
      :
    fi
  fi
  sim="$(cid sim-world || true)"
  if [[ -z "$why" ]]; then
    if ! wait_exited "$sim" "$RUN_DEADLINE_S"; then
      why="sim-world did not end the run within ${RUN_DEADLINE_S} s"
    elif rc="$(state "$sim" '{{.State.ExitCode}}')" && [[ "$rc" != 0 ]]; then
      why="sim-world exited with $rc"
    fi
  fi
  end_lab "$out"
  if [[ -z "$why" ]]; then
    local check=("$BIN/lab" check --out "$out")
    [[ -n "$BASELINE" && "$BASELINE" != "$out" ]] && check+=(--baseline "$BASELINE")
    if [[ -n "$fault" ]]; then
      # The fault took hold between the readings t0 and t0b: that much more slack,
      # plus half a second for the clock's reading.
      check+=(--faulty "$faulty" --fault-start "$t0" --fault-end "$t1" --expect "$expect"
        --allowance "$(awk -v a="$t0" -v b="$t0b" 'BEGIN { printf "%.3f", b - a + 0.5 }')")
    fi
    "${check[@]}" >"$out/check.txt" 2>&1 && rc=0 || rc=$?
    figures="$(head -1 "$out/check.txt")"
    if ((rc != 0)); then
      why="$(grep -E '^(FAIL|error)' "$out/check.txt" | tr '\n' ' ')"
      [[ -n "$why" ]] || why="lab check exited with $rc"
    fi
  fi
  line="up→moving $(elapsed "$t_up" "${t_moving:-$t_up}") s (first step heard at t = ${moved:-?})"
  [[ -n "$fault" && -n "${t0:-}" ]] && line="$line; fault t = ${t0}–${t1:-?} s (applied by ${t0b:-?} s)"
  [[ -n "$figures" ]] && line="$line; $figures"
  [[ -n "$NOTE" ]] && line="$line; $NOTE"
  record "$name" "$line" "$why" "$out"
  [[ "$name" == paper && -z "$why" ]] && BASELINE="$out"
  return 0
}

# One robot, one agent, through the router: agent-3's container up (with its router),
# then `docker-compose run` of a second agent-3 (stdin from /dev/null: compose's `run`
# attaches it, and under `timeout` a terminal's would stop it). The router answers the
# second one's question for every client, so it must exit 1 after its --host-wait
# (3 s) plus its start, naming the token, having put nothing, and the first container
# must still run, not restarted.
second_agent_case() {
  local out="$OUT_ROOT/second-agent" why="" first="" rc="" took="" t0 ns="${SOCIOFORM_NAMESPACE:-socioform}"
  rm -rf "$out"
  mkdir -p "$out"
  say "case second-agent: router and agent-3 up, then a second agent-3"
  ensure_port
  if ! SOCIOFORM_OUT="$out" compose up -d agent-3 >"$out/compose-up.log" 2>&1; then
    why="$(up_failed "$out/compose-up.log")"
  elif ! probe_until 60 alive agent/3 --timeout 5 >/dev/null; then
    why="agent-3's token never appeared"
  else
    first="$(cid agent-3)"
    t0="$(now)"
    rc=0
    SOCIOFORM_OUT="$out" timeout 60 "${COMPOSE[@]}" -p "$PROJECT" "${FILES[@]}" \
      run --rm -T --no-deps agent-3 </dev/null >"$out/second-agent-3.log" 2>&1 || rc=$?
    took="$(elapsed "$t0" "$(now)")"
    docker logs "$first" >"$out/agent-3.log" 2>&1 || true
    if [[ "$rc" != 1 ]]; then
      why="the second agent-3 exited with $rc (124: still running after 60 s)"
    elif ! grep -qF "error: robot 3 already hosted by another live agent (token $ns/alive/agent/3)" \
      "$out/second-agent-3.log"; then
      why="the second agent-3 did not say why it refused: $(tail -2 "$out/second-agent-3.log" | tr '\n' ' ')"
    elif ! awk -v t="$took" 'BEGIN { exit !(t >= 3) }'; then
      why="the second agent-3 refused after $took s, before its --host-wait (3 s) for the first to go"
    elif grep -qF "another process puts on robot 3's command key" "$out/agent-3.log"; then
      why="the first agent-3 heard another process's command: the refused one put one"
    elif [[ "$(state "$first" '{{.State.Running}} {{.RestartCount}}')" != "true 0" ]]; then
      why="the first agent-3 stopped or restarted: $(state "$first" '{{.State.Status}} {{.RestartCount}}')"
    elif ! probe alive agent/3 --timeout 5 >/dev/null; then
      why="agent-3's token is gone after the second one refused"
    fi
  fi
  end_lab "$out"
  local kept=""
  [[ -z "$why" ]] && kept=", the first kept running"
  record second-agent "a second agent-3 beside the running one: exit code ${rc:-?} after ${took:-?} s$kept" \
    "$why" "$out"
}

# An agent's container waiting for a router that is not there (`--no-deps`), stopped:
# SIGTERM must end it at once with exit code 0 (it is the container's first process,
# which the kernel hands only the signals it has a handler for).
stop_waiting_case() {
  local out="$OUT_ROOT/stop-waiting" why="" id t0 t1 took="" rc="" end
  rm -rf "$out"
  mkdir -p "$out"
  say "case stop-waiting: agent-1 up without its router"
  if ! SOCIOFORM_OUT="$out" compose up -d --no-deps agent-1 >"$out/compose-up.log" 2>&1; then
    why="$(up_failed "$out/compose-up.log")"
  else
    id="$(cid agent-1)"
    end=$((SECONDS + 60))
    until docker logs "$id" 2>&1 | grep -q "opening the Zenoh session"; do
      if ((SECONDS >= end)); then
        why="agent-1 never said it was opening its session"
        break
      fi
      sleep 0.2
    done
    if [[ -z "$why" ]]; then
      t0="$(now)"
      compose stop --timeout 10 agent-1 >"$out/compose-stop.log" 2>&1 || true
      t1="$(now)"
      took="$(elapsed "$t0" "$t1")"
      rc="$(state "$id" '{{.State.ExitCode}}')"
      docker logs "$id" >"$out/agent-1.log" 2>&1 || true
      if [[ "$rc" != 0 ]]; then
        why="agent-1 exited with $rc"
      elif ! awk -v t="$took" 'BEGIN { exit !(t < 5) }'; then
        why="docker-compose stop took $took s"
      elif ! grep -q "before the Zenoh session opened" "$out/agent-1.log"; then
        why="agent-1 did not say it stopped before its session opened"
      fi
    fi
  fi
  end_lab "$out"
  record stop-waiting "docker-compose stop of an agent waiting for its router: ${took:-?} s, exit code ${rc:-?}" \
    "$why" "$out"
}

mkdir -p "$OUT_ROOT"
for c in $CASES; do
  case "$c" in
    paper) run_case paper ;;
    disconnect) run_case disconnect disconnect agent-1 1 stop ;;
    pause) run_case pause pause agent-2 2 stop ;;
    kill) run_case kill kill agent-3 3 stop ;;
    lossy-link) run_case lossy-link lossy-link agent-4 4 degrade ;;
    router) run_case router router router all stop ;;
    second-agent) second_agent_case ;;
    stop-waiting) stop_waiting_case ;;
    *)
      echo "error: unknown case $c" >&2
      exit 2
      ;;
  esac
done

echo
echo "image: $IMAGE_LINE"
printf '%s\n' "${SUMMARY[@]}"
echo "$PASSED passed, $FAILED failed"
((FAILED == 0))
