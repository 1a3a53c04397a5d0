#!/usr/bin/env bash
# Renders every README image into docs/images/ from the scene files in scenes/.
# Usage: docs/make-images.sh   (from the repository root; builds the release binary first)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/vkdvr
mkdir -p docs/images
"$bin" demo -o docs/images/demo.png
for scene in scenes/modes/*.toml scenes/data/*.toml; do
    [ -e "$scene" ] || continue
    name=$(basename "$scene" .toml)
    "$bin" render "$scene" -o "docs/images/$name.png" > /dev/null
    echo "docs/images/$name.png"
done
