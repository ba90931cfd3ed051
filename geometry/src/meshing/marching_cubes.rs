//! Marching cubes (Lorensen and Cline 1987) on the grid of [`crate::grid`].
//!
//! Written here rather than taken from a crate: the Rust marching-cubes
//! crates are either unmaintained for years, tied to their own grid or
//! mesh types, or evaluate the function one point at a time, while meshing a
//! neural SDF needs large batches of points and only the cells near the
//! surface (see [`crate::meshing`]).
//!
//! The case table is derived at first use instead of typed in (the usual
//! 256 x 16 table is a classic source of typos): for each of the 256 sign
//! cases, every cube face contributes the segments that cut off its runs of
//! inside corners, directed so that the outside lies to their left seen from
//! outside the cube; the segments chain into closed loops (each crossed edge
//! starts one segment and ends another) and each loop is fanned into
//! triangles whose normals point to positive SDF. An ambiguous face (two
//! diagonal inside corners) is always split so that its inside corners are
//! separated; the neighbouring cell sees the same four signs and makes the
//! same choice, so the mesh has no cracks: it is closed and manifold
//! wherever the surface stays inside the meshed cells.
//!
//! Inside means s < 0; s = 0 counts as outside, so every crossed edge has a
//! strict sign change and its vertex lies on the edge.
use crate::TriMesh;
use crate::meshing::grid::{Grid, Ijk};
use glam::DVec3;
use rayon::prelude::*;
use std::sync::OnceLock;

/// A cube edge as (corner with the lower coordinate, axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CubeEdge {
    /// The cube corner (0..8) the edge starts at.
    pub corner: u8,
    /// The axis the edge runs along (0 x, 1 y, 2 z).
    pub axis: u8,
}

/// Corner `c` of a cube has offsets (c & 1, (c >> 1) & 1, (c >> 2) & 1).
pub fn corner_offset(c: u8) -> [u32; 3] {
    [(c & 1) as u32, ((c >> 1) & 1) as u32, ((c >> 2) & 1) as u32]
}

fn edge_between(a: u8, b: u8) -> CubeEdge {
    let diff = a ^ b;
    debug_assert!(diff.count_ones() == 1);
    CubeEdge {
        corner: a.min(b),
        axis: diff.trailing_zeros() as u8,
    }
}

/// The triangles of each of the 256 sign cases (bit c set: corner c inside).
pub fn case_table() -> &'static [Vec<[CubeEdge; 3]>; 256] {
    static TABLE: OnceLock<[Vec<[CubeEdge; 3]>; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|case| triangulate_case(case as u8)))
}

/// The four corners of each face, counter-clockwise about its outward normal.
fn faces() -> [[u8; 4]; 6] {
    let mut out = [[0u8; 4]; 6];
    for axis in 0..3u8 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2u8 {
            let at = |du: u8, dv: u8| (side << axis) | (du << u) | (dv << v);
            // (u, v, axis) is right-handed, so (0,0) (1,0) (1,1) (0,1) turns
            // counter-clockwise about +axis; the side-0 face faces -axis.
            let mut ring = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)];
            if side == 0 {
                ring.reverse();
            }
            out[(axis * 2 + side) as usize] = ring;
        }
    }
    out
}

fn triangulate_case(case: u8) -> Vec<[CubeEdge; 3]> {
    let inside = |c: u8| case >> c & 1 == 1;
    // next[e] for the crossed edges: the segment starting at e ends there.
    let mut next: Vec<(CubeEdge, CubeEdge)> = Vec::new();
    for ring in faces() {
        // Crossings in counter-clockwise order: (edge, entering inside?).
        let mut crossings = Vec::new();
        for k in 0..4 {
            let (a, b) = (ring[k], ring[(k + 1) % 4]);
            if inside(a) != inside(b) {
                crossings.push((edge_between(a, b), inside(b)));
            }
        }
        // A segment runs from where the walk enters an inside run to where it
        // leaves it: outside on its left seen from outside the cube, and each
        // inside corner run cut off on its own (the ambiguity rule).
        for (k, &(e, entering)) in crossings.iter().enumerate() {
            if entering {
                let (leave, _) = crossings[(k + 1) % crossings.len()];
                next.push((e, leave));
            }
        }
    }
    let mut tris = Vec::new();
    let mut used = vec![false; next.len()];
    for start in 0..next.len() {
        if used[start] {
            continue;
        }
        let mut lp = Vec::new();
        let mut at = start;
        loop {
            used[at] = true;
            lp.push(next[at].0);
            let to = next[at].1;
            at = match next.iter().position(|(e, _)| *e == to) {
                Some(i) => i,
                None => unreachable!("a crossed edge starts one segment"),
            };
            if at == start {
                break;
            }
        }
        for i in 1..lp.len() - 1 {
            tris.push([lp[0], lp[i], lp[i + 1]]);
        }
    }
    tris
}

