# Sourced by the bench scripts that take scenes as arguments (techniques.sh, threads.sh): sets
# `repo`, `scenes` (the arguments, or the peer scenes and the demo), builds the release binary
# (`vkdvr`) and makes a scratch directory `work`, removed on exit.
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=("$repo"/scenes/bench/peer-*.toml "$repo/scenes/demo.toml")
cargo build --release --manifest-path "$repo/Cargo.toml" >&2
vkdvr="$repo/target/release/vkdvr"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
