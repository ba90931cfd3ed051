//! Which points lie over a scan's openings: the holes at the eyes and the mouth.
//!
//! A face scan is an open surface. An SDF model closes its holes (the sign flips across an
//! opening, so marching cubes puts a surface there), and a reconstruction's points over a
//! hole are "far" from the scan although the scan has no data there. The paper's ground truth
//! is the pseudo-watertight Delaunay height field, holes bridged, where this never arises;
//! this project keeps the openings open (`retriangulate` drops the bridging triangles), so the
//! evaluation uses the rule of range-scan registration (Turk and Levoy's zippering, 1994): a
//! point whose closest point on the scan lies on the rim of a hole is over no data.
//!
//! The rims are the boundary loops other than the outline. The outline (the loop with the
//! longest total length) is not an opening: a reconstruction reaching past it is a face wider
//! or taller than the scan's, and the paper's ground truth ends at its outline too, so the
//! paper's figure and the one with the openings excluded count points there; the evaluation's
//! third figure, within the scan, leaves them out as well ([`Closest::Outline`]). Loops are
//! found by vertex index: a mesh whose seams duplicate vertices (an OBJ split by texture
//! coordinates) would show its seams as rims, which the preprocessed meshes never have.
use crate::TriMesh;
use crate::partitioning::bvh::Bvh;
use glam::DVec3;
use std::collections::HashMap;

/// A scan prepared for "where is the closest point of `p`?" queries.
pub struct Openings {
    bvh: Bvh,
    triangles: Vec<[u32; 3]>,
    vertices: Vec<DVec3>,
    /// Per vertex, the boundary edges that end at it, each with whether it is on the outline.
    boundary_at: Vec<Vec<([u32; 2], bool)>>,
    /// Rims found (boundary loops other than the outline).
    rims: usize,
}

/// Where a point's closest point on a scan lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Closest {
    /// Inside the surface: the point is over data.
    Surface,
    /// On the rim of an opening: the point is over a hole.
    Opening,
    /// On the outline: the point is past the edge of the scan.
    Outline,
}

/// A triangle with a repeated corner has no area and no edges of its own.
fn is_degenerate(t: &[u32; 3]) -> bool {
    t[0] == t[1] || t[1] == t[2] || t[0] == t[2]
}

