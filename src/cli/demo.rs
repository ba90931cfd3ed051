//! `imface demo`: the options are the library's (`imface::demo::DemoOptions`).
pub use imface::demo::{DemoOptions as DemoArgs, run};
