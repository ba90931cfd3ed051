//! Dense correspondence through the template space (paper Sec. 4.3): both
//! faces are meshed, every vertex is carried to the template by its own
//! warps, p'' = I(E(p)), and each vertex of B takes its nearest template
//! neighbour among A's vertices. A pattern painted on A is then transferred
//! to B: where it lands shows what the model thinks is the same point of the
//! face (a checkerboard for local detail, coloured left to right so that a
//! mirrored match would show).
//!
//! Each face is meshed and warped by its own network: two networks refined from one model
//! (`imface fit`'s default refinement, each scan's generated weights its own) share the template, so their
//! faces correspond through it as two faces of one network do.
use crate::codes::FaceCodes;
use crate::edit::{Face, ensure_one_model};
use crate::face_mesh::mesh_face;
use crate::trained::TrainedModel;
use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::meshing::MeshOptions;
use imface_geometry::partitioning::nearest::KdTree;
use imface_geometry::picture::colormap::viridis;
use imface_model::parallel::template_many;
use imface_run::error::{Result, bail};
use rayon::prelude::*;

/// Points per warp evaluation.
const CHUNK: usize = 16_384;

/// Two meshed faces and the match of B's vertices to A's through the template space.
pub struct Correspondence {
    /// A, painted with the pattern.
    pub a: TriMesh,
    /// B, with the colours of its corresponding points on A.
    pub b: TriMesh,
    /// For each vertex of B, its corresponding vertex of A.
    pub b_to_a: Vec<u32>,
    /// The template-space distance of each match (model units).
    pub template_distance: Vec<f64>,
}

/// The painted pattern: squares of `square` units on A's x-y plane, their
/// hue running from the face's right (x < 0) to its left.
pub fn pattern(p: DVec3, square: f64) -> [u8; 3] {
    let hue = viridis(((p.x + 1.0) / 2.0).clamp(0.0, 1.0));
    let cell = (p.x / square).floor() as i64 + (p.y / square).floor() as i64;
    if cell.rem_euclid(2) == 0 {
        hue
    } else {
        hue.map(|c| (c as f64 * 0.35) as u8)
    }
}

/// Each vertex's template point p''.
pub fn to_template(model: &TrainedModel, codes: &FaceCodes, mesh: &TriMesh) -> Vec<DVec3> {
    let cond = model.condition(&[codes]);
    let points: Vec<[f32; 3]> = mesh
        .vertices
        .iter()
        .map(|v| [v.x as f32, v.y as f32, v.z as f32])
        .collect();
    template_many(&model.net, &cond, &points, CHUNK, &model.device)
        .into_iter()
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect()
}

/// Matches B's vertices to A's in the template space.
pub fn match_vertices(template_a: &[DVec3], template_b: &[DVec3]) -> (Vec<u32>, Vec<f64>) {
    let tree = KdTree::new(template_a);
    template_b
        .par_iter()
        .map(|q| {
            let n = tree.nearest(*q).expect("A has vertices");
            (n.index as u32, n.distance_squared.sqrt())
        })
        .unzip()
}

/// Meshes A and B, each with its own network (two of one model), and transfers `pattern`
/// (squares of `square` units) from A to B.
pub fn correspond(a: Face, b: Face, opts: &MeshOptions, square: f64) -> Result<Correspondence> {
    ensure_one_model(a, b)?;
    let (mut mesh_a, _) = mesh_face(a.model, a.codes, opts)?;
    let (mut mesh_b, _) = mesh_face(b.model, b.codes, opts)?;
    for (m, c) in [(&mesh_a, a.codes), (&mesh_b, b.codes)] {
        if m.vertices.is_empty() {
            bail!(
                "{}: the SDF has no zero crossing in the unit sphere",
                c.name
            );
        }
    }
    let ta = to_template(a.model, a.codes, &mesh_a);
    let tb = to_template(b.model, b.codes, &mesh_b);
    let (b_to_a, template_distance) = match_vertices(&ta, &tb);
    let colors_a: Vec<[u8; 3]> = mesh_a
        .vertices
        .iter()
        .map(|p| pattern(*p, square))
        .collect();
    mesh_b.colors = Some(b_to_a.iter().map(|&i| colors_a[i as usize]).collect());
    mesh_a.colors = Some(colors_a);
    Ok(Correspondence {
        a: mesh_a,
        b: mesh_b,
        b_to_a,
        template_distance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_template_points_match_themselves() {
        let pts: Vec<DVec3> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                DVec3::new(t.sin(), (1.3 * t).cos(), 0.01 * i as f64)
            })
            .collect();
        let (idx, d) = match_vertices(&pts, &pts);
        assert!(idx.iter().enumerate().all(|(i, &j)| i == j as usize));
        assert!(d.iter().all(|&d| d == 0.0));
        // A shifted copy matches the same vertices while the shift is below half the spacing.
        let shifted: Vec<DVec3> = pts.iter().map(|p| *p + DVec3::splat(1e-4)).collect();
        let (idx, d) = match_vertices(&pts, &shifted);
        assert!(idx.iter().enumerate().all(|(i, &j)| i == j as usize));
        assert!(d.iter().all(|&d| (d - 3f64.sqrt() * 1e-4).abs() < 1e-9));
    }

    #[test]
    fn the_pattern_alternates_and_runs_left_to_right() {
        let a = pattern(DVec3::new(0.05, 0.05, 0.0), 0.1);
        assert_ne!(a, pattern(DVec3::new(0.05, 0.15, 0.0), 0.1));
        assert_eq!(a, pattern(DVec3::new(0.05, 0.25, 0.0), 0.1));
        let left = pattern(DVec3::new(-0.85, 0.05, 0.0), 0.1);
        let right = pattern(DVec3::new(0.95, 0.05, 0.0), 0.1);
        assert_ne!(left, right);
    }
}
