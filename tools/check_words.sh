#!/usr/bin/env bash
# Fails when a tracked text file speaks of how the work was organised (the
# patterns of tools/banned_words.txt): prints FILE:LINE: TEXT for each hit.
#
#   tools/check_words.sh [DIR]
#
# DIR (default: the repository root) is searched through `git ls-files`
# (tracked files and untracked ones that git does not ignore) when
# it is inside a git work tree, else every file under it. The word list
# itself is not searched. Exit status: 0 clean, 1 on any hit, 2 on misuse.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
words=$here/banned_words.txt
dir=${1:-$here/..}
[ -d "$dir" ] || { echo "error: $dir is not a directory" >&2; exit 2; }
[ -f "$words" ] || { echo "error: $words is missing" >&2; exit 2; }
cd "$dir"
patterns=$(mktemp)
trap 'rm -f "$patterns"' EXIT
grep -vE '^(#|$)' "$words" > "$patterns"
if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    list() { git ls-files -z --cached --others --exclude-standard; }
else
    list() { find . -type f -print0; }
fi
hits=0
while IFS= read -r -d '' f; do
    case "$f" in
        tools/banned_words.txt|./tools/banned_words.txt|Cargo.lock|./Cargo.lock) continue ;;
    esac
    [ -f "$f" ] || continue
    # Text files only (grep -I skips binary ones).
    if out=$(grep -InEi -f "$patterns" -- "$f"); then
        while IFS= read -r line; do
            echo "$f:$line"
        done <<< "$out"
        hits=1
    fi
done < <(list)
if [ "$hits" = 1 ]; then
    echo "error: the lines above speak of how the work was organised (tools/banned_words.txt); say what the project does and what was measured instead" >&2
    exit 1
fi
