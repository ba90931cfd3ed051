//! Warm start (`[optim] init_from`, `imface train --init-from`): a fresh run's network, and the
//! codes of the identities and scans it shares by name with a finished run (or a shipped
//! model), taken from that run instead of the seed's draw. Growing a model by more identities,
//! or fine-tuning the shipped one on one's own scans, then costs a fraction of a cold start:
//! the network already describes faces, and only the new codes start from noise.
//!
//! What is copied: every weight of the network (the template's landmarks and sphere included,
//! so the template space stays the one the network learnt), the z_id rows of identities with
//! the same name, and the z_exp rows of scans (or, without extended expressions, expression
//! categories) with the same name. Everything else keeps the seed's draw. The optimiser starts
//! fresh: Adam's moments belong to the old run's schedule.
use burn::module::{Module, Param};
use burn::store::ModuleRecord;
use burn::tensor::{Device, Tensor, TensorData};
use imface_data::preprocess::config::PreprocessConfig;
use imface_model::{config::ModelConfig, embeddings::Embeddings};
use imface_run::code_names::CodeNames;
use imface_run::error::{Context, Result, bail};
use imface_run::files::PREPROCESS;
use imface_run::load::load_trained;
use imface_run::trainable::Trainable;
use std::collections::HashMap;
use std::path::Path;

/// What a warm start took from its source, by code table.
#[derive(Debug, Clone, PartialEq)]
pub struct WarmStart {
    /// Identity codes copied from the source / drawn fresh.
    pub identities: (usize, usize),
    /// Expression codes (per scan, or per expression category) copied / drawn fresh.
    pub expressions: (usize, usize),
    /// The source's template landmarks, which the network now carries.
    pub template_landmarks: [[f64; 3]; 5],
    /// The preprocessing sections (`[align]`, `[crop]`) in which the source's training data
    /// differs from this run's: its network expects faces in its own frame (warned).
    pub framing_differs: Vec<&'static str>,
}

/// `model` (a fresh run's, on the autodiff device of `plain`) with the network of the run
/// `from` and the codes it shares by name; `names` are the fresh run's code names, `model_cfg`
/// its network, `data` its training data's preprocessing settings.
pub fn warm_start(
    model: Trainable,
    model_cfg: &ModelConfig,
    names: &CodeNames,
    data: &PreprocessConfig,
    from: &Path,
    plain: &Device,
) -> Result<(Trainable, WarmStart)> {
    if !from.is_dir() {
        bail!(
            "init_from {}: no such run directory (give a finished run or a shipped model)",
            from.display()
        );
    }
    let (source_cfg, source) = load_trained(from, plain)
        .with_context(|| format!("init_from {}: cannot load its model", from.display()))?;
    let differences = architecture_differences(&source_cfg.model, model_cfg);
    if !differences.is_empty() {
        bail!(
            "init_from {}: its network differs from this run's [model], so its weights cannot \
             start it: {}",
            from.display(),
            differences.join("; ")
        );
    }
    let source_names = CodeNames::read(from)?;

    let template_landmarks = landmarks_of(&source);
    let net_record = ModuleRecord::from_bytes(source.net.clone().into_record().into_bytes()?)
        .context("the warm start's network record")?;
    let net = model
        .net
        .try_load_record(net_record)
        .with_context(|| format!("init_from {}: its network does not load", from.display()))?;

    let (expression_rows, source_expression_rows) = if model_cfg.extended_expressions {
        (&names.scans, &source_names.scans)
    } else {
        (&names.expressions, &source_names.expressions)
    };
    let (identity, identities) = merged_rows(
        plain,
        &model.codes.identity.val(),
        &source.codes.identity.val(),
        &names.identities,
        &source_names.identities,
    )?;
    let (expression, expressions) = merged_rows(
        plain,
        &model.codes.expression.val(),
        &source.codes.expression.val(),
        expression_rows,
        source_expression_rows,
    )?;
    let merged = Embeddings {
        identity: Param::from_tensor(identity),
        expression: Param::from_tensor(expression),
        per_scan: model.codes.per_scan,
    };
    let codes_record = ModuleRecord::from_bytes(merged.into_record().into_bytes()?)
        .context("the warm start's codes")?;
    let codes = model
        .codes
        .try_load_record(codes_record)
        .context("the warm start's codes")?;
    let framing_differs = framing_differences(from, data);
    if !framing_differs.is_empty() {
        tracing::warn!(
            "init_from {}: its training scans were preprocessed with other {} settings than this \
             run's ({}); its network expects faces aligned and cropped as its own were",
            from.display(),
            framing_differs.join(" and "),
            from.join(PREPROCESS).display()
        );
    }
    let report = WarmStart {
        identities,
        expressions,
        template_landmarks,
        framing_differs,
    };
    tracing::info!(
        from = %from.display(),
        identities_copied = identities.0,
        identities_fresh = identities.1,
        expressions_copied = expressions.0,
        expressions_fresh = expressions.1,
        "warm start"
    );
    Ok((Trainable { net, codes }, report))
}

