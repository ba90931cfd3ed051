//! The triangle mesh shared by every stage: positions in f64 (the crop and the
//! signed distances are computed in scan units where f32 would lose sub-micron
//! detail), triangles as vertex-index triples, optional per-vertex attributes.
use glam::DVec3;

/// An indexed triangle mesh with optional per-vertex normals and colours.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (scan units, or the normalised frame after preprocessing).
    pub vertices: Vec<DVec3>,
    /// Triangles as index triples into `vertices`.
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex normals, when known.
    pub normals: Option<Vec<DVec3>>,
    /// Per-vertex colours (sRGB, 0-255), when known.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl TriMesh {
    /// A mesh of these vertices and triangles, without normals or colours.
    pub fn new(vertices: Vec<DVec3>, triangles: Vec<[u32; 3]>) -> Self {
        Self {
            vertices,
            triangles,
            normals: None,
            colors: None,
        }
    }

    /// The height field z(x, y) over the rectangle `min`..`max` (x, y) on a grid of
    /// `cells[0]` x `cells[1]` cells, each split into two triangles along its rising diagonal,
    /// counter-clockwise seen from +z; vertices row by row (x fastest). Analytic surfaces for
    /// tests and benchmarks: planes, ripples, face-like bumps.
    pub fn height_field(
        min: [f64; 2],
        max: [f64; 2],
        cells: [usize; 2],
        z: impl Fn(f64, f64) -> f64,
    ) -> Self {
        let [nx, ny] = cells;
        let at = |n: usize, k: usize, d: usize| min[d] + (max[d] - min[d]) * (k as f64 / n as f64);
        let mut vertices = Vec::with_capacity((nx + 1) * (ny + 1));
        for j in 0..=ny {
            for i in 0..=nx {
                let (x, y) = (at(nx, i, 0), at(ny, j, 1));
                vertices.push(DVec3::new(x, y, z(x, y)));
            }
        }
        let index = |i: usize, j: usize| (i + j * (nx + 1)) as u32;
        let mut triangles = Vec::with_capacity(2 * nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                triangles.push([index(i, j), index(i + 1, j), index(i + 1, j + 1)]);
                triangles.push([index(i, j), index(i + 1, j + 1), index(i, j + 1)]);
            }
        }
        Self::new(vertices, triangles)
    }

    /// The three vertex positions of triangle `t`.
    pub fn corners(&self, t: usize) -> [DVec3; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Unnormalised triangle normal (length = twice the area).
    pub fn face_normal(&self, t: usize) -> DVec3 {
        let [a, b, c] = self.corners(t);
        (b - a).cross(c - a)
    }

    /// Total surface area, in mesh units squared.
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| 0.5 * self.face_normal(t).length())
            .sum()
    }

    /// Area-weighted vertex normals.
    pub fn vertex_normals(&self) -> Vec<DVec3> {
        let mut n = vec![DVec3::ZERO; self.vertices.len()];
        for (t, tri) in self.triangles.iter().enumerate() {
            let fnorm = self.face_normal(t);
            for &v in tri {
                n[v as usize] += fnorm;
            }
        }
        n.iter().map(|v| v.normalize_or_zero()).collect()
    }

    /// The index of the first non-finite vertex, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.vertices.iter().position(|v| !v.is_finite())
    }

    /// Keeps the vertices used by at least one triangle (in their original
    /// order) and returns, for each old vertex, its new index.
    pub fn remove_unused_vertices(&mut self) -> Vec<Option<u32>> {
        let mut used = vec![false; self.vertices.len()];
        for tri in &self.triangles {
            for &v in tri {
                used[v as usize] = true;
            }
        }
        self.keep_vertices(&used)
    }

    /// Keeps the vertices flagged in `keep` and the triangles whose three
    /// vertices are all kept. Returns the old-to-new index map.
    pub fn keep_vertices(&mut self, keep: &[bool]) -> Vec<Option<u32>> {
        let mut map = vec![None; self.vertices.len()];
        let mut next = 0u32;
        for (i, &k) in keep.iter().enumerate() {
            if k {
                map[i] = Some(next);
                next += 1;
            }
        }
        fn filter<T: Copy>(v: &[T], keep: &[bool]) -> Vec<T> {
            v.iter()
                .zip(keep)
                .filter(|(_, k)| **k)
                .map(|(x, _)| *x)
                .collect()
        }
        self.vertices = filter(&self.vertices, keep);
        self.normals = self.normals.as_deref().map(|n| filter(n, keep));
        self.colors = self.colors.as_deref().map(|c| filter(c, keep));
        self.triangles = self
            .triangles
            .iter()
            .filter_map(|t| {
                Some([
                    map[t[0] as usize]?,
                    map[t[1] as usize]?,
                    map[t[2] as usize]?,
                ])
            })
            .collect();
        map
    }

    /// Applies `f` to every vertex (normals are left to the caller).
    pub fn map_vertices(&mut self, f: impl Fn(DVec3) -> DVec3) {
        for v in &mut self.vertices {
            *v = f(*v);
        }
    }

    /// Axis-aligned bounds (min, max); `None` for an empty mesh.
    pub fn bounds(&self) -> Option<(DVec3, DVec3)> {
        let first = *self.vertices.first()?;
        Some(
            self.vertices
                .iter()
                .fold((first, first), |(lo, hi), v| (lo.min(*v), hi.max(*v))),
        )
    }

    /// Edges used by exactly one triangle, as (min, max) vertex pairs.
    pub fn boundary_edges(&self) -> Vec<[u32; 2]> {
        let mut count = std::collections::HashMap::<[u32; 2], u32>::new();
        for t in &self.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *count.entry([a.min(b), a.max(b)]).or_default() += 1;
            }
        }
        let mut edges: Vec<_> = count
            .into_iter()
            .filter(|(_, c)| *c == 1)
            .map(|(e, _)| e)
            .collect();
        edges.sort_unstable();
        edges
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> TriMesh {
        TriMesh::new(
            vec![
                DVec3::new(0., 0., 0.),
                DVec3::new(1., 0., 0.),
                DVec3::new(1., 1., 0.),
                DVec3::new(0., 1., 0.),
                DVec3::new(5., 5., 5.),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn area_normals_and_boundary_of_a_unit_square() {
        let m = square();
        assert!((m.area() - 1.0).abs() < 1e-12);
        let n = m.vertex_normals();
        assert!((n[0] - DVec3::Z).length() < 1e-12);
        assert_eq!(n[4], DVec3::ZERO);
        assert_eq!(m.boundary_edges(), vec![[0, 1], [0, 3], [1, 2], [2, 3]]);
    }

    #[test]
    fn a_height_field_covers_its_rectangle_facing_up() {
        let m = TriMesh::height_field([-1.0, 2.0], [3.0, 5.0], [4, 3], |_, _| 0.5);
        assert_eq!((m.vertices.len(), m.triangles.len()), (20, 24));
        assert!((m.area() - 12.0).abs() < 1e-12);
        assert!((0..m.triangles.len()).all(|t| m.face_normal(t).normalize() == DVec3::Z));
        assert_eq!(m.vertices[0], DVec3::new(-1.0, 2.0, 0.5));
        assert_eq!(m.vertices[19], DVec3::new(3.0, 5.0, 0.5));
        assert_eq!(m.vertices[6], DVec3::new(0.0, 3.0, 0.5));
        // Only the border is boundary: 2 * (4 + 3) edges.
        assert_eq!(m.boundary_edges().len(), 14);
        // z is evaluated at each vertex's own (x, y).
        let tilted = TriMesh::height_field([0.0, 0.0], [1.0, 1.0], [2, 2], |x, y| x + 2.0 * y);
        assert!(tilted.vertices.iter().all(|v| v.z == v.x + 2.0 * v.y));
    }

    #[test]
    fn removing_unused_vertices_keeps_order_and_reindexes() {
        let mut m = square();
        let map = m.remove_unused_vertices();
        assert_eq!(m.vertices.len(), 4);
        assert_eq!(map[4], None);
        assert_eq!(map[3], Some(3));
        let mut m = square();
        m.keep_vertices(&[false, true, true, true, true]);
        assert_eq!(m.vertices.len(), 4);
        assert!(m.triangles.is_empty());
    }
}
