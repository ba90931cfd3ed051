//! Which points lie over a scan's surface, and which over its openings or past its outline.
//!
//! A face scan is an open surface: holes at the eyes and the mouth, an outline where the crop
//! and hidden-surface removal cut it. An SDF model closes the holes (its zero level set has to
//! go somewhere between the samples in front of and behind the opening), so a reconstruction's
//! points over a hole are "far" from the scan although the scan has no data there. The paper's
//! ground truth is the pseudo-watertight Delaunay height field, holes bridged, where this
//! question never arises; this project keeps the openings open (`retriangulate` drops the
//! bridging triangles), so the evaluation needs the classic rule of range-scan registration
//! (Turk and Levoy's zippering, 1994): a point whose closest point on the scan lies on the
//! scan's boundary is over no data, and its distance says nothing about the reconstruction.
use crate::TriMesh;
use crate::partitioning::Bvh;
use glam::DVec3;
use std::collections::HashMap;

/// A mesh prepared for "is the closest point of `p` on the boundary?" queries.
pub struct Coverage {
    bvh: Bvh,
    triangles: Vec<[u32; 3]>,
    vertices: Vec<DVec3>,
    /// Per triangle, whether its edge k (corner k to corner k + 1) is a boundary edge.
    boundary_edge: Vec<[bool; 3]>,
    /// Whether a vertex lies on a boundary edge.
    boundary_vertex: Vec<bool>,
}

impl Coverage {
    /// The queries over `mesh` (its BVH and its boundary edges).
    pub fn new(mesh: &TriMesh) -> Self {
        let key = |a: u32, b: u32| (a.min(b), a.max(b));
        let mut uses = HashMap::<(u32, u32), u32>::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *uses.entry(key(t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        let mut boundary_vertex = vec![false; mesh.vertices.len()];
        let boundary_edge = mesh
            .triangles
            .iter()
            .map(|t| {
                std::array::from_fn(|k| {
                    let (a, b) = (t[k], t[(k + 1) % 3]);
                    let open = uses[&key(a, b)] == 1;
                    if open {
                        boundary_vertex[a as usize] = true;
                        boundary_vertex[b as usize] = true;
                    }
                    open
                })
            })
            .collect();
        Self {
            bvh: Bvh::new(mesh),
            triangles: mesh.triangles.clone(),
            vertices: mesh.vertices.clone(),
            boundary_edge,
            boundary_vertex,
        }
    }

    /// Whether `p`'s closest point on the mesh lies inside the surface (not on its boundary):
    /// false for a point over an opening or past the outline, and for any point of an empty
    /// mesh.
    pub fn covers(&self, p: DVec3) -> bool {
        let Some(c) = self.bvh.closest(p) else {
            return false;
        };
        let tri = self.triangles[c.triangle as usize];
        // The projection onto an edge or a corner is exact up to rounding; a relative
        // tolerance keeps a point of the edge's line from being missed by an ulp.
        let tol = 1e-9 * (1.0 + c.point.abs().max_element());
        for k in 0..3 {
            let a = self.vertices[tri[k] as usize];
            if self.boundary_vertex[tri[k] as usize] && c.point.distance(a) <= tol {
                return false;
            }
            let b = self.vertices[tri[(k + 1) % 3] as usize];
            if self.boundary_edge[c.triangle as usize][k]
                && distance_to_segment(c.point, a, b) <= tol
            {
                return false;
            }
        }
        true
    }
}

fn distance_to_segment(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    p.distance(a + t * ab)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit square [0, 1]^2 at z = 0 on a 10 x 10 grid, the cells of [0.4, 0.6]^2 left
    /// out: a square hole in the middle.
    fn holed_square() -> TriMesh {
        let n = 10;
        let vertices = (0..=n)
            .flat_map(|j| (0..=n).map(move |i| DVec3::new(i as f64 / 10.0, j as f64 / 10.0, 0.0)))
            .collect();
        let at = |i: u32, j: u32| i + j * (n + 1);
        let mut triangles = vec![];
        for j in 0..n {
            for i in 0..n {
                if (4..6).contains(&i) && (4..6).contains(&j) {
                    continue;
                }
                triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        TriMesh::new(vertices, triangles)
    }

    #[test]
    fn points_over_the_surface_are_covered_those_over_the_hole_or_outside_are_not() {
        let c = Coverage::new(&holed_square());
        // Above and below the surface, near and far from the hole's rim.
        for p in [
            (0.2, 0.2, 0.3),
            (0.7, 0.3, -0.1),
            (0.39, 0.5, 0.01),
            (0.5, 0.35, 0.2),
        ] {
            assert!(c.covers(DVec3::new(p.0, p.1, p.2)), "{p:?}");
        }
        // Over the hole (closest point on its rim), past the outline, past a corner.
        for p in [
            (0.5, 0.5, 0.0),
            (0.45, 0.55, 0.1),
            (1.5, 0.5, 0.0),
            (0.5, -0.2, 0.3),
            (-1.0, -1.0, 0.0),
        ] {
            assert!(!c.covers(DVec3::new(p.0, p.1, p.2)), "{p:?}");
        }
        assert!(!Coverage::new(&TriMesh::default()).covers(DVec3::ZERO));
    }

    #[test]
    fn a_closed_surface_covers_everything() {
        // A tetrahedron: every edge is shared by two triangles.
        let m = TriMesh::new(
            vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        );
        let c = Coverage::new(&m);
        for p in [
            DVec3::splat(5.0),
            DVec3::new(-3.0, 0.1, 0.2),
            DVec3::splat(0.1),
        ] {
            assert!(c.covers(p), "{p}");
        }
    }
}
