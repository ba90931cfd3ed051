//! Independent references for three outputs of the data crate that its unit tests check only
//! against the code that produced them:
//! - free SDF samples (`preprocess::sampling::sample_free`): every row against a brute-force
//!   distance to every triangle of a small mesh, with a point-triangle distance written here
//!   (not the BVH's `closest`, not `closest_on_triangle`), and the sign and gradient rules of
//!   `sampling.rs` applied to that brute-force closest point;
//! - hidden-surface removal (`preprocess::hidden`): a brute-force Möller-Trumbore ray test
//!   written here against every triangle (not the BVH's `ray_hits`), on meshes with overhangs,
//!   and a case whose counts follow from its construction;
//! - `.npy` (`io::npy`): fixtures written by `numpy.save` (`scripts/npy-fixtures.py`, which
//!   also checks with `numpy.load` the fixture written by the project's writer), so the
//!   promise of docs/scans-and-preprocessing.md that numpy reads the sample files is tested
//!   against numpy itself.
use glam::{DMat3, DVec3};
use imface_data::io::npy::{Array2, npy_bytes, read_npy, write_npy};
use imface_data::preprocess::config::HiddenConfig;
use imface_data::preprocess::config::PreprocessConfig;
use imface_data::preprocess::hidden::{hidden_vertices, remove_hidden};
use imface_data::preprocess::sampling::{FREE_COLUMNS, sample_free};
use imface_geometry::TriMesh;
use imface_geometry::partitioning::bvh::Bvh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------------------
// Free samples against a brute-force distance.
// ---------------------------------------------------------------------------------------------

/// The closest point of triangle `abc` to `p`, and whether it lies inside the face (not on an
/// edge or a corner). Projects `p` onto the triangle's plane; when the projection's
/// barycentric coordinates are all >= 0 it is the closest point, otherwise the closest point
/// lies on the boundary and is the nearest of the three edges' (as segments).
fn closest_point_brute(p: DVec3, [a, b, c]: [DVec3; 3]) -> (DVec3, bool) {
    let n = (b - a).cross(c - a);
    let n2 = n.length_squared();
    assert!(n2 > 0.0, "degenerate triangle {a} {b} {c}");
    let q = p - n * ((p - a).dot(n) / n2);
    // Each coordinate is the signed area of the sub-triangle opposite its corner over the area.
    let wa = (c - b).cross(q - b).dot(n) / n2;
    let wb = (a - c).cross(q - c).dot(n) / n2;
    let wc = (b - a).cross(q - a).dot(n) / n2;
    if wa >= 0.0 && wb >= 0.0 && wc >= 0.0 {
        return (q, true);
    }
    let on_segment = |s: DVec3, e: DVec3| {
        let d = e - s;
        s + d * ((p - s).dot(d) / d.length_squared()).clamp(0.0, 1.0)
    };
    let edges = [on_segment(a, b), on_segment(b, c), on_segment(c, a)];
    let nearest = edges
        .into_iter()
        .min_by(|x, y| (*x - p).length().total_cmp(&(*y - p).length()))
        .unwrap();
    (nearest, false)
}

/// Tolerance on distances. The rows are f32: each coordinate of a point (|x| <= 1) is rounded
/// by at most 2^-24 ~ 6e-8, which moves the point, and so its distance to the mesh, by at most
/// ~1.1e-7; the stored distance (at most 2 in the unit ball) is rounded by at most ~1.2e-7
/// more. 1e-6 covers both, far below the distance between the nearest and a wrong triangle.
const DISTANCE_TOLERANCE: f64 = 1e-6;

/// A candidate's offset z below this is a tie for the sign (the rounding of the point moves
/// the offset by at most ~2.2e-7: the point and the closest point each by ~1.1e-7).
const Z_TIE: f64 = 1e-6;

/// Gradients are checked only this far from the surface: the rounding of the point turns the
/// direction (p - closest) / d by up to ~2.2e-7 / d, at most ~2.2e-5 here.
const GRADIENT_MIN_DISTANCE: f64 = 1e-2;
const GRADIENT_TOLERANCE: f64 = 1e-4;

