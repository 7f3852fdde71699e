#!/usr/bin/env bash
# The 10-seed evaluation of scenarios/navigate.toml (issue #11): one in-process run per
# seeded room, then a Markdown table of the navigation sections of the summaries.
#
#   tools/navigate_sweep.sh [WALKVISION] [OUT] [FIRST_SEED] [LAST_SEED]
#
# WALKVISION defaults to target/release/walkvision; OUT to out/navigate; seeds 1..10.
# Each run writes OUT/seed-N/{summary.json,navigate.svg,room.toml,navigate.mcap}.
set -euo pipefail
bin=${1:-target/release/walkvision}
out=${2:-out/navigate}
first=${3:-1}
last=${4:-10}
for s in $(seq "$first" "$last"); do
  "$bin" run scenarios/navigate.toml --seed "$s" --out "$out/seed-$s" --quiet > "$out.seed-$s.log" 2>&1 \
    || echo "seed $s: run failed (see $out.seed-$s.log)" >&2
done
echo "| seed | reached | distance to goal (m) | closest obstacle (m) | contacts | plans | replans | plan ms (median / max) | range maps | path deviation max (m) | body radius (m) |"
echo "|---:|:---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
for s in $(seq "$first" "$last"); do
  f="$out/seed-$s/summary.json"
  if [ ! -f "$f" ]; then echo "| $s | run failed | | | | | | | | | |"; continue; fi
  jq -r --arg s "$s" '.navigation as $n | "| \($s) | \(if $n.success then "yes" else "no" end) | \($n.distance_to_goal_m // "-" | if type == "number" then (. * 1000 | round / 1000) else . end) | \($n.min_distance_to_obstacles_m // "-" | if type == "number" then (. * 1000 | round / 1000) else . end) | \($n.contacts) | \($n.plans) | \($n.replans) | \($n.plan_ms.median // 0 | . * 10 | round / 10) / \($n.plan_ms.max // 0 | . * 10 | round / 10) | \($n.range_maps_inserted) | \($n.path_deviation_m.max // 0 | . * 1000 | round / 1000) | \($n.body_radius_m // 0 | . * 1000 | round / 1000) |"' "$f"
done