/// Corner values for marching cubes: `None` where a corner was not
/// evaluated (outside the ball), and the cell is then skipped.
pub trait CornerValues: Sync {
    /// The SDF value at a grid corner, `None` if it was not evaluated.
    fn value(&self, corner: Ijk) -> Option<f32>;
}

/// The sign case of a cell, or `None` when a corner has no value.
pub fn cell_case(values: &impl CornerValues, cell: Ijk) -> Option<(u8, [f32; 8])> {
    let mut case = 0u8;
    let mut v = [0.0f32; 8];
    for c in 0..8u8 {
        let o = corner_offset(c);
        let s = values.value([cell[0] + o[0], cell[1] + o[1], cell[2] + o[2]])?;
        if !s.is_finite() {
            return None;
        }
        v[c as usize] = s;
        if s < 0.0 {
            case |= 1 << c;
        }
    }
    Some((case, v))
}

/// The triangles of `cells` (any order; sorted here), as a mesh whose
/// vertices are numbered by sorted grid-edge id and placed by linear
/// interpolation of the corner values. Triangles follow the sorted cell
/// order, so the same cells with the same values give the same mesh.
pub fn extract(grid: &Grid, values: &impl CornerValues, mut cells: Vec<Ijk>) -> TriMesh {
    cells.par_sort_unstable_by_key(|c| grid.cell_id(*c));
    let table = case_table();
    let tri_edges: Vec<[u64; 3]> = cells
        .par_iter()
        .flat_map_iter(|&cell| {
            let tris = match cell_case(values, cell) {
                Some((case, _)) => table[case as usize].as_slice(),
                None => &[],
            };
            tris.iter().map(move |t| {
                t.map(|e| {
                    let o = corner_offset(e.corner);
                    grid.edge_id([cell[0] + o[0], cell[1] + o[1], cell[2] + o[2]], e.axis)
                })
            })
        })
        .collect();
    let mut edges: Vec<u64> = tri_edges.iter().flatten().copied().collect();
    edges.par_sort_unstable();
    edges.dedup();
    let vertices: Vec<DVec3> = edges
        .par_iter()
        .map(|&e| {
            let (a, b) = grid.edge_corners(e);
            let (sa, sb) = (
                values.value(a).expect("crossed edge corner") as f64,
                values.value(b).expect("crossed edge corner") as f64,
            );
            let t = sa / (sa - sb);
            let (pa, pb) = (DVec3::from(grid.position(a)), DVec3::from(grid.position(b)));
            pa + (pb - pa) * t
        })
        .collect();
    let triangles = tri_edges
        .par_iter()
        .map(|t| t.map(|e| edges.binary_search(&e).expect("edge was collected") as u32))
        .collect();
    TriMesh::new(vertices, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn corner_pos(c: u8) -> DVec3 {
        let o = corner_offset(c);
        DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64)
    }

    fn edge_mid(e: CubeEdge) -> DVec3 {
        let mut p = corner_pos(e.corner);
        p[e.axis as usize] += 0.5;
        p
    }

    #[test]
    fn trivial_cases_are_empty_and_single_corner_has_one_outward_triangle() {
        let t = case_table();
        assert!(t[0].is_empty() && t[255].is_empty());
        // Corner 0 inside: one triangle, normal pointing away from corner 0.
        assert_eq!(t[1].len(), 1);
        let [a, b, c] = t[1][0].map(edge_mid);
        let n = (b - a).cross(c - a);
        assert!(n.dot(a - corner_pos(0)) > 0.0, "normal {n} points inside");
        // Every single-corner case, in or out, is one triangle facing the
        // outside: away from a lone inside corner, towards a lone outside one.
        for c in 0..8u8 {
            for (case, towards) in [(1u8 << c, -1.0), (255 ^ (1u8 << c), 1.0)] {
                assert_eq!(t[case as usize].len(), 1);
                let [a, b, d] = t[case as usize][0].map(edge_mid);
                let n = (b - a).cross(d - a);
                assert!(towards * n.dot(corner_pos(c) - a) > 0.0, "case {case}");
            }
        }
    }

    #[test]
    fn every_case_crosses_exactly_its_sign_changing_edges_with_outward_normals() {
        for case in 0..=255u8 {
            let inside = |c: u8| case >> c & 1 == 1;
            let tris = &case_table()[case as usize];
            let mut crossed = std::collections::BTreeSet::new();
            for a in 0..8u8 {
                for axis in 0..3 {
                    if a >> axis & 1 == 0 {
                        let b = a | 1 << axis;
                        if inside(a) != inside(b) {
                            crossed.insert((a, axis));
                        }
                    }
                }
            }
            let used: std::collections::BTreeSet<_> =
                tris.iter().flatten().map(|e| (e.corner, e.axis)).collect();
            assert_eq!(used, crossed, "case {case}");
            // The polygon edges on cube faces are used once per direction
            // inside the cube only for fan diagonals; each directed edge of
            // the case's triangles appears at most once (consistent winding).
            let mut directed = HashMap::new();
            for t in tris {
                for k in 0..3 {
                    let key = (
                        (t[k].corner, t[k].axis),
                        (t[(k + 1) % 3].corner, t[(k + 1) % 3].axis),
                    );
                    *directed.entry(key).or_insert(0) += 1;
                }
            }
            assert!(directed.values().all(|&n| n == 1), "case {case}");
        }
    }

    /// Random corner values on a small grid (positive on its border, so the
    /// surface is closed): every ambiguous configuration occurs, and the
    /// mesh must still be closed, consistently wound and facing outwards.
    #[test]
    fn random_fields_give_closed_outward_meshes() {
        use rand::{Rng, SeedableRng};
        struct Field(Grid, Vec<f32>);
        impl CornerValues for Field {
            fn value(&self, c: Ijk) -> Option<f32> {
                Some(self.1[self.0.corner_id(c) as usize])
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let grid = Grid::new(10);
        let mut seen = std::collections::HashSet::new();
        for _ in 0..20 {
            let n = grid.corners_per_axis() as u32;
            let mut v = Vec::new();
            for k in 0..n {
                for j in 0..n {
                    for i in 0..n {
                        let border = [i, j, k].iter().any(|&x| x == 0 || x == n - 1);
                        v.push(if border {
                            1.0
                        } else {
                            rng.random_range(-1.0f32..1.0)
                        });
                    }
                }
            }
            let field = Field(grid, v);
            let cells: Vec<Ijk> = (0..10)
                .flat_map(|k| (0..10).flat_map(move |j| (0..10).map(move |i| [i, j, k])))
                .collect();
            for c in &cells {
                seen.insert(cell_case(&field, *c).unwrap().0);
            }
            let m = extract(&grid, &field, cells);
            let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
            for t in &m.triangles {
                for k in 0..3 {
                    *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
                }
            }
            for (&(a, b), &c) in &directed {
                assert_eq!(c, 1, "edge {a}-{b} wound twice the same way");
                assert_eq!(directed.get(&(b, a)), Some(&1), "crack at edge {a}-{b}");
            }
            let vol: f64 = (0..m.triangles.len())
                .map(|t| {
                    let [a, b, c] = m.corners(t);
                    a.dot(b.cross(c)) / 6.0
                })
                .sum();
            assert!(vol > 0.0, "inside-out mesh, volume {vol}");
        }
        assert!(seen.len() > 200, "only {} cases exercised", seen.len());
    }
}