/// What checking one free-sample row found.
#[derive(Debug, Default)]
struct RowCheck {
    /// Everything wrong with the row.
    violations: Vec<String>,
    /// The brute force allowed one sign only (no tie), and the row was checked against it.
    sign_unambiguous: bool,
    /// The gradient was checked (the point lies at least `GRADIENT_MIN_DISTANCE` off the mesh).
    gradient_checked: bool,
    /// The nearest point lies inside a face (else on an edge or a corner).
    nearest_in_face: bool,
}

/// Checks one row `x y z sdf gx gy gz` of `sample_free` against the brute force over every
/// triangle of `mesh`, by the rules of `sampling.rs`: |sdf| is the distance to the closest
/// mesh point, the sign is that of the offset's z (p - closest, +z: in front of the face,
/// ties positive), the gradient is sign * (p - closest) / |p - closest|.
fn check_row(mesh: &TriMesh, row: &[f32]) -> RowCheck {
    let mut out = RowCheck::default();
    let p = DVec3::new(row[0] as f64, row[1] as f64, row[2] as f64);
    let (s, g) = (
        row[3] as f64,
        DVec3::new(row[4] as f64, row[5] as f64, row[6] as f64),
    );
    if p.length_squared() > 1.0 + 1e-6 {
        out.violations.push(format!("{p} is outside the unit ball"));
    }
    // (distance, closest point, inside the face) for every triangle.
    let all: Vec<(f64, DVec3, bool)> = (0..mesh.triangles.len())
        .map(|t| {
            let (q, in_face) = closest_point_brute(p, mesh.corners(t));
            ((p - q).length(), q, in_face)
        })
        .collect();
    let (d_min, _, in_face) = *all
        .iter()
        .min_by(|x, y| x.0.total_cmp(&y.0))
        .expect("mesh has triangles");
    out.nearest_in_face = in_face;
    if (s.abs() - d_min).abs() > DISTANCE_TOLERANCE {
        out.violations.push(format!(
            "|sdf| {} at {p}, brute-force distance {d_min}",
            s.abs()
        ));
    }
    if s == 0.0 {
        // Only a point on the surface has s = 0 (then the gradient is the face normal).
        if d_min > DISTANCE_TOLERANCE {
            out.violations
                .push(format!("sdf 0 at {p}, {d_min} off the mesh"));
        }
        return out;
    }
    // The triangles whose closest point may be the one `sample_free` found for the unrounded
    // point: within twice the rounding of the nearest.
    let candidates: Vec<DVec3> = all
        .iter()
        .filter(|c| c.0 <= d_min + DISTANCE_TOLERANCE)
        .map(|c| p - c.1)
        .collect();
    let (mut plus, mut minus) = (false, false);
    for o in &candidates {
        if o.z > Z_TIE {
            plus = true;
        } else if o.z < -Z_TIE {
            minus = true;
        } else {
            (plus, minus) = (true, true);
        }
    }
    out.sign_unambiguous = plus != minus;
    let sign = s.signum();
    if (sign > 0.0 && !plus) || (sign < 0.0 && !minus) {
        out.violations.push(format!(
            "sdf {s} at {p}: the offset from the brute-force closest point has z of the other \
             sign ({:?})",
            candidates.iter().map(|o| o.z).collect::<Vec<_>>()
        ));
    }
    if d_min >= GRADIENT_MIN_DISTANCE {
        out.gradient_checked = true;
        let matches = candidates
            .iter()
            .any(|o| (g - sign * *o / o.length()).length() <= GRADIENT_TOLERANCE);
        if !matches {
            out.violations.push(format!(
                "gradient {g} at {p} (sdf {s}) is not sign * (p - closest) / d for a \
                 brute-force closest point"
            ));
        }
    }
    out
}

