//! Pictures: one RGB image type with PNG encoding (`image::Image`), one bitmap font, colour
//! maps, software renders of meshes, per-vertex error heatmaps, and line plots.
pub mod colormap;
pub mod font;
pub mod heatmap;
pub mod image;
pub mod plot;
pub mod render;
