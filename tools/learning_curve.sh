#!/usr/bin/env bash
# The learning-curve study of stage one (docs/experiments.md): trains one
# NVS run to each length in STEPS (resuming the same run, so every point lies
# on one trajectory), keeps a snapshot run directory per length and measures
# each snapshot: eval-nvs (PSNR, SSIM, latent equivariance error), the ridge
# probe of the latent with every training label (`geoaware probe`), the pose
# MLP at each label budget (ours, plus the supervised baseline once per
# budget: it does not read stage one's weights) with `geoaware eval`
# (which prints the mean-pose controls), and the appearance swap of one
# held-out crop (`render --appearance`, swap.json). Every finished piece is
# kept, so running it again carries the study on where it stopped.
#
#   tools/learning_curve.sh OUT CONFIG "1000 3000 10000" [--set key=value ...]
#
# Environment: GEOAWARE (the binary, default target/release/geoaware),
# BUDGETS ("S1:1% S1:10%"), POSE_STEPS (pose MLP steps, 1000), DATA (the
# dataset, default: the config's data.root), STRIDE (eval-nvs uses every
# STRIDE-th test frame, 10), SWAP_IMAGE / SWAP_OTHER (crops of the swap).
# Results: OUT/curve.csv (one line per length) and the
# per-snapshot files under OUT/snapshots/step_N; OUT/curve.png plots the
# N-MPJPE columns against the steps (`geoaware plot`).
set -euo pipefail
if [ $# -lt 3 ]; then
    echo "usage: $0 OUT CONFIG \"STEPS...\" [--set key=value ...]" >&2
    exit 2
fi
OUT=$1
CONFIG=$2
STEPS=$3
shift 3
SET=("$@")
BIN=${GEOAWARE:-target/release/geoaware}
BUDGETS=${BUDGETS:-"S1:1% S1:10%"}
POSE_STEPS=${POSE_STEPS:-1000}
STRIDE=${STRIDE:-10}
SWAP_IMAGE=${SWAP_IMAGE:-S9/walking/cam0/40}
SWAP_OTHER=${SWAP_OTHER:-S11/walking/cam0/40}
[ -x "$BIN" ] || { echo "error: $BIN is not an executable (cargo build --release, or set GEOAWARE)" >&2; exit 2; }
[ -f "$CONFIG" ] || { echo "error: CONFIG $CONFIG is not a file" >&2; exit 2; }
[[ $STRIDE =~ ^[1-9][0-9]*$ ]] || { echo "error: STRIDE: '$STRIDE' is not a positive frame stride" >&2; exit 2; }
for s in $STEPS; do
    [[ $s =~ ^[1-9][0-9]*$ ]] || { echo "error: STEPS: '$s' is not a positive step count" >&2; exit 2; }
done
mkdir -p "$OUT/snapshots"
RUN=$OUT/nvs
DATA_SET=()
if [ -n "${DATA:-}" ]; then DATA_SET=(--set "data.root=\"$DATA\""); fi

slug() { echo "$1" | tr ':%,' '_p-'; }

# The baseline, once per budget (its encoder is trained from scratch on the
# labels; it reads only the architecture of the NVS run), after the first
# snapshot so that stage one starts at once.
baselines() {
    for b in $BUDGETS; do
        dir=$OUT/baseline_$(slug "$b")
        if [ ! -f "$dir/eval.json" ]; then
            rm -rf "$dir"
            "$BIN" train-pose --nvs "$RUN" --labels "$b" --baseline --out "$dir" --config configs/pose.toml \
                --set "train.steps=$POSE_STEPS"
            "$BIN" eval --pose "$dir" > "$dir/eval.txt"
        fi
    done
}

for s in $STEPS; do
    snap=$OUT/snapshots/step_$s
    if [ ! -f "$snap/checkpoint.safetensors" ]; then
        if [ -f "$RUN/checkpoint.safetensors" ]; then
            at=$(python3 -c 'import json,sys
h=open(sys.argv[1],"rb"); n=int.from_bytes(h.read(8),"little"); print(json.loads(h.read(n))["__metadata__"]["step"])' "$RUN/checkpoint.safetensors")
            if [ "$at" -lt "$s" ]; then
                "$BIN" train --out "$RUN" --resume --set "train.steps=$s"
            elif [ "$at" -gt "$s" ]; then
                echo "error: $RUN is at step $at, past $s, and $snap is missing: start another OUT" >&2
                exit 1
            fi
        else
            "$BIN" train --config "$CONFIG" --out "$RUN" "${SET[@]}" "${DATA_SET[@]}" --set "train.steps=$s"
        fi
        mkdir -p "$snap.tmp"
        cp "$RUN/config.toml" "$RUN/checkpoint.safetensors" "$RUN/log.jsonl" "$snap.tmp/"
        rm -rf "$snap"
        mv "$snap.tmp" "$snap"
    fi
    [ -f "$snap/eval_nvs.json" ] || "$BIN" eval-nvs --run "$snap" --stride "$STRIDE" > "$snap/eval_nvs.txt"
    # Does the latent hold the pose? The ridge probe with every training label.
    [ -f "$snap/probe.json" ] || "$BIN" probe --nvs "$snap" > "$snap/probe.txt"
    for b in $BUDGETS; do
        dir=$snap/ours_$(slug "$b")
        if [ ! -f "$dir/eval.json" ]; then
            rm -rf "$dir"
            "$BIN" train-pose --nvs "$snap" --labels "$b" --out "$dir" --config configs/pose.toml \
                --set "train.steps=$POSE_STEPS"
            "$BIN" eval --pose "$dir" > "$dir/eval.txt"
        fi
    done
    if [ ! -f "$snap/swap/swap.json" ]; then
        rm -rf "$snap/swap"
        "$BIN" render --run "$snap" --image "$SWAP_IMAGE" --appearance "$SWAP_OTHER" --yaw 0,90 --out "$snap/swap" >/dev/null
    fi
    baselines
done

# One line per length.
python3 - "$OUT" "$STEPS" "$BUDGETS" <<'EOF'
import json, os, sys
out, steps, budgets = sys.argv[1], sys.argv[2].split(), sys.argv[3].split()
slug = lambda b: b.replace(":", "_").replace("%", "p").replace(",", "-")
cols = ["steps", "psnr", "person_psnr", "ssim", "equivariance_median_deg", "probe_n_mpjpe",
        "probe_orientation_median_deg"]
for b in budgets:
    cols += [f"ours_{slug(b)}_n_mpjpe", f"baseline_{slug(b)}_n_mpjpe", f"mean_pose_{slug(b)}_n_mpjpe",
             f"ours_{slug(b)}_orientation_median_deg"]
cols += ["swap_foreground_change", "swap_iou", "swap_foreground_fraction"]
lines = [",".join(cols)]
for s in steps:
    snap = os.path.join(out, "snapshots", f"step_{s}")
    try:
        nvs = json.load(open(os.path.join(snap, "eval_nvs.json")))
    except OSError:
        continue
    try:
        probe = json.load(open(os.path.join(snap, "probe.json")))["test"]
    except (OSError, KeyError):
        probe = {}
    row = [s, nvs["psnr"], nvs.get("person_psnr", ""), nvs["ssim"], nvs.get("equivariance_median_deg", ""),
           probe.get("n_mpjpe", ""), probe.get("orientation", {}).get("median_deg", "")]
    for b in budgets:
        def read(*parts):
            try:
                return json.load(open(os.path.join(*parts, "eval.json")))
            except OSError:
                return {}
        ours = read(snap, f"ours_{slug(b)}")
        base = read(out, f"baseline_{slug(b)}")
        ctrl = ours.get("controls", {}).get("mean_pose_labelled", {})
        row += [ours.get("n_mpjpe", ""), base.get("n_mpjpe", ""), ctrl.get("n_mpjpe", ""),
                ours.get("orientation", {}).get("median_deg", "")]
    try:
        sw = json.load(open(os.path.join(snap, "swap", "swap.json")))
        m = sw["mean"]
        row += [m["foreground_change"], m["iou"], m["foreground_fraction"]]
    except (OSError, KeyError):
        row += ["", "", ""]
    lines.append(",".join(str(x) for x in row))
tmp = os.path.join(out, "curve.csv.tmp")
open(tmp, "w").write("\n".join(lines) + "\n")
os.replace(tmp, os.path.join(out, "curve.csv"))
print("\n".join(lines))
EOF

# The plot: N-MPJPE of ours, the baseline and the mean pose per budget against the steps.
cols=""
for b in $BUDGETS; do
    sb=$(slug "$b")
    cols="$cols,ours_${sb}_n_mpjpe,baseline_${sb}_n_mpjpe,mean_pose_${sb}_n_mpjpe"
done
"$BIN" plot --csv "$OUT/curve.csv" --x steps --y "${cols#,}" --log-x \
    --title "N-MPJPE (mm) against stage-one steps" --out "$OUT/curve.png"
