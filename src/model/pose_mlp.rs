//! The pose regressor F of stage two (SPEC section 2): an MLP from the
//! flattened geometry latent to the 17 joints.
//!
//! # Shapes (batch B)
//! `x [B, 3N] -> (Linear -> BatchNorm1d -> ReLU -> Dropout) x layers -> Linear -> [B, 3K]`,
//! K = 17, hidden width 2048 in the paper. That is `bn = "before_relu"`, our
//! default and a deviation (docs/pose.md, "Pose MLP and batch norm"); `bn =
//! "after_relu"` is SPEC's order, Linear -> ReLU -> BatchNorm1d. Parameter
//! names: `fc{1..}.{weight,bias}`, `bn{1..}.{weight,bias,running_mean,running_var}`,
//! `out.{weight,bias}`.

use serde::{Deserialize, Serialize};

use crate::nn::layers::{BatchNorm, Dropout, Linear, Relu, Sequential};
use crate::nn::ParamSet;

/// The `[mlp]` table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseMlpConfig {
    /// Hidden width (2048).
    pub hidden: usize,
    /// Hidden layers (2; the ablation "F with 1 hidden layer" sets 1).
    pub layers: usize,
    /// Dropout after each hidden layer (0.5).
    pub dropout: f32,
    /// Where BatchNorm1d sits in each hidden layer.
    pub bn: BnPosition,
}

/// The order of ReLU and BatchNorm1d in a hidden layer of F.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BnPosition {
    /// Linear -> ReLU -> BN (SPEC, the authors' code). A unit that is zero on
    /// every labelled latent gets a running variance near 0, and BN then
    /// multiplies its test-time activations by up to 1 / sqrt(1e-5) = 316.
    AfterRelu,
    /// Linear -> BN -> ReLU (the default): BN normalises the pre-activations,
    /// whose variance is not degenerate.
    BeforeRelu,
}

impl Default for PoseMlpConfig {
    fn default() -> Self {
        Self { hidden: 2048, layers: 2, dropout: 0.5, bn: BnPosition::BeforeRelu }
    }
}

impl PoseMlpConfig {
    /// The config as JSON for the architecture string of checkpoints; `bn`
    /// appears only when it is not SPEC's `after_relu`, the order of every
    /// checkpoint written before the key existed, so those still load.
    pub fn architecture_json(&self) -> String {
        let json = serde_json::to_string(self).unwrap_or_default();
        json.replace(",\"bn\":\"after_relu\"", "")
    }

    /// Checks the fields; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=65536).contains(&self.hidden) {
            return Err(format!("mlp.hidden: {} is not in 1..=65536 (the paper uses 2048)", self.hidden));
        }
        if !(1..=64).contains(&self.layers) {
            return Err(format!("mlp.layers: {} is not in 1..=64 (the paper uses 2)", self.layers));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("mlp.dropout: {} is not in [0, 1)", self.dropout));
        }
        Ok(())
    }
}

/// Declares the MLP `inp -> out` in `ps`.
pub fn pose_mlp(ps: &mut ParamSet, cfg: &PoseMlpConfig, inp: usize, out: usize) -> Sequential {
    let mut s = Sequential::new();
    let mut c = inp;
    for i in 1..=cfg.layers {
        s.push(Linear::new(ps, &format!("fc{i}"), c, cfg.hidden, true));
        match cfg.bn {
            BnPosition::AfterRelu => {
                s.push(Relu::new(&format!("relu{i}"))).push(BatchNorm::new(ps, &format!("bn{i}"), cfg.hidden));
            }
            BnPosition::BeforeRelu => {
                s.push(BatchNorm::new(ps, &format!("bn{i}"), cfg.hidden)).push(Relu::new(&format!("relu{i}")));
            }
        }
        s.push(Dropout::new(&format!("dropout{i}"), cfg.dropout));
        c = cfg.hidden;
    }
    s.push(Linear::new(ps, "out", c, out, true));
    s
}
