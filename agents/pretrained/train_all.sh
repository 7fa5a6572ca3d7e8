#!/usr/bin/env bash
# Reproduce every shipped pretrained agent with its manifest's one command (training + evaluation + manifest).
# On a shared 2-core machine prefix each with `taskset -c 1 nice -n 10`.
set -euo pipefail
cd "$(dirname "$0")/../.."
for name in $(python -m agents.pretrained --list); do
    python -m agents.pretrained --retrain "$name"
done
