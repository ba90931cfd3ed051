//! Meshing an SDF: where to evaluate it, then [`crate::marching_cubes`].
//!
//! The SDF is a batched closure (`&[[f32; 3]] -> Vec<f32>`), called
//! sequentially with up to `batch_size` points at a time, so that a network
//! evaluates many points per call on whatever device it runs on; a cheap
//! closure may parallelise inside itself.
//!
//! Two strategies give the same mesh for a true distance function:
//! - [`Strategy::Dense`]: every grid corner in the unit ball (8.8M at 256^3);
//! - [`Strategy::Sparse`] (default), coarse to fine: a grid of cells of
//!   `coarse_cell` voxels; a cell is refined into its 8 children when its
//!   corners change sign or every |s| at its corners is within `margin`
//!   times the cell diagonal (a 1-Lipschitz SDF whose zero set enters the
//!   cell has |s| <= diagonal at every corner, so for a true distance
//!   nothing is lost; a margin above 1 leaves room for a learnt SDF whose
//!   gradient norm exceeds 1, which the eikonal term keeps near 1);
//!   children share corners with their parent, so every value is computed
//!   once, and the last level's values are exactly the corner values that
//!   marching cubes reads.
//!
//! Vertex normals come from the SDF gradient at the vertex: a batched
//! gradient closure when given (a network's analytic gradient), else
//! central finite differences of the SDF (six more evaluations a vertex).
pub mod grid;
pub mod marching_cubes;

use crate::TriMesh;
use crate::error::{GeometryError, Result, ensure};
use glam::DVec3;
use grid::{Grid, Ijk, box_meets_ball};
use marching_cubes::{CornerValues, cell_case, extract};
use rayon::prelude::*;

/// A batched SDF: points in, one value per point out.
pub type SdfFn<'a> = dyn FnMut(&[[f32; 3]]) -> Vec<f32> + 'a;
/// A batched SDF gradient: points in, one gradient per point out.
pub type GradientFn<'a> = dyn FnMut(&[[f32; 3]]) -> Vec<[f32; 3]> + 'a;

/// Which grid corners meshing evaluates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Strategy {
    /// Every corner in the unit ball.
    Dense,
    /// Coarse to fine, refining only cells near the surface (the default).
    Sparse,
}

/// Grid resolutions meshing accepts (cells per axis; the paper's 256 lies well inside, 2048
/// already needs 8.6 billion corners' worth of grid addressing). i64 for clap's range parser.
pub const MESH_RESOLUTIONS: std::ops::Range<i64> = 2..2049;

/// Grid, strategy and batching of [`mesh_sdf`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshOptions {
    /// Cells per axis over [-1, 1] (the paper uses 256).
    pub resolution: u32,
    /// Dense or sparse (coarse-to-fine) evaluation of the grid.
    pub strategy: Strategy,
    /// Points per SDF call.
    pub batch_size: usize,
    /// Sparse: voxels per side of the coarsest cells (a power of two).
    pub coarse_cell: u32,
    /// Sparse: refine a cell when max |s| at its corners <= margin * its
    /// diagonal (or its corners change sign).
    pub margin: f32,
    /// Compute vertex normals (from the gradient closure or by finite
    /// differences); the mesh has none otherwise.
    pub normals: bool,
}

impl Default for MeshOptions {
    fn default() -> Self {
        Self {
            resolution: 256,
            strategy: Strategy::Sparse,
            batch_size: 1 << 16,
            coarse_cell: 16,
            margin: 1.0,
            normals: true,
        }
    }
}

/// What meshing cost.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct MeshStats {
    /// SDF values computed for the grid (not counting normals).
    pub sdf_evaluations: usize,
    /// Grid corners in the unit ball: what the dense path evaluates.
    pub corners_in_ball: usize,
    /// SDF calls made for the grid.
    pub sdf_calls: usize,
    /// Cells handed to marching cubes.
    pub cells_meshed: usize,
    /// Points whose gradient was computed (analytic or finite differences).
    pub gradient_points: usize,
}

