//! The fused ops' `#[backend_extension]` lists, read from the sources: each names Flex,
//! Autodiff and Cube, Cube under `cfg(imface_gpu)` (build.rs sets it for every GPU feature), and
//! each trait has its Cube implementation under the same condition. A list gated on one GPU
//! feature alone (as `cfg(feature = "wgpu")` once was) would leave the other GPU build without
//! the op, which then panics at its first call on that device.
use std::path::{Path, PathBuf};

const CONDITION: &str = "Cube: cfg(imface_gpu)";

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// (file, attribute line, the trait it declares) for every extension list.
fn extension_lists() -> Vec<(PathBuf, String, String)> {
    let mut files = vec![];
    sources(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("src"),
        &mut files,
    );
    let mut found = vec![];
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            if !line.trim_start().starts_with("#[backend_extension(") {
                continue;
            }
            let name = lines[i + 1..]
                .iter()
                .find_map(|l| l.trim_start().strip_prefix("pub trait "))
                .and_then(|rest| rest.split([':', ' ', '{']).next())
                .unwrap_or_else(|| panic!("{}: a list without its trait", file.display()))
                .to_string();
            found.push((file.clone(), line.trim().to_string(), name));
        }
    }
    found
}

#[test]
fn every_extension_list_routes_cube_in_every_gpu_build() {
    let lists = extension_lists();
    let traits: Vec<&str> = lists.iter().map(|(_, _, t)| t.as_str()).collect();
    for expected in ["SineBackend", "MatmulBackend", "LayerNormBackend"] {
        assert!(
            traits.contains(&expected),
            "{expected} not found in {traits:?}"
        );
    }
    for (file, attr, name) in &lists {
        for part in ["Flex", CONDITION, "Autodiff"] {
            assert!(
                attr.contains(part),
                "{}: {name}'s list `{attr}` lacks `{part}`",
                file.display()
            );
        }
        let text = std::fs::read_to_string(file).unwrap();
        let implementation = format!("#[cfg(imface_gpu)]\nimpl {name} for burn::backend::Cube");
        assert!(
            text.contains(&implementation),
            "{}: {name} has no Cube implementation under cfg(imface_gpu)",
            file.display()
        );
    }
}
