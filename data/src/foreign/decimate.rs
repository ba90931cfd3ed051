//! Decimation: another, coarser triangulation of the same surface, as another rig's mesher
//! makes it: an even subset of the vertices a frontal rig sees, re-triangulated by Delaunay
//! on the face frame's x-y.
use super::frame::FaceFrame;
use super::used_vertices;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::hidden::hidden_vertices;
use crate::preprocess::retriangulate::retriangulate;
use glam::DVec3;
use imface_geometry::TriMesh;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// About `target` of the input's own vertices, spread evenly over the surface seen from the
/// front, re-triangulated on the normalised frame's x-y over the input's footprint. The
/// result keeps the input's vertex list (and attributes); only its triangles are new.
pub(super) fn decimated(
    mesh: &TriMesh,
    target: usize,
    frame: &FaceFrame,
    cfg: &PreprocessConfig,
    rng: &mut ChaCha8Rng,
) -> std::result::Result<TriMesh, String> {
    let mut normalised = mesh.clone();
    normalised.map_vertices(|p| frame.to_normalised.apply(p));
    let candidates = front_facing_vertices(&normalised, cfg);
    let kept = farthest_point_thinning(&mesh.vertices, &candidates, target, rng);
    let sites = TriMesh::new(
        kept.iter().map(|&i| normalised.vertices[i]).collect(),
        Vec::new(),
    );
    // The first pass has no edges to measure, so its long-edge test is off; the second
    // measures the first's median edge and drops the slivers across openings.
    let (first, _) = retriangulate(&sites, &normalised, &cfg.retriangulate)?;
    let (second, _) = retriangulate(&first, &normalised, &cfg.retriangulate)?;
    let input_index: HashMap<[u64; 3], u32> = kept
        .iter()
        .map(|&i| (position_key(normalised.vertices[i]), i as u32))
        .collect();
    let mut out = mesh.clone();
    out.triangles = second
        .triangles
        .iter()
        .map(|t| t.map(|v| input_index[&position_key(second.vertices[v as usize])]))
        .collect();
    Ok(out)
}

/// The used vertices that no other part of the surface hides from +z (the surface a
/// frontal rig sees), as indices.
fn front_facing_vertices(normalised: &TriMesh, cfg: &PreprocessConfig) -> Vec<usize> {
    let hidden = hidden_vertices(normalised, &cfg.hidden);
    used_vertices(normalised)
        .iter()
        .zip(&hidden)
        .enumerate()
        .filter(|(_, (used, hidden))| **used && !**hidden)
        .map(|(i, _)| i)
        .collect()
}

/// A point's exact bit pattern, to find a copied vertex again.
pub(super) fn position_key(p: DVec3) -> [u64; 3] {
    p.to_array().map(f64::to_bits)
}

/// `target` of the `candidates` (indices into `points`), each in turn the one farthest from
/// those already taken, starting from a random one: an even spread, denser nowhere.
fn farthest_point_thinning(
    points: &[DVec3],
    candidates: &[usize],
    target: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    if target >= candidates.len() {
        return candidates.to_vec();
    }
    let mut nearest_taken = vec![f64::INFINITY; candidates.len()];
    let mut kept = Vec::with_capacity(target);
    let mut next = rng.random_range(0..candidates.len());
    while kept.len() < target {
        let taken = points[candidates[next]];
        kept.push(candidates[next]);
        let mut farthest = (next, -1.0);
        for (k, (&c, nearest)) in candidates.iter().zip(&mut nearest_taken).enumerate() {
            *nearest = nearest.min(points[c].distance_squared(taken));
            if *nearest > farthest.1 {
                farthest = (k, *nearest);
            }
        }
        next = farthest.0;
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::super::test_face::{face_z, foreign, in_mouth_opening, keys, test_face, used_input};
    use super::super::{Variant, make_foreign};
    use super::*;
    use std::path::Path;

    #[test]
    fn decimate_thins_only_the_surface_seen_from_the_front() {
        // A sheet 30 mm under the right cheek, hidden by it from +z.
        let (face, landmarks) = test_face();
        let under = TriMesh::height_field([-60.0, -30.0], [-20.0, 10.0], [32; 2], |x, y| {
            face_z(x, y) - 30.0
        });
        let offset = face.vertices.len() as u32;
        let mut mesh = face.clone();
        mesh.vertices.extend(&under.vertices);
        mesh.triangles
            .extend(under.triangles.iter().map(|t| t.map(|v| v + offset)));
        let variant = Variant::Decimate { vertices: 4000 };
        let (out, _) = make_foreign(&mesh, &landmarks, &variant, 0, Path::new("s")).unwrap();
        let face_keys = keys(&face);
        assert!(
            out.vertices
                .iter()
                .all(|p| face_keys.contains(&position_key(*p)))
        );
        let n = out.vertices.len() as f64;
        assert!((n / 4000.0 - 1.0).abs() < 0.15, "{n} vertices");
    }

    #[test]
    fn decimate_keeps_about_the_target_of_the_input_vertices_over_its_footprint() {
        let input = used_input();
        let target = 4000;
        let (out, _) = foreign(&Variant::Decimate { vertices: target }, 1);
        let n = out.vertices.len() as f64;
        assert!((n / target as f64 - 1.0).abs() < 0.15, "{n} vertices");
        let input_keys = keys(&input);
        assert!(
            out.vertices
                .iter()
                .all(|p| input_keys.contains(&position_key(*p)))
        );
        for t in 0..out.triangles.len() {
            let c = out.corners(t).iter().sum::<DVec3>() / 3.0;
            assert!(
                !in_mouth_opening(c.x, c.y),
                "triangle {t} over the mouth at {c}"
            );
            assert!(
                (c.z - face_z(c.x, c.y)).abs() < 1.0,
                "triangle {t} off the surface at {c}"
            );
            assert!(out.face_normal(t).z > 0.0, "triangle {t} faces away");
        }
        let covered = out.area() / input.area();
        assert!(covered > 0.9 && covered <= 1.0, "covers {covered}");
        // Evenly spread: no two kept vertices closer than half the spacing of an even grid.
        let spacing = (input.area() / target as f64).sqrt();
        let closest = out
            .vertices
            .iter()
            .enumerate()
            .flat_map(|(i, p)| out.vertices[i + 1..].iter().map(move |q| p.distance(*q)))
            .fold(f64::INFINITY, f64::min);
        assert!(
            closest > 0.5 * spacing,
            "closest pair {closest} mm, spacing {spacing}"
        );
    }
}