/// Runs `sample_free` on `mesh` and checks every row; returns (rows with an unambiguous sign,
/// rows whose gradient was checked, rows nearest a face's inside).
fn check_free_samples(name: &str, mesh: &TriMesh, n: usize, seed: u64) -> [usize; 3] {
    let free = sample_free(mesh, &Bvh::new(mesh), n, seed);
    assert_eq!((free.rows, free.cols), (n, FREE_COLUMNS), "{name}");
    let mut counts = [0; 3];
    let mut violations = Vec::new();
    for r in 0..free.rows {
        let check = check_row(mesh, free.row(r));
        counts[0] += check.sign_unambiguous as usize;
        counts[1] += check.gradient_checked as usize;
        counts[2] += check.nearest_in_face as usize;
        violations.extend(
            check
                .violations
                .into_iter()
                .map(|v| format!("row {r}: {v}")),
        );
    }
    assert!(
        violations.is_empty(),
        "{name}: {} of {n} rows disagree with the brute force, first: {:#?}",
        violations.len(),
        &violations[..violations.len().min(5)]
    );
    counts
}

/// A bumpy height field over [-0.7, 0.7]^2, 12 x 12 cells (288 triangles): points of the unit
/// ball lie in front of it, behind it and beyond its border (nearest an edge or a corner).
fn bumpy_height_field() -> TriMesh {
    TriMesh::height_field([-0.7, -0.7], [0.7, 0.7], [12, 12], |x, y| {
        0.2 * (4.0 * x).sin() * (3.0 * y).cos() + 0.1 * x
    })
}

/// A closed tetrahedron with no vertical face and no horizontal edge (so that few offsets
/// are horizontal, where the sign is a tie), containing the origin.
fn tetrahedron() -> TriMesh {
    TriMesh::new(
        vec![
            DVec3::new(0.1, -0.2, 0.55),
            DVec3::new(0.6, 0.1, -0.3),
            DVec3::new(-0.5, 0.4, -0.2),
            DVec3::new(-0.2, -0.6, -0.4),
        ],
        vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
    )
}

/// A closed box 0.9 x 0.6 x 0.4, tilted so that none of its faces is vertical (12 triangles).
fn tilted_box() -> TriMesh {
    let rotation = DMat3::from_rotation_x(0.4) * DMat3::from_rotation_y(-0.3);
    let half = DVec3::new(0.45, 0.3, 0.2);
    // Vertex i has the corner signs of bits 0, 1, 2 of i along x, y, z.
    let vertices = (0..8)
        .map(|i| {
            let s = |bit: u32| if i >> bit & 1 == 1 { 1.0 } else { -1.0 };
            rotation * (half * DVec3::new(s(0), s(1), s(2)))
        })
        .collect();
    // Each face as a cycle of four corners, split along one diagonal.
    let quads = [
        [0, 2, 6, 4],
        [1, 3, 7, 5],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 1, 3, 2],
        [4, 5, 7, 6],
    ];
    let triangles = quads
        .iter()
        .flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]])
        .collect();
    TriMesh::new(vertices, triangles)
}

/// Every row of `sample_free` matches the brute force on three small meshes. Ties (two
/// triangles equally near with offsets of either sign, or an offset of z ~ 0) happen on sets
/// of measure zero, so at least 90% of rows must have had an unambiguous sign; and the
/// meshes must have exercised both the face and the edge/corner branch, and the gradient.
#[test]
fn free_samples_match_a_brute_force_over_all_triangles() {
    let n = 2000;
    for (name, mesh, seed) in [
        ("bumpy height field", bumpy_height_field(), 3),
        ("tetrahedron", tetrahedron(), 4),
        ("tilted box", tilted_box(), 5),
    ] {
        let [unambiguous, gradients, in_face] = check_free_samples(name, &mesh, n, seed);
        assert!(
            unambiguous * 10 >= n * 9,
            "{name}: {unambiguous} of {n} signs unambiguous"
        );
        assert!(
            gradients * 10 >= n * 9,
            "{name}: {gradients} of {n} gradients checked"
        );
        assert!(
            in_face >= n / 20 && n - in_face >= n / 20,
            "{name}: {in_face} of {n} nearest a face's inside"
        );
    }
}

