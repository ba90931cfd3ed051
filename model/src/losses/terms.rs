//! The loss terms as data: [`Term`] and [`TERM_TABLE`], which declares each term once (its
//! name, its weight's key and default lambda, whether a fit weighs it, its plot colour); the
//! key lists derived from it ([`WEIGHT_KEYS`], [`FITTED_WEIGHT_KEYS`]); and the lambdas
//! [`LossWeights`], one per key, read and written by key. Adding a term is its variant, its
//! entry here and its formula in [`scan_terms`](super::scan_terms) (whose match over the terms
//! the compiler holds complete): the weights, both configs' validation, the fit's weights and
//! the loss plot follow from the table. The formulas are in the parent module.
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::collections::BTreeMap;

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
pub const TERM_COUNT: usize = TERM_TABLE.len();

/// What there is to know about a loss term besides its formula.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TermSpec {
    /// The term.
    pub term: Term,
    /// Its name: in `metrics.jsonl`, `fit.json` and the loss plot.
    pub name: &'static str,
    /// The key of its weight, in a train config's `[losses]` and, for the terms a fit weighs,
    /// in a fit config's `[weights]`; terms may share one (the two eikonal terms do).
    pub weight_key: &'static str,
    /// Its lambda by default (the paper's, or the authors' code's where the paper is silent);
    /// the same in every entry of a shared key.
    pub default_weight: f64,
    /// Whether a fit weighs it (the others concern the network, not the codes: a fit leaves
    /// them out).
    pub fitted: bool,
    /// Its colour in the loss plot (after the total's black; the tab10 palette).
    pub colour: [u8; 3],
}

/// Every term, once, in the order they are logged, plotted and stacked ([`Term::index`]).
pub const TERM_TABLE: [TermSpec; 9] = [
    TermSpec {
        term: Term::Sdf,
        name: "sdf",
        weight_key: "sdf",
        default_weight: 3e3,
        fitted: true,
        colour: [31, 119, 180],
    },
    TermSpec {
        term: Term::Normal,
        name: "normal",
        weight_key: "normal",
        default_weight: 1e2,
        fitted: true,
        colour: [255, 127, 14],
    },
    TermSpec {
        term: Term::Eikonal,
        name: "eikonal",
        weight_key: "eikonal",
        default_weight: 5e1,
        fitted: true,
        colour: [44, 160, 44],
    },
    TermSpec {
        term: Term::EikonalCanonical,
        name: "eikonal_canonical",
        weight_key: "eikonal",
        default_weight: 5e1,
        fitted: true,
        colour: [214, 39, 40],
    },
    TermSpec {
        term: Term::Embedding,
        name: "embedding",
        weight_key: "embedding",
        default_weight: 1e6,
        fitted: true,
        colour: [148, 103, 189],
    },
    TermSpec {
        term: Term::LandmarkGeneration,
        name: "landmark_generation",
        weight_key: "landmark_generation",
        default_weight: 1e2,
        fitted: true,
        colour: [140, 86, 75],
    },
    TermSpec {
        term: Term::LandmarkConsistency,
        name: "landmark_consistency",
        weight_key: "landmark_consistency",
        default_weight: 1e2,
        fitted: false,
        colour: [227, 119, 194],
    },
    TermSpec {
        term: Term::Residual,
        name: "residual",
        weight_key: "residual",
        default_weight: 1e2,
        fitted: true,
        colour: [127, 127, 127],
    },
    // The code's neutral penalty: 0 (off) by default; the code uses 1e4 with
    // `neutral = "penalty"`, and with the bypass the term is exactly zero.
    TermSpec {
        term: Term::NeutralDeformation,
        name: "neutral_deformation",
        weight_key: "neutral_deformation",
        default_weight: 0.0,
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

/// The number of weight keys (terms may share one).
pub const WEIGHT_KEY_COUNT: usize = key_count(false);

/// The number of weight keys of the terms a fit weighs.
pub const FITTED_WEIGHT_KEY_COUNT: usize = key_count(true);

/// The weight keys, each once, in the table's order (the keys of `[losses]`).
pub const WEIGHT_KEYS: [&str; WEIGHT_KEY_COUNT] = keys(false);

/// The weight keys of the terms a fit weighs ([`TermSpec::fitted`]), each once, in the table's
/// order (the keys of a fit config's `[weights]`).
pub const FITTED_WEIGHT_KEYS: [&str; FITTED_WEIGHT_KEY_COUNT] = keys(true);

/// Whether `a == b` (in a constant).
const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// Whether entry `i` is the first (fitted, with `fitted_only`) entry of its weight key.
const fn first_of_its_key(i: usize, fitted_only: bool) -> bool {
    let spec = &TERM_TABLE[i];
    if fitted_only && !spec.fitted {
        return false;
    }
    let mut j = 0;
    while j < i {
        let other = &TERM_TABLE[j];
        if (other.fitted || !fitted_only) && same(other.weight_key, spec.weight_key) {
            return false;
        }
        j += 1;
    }
    true
}

const fn key_count(fitted_only: bool) -> usize {
    let (mut n, mut i) = (0, 0);
    while i < TERM_COUNT {
        if first_of_its_key(i, fitted_only) {
            n += 1;
        }
        i += 1;
    }
    n
}

const fn keys<const N: usize>(fitted_only: bool) -> [&'static str; N] {
    let mut keys = [""; N];
    let (mut n, mut i) = (0, 0);
    while i < TERM_COUNT {
        if first_of_its_key(i, fitted_only) {
            keys[n] = TERM_TABLE[i].weight_key;
            n += 1;
        }
        i += 1;
    }
    keys
}

/// The position of `key` in [`WEIGHT_KEYS`].
fn key_index(key: &str) -> Option<usize> {
    WEIGHT_KEYS.iter().position(|k| *k == key)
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

    /// Its lambda in `w` (terms that share a key share it).
    pub fn weight(self, w: &LossWeights) -> f64 {
        w.values[key_index(self.spec().weight_key).expect("every term's key is a weight key")]
    }
}

/// The lambdas of the paper, one per weight key ([`WEIGHT_KEYS`]); in a config, a table of
/// them by key (`[losses]`), each absent key at its default, an unknown key an error.
#[derive(Clone, Debug, PartialEq)]
pub struct LossWeights {
    values: [f64; WEIGHT_KEY_COUNT],
}

impl Default for LossWeights {
    /// Each key's [`TermSpec::default_weight`].
    fn default() -> Self {
        let mut w = Self::zero();
        for spec in &TERM_TABLE {
            w.set(spec.weight_key, spec.default_weight);
        }
        w
    }
}

impl LossWeights {
    /// Every weight 0.
    pub fn zero() -> Self {
        Self {
            values: [0.0; WEIGHT_KEY_COUNT],
        }
    }

    /// The weight of key `key` (a [`TermSpec::weight_key`]); `None` for a key it has not.
    pub fn get(&self, key: &str) -> Option<f64> {
        key_index(key).map(|i| self.values[i])
    }

    /// Sets the weight of key `key`; `false` for a key it has not.
    pub fn set(&mut self, key: &str, value: f64) -> bool {
        match key_index(key) {
            Some(i) => {
                self.values[i] = value;
                true
            }
            None => false,
        }
    }

    /// These weights with `term`'s key at `value` (and so every term that shares it).
    pub fn with(mut self, term: Term, value: f64) -> Self {
        self.set(term.spec().weight_key, value);
        self
    }

    /// Every weight by its key, in the table's order.
    pub fn by_key(&self) -> Vec<(&'static str, f64)> {
        WEIGHT_KEYS.into_iter().zip(self.values).collect()
    }
}

impl Serialize for LossWeights {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.by_key())
    }
}

