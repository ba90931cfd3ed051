//! Where a scan has data: the support of a scan, for points in its frame.
//!
//! A point is *supported* by a scan when the scan says something about the surface near it:
//! for a mesh, its closest point on the scan lies inside the surface, not on the outline nor
//! on the rim of an opening (the rule of [`crate::openings`], Turk and Levoy's, that the
//! evaluation leaves such points out by); for a point cloud, which has no boundary, it lies
//! within a margin of some point of the cloud.
//!
//! Fitting uses it twice. A free-space sample whose closest scan point is on a boundary has a
//! sign that says nothing about the face (its distance vector points at the scan's edge, and
//! the front/back sign rule then invents a brim that goes on from the edge: the "hood" a narrow
//! crop grows), so such samples do not constrain the fitted surface. And a fitted mesh's
//! vertices are marked observed or completed by the same rule, for the outputs that say which
//! part of a fitted face the scan saw.
use crate::TriMesh;
use crate::openings::{Closest, Openings};
use crate::partitioning::nearest::KdTree;
use glam::DVec3;
use rayon::prelude::*;

/// A scan's surface, prepared for support queries.
pub enum Support {
    /// A mesh: supported where the closest point is inside the surface.
    Mesh(Openings),
    /// A point cloud: supported within `margin` (the cloud's units) of a point.
    Cloud {
        /// The cloud's points.
        tree: KdTree,
        /// The largest distance to the cloud that still counts as supported.
        margin: f64,
    },
}

impl std::fmt::Debug for Support {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Mesh(o) => write!(f, "Support::Mesh({} openings)", o.count()),
            Self::Cloud { tree, margin } => {
                write!(f, "Support::Cloud({} points, margin {margin})", tree.len())
            }
        }
    }
}

/// Where one point stands against a scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Located {
    /// Distance to the scan (its surface, or its nearest point for a cloud).
    pub distance: f64,
    /// Whether the scan has data about the surface there (see [`Support`]).
    pub supported: bool,
}

impl Support {
    /// The support of a scan mesh.
    pub fn of_mesh(mesh: &TriMesh) -> Self {
        Self::Mesh(Openings::of(mesh))
    }

    /// The support of a point cloud, `margin` in its units.
    pub fn of_cloud(points: &[DVec3], margin: f64) -> Self {
        Self::Cloud {
            tree: KdTree::new(points),
            margin,
        }
    }

    /// Where `p` stands; `None` for an empty scan or a non-finite point.
    pub fn locate(&self, p: DVec3) -> Option<Located> {
        match self {
            Self::Mesh(o) => o.locate(p).map(|(c, distance)| Located {
                distance,
                supported: c == Closest::Surface,
            }),
            Self::Cloud { tree, margin } => tree.nearest(p).map(|n| {
                let distance = n.distance_squared.sqrt();
                Located {
                    distance,
                    supported: distance <= *margin,
                }
            }),
        }
    }

    /// Whether the scan has data about the surface near `p` (false for an empty scan).
    pub fn supports(&self, p: DVec3) -> bool {
        self.locate(p).is_some_and(|l| l.supported)
    }

    /// [`Support::locate`] of many points, in parallel.
    pub fn locate_each(&self, points: &[DVec3]) -> Vec<Option<Located>> {
        points.par_iter().map(|p| self.locate(*p)).collect()
    }
}

