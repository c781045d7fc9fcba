#!/bin/sh
# Drive one lightloop bench test case from a POSIX shell with curl and jq (no Python).
#
#   examples/shell/run_scenario.sh BASE_URL TESTCASE [STEP_SECONDS]
#   e.g. lightloop serve toy:4x3 --port 5000 &   examples/shell/run_scenario.sh http://127.0.0.1:5000 toy 600
#
# The controller is a room-level daylight dimmer: every fixture channel gets one level L,
# updated after each reading by L <- clip(L + 0.5 (Ybar_sp - Ybar) / Ybar_sp, 0, 1), where
# Ybar is the mean of all sensor readings (S*_y) and Ybar_sp the mean of their setpoints
# (GET /measurements gives each reading's "Setpoint"). It follows BOPTEST's client loop:
# select, initialize, set the step, advance until the payload is empty, read the KPIs,
# stop. Set LIGHTLOOP_TOKEN for a server started with --token-file. The last line printed
# is the KPI payload as JSON.
set -eu

BASE=${1:?usage: run_scenario.sh BASE_URL TESTCASE [STEP_SECONDS]}
CASE=${2:?usage: run_scenario.sh BASE_URL TESTCASE [STEP_SECONDS]}
STEP=${3:-}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT INT TERM
: > "$TMP/curlrc"   # curl options from a file: the token header, if any, without word splitting
if [ -n "${LIGHTLOOP_TOKEN:-}" ]; then
  printf 'header = "Authorization: Bearer %s"\n' "$LIGHTLOOP_TOKEN" > "$TMP/curlrc"
fi

# call METHOD ROUTE [JSON_BODY]: the answer's body on stdout; stop on anything but HTTP 200
call() {
  if [ $# -ge 3 ]; then
    code=$(curl -sS -K "$TMP/curlrc" -o "$TMP/out" -w '%{http_code}' -X "$1" \
           -H 'Content-Type: application/json' --data-binary "$3" "$BASE$2")
  else
    code=$(curl -sS -K "$TMP/curlrc" -o "$TMP/out" -w '%{http_code}' -X "$1" "$BASE$2")
  fi
  if [ "$code" != 200 ]; then
    echo "run_scenario.sh: $1 $2 answered HTTP $code: $(jq -r '.message? // .' "$TMP/out" 2>/dev/null || cat "$TMP/out")" >&2
    exit 1
  fi
  cat "$TMP/out"
}

ID=$(call POST "/testcases/$CASE/select" | jq -r .testid)
echo "test run $ID of $CASE" >&2
call GET "/measurements/$ID" | jq '.payload' > "$TMP/meas"
call GET "/inputs/$ID" | jq '[.payload | keys[] | select(endswith("_u"))]' > "$TMP/unames"
SP=$(jq '[to_entries[] | select(.key | endswith("_y")) | select(.key != "P_el_y") | .value.Setpoint] | add / length' "$TMP/meas")
call PUT "/initialize/$ID" '{"start_time": 0, "warmup_period": 0}' | jq '.payload' > "$TMP/y"
if [ -n "$STEP" ]; then call PUT "/step/$ID" "{\"step\": $STEP}" > /dev/null; fi
LEVEL=0.5
N=0
while [ "$(jq 'length' "$TMP/y")" -gt 0 ]; do
  # the room's mean reading, the new level, and the advance body setting every channel to it
  LEVEL=$(jq --argjson sp "$SP" --argjson l "$LEVEL" \
    '[to_entries[] | select(.key | test("_[rgb]_y$")) | .value] | (add / length) as $y
     | ($l + 0.5 * ($sp - $y) / $sp) | if . < 0 then 0 elif . > 1 then 1 else . end' "$TMP/y")
  BODY=$(jq -c --argjson l "$LEVEL" \
    'map({key: ., value: $l}) + map({key: (sub("_u$"; "_activate")), value: 1}) | from_entries' "$TMP/unames")
  call POST "/advance/$ID" "$BODY" | jq '.payload' > "$TMP/y"
  N=$((N + 1))
done
echo "$N advance calls (the last one answered the end of the period); last level $LEVEL" >&2
KPI=$(call GET "/kpi/$ID" | jq -c '.payload')
call PUT "/stop/$ID" > /dev/null
echo "$KPI"
