//! The planned training step end to end: a small conv autoencoder trained on
//! fixed smooth random images; its loss must fall at least 10x, and two runs
//! from the same seed must give bit-identical losses.

mod common;
use common::*;
use geoaware::nn::autoencoder::{smooth_images, Autoencoder, AutoencoderCfg};

fn train(steps: usize) -> Vec<f32> {
    let gpu = gpu().expect("checked by caller");
    let cfg = AutoencoderCfg::default();
    let mut ae = Autoencoder::new(gpu, cfg, 7).unwrap();
    let imgs = smooth_images(11, cfg.batch, 3, cfg.size);
    gpu.write(&ae.input, &imgs).unwrap();
    let mut losses = Vec::new();
    for s in 0..steps {
        ae.step.run(gpu).unwrap();
        if s % 25 == 0 || s + 1 == steps {
            losses.push(ae.step.read_loss(gpu).unwrap());
        }
    }
    losses
}

#[test]
fn autoencoder_loss_falls_10x_and_repeats_exactly() {
    if gpu().is_none() {
        return;
    }
    let a = train(300);
    let (first, last) = (a[0], *a.last().unwrap());
    eprintln!("autoencoder losses: {a:?}");
    assert!(a.iter().all(|l| l.is_finite()), "{a:?}");
    assert!(last * 10.0 <= first, "loss fell only from {first} to {last}");
    let b = train(300);
    assert_eq!(a, b, "two runs from the same seed differ");
}
