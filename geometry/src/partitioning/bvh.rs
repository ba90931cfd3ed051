//! A bounding-volume hierarchy over a triangle mesh with the two queries the
//! pipeline needs: closest point (signed distances of free samples) and
//! any-hit rays (hidden-surface removal, footprint tests).
//!
//! Written here rather than taken from a crate: obvhs has ray queries but no
//! closest-point query, and parry3d (which has one) brings nalgebra and a
//! second glam, a large build for two small queries. The tree is a binary
//! median split on the longest centroid axis, 4 triangles per leaf.
use crate::TriMesh;
use glam::DVec3;

const LEAF_SIZE: usize = 4;

#[derive(Clone, Copy)]
struct Node {
    min: DVec3,
    max: DVec3,
    /// Leaf: index of the first triangle in `order`; inner: the left child
    /// (the right child is `first + 1`).
    first: u32,
    /// Number of triangles of a leaf, 0 for an inner node.
    count: u32,
}

/// A BVH over a mesh's triangles, 4 triangles per leaf.
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangle indices in leaf order.
    order: Vec<u32>,
    corners: Vec<[DVec3; 3]>,
    triangles: Vec<[u32; 3]>,
}

/// The result of a closest-point query.
#[derive(Debug, Clone, Copy)]
pub struct Closest {
    /// The closest point on the mesh.
    pub point: DVec3,
    /// Squared distance from the query to `point`.
    pub distance_squared: f64,
    /// Index of the triangle `point` lies on.
    pub triangle: u32,
}

impl Bvh {
    /// The tree over `mesh`'s triangles (a copy of their corners is kept).
    pub fn new(mesh: &TriMesh) -> Self {
        let corners: Vec<[DVec3; 3]> = (0..mesh.triangles.len()).map(|t| mesh.corners(t)).collect();
        let centroids: Vec<DVec3> = corners.iter().map(|c| (c[0] + c[1] + c[2]) / 3.0).collect();
        let mut order: Vec<u32> = (0..corners.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * corners.len() / LEAF_SIZE + 1);
        nodes.push(Node {
            min: DVec3::ZERO,
            max: DVec3::ZERO,
            first: 0,
            count: 0,
        });
        // Iterative build: (node, start, end) ranges of `order`.
        let mut stack = vec![(0usize, 0usize, order.len())];
        while let Some((node, start, end)) = stack.pop() {
            let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            let (mut clo, mut chi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            for &t in &order[start..end] {
                for c in corners[t as usize] {
                    lo = lo.min(c);
                    hi = hi.max(c);
                }
                clo = clo.min(centroids[t as usize]);
                chi = chi.max(centroids[t as usize]);
            }
            nodes[node].min = lo;
            nodes[node].max = hi;
            if end - start <= LEAF_SIZE {
                nodes[node].first = start as u32;
                nodes[node].count = (end - start) as u32;
                continue;
            }
            let extent = chi - clo;
            let axis = if extent.x >= extent.y && extent.x >= extent.z {
                0
            } else if extent.y >= extent.z {
                1
            } else {
                2
            };
            let mid = (start + end) / 2;
            order[start..end].select_nth_unstable_by(mid - start, |a, b| {
                centroids[*a as usize][axis].total_cmp(&centroids[*b as usize][axis])
            });
            let left = nodes.len();
            let blank = nodes[node];
            nodes.push(blank);
            nodes.push(blank);
            nodes[node].first = left as u32;
            nodes[node].count = 0;
            stack.push((left, start, mid));
            stack.push((left + 1, mid, end));
        }
        Self {
            nodes,
            order,
            corners,
            triangles: mesh.triangles.clone(),
        }
    }

    /// Whether the mesh had no triangles.
    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }

    /// The closest point of the mesh to `p`; `None` for an empty mesh.
    pub fn closest(&self, p: DVec3) -> Option<Closest> {
        if self.is_empty() {
            return None;
        }
        let mut best = Closest {
            point: DVec3::ZERO,
            distance_squared: f64::INFINITY,
            triangle: 0,
        };
        let mut stack = Vec::with_capacity(64);
        stack.push(0usize);
        while let Some(n) = stack.pop() {
            let node = self.nodes[n];
            if box_distance_squared(p, node.min, node.max) >= best.distance_squared {
                continue;
            }
            if node.count > 0 {
                let s = node.first as usize;
                for &t in &self.order[s..s + node.count as usize] {
                    let [a, b, c] = self.corners[t as usize];
                    let q = closest_on_triangle(p, a, b, c);
                    let d = (q - p).length_squared();
                    if d < best.distance_squared {
                        best = Closest {
                            point: q,
                            distance_squared: d,
                            triangle: t,
                        };
                    }
                }
            } else {
                let (l, r) = (node.first as usize, node.first as usize + 1);
                let dl = box_distance_squared(p, self.nodes[l].min, self.nodes[l].max);
                let dr = box_distance_squared(p, self.nodes[r].min, self.nodes[r].max);
                // Visit the nearer child first (pushed last).
                if dl < dr {
                    stack.push(r);
                    stack.push(l);
                } else {
                    stack.push(l);
                    stack.push(r);
                }
            }
        }
        Some(best)
    }

