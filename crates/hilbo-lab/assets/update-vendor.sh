#!/usr/bin/env bash
# Refresh the vendored uPlot files from the npm registry at the version pinned
# in package.json / package-lock.json. The build never runs this: the files in
# vendor/ are committed and compiled into the binary with include_str!.
set -euo pipefail
cd "$(dirname "$0")"
npm ci --no-audit --no-fund --ignore-scripts
cp node_modules/uplot/dist/uPlot.iife.min.js vendor/uPlot.iife.min.js
cp node_modules/uplot/dist/uPlot.min.css vendor/uPlot.min.css
cp node_modules/uplot/LICENSE vendor/uPlot.LICENSE
node -e 'console.log("uPlot " + require("./node_modules/uplot/package.json").version + " vendored")'
rm -rf node_modules