/// The sections of `from`'s preprocessing settings that put faces in another frame than
/// `data` does (none when it has no readable `preprocess.toml`).
fn framing_differences(from: &Path, data: &PreprocessConfig) -> Vec<&'static str> {
    let Ok(theirs) = PreprocessConfig::load(&from.join(PREPROCESS)) else {
        return vec![];
    };
    let mut differs = vec![];
    if theirs.align != data.align {
        differs.push("[align]");
    }
    if theirs.crop != data.crop {
        differs.push("[crop]");
    }
    differs
}

/// Keys that say how the network is computed or how fresh codes are drawn, not what it is.
const NOT_THE_NETWORK: [&str; 3] = [
    "model.input_gradients",
    "model.fused_kernels",
    "model.embeddings.init_std",
];

/// The `[model]` keys whose values differ (the code counts and [`NOT_THE_NETWORK`] aside), as
/// `key = ours here, theirs there`.
pub fn architecture_differences(theirs: &ModelConfig, ours: &ModelConfig) -> Vec<String> {
    let flat = |c: &ModelConfig| {
        let mut c = c.clone();
        c.embeddings.identities = 0;
        c.embeddings.scans = 0;
        c.embeddings.expressions = 0;
        let table: toml::Table = toml::Table::try_from(&c).expect("a model config serialises");
        let mut out = HashMap::new();
        flatten("model", &toml::Value::Table(table), &mut out);
        for key in NOT_THE_NETWORK {
            out.remove(key);
        }
        out
    };
    let (a, b) = (flat(ours), flat(theirs));
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let show = |v: Option<&String>| v.map_or("absent".to_string(), Clone::clone);
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k} = {} here, {} there", show(a.get(k)), show(b.get(k))))
        .collect()
}

fn flatten(prefix: &str, value: &toml::Value, out: &mut HashMap<String, String>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten(&format!("{prefix}.{k}"), v, out);
            }
        }
        v => {
            out.insert(prefix.to_string(), v.to_string());
        }
    }
}

/// `fresh` `[n, d]` (on `plain`) with the rows whose name is also in `source_names` replaced by the source's
/// row of that name; the counts (copied, fresh).
fn merged_rows(
    plain: &Device,
    fresh: &Tensor<2>,
    source: &Tensor<2>,
    names: &[String],
    source_names: &[String],
) -> Result<(Tensor<2>, (usize, usize))> {
    let [n, d] = fresh.dims();
    let [m, ds] = source.dims();
    if n != names.len() || m != source_names.len() || d != ds {
        bail!(
            "code tables of {n} x {d} and {m} x {ds} do not match their {} and {} names",
            names.len(),
            source_names.len()
        );
    }
    let mut rows = to_vec(fresh);
    let theirs = to_vec(source);
    let index: HashMap<&str, usize> = source_names
        .iter()
        .enumerate()
        .map(|(i, s)| (s.as_str(), i))
        .collect();
    let mut copied = 0;
    for (i, name) in names.iter().enumerate() {
        if let Some(&j) = index.get(name.as_str()) {
            rows[i * d..(i + 1) * d].copy_from_slice(&theirs[j * d..(j + 1) * d]);
            copied += 1;
        }
    }
    let t = Tensor::from_data(TensorData::new(rows, [n, d]), plain);
    Ok((t, (copied, n - copied)))
}

fn to_vec(t: &Tensor<2>) -> Vec<f32> {
    t.clone().try_into_vec_as::<f32>().expect("float data")
}

fn landmarks_of(model: &Trainable) -> [[f64; 3]; 5] {
    let v = to_vec(&model.net.template_landmarks.val());
    std::array::from_fn(|i| std::array::from_fn(|k| v[i * 3 + k] as f64))
}
