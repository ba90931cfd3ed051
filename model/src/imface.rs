//! ImFace: f(p; z_exp, z_id) = T(I_p''(E(p))) + I_delta(E(p)).
//!
//! The Jacobian is carried forward in two stages. ExpNet is seeded at p and gives p' with
//! J_E = dp'/dp. IDNet and TempNet are seeded at p' and give s0 = T(I(p')) and delta with their
//! gradients with respect to p'. That is the canonical-space gradient the second eikonal term
//! needs, and the chain rule grad_p f = J_E^T grad_p' (s0 + delta) gives the observed-space one,
//! for the price of one 3x3 product per point.

use crate::config::{LANDMARKS, ModelConfig, NeutralMode};
use crate::exp_net::ExpNet;
use crate::id_net::IdNet;
use crate::jet::{Jet, seed};
use crate::landmark_net::LandmarkNet;
use crate::siren::LayerParams;
use crate::temp_net::TempNet;
use burn::module::{Module, Param};
use burn::tensor::{Bool, Device, Tensor, TensorData};

/// Rough template landmarks in the normalised frame (1 unit = 100 mm, nose tip at z = 0.4):
/// right and left outer eye corners, nose tip, right and left mouth corners. Training replaces
/// them with the mean over the training set (`set_template_landmarks`).
pub const DEFAULT_TEMPLATE_LANDMARKS: [[f64; 3]; LANDMARKS] = [
    [-0.45, 0.35, 0.05],
    [0.45, 0.35, 0.05],
    [0.0, 0.0, 0.4],
    [-0.25, -0.3, 0.15],
    [0.25, -0.3, 0.15],
];

/// What the training losses need from one forward pass on B scans of N points.
#[derive(Clone, Debug)]
pub struct ImFaceOutput {
    /// f(p) `[B, N]`.
    pub sdf: Tensor<2>,
    /// grad_p f `[B, N, 3]`.
    pub grad_sdf: Tensor<3>,
    /// grad_p' T(I(p')) `[B, N, 3]`: the template SDF's gradient in the canonical space.
    pub grad_canonical: Tensor<3>,
    /// The SDF residual delta `[B, N]`.
    pub delta: Tensor<2>,
    /// p' = E(p) `[B, N, 3]` (p itself for neutral scans and without disentangled fields).
    pub canonical: Tensor<3>,
    /// p'' `[B, N, 3]`.
    pub template: Tensor<3>,
    /// eta(z_exp, z_id) `[B, 5, 3]`.
    pub landmarks: Tensor<3>,
    /// eta'(z_id) `[B, 5, 3]` (absent without disentangled fields).
    pub landmarks_neutral: Option<Tensor<3>>,
}

/// Everything that depends on the codes only: landmarks and generated mini-net weights. Computed
/// once per batch and reused for any number of points (meshing evaluates millions).
#[derive(Clone, Debug)]
pub struct Conditioned {
    /// eta(z_exp, z_id) `[B, 5, 3]`.
    pub landmarks: Tensor<3>,
    /// eta'(z_id) `[B, 5, 3]` (absent without disentangled fields).
    pub landmarks_neutral: Option<Tensor<3>>,
    pub(crate) template_landmarks: Tensor<3>,
    pub(crate) exp_params: Option<Vec<LayerParams>>,
    pub(crate) id_params: Vec<LayerParams>,
    /// Neutral scans (E(p) = p), as given.
    pub(crate) neutral: Vec<bool>,
}

/// The whole ImFace network: ExpNet, IDNet, TempNet and the landmark nets.
#[derive(Module, Debug)]
pub struct ImFace {
    /// Absent without disentangled fields.
    pub exp_net: Option<ExpNet>,
    /// IDNet: canonical to template space, and the SDF residual delta.
    pub id_net: IdNet,
    /// TempNet: the template SDF s0.
    pub temp_net: TempNet,
    /// eta(z_exp, z_id).
    pub landmark_net: LandmarkNet,
    /// eta'(z_id); absent without disentangled fields.
    pub neutral_landmark_net: Option<LandmarkNet>,
    /// l'' `[5, 3]`: fixed, not trained.
    pub template_landmarks: Param<Tensor<2>>,
    /// The config the network was built from.
    #[module(skip)]
    pub config: ModelConfig,
}

/// The two code-driven warps, IDNet's (z_id) and ExpNet's (z_exp).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Warp {
    /// IDNet: the face to the template, driven by the identity code.
    Identity,
    /// ExpNet: the expression to the neutral face, driven by the expression code.
    Expression,
}

impl ImFace {
    /// The generated-weight biases: the last-layer biases of IDNet's hypernetwork, then
    /// ExpNet's (where it has one), layer by layer, weight before bias, `[G, 1, out]` each.
    /// The hypernetworks' output is the mini-net weights generated from the codes, so these
    /// shift every code's weights alike: what a per-scan refinement moves, and what a model
    /// refined that way stores (`imface_run::refined`). One fixed order for every use.
    pub fn generated_biases_mut(&mut self) -> Vec<&mut Param<Tensor<3>>> {
        self.generated_biases_by_warp()
            .into_iter()
            .map(|(_, b)| b)
            .collect()
    }

