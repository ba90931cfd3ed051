//! [`ImFace::forward`]: the SDF of points with its input gradients, by the reverse sweep
//! ([`crate::reverse`]) or by forward jets ([`ImFace::forward_jets`]) as the config's
//! `input_gradients` says. Apart from `imface.rs`, which the reverse sweep reads, so that the
//! two do not import each other.
use crate::config::InputGradients;
use crate::imface::{Conditioned, ImFace, ImFaceOutput};
use burn::tensor::{Device, Tensor};

impl ImFace {
    /// The forward pass with exact input gradients, for training.
    /// `points [B, N, 3]`, `z_exp, z_id [B, D]`, `neutral [B]`.
    pub fn forward(
        &self,
        points: Tensor<3>,
        z_exp: Tensor<2>,
        z_id: Tensor<2>,
        neutral: &[bool],
    ) -> ImFaceOutput {
        let cond = self.condition(z_exp, z_id, neutral);
        self.forward_conditioned(&cond, points)
    }

    /// [`ImFace::forward`] for conditioned codes, the input gradients computed as the config's
    /// `input_gradients` says: by the reverse sweep ([`crate::reverse`]) or forward jets.
    pub fn forward_conditioned(&self, cond: &Conditioned, points: Tensor<3>) -> ImFaceOutput {
        match self.config.input_gradients {
            InputGradients::Reverse if reverse_sweep_runs_on(&points.device()) => {
                crate::reverse::forward(self, cond, points)
            }
            _ => self.forward_jets(cond, points),
        }
    }
}

/// Whether the reverse sweep runs on this device. Not on the cubecl backend (wgpu): there its
/// input gradients disagree with flex's on the same weights (5.7e-2 relative on lavapipe, where
/// the forward jets agree to 1e-4), the same family of wgpu disagreement as the template
/// sphere's parameter gradients (`tests/backends.rs`). Until that is found, wgpu uses the jets.
fn reverse_sweep_runs_on(device: &Device) -> bool {
    crate::backend::runs_fused_sweep(device)
}
