//! The sampling grid of meshing: `resolution` cells per axis over [-1, 1]^3,
//! so `resolution + 1` corners per axis and a voxel of `2 / resolution`.
//! Only the corners inside the unit ball are ever evaluated (the face and
//! the training samples live there); a cell is meshed only when its eight
//! corners all are, so a surface that reaches the sphere stays open there,
//! like the cropped ground truth.
//!
//! Corners, cells and edges have integer ids (linear in x, then y, then z),
//! which is what makes the dense and the sparse paths produce the same mesh:
//! vertices are numbered by sorted edge id, whatever order they were found in.

/// Corner or cell coordinates on the grid.
pub type Ijk = [u32; 3];

/// The grid of `resolution` cells per axis over [-1, 1]^3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Cells per axis.
    pub resolution: u32,
}

impl Grid {
    /// The grid of `resolution` cells per axis.
    pub fn new(resolution: u32) -> Self {
        Self { resolution }
    }

    /// Corners per axis.
    pub fn corners_per_axis(&self) -> u64 {
        self.resolution as u64 + 1
    }

    /// Voxel edge length in world units.
    pub fn voxel(&self) -> f64 {
        2.0 / self.resolution as f64
    }

    /// Linear id of a corner (x fastest, then y, then z).
    pub fn corner_id(&self, c: Ijk) -> u64 {
        let n = self.corners_per_axis();
        c[0] as u64 + n * (c[1] as u64 + n * c[2] as u64)
    }

    /// Corner coordinates of a linear corner id, the inverse of [`Grid::corner_id`].
    pub fn corner_ijk(&self, id: u64) -> Ijk {
        let n = self.corners_per_axis();
        [
            (id % n) as u32,
            ((id / n) % n) as u32,
            (id / (n * n)) as u32,
        ]
    }

    /// Linear id of a cell, by its lowest corner (x fastest, then y, then z).
    pub fn cell_id(&self, c: Ijk) -> u64 {
        let n = self.resolution as u64;
        c[0] as u64 + n * (c[1] as u64 + n * c[2] as u64)
    }

    /// World position of a corner, computed in f64 and identically on every
    /// path (the dense and sparse meshes must agree bit for bit).
    pub fn position(&self, c: Ijk) -> [f64; 3] {
        let h = self.voxel();
        [
            -1.0 + c[0] as f64 * h,
            -1.0 + c[1] as f64 * h,
            -1.0 + c[2] as f64 * h,
        ]
    }

    /// [`Grid::position`] rounded to f32, as the SDF closure takes it.
    pub fn position_f32(&self, c: Ijk) -> [f32; 3] {
        self.position(c).map(|v| v as f32)
    }

    /// Whether a corner lies in the closed unit ball (with a hair of slack so
    /// that corners exactly on the sphere count as inside).
    pub fn in_ball(&self, c: Ijk) -> bool {
        let p = self.position(c);
        p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= 1.0 + 1e-12
    }

    /// Id of the grid edge from corner `c` along `axis` (0, 1, 2).
    pub fn edge_id(&self, c: Ijk, axis: u8) -> u64 {
        self.corner_id(c) * 3 + axis as u64
    }

    /// The two corners of an edge.
    pub fn edge_corners(&self, edge: u64) -> (Ijk, Ijk) {
        let a = self.corner_ijk(edge / 3);
        let mut b = a;
        b[(edge % 3) as usize] += 1;
        (a, b)
    }
}

/// Whether the axis-aligned box `[lo, hi]` meets the unit ball.
pub fn box_meets_ball(lo: [f64; 3], hi: [f64; 3]) -> bool {
    let d2: f64 = (0..3)
        .map(|k| {
            let q = 0.0f64.clamp(lo[k], hi[k]);
            q * q
        })
        .sum();
    d2 <= 1.0 + 1e-12
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_positions_span_the_cube() {
        let g = Grid::new(8);
        for c in [[0, 0, 0], [8, 8, 8], [3, 5, 7]] {
            assert_eq!(g.corner_ijk(g.corner_id(c)), c);
        }
        assert_eq!(g.position([0, 0, 0]), [-1.0; 3]);
        assert_eq!(g.position([8, 8, 8]), [1.0; 3]);
        assert_eq!(g.position([4, 4, 4]), [0.0; 3]);
        let (a, b) = g.edge_corners(g.edge_id([2, 3, 4], 1));
        assert_eq!((a, b), ([2, 3, 4], [2, 4, 4]));
        assert!(g.in_ball([4, 4, 0]) && !g.in_ball([0, 0, 0]));
        assert!(box_meets_ball([0.5, 0.5, 0.5], [2.0, 2.0, 2.0]));
        assert!(!box_meets_ball([0.8, 0.8, 0.0], [2.0, 2.0, 2.0]));
    }
}