/// The boundary edges of `mesh` grouped into connected loops (by shared vertices). The
/// edges are counted here rather than by [`TriMesh::boundary_edges`], which counts a
/// degenerate triangle's edges (as a watertightness check should see them) and so would let
/// one lying on a rim edge hide it.
fn boundary_loops(mesh: &TriMesh) -> Vec<Vec<[u32; 2]>> {
    let key = |a: u32, b: u32| [a.min(b), a.max(b)];
    let mut uses = HashMap::<[u32; 2], u32>::new();
    for t in mesh.triangles.iter().filter(|t| !is_degenerate(t)) {
        for k in 0..3 {
            *uses.entry(key(t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    let mut edges: Vec<[u32; 2]> = uses
        .into_iter()
        .filter_map(|(e, n)| (n == 1).then_some(e))
        .collect();
    edges.sort_unstable();
    // Union-find over the edges' vertices.
    let mut parent: HashMap<u32, u32> = HashMap::new();
    fn root(parent: &mut HashMap<u32, u32>, v: u32) -> u32 {
        let mut r = v;
        while let Some(&p) = parent.get(&r) {
            if p == r {
                break;
            }
            r = p;
        }
        parent.insert(v, r);
        r
    }
    for e in &edges {
        for v in e {
            parent.entry(*v).or_insert(*v);
        }
        let (a, b) = (root(&mut parent, e[0]), root(&mut parent, e[1]));
        if a != b {
            parent.insert(a, b);
        }
    }
    let mut loops: HashMap<u32, Vec<[u32; 2]>> = HashMap::new();
    for e in edges {
        let r = root(&mut parent, e[0]);
        loops.entry(r).or_default().push(e);
    }
    let mut loops: Vec<Vec<[u32; 2]>> = loops.into_values().collect();
    loops.sort_unstable();
    loops
}

impl Openings {
    /// The openings of `mesh`: its boundary loops but the longest.
    pub fn of(mesh: &TriMesh) -> Self {
        let mut loops = boundary_loops(mesh);
        let length = |l: &Vec<[u32; 2]>| -> f64 {
            l.iter()
                .map(|[a, b]| mesh.vertices[*a as usize].distance(mesh.vertices[*b as usize]))
                .sum()
        };
        let outline = (0..loops.len())
            .max_by(|&i, &j| length(&loops[i]).total_cmp(&length(&loops[j])))
            .map(|i| loops.swap_remove(i))
            .unwrap_or_default();
        let mut boundary_at = vec![vec![]; mesh.vertices.len()];
        let labelled = loops
            .iter()
            .flatten()
            .map(|e| (*e, false))
            .chain(outline.iter().map(|e| (*e, true)));
        for (e, on_outline) in labelled {
            boundary_at[e[0] as usize].push((e, on_outline));
            boundary_at[e[1] as usize].push((e, on_outline));
        }
        Self {
            bvh: Bvh::new(mesh),
            triangles: mesh.triangles.clone(),
            vertices: mesh.vertices.clone(),
            boundary_at,
            rims: loops.len(),
        }
    }

    /// How many openings the mesh has.
    pub fn count(&self) -> usize {
        self.rims
    }

    /// Whether `p`'s closest point on the mesh lies on the rim of an opening: `p` is over a
    /// hole, where the scan has no data. False for any point of a mesh without openings.
    pub fn is_over_one(&self, p: DVec3) -> bool {
        self.rims > 0 && self.closest(p) == Some(Closest::Opening)
    }

    /// Whether `p`'s closest point on the mesh lies inside its surface (not on the outline nor
    /// on a rim): the scan has data about the surface near `p`.
    pub fn supports(&self, p: DVec3) -> bool {
        self.closest(p) == Some(Closest::Surface)
    }

    /// Where `p`'s closest point on the mesh lies; None for an empty mesh.
    pub fn closest(&self, p: DVec3) -> Option<Closest> {
        self.locate(p).map(|(where_, _)| where_)
    }

    /// [`Openings::closest`] and the distance from `p` to the mesh, from one query.
    pub fn locate(&self, p: DVec3) -> Option<(Closest, f64)> {
        let c = self.bvh.closest(p)?;
        let distance = c.distance_squared.sqrt();
        // The closest point on a boundary lies on a boundary edge that ends at a corner of
        // the triangle reported (on one of its edges, or at one of its corners, whichever of
        // the triangles sharing that corner the tree reports). The projection is exact up to
        // rounding; a relative tolerance keeps a point of the edge from being missed by an
        // ulp. A corner shared by a rim and the outline counts as the rim's.
        let tol = 1e-9 * (1.0 + c.point.abs().max_element());
        let mut found = Closest::Surface;
        for &v in &self.triangles[c.triangle as usize] {
            for &([a, b], on_outline) in &self.boundary_at[v as usize] {
                let (a, b) = (self.vertices[a as usize], self.vertices[b as usize]);
                if distance_to_segment(c.point, a, b) <= tol {
                    if !on_outline {
                        return Some((Closest::Opening, distance));
                    }
                    found = Closest::Outline;
                }
            }
        }
        Some((found, distance))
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

    /// The unit square [0, 1]^2 at z = 0 on a 10 x 10 grid, without the cells `hole` says.
    fn grid_without(hole: impl Fn(u32, u32) -> bool) -> TriMesh {
        let n = 10;
        let vertices = (0..=n)
            .flat_map(|j| (0..=n).map(move |i| DVec3::new(i as f64 / 10.0, j as f64 / 10.0, 0.0)))
            .collect();
        let at = |i: u32, j: u32| i + j * (n + 1);
        let mut triangles = vec![];
        for j in 0..n {
            for i in 0..n {
                if hole(i, j) {
                    continue;
                }
                triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        TriMesh::new(vertices, triangles)
    }

    fn p(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    #[test]
    fn points_over_a_hole_are_over_an_opening_those_over_the_surface_or_past_the_outline_are_not() {
        // A square hole [0.4, 0.6]^2 in the middle.
        let o = Openings::of(&grid_without(|i, j| {
            (4..6).contains(&i) && (4..6).contains(&j)
        }));
        assert_eq!(o.count(), 1);
        for q in [p(0.5, 0.5, 0.0), p(0.45, 0.55, 0.1), p(0.59, 0.41, -0.2)] {
            assert!(o.is_over_one(q), "{q}");
        }
        assert_eq!(o.closest(p(0.5, 0.5, 0.0)), Some(Closest::Opening));
        // Over the surface, near and far from the rim, above and below.
        for q in [
            p(0.2, 0.2, 0.3),
            p(0.7, 0.3, -0.1),
            p(0.39, 0.5, 0.01),
            p(0.5, 0.35, 0.2),
        ] {
            assert!(!o.is_over_one(q), "{q}");
            assert_eq!(o.closest(q), Some(Closest::Surface), "{q}");
        }
        // Past the outline, beside an edge and past a corner.
        for q in [p(1.5, 0.5, 0.0), p(-1.0, -1.0, 0.0), p(0.5, 1.01, 0.3)] {
            assert!(!o.is_over_one(q), "{q}");
            assert_eq!(o.closest(q), Some(Closest::Outline), "{q}");
        }
    }

    #[test]
    fn a_rim_corner_is_found_from_every_triangle_that_shares_it() {
        // An L-shaped hole (cells (5,4), (4,5), (5,5)) around the present cell (4,4), whose
        // corner a11 = (0.5, 0.5) juts into it: a point over the hole near that corner has
        // the corner itself as its closest point. The cell is re-triangulated as a fan of
        // three triangles at a11, so the middle one has no rim edge of its own there.
        let mut mesh = grid_without(|i, j| matches!((i, j), (5, 4) | (4, 5) | (5, 5)));
        let at = |i: u32, j: u32| i + j * 11;
        let (a00, a10, a11, a01) = (at(4, 4), at(5, 4), at(5, 5), at(4, 5));
        mesh.triangles.retain(|t| {
            let c = t.iter().map(|&v| mesh.vertices[v as usize]).sum::<DVec3>() / 3.0;
            !(0.4..0.5).contains(&c.x) || !(0.4..0.5).contains(&c.y)
        });
        let c1 = mesh.vertices.len() as u32;
        mesh.vertices
            .extend([p(0.46, 0.43, 0.0), p(0.43, 0.46, 0.0)]);
        let c2 = c1 + 1;
        mesh.triangles.extend([
            [a10, a11, c1],
            [c1, a11, c2],
            [c2, a11, a01],
            [a00, a10, c1],
            [a00, c1, c2],
            [a00, c2, a01],
        ]);
        let o = Openings::of(&mesh);
        assert_eq!(o.count(), 1);
        for q in [p(0.53, 0.53, 0.05), p(0.51, 0.51, -0.3), p(0.55, 0.58, 0.0)] {
            assert!(o.is_over_one(q), "{q}");
        }
        // Over the fan itself, near the corner: the surface.
        assert!(!o.is_over_one(p(0.49, 0.48, 0.01)));
        // Two holes: both are openings, the square's edge is the outline.
        let two = Openings::of(&grid_without(|i, j| (i, j) == (2, 2) || (i, j) == (7, 7)));
        assert_eq!(two.count(), 2);
        assert!(two.is_over_one(p(0.25, 0.25, 0.0)) && two.is_over_one(p(0.75, 0.75, 0.0)));
        // No hole: the outline is the only loop.
        let whole = Openings::of(&grid_without(|_, _| false));
        assert_eq!(whole.count(), 0);
        assert!(!whole.is_over_one(p(1.5, 1.5, 0.0)));
    }

    #[test]
    fn degenerate_triangles_and_closed_surfaces_have_no_openings() {
        // A tetrahedron: every edge is shared by two triangles; and one with a repeated corner.
        let mut m = TriMesh::new(
            vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        );
        assert_eq!(Openings::of(&m).count(), 0);
        m.triangles.push([1, 1, 2]);
        let o = Openings::of(&m);
        assert_eq!(o.count(), 0);
        for q in [DVec3::splat(5.0), p(-3.0, 0.1, 0.2), DVec3::splat(0.1)] {
            assert!(!o.is_over_one(q), "{q}");
        }
        assert!(!Openings::of(&TriMesh::default()).is_over_one(DVec3::ZERO));
        assert_eq!(Openings::of(&TriMesh::default()).closest(DVec3::ZERO), None);
        // A repeated corner on a holed square adds no rim (its "edge" from a vertex to
        // itself would be used once, a loop of its own).
        let mut holed = grid_without(|i, j| (i, j) == (2, 2));
        holed.triangles.push([60, 60, 61]);
        assert_eq!(Openings::of(&holed).count(), 1);
    }
}
