//! Removing what dead runs left behind, through iceoryx2's own API (never by deleting `/dev/shm`
//! files by hand: iceoryx2 keeps state in `/tmp/iceoryx2` as well, #601).

use std::collections::BTreeSet;

/// Run ids that have iceoryx2 files (named `g1rt_<run>_…`) under /dev/shm or /tmp/iceoryx2.
pub fn runs_with_files() -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![std::path::PathBuf::from("/tmp/iceoryx2"), std::path::PathBuf::from("/dev/shm")];
    while let Some(dir) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&dir) else { continue };
        for e in rd.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(rest) = name.strip_prefix("g1rt_") {
                if let Some((run, _)) = rest.split_once('_') {
                    out.insert(run.to_string());
                }
            }
            if e.file_type().map(|t| t.is_dir()).unwrap_or(false) && dir.starts_with("/tmp/iceoryx2") {
                stack.push(e.path());
            }
        }
    }
    out
}

/// Files of a run under /dev/shm and /tmp/iceoryx2.
pub fn files_of_run(run_id: &str) -> Vec<std::path::PathBuf> {
    let prefix = format!("g1rt_{}_", rt_common::ipc::sanitize(run_id));
    let mut out = Vec::new();
    let mut stack = vec![std::path::PathBuf::from("/tmp/iceoryx2"), std::path::PathBuf::from("/dev/shm")];
    while let Some(dir) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&dir) else { continue };
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                out.push(e.path());
            }
            if e.file_type().map(|t| t.is_dir()).unwrap_or(false) && dir.starts_with("/tmp/iceoryx2") {
                stack.push(e.path());
            }
        }
    }
    out
}

/// Cleans dead nodes of every run namespace found on disk. Returns (dead nodes found, cleaned).
pub fn cleanup_all_stale() -> (usize, usize) {
    let mut found = 0;
    let mut cleaned = 0;
    for run in runs_with_files() {
        let (f, c) = rt_common::ipc::cleanup_dead_nodes(&run);
        found += f;
        cleaned += c;
        // A namespace nobody uses any more (an aborted run): remove its management segment too.
        rt_common::ipc::remove_namespace_if_unused(&run);
    }
    (found, cleaned)
}
