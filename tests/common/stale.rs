//! The temporary folders test processes leave behind (named `<prefix><pid>-<test>`: a failed
//! test's files are kept to be read) are removed by a later run once their process has ended,
//! so /tmp does not fill up run after run (several hundred MB per run of the suite).

use std::path::Path;
use std::sync::Mutex;

/// Removes, once per process and prefix, every folder in the temporary directory named
/// `<prefix><pid>-…` whose process `pid` is not running (Linux: no /proc/<pid>; elsewhere
/// nothing is removed).
pub fn remove_stale(prefix: &str) {
    static SWEPT: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let mut swept = SWEPT.lock().unwrap_or_else(|e| e.into_inner());
    if swept.iter().any(|p| p == prefix) {
        return;
    }
    swept.push(prefix.to_string());
    let proc = Path::new("/proc");
    if !proc.join("self").exists() {
        return;
    }
    let own = std::process::id().to_string();
    let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(prefix)) else {
            continue;
        };
        let Some((pid, _)) = rest.split_once('-') else {
            continue;
        };
        let is_pid = !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit());
        if is_pid && pid != own && !proc.join(pid).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}