    /// [`Self::generated_biases_mut`], each with the warp it is generated for: an edit that
    /// gives one face another's expression takes IDNet's from the first and ExpNet's from the
    /// second.
    pub fn generated_biases_by_warp(&mut self) -> Vec<(Warp, &mut Param<Tensor<3>>)> {
        let mut hypernets = vec![(Warp::Identity, &mut self.id_net.hypernet)];
        if let Some(e) = self.exp_net.as_mut() {
            hypernets.push((Warp::Expression, &mut e.hypernet));
        }
        let mut out = vec![];
        for (warp, h) in hypernets {
            for layer in &mut h.layers {
                for mlp in [&mut layer.weight, &mut layer.bias] {
                    if let Some(last) = mlp.layers.last_mut() {
                        out.push((warp, &mut last.bias));
                    }
                }
            }
        }
        out
    }

    /// A freshly initialised network for `config` on `device`.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let d = config.embeddings.dim;
        let disentangle = config.disentangle;
        let template = DEFAULT_TEMPLATE_LANDMARKS
            .iter()
            .flatten()
            .copied()
            .collect::<Vec<_>>();
        let template = Tensor::<2>::from_data(TensorData::new(template, [LANDMARKS, 3]), device);
        Self {
            exp_net: disentangle.then(|| ExpNet::new(config, device)),
            id_net: IdNet::new(config, device),
            temp_net: TempNet::new(config, device),
            landmark_net: LandmarkNet::new(&config.landmark_net, 2 * d, device),
            neutral_landmark_net: disentangle
                .then(|| LandmarkNet::new(&config.landmark_net, d, device)),
            template_landmarks: Param::from_tensor(template).set_require_grad(false),
            config: config.clone(),
        }
    }

    /// Replaces l'' (e.g. by the mean landmarks of the training scans' neutral faces).
    pub fn set_template_landmarks(mut self, landmarks: [[f64; 3]; LANDMARKS]) -> Self {
        let device = self.template_landmarks.device();
        let data = landmarks.iter().flatten().copied().collect::<Vec<_>>();
        let t = Tensor::<2>::from_data(TensorData::new(data, [LANDMARKS, 3]), &device);
        self.template_landmarks = Param::from_tensor(t).set_require_grad(false);
        self
    }

    /// Replaces the template's base sphere (cx, cy, cz, r), e.g. by one fitted to the training
    /// scans' surfaces; no effect without `template_sphere`.
    pub fn set_template_sphere(mut self, sphere: [f64; 4]) -> Self {
        self.temp_net = self.temp_net.set_sphere(sphere);
        self
    }

    /// Landmarks and generated weights for codes `z_exp, z_id [B, D]`; `neutral[b]`: scan b is
    /// neutral (its ExpNet is skipped, E(p) = p, unless the config's `neutral` is `penalty`).
    pub fn condition(&self, z_exp: Tensor<2>, z_id: Tensor<2>, neutral: &[bool]) -> Conditioned {
        let b = z_id.dims()[0];
        assert_eq!(neutral.len(), b, "one neutral flag per scan");
        // With the code's penalty, ExpNet deforms neutral scans like any other.
        let bypass = vec![false; b];
        let neutral = match self.config.neutral {
            NeutralMode::Bypass => neutral,
            NeutralMode::Penalty => &bypass[..],
        };
        let both = Tensor::cat(vec![z_exp.clone(), z_id.clone()], 1);
        let template_landmarks = self
            .template_landmarks
            .val()
            .unsqueeze_dim::<3>(0)
            .repeat_dim(0, b);
        let landmarks = self.landmark_net.forward(both.clone(), &template_landmarks);
        let landmarks_neutral = self
            .neutral_landmark_net
            .as_ref()
            .map(|n| n.forward(z_id.clone(), &template_landmarks));
        let all_neutral = neutral.iter().all(|&n| n);
        let exp_params = match &self.exp_net {
            Some(exp) if !all_neutral => Some(exp.generate(z_exp)),
            _ => None,
        };
        let id_code = if self.config.disentangle { z_id } else { both };
        Conditioned {
            landmarks,
            landmarks_neutral,
            template_landmarks,
            exp_params,
            id_params: self.id_net.generate(id_code),
            neutral: neutral.to_vec(),
        }
    }

    /// [`ImFace::forward_conditioned`] by forward-mode jets: the reference implementation.
    pub fn forward_jets(&self, cond: &Conditioned, points: Tensor<3>) -> ImFaceOutput {
        let [b, n, _] = points.dims();
        let (canonical, jac_e) = self.expression_warp(cond, points, true);
        let (template, delta, s0) = self.identity_and_template(cond, canonical.clone(), true);
        let d_s0 = s0.derivatives.expect("jet with derivatives"); // [B, 3, N, 1]
        let d_delta = delta.derivatives.expect("jet with derivatives");
        let as_points = |d: Tensor<4>| d.squeeze_dim::<3>(3).swap_dims(1, 2); // [B, N, 3]
        let grad_canonical = as_points(d_s0.clone());
        // grad_p f = J_E^T grad_p' f, with J_E[b, r, n, c] = d p'_c / d p_r.
        let grad_p_prime = (d_s0 + d_delta).swap_dims(1, 3); // [B, 1, N, 3]
        let grad_sdf = match jac_e {
            Some(j) => as_points((j * grad_p_prime).sum_dim(3)),
            None => grad_p_prime.reshape([b, n, 3]),
        };
        let delta = delta.value.reshape([b, n]);
        ImFaceOutput {
            sdf: s0.value.reshape([b, n]) + delta.clone(),
            grad_sdf,
            grad_canonical,
            delta,
            canonical,
            template: template.value.reshape([b, n, 3]),
            landmarks: cond.landmarks.clone(),
            landmarks_neutral: cond.landmarks_neutral.clone(),
        }
    }

    /// f(p) `[B, N]` without any Jacobian: the cheap evaluation for meshing.
    pub fn sdf(
        &self,
        points: Tensor<3>,
        z_exp: Tensor<2>,
        z_id: Tensor<2>,
        neutral: &[bool],
    ) -> Tensor<2> {
        let cond = self.condition(z_exp, z_id, neutral);
        self.sdf_conditioned(&cond, points)
    }

    /// f(p) `[B, N]` at `points [B, N, 3]` for codes already conditioned (see
    /// [`ImFace::condition`]), without any Jacobian.
    pub fn sdf_conditioned(&self, cond: &Conditioned, points: Tensor<3>) -> Tensor<2> {
        let [b, n, _] = points.dims();
        let (canonical, _) = self.expression_warp(cond, points, false);
        let (_, delta, s0) = self.identity_and_template(cond, canonical, false);
        (s0.value + delta.value).reshape([b, n])
    }

    /// s0 = T(I(p')) `[B, N]` at canonical points `[B, N, 3]` (the function whose gradient is
    /// `grad_canonical`); no Jacobian.
    pub fn template_sdf(&self, cond: &Conditioned, canonical: Tensor<3>) -> Tensor<2> {
        let [b, n, _] = canonical.dims();
        let (_, _, s0) = self.identity_and_template(cond, canonical, false);
        s0.value.reshape([b, n])
    }

    /// (p', p'') of given points, e.g. the scans' landmarks for the landmark consistency loss.
    /// `points [B, L, 3]`; no Jacobian.
    pub fn warp_points(&self, cond: &Conditioned, points: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let [b, n, _] = points.dims();
        let (canonical, _) = self.expression_warp(cond, points, false);
        let (template, _, _) = self.identity_and_template(cond, canonical.clone(), false);
        (canonical, template.value.reshape([b, n, 3]))
    }

    /// p' `[B, N, 3]` and J_E `[B, 3, N, 3]` (None: the identity).
    fn expression_warp(
        &self,
        cond: &Conditioned,
        points: Tensor<3>,
        derivatives: bool,
    ) -> (Tensor<3>, Option<Tensor<4>>) {
        let (Some(exp), Some(params)) = (&self.exp_net, &cond.exp_params) else {
            return (points, None);
        };
        let [b, n, _] = points.dims();
        let p = seed(points, derivatives);
        let mut warped = exp.forward(p.clone(), &cond.landmarks, params);
        if cond.neutral.iter().any(|&x| x) {
            // E(p) = p exactly for neutral scans: select, not blend.
            let mask = neutral_mask(&cond.neutral, &p.value.device());
            let select = |warped: Tensor<4>, identity: Tensor<4>| {
                let dims = warped.dims();
                warped.mask_where(mask.clone().expand(dims), identity.expand(dims))
            };
            warped = Jet::new(
                select(warped.value, p.value),
                match (warped.derivatives, p.derivatives) {
                    (Some(w), Some(i)) => Some(select(w, i)),
                    _ => None,
                },
            );
        }
        let canonical = warped.value.reshape([b, n, 3]);
        (canonical, warped.derivatives)
    }

    /// (p'', delta, s0) jets with derivatives with respect to p'.
    fn identity_and_template(
        &self,
        cond: &Conditioned,
        canonical: Tensor<3>,
        derivatives: bool,
    ) -> (Jet<4>, Jet<4>, Jet<4>) {
        let id_landmarks = cond.landmarks_neutral.as_ref().unwrap_or(&cond.landmarks);
        let q = seed(canonical, derivatives);
        let (template, delta) = self.id_net.forward(q, id_landmarks, &cond.id_params);
        let s0 = self
            .temp_net
            .forward(template.clone(), &cond.template_landmarks);
        (template, delta, s0)
    }
}

/// `[B, 1, 1, 1]`: true for neutral scans.
pub(crate) fn neutral_mask(neutral: &[bool], device: &Device) -> Tensor<4, Bool> {
    let b = neutral.len();
    let flags: Vec<f32> = neutral.iter().map(|&x| f32::from(u8::from(x))).collect();
    Tensor::<4>::from_data(TensorData::new(flags, [b, 1, 1, 1]), device).greater_elem(0.5)
}
