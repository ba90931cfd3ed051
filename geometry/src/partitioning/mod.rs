//! Spatial partitioning for queries: a BVH over triangles (closest point, signed distance,
//! rays) and a k-d tree over points (nearest neighbours).
pub mod bvh;
pub mod nearest;