impl<'de> Deserialize<'de> for LossWeights {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let given = BTreeMap::<String, f64>::deserialize(d)?;
        let mut w = Self::default();
        for (key, value) in given {
            if !w.set(&key, value) {
                return Err(D::Error::unknown_field(&key, &WEIGHT_KEYS));
            }
        }
        Ok(w)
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
    fn every_weight_key_is_read_written_and_serialised_alone() {
        let json = serde_json::to_value(LossWeights::default()).unwrap();
        let fields: Vec<&String> = json.as_object().unwrap().keys().collect();
        let mut fields: Vec<String> = fields.into_iter().cloned().collect();
        let mut keys: Vec<String> = WEIGHT_KEYS.iter().map(|k| k.to_string()).collect();
        fields.sort();
        keys.sort();
        assert_eq!(fields, keys);
        // get and set reach the weight of each key, and no other.
        for (n, key) in WEIGHT_KEYS.into_iter().enumerate() {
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
            assert_eq!(json[key], 1000.0 + n as f64, "{key} is not its entry");
            let back: LossWeights = serde_json::from_value(json).unwrap();
            assert_eq!(back, w, "{key} does not read back");
        }
        assert!(!LossWeights::default().set("landmark", 1.0));
        assert_eq!(LossWeights::default().get("landmark"), None);
        // Each term's lambda is its key's weight: both eikonal terms share one.
        let w = LossWeights::default().with(Term::Eikonal, 7.0);
        assert_eq!(Term::Eikonal.weight(&w), 7.0);
        assert_eq!(Term::EikonalCanonical.weight(&w), 7.0);
        assert_eq!(Term::Sdf.weight(&w), 3e3);
    }

    #[test]
    fn the_defaults_are_the_tables_and_a_shared_key_agrees_in_every_entry() {
        let w = LossWeights::default();
        for spec in &TERM_TABLE {
            assert_eq!(spec.term.weight(&w), spec.default_weight, "{}", spec.name);
            for other in TERM_TABLE
                .iter()
                .filter(|o| o.weight_key == spec.weight_key)
            {
                assert_eq!(
                    other.default_weight, spec.default_weight,
                    "{}",
                    spec.weight_key
                );
                assert_eq!(other.fitted, spec.fitted, "{}", spec.weight_key);
            }
        }
        assert_eq!(
            WEIGHT_KEYS.len(),
            TERM_COUNT - 1,
            "the eikonal terms share a key"
        );
        let fitted: Vec<&str> = TERM_TABLE
            .iter()
            .filter(|s| s.fitted && s.term != Term::EikonalCanonical)
            .map(|s| s.weight_key)
            .collect();
        assert_eq!(FITTED_WEIGHT_KEYS.to_vec(), fitted);
    }

    #[test]
    fn a_config_table_of_weights_defaults_what_it_leaves_out_and_names_an_unknown_key() {
        let w: LossWeights = toml::from_str("sdf = 10\nresidual = 0.5\n").unwrap();
        assert_eq!(w.get("sdf"), Some(10.0));
        assert_eq!(w.get("residual"), Some(0.5));
        assert_eq!(w.get("normal"), LossWeights::default().get("normal"));
        let e = toml::from_str::<LossWeights>("sdf = 1\nsdf_weight = 2\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `sdf_weight`"), "{e}");
        assert!(
            e.contains("`neutral_deformation`"),
            "the keys are listed: {e}"
        );
        let e = toml::from_str::<LossWeights>("sdf = \"a lot\"\n").unwrap_err();
        assert!(e.to_string().contains("sdf"), "{e}");
    }
}
