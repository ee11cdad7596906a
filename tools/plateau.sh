#!/usr/bin/env bash
# Short controlled stage-one runs for the novel-view plateau (docs/experiments.md,
# "Why novel-view synthesis levels off"): the same data, seed and steps for every
# variant, one change each, run one after another; each variant is trained
# into OUT/NAME and measured with eval-nvs on the held-out subjects and on
# the training subjects (`--split train`), decoded into its own views
# (`--same-view`: the network as an autoencoder), and probed (`geoaware probe`: a
# ridge map from the latent to the pose with every training label). Finished variants are skipped and
# an interrupted one resumes from its checkpoint, so running it again
# carries the study on.
#
#   tools/plateau.sh OUT DATA STEPS VARIANTS_FILE
#
# VARIANTS_FILE: one variant a line, `NAME key=value key=value ...` (the
# keys are `geoaware train --set` overrides of configs/demo.toml; `base`
# with no keys is the config as shipped). Lines starting with # are skipped.
# Results: OUT/NAME/eval_nvs.json, eval_nvs_train.json, eval_nvs_same_view.json
# and probe.json (and .txt;
# OUT/NAME/plateau.done marks a finished variant), the
# training's output in OUT/NAME.train.log; a variant that fails leaves
# OUT/NAME.failed and the study goes on. tools/plateau_table.py OUT VARIANTS_FILE
# prints the table.
set -euo pipefail
if [ $# -ne 4 ]; then
    echo "usage: $0 OUT DATA STEPS VARIANTS_FILE" >&2
    exit 2
fi
OUT=$1
DATA=$2
STEPS=$3
VARIANTS=$4
BIN=${GEOAWARE:-target/release/geoaware}
CONFIG=${CONFIG:-configs/demo.toml}
STRIDE=${STRIDE:-20}
[ -x "$BIN" ] || { echo "error: $BIN is not an executable (cargo build --release, or set GEOAWARE)" >&2; exit 2; }
[ -f "$DATA/dataset.json" ] || { echo "error: $DATA holds no dataset.json (geoaware studio --out $DATA)" >&2; exit 2; }
[[ $STEPS =~ ^[1-9][0-9]*$ ]] || { echo "error: STEPS: '$STEPS' is not a positive step count" >&2; exit 2; }
[ -f "$VARIANTS" ] || { echo "error: VARIANTS_FILE $VARIANTS is not a file" >&2; exit 2; }
mkdir -p "$OUT"
# The first variant of VARIANTS_FILE without its results (the file is read
# again before each variant, so lines may be added or reordered meanwhile).
next_variant() {
    while read -r name rest; do
        [ -z "$name" ] && continue
        [[ $name == \#* ]] && continue
        [ -f "$OUT/$name/plateau.done" ] && continue
        [ -f "$OUT/$name.failed" ] && continue
        echo "$name $rest"
        return 0
    done < "$VARIANTS"
    return 1
}
while line=$(next_variant); do
    read -r name rest <<< "$line"
    run=$OUT/$name
    sets=(--set "data.root=\"$DATA\"" --set "train.steps=$STEPS" --set "train.preview_every=0" --set "train.checkpoint_every=500")
    for kv in $rest; do sets+=(--set "$kv"); done
    if ! {
        if [ -f "$run/checkpoint.safetensors" ] && tail -n 1 "$run/log.jsonl" | grep -q "\"step\":$STEPS[,}]"; then
            true  # trained to the end; only the evaluation is missing
        elif [ -f "$run/checkpoint.safetensors" ]; then
            "$BIN" train --out "$run" --resume >> "$run.train.log" 2>&1
        else
            rm -rf "$run" "$run.train.log"
            "$BIN" train --config "$CONFIG" --out "$run" "${sets[@]}" > "$run.train.log" 2>&1
        fi &&
        "$BIN" eval-nvs --run "$run" --stride "$STRIDE" > "$run/eval_nvs.txt" &&
        "$BIN" eval-nvs --run "$run" --stride "$STRIDE" --split train --out "$run/eval_nvs_train.json" > "$run/eval_nvs_train.txt" &&
        "$BIN" eval-nvs --run "$run" --stride "$STRIDE" --same-view --out "$run/eval_nvs_same_view.json" > "$run/eval_nvs_same_view.txt"
    }; then
        echo "failed: $name (see $run.train.log)"
        touch "$run.failed"
        continue
    fi
    # The probe needs 3D poses of two training subjects and the test ones; a
    # variant on other data is kept without it.
    "$BIN" probe --nvs "$run" > "$run/probe.txt" 2>&1 || echo "no probe for $name (see $run/probe.txt)"
    touch "$run/plateau.done"
    echo "done: $name"
done
