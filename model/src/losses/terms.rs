//! The loss terms as data: [`Term`], [`TERM_TABLE`] (each term declared once: its name, its
//! weight's key, whether a fit weighs it, its plot colour), the lists derived from it, and the
//! lambdas [`LossWeights`] by key. The formulas are in the parent module.
use serde::{Deserialize, Serialize};

/// The lambdas of the paper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    /// The SDF term |f(p) - s_gt|.
    pub sdf: f64,
    /// The normal term 1 - cos(grad_p f, n_gt).
    pub normal: f64,
    /// Each of the two eikonal terms.
    pub eikonal: f64,
    /// The codes' mean of squares.
    pub embedding: f64,
    /// L1 of the generated landmarks against the scan's and the neutral ones.
    pub landmark_generation: f64,
    /// L1 of the warped landmarks against the neutral and template ones.
    pub landmark_consistency: f64,
    /// The SDF residual |delta|.
    pub residual: f64,
    /// The code's neutral penalty: mean |E(p) - p|^2 over neutral scans (0: off; the code
    /// uses 1e4 with `neutral = "penalty"`; with the bypass the term is exactly zero).
    pub neutral_deformation: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            sdf: 3e3,
            normal: 1e2,
            eikonal: 5e1,
            embedding: 1e6,
            landmark_generation: 1e2,
            landmark_consistency: 1e2,
            residual: 1e2,
            neutral_deformation: 0.0,
        }
    }
}

/// The loss terms, in the order they are logged, plotted and stacked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Term {
    /// |f(p) - s_gt|.
    Sdf,
    /// 1 - cos(grad_p f, n_gt).
    Normal,
    /// | |grad_p f| - 1 |.
    Eikonal,
    /// | |grad_p' T(I(p'))| - 1 |: the template SDF's gradient in the canonical space.
    EikonalCanonical,
    /// The codes' mean of squares.
    Embedding,
    /// L1(eta, the scan's landmarks) + L1(eta', the person's neutral landmarks).
    LandmarkGeneration,
    /// L1(E(l), neutral landmarks) + L1(I(E(l)), template landmarks).
    LandmarkConsistency,
    /// |delta|.
    Residual,
    /// |E(p) - p|^2 on neutral scans.
    NeutralDeformation,
}

/// The number of terms.
pub const TERM_COUNT: usize = 9;

/// What there is to know about a loss term besides its formula.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TermSpec {
    /// The term.
    pub term: Term,
    /// Its name: in `metrics.jsonl`, `fit.json` and the loss plot.
    pub name: &'static str,
    /// The key of its weight, in a train config's `[losses]` (a field of [`LossWeights`]) and,
    /// for the terms a fit weighs, in a fit config's `[weights]`; the two eikonal terms share
    /// one.
    pub weight_key: &'static str,
    /// Whether a fit weighs it (the others concern the network, not the codes: a fit leaves
    /// them out).
    pub fitted: bool,
    /// Its colour in the loss plot (after the total's black; the tab10 palette).
    pub colour: [u8; 3],
}

/// Every term, once, in the order they are logged, plotted and stacked ([`Term::index`]).
pub const TERM_TABLE: [TermSpec; TERM_COUNT] = [
    TermSpec {
        term: Term::Sdf,
        name: "sdf",
        weight_key: "sdf",
        fitted: true,
        colour: [31, 119, 180],
    },
    TermSpec {
        term: Term::Normal,
        name: "normal",
        weight_key: "normal",
        fitted: true,
        colour: [255, 127, 14],
    },
    TermSpec {
        term: Term::Eikonal,
        name: "eikonal",
        weight_key: "eikonal",
        fitted: true,
        colour: [44, 160, 44],
    },
    TermSpec {
        term: Term::EikonalCanonical,
        name: "eikonal_canonical",
        weight_key: "eikonal",
        fitted: true,
        colour: [214, 39, 40],
    },
    TermSpec {
        term: Term::Embedding,
        name: "embedding",
        weight_key: "embedding",
        fitted: true,
        colour: [148, 103, 189],
    },
    TermSpec {
        term: Term::LandmarkGeneration,
        name: "landmark_generation",
        weight_key: "landmark_generation",
        fitted: true,
        colour: [140, 86, 75],
    },
    TermSpec {
        term: Term::LandmarkConsistency,
        name: "landmark_consistency",
        weight_key: "landmark_consistency",
        fitted: false,
        colour: [227, 119, 194],
    },
    TermSpec {
        term: Term::Residual,
        name: "residual",
        weight_key: "residual",
        fitted: true,
        colour: [127, 127, 127],
    },
    TermSpec {
        term: Term::NeutralDeformation,
        name: "neutral_deformation",
        weight_key: "neutral_deformation",
        fitted: false,
        colour: [188, 189, 34],
    },
];

/// The terms' names, in the order of [`Term::ALL`] (the keys of `metrics.jsonl`).
pub const TERM_NAMES: [&str; TERM_COUNT] = {
    let mut names = [""; TERM_COUNT];
    let mut i = 0;
    while i < TERM_COUNT {
        names[i] = TERM_TABLE[i].name;
        i += 1;
    }
    names
};

/// The weight keys, each once, in the table's order.
pub fn weight_keys() -> Vec<&'static str> {
    keys_of(TERM_TABLE.iter())
}

