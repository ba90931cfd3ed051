//! Crop to the sphere of radius r around the origin. Triangles inside are
//! kept; triangles crossing the sphere are clipped, with new vertices placed
//! exactly on the sphere where an edge crosses it (shared between the two
//! triangles of that edge, so the mesh stays connected). A triangle whose
//! three vertices all lie outside is dropped even if it grazes the sphere:
//! at scan resolution (about 1 mm edges on a 100 mm sphere) that loses no
//! measurable area.
use glam::DVec3;
use imface_geometry::TriMesh;
use std::collections::HashMap;

/// The part of `mesh` inside the sphere of `radius` around the origin, crossing triangles
/// clipped at the sphere.
pub fn crop_to_sphere(mesh: &TriMesh, radius: f64) -> TriMesh {
    let r2 = radius * radius;
    let inside: Vec<bool> = mesh
        .vertices
        .iter()
        .map(|v| v.length_squared() <= r2)
        .collect();
    let mut out = TriMesh::default();
    let mut new_index: Vec<Option<u32>> = vec![None; mesh.vertices.len()];
    let mut split: HashMap<(u32, u32), u32> = HashMap::new();
    let mut keep = |i: u32, out: &mut TriMesh| -> u32 {
        *new_index[i as usize].get_or_insert_with(|| {
            out.vertices.push(mesh.vertices[i as usize]);
            (out.vertices.len() - 1) as u32
        })
    };
    let mut polygon: Vec<u32> = Vec::with_capacity(4);
    for tri in &mesh.triangles {
        let ins = tri.map(|v| inside[v as usize]);
        if ins == [false; 3] {
            continue;
        }
        polygon.clear();
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            if ins[k] {
                polygon.push(keep(a, &mut out));
            }
            if ins[k] != ins[(k + 1) % 3] {
                let key = (a.min(b), a.max(b));
                let idx = *split.entry(key).or_insert_with(|| {
                    let (pa, pb) = (mesh.vertices[key.0 as usize], mesh.vertices[key.1 as usize]);
                    out.vertices.push(sphere_crossing(pa, pb, radius));
                    (out.vertices.len() - 1) as u32
                });
                polygon.push(idx);
            }
        }
        for k in 1..polygon.len() - 1 {
            out.triangles.push([polygon[0], polygon[k], polygon[k + 1]]);
        }
    }
    out
}

/// The point where segment a-b crosses the sphere |x| = r (one end inside,
/// one outside), projected onto the sphere so it lies on it to machine
/// precision.
fn sphere_crossing(a: DVec3, b: DVec3, r: f64) -> DVec3 {
    // Walk from the inside end: f(t) = |p + t d|^2 - r^2 has f(0) <= 0 < f(1),
    // so the crossing is the larger root, taken in the cancellation-free form.
    let (p, q) = if a.length_squared() <= r * r {
        (a, b)
    } else {
        (b, a)
    };
    let d = q - p;
    let (qa, half_b, qc) = (d.dot(d), p.dot(d), p.dot(p) - r * r);
    let disc = (half_b * half_b - qa * qc).max(0.0).sqrt();
    let t = if half_b <= 0.0 {
        (-half_b + disc) / qa
    } else {
        -qc / (half_b + disc)
    };
    let x = p + t.clamp(0.0, 1.0) * d;
    x * (r / x.length())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wavy grid wider than the sphere.
    fn grid(n: usize, half: f64) -> TriMesh {
        TriMesh::height_field([-half, -half], [half, half], [n, n], |x, y| {
            0.3 * (x * 3.0).sin() * y
        })
    }

    #[test]
    fn output_is_inside_and_the_boundary_lies_on_the_sphere() {
        let m = grid(60, 1.5);
        let c = crop_to_sphere(&m, 1.0);
        assert!(!c.triangles.is_empty());
        for v in &c.vertices {
            assert!(v.length() <= 1.0 + 1e-12, "{v} outside");
        }
        // The grid extends past the sphere everywhere, so its whole boundary
        // comes from splitting and must lie on the sphere.
        let boundary = c.boundary_edges();
        assert!(boundary.len() > 100);
        for e in boundary {
            for v in e {
                let r = c.vertices[v as usize].length();
                assert!((r - 1.0).abs() < 1e-12, "boundary vertex at radius {r}");
            }
        }
        // Every crossing is on an original edge: the mesh stays one piece
        // without duplicated split vertices (each boundary vertex on 2 edges).
        let mut degree = std::collections::HashMap::new();
        for e in c.boundary_edges() {
            for v in e {
                *degree.entry(v).or_insert(0) += 1;
            }
        }
        assert!(degree.values().all(|&d| d == 2));
    }

    #[test]
    fn a_mesh_outside_the_sphere_crops_to_nothing() {
        let mut m = grid(4, 1.0);
        m.map_vertices(|v| v + DVec3::new(10.0, 0.0, 0.0));
        assert!(crop_to_sphere(&m, 1.0).triangles.is_empty());
    }
}
