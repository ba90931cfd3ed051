//! Editing faces in code space: give face A the expression of face B (swap z_exp, keep
//! z_id), or blend two faces' codes linearly.
//!
//! The two faces may belong to two networks refined from one model (`imface fit`'s default
//! refinement: each scan's generated weights, the hypernetworks' output biases, its own). Their networks
//! then differ in those biases alone, IDNet's and ExpNet's, so an edit mixes them as it mixes
//! the codes: A's identity with B's expression takes IDNet's generated weights from A's network
//! and ExpNet's from B's; a blend blends them. Such a face's network is neither input's, and
//! [`write_edited`] writes it beside its codes, as the fit writes a refined scan's.
use crate::codes::{FaceCodes, Origin};
use crate::face_mesh::write_face;
use crate::fit::refine::REFINED_MODEL;
use crate::trained::TrainedModel;
use burn::module::Param;
use imface_geometry::TriMesh;
use imface_geometry::meshing::MeshOptions;
use imface_model::{imface::ImFace, imface::Warp};
use imface_run::error::{Context, Result, ensure};
use imface_run::export::WeightPrecision;
use std::path::Path;

/// A face: its codes and the network they belong to.
#[derive(Clone, Copy)]
pub struct Face<'m> {
    /// The codes, read against `model`.
    pub codes: &'m FaceCodes,
    /// Their network.
    pub model: &'m TrainedModel,
}

/// The network an edited face is meshed with.
pub enum Network<'m> {
    /// An input face's.
    Of(&'m TrainedModel),
    /// Mixed from two networks refined from one model, written beside the face.
    Mixed {
        /// The mixed network (boxed: an input's is a reference).
        net: Box<ImFace>,
        /// A network of that model, whose files the mixed one's directory shares.
        like: &'m TrainedModel,
    },
}

/// An edited face: its codes and its network.
pub struct Edited<'m> {
    /// The codes; for a [`Network::Mixed`] face their fingerprint is written by
    /// [`write_edited`], once its network's is known.
    pub codes: FaceCodes,
    /// Its network.
    pub network: Network<'m>,
}

impl<'m> Edited<'m> {
    /// An input face as it is.
    pub fn input(face: Face<'m>) -> Self {
        Self::new(face.codes.clone(), Network::Of(face.model))
    }

    /// `codes` on `network`, the codes tied to it where it is an input's.
    fn new(mut codes: FaceCodes, network: Network<'m>) -> Self {
        if let Network::Of(m) = &network {
            codes.model = m.fingerprint.clone();
        }
        Self { codes, network }
    }
}

/// Refuses two faces whose networks were not refined from one model: their template spaces,
/// and every weight but the generated ones, would differ.
pub fn ensure_one_model(a: Face, b: Face) -> Result<()> {
    ensure!(
        a.model.base_fingerprint == b.model.base_fingerprint,
        "{} and {} belong to different models ({} and {}, not refined from one)",
        a.codes.name,
        b.codes.name,
        a.model.run.display(),
        b.model.run.display()
    );
    Ok(())
}

/// `a`'s network with each generated-weight bias replaced by `pick(warp, a's, b's)`.
fn mixed(
    a: &TrainedModel,
    b: &TrainedModel,
    pick: impl Fn(Warp, Tensor3, Tensor3) -> Tensor3,
) -> ImFace {
    let mut net = a.net.clone();
    let mut other = b.net.clone();
    for ((warp, bias), theirs) in net
        .generated_biases_by_warp()
        .into_iter()
        .zip(other.generated_biases_mut())
    {
        let value = pick(warp, bias.val(), theirs.val());
        *bias = Param::initialized(bias.id, value);
    }
    net
}

type Tensor3 = burn::tensor::Tensor<3>;

/// A's identity with B's expression (and B's neutral flag: a neutral B makes A neutral), on
/// IDNet's generated weights of A's network and ExpNet's of B's.
pub fn transfer_expression<'m>(a: Face<'m>, b: Face<'m>) -> Result<Edited<'m>> {
    ensure_one_model(a, b)?;
    let codes = FaceCodes {
        name: format!("{}+expression_of_{}", a.codes.name, b.codes.name).replace('/', "_"),
        neutral: b.codes.neutral,
        origin: Origin::Edit,
        z_exp: b.codes.z_exp.clone(),
        z_id: a.codes.z_id.clone(),
        ..a.codes.clone()
    };
    // A neutral B bypasses ExpNet: A's network draws the face as a mixed one would.
    let network = if a.model.fingerprint == b.model.fingerprint || b.codes.neutral {
        Network::Of(a.model)
    } else {
        let net = mixed(a.model, b.model, |warp, ours, theirs| match warp {
            Warp::Identity => ours,
            Warp::Expression => theirs,
        });
        Network::Mixed {
            net: Box::new(net),
            like: a.model,
        }
    };
    Ok(Edited::new(codes, network))
}

