//! Scan data for ImFace: mesh and landmark I/O, the scan sources (ICT-FaceKit
//! synthesis, the FaceScape layout, generic OBJ directories) and the
//! preprocessing pipeline of the paper (Sec. 3.5) that turns a raw scan into
//! SDF samples; every on-disk format of scans, as types: the scan name
//! ([`scan_id`]: `ScanId`, path-safe directories), the preprocessed layout and
//! its one reader (`preprocess::layout`), the resumable-job records ([`job`]),
//! the `.npy`, OBJ and PLY files (`io`) and the config-file loader
//! ([`config_file`]). Meshes themselves are the geometry crate's.
#![warn(missing_docs)]
pub mod config_file;
pub mod error;
pub mod expressions;
pub mod fingerprint;
pub mod foreign;
pub mod ict;
pub mod io;
pub mod job;
pub mod landmarks;
pub mod mesh_file;
pub mod preprocess;
pub mod scan_id;
pub mod seed;
pub mod sources;
