//! The vertex normals of [`mesh_sdf`], checked against geometry known in closed form.
//!
//! The meshing's own unit tests give its gradient closure a constant field, and the CLI tests
//! only check that a mesh has normals. Here the normals are compared with what they must be:
//! - a sphere |p| - r meshed with its analytic gradient p/|p|: every normal is the radial unit
//!   vector at its vertex, points outward and agrees with the triangles' winding, and every
//!   vertex lies within the interpolation error that the grid spacing allows;
//! - a bumpy ellipsoid (not a distance function: its gradient norm is far from 1) meshed with a
//!   gradient closure of central differences of the SDF: the normals are exactly that closure's
//!   value normalised (so a mesher that ignored the closure, flipped it or did not normalise it
//!   fails), and that value is the analytic gradient's direction;
//! - the sphere meshed without a closure: the mesher's own finite-difference normals are still
//!   radial to within a few degrees, and `normals: false` gives none.
use glam::DVec3;
use imface_geometry::TriMesh;
use imface_geometry::meshing::{MeshOptions, Strategy, mesh_sdf};

/// The sphere's radius.
const R: f64 = 0.6;
/// Cells per axis over [-1, 1].
const RESOLUTION: u32 = 64;

fn sphere(points: &[[f32; 3]]) -> Vec<f32> {
    points
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - R as f32)
        .collect()
}

/// grad(|p| - r) = p / |p|.
fn sphere_gradient(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    points
        .iter()
        .map(|p| {
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            [p[0] / n, p[1] / n, p[2] / n]
        })
        .collect()
}

fn opts(strategy: Strategy) -> MeshOptions {
    MeshOptions {
        resolution: RESOLUTION,
        strategy,
        ..Default::default()
    }
}