/// (1 - t) A + t B for both codes, and for the generated weights of two refined networks.
/// ExpNet runs unless both faces are neutral (a neutral face's E is the identity, which the
/// blend cannot express).
pub fn interpolate<'m>(a: Face<'m>, b: Face<'m>, t: f32) -> Result<Edited<'m>> {
    ensure_one_model(a, b)?;
    let mix = |x: &[f32], y: &[f32]| -> Vec<f32> {
        x.iter()
            .zip(y)
            .map(|(x, y)| (1.0 - t) * x + t * y)
            .collect()
    };
    let neutral = match (a.codes.neutral, b.codes.neutral) {
        (true, true) => true,
        _ => (t == 0.0 && a.codes.neutral) || (t == 1.0 && b.codes.neutral),
    };
    let codes = FaceCodes {
        name: format!("{}_to_{}_t{t:.2}", a.codes.name, b.codes.name).replace('/', "_"),
        neutral,
        origin: Origin::Edit,
        z_exp: mix(&a.codes.z_exp, &b.codes.z_exp),
        z_id: mix(&a.codes.z_id, &b.codes.z_id),
        ..a.codes.clone()
    };
    let network = if a.model.fingerprint == b.model.fingerprint || t == 0.0 {
        Network::Of(a.model)
    } else if t == 1.0 {
        Network::Of(b.model)
    } else {
        let t = t as f64;
        let net = mixed(a.model, b.model, |_, ours, theirs| {
            ours.mul_scalar(1.0 - t) + theirs.mul_scalar(t)
        });
        Network::Mixed {
            net: Box::new(net),
            like: a.model,
        }
    };
    Ok(Edited::new(codes, network))
}

/// Whether `model` is a scan's own network, the one a refined `imface fit` writes beside the
/// scan's codes (`<scan>/model/`, a refined or, refining every weight, a full model), which
/// codes copied elsewhere must take along.
fn is_scan_network(model: &TrainedModel) -> bool {
    model.fingerprint != model.base_fingerprint
        || (model.run.file_name() == Some(REFINED_MODEL.as_ref())
            && model
                .run
                .parent()
                .is_some_and(|scan| scan.join(crate::codes::CODES_FILE).is_file()))
}

/// Meshes `face` and writes `<dir>/codes.json` and `<dir>/mesh.obj`, and, where its network
/// is a mixed one or a scan's own (refined by `imface fit`), that network as
/// `<dir>/model/`, so that the codes mesh again without `--model`; returns the mesh. A network
/// written here stores its weights at f32 (a blend of two f16 ones is not one). A failed mesh
/// leaves no network behind that its codes do not belong to.
pub fn write_edited(face: Edited, dir: &Path, opts: &MeshOptions) -> Result<TriMesh> {
    let model_dir = dir.join(REFINED_MODEL);
    let remove = |what: &Path| {
        std::fs::remove_dir_all(what).with_context(|| format!("cannot remove {}", what.display()))
    };
    let written = match face.network {
        Network::Of(m) if !is_scan_network(m) => {
            // A network an earlier edit left here would claim these codes.
            if model_dir.exists() {
                remove(&model_dir)?;
            }
            return write_face(m, &face.codes, dir, opts);
        }
        // Already beside its codes (the edit's output is the fit's): nothing to copy.
        Network::Of(m) if m.run == model_dir => return write_face(m, &face.codes, dir, opts),
        Network::Of(m) if m.fingerprint == m.base_fingerprint => {
            let trained = imface_run::trainable::Trainable {
                net: m.net.clone(),
                codes: m.codes.clone(),
            };
            imface_run::export::write_model_like(
                &m.run,
                trained,
                WeightPrecision::F32,
                &model_dir,
            )?;
            m
        }
        Network::Of(m) => {
            write_refined(m, m.net.clone(), &model_dir)?;
            m
        }
        Network::Mixed { net, like } => {
            write_refined(like, *net, &model_dir)?;
            like
        }
    };
    let written = TrainedModel::load(&model_dir, &written.device)?;
    let codes = FaceCodes {
        model: written.fingerprint.clone(),
        ..face.codes
    };
    write_face(&written, &codes, dir, opts).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&model_dir);
    })
}

