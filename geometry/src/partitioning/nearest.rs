//! Nearest-neighbour queries over a point set: a 3-d tree.
//!
//! Our own rather than kiddo's: evaluation needs one query (the nearest
//! point's distance) over f64 points, and kiddo 6.3 was measured no faster
//! within the noise (100k queries on a 100k-point cloud: 83-134 ms against
//! our 122-145 ms, BENCHMARKS.md) while adding 8 crates and ~55 s of build,
//! `u32` items and an `inf` answer for an empty tree or a NaN query. A
//! median-split 3-d tree is ~100 lines, tested below against brute force. The tree is implicit:
//! points are reordered so that every range's median splits it on the axis
//! `depth % 3`; no node storage at all.
use glam::DVec3;
use rayon::prelude::*;

/// Ranges this small are scanned linearly.
const LEAF: usize = 8;
/// Below this many points the build recurses without spawning tasks.
const PARALLEL_BUILD: usize = 1 << 14;

/// An implicit 3-d tree over a point set, for nearest-neighbour queries.
pub struct KdTree {
    points: Vec<DVec3>,
    /// Original index of each reordered point.
    index: Vec<u32>,
}

/// A query result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// Index into the points the tree was built from.
    pub index: usize,
    /// The nearest point.
    pub point: DVec3,
    /// Squared distance from the query to `point`.
    pub distance_squared: f64,
}

impl KdTree {
    /// The tree over a copy of `points` (built in parallel for large sets).
    pub fn new(points: &[DVec3]) -> Self {
        assert!(points.len() < u32::MAX as usize, "too many points");
        let mut items: Vec<(DVec3, u32)> = points.iter().copied().zip(0..).collect();
        build(&mut items, 0);
        let (points, index) = items.into_iter().unzip();
        Self { points, index }
    }

    /// Number of points in the tree.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The point nearest to `q`; `None` for an empty tree, or when no distance to `q` is a
    /// finite number (a non-finite query or points).
    pub fn nearest(&self, q: DVec3) -> Option<Nearest> {
        if self.is_empty() {
            return None;
        }
        let mut best = (usize::MAX, f64::INFINITY);
        self.search(0, self.points.len(), 0, q, &mut best);
        if best.0 == usize::MAX {
            return None;
        }
        Some(Nearest {
            index: self.index[best.0] as usize,
            point: self.points[best.0],
            distance_squared: best.1,
        })
    }

    /// Each query's nearest point (in parallel), `None` as for [`Self::nearest`]: one search
    /// per query, from which distances and the nearest points' attributes are both read.
    pub fn nearest_each(&self, queries: &[DVec3]) -> Vec<Option<Nearest>> {
        queries.par_iter().map(|q| self.nearest(*q)).collect()
    }

    fn search(&self, lo: usize, hi: usize, depth: usize, q: DVec3, best: &mut (usize, f64)) {
        if hi - lo <= LEAF {
            for i in lo..hi {
                let d = self.points[i].distance_squared(q);
                if d < best.1 {
                    *best = (i, d);
                }
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let d = self.points[mid].distance_squared(q);
        if d < best.1 {
            *best = (mid, d);
        }
        let axis = depth % 3;
        let diff = q[axis] - self.points[mid][axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, depth + 1, q, best);
        if diff * diff < best.1 {
            self.search(far.0, far.1, depth + 1, q, best);
        }
    }
}

/// The distance of a query result, infinite for none (a non-finite query).
pub fn distance(n: &Option<Nearest>) -> f64 {
    n.map_or(f64::INFINITY, |n| n.distance_squared.sqrt())
}

fn build(items: &mut [(DVec3, u32)], depth: usize) {
    if items.len() <= LEAF {
        return;
    }
    let mid = items.len() / 2;
    let axis = depth % 3;
    items.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let (left, rest) = items.split_at_mut(mid);
    let right = &mut rest[1..];
    if left.len() > PARALLEL_BUILD {
        rayon::join(|| build(left, depth + 1), || build(right, depth + 1));
    } else {
        build(left, depth + 1);
        build(right, depth + 1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Each query's distance through [`KdTree::nearest_each`] and [`distance`].
    fn distances(tree: &KdTree, queries: &[DVec3]) -> Vec<f64> {
        tree.nearest_each(queries).iter().map(distance).collect()
    }

    #[test]
    fn a_query_without_a_finite_distance_has_no_nearest_point() {
        let tree = KdTree::new(&[DVec3::ZERO, DVec3::X, DVec3::Y]);
        assert!(tree.nearest(DVec3::new(f64::NAN, 0.0, 0.0)).is_none());
        assert!(tree.nearest(DVec3::splat(f64::INFINITY)).is_none());
        assert_eq!(tree.nearest(DVec3::new(0.9, 0.0, 0.0)).unwrap().index, 1);
        assert_eq!(
            distances(&tree, &[DVec3::splat(f64::NAN)]),
            vec![f64::INFINITY]
        );
    }

    #[test]
    fn matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut pt = || DVec3::new(rng.random(), rng.random::<f64>() * 0.1, rng.random());
        let points: Vec<DVec3> = (0..5000).map(|_| pt()).collect();
        let queries: Vec<DVec3> = (0..500).map(|_| pt() * 1.2 - 0.1).collect();
        let tree = KdTree::new(&points);
        for q in queries {
            let n = tree.nearest(q).unwrap();
            let (bi, bd) = points
                .iter()
                .enumerate()
                .map(|(i, p)| (i, p.distance_squared(q)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert_eq!(n.distance_squared, bd);
            assert_eq!(points[n.index], points[bi]);
            assert_eq!(n.point, points[n.index]);
        }
    }

    #[test]
    fn empty_and_tiny_trees() {
        assert!(KdTree::new(&[]).nearest(DVec3::ZERO).is_none());
        assert_eq!(
            distances(&KdTree::new(&[]), &[DVec3::ZERO]),
            vec![f64::INFINITY]
        );
        let t = KdTree::new(&[DVec3::X]);
        assert_eq!(
            distances(&t, &[DVec3::ZERO, DVec3::new(1.0, 2.0, 0.0)]),
            vec![1.0, 2.0]
        );
    }
}