/// The weight keys of the terms a fit weighs ([`TermSpec::fitted`]), each once, in the table's
/// order.
pub fn fitted_weight_keys() -> Vec<&'static str> {
    keys_of(TERM_TABLE.iter().filter(|s| s.fitted))
}

/// The weight keys of `specs`, each once, in their order.
fn keys_of<'a>(specs: impl Iterator<Item = &'a TermSpec>) -> Vec<&'static str> {
    let mut keys: Vec<&'static str> = vec![];
    for spec in specs {
        if !keys.contains(&spec.weight_key) {
            keys.push(spec.weight_key);
        }
    }
    keys
}

impl Term {
    /// Every term, in order.
    pub const ALL: [Term; TERM_COUNT] = {
        let mut all = [Term::Sdf; TERM_COUNT];
        let mut i = 0;
        while i < TERM_COUNT {
            all[i] = TERM_TABLE[i].term;
            i += 1;
        }
        all
    };

    /// Its position in [`Term::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Its entry of [`TERM_TABLE`].
    pub fn spec(self) -> &'static TermSpec {
        &TERM_TABLE[self.index()]
    }

    /// Its name (snake case, as in `metrics.jsonl`).
    pub fn name(self) -> &'static str {
        self.spec().name
    }

    /// Its lambda in `w` (both eikonal terms share one).
    pub fn weight(self, w: &LossWeights) -> f64 {
        w.get(self.spec().weight_key)
            .expect("every term's weight key is a field of LossWeights")
    }
}

impl LossWeights {
    /// The weight of key `key` (a [`TermSpec::weight_key`]); `None` for a key it has not.
    pub fn get(&self, key: &str) -> Option<f64> {
        Some(match key {
            "sdf" => self.sdf,
            "normal" => self.normal,
            "eikonal" => self.eikonal,
            "embedding" => self.embedding,
            "landmark_generation" => self.landmark_generation,
            "landmark_consistency" => self.landmark_consistency,
            "residual" => self.residual,
            "neutral_deformation" => self.neutral_deformation,
            _ => return None,
        })
    }

    /// Sets the weight of key `key`; `false` for a key it has not.
    pub fn set(&mut self, key: &str, value: f64) -> bool {
        let field = match key {
            "sdf" => &mut self.sdf,
            "normal" => &mut self.normal,
            "eikonal" => &mut self.eikonal,
            "embedding" => &mut self.embedding,
            "landmark_generation" => &mut self.landmark_generation,
            "landmark_consistency" => &mut self.landmark_consistency,
            "residual" => &mut self.residual,
            "neutral_deformation" => &mut self.neutral_deformation,
            _ => return false,
        };
        *field = value;
        true
    }

    /// Every weight by its key, in the table's order.
    pub fn by_key(&self) -> Vec<(&'static str, f64)> {
        weight_keys()
            .into_iter()
            .map(|k| (k, self.get(k).expect("a field per weight key")))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_term_table_is_in_term_order_and_each_entry_its_own() {
        for (i, spec) in TERM_TABLE.iter().enumerate() {
            assert_eq!(spec.term.index(), i, "{} out of order", spec.name);
            assert_eq!(Term::ALL[i], spec.term);
            assert_eq!(TERM_NAMES[i], spec.name);
        }
        let mut names = TERM_NAMES.to_vec();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), TERM_COUNT, "a name per term");
        let mut colours: Vec<[u8; 3]> = TERM_TABLE.iter().map(|s| s.colour).collect();
        colours.push([0, 0, 0]); // the total's
        colours.sort();
        colours.dedup();
        assert_eq!(
            colours.len(),
            TERM_COUNT + 1,
            "a colour per term, none the total's"
        );
    }

    #[test]
    fn every_weight_key_is_a_field_of_the_weights_and_every_field_a_key() {
        let fields = serde_json::to_value(LossWeights::default()).unwrap();
        let mut fields: Vec<String> = fields.as_object().unwrap().keys().cloned().collect();
        let mut keys: Vec<String> = weight_keys().iter().map(|k| k.to_string()).collect();
        fields.sort();
        keys.sort();
        assert_eq!(fields, keys);
        // get and set reach the field of each key, and no other.
        for (n, key) in weight_keys().into_iter().enumerate() {
            let mut w = LossWeights::default();
            assert!(w.set(key, 1000.0 + n as f64));
            for (other, v) in w.by_key() {
                let default = LossWeights::default().get(other).unwrap();
                let expected = if other == key {
                    1000.0 + n as f64
                } else {
                    default
                };
                assert_eq!(v, expected, "{key} set, {other} read");
            }
            let json = serde_json::to_value(&w).unwrap();
            assert_eq!(json[key], 1000.0 + n as f64, "{key} is not its field");
        }
        assert!(!LossWeights::default().set("landmark", 1.0));
        assert_eq!(LossWeights::default().get("landmark"), None);
        // Each term's lambda is its key's weight: both eikonal terms share one.
        let w = LossWeights {
            eikonal: 7.0,
            ..LossWeights::default()
        };
        assert_eq!(Term::Eikonal.weight(&w), 7.0);
        assert_eq!(Term::EikonalCanonical.weight(&w), 7.0);
    }
}
