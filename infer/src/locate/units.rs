//! The unit a scan is in, told from the size of the face found in it: a face's size is
//! known to within a few tens of percent, the units people store scans in are a factor of
//! 2.5 or more apart (mm, cm, inches, dm, m), so the found scale picks the unit, and the
//! scan keeps its true size in mm (as the training scans did, aligned without scale). A
//! scale near none of them (a scan in an unusual unit, or a face far from the model's size)
//! is taken as found.
use serde::{Deserialize, Serialize};

/// The units a scan is snapped to: name and millimetres per unit.
pub const UNITS: [(&str, f64); 5] = [
    ("mm", 1.0),
    ("cm", 10.0),
    ("in", 25.4),
    ("dm", 100.0),
    ("m", 1000.0),
];

/// A face within this factor of the model's mean size counts as in a known unit.
pub const SNAP_FACTOR: f64 = 1.25;

/// The unit a scan was read in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    /// `mm`, `cm`, `in`, `dm`, `m`, or `found` (the face's found scale, no unit near it).
    pub name: String,
    /// Millimetres per unit of the scan.
    pub mm_per_unit: f64,
    /// What the face's size alone gave: the mean face's size over the found one's.
    pub found_mm_per_unit: f64,
}

/// The unit whose size is nearest `found` (mm per scan unit, from the face's size), when
/// within [`SNAP_FACTOR`]; else `found` itself.
pub fn snap(found: f64) -> Unit {
    let (name, mm) = UNITS
        .iter()
        .map(|(n, mm)| (*n, *mm))
        .min_by(|a, b| {
            (found / a.1)
                .ln()
                .abs()
                .total_cmp(&(found / b.1).ln().abs())
        })
        .expect("units listed");
    if (found / mm).ln().abs() <= SNAP_FACTOR.ln() {
        Unit {
            name: name.into(),
            mm_per_unit: mm,
            found_mm_per_unit: found,
        }
    } else {
        Unit {
            name: "found".into(),
            mm_per_unit: found,
            found_mm_per_unit: found,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_of_any_size_snap_to_their_unit() {
        // A face 15 % smaller than the mean one, in each unit.
        for (name, mm) in UNITS {
            let u = snap(mm * 0.85);
            assert_eq!(u.name, name);
            assert_eq!(u.mm_per_unit, mm);
            let u = snap(mm * 1.2);
            assert_eq!(u.name, name, "{mm}");
        }
        // Between cm and inches: nearer inches, or too far from both; far from any unit: kept as
        // found.
        assert_eq!(snap(23.0).name, "in");
        assert_eq!(snap(17.0).name, "found");
        let odd = snap(400.0);
        assert_eq!((odd.name.as_str(), odd.mm_per_unit), ("found", 400.0));
        assert_eq!(snap(0.5).name, "found");
    }
}
