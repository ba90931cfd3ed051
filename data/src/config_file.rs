//! TOML settings files with `--set key=value` overrides, shared by every config of the
//! project (preprocessing, training, fitting), so that each mistake is blamed where the user
//! made it: a value in the file by `file:line: key: problem`, a value from the command line
//! by the flag the user typed (`--set optim.lr=x: ...`, `--epochs 0: ...`).
//!
//! Deserialising goes through `serde_path_to_error` because TOML's own errors lose their
//! position once overrides have been merged into the document; the path it reports is then
//! looked up in the file's text to find the line.
use crate::{error::DataError, error::Result};
use serde::de::DeserializeOwned;

/// One command-line override: `assignment` is `key=value` (or `section.key=value`), the
/// value in TOML syntax, a bare word taken as a string; `given_as` is what the user typed,
/// for messages.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// `key=value` with the value in TOML syntax.
    pub assignment: String,
    /// The flag as the user typed it, for messages.
    pub given_as: String,
}

impl Override {
    /// An override a command-line flag stands for, e.g. `--epochs 5` for `optim.epochs=5`.
    pub fn flag(given_as: impl Into<String>, assignment: impl Into<String>) -> Self {
        Self {
            assignment: assignment.into(),
            given_as: given_as.into(),
        }
    }
}

/// `--set key=value`.
impl From<&str> for Override {
    fn from(assignment: &str) -> Self {
        Self::flag(format!("--set {assignment}"), assignment)
    }
}

impl From<String> for Override {
    fn from(assignment: String) -> Self {
        Self::from(assignment.as_str())
    }
}

/// Parses `text` (named `origin` in errors) as `T` after applying `overrides` in order.
pub fn parse<T: DeserializeOwned>(text: &str, origin: &str, overrides: &[Override]) -> Result<T> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].lines().count().max(1));
        let message = e.message().to_string();
        match line {
            Some(line) => DataError::parse(origin, line, message),
            None => DataError::invalid(origin, message),
        }
    })?;
    let mut set_by: Vec<(String, &Override)> = vec![];
    for o in overrides {
        let key = apply(&mut table, &o.assignment).map_err(|m| setting(o, m))?;
        set_by.push((key, o));
    }
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
        let path = e.path().to_string();
        let message = e.inner().message().to_string();
        let shown = if path == "." || path.is_empty() {
            message.clone()
        } else {
            format!("{path}: {message}")
        };
        // The last override at or above this key is where the value came from.
        let key = strip_indices(&path);
        if let Some((_, o)) = set_by
            .iter()
            .rev()
            .find(|(k, _)| key == *k || key.starts_with(&format!("{k}.")))
        {
            return setting(o, shown);
        }
        match line_of(text, &key) {
            Some(line) => DataError::parse(origin, line, shown),
            None => DataError::invalid(origin, shown),
        }
    })
}

/// A range error found after parsing (`message` starts with the key it is about, as the
/// configs' checks write them): blamed on the override that set the key, else on its line.
pub fn blame(text: &str, origin: &str, overrides: &[Override], message: &str) -> DataError {
    let key = message
        .split_whitespace()
        .next()
        .unwrap_or("")
        .trim_end_matches([':', ',']);
    let set = overrides.iter().rev().find(|o| {
        o.assignment
            .split_once('=')
            .is_some_and(|(k, _)| k.trim() == key || key.starts_with(&format!("{}.", k.trim())))
    });
    match (set, line_of(text, key)) {
        (Some(o), _) => setting(o, message),
        (None, Some(line)) => DataError::parse(origin, line, message),
        (None, None) => DataError::invalid(origin, message),
    }
}

fn setting(o: &Override, message: impl Into<String>) -> DataError {
    DataError::Setting {
        given_as: o.given_as.clone(),
        message: message.into(),
    }
}

/// Applies one `key=value` to a parsed document, creating missing sections; returns the key.
/// A value may not replace a section (`optim=3`), nor a key live below a plain value.
pub fn apply(table: &mut toml::Table, assignment: &str) -> std::result::Result<String, String> {
    let Some((key, value)) = assignment.split_once('=') else {
        return Err("expected key=value (section.key=value for a key in a section)".into());
    };
    let key = key.trim();
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_string()));
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.trim().is_empty()) {
        return Err(format!("'{key}' is not a key"));
    }
    let (last, sections) = parts.split_last().expect("split yields one part");
    let mut t = table;
    for (depth, s) in sections.iter().enumerate() {
        t = t
            .entry(s.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .ok_or_else(|| format!("{} is a value, not a section", parts[..=depth].join(".")))?;
    }
    if t.get(*last).is_some_and(toml::Value::is_table) && !value.is_table() {
        return Err(format!(
            "{key} is a section; set one of its keys ({key}.KEY=value)"
        ));
    }
    t.insert(last.to_string(), value);
    Ok(key.to_string())
}