/// A mesh of the zero level set of `sdf` and what it cost.
pub fn mesh_sdf(
    opts: &MeshOptions,
    sdf: &mut SdfFn<'_>,
    gradient: Option<&mut GradientFn<'_>>,
) -> Result<(TriMesh, MeshStats)> {
    ensure!(
        (MESH_RESOLUTIONS.start as u32..MESH_RESOLUTIONS.end as u32).contains(&opts.resolution),
        "mesh resolution {} is outside {}..{}",
        opts.resolution,
        MESH_RESOLUTIONS.start,
        MESH_RESOLUTIONS.end
    );
    ensure!(opts.batch_size > 0, "batch size must be positive");
    let grid = Grid::new(opts.resolution);
    let mut stats = MeshStats {
        corners_in_ball: count_corners_in_ball(&grid),
        ..Default::default()
    };
    let mut eval = Evaluator {
        sdf,
        batch: opts.batch_size,
        stats: &mut stats,
    };
    let mut mesh = match opts.strategy {
        Strategy::Dense => dense(&grid, &mut eval)?,
        Strategy::Sparse => sparse(&grid, opts, &mut eval)?,
    };
    if opts.normals && !mesh.vertices.is_empty() {
        let normals = match gradient {
            Some(g) => analytic_normals(&mesh, g, opts.batch_size)?,
            None => finite_difference_normals(&mesh, &mut eval, 0.25 * grid.voxel())?,
        };
        stats.gradient_points = mesh.vertices.len();
        mesh.normals = Some(normals);
    }
    tracing::debug!(?stats, "meshed");
    Ok((mesh, stats))
}

struct Evaluator<'s, 'f> {
    sdf: &'s mut SdfFn<'f>,
    batch: usize,
    stats: &'s mut MeshStats,
}

impl Evaluator<'_, '_> {
    /// Values at `points`, in batches, checked for length.
    fn eval(&mut self, points: &[[f32; 3]]) -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(points.len());
        for chunk in points.chunks(self.batch) {
            let v = (self.sdf)(chunk);
            if v.len() != chunk.len() {
                return Err(GeometryError::Closure(format!(
                    "the SDF returned {} values for {} points",
                    v.len(),
                    chunk.len()
                )));
            }
            out.extend(v);
            self.stats.sdf_calls += 1;
        }
        Ok(out)
    }

    fn eval_grid(&mut self, points: &[[f32; 3]]) -> Result<Vec<f32>> {
        self.stats.sdf_evaluations += points.len();
        self.eval(points)
    }
}

fn count_corners_in_ball(grid: &Grid) -> usize {
    let n = grid.corners_per_axis() as u32;
    (0..n)
        .into_par_iter()
        .map(|k| {
            let mut c = 0;
            for j in 0..n {
                for i in 0..n {
                    c += grid.in_ball([i, j, k]) as usize;
                }
            }
            c
        })
        .sum()
}

/// Every corner value, NaN outside the ball.
struct DenseValues {
    grid: Grid,
    values: Vec<f32>,
}

impl CornerValues for DenseValues {
    fn value(&self, c: Ijk) -> Option<f32> {
        let v = self.values[self.grid.corner_id(c) as usize];
        (!v.is_nan()).then_some(v)
    }
}

fn dense(grid: &Grid, eval: &mut Evaluator) -> Result<TriMesh> {
    let n = grid.corners_per_axis();
    let ids: Vec<u64> = (0..n * n * n)
        .into_par_iter()
        .filter(|&id| grid.in_ball(grid.corner_ijk(id)))
        .collect();
    let points: Vec<[f32; 3]> = ids
        .par_iter()
        .map(|&id| grid.position_f32(grid.corner_ijk(id)))
        .collect();
    let v = eval.eval_grid(&points)?;
    let mut values = vec![f32::NAN; (n * n * n) as usize];
    for (id, s) in ids.iter().zip(v) {
        // A NaN from the SDF would read as "not evaluated": same effect
        // (the cell is skipped), which is the safe outcome.
        values[*id as usize] = s;
    }
    let values = DenseValues {
        grid: *grid,
        values,
    };
    let r = grid.resolution;
    let cells: Vec<Ijk> = (0..r)
        .into_par_iter()
        .flat_map_iter(|k| {
            let values = &values;
            (0..r).flat_map(move |j| {
                (0..r)
                    .map(move |i| [i, j, k])
                    .filter(move |c| matches!(cell_case(values, *c), Some((case, _)) if case != 0 && case != 255))
            })
        })
        .collect();
    eval.stats.cells_meshed = cells.len();
    Ok(extract(grid, &values, cells))
}

