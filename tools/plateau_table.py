#!/usr/bin/env python3
"""The table of tools/plateau.sh: one row per finished variant of
VARIANTS_FILE, in its order, from OUT/NAME/eval_nvs.json (held-out subjects),
OUT/NAME/eval_nvs_train.json (training subjects) and OUT/NAME/log.jsonl,
then the controls (the target's background and the target camera's mean
training crop as the output) of the first finished variant.

  python3 tools/plateau_table.py OUT VARIANTS_FILE [--csv FILE]

Columns: PSNR and person-region PSNR (dB) on the test and the training
subjects, SSIM (test), the person-region PSNR with each test crop decoded
into its own view (OUT/NAME/eval_nvs_same_view.json: the network as an
autoencoder), the latent equivariance error (median, degrees), the
rotation control's PSNR with R_ij minus with the identity (dB: how much the
decoder uses the rotation), the training loss (mean of the last 10 logged
steps), the fraction of live appearance units, the appearance control's
mean change over the person when another subject's appearance is used
(RGB 0..1: near 0 when the decoder ignores the appearance), and the ridge probe's N-MPJPE
and median orientation error on the test subjects (OUT/NAME/probe.json, when
present). Standard library only.
"""
import csv
import json
import os
import sys


def load(path):
    with open(path) as f:
        return json.load(f)


def last_losses(log, n=10):
    rows = []
    with open(log) as f:
        for line in f:
            line = line.strip()
            if line:
                rows.append(json.loads(line))
    rows = rows[-n:]
    if not rows:
        return float("nan"), float("nan"), 0
    loss = sum(r["loss"] for r in rows) / len(rows)
    alive = rows[-1].get("appearance_alive", float("nan"))
    return loss, alive, rows[-1]["step"]


def main(argv):
    if len(argv) not in (3, 5) or (len(argv) == 5 and argv[3] != "--csv"):
        print(__doc__, file=sys.stderr)
        return 2
    out, variants = argv[1], argv[2]
    rows = []
    controls = None
    with open(variants) as f:
        for line in f:
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            name, change = parts[0], " ".join(parts[1:]) or "(as shipped)"
            d = os.path.join(out, name)
            try:
                te = load(os.path.join(d, "eval_nvs.json"))
                tr = load(os.path.join(d, "eval_nvs_train.json"))
            except (OSError, ValueError):
                continue
            loss, alive, step = last_losses(os.path.join(d, "log.jsonl"))
            try:
                sv = load(os.path.join(d, "eval_nvs_same_view.json"))
                same_person = sv["person_psnr"]
            except (OSError, ValueError, KeyError):
                same_person = float("nan")
            try:
                pr = load(os.path.join(d, "probe.json"))
                probe_n, probe_o = pr["test"]["n_mpjpe"], pr["test"]["orientation"]["median_deg"]
            except (OSError, ValueError, KeyError):
                probe_n, probe_o = float("nan"), float("nan")
            ac = te.get("appearance_control") or {}
            rc = te.get("rotation_control") or {}
            rot = rc.get("psnr_rij", float("nan")) - rc.get("psnr_identity", float("nan"))
            rows.append({
                "variant": name,
                "change": change,
                "steps": step,
                "test_psnr": te["psnr"],
                "test_person_psnr": te.get("person_psnr", float("nan")),
                "train_psnr": tr["psnr"],
                "train_person_psnr": tr.get("person_psnr", float("nan")),
                "test_ssim": te["ssim"],
                "same_view_person_psnr": same_person,
                "equivariance_median_deg": te["equivariance_median_deg"],
                "rotation_gain_db": rot,
                "train_loss": loss,
                "appearance_alive": alive,
                "appearance_swap_change": ac.get("person_change", float("nan")),
                "probe_n_mpjpe": probe_n,
                "probe_orientation_deg": probe_o,
            })
            if controls is None:
                controls = (te, tr)
    if not rows:
        print(f"error: no finished variant of {variants} under {out}", file=sys.stderr)
        return 1
    head = ("| variant | change | steps | test PSNR | test person PSNR | train PSNR | train person PSNR "
            "| test SSIM | own view, person PSNR | equivariance median deg | R_ij - identity dB | training loss | appearance alive "
            "| appearance swap change | probe N-MPJPE mm | probe orient. deg |")
    print(head)
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['variant']} | `{r['change']}` | {r['steps']} | {r['test_psnr']:.2f} | {r['test_person_psnr']:.2f} "
              f"| {r['train_psnr']:.2f} | {r['train_person_psnr']:.2f} | {r['test_ssim']:.3f} "
              f"| {r['same_view_person_psnr']:.2f} "
              f"| {r['equivariance_median_deg']:.1f} | {r['rotation_gain_db']:+.2f} | {r['train_loss']:.3f} "
              f"| {r['appearance_alive']:.2f} | {r['appearance_swap_change']:.3f} | {r['probe_n_mpjpe']:.1f} | {r['probe_orientation_deg']:.1f} |")
    te, tr = controls
    print(f"| control: target background | | | {te['baseline_background_psnr']:.2f} "
          f"| {te['baseline_background_person_psnr']:.2f} | {tr['baseline_background_psnr']:.2f} "
          f"| {tr['baseline_background_person_psnr']:.2f} | {te['baseline_background_ssim']:.3f} | | | | | | | | |")
    print(f"| control: mean target crop | | | {te['baseline_mean_psnr']:.2f} "
          f"| {te['baseline_mean_person_psnr']:.2f} | {tr['baseline_mean_psnr']:.2f} "
          f"| {tr['baseline_mean_person_psnr']:.2f} | {te['baseline_mean_ssim']:.3f} | | | | | | | | |")
    print(f"\nPerson region: {100 * te['person_fraction']:.1f}% of the test targets' pixels, "
          f"{100 * tr['person_fraction']:.1f}% of the training ones'.")
    if len(argv) == 5:
        tmp = argv[4] + ".tmp"
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, argv[4])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