/// The triangles of `mesh` whose three vertices `keep` marks, with the vertices they use (and
/// their normals and colours) renumbered in order: the observed part of a fitted face.
pub fn sub_mesh(mesh: &TriMesh, keep: &[bool]) -> TriMesh {
    assert_eq!(keep.len(), mesh.vertices.len(), "one flag per vertex");
    let triangles: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .filter(|t| t.iter().all(|&v| keep[v as usize]))
        .copied()
        .collect();
    let mut used = vec![false; mesh.vertices.len()];
    for t in &triangles {
        for &v in t {
            used[v as usize] = true;
        }
    }
    let mut index = vec![u32::MAX; mesh.vertices.len()];
    let mut next = 0u32;
    for (i, u) in used.iter().enumerate() {
        if *u {
            index[i] = next;
            next += 1;
        }
    }
    let pick = |i: usize| used[i];
    let vertices = (0..mesh.vertices.len())
        .filter(|&i| pick(i))
        .map(|i| mesh.vertices[i])
        .collect();
    let mut out = TriMesh::new(
        vertices,
        triangles
            .iter()
            .map(|t| t.map(|v| index[v as usize]))
            .collect(),
    );
    out.normals = mesh
        .normals
        .as_ref()
        .map(|n| (0..n.len()).filter(|&i| pick(i)).map(|i| n[i]).collect());
    out.colors = mesh
        .colors
        .as_ref()
        .map(|c| (0..c.len()).filter(|&i| pick(i)).map(|i| c[i]).collect());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plane z = 0 over [-1, 1]^2 with the square hole [-0.2, 0.2]^2 cut out of it.
    fn holed_plane() -> TriMesh {
        let mut m = TriMesh::height_field([-1.0, -1.0], [1.0, 1.0], [20, 20], |_, _| 0.0);
        let v = m.vertices.clone();
        m.triangles.retain(|t| {
            let c = t.iter().map(|&i| v[i as usize]).sum::<DVec3>() / 3.0;
            c.x.abs() > 0.2 || c.y.abs() > 0.2
        });
        m
    }

    #[test]
    fn a_mesh_supports_points_over_its_surface_only() {
        let s = Support::of_mesh(&holed_plane());
        // Over the surface, at any height: supported, the distance is the height.
        let l = s.locate(DVec3::new(0.6, -0.5, 0.3)).unwrap();
        assert!(l.supported && (l.distance - 0.3).abs() < 1e-12, "{l:?}");
        assert!(s.supports(DVec3::new(-0.7, 0.7, -0.05)));
        // Over the hole and past the outline: not, however close.
        assert!(!s.supports(DVec3::new(0.0, 0.0, 0.01)));
        assert!(!s.supports(DVec3::new(1.2, 0.0, 0.0)));
        let past = s.locate(DVec3::new(1.3, 0.0, 0.4)).unwrap();
        assert!(
            !past.supported && (past.distance - 0.5).abs() < 1e-12,
            "{past:?}"
        );
        assert!(
            Support::of_mesh(&TriMesh::default())
                .locate(DVec3::ZERO)
                .is_none()
        );
    }

    #[test]
    fn a_cloud_supports_points_within_its_margin() {
        let cloud: Vec<DVec3> = (0..11)
            .map(|i| DVec3::new(i as f64 * 0.1, 0.0, 0.0))
            .collect();
        let s = Support::of_cloud(&cloud, 0.05);
        assert!(s.supports(DVec3::new(0.54, 0.0, 0.0)));
        assert!(s.supports(DVec3::new(0.3, 0.049, 0.0)));
        assert!(!s.supports(DVec3::new(0.3, 0.051, 0.0)));
        let l = s.locate(DVec3::new(1.5, 0.0, 0.0)).unwrap();
        assert!(!l.supported && (l.distance - 0.5).abs() < 1e-12);
        let each = s.locate_each(&[DVec3::ZERO, DVec3::splat(2.0)]);
        assert!(each[0].unwrap().supported && !each[1].unwrap().supported);
    }

    #[test]
    fn a_sub_mesh_keeps_the_marked_triangles_and_renumbers_their_vertices() {
        let mut m = TriMesh::height_field([0.0, 0.0], [1.0, 1.0], [2, 1], |x, _| x);
        m.colors = Some((0..m.vertices.len()).map(|i| [i as u8, 0, 0]).collect());
        // Vertices 0..=2 along y = 0, 3..=5 along y = 1; the left cell's two triangles use
        // 0, 1, 3, 4 only.
        let keep = [true, true, false, true, true, false];
        let sub = sub_mesh(&m, &keep);
        assert_eq!(sub.triangles.len(), 2);
        assert_eq!(sub.vertices.len(), 4);
        assert_eq!(sub.vertices[2], m.vertices[3]);
        assert_eq!(sub.colors.as_ref().unwrap()[2], [3, 0, 0]);
        let area = |t: &TriMesh| -> f64 {
            t.triangles
                .iter()
                .map(|tri| {
                    let [a, b, c] = tri.map(|i| t.vertices[i as usize]);
                    (b - a).cross(c - a).length() / 2.0
                })
                .sum()
        };
        // The left cell, a 0.5 x 1 rectangle tilted by 45 degrees: 0.5 sqrt 2.
        assert!((area(&sub) - 0.5 * 2f64.sqrt()).abs() < 1e-12);
        assert!(sub_mesh(&m, &[false; 6]).triangles.is_empty());
    }
}