/// Corner values stored in bricks of 8^3 corners, allocated where a value
/// is set: two array indexings a lookup (a hash map of the 1-2M values of
/// a 256^3 mesh was 3x slower), memory in proportion to the values.
struct BrickMap {
    /// Bricks per axis.
    bricks: u32,
    data: Vec<Option<Box<[f32; BRICK_VALUES]>>>,
}

const BRICK: u32 = 8;
const BRICK_VALUES: usize = (BRICK * BRICK * BRICK) as usize;

impl BrickMap {
    fn new(grid: Grid) -> Self {
        let bricks = (grid.corners_per_axis() as u32).div_ceil(BRICK);
        Self {
            bricks,
            data: (0..(bricks as usize).pow(3)).map(|_| None).collect(),
        }
    }

    fn slot(&self, c: Ijk) -> (usize, usize) {
        let b = c.map(|v| v / BRICK);
        let o = c.map(|v| v % BRICK);
        (
            (b[0] + self.bricks * (b[1] + self.bricks * b[2])) as usize,
            (o[0] + BRICK * (o[1] + BRICK * o[2])) as usize,
        )
    }

    fn contains(&self, c: Ijk) -> bool {
        let (b, o) = self.slot(c);
        self.data[b].as_ref().is_some_and(|v| !v[o].is_nan())
    }

    fn set(&mut self, c: Ijk, value: f32) {
        let (b, o) = self.slot(c);
        self.data[b].get_or_insert_with(|| Box::new([f32::NAN; BRICK_VALUES]))[o] = value;
    }
}

impl CornerValues for BrickMap {
    fn value(&self, c: Ijk) -> Option<f32> {
        let (b, o) = self.slot(c);
        let v = self.data[b].as_ref()?[o];
        (!v.is_nan()).then_some(v)
    }
}

fn sparse(grid: &Grid, opts: &MeshOptions, eval: &mut Evaluator) -> Result<TriMesh> {
    ensure!(
        opts.coarse_cell.is_power_of_two(),
        "coarse cell size {} is not a power of two",
        opts.coarse_cell
    );
    let r = grid.resolution;
    let mut size = opts.coarse_cell.min(r.next_power_of_two());
    let mut values = BrickMap::new(*grid);
    // Cells of the current level by their lower corner (in voxels).
    let per_axis = r.div_ceil(size);
    let mut cells: Vec<Ijk> = (0..per_axis)
        .flat_map(|k| (0..per_axis).flat_map(move |j| (0..per_axis).map(move |i| [i, j, k])))
        .map(|c| c.map(|v| v * size))
        .collect();
    loop {
        // Corners of this level's cells (clamped to the grid), in the ball,
        // not yet known.
        let corner = |cell: Ijk, c: u8| -> Ijk {
            let o = marching_cubes::corner_offset(c);
            [0, 1, 2].map(|a| (cell[a] + o[a] * size).min(r))
        };
        cells.retain(|&cell| {
            let lo = grid.position(cell);
            let hi = grid.position(corner(cell, 7));
            box_meets_ball(lo, hi)
        });
        let mut todo: Vec<u64> = cells
            .par_iter()
            .flat_map_iter(|&cell| (0..8u8).map(move |c| corner(cell, c)))
            .filter(|c| grid.in_ball(*c) && !values.contains(*c))
            .map(|c| grid.corner_id(c))
            .collect();
        todo.par_sort_unstable();
        todo.dedup();
        let points: Vec<[f32; 3]> = todo
            .par_iter()
            .map(|&id| grid.position_f32(grid.corner_ijk(id)))
            .collect();
        let v = eval.eval_grid(&points)?;
        for (id, s) in todo.into_iter().zip(v) {
            // A NaN stays "unknown" and its cells are skipped.
            values.set(grid.corner_ijk(id), s);
        }
        if size == 1 {
            break;
        }
        // Refine the cells the surface may cross.
        let diagonal = (3.0f64.sqrt() * size as f64 * grid.voxel()) as f32 * opts.margin;
        let half = size / 2;
        cells = cells
            .par_iter()
            .filter(|&&cell| {
                let mut hi = 0.0f32;
                let (mut neg, mut pos) = (false, false);
                for c in 0..8u8 {
                    if let Some(s) = values.value(corner(cell, c)) {
                        hi = hi.max(s.abs());
                        neg |= s < 0.0;
                        pos |= s >= 0.0;
                    }
                }
                // A cell straddling the sphere with no corner inside has
                // hi = 0 and is kept: its children may have some.
                (neg && pos) || hi <= diagonal
            })
            .flat_map_iter(|&cell| {
                (0..8u8).filter_map(move |c| {
                    let o = marching_cubes::corner_offset(c);
                    let child: Ijk = [0, 1, 2].map(|a| cell[a] + o[a] * half);
                    (child.iter().all(|&v| v < r)).then_some(child)
                })
            })
            .collect();
        size = half;
    }
    // The last level's cells are single voxels.
    cells.retain(|&c| matches!(cell_case(&values, c), Some((case, _)) if case != 0 && case != 255));
    eval.stats.cells_meshed = cells.len();
    Ok(extract(grid, &values, cells))
}