/// `net`, a network refined from `like`'s base, written into `out` as a refined model.
fn write_refined(like: &TrainedModel, net: ImFace, out: &Path) -> Result<()> {
    imface_run::refined::write_refined_like(
        &like.run,
        &like.base_dir,
        &like.base_fingerprint,
        net,
        WeightPrecision::F32,
        out,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::{Module, ModuleVisitor};
    use imface_model::backend::{BackendKind, Precision, device};
    use imface_model::{config::ModelConfig, embeddings::Embeddings};
    use imface_run::{code_names::CodeNames, config::TrainConfig};

    /// A small network of the demo's config, its generated biases shifted by `shift` (0: the
    /// base itself), as a model refined from the base `"base"`.
    fn network(shift: f64) -> TrainedModel {
        let mut config =
            TrainConfig::parse(imface_run::config::DEMO_CONFIG, "demo.toml", &[]).unwrap();
        let m: &mut ModelConfig = &mut config.model;
        (m.siren.width, m.siren.hidden_layers, m.hypernet.width) = (8, 1, 8);
        (m.fusion.width, m.landmark_net.width, m.embeddings.dim) = (8, 8, 4);
        (
            m.embeddings.identities,
            m.embeddings.scans,
            m.embeddings.expressions,
        ) = (1, 1, 1);
        let m = config.model.clone();
        let dev = device(BackendKind::Flex, Precision::F64).unwrap();
        let (mut net, codes) = imface_run::load::seeded(&dev, 7, || {
            (ImFace::new(&m, &dev), Embeddings::new(&m, &dev))
        });
        for (k, b) in net.generated_biases_mut().into_iter().enumerate() {
            let v = b.val().add_scalar(shift * (k + 1) as f64);
            *b = Param::initialized(b.id, v);
        }
        TrainedModel {
            run: "untrained".into(),
            net,
            codes,
            config,
            names: CodeNames {
                identities: vec!["000".into()],
                scans: vec!["000/smile".into()],
                expressions: vec!["smile".into()],
            },
            fingerprint: format!("base+{shift}"),
            base_fingerprint: "base".into(),
            base_dir: "base".into(),
            device: dev,
        }
    }

    fn face(model: &TrainedModel, name: &str, neutral: bool, e: f32, i: f32) -> FaceCodes {
        FaceCodes {
            format: crate::codes::FORMAT.into(),
            model: model.fingerprint.clone(),
            name: name.into(),
            neutral,
            origin: Origin::Fit,
            z_exp: vec![e; 4],
            z_id: vec![i; 4],
        }
    }

    /// Every float parameter, in the module's visiting order.
    fn parameters(net: &ImFace) -> Vec<Vec<f32>> {
        struct Collect(Vec<Vec<f32>>);
        impl ModuleVisitor for Collect {
            fn visit_float<const D: usize>(&mut self, p: &Param<burn::tensor::Tensor<D>>) {
                self.0.push(p.val().try_into_vec_as::<f32>().unwrap());
            }
        }
        let mut c = Collect(vec![]);
        net.visit(&mut c);
        c.0
    }

    fn biases(net: &ImFace) -> Vec<(Warp, Vec<f32>)> {
        net.clone()
            .generated_biases_by_warp()
            .into_iter()
            .map(|(w, b)| (w, b.val().try_into_vec_as::<f32>().unwrap()))
            .collect()
    }

    fn mixed_net(e: Edited) -> ImFace {
        match e.network {
            Network::Mixed { net, .. } => *net,
            Network::Of(m) => panic!("the network of {}", m.fingerprint),
        }
    }

    #[test]
    fn transfer_keeps_identity_takes_expression() {
        let m = network(0.0);
        let a = face(&m, "1/neutral", true, 1.0, 2.0);
        let b = face(&m, "2/smile", false, 3.0, 4.0);
        let c = transfer_expression(
            Face {
                codes: &a,
                model: &m,
            },
            Face {
                codes: &b,
                model: &m,
            },
        )
        .unwrap();
        assert_eq!(c.codes.z_id, a.z_id);
        assert_eq!(c.codes.z_exp, b.z_exp);
        assert!(!c.codes.neutral);
        assert!(matches!(c.network, Network::Of(n) if n.fingerprint == m.fingerprint));
        let mut other = network(0.0);
        other.base_fingerprint = "another".into();
        let o = face(&other, "2/smile", false, 3.0, 4.0);
        let err = transfer_expression(
            Face {
                codes: &a,
                model: &m,
            },
            Face {
                codes: &o,
                model: &other,
            },
        )
        .err()
        .expect("two models");
        assert!(format!("{err}").contains("different models"), "{err}");
    }

    /// Between two networks refined from one model, the transfer takes IDNet's generated
    /// weights from A's network and ExpNet's from B's, every other weight the base's; its
    /// neutral faces (ExpNet bypassed) are A's network's.
    #[test]
    fn a_transfer_between_refined_networks_takes_each_warp_from_its_face() {
        let (ma, mb) = (network(0.01), network(-0.02));
        let a = face(&ma, "1/smile", false, 0.3, 0.2);
        let b = face(&mb, "2/smile", false, -0.1, 0.4);
        let fa = Face {
            codes: &a,
            model: &ma,
        };
        let fb = Face {
            codes: &b,
            model: &mb,
        };
        let net = mixed_net(transfer_expression(fa, fb).unwrap());
        let (got, of_a, of_b) = (biases(&net), biases(&ma.net), biases(&mb.net));
        let warps: Vec<Warp> = got.iter().map(|(w, _)| *w).collect();
        assert!(warps.contains(&Warp::Identity) && warps.contains(&Warp::Expression));
        for ((g, a), b) in got.iter().zip(&of_a).zip(&of_b) {
            let want = if g.0 == Warp::Identity { &a.1 } else { &b.1 };
            assert_eq!(&g.1, want, "{:?}", g.0);
            assert_ne!(a.1, b.1, "the two networks differ in every generated bias");
        }
        // Every weight but the generated biases is the base's.
        let (p, base) = (parameters(&net), parameters(&ma.net));
        let differing = p.iter().zip(&base).filter(|(x, y)| x != y).count();
        assert_eq!(
            differing,
            warps.iter().filter(|w| **w == Warp::Expression).count()
        );
        // A neutral B bypasses ExpNet: the face is A's identity at rest, on A's own network.
        let n = face(&mb, "2/neutral", true, 0.0, 0.4);
        let at_rest = transfer_expression(
            fa,
            Face {
                codes: &n,
                model: &mb,
            },
        )
        .unwrap();
        assert!(at_rest.codes.neutral);
        assert_eq!(at_rest.codes.model, ma.fingerprint);
        assert!(matches!(at_rest.network, Network::Of(m) if m.fingerprint == ma.fingerprint));
    }

    #[test]
    fn interpolation_hits_both_ends_and_the_middle() {
        let (ma, mb) = (network(0.01), network(-0.02));
        let a = face(&ma, "1/smile", false, 0.0, 2.0);
        let b = face(&mb, "2/anger", false, 4.0, 6.0);
        let (fa, fb) = (
            Face {
                codes: &a,
                model: &ma,
            },
            Face {
                codes: &b,
                model: &mb,
            },
        );
        let start = interpolate(fa, fb, 0.0).unwrap();
        assert_eq!(start.codes.z_exp, a.z_exp);
        assert!(matches!(start.network, Network::Of(m) if m.fingerprint == ma.fingerprint));
        let end = interpolate(fa, fb, 1.0).unwrap();
        assert_eq!(end.codes.z_id, b.z_id);
        assert_eq!(
            end.codes.model, mb.fingerprint,
            "the end's codes are B's network's"
        );
        assert!(matches!(end.network, Network::Of(m) if m.fingerprint == mb.fingerprint));
        let m = interpolate(fa, fb, 0.25).unwrap();
        assert_eq!(m.codes.z_exp, vec![1.0; 4]);
        assert_eq!(m.codes.z_id, vec![3.0; 4]);
        for ((g, x), y) in biases(&mixed_net(m))
            .iter()
            .zip(biases(&ma.net))
            .zip(biases(&mb.net))
        {
            for ((g, x), y) in g.1.iter().zip(&x.1).zip(&y.1) {
                assert!((g - (0.75 * x + 0.25 * y)).abs() <= 1e-6, "{g} vs {x}, {y}");
            }
        }
        let n = face(&ma, "2/neutral", true, 0.0, 0.0);
        let fnn = Face {
            codes: &n,
            model: &ma,
        };
        assert!(interpolate(fnn, fnn, 0.5).unwrap().codes.neutral);
        assert!(!interpolate(fnn, fa, 0.5).unwrap().codes.neutral);
        assert!(interpolate(fnn, fa, 0.0).unwrap().codes.neutral);
    }
}
