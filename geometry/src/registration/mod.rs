//! Registration: the least-squares rotation (+ scale) and translation of point pairs
//! (landmark alignment), and rigid ICP of one surface onto another.
pub mod align;
pub mod icp;
