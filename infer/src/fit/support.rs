//! What a scan supports, as the fit uses it (`[support]` of the fit config): which of its
//! free-space samples say something about the face, and where a refined network must keep the
//! shared network's surface.
//!
//! A scan that ends inside the crop sphere (a narrower crop than the training data's, a hole,
//! a partial head) has free samples whose closest scan point lies on its outline or on a
//! hole's rim ([`imface_geometry::support`]). Their distance is to the scan's edge and their
//! sign comes from the front/back rule, so together they describe a brim that goes on from the
//! edge, not a face: fitted as they are, they grow a shell of surface past the scan. They are
//! left out of the SDF and normal terms (the eikonal terms keep them), so past the scan the
//! surface is the model's own completion of the face.
//!
//! A refined fit (the generated weights fitted per scan) could still draw anything where no
//! sample constrains it. The anchor term can tie it, at those same unsupported points and at
//! the points a point cloud's fit draws away from every cloud point, to the shared network's
//! SDF at the same codes, `|f_refined(p) - f_shared(p)|`, weighed like an SDF sample times
//! `anchor`. It is off by default: the refined face then meets the shared one along the scan's
//! outline in a seam, and the completion past the outline came out worse the stronger the tie
//! (QUALITY.md); with the boundary samples dropped the refinement grows no shell without it.
use imface_geometry::support::Support;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A point cloud supports the points within this distance of one of its points (normalised
/// units: 5 mm at the default 100 mm crop); farther out a refined fit is anchored.
pub const CLOUD_MARGIN: f64 = 0.05;

/// `[support]`: how the fit treats what the scan does not cover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupportConfig {
    /// Leave the free samples whose closest scan point lies on the scan's outline or on an
    /// opening's rim out of the SDF and normal terms.
    pub drop_unsupported: bool,
    /// Samples over no data nearer than this to the scan (normalised units; 0: none) still count: the
    /// brim they describe starts at the scan's edge, and a fit measured against that edge (the
    /// authors' protocol charges the surface past it) keeps to it there.
    pub keep_within: f64,
    /// In a refined fit, the weight of the anchor term at each unsupported point, relative to
    /// an SDF sample's (0: no anchor).
    pub anchor: f64,
    /// The anchor is off at unsupported points nearer than this to the scan (normalised units)
    /// and rises linearly to its full weight at `anchor_far`: a band past the scan's edge where
    /// the refined surface is free to meet the shared one without a seam.
    pub anchor_near: f64,
    /// Where the anchor reaches its full weight (normalised units).
    pub anchor_far: f64,
    /// A scan whose free samples lie over no data in more than this share (a crop narrower
    /// than the training scans', a mask, a partial head) is not fitted jointly: its codes are
    /// fitted alone, then its generated weights refined with the codes held
    /// ([`FitConfig::for_scan`](super::FitConfig::for_scan)). 0 (or above 1): every scan as
    /// `[refine]` says.
    pub narrow_share: f64,
    /// The refinement steps after the codes of such a scan.
    pub narrow_steps: usize,
    /// Points per step of that refinement.
    pub narrow_points: usize,
}

impl Default for SupportConfig {
    fn default() -> Self {
        Self {
            drop_unsupported: true,
            keep_within: 0.0,
            anchor: 0.0,
            anchor_near: 0.05,
            anchor_far: 0.2,
            narrow_share: 0.25,
            narrow_steps: 100,
            narrow_points: 512,
        }
    }
}

