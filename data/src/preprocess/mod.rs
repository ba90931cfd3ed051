//! The preprocessing pipeline of the paper (Sec. 3.5 and supplement), one
//! module per stage:
//! 0. [`face_frame`]: the landmarks must form a plausible face on the mesh;
//! 1. alignment (`imface_geometry::registration::align`): rigid fit of the five landmarks to the frontal reference;
//! 2. origin `nose_depth_mm` behind the nose tip, [`crop`] to the sphere of
//!    radius `radius_mm`, coordinates divided by `radius_mm`;
//! 3. [`hidden`]-surface removal by +z rays against a BVH (`imface_geometry::partitioning::bvh`);
//! 4. [`retriangulate`] on x-y into a pseudo-watertight height field;
//! 5. [`sampling`] of surface and free points with signed distances.
//!
//! [`run`] drives it over many scans in parallel; [`scan`] does one.
pub mod config;
pub mod crop;
pub mod face_frame;
pub mod hidden;
pub mod layout;
pub mod retriangulate;
pub mod run;
pub mod sampling;
pub mod scan;
