#!/usr/bin/env bash
# Renders the pages a run, a sweep and the paper's figure produce in headless Chromium and
# saves screenshots to look at: out/pages/*.png. Needs Debian's chromium (and, for the graph
# pictures, graphviz): apt-get install chromium graphviz.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v chromium >/dev/null || { echo "chromium is not installed (apt-get install chromium)"; exit 2; }
cargo build --release --workspace
o=target/release/orchestrator
out=out/pages
rm -rf "$out" && mkdir -p "$out"
$o simulate theorem1-schedule --out "$out/simulate" --quiet
$o simulate theorem2-erasure --out "$out/erasure" --quiet
$o run quickstart --out "$out/run" --quiet
$o sweep theorem2-worst-case --vary channel.p=0.1,0.2,0.3,0.35,0.4,0.5,0.7 --seeds 3000 --out "$out/sweep" --quiet
$o sweep theorem2-erasure --vary 'adversary[0].strategy=silent,bias,stealthy,opportunist,freshest' --seeds 100 --out "$out/strategies" --quiet
$o figure pbar --rho 2 --f 3 --out "$out/pbar" >/dev/null
$o figure pbar --rho 1.2 --f 1 --m 3,4,5 --sweep "$out/sweep/sweep.csv" --out "$out/pbar-network" >/dev/null
for page in simulate erasure run sweep strategies pbar pbar-network; do
  chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$(mktemp -d)" --window-size=1280,2400 \
    --screenshot="$out/$page.png" "file://$PWD/$out/$page/index.html" 2>/dev/null
  size=$(stat -c %s "$out/$page.png")
  if [ "$size" -lt 20000 ]; then echo "FAIL $page: screenshot of $size bytes"; exit 1; fi
  echo "ok $page: $out/$page.png ($size bytes)"
done
