#!/usr/bin/env bash
# Reads a recording with the reference MCAP reader (the Python `mcap` package from
# PyPI, installed into its own venv on first use) and prints its channels and
# message counts as one JSON object. Works on finished recordings (through the
# summary) and on recordings cut short by a crash (a linear scan of the data).
#
#   scripts/check-mcap.sh out/paper/recording.mcap
set -euo pipefail
file=${1:?usage: scripts/check-mcap.sh FILE.mcap}
venv=${SOCIOFORM_MCAP_VENV:-$HOME/.cache/socioform/mcap-venv}
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import mcap' 2>/dev/null; then
  echo "installing the Python mcap reader into $venv (from PyPI)" >&2
  if ! python3 -m venv "$venv" >/dev/null 2>&1; then
    echo "error: python3 -m venv failed; install python3-venv (apt-get install python3-venv)" >&2
    exit 1
  fi
  "$venv/bin/pip" install --quiet "mcap>=1.2,<2" >&2
fi
exec "$venv/bin/python" - "$file" <<'PY'
import json, sys
from collections import Counter
from mcap.reader import NonSeekingReader, make_reader

path = sys.argv[1]
counts, schemas, first, last = Counter(), {}, None, None
finished = True
order = {}
with open(path, "rb") as f:
    try:
        reader = make_reader(f)
        summary = reader.get_summary()
    except Exception:
        summary = None
    if summary is None:
        finished = False
        f.seek(0)
        reader = NonSeekingReader(f, validate_crcs=True)
        # In file order: log-time order would hold messages back until the end,
        # which a cut file never reaches.
        order = {"log_time_order": False}
    try:
        for schema, channel, message in reader.iter_messages(**order):
            counts[channel.topic] += 1
            schemas[channel.topic] = (schema.name if schema else "", schema.encoding if schema else "", channel.message_encoding)
            first = message.log_time if first is None else min(first, message.log_time)
            last = message.log_time if last is None else max(last, message.log_time)
    except Exception as e:  # a cut file ends inside a record
        finished = False
        print(f"stopped at: {type(e).__name__}: {e}", file=sys.stderr)
groups = Counter()
for topic, n in counts.items():
    groups[schemas[topic][0]] += n
print(json.dumps({
    "file": path,
    "finished": finished,
    "channels": len(counts),
    "messages": sum(counts.values()),
    "first_s": None if first is None else first / 1e9,
    "last_s": None if last is None else last / 1e9,
    "messages_by_schema": dict(sorted(groups.items())),
    "encodings": sorted({f"{s[1]}/{s[2]}" for s in schemas.values()}),
}, indent=1))
PY
