//! Registration: the least-squares rotation (+ scale) and translation of point pairs
//! (landmark alignment), rigid ICP of one surface onto another, and the global search of a
//! template's pose, scale and place on a scan (landmark-free fitting).
pub mod align;
pub mod global;
pub mod icp;
