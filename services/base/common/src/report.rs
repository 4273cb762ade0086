//! Small JSON reports each service writes into the run folder at exit; the supervisor merges them
//! into the run summary. One file per service instance: `<service>.<epoch>.json`.

use serde::Serialize;
use std::path::{Path, PathBuf};

/// Path of a service instance's report.
pub fn report_path(run_dir: &Path, service: &str, epoch: u32) -> PathBuf {
    run_dir.join(format!("{service}.{epoch}.json"))
}

/// Writes a report atomically (write + rename), so a reader never sees half a file.
pub fn write_report<T: Serialize>(run_dir: &Path, service: &str, epoch: u32, value: &T) -> std::io::Result<()> {
    let path = report_path(run_dir, service, epoch);
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(value).map_err(std::io::Error::other)?)?;
    std::fs::rename(tmp, path)
}
