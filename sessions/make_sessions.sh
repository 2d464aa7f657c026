#!/bin/sh
# Regenerates the example sessions that ship in sessions/ (byte-identical on any run).
# Run from anywhere; HGCLI overrides the hgcli executable (default: the repo's venv).
set -eu
cd "$(dirname "$0")/.."
HGCLI=${HGCLI:-.venv/bin/hgcli}
"$HGCLI" simulate sessions/kr5_push_a1 --scenario push-a1 --duration-s 20 --seed-rng 1 --force
"$HGCLI" simulate sessions/kr5_tool_drag --scenario drag-tool --duration-s 20 --seed-rng 2 --force