fn to_f32(v: &DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn analytic_normals(mesh: &TriMesh, g: &mut GradientFn<'_>, batch: usize) -> Result<Vec<DVec3>> {
    let points: Vec<[f32; 3]> = mesh.vertices.iter().map(to_f32).collect();
    let mut out = Vec::with_capacity(points.len());
    for chunk in points.chunks(batch) {
        let v = g(chunk);
        if v.len() != chunk.len() {
            return Err(GeometryError::Closure(format!(
                "the gradient returned {} values for {} points",
                v.len(),
                chunk.len()
            )));
        }
        out.extend(
            v.iter()
                .map(|d| DVec3::from(d.map(|x| x as f64)).normalize_or_zero()),
        );
    }
    Ok(out)
}

fn finite_difference_normals(
    mesh: &TriMesh,
    eval: &mut Evaluator,
    step: f64,
) -> Result<Vec<DVec3>> {
    let offsets = [
        DVec3::X,
        DVec3::NEG_X,
        DVec3::Y,
        DVec3::NEG_Y,
        DVec3::Z,
        DVec3::NEG_Z,
    ];
    let points: Vec<[f32; 3]> = mesh
        .vertices
        .iter()
        .flat_map(|v| offsets.iter().map(move |o| to_f32(&(*v + *o * step))))
        .collect();
    let s = eval.eval(&points)?;
    Ok(s.chunks(6)
        .map(|d| {
            DVec3::new(
                (d[0] - d[1]) as f64,
                (d[2] - d[3]) as f64,
                (d[4] - d[5]) as f64,
            )
            .normalize_or_zero()
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    const R0: f64 = 0.6;

    fn sphere(points: &[[f32; 3]]) -> Vec<f32> {
        points
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - R0 as f32)
            .collect()
    }

    fn opts(resolution: u32, strategy: Strategy) -> MeshOptions {
        MeshOptions {
            resolution,
            strategy,
            coarse_cell: 8,
            ..Default::default()
        }
    }

    /// Closed and manifold: every directed edge appears once and its reverse
    /// once (so each undirected edge has exactly two triangles, consistently
    /// wound), and the Euler characteristic is that of a sphere.
    fn assert_closed_oriented_sphere(m: &TriMesh) {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "edge {a}-{b} used {n} times in one direction");
            assert_eq!(
                directed.get(&(b, a)),
                Some(&1),
                "edge {a}-{b} is a boundary"
            );
        }
        let (v, e, f) = (
            m.vertices.len() as i64,
            directed.len() as i64 / 2,
            m.triangles.len() as i64,
        );
        assert_eq!(v - e + f, 2, "Euler characteristic");
        assert!(m.boundary_edges().is_empty());
    }

    #[test]
    fn sphere_is_closed_manifold_outward_and_within_half_a_voxel() {
        for strategy in [Strategy::Dense, Strategy::Sparse] {
            let (m, stats) = mesh_sdf(&opts(48, strategy), &mut sphere, None).unwrap();
            assert!(
                m.triangles.len() > 1000,
                "{strategy:?}: {} triangles",
                m.triangles.len()
            );
            assert_closed_oriented_sphere(&m);
            let half_voxel = 0.5 * 2.0 / 48.0;
            let worst = m
                .vertices
                .iter()
                .map(|v| (v.length() - R0).abs())
                .fold(0.0, f64::max);
            assert!(worst < half_voxel, "{strategy:?}: radius error {worst}");
            // Outward winding: the signed volume is that of the ball.
            let vol: f64 = (0..m.triangles.len())
                .map(|t| {
                    let [a, b, c] = m.corners(t);
                    a.dot(b.cross(c)) / 6.0
                })
                .sum();
            let ball = 4.0 / 3.0 * std::f64::consts::PI * R0.powi(3);
            assert!(
                (vol / ball - 1.0).abs() < 0.01,
                "{strategy:?}: volume {vol} vs {ball}"
            );
            // Finite-difference normals of a sphere are radial.
            let normals = m.normals.as_ref().unwrap();
            for (v, n) in m.vertices.iter().zip(normals) {
                assert!(n.dot(v.normalize()) > 0.999, "normal {n} at {v}");
            }
            assert!(stats.sdf_evaluations <= stats.corners_in_ball);
        }
    }

    #[test]
    fn sparse_path_gives_the_dense_mesh_with_fewer_evaluations() {
        // An off-centre sphere and an odd resolution (cells truncated at
        // the border of the coarse grid).
        let mut sdf = |p: &[[f32; 3]]| -> Vec<f32> {
            p.iter()
                .map(|p| {
                    let (x, y, z) = (p[0] - 0.1, p[1] + 0.2, p[2] - 0.05);
                    (x * x + y * y + z * z).sqrt() - 0.5
                })
                .collect()
        };
        for res in [64, 57] {
            let (d, ds) = mesh_sdf(&opts(res, Strategy::Dense), &mut sdf, None).unwrap();
            let (s, ss) = mesh_sdf(&opts(res, Strategy::Sparse), &mut sdf, None).unwrap();
            assert_eq!(d.vertices, s.vertices, "resolution {res}");
            assert_eq!(d.triangles, s.triangles, "resolution {res}");
            assert_eq!(ds.cells_meshed, ss.cells_meshed);
            assert_eq!(ds.sdf_evaluations, ds.corners_in_ball);
            eprintln!(
                "res {res}: sparse {} dense {}",
                ss.sdf_evaluations, ds.sdf_evaluations
            );
            assert!(
                ss.sdf_evaluations * 2 < ds.sdf_evaluations,
                "sparse {} vs dense {}",
                ss.sdf_evaluations,
                ds.sdf_evaluations
            );
        }
    }

    #[test]
    fn surface_reaching_the_unit_sphere_stays_open_there() {
        // The plane z = 0.1 crosses the whole ball: the mesh is a disc whose
        // rim is a boundary, inside the unit sphere.
        let mut plane = |p: &[[f32; 3]]| -> Vec<f32> { p.iter().map(|p| p[2] - 0.1).collect() };
        let (m, _) = mesh_sdf(&opts(32, Strategy::Sparse), &mut plane, None).unwrap();
        assert!(!m.boundary_edges().is_empty());
        assert!(
            m.vertices
                .iter()
                .all(|v| v.length() <= 1.0 + 1e-9 && (v.z - 0.1).abs() < 1e-6)
        );
    }

    #[test]
    fn analytic_gradient_gives_the_normals_and_bad_closures_are_errors() {
        let mut grad =
            |p: &[[f32; 3]]| -> Vec<[f32; 3]> { p.iter().map(|_| [0.0, 0.0, 1.0]).collect() };
        let (m, st) = mesh_sdf(&opts(16, Strategy::Sparse), &mut sphere, Some(&mut grad)).unwrap();
        assert!(m.normals.unwrap().iter().all(|n| *n == DVec3::Z));
        assert_eq!(st.gradient_points, m.vertices.len());
        let mut short = |p: &[[f32; 3]]| -> Vec<f32> { vec![0.0; p.len() / 2] };
        let err = mesh_sdf(&opts(16, Strategy::Sparse), &mut short, None).unwrap_err();
        assert!(err.to_string().contains("returned"), "{err}");
    }
}
