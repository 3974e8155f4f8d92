#!/usr/bin/env bash
# Screenshots a suite report (index.html) in headless Chromium, to look at
# the page as a user would: charts, tables, legends, labels.
#
#   docs/report_screenshot.sh out/unknown/report/index.html shot.png [height_px]
#
# Needs Debian's chromium (apt-get install chromium). The page is
# self-contained, so no network is used.
set -euo pipefail
html=$(realpath "$1")
png=${2:-report.png}
height=${3:-8000}
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$profile" --hide-scrollbars --window-size=1280,"$height" \
  --screenshot="$png" "file://$html" 2>/dev/null
echo "wrote $png"
