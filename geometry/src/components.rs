//! The connected pieces of a mesh (triangles sharing vertices), largest first: a scan's face
//! apart from the debris a capture leaves around it, or two scans merged into one file.
//! Union-find over the vertices, with path halving.
use crate::TriMesh;
use crate::support::sub_mesh;

/// One connected piece of a mesh.
#[derive(Debug, Clone)]
pub struct Piece {
    /// Its triangles and the vertices they use.
    pub mesh: TriMesh,
    /// Its surface area.
    pub area: f64,
}

fn root(parent: &mut [u32], mut v: u32) -> u32 {
    while parent[v as usize] != v {
        let up = parent[parent[v as usize] as usize];
        parent[v as usize] = up;
        v = up;
    }
    v
}

/// The connected pieces of `mesh` with triangles, by decreasing area.
pub fn pieces(mesh: &TriMesh) -> Vec<Piece> {
    let n = mesh.vertices.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for t in &mesh.triangles {
        let a = root(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = root(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let roots: Vec<u32> = (0..n as u32).map(|v| root(&mut parent, v)).collect();
    let mut labels: Vec<u32> = mesh
        .triangles
        .iter()
        .map(|t| roots[t[0] as usize])
        .collect();
    labels.sort_unstable();
    labels.dedup();
    let mut out: Vec<Piece> = labels
        .into_iter()
        .map(|label| {
            let keep: Vec<bool> = roots.iter().map(|r| *r == label).collect();
            let piece = sub_mesh(mesh, &keep);
            Piece {
                area: piece.area(),
                mesh: piece,
            }
        })
        .collect();
    out.sort_by(|a, b| b.area.total_cmp(&a.area));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// A unit square of two triangles at `x`, scaled by `s`.
    fn square(x: f64, s: f64, first: u32) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let v = vec![
            DVec3::new(x, 0.0, 0.0),
            DVec3::new(x + s, 0.0, 0.0),
            DVec3::new(x + s, s, 0.0),
            DVec3::new(x, s, 0.0),
        ];
        let t = vec![[first, first + 1, first + 2], [first, first + 2, first + 3]];
        (v, t)
    }

    #[test]
    fn separate_squares_are_separate_pieces_largest_first() {
        let (mut v, mut t) = square(0.0, 1.0, 0);
        let (v2, t2) = square(5.0, 2.0, 4);
        v.extend(v2);
        t.extend(t2);
        // A vertex no triangle uses is no piece.
        v.push(DVec3::splat(9.0));
        let p = pieces(&TriMesh::new(v, t));
        assert_eq!(p.len(), 2);
        assert!((p[0].area - 4.0).abs() < 1e-12 && (p[1].area - 1.0).abs() < 1e-12);
        assert_eq!(p[0].mesh.vertices.len(), 4);
        assert!(p[0].mesh.vertices.iter().all(|q| q.x >= 5.0));
        // Sharing one vertex joins them.
        let (mut v, mut t) = square(0.0, 1.0, 0);
        let (v2, mut t2) = square(1.0, 1.0, 4);
        t2.iter_mut().for_each(|tri| {
            tri.iter_mut().for_each(|i| {
                if *i == 4 {
                    *i = 1;
                }
            })
        });
        v.extend(v2);
        t.extend(t2);
        assert_eq!(pieces(&TriMesh::new(v, t)).len(), 1);
    }
}
