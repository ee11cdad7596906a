#!/usr/bin/env bash
# Runs test files at lavapipe's emulated subgroup widths: LP_NATIVE_VECTOR_WIDTH
# (bits; 32 bits a lane) of 128, 512, 1024 and 2048 bits are 4, 16, 32 and
# 64 lanes. Each width gets a shader cache of its own. At 4 lanes the
# subgroup family is refused (fewer than 8 lanes), so only the plain family
# runs there; at the others REQUIRE_SUBGROUPS=1 makes the subgroup family
# run or fail. Compiling is slow at wide vectors (minutes a test file).
# A test file may be given as FILE:FILTER[,FILTER...] to run only the tests
# whose names contain a filter.
#
#   bash tools/emulated_widths.sh [REPORT] [WIDTHS] [TEST_FILES]
#   (defaults: emulated_widths.txt, "128 512 1024 2048", "ops_conv_routes")
#
# One line per (width, test file): lanes, pass or FAIL, seconds; the test
# output goes to REPORT.WIDTH.TEST.log beside the report. Exits 1 when any
# run failed (after running them all).
set -uo pipefail
cd "$(dirname "$0")/.."
REPORT="${1:-emulated_widths.txt}"
WIDTHS="${2:-128 512 1024 2048}"
TESTS="${3:-ops_conv_routes}"
CARGO="${CARGO:-cargo}"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
: > "$REPORT"
failed=0
for spec in $TESTS; do
    t="${spec%%:*}"
    "$CARGO" test --release --locked --test "$t" --no-run >/dev/null 2>&1 || { echo "cannot build tests/$t.rs" >&2; exit 1; }
done
for w in $WIDTHS; do
    lanes=$((w / 32))
    cache="${MESA_CACHE_ROOT:-target}/mesa-cache-$w"
    mkdir -p "$cache"
    for spec in $TESTS; do
        t="${spec%%:*}"
        filters=()
        if [ "$spec" != "$t" ]; then IFS=, read -r -a filters <<< "${spec#*:}"; fi
        log="$REPORT.$w.$t.log"
        start=$(date +%s)
        if [ "$lanes" -ge 8 ]; then sub=1; else sub=0; fi
        if LP_NATIVE_VECTOR_WIDTH=$w MESA_SHADER_CACHE_DIR="$cache" REQUIRE_GPU=1 REQUIRE_SUBGROUPS=$sub \
            "$CARGO" test --release --locked --test "$t" -- "${filters[@]}" > "$log" 2>&1; then
            result=pass
        else
            result=FAIL
            failed=1
        fi
        what="tests/$t.rs"
        [ ${#filters[@]} -gt 0 ] && what="$what (${filters[*]})"
        echo "width $w ($lanes lanes) $what: $result in $(( $(date +%s) - start )) s" | tee -a "$REPORT"
    done
done
exit $failed