/// `a.b[2].c` without its sequence indices: `a.b.c`.
fn strip_indices(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    let mut depth = 0;
    for c in path.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out
}

/// The 1-based line of `key` (`section.sub.key`) in a TOML text written with `[section]`
/// headers and `key = value` lines, as configs are; None when it is not written there
/// (a missing key, or a layout this simple reading does not follow).
fn line_of(text: &str, key: &str) -> Option<usize> {
    let mut section = String::new();
    let mut section_line = None;
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if let Some(header) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = header.trim().to_string();
            // A key not written in the file: the line of its section, the nearest header.
            if key == section || key.starts_with(&format!("{section}.")) {
                section_line = Some(i + 1);
            }
            continue;
        }
        let Some((k, _)) = line.split_once('=') else {
            continue;
        };
        let k = k.trim().trim_matches('"');
        let full = if section.is_empty() {
            k.to_string()
        } else {
            format!("{section}.{k}")
        };
        if full == key {
            return Some(i + 1);
        }
    }
    section_line
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)] // read through Debug only
    struct Cfg {
        optim: Optim,
        name: String,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Optim {
        epochs: usize,
        lr: f64,
        sizes: Vec<usize>,
    }

    const TEXT: &str =
        "name = \"run\"\n\n[optim]\n# how long\nepochs = 10\nlr = 1e-3\nsizes = [1, 2]\n";

    fn err(text: &str, overrides: &[Override]) -> String {
        parse::<Cfg>(text, "c.toml", overrides)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_bad_value_in_the_file_names_file_line_and_key() {
        let text = TEXT.replace("epochs = 10", "epochs = \"ten\"");
        assert_eq!(
            err(&text, &[]),
            "c.toml:5: optim.epochs: invalid type: string \"ten\", expected usize"
        );
        let text = TEXT.replace("sizes = [1, 2]", "sizes = [1, -2]");
        assert!(
            err(&text, &[]).starts_with("c.toml:7: optim.sizes[1]: "),
            "{}",
            err(&text, &[])
        );
        let text = TEXT.replace("lr = 1e-3", "lr = 1e-3\nlrr = 2");
        assert!(
            err(&text, &[]).starts_with("c.toml:7: optim.lrr: unknown field `lrr`"),
            "{}",
            err(&text, &[])
        );
        // A syntax error keeps TOML's own position.
        assert!(
            err("name = \n", &[]).starts_with("c.toml:1: "),
            "{}",
            err("name = \n", &[])
        );
    }

    #[test]
    fn a_bad_override_is_blamed_on_what_the_user_typed() {
        assert_eq!(
            err(TEXT, &["optim.epochs=ten".into()]),
            "--set optim.epochs=ten: optim.epochs: invalid type: string \"ten\", expected usize"
        );
        assert_eq!(
            err(TEXT, &[Override::flag("--epochs -1", "optim.epochs=-1")]),
            "--epochs -1: optim.epochs: invalid value: integer `-1`, expected usize"
        );
        // A section replaced by a value is refused where it was typed, not at a later flag.
        assert_eq!(
            err(
                TEXT,
                &[
                    "optim=3".into(),
                    Override::flag("--epochs 1", "optim.epochs=1")
                ]
            ),
            "--set optim=3: optim is a section; set one of its keys (optim.KEY=value)"
        );
        assert_eq!(
            err(TEXT, &["name.x=3".into()]),
            "--set name.x=3: name is a value, not a section"
        );
        assert!(err(TEXT, &["epochs".into()]).contains("expected key=value"));
        // A good override wins over the file, and a file error elsewhere is still the file's.
        let cfg: Cfg = parse(TEXT, "c.toml", &["optim.epochs=3".into()]).unwrap();
        assert_eq!(cfg.optim.epochs, 3);
        let text = TEXT.replace("lr = 1e-3", "lr = \"fast\"");
        assert!(err(&text, &["optim.epochs=3".into()]).starts_with("c.toml:6: optim.lr"));
    }

    #[test]
    fn range_errors_are_blamed_where_the_value_came_from() {
        let msg = "optim.epochs must be at least 1";
        let none: [Override; 0] = [];
        assert_eq!(
            blame(TEXT, "c.toml", &none, msg).to_string(),
            format!("c.toml:5: {msg}")
        );
        let set = [Override::flag("--epochs 0", "optim.epochs=0")];
        assert_eq!(
            blame(TEXT, "c.toml", &set, msg).to_string(),
            format!("--epochs 0: {msg}")
        );
        let msg = "optim.warmup must be positive";
        assert_eq!(
            blame(TEXT, "c.toml", &none, msg).to_string(),
            format!("c.toml:3: {msg}")
        );
    }
}
