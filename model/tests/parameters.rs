//! Parameter counts of every part against counts written out by hand.

mod common;

use common::f64_device;
use imface_model::complexity::{ParameterCounts, PointCost};
use imface_model::config::{MiniNetKind, ModelConfig};
use imface_model::{embeddings::Embeddings, imface::ImFace};

fn counts(config: &ModelConfig) -> ParameterCounts {
    let device = f64_device();
    ParameterCounts::of(
        &ImFace::new(config, &device),
        &Embeddings::new(config, &device),
    )
}

/// A linear layer's weights and bias.
fn linear(i: usize, o: usize) -> usize {
    i * o + o
}

#[test]
fn tiny_config_by_hand() {
    // tiny: SIREN width 8, 1 hidden layer, PE L = 2; fusion 8; hypernets 8 (1 hidden layer);
    // landmark nets 8; codes of 4 for 3 identities and 6 scans.
    let pe = 2 * 2 * 3; // 12 encoded inputs per landmark
    let siren = |out| linear(pe, 8) + linear(8, 8) + linear(8, out); // 176 + 9 out
    assert_eq!(siren(6), 230);
    // One hypernet per generated tensor of numel m: code 4 -> 8 -> m.
    let hyper = |m: usize| linear(4, 8) + linear(8, m);
    let tensors = |out: usize| [pe * 8, 8, 8 * 8, 8, 8 * out, out];
    let hyper_block = |out| 5 * tensors(out).iter().map(|&m| hyper(m)).sum::<usize>();
    let hypernets = hyper_block(6) + hyper_block(7); // ExpNet (SE(3)) and IDNet (SE(3) + delta)
    assert_eq!(hypernets, 11550 + 11955);
    let mininets = 5 * siren(1);
    let fusion = 3 * (linear(3, 8) + linear(8, 8) + linear(8, 5) + 2 * (8 + 8 + 5));
    let landmark_nets = (linear(8, 8) + linear(8, 8) + linear(8, 15))
        + (linear(4, 8) + linear(8, 8) + linear(8, 15));
    let embeddings = 3 * 4 + 6 * 4;
    let c = counts(&ModelConfig::tiny());
    assert_eq!(c.hypernets, hypernets);
    assert_eq!(c.mininets, mininets);
    assert_eq!(c.fusion, fusion);
    assert_eq!(c.landmark_nets, landmark_nets);
    assert_eq!(c.embeddings, embeddings);
    assert_eq!(c.fixed, 15);
    assert_eq!(c.total, 25580);
    assert_eq!(c.generated_per_sample, 5 * siren(6) + 5 * siren(7));
}

#[test]
fn paper_config_by_hand() {
    // SIREN 36 -> 32 -> 32 -> 32 -> 32 -> out per landmark; hypernets 128 -> 64 -> 64 -> m.
    let siren = |out| linear(36, 32) + 3 * linear(32, 32) + linear(32, out);
    let tensors = |out: usize| {
        let mut t = vec![36 * 32, 32];
        t.extend([32 * 32, 32].repeat(3));
        t.extend([32 * out, out]);
        t
    };
    let hyper = |m: usize| linear(128, 64) + linear(64, 64) + linear(64, m);
    let hyper_block = |out| 5 * tensors(out).iter().map(|&m| hyper(m)).sum::<usize>();
    let c = counts(&ModelConfig::paper());
    assert_eq!(c.hypernets, hyper_block(6) + hyper_block(7));
    assert_eq!(c.hypernets, 2_099_550 + 2_110_275);
    assert_eq!(c.mininets, 5 * siren(1));
    assert_eq!(
        c.fusion,
        3 * (linear(3, 128) + linear(128, 128) + linear(128, 5) + 2 * 261)
    );
    assert_eq!(
        c.landmark_nets,
        linear(256, 128)
            + linear(128, 128)
            + linear(128, 15)
            + linear(128, 128)
            + linear(128, 128)
            + linear(128, 15)
    );
    assert_eq!(c.embeddings, (355 + 5323) * 128);
    assert_eq!(c.total, 5_099_424);
}

#[test]
fn code_config_is_about_the_published_size() {
    // The authors' code: ~15.5M parameters with 5,323 + 355 codes.
    let c = counts(&ModelConfig::code());
    assert!((15_000_000..16_500_000).contains(&c.total), "{c:?}");
    // And ~428.8 kFLOP, 1,536 sines per SDF evaluation.
    let cost = PointCost::of(&ModelConfig::code());
    assert_eq!(cost.sines, 1536);
    assert!((420_000..440_000).contains(&cost.flops), "{cost:?}");
}

#[test]
fn ablations_change_the_parts_they_should() {
    let tiny = ModelConfig::tiny();
    let base = counts(&tiny);
    let no_blend = counts(&ModelConfig {
        blend: false,
        ..tiny.clone()
    });
    assert_eq!(no_blend.fusion, 0);
    // About as many generated parameters as the local fields plus the fusion network that
    // they replace, block by block (ExpNet and IDNet; fusion has 191 here).
    let replaced = base.generated_per_sample + 2 * 191;
    let ratio = no_blend.generated_per_sample as f64 / replaced as f64;
    assert!(
        (0.95..1.05).contains(&ratio),
        "vanilla / replaced parameters {ratio}"
    );
    let one_field = counts(&ModelConfig {
        disentangle: false,
        ..tiny.clone()
    });
    assert!(one_field.hypernets < base.hypernets);
    let per_category = counts(&ModelConfig {
        extended_expressions: false,
        ..tiny.clone()
    });
    assert_eq!(per_category.embeddings, 3 * 4 + 2 * 4);
    let shared = counts(&ModelConfig {
        mininet: MiniNetKind::Shared,
        ..tiny
    });
    assert_eq!(
        shared.mininets,
        linear(2 * 2 * 15, 8) + linear(8, 8) + linear(8, 5)
    );
}
