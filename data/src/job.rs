//! Resumable jobs over many items (scans to preprocess, scans to fit). Each item that finishes
//! leaves a record file (written last, atomically) with its status and the fingerprint of the
//! settings it was made with; a rerun skips an item whose record says it finished with the
//! same fingerprint, and the job's summary counts the items that are ok (done now or before),
//! failed, and skipped (found done). An interrupted job's rerun therefore reports what an
//! uninterrupted one would, but for the skipped counts.
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// How an item ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Finished.
    Ok,
    /// Failed; a rerun redoes it.
    Failed,
}

/// The record an item of a job leaves.
pub trait JobRecord: DeserializeOwned {
    /// How the item ended.
    fn status(&self) -> Status;
    /// The fingerprint of the settings the item was made with.
    fn fingerprint(&self) -> &str;
    /// Whether this run found the item finished and left it alone.
    fn skipped(&self) -> bool;
    /// Marks the record as found finished by this run.
    fn set_skipped(&mut self);
}

/// The record at `path` when it says its item finished with `fingerprint`, marked skipped;
/// None when it is missing, unreadable, failed or made with other settings (redo it).
pub fn finished<T: JobRecord>(path: &Path, fingerprint: &str) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut record: T = serde_json::from_str(&text).ok()?;
    if record.status() != Status::Ok || record.fingerprint() != fingerprint {
        return None;
    }
    record.set_skipped();
    Some(record)
}

/// A job's totals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Finished, now or by an earlier run.
    pub ok: usize,
    /// Failed in this run (a failed item is always redone).
    pub failed: usize,
    /// Of the `ok` ones, those an earlier run finished.
    pub skipped: usize,
}

impl Counts {
    /// The totals of a job's records.
    pub fn of<T: JobRecord>(records: &[T]) -> Self {
        let count = |f: &dyn Fn(&T) -> bool| records.iter().filter(|r| f(r)).count();
        Self {
            ok: count(&|r| r.status() == Status::Ok),
            failed: count(&|r| r.status() == Status::Failed),
            skipped: count(&|r| r.skipped()),
        }
    }

    /// Those finished by this run.
    pub fn done_now(&self) -> usize {
        self.ok - self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Serialize, Deserialize)]
    struct Item {
        status: Status,
        hash: String,
        #[serde(default)]
        skipped: bool,
    }

    impl JobRecord for Item {
        fn status(&self) -> Status {
            self.status
        }
        fn fingerprint(&self) -> &str {
            &self.hash
        }
        fn skipped(&self) -> bool {
            self.skipped
        }
        fn set_skipped(&mut self) {
            self.skipped = true;
        }
    }

    #[test]
    fn only_a_record_that_finished_with_the_same_settings_is_skipped() {
        let dir = std::env::temp_dir().join(format!("imface-job-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let ok = write("ok.json", r#"{"status":"ok","hash":"a"}"#);
        let failed = write("failed.json", r#"{"status":"failed","hash":"a"}"#);
        let truncated = write("truncated.json", r#"{"status":"ok","ha"#);
        let done: Item = finished(&ok, "a").expect("finished with these settings");
        assert!(done.skipped);
        assert!(finished::<Item>(&ok, "b").is_none(), "other settings: redo");
        assert!(
            finished::<Item>(&failed, "a").is_none(),
            "a failure is retried"
        );
        assert!(finished::<Item>(&truncated, "a").is_none());
        assert!(finished::<Item>(&dir.join("missing.json"), "a").is_none());
        let item = |status, skipped| Item {
            status,
            hash: "a".into(),
            skipped,
        };
        let records = [
            item(Status::Ok, true),
            item(Status::Ok, false),
            item(Status::Ok, false),
            item(Status::Failed, false),
        ];
        let counts = Counts::of(&records);
        assert_eq!(
            counts,
            Counts {
                ok: 3,
                failed: 1,
                skipped: 1
            }
        );
        assert_eq!(counts.done_now(), 2);
        std::fs::remove_dir_all(&dir).ok();
    }
}
