//! Property tests: random meshes written with the project's OBJ and PLY writers read back as
//! written, and random (or randomly damaged) bytes into every parser of user files return a
//! value or an error, never a panic. The coverage-guided fuzz targets (fuzz/, `fuzz/run`) go
//! much further; these are their cheap stand-in in the normal test run.
use glam::DVec3;
use imface_data::expressions::ExpressionTable;
use imface_data::io::{npy, obj, ply};
use imface_data::landmarks::Landmarks;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::sources::{generic::parse_manifest, ict_synth::SynthManifest};
use imface_geometry::TriMesh;
use proptest::prelude::*;
use std::path::Path;

/// A coordinate the writers can represent: any finite f32 (both write f32), drawn from every
/// magnitude (subnormal to f32::MAX) as well as from ordinary scan sizes.
fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        (-1000.0f64..1000.0),
        any::<f32>()
            .prop_filter("finite", |x| x.is_finite())
            .prop_map(f64::from),
        Just(0.0),
        Just(-0.0),
        Just(f64::from(f32::MAX)),
        Just(f64::from(f32::MIN_POSITIVE)),
        Just(1e-45),
    ]
}

fn point() -> impl Strategy<Value = DVec3> {
    [coordinate(), coordinate(), coordinate()].prop_map(DVec3::from)
}

/// A mesh of 1-40 vertices, up to 60 triangles over them (degenerate ones included), and
/// optional normals and colours.
fn mesh() -> impl Strategy<Value = TriMesh> {
    (1usize..40).prop_flat_map(|n| {
        let index = 0..n as u32;
        (
            prop::collection::vec(point(), n),
            prop::collection::vec([index.clone(), index.clone(), index], 0..60),
            prop::option::of(prop::collection::vec(point(), n)),
            prop::option::of(prop::collection::vec(any::<[u8; 3]>(), n)),
        )
            .prop_map(|(vertices, triangles, normals, colors)| TriMesh {
                vertices,
                triangles,
                normals,
                colors,
            })
    })
}

/// What both writers keep of a coordinate: its f32 value.
fn as_f32(v: &[DVec3]) -> Vec<[f32; 3]> {
    v.iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect()
}

const PATH: &str = "prop-input";

proptest! {
    /// OBJ is text: each coordinate is written as the shortest decimal that reads back as the
    /// same f32, so the read-back positions equal the written ones exactly at f32 precision.
    /// Colours (written with 4 decimals of c/255) come back exactly; normals (`vn` lines) are
    /// not read by `parse_obj`.
    #[test]
    fn obj_round_trips_positions_faces_and_colours(m in mesh()) {
        let back = obj::parse_obj(&obj::obj_text(&m), Path::new(PATH)).unwrap();
        prop_assert_eq!(as_f32(&back.vertices), as_f32(&m.vertices));
        prop_assert_eq!(&back.triangles, &m.triangles);
        prop_assert_eq!(&back.colors, &m.colors);
        prop_assert_eq!(back.normals, None);
    }

    /// Binary PLY stores f32 positions and normals, u8 colours and i32 indices: the mesh comes
    /// back as written, positions and normals rounded to f32.
    #[test]
    fn ply_round_trips_the_whole_mesh(m in mesh()) {
        let back = ply::parse_ply(&ply::ply_bytes(&m), Path::new(PATH)).unwrap();
        prop_assert_eq!(as_f32(&back.vertices), as_f32(&m.vertices));
        prop_assert_eq!(&back.triangles, &m.triangles);
        prop_assert_eq!(&back.colors, &m.colors);
        prop_assert_eq!(back.normals.as_deref().map(as_f32), m.normals.as_deref().map(as_f32));
    }

    #[test]
    fn npy_round_trips_any_f32_array(rows in 0usize..20, cols in 0usize..8, seed in any::<u64>()) {
        let data: Vec<f32> = (0..rows * cols)
            .map(|i| f32::from_bits((seed.rotate_left(i as u32 % 64) as u32) ^ i as u32))
            .collect();
        let a = npy::Array2 { rows, cols, data };
        let back = npy::parse_npy(&npy::npy_bytes(&a), Path::new(PATH)).unwrap();
        prop_assert_eq!(back.rows, rows);
        prop_assert_eq!(back.cols, cols);
        // Bit for bit: NaN payloads too.
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(&back.data), bits(&a.data));
    }

    #[test]
    fn landmark_coordinates_round_trip(points in prop::sample::select(vec![5usize, 68])
        .prop_flat_map(|n| prop::collection::vec(point(), n)))
    {
        let lm = Landmarks(points);
        prop_assert_eq!(Landmarks::parse_coordinates(&lm.to_text(), Path::new(PATH)).unwrap(), lm);
    }

    /// Random bytes: every parser returns, and an accepted mesh is consistent.
    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        every_parser(&bytes);
    }

    /// Valid files with a few bytes overwritten and maybe cut short, which gets past the magic
    /// and headers far more often than random bytes do.
    #[test]
    fn damaged_files_never_panic(
        m in mesh(),
        which in 0usize..4,
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let mut bytes = match which {
            0 => obj::obj_text(&m).into_bytes(),
            1 => ply::ply_bytes(&m),
            2 => npy::npy_bytes(&npy::Array2::new(m.vertices.len(), 3,
                as_f32(&m.vertices).concat())),
            _ => Landmarks(m.vertices.iter().copied().cycle().take(5).collect()).to_text().into_bytes(),
        };
        for (at, b) in edits {
            let i = at.index(bytes.len());
            bytes[i] = b;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len() + 1));
        }
        every_parser(&bytes);
    }
}

/// Feeds `bytes` to every parser of user files, as the fuzz targets do.
fn every_parser(bytes: &[u8]) {
    let path = Path::new(PATH);
    let text = String::from_utf8_lossy(bytes);
    for m in [obj::parse_obj(&text, path), ply::parse_ply(bytes, path)]
        .into_iter()
        .flatten()
    {
        let n = m.vertices.len();
        assert!(m.triangles.iter().flatten().all(|&i| (i as usize) < n));
        assert!(m.normals.as_ref().is_none_or(|v| v.len() == n));
        assert!(m.colors.as_ref().is_none_or(|v| v.len() == n));
    }
    if let Ok(a) = npy::parse_npy(bytes, path) {
        assert_eq!(a.data.len(), a.rows * a.cols);
    }
    let _ = Landmarks::parse_coordinates(&text, path);
    let _ = Landmarks::parse_indices(&text, path);
    let _ = PreprocessConfig::parse(&text, path);
    let _ = ExpressionTable::parse(&text, path);
    let _ = SynthManifest::parse(&text, path);
    // A directory that does not exist: rows fail the mesh-existence check, which is the point
    // here (the fuzz target has one with meshes in it).
    let _ = parse_manifest(&text, Path::new("/nonexistent-prop-dir"), path);
}