    /// True when the ray `origin + t * dir`, t > `t_min`, hits a triangle for
    /// which `accept(triangle, vertices)` holds. The triangle test is
    /// Moller-Trumbore with barycentric tolerance `eps`, so a ray through a
    /// shared edge or vertex hits at least one of the triangles around it
    /// (the plain test can let it slip between them).
    pub fn ray_hits(
        &self,
        origin: DVec3,
        dir: DVec3,
        t_min: f64,
        eps: f64,
        accept: impl Fn(u32, [u32; 3]) -> bool,
    ) -> bool {
        if self.is_empty() {
            return false;
        }
        let inv = dir.recip();
        let mut stack = Vec::with_capacity(64);
        stack.push(0usize);
        while let Some(n) = stack.pop() {
            let node = self.nodes[n];
            if !ray_box(origin, inv, node.min, node.max, t_min) {
                continue;
            }
            if node.count > 0 {
                let s = node.first as usize;
                for &t in &self.order[s..s + node.count as usize] {
                    let [a, b, c] = self.corners[t as usize];
                    if let Some(hit) = ray_triangle(origin, dir, a, b, c, eps)
                        && hit > t_min
                        && accept(t, self.triangles[t as usize])
                    {
                        return true;
                    }
                }
            } else {
                stack.push(node.first as usize);
                stack.push(node.first as usize + 1);
            }
        }
        false
    }
}

fn box_distance_squared(p: DVec3, min: DVec3, max: DVec3) -> f64 {
    let d = (min - p).max(p - max).max(DVec3::ZERO);
    d.length_squared()
}

/// Slab test; tolerant of zero direction components (infinite reciprocals).
fn ray_box(o: DVec3, inv: DVec3, min: DVec3, max: DVec3, t_min: f64) -> bool {
    let mut t0 = t_min.min(0.0);
    let mut t1 = f64::INFINITY;
    for k in 0..3 {
        if inv[k].is_infinite() {
            if o[k] < min[k] || o[k] > max[k] {
                return false;
            }
            continue;
        }
        let (a, b) = ((min[k] - o[k]) * inv[k], (max[k] - o[k]) * inv[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    t0 <= t1 && t1 >= t_min
}

/// Moller-Trumbore with barycentric tolerance `eps`: the ray parameter of the
/// hit, or `None`.
pub fn ray_triangle(o: DVec3, d: DVec3, a: DVec3, b: DVec3, c: DVec3, eps: f64) -> Option<f64> {
    let e1 = b - a;
    let e2 = c - a;
    let p = d.cross(e2);
    let det = e1.dot(p);
    // Relative guard: a ray in the triangle's plane has no single hit.
    if det.abs() <= 1e-14 * e1.length() * e2.length() * d.length() {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - a;
    let u = s.dot(p) * inv;
    if u < -eps || u > 1.0 + eps {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < -eps || u + v > 1.0 + eps {
        return None;
    }
    Some(e2.dot(q) * inv)
}

/// Closest point on triangle abc to p (Ericson, Real-Time Collision
/// Detection, 5.1.5).
pub fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn random_mesh(n: usize, seed: u64) -> TriMesh {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut m = TriMesh::default();
        for i in 0..n {
            let base = DVec3::new(rng.random(), rng.random(), rng.random());
            for _ in 0..3 {
                let jitter = DVec3::new(rng.random(), rng.random(), rng.random()) * 0.1;
                m.vertices.push(base + jitter);
            }
            let k = 3 * i as u32;
            m.triangles.push([k, k + 1, k + 2]);
        }
        m
    }

    #[test]
    fn closest_point_matches_brute_force() {
        let m = random_mesh(300, 1);
        let bvh = Bvh::new(&m);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        for _ in 0..200 {
            let p = DVec3::new(rng.random(), rng.random(), rng.random()) * 1.4 - 0.2;
            let brute = (0..m.triangles.len())
                .map(|t| {
                    let [a, b, c] = m.corners(t);
                    (closest_on_triangle(p, a, b, c) - p).length_squared()
                })
                .fold(f64::INFINITY, f64::min);
            let got = bvh.closest(p).unwrap().distance_squared;
            assert!((got - brute).abs() < 1e-15, "{got} vs {brute}");
        }
    }

    #[test]
    fn any_hit_matches_brute_force() {
        let m = random_mesh(300, 3);
        let bvh = Bvh::new(&m);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..300 {
            let o = DVec3::new(rng.random(), rng.random(), -0.5);
            let brute = (0..m.triangles.len()).any(|t| {
                let [a, b, c] = m.corners(t);
                ray_triangle(o, DVec3::Z, a, b, c, 0.0).is_some_and(|h| h > 0.0)
            });
            assert_eq!(bvh.ray_hits(o, DVec3::Z, 0.0, 0.0, |_, _| true), brute);
        }
    }

    #[test]
    fn tolerant_test_catches_a_ray_through_a_shared_edge() {
        let (a, b, c, d) = (
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(1.0, 0.0, 1.0),
            DVec3::new(0.0, 1.0, 1.0),
            DVec3::new(1.0, 1.0, 1.0),
        );
        // The diagonal b-c is shared by both triangles; aim right at it.
        let o = DVec3::new(0.3, 0.7, 0.0);
        let hits = [
            ray_triangle(o, DVec3::Z, a, b, c, 1e-9),
            ray_triangle(o, DVec3::Z, b, d, c, 1e-9),
        ];
        assert!(
            hits.iter()
                .any(|h| h.is_some_and(|t| (t - 1.0).abs() < 1e-12))
        );
        // Closest point of an off-plane point is its projection.
        let q = closest_on_triangle(DVec3::new(0.2, 0.2, 5.0), a, b, c);
        assert!((q - DVec3::new(0.2, 0.2, 1.0)).length() < 1e-12);
    }
}
