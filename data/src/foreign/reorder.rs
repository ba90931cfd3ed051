//! Reordering: the same surface with other labels (vertex order, triangle order, each
//! triangle's first corner), as another tool writes the same mesh.
use imface_geometry::TriMesh;
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// The same surface with the vertices in a random order, the triangles in a random order and
/// each triangle's corners rotated at random (so its orientation stays).
pub(super) fn reordered(mesh: &TriMesh, rng: &mut ChaCha8Rng) -> TriMesh {
    let mut new_of_old: Vec<u32> = (0..mesh.vertices.len() as u32).collect();
    new_of_old.shuffle(rng);
    let mut triangles: Vec<[u32; 3]> = mesh
        .triangles
        .iter()
        .map(|t| {
            let t = t.map(|v| new_of_old[v as usize]);
            let r = rng.random_range(0..3);
            [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
        })
        .collect();
    triangles.shuffle(rng);
    TriMesh {
        vertices: permuted(&mesh.vertices, &new_of_old),
        triangles,
        normals: mesh.normals.as_deref().map(|n| permuted(n, &new_of_old)),
        colors: mesh.colors.as_deref().map(|c| permuted(c, &new_of_old)),
    }
}

/// `items` with item `i` moved to position `new_of_old[i]`.
fn permuted<T: Copy>(items: &[T], new_of_old: &[u32]) -> Vec<T> {
    let mut out = items.to_vec();
    for (item, &new) in items.iter().zip(new_of_old) {
        out[new as usize] = *item;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::Variant;
    use super::super::decimate::position_key;
    use super::super::test_face::{foreign, used_input};
    use super::*;

    /// Triangles by their corner positions, rotated to start at the smallest: equal lists mean
    /// the same oriented triangles whatever the labels.
    fn oriented_triangles(mesh: &TriMesh) -> Vec<[[u64; 3]; 3]> {
        let mut all: Vec<[[u64; 3]; 3]> = (0..mesh.triangles.len())
            .map(|t| {
                let k = mesh.corners(t).map(position_key);
                let first = (0..3).min_by_key(|&i| k[i]).unwrap();
                [k[first], k[(first + 1) % 3], k[(first + 2) % 3]]
            })
            .collect();
        all.sort_unstable();
        all
    }

    #[test]
    fn reorder_relabels_the_same_oriented_surface() {
        let input = used_input();
        let (out, _) = foreign(&Variant::Reorder, 2);
        let mut a: Vec<[u64; 3]> = input.vertices.iter().map(|p| position_key(*p)).collect();
        let mut b: Vec<[u64; 3]> = out.vertices.iter().map(|p| position_key(*p)).collect();
        let moved = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert!(moved > a.len() * 9 / 10, "only {moved} vertices moved");
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
        assert_eq!(oriented_triangles(&out), oriented_triangles(&input));
        assert!((out.area() - input.area()).abs() < 1e-9 * input.area());
        let rotated = (0..out.triangles.len())
            .filter(|&t| out.corners(t)[0] != input.corners(t)[0])
            .count();
        assert!(rotated > out.triangles.len() / 2);
        let up = (0..out.triangles.len()).all(|t| out.face_normal(t).z > 0.0);
        assert!(up, "a triangle turned over");
    }
}