fn f64_point(p: &[f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

fn f32_point(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Per vertex, the sum of its triangles' (b - a) x (c - a) (twice their area vectors): the
/// direction the triangles' winding gives the surface there.
fn winding_normals(m: &TriMesh) -> Vec<DVec3> {
    let mut out = vec![DVec3::ZERO; m.vertices.len()];
    for t in &m.triangles {
        let [a, b, c] = t.map(|i| m.vertices[i as usize]);
        let area = (b - a).cross(c - a);
        for i in t {
            out[*i as usize] += area;
        }
    }
    out
}

/// A mesh of the sphere, checked for size and for the radius of its vertices.
fn sphere_mesh(gradient: bool) -> TriMesh {
    let mut grad = sphere_gradient;
    let (m, stats) = if gradient {
        mesh_sdf(&opts(Strategy::Sparse), &mut sphere, Some(&mut grad)).unwrap()
    } else {
        mesh_sdf(&opts(Strategy::Sparse), &mut sphere, None).unwrap()
    };
    // A sphere of radius 0.6 at 64 cells over [-1, 1] crosses thousands of cells.
    assert!(m.vertices.len() > 5000, "{} vertices", m.vertices.len());
    assert_eq!(stats.gradient_points, m.vertices.len());
    // Where each vertex lies: marching cubes puts it at the zero of the linear interpolation of
    // the corner values along a crossed edge of length h = 2 / 64. For f = |p| - r, f(v) is the
    // vertex's distance to the sphere, and f differs from its linear interpolant on the edge by
    // at most M h^2 / 8, M the bound of f's second derivative along the edge: (1 - cos^2) / |p|
    // <= 1 / |p|, and every point of a crossed edge is within h of its outside end, so |p| >=
    // r - h. f is convex, so it lies below its interpolant: the vertex is inside the sphere (up to
    // the f32 rounding of the corner values, ~1e-7) and at most h^2 / (8 (r - h)) = 2.1e-4 (0.04 %
    // of r) below it.
    let h = 2.0 / RESOLUTION as f64;
    let below = h * h / (8.0 * (R - h));
    for v in &m.vertices {
        let f = v.length() - R;
        assert!(
            f <= 1e-6 && f >= -below - 1e-6,
            "vertex {v} is {f} from the sphere (bound -{below})"
        );
    }
    m
}

#[test]
fn sphere_normals_from_its_gradient_are_radial_outward_and_match_the_winding() {
    let m = sphere_mesh(true);
    let normals = m.normals.as_ref().expect("normals were asked for");
    assert_eq!(normals.len(), m.vertices.len());
    let winding = winding_normals(&m);
    for ((v, n), w) in m.vertices.iter().zip(normals).zip(&winding) {
        // The analytic normal p / |p| at the vertex; the closure sees the vertex in f32 and
        // returns f32 components, so the two agree to f32 rounding (~1e-7), far inside 1e-5.
        let radial = v.normalize();
        assert!((*n - radial).length() < 1e-5, "normal {n} at {v}");
        // Outward: the sphere's outside is where |p| grows.
        assert!(n.dot(*v) > 0.0, "normal {n} at {v} points inward");
        // And on the side the triangles' winding calls outside.
        assert!(n.dot(*w) > 0.0, "normal {n} at {v} against the winding {w}");
    }
}

/// A bumpy ellipsoid, not a distance: q(p) - 1 + k sin(6x) cos(5y), with q = |(x/a, y/b, z/c)|.
const AXES: [f64; 3] = [0.7, 0.55, 0.45];
const BUMP: f64 = 0.03;

fn ellipsoid(p: DVec3) -> f64 {
    let q = (p / DVec3::from(AXES)).length();
    q - 1.0 + BUMP * (6.0 * p.x).sin() * (5.0 * p.y).cos()
}

/// Its gradient by hand: grad q = (x / a^2, y / b^2, z / c^2) / q, plus the bump's
/// k (6 cos(6x) cos(5y), -5 sin(6x) sin(5y), 0).
fn ellipsoid_gradient(p: DVec3) -> DVec3 {
    let a2 = DVec3::from(AXES) * DVec3::from(AXES);
    let q = (p / DVec3::from(AXES)).length();
    p / a2 / q
        + BUMP
            * DVec3::new(
                6.0 * (6.0 * p.x).cos() * (5.0 * p.y).cos(),
                -5.0 * (6.0 * p.x).sin() * (5.0 * p.y).sin(),
                0.0,
            )
}

/// Central differences of [`ellipsoid`] in f64, step 1e-5: truncation error ~h^2 |f'''| / 6
/// (~1e-8 here), rounding ~1e-16 / h = 1e-11.
fn ellipsoid_central_differences(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    const STEP: f64 = 1e-5;
    points
        .iter()
        .map(|p| {
            let p = f64_point(p);
            let d = |e: DVec3| (ellipsoid(p + e * STEP) - ellipsoid(p - e * STEP)) / (2.0 * STEP);
            f32_point(DVec3::new(d(DVec3::X), d(DVec3::Y), d(DVec3::Z)))
        })
        .collect()
}

#[test]
fn normals_are_the_gradient_closures_value_normalised() {
    let mut sdf = |points: &[[f32; 3]]| -> Vec<f32> {
        points
            .iter()
            .map(|p| ellipsoid(f64_point(p)) as f32)
            .collect()
    };
    let mut grad = ellipsoid_central_differences;
    // Dense: the gradient norm reaches ~2.2, so the sparse path's 1-Lipschitz refinement test
    // (margin 1) does not hold for this SDF.
    let (m, _) = mesh_sdf(&opts(Strategy::Dense), &mut sdf, Some(&mut grad)).unwrap();
    assert!(m.vertices.len() > 3000, "{} vertices", m.vertices.len());
    let normals = m.normals.as_ref().expect("normals were asked for");
    let mut off_unit = 0.0f64;
    for (v, n) in m.vertices.iter().zip(normals) {
        // The closure's value at the vertex as the mesher hands it over (in f32).
        let g = f64_point(&ellipsoid_central_differences(&[f32_point(*v)])[0]);
        off_unit = off_unit.max((g.length() - 1.0).abs());
        // Exactly that value normalised (the same f64 arithmetic: only rounding apart).
        assert!(
            (*n - g.normalize()).length() < 1e-12,
            "normal {n} vs closure {g} at {v}"
        );
        assert!((n.length() - 1.0).abs() < 1e-12, "normal {n} is not unit");
        // And the analytic gradient's direction: the central differences are accurate to ~1e-8,
        // the f32 hand-over to ~1e-7.
        let exact = ellipsoid_gradient(*v).normalize();
        assert!(
            (*n - exact).length() < 1e-5,
            "normal {n} vs analytic {exact} at {v}"
        );
        // Outward: grad f . p = q + k (6x cos 6x cos 5y - 5y sin 6x sin 5y) >= 0.97 - 0.19 > 0 on
        // this surface (|6x cos 6x| <= 3.3 and |5y sin 5y| <= 2.9 for |x| <= 0.75, |y| <= 0.6).
        assert!(n.dot(*v) > 0.0, "normal {n} at {v} points inward");
    }
    // The closure's gradients are far from unit (1 / a .. 1 / c = 1.4 .. 2.2 before the bump), so
    // a mesher that did not normalise them would fail the unit check above.
    assert!(off_unit > 0.3, "largest | |grad| - 1 | is only {off_unit}");
    // The 1e-12 agreement can only come from the closure: the mesher's own normals (finite
    // differences of the f32 SDF at a quarter voxel) differ from it by far more.
    let (fd, _) = mesh_sdf(&opts(Strategy::Dense), &mut sdf, None).unwrap();
    assert_eq!(fd.vertices, m.vertices);
    let apart = fd
        .normals
        .unwrap()
        .iter()
        .zip(normals)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    assert!(
        apart > 1e-9,
        "the fallback normals are {apart} from the closure's"
    );
}

#[test]
fn normals_without_a_gradient_are_radial_and_can_be_turned_off() {
    let m = sphere_mesh(false);
    let normals = m
        .normals
        .as_ref()
        .expect("without a closure the mesher differentiates the SDF itself");
    // Central differences at a quarter voxel (h = 2 / 64 / 4) of |p| - r at |p| ~ 0.6: the
    // truncation error of each component is ~h^2 / (6 r^2) ~ 3e-5 and the f32 rounding of the
    // values ~1e-7 / h ~ 1e-5, a thousandth of a degree: the mean angle to the radial direction
    // is far inside 5 degrees, and every normal points outward.
    let mut sum = 0.0;
    for (v, n) in m.vertices.iter().zip(normals) {
        assert!((n.length() - 1.0).abs() < 1e-12, "normal {n} is not unit");
        assert!(n.dot(*v) > 0.0, "normal {n} at {v} points inward");
        sum += n.dot(v.normalize()).clamp(-1.0, 1.0).acos().to_degrees();
    }
    let mean = sum / m.vertices.len() as f64;
    assert!(
        mean < 5.0,
        "mean angle to the radial direction {mean} degrees"
    );
    // With normals turned off, none, whether or not a closure is given.
    let off = MeshOptions {
        normals: false,
        ..opts(Strategy::Sparse)
    };
    let (plain, stats) = mesh_sdf(&off, &mut sphere, None).unwrap();
    assert!(plain.normals.is_none());
    assert_eq!(stats.gradient_points, 0);
    let mut grad = sphere_gradient;
    let (plain, _) = mesh_sdf(&off, &mut sphere, Some(&mut grad)).unwrap();
    assert!(plain.normals.is_none());
}