impl SupportConfig {
    /// Each key against its range; the message starts with the key.
    pub(super) fn validate(&self) -> imface_run::error::Result<()> {
        if !(self.anchor.is_finite() && self.anchor >= 0.0) {
            imface_run::bail!(
                "support.anchor must be a finite weight >= 0, not {}",
                self.anchor
            );
        }
        if !(self.keep_within.is_finite() && self.keep_within >= 0.0) {
            imface_run::bail!(
                "support.keep_within must be a finite distance >= 0, not {}",
                self.keep_within
            );
        }
        if !(self.anchor_near.is_finite()
            && self.anchor_near >= 0.0
            && self.anchor_far > self.anchor_near
            && self.anchor_far.is_finite())
        {
            imface_run::bail!(
                "support.anchor_near and support.anchor_far must satisfy 0 <= anchor_near < anchor_far, not {} and {}",
                self.anchor_near,
                self.anchor_far
            );
        }
        if !(self.narrow_share.is_finite() && self.narrow_share >= 0.0) {
            imface_run::bail!(
                "support.narrow_share must be a share >= 0 (0: off), not {}",
                self.narrow_share
            );
        }
        if self.narrow_share > 0.0 && (self.narrow_steps == 0 || self.narrow_points == 0) {
            imface_run::bail!(
                "support.narrow_steps and support.narrow_points must be at least 1 while \
                 support.narrow_share is on (set it to 0 to fit narrow scans jointly)"
            );
        }
        Ok(())
    }

    /// Whether a scan of this support counts as narrow ([`Self::narrow_share`]).
    pub fn is_narrow(&self, scan: &ScanSupport) -> bool {
        self.narrow_share > 0.0 && scan.unsupported_share() > self.narrow_share
    }

    /// The anchor's share of its weight at an unsupported point `distance` from the scan.
    pub fn ramp(&self, distance: f64) -> f64 {
        ((distance - self.anchor_near) / (self.anchor_far - self.anchor_near)).clamp(0.0, 1.0)
    }
}

/// What one scan supports.
#[derive(Debug, Clone, Default)]
pub struct ScanSupport {
    /// Per free sample (row of `FitTarget::free`), whether its closest scan point lies inside
    /// the scan; `None`: every one does (a scan read without its mesh).
    pub free: Option<Arc<Vec<bool>>>,
    /// Per free sample, its distance to the scan (normalised units), when `free` is known.
    pub free_distance: Option<Arc<Vec<f32>>>,
    /// The scan's surface for support queries of other points (the points a point cloud's
    /// fit draws, the vertices of a fitted mesh); `None`: unknown, everything supported.
    pub scan: Option<Arc<Support>>,
}

impl ScanSupport {
    /// The support of a scan mesh (normalised), and of its free samples `free_points`.
    pub fn of_mesh(mesh: &imface_geometry::TriMesh, free_points: &[glam::DVec3]) -> Self {
        let scan = Support::of_mesh(mesh);
        let located = scan.locate_each(free_points);
        let free = located
            .iter()
            .map(|l| l.is_none_or(|l| l.supported))
            .collect();
        let distance = located
            .iter()
            .map(|l| l.map_or(0.0, |l| l.distance as f32))
            .collect();
        Self {
            free: Some(Arc::new(free)),
            free_distance: Some(Arc::new(distance)),
            scan: Some(Arc::new(scan)),
        }
    }

    /// The support of a point cloud (normalised), [`CLOUD_MARGIN`] around its points.
    pub fn of_cloud(points: &[glam::DVec3]) -> Self {
        Self {
            free: None,
            free_distance: None,
            scan: Some(Arc::new(Support::of_cloud(points, CLOUD_MARGIN))),
        }
    }

    /// Whether free sample `row` is supported.
    pub fn free_supported(&self, row: usize) -> bool {
        self.free.as_ref().is_none_or(|f| f[row])
    }

    /// Free sample `row`'s distance to the scan (infinite when unknown: as far as can be).
    pub fn free_distance(&self, row: usize) -> f64 {
        self.free_distance
            .as_ref()
            .map_or(f64::INFINITY, |d| d[row] as f64)
    }

    /// For a point the fit draws itself (uniform in the ball): `None` where supported, else its
    /// distance to the scan. Only a point cloud's support answers; a mesh's free samples are
    /// judged by [`Self::free_supported`].
    pub fn drawn_unsupported(&self, p: [f32; 3]) -> Option<f64> {
        match self.scan.as_deref() {
            Some(s @ Support::Cloud { .. }) => s
                .locate(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .filter(|l| !l.supported)
                .map(|l| l.distance),
            _ => None,
        }
    }

    /// The share of free samples that are not supported (0 without free samples).
    pub fn unsupported_share(&self) -> f64 {
        self.free.as_ref().map_or(0.0, |f| {
            f.iter().filter(|s| !**s).count() as f64 / f.len().max(1) as f64
        })
    }
}
