//! The auto-decoder codes: one z_id per identity and one z_exp per scan (the improved expression
//! embedding) or, in the `extended_expressions = false` ablation, one per expression category.

use crate::config::ModelConfig;
use crate::init::normal;
use burn::module::{Module, Param};
use burn::tensor::{Device, Int, Tensor, TensorData};

/// The code tables z_id and z_exp, trained with the network.
#[derive(Module, Debug)]
pub struct Embeddings {
    /// `[identities, D]`.
    pub identity: Param<Tensor<2>>,
    /// `[scans or expression categories, D]`.
    pub expression: Param<Tensor<2>>,
    /// One z_exp per scan (true) or per expression category (the ablation).
    #[module(skip)]
    pub per_scan: bool,
}

impl Embeddings {
    /// N(0, init_std^2) codes, sized by the config.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let e = &config.embeddings;
        Self::with_counts(config, e.identities, config.expression_codes(), device)
    }

    /// Codes for other counts (e.g. fresh codes to fit new scans at test time).
    pub fn with_counts(
        config: &ModelConfig,
        identities: usize,
        expressions: usize,
        device: &Device,
    ) -> Self {
        let e = &config.embeddings;
        Self {
            identity: Param::from_tensor(normal([identities, e.dim], e.init_std, device)),
            expression: Param::from_tensor(normal([expressions, e.dim], e.init_std, device)),
            per_scan: config.extended_expressions,
        }
    }

    /// Which z_exp a scan uses: its own, or its expression category's.
    pub fn expression_index(&self, scan: usize, category: usize) -> usize {
        if self.per_scan { scan } else { category }
    }

    /// (z_exp, z_id) `[B, D]` for rows of the two tables.
    pub fn lookup(&self, expressions: &[usize], identities: &[usize]) -> (Tensor<2>, Tensor<2>) {
        let device = self.identity.device();
        let rows = |ix: &[usize]| {
            let ix: Vec<i64> = ix.iter().map(|&i| i as i64).collect();
            let n = ix.len();
            Tensor::<1, Int>::from_data(TensorData::new(ix, [n]), &device)
        };
        (
            self.expression.val().select(0, rows(expressions)),
            self.identity.val().select(0, rows(identities)),
        )
    }
}
