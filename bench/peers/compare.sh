#!/usr/bin/env bash
# Side-by-side benchmark of socioform against JuPedSim on "the hall" scenario.
#
#   bench/peers/compare.sh
#
# Environment:
#   SIM_WORLD_BIN         prebuilt sim-world binary; when unset the socioform side
#                         runs `cargo run --release -p sim-world -- bench ...`
#   AGENTS                comma-separated sizes (default 25,100,1000)
#   STEPS                 iterations per run (default 400)
#   SEED                  seed of the JuPedSim side's agent placement (default 1)
#   ROUNDS                socioform rounds (default 1); the JuPedSim side runs
#                         ROUNDS+1 times, interleaved J S J S ... J, so machine
#                         noise affects both sides alike; each side's figure is
#                         the median over its rounds
#   COMPARE_OUT           directory to keep the raw JSON lines in (default: a
#                         temporary directory, removed at exit)
#   SOCIOFORM_PEERS_VENV  venv of the JuPedSim side (see setup.sh)
#
# Output (stdout): one JSON line per size
#   {"agents": N, "socioform_agent_steps_per_s": A,
#    "jupedsim_agent_steps_per_s": B, "ratio": A/B}
# followed by a human-readable table. Progress goes to stderr.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VENV="${SOCIOFORM_PEERS_VENV:-$HOME/.cache/socioform/peers-venv}"
AGENTS="${AGENTS:-25,100,1000}"
STEPS="${STEPS:-400}"
SEED="${SEED:-1}"
ROUNDS="${ROUNDS:-1}"

if ! [[ "$ROUNDS" =~ ^[1-9][0-9]*$ ]]; then
    echo "compare.sh: ROUNDS must be a positive integer, got '$ROUNDS'" >&2
    exit 2
fi

if [[ -n "${COMPARE_OUT:-}" ]]; then
    OUT="$COMPARE_OUT"
    mkdir -p "$OUT"
else
    OUT="$(mktemp -d)"
    trap 'rm -rf "$OUT"' EXIT
fi

"$HERE/setup.sh"

run_jupedsim() {
    local round="$1"
    echo "compare.sh: JuPedSim round $round (agents $AGENTS, $STEPS steps)" >&2
    "$VENV/bin/python" "$HERE/jupedsim_hall.py" \
        --agents "$AGENTS" --steps "$STEPS" --seed "$SEED" \
        >"$OUT/jupedsim.$round.jsonl"
}

run_socioform() {
    local round="$1"
    echo "compare.sh: socioform round $round (agents $AGENTS, $STEPS steps)" >&2
    if [[ -n "${SIM_WORLD_BIN:-}" ]]; then
        "$SIM_WORLD_BIN" bench --agents "$AGENTS" --steps "$STEPS" \
            >"$OUT/socioform.$round.jsonl"
    else
        (cd "$ROOT" && cargo run --release -p sim-world -- \
            bench --agents "$AGENTS" --steps "$STEPS") \
            >"$OUT/socioform.$round.jsonl"
    fi
}

for ((r = 1; r <= ROUNDS; r++)); do
    run_jupedsim "$r"
    run_socioform "$r"
done
run_jupedsim "$((ROUNDS + 1))"

python3 - "$OUT" "$AGENTS" <<'PY'
import glob
import json
import os
import statistics
import sys

out_dir, agents_arg = sys.argv[1], sys.argv[2]
sizes = [int(s) for s in agents_arg.split(",") if s.strip()]


def read_side(prefix):
    """{N: [agent_steps_per_s per round]} from every round file of one side."""
    per_size = {}
    files = sorted(glob.glob(os.path.join(out_dir, prefix + ".*.jsonl")))
    if not files:
        sys.exit(f"compare.sh: no output from the {prefix} side")
    for path in files:
        with open(path) as f:
            for raw in f:
                raw = raw.strip()
                if not raw.startswith("{"):
                    continue  # tolerate non-JSON chatter on stdout
                try:
                    rec = json.loads(raw)
                except json.JSONDecodeError:
                    continue
                if "agents" not in rec or "agent_steps_per_s" not in rec:
                    continue
                per_size.setdefault(int(rec["agents"]), []).append(
                    float(rec["agent_steps_per_s"])
                )
    return per_size


socio = read_side("socioform")
jps = read_side("jupedsim")

rows = []
missing = []
for n in sizes:
    if n not in socio or n not in jps:
        missing.append(n)
        continue
    a = statistics.median(socio[n])
    b = statistics.median(jps[n])
    row = {
        "agents": n,
        "socioform_agent_steps_per_s": a,
        "jupedsim_agent_steps_per_s": b,
        "ratio": a / b if b > 0 else float("inf"),
    }
    rows.append(row)
    print(json.dumps(row), flush=True)

print()
print("the hall: 40 m x 20 m, one round obstacle, dt 0.05 s, one thread")
print(f"{'agents':>8}  {'socioform agent-steps/s':>24}  {'JuPedSim agent-steps/s':>23}  {'ratio':>8}")
for row in rows:
    print(
        f"{row['agents']:>8}  {row['socioform_agent_steps_per_s']:>24,.0f}"
        f"  {row['jupedsim_agent_steps_per_s']:>23,.0f}  {row['ratio']:>7.2f}x"
    )
print(
    f"(median over {len(next(iter(socio.values())))} socioform and "
    f"{len(next(iter(jps.values())))} JuPedSim rounds; ratio > 1: socioform faster)"
)

if missing:
    sys.exit(f"compare.sh: no result for agents={missing} from one of the sides")
PY