/// The row check itself fails on wrong rows: a correct row of the tetrahedron with its sign
/// flipped, its distance off by 5e-6 (5x the tolerance), or its gradient reversed.
#[test]
fn the_free_sample_check_flags_wrong_rows() {
    let mesh = tetrahedron();
    let free = sample_free(&mesh, &Bvh::new(&mesh), 200, 9);
    let r = (0..free.rows)
        .find(|&r| {
            let c = check_row(&mesh, free.row(r));
            c.violations.is_empty() && c.sign_unambiguous && c.gradient_checked
        })
        .expect("a row with an unambiguous sign and a checked gradient");
    let row: [f32; FREE_COLUMNS] = free.row(r).try_into().unwrap();
    let mut flipped = row;
    flipped[3] = -flipped[3];
    let mut far = row;
    far[3] += row[3].signum() * 5e-6;
    let mut reversed = row;
    for g in &mut reversed[4..7] {
        *g = -*g;
    }
    for (what, bad) in [
        ("flipped sign", flipped),
        ("distance", far),
        ("gradient", reversed),
    ] {
        assert!(
            !check_row(&mesh, &bad).violations.is_empty(),
            "{what}: {bad:?} passed"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Hidden-surface removal against a brute-force ray test.
// ---------------------------------------------------------------------------------------------

/// Möller-Trumbore for the ray `o + t * (0, 0, 1)` against triangle `abc`: the ray parameter
/// of the hit when all three barycentric coordinates are >= -`tolerance`, else `None` (also
/// for a triangle whose plane contains the ray's direction: no single hit).
fn ray_up_hit(o: DVec3, [a, b, c]: [DVec3; 3], tolerance: f64) -> Option<f64> {
    let (e1, e2) = (b - a, c - a);
    let pvec = DVec3::Z.cross(e2);
    let det = e1.dot(pvec);
    if det.abs() <= 1e-12 * e1.length() * e2.length() {
        return None;
    }
    let s = o - a;
    let qvec = s.cross(e1);
    let u = s.dot(pvec) / det;
    let v = DVec3::Z.dot(qvec) / det;
    let w = 1.0 - u - v;
    (u >= -tolerance && v >= -tolerance && w >= -tolerance).then(|| e2.dot(qvec) / det)
}

/// The vertices whose +z ray hits, farther than `min_distance`, a triangle of `mesh` that
/// does not contain them: every vertex against every triangle.
fn hidden_by_brute_force(mesh: &TriMesh, cfg: &HiddenConfig) -> Vec<bool> {
    (0..mesh.vertices.len() as u32)
        .map(|v| {
            (0..mesh.triangles.len()).any(|t| {
                !mesh.triangles[t].contains(&v)
                    && ray_up_hit(
                        mesh.vertices[v as usize],
                        mesh.corners(t),
                        cfg.barycentric_tolerance,
                    )
                    .is_some_and(|hit| hit > cfg.min_distance)
            })
        })
        .collect()
}

/// Drops the vertices no triangle uses, keeping the order of the others.
fn drop_unused(mesh: &TriMesh) -> TriMesh {
    let mut new_index = vec![None; mesh.vertices.len()];
    for t in &mesh.triangles {
        for &v in t {
            new_index[v as usize] = Some(0);
        }
    }
    let mut vertices = Vec::new();
    for (i, slot) in new_index.iter_mut().enumerate() {
        if slot.is_some() {
            *slot = Some(vertices.len() as u32);
            vertices.push(mesh.vertices[i]);
        }
    }
    let triangles = mesh
        .triangles
        .iter()
        .map(|t| t.map(|v| new_index[v as usize].unwrap()))
        .collect();
    TriMesh::new(vertices, triangles)
}

/// Hidden-surface removal as `hidden.rs` describes it, on the brute-force ray test: remove the
/// triangles with a hidden vertex and the vertices left in none, until nothing is hidden or
/// `max_iterations` rounds ran. Returns the mesh and the rounds run.
fn remove_hidden_by_brute_force(mesh: &TriMesh, cfg: &HiddenConfig) -> (TriMesh, usize) {
    let mut mesh = drop_unused(mesh);
    let mut rounds = 0;
    while rounds < cfg.max_iterations {
        let hidden = hidden_by_brute_force(&mesh, cfg);
        rounds += 1;
        if !hidden.contains(&true) {
            break;
        }
        mesh.triangles
            .retain(|t| !t.iter().any(|&v| hidden[v as usize]));
        mesh = drop_unused(&mesh);
    }
    (mesh, rounds)
}

/// The triangles of `mesh` as their corner positions, in order.
fn triangle_positions(mesh: &TriMesh) -> Vec<[DVec3; 3]> {
    (0..mesh.triangles.len()).map(|t| mesh.corners(t)).collect()
}

/// One mesh of the parts, in order (vertex indices shifted).
fn union(parts: &[TriMesh]) -> TriMesh {
    let mut out = TriMesh::default();
    for part in parts {
        let base = out.vertices.len() as u32;
        out.vertices.extend_from_slice(&part.vertices);
        out.triangles
            .extend(part.triangles.iter().map(|t| t.map(|v| v + base)));
    }
    out
}

/// Checks `remove_hidden` on `input` against the brute force; returns how many input
/// vertices the brute force finds hidden.
/// - `hidden_vertices` of the input flags exactly the vertices the brute force finds hidden:
///   every vertex the first round removes was hidden by the input mesh, and no other;
/// - no vertex of the output is hidden by an output triangle (brute force);
/// - the output is the brute-force removal's, triangle for triangle, with as many rounds.
fn check_hidden_removal(name: &str, input: &TriMesh, cfg: &HiddenConfig) -> usize {
    let want = hidden_by_brute_force(input, cfg);
    let got = hidden_vertices(input, cfg);
    for (v, (w, g)) in want.iter().zip(&got).enumerate() {
        assert_eq!(
            g, w,
            "{name}: vertex {v} at {} hidden_vertices says {g}, the brute force {w}",
            input.vertices[v]
        );
    }
    let mut out = input.clone();
    let stats = remove_hidden(&mut out, cfg);
    let still = hidden_by_brute_force(&out, cfg);
    if let Some(v) = still.iter().position(|h| *h) {
        panic!("{name}: output vertex {} is hidden", out.vertices[v]);
    }
    let (reference, rounds) = remove_hidden_by_brute_force(input, cfg);
    assert_eq!(out.vertices, reference.vertices, "{name}: kept vertices");
    assert_eq!(
        triangle_positions(&out),
        triangle_positions(&reference),
        "{name}: kept triangles"
    );
    assert_eq!(stats.iterations, rounds, "{name}: rounds");
    assert_eq!(
        stats.removed_vertices,
        input.vertices.len() - out.vertices.len(),
        "{name}"
    );
    want.iter().filter(|h| **h).count()
}

/// The floor of the hand-counted case: the plane z = 0 over [-1, 1]^2, 10 x 10 cells (vertex
/// (i, j) at x = -1 + 0.2 i, y = -1 + 0.2 j; 121 vertices, 200 triangles).
fn floor_plane() -> TriMesh {
    TriMesh::height_field([-1.0, -1.0], [1.0, 1.0], [10, 10], |_, _| 0.0)
}

/// The default `[hidden]` settings (`configs/preprocess.toml`).
fn default_hidden() -> HiddenConfig {
    PreprocessConfig::default().hidden
}

/// Floating sheets over a plane, counted by hand:
/// - sheet A at z = 0.4 over x in [-0.27, 0.43], y in [-0.45, 0.25] (3 x 3 cells: 16 vertices,
///   18 triangles) covers the floor vertices x in {-0.2, 0, 0.2, 0.4}, y in {-0.4, ..., 0.2}:
///   16 hidden. Its edges and diagonals pass through no floor vertex.
/// - sheet B at z = 5e-8, half the default `min_distance`, over [0.55, 0.95]^2 (1 cell: 4
///   vertices, 2 triangles) covers 4 floor vertices, not hidden: the hit is too close.
/// - triangle T at z = 0.3 with corners (-0.7, 0.5), (-0.3 - 1e-11, 0.5), (-0.7, 0.9 - 1e-11):
///   its slanted edge lies 1e-11 inside the line x + y = 0.2. It covers (-0.6, 0.6) and, only
///   by the barycentric tolerance (1e-9; the two lie ~2.5e-11 outside in barycentric terms),
///   (-0.4, 0.6) and (-0.6, 0.8): 3 hidden.
///
/// Hidden: 16 + 3 = 19 floor vertices, and none of the sheets'. Removed triangles: those with
/// a hidden vertex. Around A's 4 x 4 block of vertices (i in 4..=7, j in 3..=6) they are the
/// 25 cells i in 3..=7, j in 2..=6, both triangles of each but one in the cell left of the
/// block's top-left corner and one right of its bottom-right corner (a cell's diagonal rises
/// from (i, j) to (i + 1, j + 1)): 50 - 2 = 48. Around T's three, (2, 8), (3, 8) and (2, 9):
/// six triangles touch each vertex, 14 distinct. Every other floor vertex keeps a triangle.
/// So 144 - 19 = 125 vertices and 221 - 48 - 14 = 159 triangles remain, in two rounds (the
/// second finds nothing hidden).
#[test]
fn removes_exactly_the_vertices_under_the_floating_sheets() {
    let delta = 1e-11;
    let sheet_a = TriMesh::height_field([-0.27, -0.45], [0.43, 0.25], [3, 3], |_, _| 0.4);
    let sheet_b = TriMesh::height_field([0.55, 0.55], [0.95, 0.95], [1, 1], |_, _| 5e-8);
    let t = TriMesh::new(
        vec![
            DVec3::new(-0.7, 0.5, 0.3),
            DVec3::new(-0.3 - delta, 0.5, 0.3),
            DVec3::new(-0.7, 0.9 - delta, 0.3),
        ],
        vec![[0, 1, 2]],
    );
    let input = union(&[floor_plane(), sheet_a, sheet_b, t]);
    assert_eq!((input.vertices.len(), input.triangles.len()), (144, 221));
    let cfg = default_hidden();
    assert_eq!(
        (cfg.min_distance, cfg.barycentric_tolerance),
        (1e-7, 1e-9),
        "the counts below assume the default [hidden] settings"
    );

    let near = |v: DVec3, x: f64, y: f64| (v.x - x).abs() < 1e-9 && (v.y - y).abs() < 1e-9;
    let under_a =
        |v: DVec3| v.z == 0.0 && (-0.27..=0.43).contains(&v.x) && (-0.45..=0.25).contains(&v.y);
    let under_t = |v: DVec3| {
        v.z == 0.0
            && [(-0.6, 0.6), (-0.4, 0.6), (-0.6, 0.8)]
                .iter()
                .any(|&(x, y)| near(v, x, y))
    };
    let hidden = hidden_vertices(&input, &cfg);
    for (v, &h) in input.vertices.iter().zip(&hidden) {
        assert_eq!(h, under_a(*v) || under_t(*v), "vertex {v}");
    }
    assert_eq!(check_hidden_removal("floating sheets", &input, &cfg), 19);

    let mut out = input.clone();
    let stats = remove_hidden(&mut out, &cfg);
    assert_eq!((stats.iterations, stats.removed_vertices), (2, 19));
    assert_eq!((out.vertices.len(), out.triangles.len()), (125, 159));
    assert!(
        out.vertices.iter().all(|v| !under_a(*v) && !under_t(*v)),
        "a covered floor vertex was kept"
    );

    // The two settings matter exactly where the construction says: without `min_distance`
    // sheet B hides its 4 floor vertices (23), without the tolerance T hides 1 (17).
    let no_min = HiddenConfig {
        min_distance: 0.0,
        ..cfg.clone()
    };
    let exact = HiddenConfig {
        barycentric_tolerance: 0.0,
        ..cfg.clone()
    };
    assert_eq!(check_hidden_removal("no min_distance", &input, &no_min), 23);
    assert_eq!(check_hidden_removal("no tolerance", &input, &exact), 17);
}

/// A bumpy face-like height field (16 x 16 cells over [-1, 1]^2) with a "nose" flap: a sheet
/// x in [-0.27, 0.23] bent along three quarters of a circle in the y-z plane (centre y = 0.03,
/// z = 0.35, radius 0.21) from below its centre round the front and over the top, so that
/// its upper half overhangs its lower half, and the whole flap overhangs the floor. The
/// arc's angles are not symmetric about the horizontal, so no lower vertex lies exactly under
/// an upper one, and no flap edge lies over a floor vertex.
fn floor_with_flap() -> TriMesh {
    let floor = TriMesh::height_field([-1.0, -1.0], [1.0, 1.0], [16, 16], |x, y| {
        0.08 * (3.0 * x).sin() * (2.0 * y).cos()
    });
    let (columns, segments) = (5, 11);
    let (from, to) = (
        -std::f64::consts::FRAC_PI_2 + 0.1,
        std::f64::consts::PI - 0.05,
    );
    let mut flap = TriMesh::default();
    for k in 0..=segments {
        let angle = from + (to - from) * k as f64 / segments as f64;
        for i in 0..=columns {
            let x = -0.27 + 0.5 * i as f64 / columns as f64;
            flap.vertices.push(DVec3::new(
                x,
                0.03 + 0.21 * angle.cos(),
                0.35 + 0.21 * angle.sin(),
            ));
        }
    }
    let index = |i: u32, k: u32| k * (columns + 1) + i;
    for k in 0..segments {
        for i in 0..columns {
            let (a, b, c, d) = (
                index(i, k),
                index(i + 1, k),
                index(i + 1, k + 1),
                index(i, k + 1),
            );
            flap.triangles.extend([[a, b, c], [a, c, d]]);
        }
    }
    union(&[floor, flap])
}

/// A bumpy floor under 40 random small triangles ("debris") at z in about [0.05, 0.7], which
/// overhang the floor and each other at random angles.
fn floor_with_debris(seed: u64) -> TriMesh {
    let floor = TriMesh::height_field([-1.0, -1.0], [1.0, 1.0], [12, 12], |x, y| {
        0.05 * (5.0 * x).cos() * (4.0 * y).sin()
    });
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut debris = TriMesh::default();
    for t in 0..40u32 {
        let centre = DVec3::new(
            rng.random_range(-0.8..0.8),
            rng.random_range(-0.8..0.8),
            rng.random_range(0.15..0.6),
        );
        for _ in 0..3 {
            let offset = DVec3::new(
                rng.random_range(-0.25..0.25),
                rng.random_range(-0.25..0.25),
                rng.random_range(-0.1..0.1),
            );
            debris.vertices.push(centre + offset);
        }
        debris.triangles.push([3 * t, 3 * t + 1, 3 * t + 2]);
    }
    union(&[floor, debris])
}

/// On meshes with overhangs, `hidden_vertices` and `remove_hidden` agree with the brute force
/// (see `check_hidden_removal`), and something is hidden in each (else the check is empty).
#[test]
fn hidden_surface_removal_matches_a_brute_force_ray_test() {
    let cfg = default_hidden();
    for (name, mesh) in [
        ("floor with a flap", floor_with_flap()),
        ("floor with debris", floor_with_debris(1)),
        ("floor with other debris", floor_with_debris(2)),
    ] {
        let hidden = check_hidden_removal(name, &mesh, &cfg);
        assert!(hidden >= 10, "{name}: only {hidden} vertices hidden");
    }
}

// ---------------------------------------------------------------------------------------------
// `.npy` against files written by numpy.
// ---------------------------------------------------------------------------------------------

/// A fixture of `scripts/npy-fixtures.py`.
fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/npy")
        .join(name)
}

/// The fixtures the reader accepts, with the shape and values the script wrote (the script
/// gives the values as bit patterns; they are compared bit for bit, so -0.0 is not 0.0).
fn accepted_fixtures() -> Vec<(&'static str, usize, usize, Vec<f32>)> {
    vec![
        // -0.0 (0x80000000), the subnormal nearest 1e-38 (0x006CE3EE), the float32 nearest
        // 3.4e38 (0x7F7FC99E), 1.5, -0.1 (0xBDCCCCCD), 7.0.
        (
            "f32_3x2.npy",
            3,
            2,
            vec![-0.0, 1e-38, 3.4e38, 1.5, -0.1, 7.0],
        ),
        ("f32_0x7.npy", 0, 7, vec![]),
        // -1.0, -0.75, ..., 1.75.
        (
            "f32_2x6.npy",
            2,
            6,
            (0..12).map(|i| i as f32 * 0.25 - 1.0).collect(),
        ),
        ("f32_1x1.npy", 1, 1, vec![std::f32::consts::PI]),
    ]
}

fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

/// The values above are the script's bit patterns (guards the f32 literals' rounding).
#[test]
fn the_stated_values_are_the_scripts_bit_patterns() {
    let fixtures = accepted_fixtures();
    let [(_, _, _, a), _, _, (_, _, _, pi)] = &fixtures[..] else {
        unreachable!()
    };
    assert_eq!(
        bits(a),
        [
            0x8000_0000,
            0x006C_E3EE,
            0x7F7F_C99E,
            0x3FC0_0000,
            0xBDCC_CCCD,
            0x40E0_0000
        ]
    );
    assert_eq!(bits(pi), [0x4049_0FDB]);
    assert_eq!(
        bits(&written_by_imface().data),
        [
            0x3F00_0000,
            0x8000_0000,
            0x006C_E3EE,
            0x7F7F_C99E,
            0xBFC0_0000,
            0x40E0_0000
        ]
    );
}

/// `read_npy` reads each file numpy wrote to exactly the shape and values written.
#[test]
fn numpy_files_read_to_the_values_numpy_wrote() {
    for (name, rows, cols, values) in accepted_fixtures() {
        let a = read_npy(&fixture(name)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((a.rows, a.cols), (rows, cols), "{name}");
        assert_eq!(bits(&a.data), bits(&values), "{name}");
    }
}

/// `npy_bytes` of the same values is numpy's file byte for byte: the same header text,
/// padding (numpy pads for 64-byte alignment and leaves room to grow the shape) and data.
#[test]
fn npy_bytes_equal_the_files_numpy_wrote() {
    for (name, rows, cols, values) in accepted_fixtures() {
        let numpy = std::fs::read(fixture(name)).unwrap();
        let ours = npy_bytes(&Array2::new(rows, cols, values));
        assert!(
            ours == numpy,
            "{name}: ours {:?}\nnumpy {:?}",
            String::from_utf8_lossy(&ours),
            String::from_utf8_lossy(&numpy)
        );
    }
}

/// Files numpy wrote that are not 2-D little-endian float32 in C order are refused, each with
/// an error that names the file and says why.
#[test]
fn numpy_files_of_other_kinds_are_refused_naming_the_file() {
    let not_f4 = "npy: expected a little-endian float32 C-order array";
    let not_2d = "npy: expected a 2-D array";
    for (name, why) in [
        ("f64_2x2.npy", not_f4),
        ("f32_fortran_2x3.npy", not_f4),
        ("f32_big_endian_2x2.npy", not_f4),
        ("f32_1d_3.npy", not_2d),
        ("f32_3d_2x2x2.npy", not_2d),
    ] {
        let path = fixture(name);
        assert!(path.exists(), "{name}: run scripts/npy-fixtures.py");
        let err = read_npy(&path).unwrap_err().to_string();
        assert_eq!(err, format!("{}: {why}", path.display()), "{name}");
    }
}

/// The values of `written_by_imface.npy` (the script asserts the same bit patterns after
/// `numpy.load`): 0.5, -0.0, the subnormal nearest 1e-38; 3.4e38, -1.5, 7.0.
fn written_by_imface() -> Array2 {
    Array2::new(2, 3, vec![0.5, -0.0, 1e-38, 3.4e38, -1.5, 7.0])
}

/// The committed `written_by_imface.npy`, which the script checks with `numpy.load`, is still
/// exactly what the project's writer produces.
#[test]
fn the_file_numpy_loads_is_what_the_writer_writes() {
    let path = fixture("written_by_imface.npy");
    let committed = std::fs::read(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; run `cargo test -p imface-data --test independent_references -- \
             --ignored regenerate`, then scripts/npy-fixtures.py",
            path.display()
        )
    });
    assert!(
        committed == npy_bytes(&written_by_imface()),
        "the writer's output changed: regenerate the file and rerun scripts/npy-fixtures.py"
    );
    assert_eq!(
        bits(&read_npy(&path).unwrap().data),
        bits(&written_by_imface().data)
    );
}

/// Rewrites `written_by_imface.npy` with the project's writer (then run the script, which
/// `numpy.load`s it).
#[test]
#[ignore = "rewrites data/tests/fixtures/npy/written_by_imface.npy"]
fn regenerate_written_by_imface() {
    let path = fixture("written_by_imface.npy");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_npy(&path, &written_by_imface()).unwrap();
}
