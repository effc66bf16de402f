#!/usr/bin/env bash
# The no-allocator build of oism-core: `cargo build -p oism-core --no-default-features --release`
# must build, and its rlib must reference no allocator symbol (`nm`). LTO is switched off for
# this one build so that the rlib holds machine code nm can read (with the workspace's thin LTO
# it holds only LLVM bitcode). The rlib must also define the embedded step (so the check reads
# real code, not an empty crate), and the same check must find the allocator in the `alloc`
# build (so a broken nm or pattern cannot pass silently).
set -euo pipefail
cd "$(dirname "$0")/.."

PATTERN='__rust_alloc|__rust_dealloc|__rust_realloc|__rg_alloc|alloc::alloc'

build_rlib() {
    # Prints the rlib of oism-core built with the given extra cargo arguments.
    CARGO_PROFILE_RELEASE_LTO=false cargo build -p oism-core --release --no-default-features "$@" \
        --message-format=json-render-diagnostics \
        | grep '"reason":"compiler-artifact"' | grep '"name":"oism_core"' \
        | grep -o '"filenames":\[[^]]*\]' | grep -o '[^"]*\.rlib' | head -n 1
}

rlib="$(build_rlib)"
if [ -z "$rlib" ] || [ ! -f "$rlib" ]; then
    echo "check-no-alloc: no rlib from the --no-default-features build" >&2
    exit 1
fi
symbols="$(nm -C "$rlib" 2>/dev/null || true)"
if ! grep -q 'oism_core::embedded::step_f32' <<<"$symbols"; then
    echo "check-no-alloc: $rlib does not define oism_core::embedded::step_f32 (nm read nothing?)" >&2
    exit 1
fi
if grep -E "$PATTERN" <<<"$symbols"; then
    echo "check-no-alloc: the no-alloc rlib $rlib references the allocator (above)" >&2
    exit 1
fi
echo "check-no-alloc: $rlib defines the embedded step and references no allocator"

# The control: the alloc build does reference it, so the pattern and nm work.
rlib_alloc="$(build_rlib --features alloc)"
symbols_alloc="$(nm -C "$rlib_alloc" 2>/dev/null || true)"
if ! grep -qE "$PATTERN" <<<"$symbols_alloc"; then
    echo "check-no-alloc: the alloc build's rlib shows no allocator reference: the check is blind" >&2
    exit 1
fi
echo "check-no-alloc: control ok (the alloc build references the allocator)"
